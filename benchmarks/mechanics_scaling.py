"""Moduli and modes of jammed packings against pressure, for each contact law.

Three parts, each writing its results to benchmarks/results/<machine>/mechanics.json (merged with what
earlier runs wrote) and its figure to docs/figures/:

``--moduli``: bidisperse packings (radii 1.05/0.95 ⟨R⟩) jammed by the default protocol at
p̂ = 1e-5 … 1e-1 for the harmonic soft sphere (a = 2), Hertz (a = 2.5) and Princen droplets
(α = 1, 1.5), several seeds and N; B and G (``jamjax.mechanics``); power laws G ∝ p̂^g and
B ∝ p̂^b fitted over p̂ ≤ 1e-3 near jamming (least squares on log G of every packing; the error is the fit's
standard error). Expected (O'Hern, Silbert, Liu & Nagel, PRE 68, 011306, 2003): a contact law
U ∝ δ^a has B ∝ p^{(a−2)/(a−1)} and G/B ∝ Δz ∝ p^{1/(2(a−1))}: harmonic g = 1/2, b = 0; Hertz
g = 2/3, b = 1/3; Princen α is a = α + 1. Also the onset frequency ω* of the density of states
against Δz = Z − 2d (harmonic, every mode): ω* ∝ Δz. docs/figures/mechanics_moduli.png,
docs/figures/mechanics_dos.png.

``--mason``: Princen droplets (α = 1, 1.25, 1.5) from p̂ = 1e-4 to 0.3: G(φ) and Π(φ) in units
of σ/⟨R⟩ against Mason, Bibette & Weitz (PRL 75, 2051, 1995): G ∝ φ(φ − φ_c) with φ_c ≈ 0.635 and
Π ≈ G. Fits G/φ = A (φ − φ_c)^β with φ_c from Π → 0; which α gives β = 1 (a linear rise).
docs/figures/mechanics_mason.png.

``--timing``: time and peak memory of ``elastic_constants`` (sparse path) at N = 2000 and
16 000 (p̂ = 1e-3), each in its own subprocess (peak RSS of the process: Python, JAX, the
packing, the factorisation).

    python benchmarks/mechanics_scaling.py --moduli --mason --timing
    python benchmarks/mechanics_scaling.py --replot
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from machine import describe, results_file, results_option, results_path, save_figure

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("mechanics.json")     # main() sets it from --results
MODES: dict = {}
FIGURES = ROOT / "docs" / "figures"
SIGMA = 9.8e-3                 # N/m; ⟨R⟩ = 1 µm: p̂ = Π / 9800 Pa
LAWS = {"harmonic": {"material.law": "soft_sphere", "material.exponent": 2.0},
        "hertz": {"material.law": "soft_sphere", "material.exponent": 2.5},
        "princen": {"material.alpha": 1.0},
        "princen_1.5": {"material.alpha": 1.5}}
EXPECTED = {"harmonic": (0.5, 0.0), "hertz": (2 / 3, 1 / 3), "princen": (0.5, 0.0),
            "princen_1.5": (2 / 3, 1 / 3)}   # (g, b)
PRESSURES = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1)
FIT_MAX = 1e-3                 # power laws fitted over p̂ = 1e-5 ... 1e-3 (near jamming)
OMEGA_FIT_MAX = 1e-2           # ω* against Δz up to p̂ = 1e-2 (Δz ≈ 3; at 0.1, Δz ≈ 9, no plateau)
SIZES = ((256, 6), (1024, 3), (2048, 6))  # (N, seeds); spectra (ω*) only up to N = 1024
MASON_ALPHAS = (1.0, 1.25, 1.5)
MASON_PRESSURES = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3)
MASON_N, MASON_SEEDS = 512, 3


def _scene(over, n, p_hat, seed):
    import jamjax

    return jamjax.load_scene("bidisperse", {
        "particles.n": n, "state.pressure_Pa": p_hat * SIGMA / 1e-6, "run.seed": seed,
        "run.backend": "numba", "run.max_steps": 3_000_000, **over})


def _measure(over, n, p_hat, seed, dos=False):
    import warnings

    import jamjax
    import jamjax.observables as obs
    from jamjax import mechanics as M

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        p = jamjax.jam(_scene(over, n, p_hat, seed), progress=False)
        t_jam = time.perf_counter() - t0
    t0 = time.perf_counter()
    iso = M.isotropic_moduli(M.elastic_constants(p))
    t_c = time.perf_counter() - t0
    row = {"n": n, "p_hat": p_hat, "seed": seed, "converged": bool(p.converged),
           "steps": int(p.steps), "pressure": obs.pressure(p), "phi": obs.volume_fraction(p),
           "Z": obs.coordination(p), "rattlers": int(obs.rattlers(p).sum()),
           "B": iso.bulk, "G": iso.shear, "jam_s": t_jam, "C_s": t_c}
    if dos:
        md = M.modes(p, method="dense")
        w = md.frequencies
        row.update(omega_star=M.onset_frequency(w), n_zero_modes=md.n_zero_modes,
                   dos=np.histogram(w, 40, range=(0, float(w.max())))[0].tolist(),
                   omega_max=float(w.max()))
        MODES[f"{n}_{p_hat:g}_{seed}"] = w.astype(np.float32)
    return row


def _modes_file():
    """The harmonic spectra, beside the results JSON (mechanics_modes.npz)."""
    return RESULTS.with_name("mechanics_modes.npz")


def _load():
    return json.loads(RESULTS.read_text()) if RESULTS.exists() else {}


def _save(data):
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")
    if MODES:
        modes = _modes_file()
        old = dict(np.load(modes)) if modes.exists() else {}
        np.savez_compressed(modes, **{**old, **MODES})


def _fit(x, y):
    """Slope, its standard error and intercept of log y against log x."""
    lx, ly = np.log(np.asarray(x)), np.log(np.asarray(y))
    A = np.stack([lx, np.ones_like(lx)], 1)
    coef, res, *_ = np.linalg.lstsq(A, ly, rcond=None)
    dof = max(len(lx) - 2, 1)
    s2 = float(np.sum((ly - A @ coef) ** 2)) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    return float(coef[0]), float(np.sqrt(cov[0, 0])), float(coef[1])


def _fill(data, out, points, fields, measure, line):
    """Measure every point (a dict) whose ``fields`` no row of ``out`` has yet, saving as it
    goes (a killed run resumes where it stopped)."""
    done = {tuple(r[f] for f in fields) for r in out}
    for pt in points:
        if tuple(pt[f] for f in fields) in done:
            continue
        r = {**measure(pt), **pt}
        out.append(r)
        print(line(r), flush=True)
        _save(data)


def run_moduli(data):
    rows = data.setdefault("moduli", {})
    for name, over in LAWS.items():
        points = [{"n": n, "p_hat": p, "seed": s} for n, seeds in SIZES for p in PRESSURES
                  for s in range(seeds)]
        _fill(data, rows.setdefault(name, []), points, ("n", "p_hat", "seed"),
              lambda pt: _measure(over, pt["n"], pt["p_hat"], pt["seed"],
                                  dos=name == "harmonic" and pt["n"] <= 1024),
              lambda r: (f"{name:12s} N={r['n']:5d} p={r['p_hat']:.0e} seed={r['seed']} "
                         f"steps={r['steps']:7d} phi={r['phi']:.4f} Z={r['Z']:.3f} "
                         f"B={r['B']:.4g} G={r['G']:.4g} ({r['jam_s']:.1f} s + {r['C_s']:.2f} s)"))
    data["moduli_fits"] = moduli_fits(data)
    data["moduli_machine"] = describe("one process")
    _save(data)


def moduli_fits(data):
    """Power laws near jamming (p̂ ≤ FIT_MAX) over the packings stable to shear (G > 0; the
    others, small packings jammed at isotropic pressure that shear would unjam, are counted)."""
    fits = {}
    for name, out in data.get("moduli", {}).items():
        near = [r for r in out if r["converged"] and r["p_hat"] <= FIT_MAX]
        sel = [r for r in near if r["G"] > 0]
        if len(sel) < 3:
            continue
        p = [r["pressure"] for r in sel]
        g, g_err, _ = _fit(p, [r["G"] for r in sel])
        b, b_err, _ = _fit(p, [r["B"] for r in sel])
        fits[name] = {"g": g, "g_err": g_err, "b": b, "b_err": b_err,
                      "g_expected": EXPECTED[name][0], "b_expected": EXPECTED[name][1],
                      "n_packings": len(sel), "n_unstable_to_shear": len(near) - len(sel),
                      "p_hat_max": FIT_MAX}
    spectra = dict(np.load(_modes_file())) if _modes_file().exists() else {}
    from jamjax.mechanics import onset_frequency

    for r in data.get("moduli", {}).get("harmonic", []):
        key = f"{r['n']}_{r['p_hat']:g}_{r['seed']}"
        if key in spectra:
            r["omega_star"] = onset_frequency(spectra[key])
    harm = [r for r in data.get("moduli", {}).get("harmonic", [])
            if r["converged"] and np.isfinite(r.get("omega_star", np.nan)) and r["Z"] > 6
            and r["p_hat"] <= OMEGA_FIT_MAX]
    if len(harm) >= 3:
        s, s_err, _ = _fit([r["Z"] - 6 for r in harm], [r["omega_star"] for r in harm])
        fits["omega_star_vs_dz"] = {"slope": s, "slope_err": s_err, "n_packings": len(harm),
                                    "p_hat_max": OMEGA_FIT_MAX}
    return fits


def run_mason(data):
    points = [{"alpha": a, "p_hat": p, "seed": s} for a in MASON_ALPHAS for p in MASON_PRESSURES
              for s in range(MASON_SEEDS)]
    _fill(data, data.setdefault("mason", []), points, ("alpha", "p_hat", "seed"),
          lambda pt: _measure({"material.alpha": pt["alpha"]}, MASON_N, pt["p_hat"], pt["seed"]),
          lambda r: (f"mason alpha={r['alpha']} p={r['p_hat']:.0e} seed={r['seed']} "
                     f"phi={r['phi']:.4f} G={r['G']:.4g} P={r['pressure']:.4g}"))
    data["mason_fits"] = mason_fits(data)
    data["mason_machine"] = describe("one process")
    _save(data)


def mason_fits(data):
    """Per α and seed: φ_c and the exponent of Π = c (φ − φ_c)^e near jamming (p̂ ≤ 1e-2),
    fitted by scanning φ_c (least squares in log Π); then G/φ = A (φ − φ_c)^β over every
    pressure with that φ_c; A₁ of Mason et al.'s linear form G = A₁ φ (φ − 0.635) by least squares; and G/Π
    (median over all, and over p̂ ≥ 3e-2, where Mason et al. found G ≈ Π)."""
    fits = {}
    rows = data.get("mason", [])
    for alpha in sorted({r["alpha"] for r in rows}):
        sel = [r for r in rows if r["alpha"] == alpha and r["converged"] and r["G"] > 0]
        phi = np.array([r["phi"] for r in sel])
        P = np.array([r["pressure"] for r in sel])
        G = np.array([r["G"] for r in sel])
        seed = np.array([r["seed"] for r in sel])
        near = np.array([r["p_hat"] <= 1e-2 for r in sel])
        high = np.array([r["p_hat"] >= 3e-2 for r in sel])
        # φ_J differs from seed to seed by more than φ − φ_J at the lowest pressures: one φ_c
        # per seed (the random start and the continuation make the same packing family)
        pc = np.zeros_like(phi)
        exps = []
        for s in np.unique(seed):
            m = (seed == s) & near
            best = None
            for c_ in np.linspace(phi[m].min() - 0.02, phi[m].min() - 1e-6, 800):
                e, _, c = _fit(phi[m] - c_, P[m])
                res = np.sum((np.log(P[m]) - (c + e * np.log(phi[m] - c_))) ** 2)
                if best is None or res < best[0]:
                    best = (res, c_, e)
            pc[seed == s] = best[1]
            exps.append(best[2])
        e = float(np.mean(exps))
        beta, beta_err, lnA = _fit(phi - pc, G / phi)
        pc_seeds = sorted(set(pc.tolist()))
        x = phi * (phi - 0.635)
        ok = x > 0
        A1 = float(np.sum(G[ok] * x[ok]) / np.sum(x[ok] ** 2))
        fits[str(alpha)] = {"phi_c": float(np.mean(pc_seeds)), "phi_c_seeds": pc_seeds,
                            "pressure_exponent": e, "pressure_exponents": exps, "beta": beta,
                            "beta_err": beta_err, "A": float(np.exp(lnA)), "A_linear": A1,
                            "G_over_P_median": float(np.median(G / P)),
                            "G_over_P_high": float(np.median(G[high] / P[high])),
                            "phi_max": float(phi.max())}
    return fits


_TIMING = r'''
import json, resource, sys, time, warnings
import jamjax
from jamjax import mechanics as M
n = int(sys.argv[1])
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    sc = jamjax.load_scene("bidisperse", {"particles.n": n, "state.pressure_Pa": 9.8,
                                          "run.backend": "numba", "run.max_steps": 5000000})
    t0 = time.perf_counter()
    p = jamjax.jam(sc, progress=False)
    t_jam = time.perf_counter() - t0
M.elastic_constants(jamjax.packing_from_positions([[0.0, 0, 0], [1.5, 0, 0], [0, 1.5, 0],
                    [0, 0, 1.5]], 1.0, 20.0))            # compile the contact blocks
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
times = []
for _ in range(3):
    t0 = time.perf_counter()
    C = M.elastic_constants(p, method="sparse")
    times.append(time.perf_counter() - t0)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
iso = M.isotropic_moduli(C)
print(json.dumps({"n": n, "converged": bool(p.converged), "jam_s": t_jam, "steps": int(p.steps),
                  "times_s": times, "rss_before_MiB": before / 1024, "rss_peak_MiB": peak / 1024,
                  "n_dof": 3 * n, "n_contacts": int(p.contacts.n), "B": iso.bulk, "G": iso.shear}))
'''


def run_timing(data, sizes=(2000, 16000)):
    out = data.setdefault("timing", {})
    for n in sizes:
        proc = subprocess.run([sys.executable, "-c", _TIMING, str(n)], capture_output=True,
                              text=True, check=True, cwd=ROOT)
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["machine"] = describe("one process")
        out[str(n)] = row
        print(f"elastic_constants N={n}: median {np.median(row['times_s']):.2f} s of "
              f"{row['times_s']}, peak RSS {row['rss_peak_MiB']:.0f} MiB "
              f"(+{row['rss_peak_MiB'] - row['rss_before_MiB']:.0f} over the jammed process)",
              flush=True)
        _save(data)


def plot(data):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    machine = data.get("moduli_machine", describe())
    if data.get("moduli"):
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
        fits = data.get("moduli_fits", {})
        for (name, rows), colour in zip(data["moduli"].items(), ["C0", "C1", "C2", "C3"]):
            rows = [r for r in rows if r["converged"]]
            p = np.array([r["pressure"] for r in rows])
            for ax, key in ((axes[0], "G"), (axes[1], "B")):
                y = np.array([r[key] for r in rows])
                ax.loglog(p[y > 0], y[y > 0], "o", ms=3, color=colour, alpha=0.6)
            f = fits.get(name)
            if f:
                label = (f"{name}: G ∝ p^{f['g']:.3f}±{f['g_err']:.3f}, "
                         f"B ∝ p^{f['b']:.3f}±{f['b_err']:.3f}")
                xs = np.geomspace(p.min(), FIT_MAX, 20)
                for ax, key, e in ((axes[0], "G", f["g"]), (axes[1], "B", f["b"])):
                    lo = [r for r in rows if r["p_hat"] <= FIT_MAX and r["G"] > 0]
                    c = np.exp(np.mean(np.log([r[key] for r in lo])
                                       - e * np.log([r["pressure"] for r in lo])))
                    ax.loglog(xs, c * xs**e, "-", color=colour, lw=1,
                              label=label if key == "G" else None)
        axes[0].set_ylabel("G (reduced)")
        axes[1].set_ylabel("B (reduced)")
        for ax in axes[:2]:
            ax.set_xlabel("p̂ (virial pressure, reduced)")
        axes[0].legend(fontsize=7, frameon=False)
        harm = [r for r in data["moduli"].get("harmonic", [])
                if r["converged"] and np.isfinite(r.get("omega_star", np.nan))
                and r["p_hat"] <= OMEGA_FIT_MAX]
        if harm:
            dz = np.array([r["Z"] - 6 for r in harm])
            ws = np.array([r["omega_star"] for r in harm])
            axes[2].loglog(dz, ws, "o", ms=4, color="C0")
            f = fits.get("omega_star_vs_dz")
            if f:
                xs = np.geomspace(dz[dz > 0].min(), dz.max(), 20)
                c = np.exp(np.mean(np.log(ws[dz > 0]) - f["slope"] * np.log(dz[dz > 0])))
                axes[2].loglog(xs, c * xs ** f["slope"], "-", color="C0",
                               label=f"ω* ∝ Δz^{f['slope']:.2f}±{f['slope_err']:.2f}")
                axes[2].legend(frameon=False)
            axes[2].set_xlabel("Δz = Z − 6 (no rattlers)")
            axes[2].set_ylabel("ω* (reduced)")
            axes[2].set_title("harmonic soft spheres: onset of the DOS plateau", fontsize=9)
        save_figure(fig, FIGURES / "mechanics_moduli.png",
                    f"moduli against pressure, bidisperse N = 256, 1024, 2048 ({machine})")
        if harm:
            fig, ax = plt.subplots(figsize=(6, 4.5))
            for p_hat, colour in zip(PRESSURES, plt.cm.viridis(np.linspace(0, 0.9, 5))):
                rs = [r for r in harm if r["p_hat"] == p_hat and r["n"] == 1024]
                if not rs:
                    continue
                hist = np.mean([np.asarray(r["dos"]) / (np.sum(r["dos"]) * r["omega_max"] / 40)
                                for r in rs], axis=0)
                w = (np.arange(40) + 0.5) * np.mean([r["omega_max"] for r in rs]) / 40
                ax.plot(w, hist, "-", color=colour, label=f"p̂ = {p_hat:g}")
            ax.set_xlabel("ω (reduced)")
            ax.set_ylabel("D(ω)")
            ax.legend(frameon=False)
            save_figure(fig, FIGURES / "mechanics_dos.png",
                        f"density of states, harmonic soft spheres, N = 1024 ({machine})")
    if data.get("mason"):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
        fits = data.get("mason_fits", {})
        phis = np.linspace(0.635, 0.95, 50)
        for alpha, colour in zip(MASON_ALPHAS, ["C2", "C1", "C3"]):
            rows = [r for r in data["mason"] if r["alpha"] == alpha and r["converged"]]
            if not rows:
                continue
            phi = np.array([r["phi"] for r in rows])
            f = fits.get(str(alpha), {})
            axes[0].plot(phi, [r["G"] for r in rows], "o", ms=4, color=colour,
                         label=f"α = {alpha:g}: G/φ ∝ (φ − {f.get('phi_c', 0):.3f})^"
                               f"{f.get('beta', 0):.2f}±{f.get('beta_err', 0):.2f}")
            axes[1].plot(phi, [r["pressure"] for r in rows], "s", ms=4, color=colour,
                         label=f"α = {alpha:g}: Π ∝ (φ − φ_c)^{f.get('pressure_exponent', 0):.2f}")
            if f:
                axes[0].plot(phis, f["A_linear"] * phis * (phis - 0.635), ":", color=colour, lw=1)
        for ax, what in ((axes[0], "G (σ/⟨R⟩)"), (axes[1], "Π (σ/⟨R⟩)")):
            ax.set_xlabel("φ")
            ax.set_ylabel(what)
            ax.legend(fontsize=8, frameon=False)
        axes[0].set_title("dotted: Mason et al.'s form A φ (φ − 0.635), A fitted", fontsize=9)
        save_figure(fig, FIGURES / "mechanics_mason.png",
                    f"Princen droplets, bidisperse N = {MASON_N} "
                    f"({data.get('mason_machine', describe())})")


def table(data) -> str:
    """The markdown tables of docs/mechanics.md."""
    lines = []
    if data.get("moduli"):
        lines += ["| law | p̂ | N | φ | Z | B | G | G/B | unstable to shear |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name, rows in data["moduli"].items():
            for n, _ in SIZES:
                for p_hat in PRESSURES:
                    rs = [r for r in rows if r["n"] == n and r["p_hat"] == p_hat and r["converged"]]
                    if not rs:
                        continue
                    med = {k: float(np.median([r[k] for r in rs])) for k in ("phi", "Z", "B", "G")}
                    bad = sum(r["G"] <= 0 for r in rs)
                    lines.append(f"| {name} | {p_hat:g} | {n} | {med['phi']:.4f} | {med['Z']:.3f} | "
                                 f"{med['B']:.4g} | {med['G']:.4g} | {med['G'] / med['B']:.3g} | "
                                 f"{bad} of {len(rs)} |")
        lines += ["", "| law | G ∝ p̂^g | expected g | B ∝ p̂^b | expected b | packings (G > 0) |",
                  "|---|---|---|---|---|---|"]
        for name, f in data.get("moduli_fits", {}).items():
            if name == "omega_star_vs_dz":
                continue
            lines.append(f"| {name} | {f['g']:.3f} ± {f['g_err']:.3f} | {f['g_expected']:.3f} | "
                         f"{f['b']:.3f} ± {f['b_err']:.3f} | {f['b_expected']:.3f} | "
                         f"{f['n_packings']} (+{f['n_unstable_to_shear']} with G ≤ 0) |")
        f = data.get("moduli_fits", {}).get("omega_star_vs_dz")
        if f:
            lines.append(f"\nω* ∝ Δz^s: s = {f['slope']:.3f} ± {f['slope_err']:.3f} "
                         f"({f['n_packings']} harmonic packings)")
    if data.get("mason_fits"):
        lines += ["", "| α | φ_c (Π → 0) | Π ∝ (φ − φ_c)^e, p̂ ≤ 1e-2 | G/φ ∝ (φ − φ_c)^β | "
                  "A₁ in G = A₁ φ (φ − 0.635) | G/Π (p̂ ≥ 0.03) | φ max |",
                  "|---|---|---|---|---|---|---|"]
        for alpha, f in data["mason_fits"].items():
            lines.append(f"| {alpha} | {f['phi_c']:.4f} | {f['pressure_exponent']:.3f} | "
                         f"{f['beta']:.3f} ± {f['beta_err']:.3f} | {f['A_linear']:.3f} | "
                         f"{f['G_over_P_high']:.2f} | {f['phi_max']:.3f} |")
    if data.get("timing"):
        lines += ["", "| N | droplets' dof | contacts | elastic_constants (median of 3) | "
                  "peak RSS | over the jammed process |", "|---|---|---|---|---|---|"]
        for n, r in data["timing"].items():
            lines.append(f"| {n} | {r['n_dof']} | {r['n_contacts']} | "
                         f"{np.median(r['times_s']):.2f} s | {r['rss_peak_MiB']:.0f} MiB | "
                         f"+{r['rss_peak_MiB'] - r['rss_before_MiB']:.0f} MiB |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--moduli", action="store_true")
    ap.add_argument("--mason", action="store_true")
    ap.add_argument("--timing", action="store_true")
    ap.add_argument("--replot", action="store_true")
    results_option(ap, "mechanics.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "mechanics.json", read=args.replot)
    data = _load()
    if args.moduli:
        run_moduli(data)
    if args.mason:
        run_mason(data)
    if args.timing:
        run_timing(data)
    if data.get("moduli"):
        data["moduli_fits"] = moduli_fits(data)
    if data.get("mason"):
        data["mason_fits"] = mason_fits(data)
    _save(data)
    print(table(data))
    plot(data)


if __name__ == "__main__":
    main()
