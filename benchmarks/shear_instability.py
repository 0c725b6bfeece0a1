"""Packings jammed at isotropic pressure that are unstable to shear, against the finite-size
scaling variable, with the box's shape held (isotropic) and relaxed (triclinic).

Bidisperse packings are jammed by the default protocol (pressure continuation, FIRE, run.tolerance
1e-8) in a box that keeps its shape (``state.box = "isotropic"``) or relaxes it as well
(``"triclinic"``: the Dagois-Bohy et al. protocol of letting the box explore shapes while it
jams), for the harmonic soft sphere (a = 2) and Princen droplets (α = 1, the same harmonic
contact with stiffness π σ): in 2D, radii 1 : 1.4 (the disks of Dagois-Bohy et al. and of O'Hern
et al.), N = 16 … 1024, and in 3D, radii 1.05 : 0.95 (jamjax's ``bidisperse``), N = 24 … 1024
(16 does not fit a periodic cube: a droplet would touch its image). The pressure is set by
p̃ = p ⟨R⟩/k in 3D (p/k in 2D), k the contact stiffness (Princen π σ, the soft sphere ε/σ_ij² ≈
ε/(4⟨R⟩²)), p̃ = 3e-6 … 3e-3, so both laws sit at the same compression.

For each packing: C (``mechanics.elastic_constants``), the smallest Mandel eigenvalue of C and of
the Wallace tensor (``mechanics.wallace``: C corrected for the stress, the stiffness that decides
stability at fixed pressure), G, Z, Δz = Z − Z_iso over the non-rattlers. A packing is unstable to
shear when the Wallace tensor has a negative eigenvalue below −1e-8 max|C|. The fraction of unstable
packings is plotted against N p̃^{1/2} (∝ N Δz for harmonic contacts: Goodrich, Liu & Nagel, PRL 109,
095704 (2012); Dagois-Bohy et al., PRL 109, 095703 (2012); Goodrich et al., PRE 90, 022138 (2014)).

Rows go to benchmarks/results/<machine>/shear_instability.json as they are made (a killed run
resumes where it stopped); the figure to docs/figures/shear_instability.png.

    nice -n 5 python benchmarks/shear_instability.py --dims 3 2 > /tmp/instability.log 2>&1
    python benchmarks/shear_instability.py --replot
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from machine import FIGURES, describe, load_rows, results_file, rows_main, save_figure, save_rows

NAME = "shear_instability.json"
P_TILDE = (3e-6, 3e-5, 3e-4, 3e-3)
SIZES = {2: ((16, 48), (32, 40), (64, 32), (128, 24), (256, 16), (512, 10), (1024, 8)),
         3: ((24, 40), (32, 40), (64, 32), (128, 24), (256, 16), (512, 10), (1024, 8))}
LAWS = {"princen": ({"material.alpha": 1.0}, math.pi),
        "harmonic": ({"material.law": "soft_sphere", "material.exponent": 2.0}, 0.25)}
RADII = {2: [1.0 / 1.2, 1.4 / 1.2], 3: [1.05, 0.95]}
SIGMA = 9.8e-3                  # N/m; ⟨R⟩ = 1 µm: p̂ = Π / 9800 Pa
UNSTABLE = 1e-8                 # a Mandel eigenvalue below −UNSTABLE max|C| is negative
BOXES = ("isotropic", "triclinic")


def _key(r):
    return (r["dim"], r["law"], r["box"], r["n"], r["p_tilde"], r["seed"])


def _measure(dim, law, box, n, p_tilde, seed) -> dict:
    import warnings

    import jamjax
    import jamjax.observables as obs
    from jamjax import mechanics as M
    from jamjax.physics import box as boxes

    over, k = LAWS[law]
    p_hat = p_tilde * k
    scene = jamjax.load_scene("bidisperse", {
        "particles.n": n, "particles.radii_um": RADII[dim], "run.dimension": dim,
        "state.pressure_Pa": p_hat * SIGMA / 1e-6, "state.box": box, "run.seed": seed,
        "run.max_steps": 3_000_000, **over})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        p = jamjax.jam(scene, progress=False)
        wall = time.perf_counter() - t0
        row = dict(dim=dim, law=law, box=box, n=n, p_tilde=p_tilde, seed=seed, p_hat=p_hat,
                   converged=bool(p.converged), steps=int(p.steps), jam_s=wall,
                   backend=p.backend, phi=obs.volume_fraction(p))
        r = obs.rattlers(p)
        n_alive = int(np.sum(~r))
        z = obs.coordination(p)
        row.update(n_alive=n_alive, Z=z, dz=z - obs.isostatic_coordination(max(n_alive, 1), dim),
                   stress_anisotropy=obs.stress_anisotropy(p))
        if p.triclinic:
            row["tilts"] = boxes.hoomd_box(p.box)[3:]
        try:
            C = M.elastic_constants(p)
        except FloatingPointError:
            row.update(singular=True)
            return row
        stress = obs.stress_tensor(p)
        iso = M.isotropic_moduli(C)
        scale = float(np.abs(C).max())
        lam_c = float(np.linalg.eigvalsh(M.mandel(C))[0])
        lam_w = float(np.linalg.eigvalsh(M.mandel(M.wallace(C, stress)))[0])
        row.update(singular=False, G=iso.shear, B=iso.bulk, pressure=float(np.trace(stress) / dim),
                   min_eig_C=lam_c, min_eig_wallace=lam_w, C_scale=scale,
                   G_xy=float(M.simple_shear_modulus(C, stress)),
                   unstable=bool(lam_w < -UNSTABLE * scale),
                   unstable_C=bool(lam_c < -UNSTABLE * scale))
    return row



def run(args) -> None:
    path = results_file(args, NAME)
    rows = load_rows(path)
    done = {_key(r) for r in rows}
    t0, made = time.perf_counter(), 0
    for dim in args.dims:
        for box in args.boxes:
            for law in args.laws:
                for n, seeds in SIZES[dim]:
                    if args.max_n and n > args.max_n:
                        continue
                    for p_tilde in P_TILDE:
                        for seed in range(seeds if box == "isotropic"
                                          else max(4, seeds // 2)):
                            key = (dim, law, box, n, p_tilde, seed)
                            if key in done:
                                continue
                            row = _measure(dim, law, box, n, p_tilde, seed)
                            rows.append(row)
                            done.add(key)
                            made += 1
                            if made % 10 == 0:
                                save_rows(path, rows)
                        sel = [r for r in rows if _key(r)[:5] == (dim, law, box, n, p_tilde)]
                        bad = sum(r.get("unstable", False) for r in sel)
                        print(f"{dim}D {law:8s} {box:10s} N={n:5d} p~={p_tilde:.0e}: {bad:3d}/"
                              f"{len(sel)} unstable, median {np.median([r['steps'] for r in sel]):.0f}"
                              f" steps ({time.perf_counter() - t0:.0f} s)", flush=True)
    save_rows(path, rows)


def table(rows) -> list[dict]:
    """Per (dim, law, box, N, p̃): the unstable fraction (Wallace and C), N p̃^{1/2}, N ⟨Δz⟩."""
    groups: dict = {}
    for r in rows:
        if r.get("singular", True) or not r["converged"]:
            continue
        groups.setdefault(_key(r)[:5], []).append(r)
    out = []
    for (dim, law, box, n, pt), rs in sorted(groups.items()):
        m = len(rs)
        f = sum(r["unstable"] for r in rs) / m
        out.append(dict(dim=dim, law=law, box=box, n=n, p_tilde=pt, packings=m, fraction=f,
                        fraction_err=math.sqrt(max(f * (1 - f), 1.0 / m) / m),
                        fraction_C=sum(r["unstable_C"] for r in rs) / m,
                        x=n * math.sqrt(pt), n_dz=n * float(np.mean([r["dz"] for r in rs])),
                        max_tilt=max((max(abs(t) for t in r.get("tilts", [0.0])) for r in rs))))
    return out


def plot(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tab = table(rows)
    dims = sorted({t["dim"] for t in tab})
    fig, axes = plt.subplots(2, len(dims), figsize=(5.6 * len(dims), 8.2), squeeze=False)
    colors = {"princen": "#d62728", "harmonic": "#1f77b4"}
    marks = dict(zip(sorted({t["n"] for t in tab}), "o^sDv<>ph"))
    for col, dim in enumerate(dims):
        for row, (key, label) in enumerate((
                ("x", r"$N\,\tilde p^{1/2}$  ($\tilde p = p\langle R\rangle^{d-2}/k$)"),
                ("n_dz", r"$N\langle\Delta z\rangle$ (non-rattlers; $d(d+1)$ excess contacts "
                         "for a box that relaxes its shape)"))):
            ax = axes[row, col]
            for law in LAWS:
                for box, face in (("isotropic", None), ("triclinic", "none")):
                    sel = [t for t in tab if t["dim"] == dim and t["law"] == law and t["box"] == box]
                    for n in sorted({t["n"] for t in sel}):
                        s = [t for t in sel if t["n"] == n]
                        ax.errorbar([t[key] for t in s], [t["fraction"] for t in s],
                                    [t["fraction_err"] for t in s], fmt=marks[n], ms=5,
                                    color=colors[law], mfc=face if face else colors[law], lw=0.8,
                                    capsize=2,
                                    label=f"{law}, N = {n}" if box == "isotropic" else None)
            ax.set_xscale("log")
            ax.set_ylim(-0.04, 1.04)
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel("fraction unstable to shear (Wallace eigenvalue < 0)", fontsize=8)
            ax.set_title(f"{dim}D: filled, box shape fixed; open, triclinic (all stable)",
                         fontsize=9)
            if row == 0:
                ax.legend(fontsize=6, ncol=2, frameon=False)
    save_figure(fig, FIGURES / "shear_instability.png",
                f"jamjax shear instability ({describe('one process')})")


def print_table(rows) -> None:
    print("| dim | law | box | N | p̃ | N p̃^1/2 | N ⟨Δz⟩ | packings | unstable (Wallace) | "
          "unstable (C) | max tilt |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for t in table(rows):
        print(f"| {t['dim']} | {t['law']} | {t['box']} | {t['n']} | {t['p_tilde']:.0e} | "
              f"{t['x']:.3g} | {t['n_dz']:.3g} | {t['packings']} | {t['fraction']:.2f} ± "
              f"{t['fraction_err']:.2f} | {t['fraction_C']:.2f} | {t['max_tilt']:.3f} |")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dims", type=int, nargs="+", default=[3, 2])
    ap.add_argument("--laws", nargs="+", default=list(LAWS))
    ap.add_argument("--boxes", nargs="+", default=list(BOXES))
    ap.add_argument("--max-n", type=int, default=0, help="skip sizes above this")
    rows_main(ap, NAME, run, print_table, plot, argv=argv)


if __name__ == "__main__":
    main()
