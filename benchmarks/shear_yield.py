"""The yield stress of Princen droplets under athermal quasistatic shear, against the osmotic
pressure, for α = 1 and 1.5, beside the emulsion rheology it models (Mason, Bibette & Weitz,
J. Colloid Interface Sci. 179, 439 (1996)).

Bidisperse packings (radii 1.05 / 0.95 ⟨R⟩, 3D, N droplets) are jammed by the default protocol
at p̂ = Π⟨R⟩/σ = 1e-4 … 0.1, then sheared by ``jamjax.shear`` at fixed volume (the emulsion's φ is
fixed in a rheometer) to γ = 0.4 in steps of 0.002. Per packing: the initial slope G (a probe
step; ``mechanics.simple_shear_modulus`` agrees), the yield stress τ_y = mean τ over the flow
(γ ≥ 0.2), the mean pressure P_flow there (at fixed volume the pressure moves under shear), the
macroscopic friction μ = τ_y / P_flow, the yield strain γ_y = τ_y / G, and the plastic events.
φ_c per α from Π = c (φ − φ_c)^e over the jammed packings at p̂ ≤ 1e-2.

Rows go to benchmarks/results/<machine>/shear_yield.json as they are made (a killed run resumes);
the figure to docs/figures/shear_yield.png.

    nice -n 5 python benchmarks/shear_yield.py > /tmp/yield.log 2>&1
    python benchmarks/shear_yield.py --replot
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from machine import FIGURES, describe, load_rows, results_file, rows_main, save_figure, save_rows

NAME = "shear_yield.json"
ALPHAS = (1.0, 1.5)
PRESSURES = (1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1)
N, SEEDS = 256, 3
STRAIN, STEPS, FLOW = 0.4, 200, 0.2
SIGMA = 9.8e-3                  # N/m; ⟨R⟩ = 1 µm: p̂ = Π / 9800 Pa


def _key(r):
    return (r["alpha"], r["p_hat"], r["n"], r["seed"])


def _measure(alpha, p_hat, n, seed) -> dict:
    import warnings

    import jamjax
    import jamjax.observables as obs
    from jamjax import aqs

    scene = jamjax.load_scene("bidisperse", {
        "particles.n": n, "material.alpha": alpha, "state.pressure_Pa": p_hat * SIGMA / 1e-6,
        "run.seed": seed, "run.max_steps": 3_000_000})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        p = jamjax.jam(scene, progress=False)
        jam_s = time.perf_counter() - t0
        r = aqs.shear(p, aqs.strain_path(STRAIN, STEPS), progress=False)
    tau_y, tau_err, n_flow = r.flow(FLOW)
    flow = r.strain >= FLOW
    P_flow = float(np.mean(r.pressure[flow]))
    drops = [e.stress_drop for e in r.events]
    return dict(alpha=alpha, p_hat=p_hat, n=n, seed=seed, converged=bool(p.converged),
                phi=obs.volume_fraction(p), pressure=float(obs.pressure(p)), jam_s=jam_s,
                shear_s=r.wall_s, jam_backend=p.backend, shear_backend=r.backend,
                G=r.shear_modulus, G_predicted=r.shear_modulus_predicted,
                tau_y=tau_y, tau_y_err=tau_err, P_flow=P_flow,
                mu=tau_y / P_flow if P_flow > 0 else float("nan"),
                gamma_y=tau_y / r.shear_modulus if r.shear_modulus > 0 else float("nan"),
                n_events=len(drops), mean_drop=float(np.mean(drops)) if drops else 0.0,
                steps_converged=int(np.sum(r.converged[1:])),
                unjammed_steps=int(np.sum(r.pressure[1:] <= 0)),
                tau=r.shear_stress.tolist(), P=r.pressure.tolist())



def run(args) -> None:
    path = results_file(args, NAME)
    rows = load_rows(path)
    done = {_key(r) for r in rows}
    t0 = time.perf_counter()
    for alpha in ALPHAS:
        for p_hat in PRESSURES:
            for seed in range(args.seeds):
                if (alpha, p_hat, args.n, seed) in done:
                    continue
                row = _measure(alpha, p_hat, args.n, seed)
                rows.append(row)
                save_rows(path, rows)
                print(f"alpha={alpha} p^={p_hat:.0e} seed={seed}: phi={row['phi']:.4f} "
                      f"G={row['G']:.4g} (mechanics {row['G_predicted']:.4g}) tau_y="
                      f"{row['tau_y']:.4g} P_flow={row['P_flow']:.4g} mu={row['mu']:.3f} "
                      f"events={row['n_events']} ({time.perf_counter() - t0:.0f} s)", flush=True)


def phi_c(rows, alpha, seed) -> float:
    """φ_c of one seed's packings: Π = c (φ − φ_c)^α over p̂ ≤ 1e-2 (the exponent that of the
    contact law, Π ∝ δ^α; least squares in log Π on a grid of φ_c). φ_J differs between seeds
    by more than φ − φ_J at the lowest pressures, so each seed gets its own."""
    sel = [r for r in rows if r["alpha"] == alpha and r["seed"] == seed and r["p_hat"] <= 1e-2]
    phi = np.array([r["phi"] for r in sel])
    logP = np.log([r["pressure"] for r in sel])
    best = (np.inf, float("nan"))
    for pc in np.linspace(phi.min() - 0.02, phi.min() - 1e-6, 20001):
        x = alpha * np.log(phi - pc)
        res = float(np.sum((logP - x - np.mean(logP - x)) ** 2))
        if res < best[0]:
            best = (res, pc)
    return best[1]


def _dphi(rows, r) -> float:
    return r["phi"] - phi_c(rows, r["alpha"], r["seed"])


def table(rows) -> list[dict]:
    out = []
    rows = [dict(r, dphi=_dphi(rows, r)) for r in rows]
    for alpha in sorted({r["alpha"] for r in rows}):
        pcs = [phi_c(rows, alpha, s) for s in sorted({r["seed"] for r in rows})]
        for p_hat in sorted({r["p_hat"] for r in rows if r["alpha"] == alpha}):
            rs = [r for r in rows if r["alpha"] == alpha and r["p_hat"] == p_hat]

            def mean(k, rs=rs):
                v = np.array([r[k] for r in rs], float)
                v = v[np.isfinite(v)]
                return (float(np.mean(v)), float(np.std(v, ddof=1) / math.sqrt(v.size))
                        if v.size > 1 else float("nan"))
            out.append(dict(alpha=alpha, p_hat=p_hat, packings=len(rs), phi_c=pcs,
                            phi=mean("phi"), dphi=mean("dphi"), tau_y=mean("tau_y"),
                            P_flow=mean("P_flow"),
                            mu=mean("mu"), G=mean("G"), gamma_y=mean("gamma_y"),
                            G_match=max(abs(r["G"] / r["G_predicted"] - 1) for r in rs),
                            events=mean("n_events"), unjammed=sum(r["unjammed_steps"] for r in rs)))
    return out


def print_table(rows) -> None:
    print("| α | Π/(σ/R) | φ | φ − φ_c | G/(σ/R) | τ_y/(σ/R) | P_flow/(σ/R) | μ = τ_y/P_flow | "
          "γ_y = τ_y/G | events | packings |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for t in table(rows):
        print(f"| {t['alpha']:g} | {t['p_hat']:g} | {t['phi'][0]:.4f} | "
              f"{t['dphi'][0]:.4f} | {t['G'][0]:.3g} | {t['tau_y'][0]:.3g} ± "
              f"{t['tau_y'][1]:.2g} | {t['P_flow'][0]:.3g} | {t['mu'][0]:.3f} ± {t['mu'][1]:.3f} | "
              f"{t['gamma_y'][0]:.3g} | {t['events'][0]:.0f} | {t['packings']} |")
    for alpha in sorted({r["alpha"] for r in rows}):
        tab = [t for t in table(rows) if t["alpha"] == alpha and t["p_hat"] >= 1e-3]
        x = np.log([t["dphi"][0] for t in tab])
        b = np.polyfit(x, np.log([t["tau_y"][0] for t in tab]), 1)[0]
        g = np.polyfit(x, np.log([t["gamma_y"][0] for t in tab]), 1)[0]
        q = np.polyfit(np.log([t["p_hat"] for t in tab]), np.log([t["tau_y"][0] for t in tab]),
                       1)[0]
        pcs = ", ".join(f"{v:.4f}" for v in tab[0]["phi_c"])
        print(f"α = {alpha:g}: φ_c = {pcs} (seeds; Π ∝ (φ − φ_c)^α); over p̂ ≥ 1e-3: "
              f"τ_y ∝ (φ − φ_c)^{b:.2f} ∝ Π^{q:.2f}, γ_y ∝ (φ − φ_c)^{g:.2f}")


def plot(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tab = table(rows)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.3))
    colors = {1.0: "#d62728", 1.5: "#1f77b4"}
    for alpha in sorted({t["alpha"] for t in tab}):
        s = [t for t in tab if t["alpha"] == alpha]
        c = colors.get(alpha, "k")
        P = np.array([t["p_hat"] for t in s])
        dphi = np.array([t["dphi"][0] for t in s])
        ty = np.array([t["tau_y"][0] for t in s])
        axes[0].errorbar(P, ty, [t["tau_y"][1] for t in s], fmt="o-", color=c, capsize=2,
                         label=f"α = {alpha:g}: τ_y")
        axes[0].plot(P, [t["G"][0] for t in s], "s--", color=c, mfc="none", label=f"α = {alpha:g}: G")
        axes[1].errorbar(dphi, ty, [t["tau_y"][1] for t in s], fmt="o-", color=c, capsize=2,
                         label=f"α = {alpha:g}")
        axes[2].plot(dphi, [t["gamma_y"][0] for t in s], "o-", color=c, label=f"α = {alpha:g}: γ_y = τ_y/G")
        axes[2].plot(dphi, [t["mu"][0] for t in s], "^:", color=c, mfc="none",
                     label=f"α = {alpha:g}: μ = τ_y/P_flow")
    x = np.geomspace(3e-3, 0.3, 20)
    axes[1].plot(x, 0.5 * x**2, "k:", lw=1, label="∝ (φ − φ_c)² (a guide)")
    axes[0].set(xscale="log", yscale="log", xlabel="Π/(σ/R) at jamming",
                ylabel="stress/(σ/R)", title="yield stress and initial shear modulus")
    axes[1].set(xscale="log", yscale="log", xlabel="φ − φ_c", ylabel="τ_y/(σ/R)",
                title="yield stress against φ − φ_c")
    axes[2].set(xscale="log", yscale="log", xlabel="φ − φ_c", ylabel="strain, friction",
                title="yield strain and μ")
    for ax in axes:
        ax.legend(fontsize=7, frameon=False)
    save_figure(fig, FIGURES / "shear_yield.png",
                f"jamjax AQS yield, N = {tab[0]['packings'] and N}, fixed volume "
                f"({describe('one process')})")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=N)
    ap.add_argument("--seeds", type=int, default=SEEDS)
    rows_main(ap, NAME, run, print_table, plot, argv=argv)


if __name__ == "__main__":
    main()
