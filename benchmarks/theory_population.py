"""How good is the paper's claim P(f) ∝ f^{1/(N−2)} e^{−f/p}?  Population dynamics, N = 4..8.

Solves the mean-field fixed point f = Σ_{i<N} λ_i² f_i (λ_i ~ U[0,1], mean renormalised
to 1) with `jamjax.theory.population_dynamics` for several seeds, fits the paper's
Gamma family by maximum likelihood and compares with the claim n = 1/(N − 2) and with
the exact results derived in `jamjax.theory` (variance 4/(5N − 14), small-f exponent
(N − 3)/2, only N = 4 a Gamma law).

    python benchmarks/theory_population.py [--population 1000000] [--seeds 3]

Defaults take ~10 min on a 2-core CPU (M = 1e6, 3 seeds; --population 100000 ~20 s).

Writes benchmarks/results/theory_population.json and docs/figures/theory_population.png.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jamjax import theory  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "theory_population.json"
FIGURE = ROOT / "docs" / "figures" / "theory_population.png"
CONTACTS = (4, 5, 6, 7, 8)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} CPUs, {platform.system()}, jax {jax.__version__} on {jax.default_backend()}"


def run_one(N: int, seed: int, args) -> tuple[dict, np.ndarray]:
    start = time.perf_counter()
    res = theory.population_dynamics(
        jax.random.key(seed), N, args.population, args.sweeps, args.burn_in, record=args.record
    )
    res = jax.block_until_ready(res)
    wall = time.perf_counter() - start
    pop, pooled = np.asarray(res.population), np.asarray(res.samples)
    fit = theory.effective_n(pop)
    tail = theory.tail_slope(pop)
    n0, n0_err = theory.small_f_exponent(pooled, args.n_smallest)
    factors = np.asarray(res.mean_factor)[args.burn_in :]
    row = {
        "seed": seed,
        "n": fit.n,
        "n_err": fit.n_err,
        "scale": fit.scale,
        "ks_distance": fit.ks_distance,
        "tail_slope": tail.slope,
        "tail_slope_err": tail.slope_err,
        "small_f_n0": n0,
        "small_f_n0_err": n0_err,
        "variance": float(pop.var()),
        "mean_factor": float(factors.mean()),
        "wall_s": wall,
    }
    return row, pooled


def summarise(N: int, rows: list[dict], M: int) -> dict:
    col = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    return {
        "N": N,
        "paper_claim_n": float(theory.paper_claim_n(N)),
        "n": float(col("n").mean()),
        "n_err": float(col("n_err").mean()),
        "n_seed_sd": float(col("n").std(ddof=1)) if len(rows) > 1 else float("nan"),
        "exact_moment_n": float(theory.exact_moment_n(N)),
        "variance": float(col("variance").mean()),
        "exact_variance": float(theory.exact_variance(N)),
        "ks_distance": float(col("ks_distance").mean()),
        "ks_noise_floor": 0.87 / np.sqrt(M),
        "tail_slope": float(col("tail_slope").mean()),
        "tail_slope_seed_sd": float(col("tail_slope").std(ddof=1)) if len(rows) > 1 else float("nan"),
        "small_f_n0": float(col("small_f_n0").mean()),
        "small_f_n0_err": float(col("small_f_n0_err").mean() / np.sqrt(len(rows))),
        "exact_small_f_n0": float(theory.exact_small_f_exponent(N)),
        "exact_tail_stretch": float(theory.exact_tail_stretch(N)),
        "mean_factor": float(col("mean_factor").mean()),
        "exact_mean_factor": (N - 1) / 3,
        "wall_s_per_seed": float(col("wall_s").mean()),
        "seeds": rows,
    }


def print_table(summary: list[dict], args) -> None:
    print(f"# theory population dynamics — {machine()}")
    print(f"# M = {args.population:.0e}, {args.sweeps} sweeps ({args.burn_in} burn-in), "
          f"{args.seeds} seeds; n ± Fisher error, [seed sd]; KS floor 0.87/√M = {0.87 / np.sqrt(args.population):.4f}")
    head = (f"{'N':>2} {'claim n':>8} {'measured n (MLE)':>24} {'(5N-18)/4':>9} {'var':>7} {'4/(5N-14)':>9} "
            f"{'KS dist':>8} {'tail slope':>10} {'small-f n0':>15} {'(N-3)/2':>7} {'s/seed':>6}")
    print(head)
    for s in summary:
        measured = f"{s['n']:.4f} ± {s['n_err']:.4f} [{s['n_seed_sd']:.4f}]"
        small = f"{s['small_f_n0']:.3f} ± {s['small_f_n0_err']:.3f}"
        print(f"{s['N']:>2} {s['paper_claim_n']:>8.4f} {measured:>24} {s['exact_moment_n']:>9.3f} "
              f"{s['variance']:>7.4f} {s['exact_variance']:>9.4f} {s['ks_distance']:>8.4f} "
              f"{s['tail_slope']:>10.3f} {small:>15} {s['exact_small_f_n0']:>7.2f} {s['wall_s_per_seed']:>6.1f}")


def plot(summary: list[dict], pooled: dict[int, np.ndarray]) -> None:
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5))
    bins = np.linspace(0.0, 6.0, 121)
    centres = 0.5 * (bins[1:] + bins[:-1])
    f = np.linspace(1e-3, 6.0, 600)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(summary)))
    for i, (s, c) in enumerate(zip(summary, colours)):
        offset = 10.0 ** (-i)  # shift each N down a decade so the curves do not overlap
        hist, _ = np.histogram(pooled[s["N"]], bins=bins, density=True)
        keep = hist > 0
        left.semilogy(centres[keep], offset * hist[keep], "o", ms=2.5, color=c, label=f"N = {s['N']}")
        left.semilogy(f, offset * np.asarray(theory.gamma_law(f, s["n"])), "-", color=c, lw=1)
        left.semilogy(f, offset * np.asarray(theory.gamma_law(f, s["paper_claim_n"])), "--", color=c, lw=1)
    left.set_ylim(1e-9, 10)
    left.set_xlabel("f / f̄")
    left.set_ylabel("P(f)  (shifted down 10× per N)")
    left.set_title("population dynamics (dots), MLE Gamma fit (solid),\n paper's n = 1/(N−2) (dashed)")
    left.legend(fontsize=8)

    Ns = np.array([s["N"] for s in summary])
    err = np.array([max(s["n_err"], s["n_seed_sd"]) for s in summary])
    right.errorbar(Ns, [s["n"] for s in summary], yerr=err, fmt="o", color="k", label="measured n (Gamma MLE)")
    right.errorbar(Ns, [s["small_f_n0"] for s in summary], yerr=[s["small_f_n0_err"] for s in summary],
                   fmt="s", mfc="none", color="C1", label="measured small-f exponent (Hill)")
    Nc = np.linspace(3.2, 8.5, 200)
    right.plot(Nc, 1.0 / (Nc - 2.0), "--", color="C3", label="paper's claim 1/(N−2)")
    right.plot(Nc, (5 * Nc - 18) / 4, ":", color="C0", label="exact moment-matched (5N−18)/4")
    right.plot(Nc, (Nc - 3) / 2, "-.", color="C1", label="exact small-f exponent (N−3)/2")
    right.set_xlabel("N (contacts)")
    right.set_ylabel("n")
    right.set_title("fit exponent n vs N")
    right.legend(fontsize=8)
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    tmp = FIGURE.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=130)
    os.replace(tmp, FIGURE)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--population", type=int, default=1_000_000)
    parser.add_argument("--sweeps", type=int, default=150)
    parser.add_argument("--burn-in", type=int, default=50)
    parser.add_argument("--record", type=int, default=20_000, help="members pooled per post-burn-in sweep")
    parser.add_argument("--n-smallest", type=int, default=2_000, help="order statistics for the small-f fit")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()

    summary, pooled = [], {}
    for N in CONTACTS:
        rows = []
        for seed in range(args.seeds):
            row, samples = run_one(N, seed, args)
            rows.append(row)
            pooled.setdefault(N, samples)  # the first seed's pooled samples, for the plot
        summary.append(summarise(N, rows, args.population))
    print_table(summary, args)

    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    payload = {"machine": machine(), "parameters": vars(args), "results": summary}
    tmp = RESULTS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2))
    os.replace(tmp, RESULTS)
    plot(summary, pooled)
    print(f"wrote {RESULTS.relative_to(ROOT)} and {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
