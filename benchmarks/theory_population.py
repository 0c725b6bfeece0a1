"""The paper's mean-field law P(f) ∝ f^{1/(N−2)} e^{−f/p} by population dynamics, N = 3..8.

Two maps, both solved with `jamjax.theory.population_dynamics` for several seeds:

* the paper's family f = Σ_{i<N} λ_i^{N−2} f_i (λ_i ~ U[0,1]; Eq. (1) of the paper at
  N = 4), which keeps the mean and whose exact fixed point is the Gamma law of shape
  (N − 1)/(N − 2), i.e. the paper's n = 1/(N − 2) (`weight_exponent=None`, no
  renormalisation; `jamjax.theory` has the proof);
* the λ² variant f ∝ Σ_{i<N} λ_i² f_i with the mean renormalised each sweep
  (`weight_exponent=2`), a different map: Gamma(3/2) only at N = 4, otherwise
  variance 4/(5N − 14), small-f exponent (N − 3)/2, no Gamma law.

For each it fits the paper's Gamma family by maximum likelihood (`theory.effective_n`:
n ± Fisher error, KS distance to the fitted law), and records the variance, the mean
factor per sweep, the tail slope above the mean and the small-f (Hill) exponent.

    python benchmarks/theory_population.py [--population 300000] [--seeds 3]

Defaults: M = 3 × 10⁵ members, 150 sweeps (50 burn-in), 3 seeds per N and map; about
4.5 min on a 2-core CPU (the stored results were made with them; earlier λ²-only runs
used M = 10⁶).  --population 1000000 shrinks the errors by 1.8x and takes ~15 min.

Writes benchmarks/results/<machine>/theory_population.json (``--results``) and
docs/figures/theory_population.png.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import integrate, stats  # noqa: E402

from jamjax import theory  # noqa: E402
from machine import describe, results_file, results_option, results_path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("theory_population.json")     # main() sets it from --results
FIGURE = ROOT / "docs" / "figures" / "theory_population.png"
CONTACTS = (3, 4, 5, 6, 7, 8)
FAMILIES = {"paper_family": None, "lambda2_variant": 2}  # weight_exponent


def run_key(seed: int, N: int, family: str) -> jax.Array:
    """Independent random streams for every (seed, N, map): jax.random.key(seed) alone would
    share the parents' and λ's bits between N (same key, overlapping counters), correlating
    the rows of the table."""
    return jax.random.fold_in(jax.random.key(seed), 10 * N + list(FAMILIES).index(family))


def gamma_tail_slope(k: float) -> float:
    """`theory.tail_slope` of the exact Gamma(k) law (mean 1), by quadrature."""
    law = stats.gamma(k, scale=1.0 / k)
    excess = integrate.quad(lambda f: (f - 1.0) * law.pdf(f), 1.0, np.inf, epsabs=0, epsrel=1e-12)[0]
    return float(law.sf(1.0) / excess)


def run_one(N: int, family: str, seed: int, args) -> tuple[dict, np.ndarray]:
    weight = FAMILIES[family]
    start = time.perf_counter()
    res = theory.population_dynamics(run_key(seed, N, family), N, args.population, args.sweeps, args.burn_in,
                                     record=args.record, weight_exponent=weight)
    res = jax.block_until_ready(res)
    wall = time.perf_counter() - start
    pop, pooled = np.asarray(res.population), np.asarray(res.samples)
    fit = theory.effective_n(pop)
    tail = theory.tail_slope(pop)
    n0, n0_err = theory.small_f_exponent(pooled, args.n_smallest)
    factors = np.asarray(res.mean_factor)[args.burn_in:]
    row = {
        "seed": seed,
        "n": fit.n,
        "n_err": fit.n_err,
        "shape": fit.shape,
        "ks_distance": fit.ks_distance,
        "tail_slope": tail.slope,
        "tail_slope_err": tail.slope_err,
        "small_f_n0": n0,
        "small_f_n0_err": n0_err,
        "variance": float(pop.var() / pop.mean() ** 2),  # Var f / f̄² (the paper family's mean drifts)
        "population_mean": float(pop.mean()),
        "mean_factor": float(factors.mean()),
        "mean_factor_sd": float(factors.std(ddof=1)),
        "wall_s": wall,
    }
    return row, pooled


def summarise(N: int, family: str, rows: list[dict], args) -> dict:
    col = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    sd = lambda k: float(col(k).std(ddof=1)) if len(rows) > 1 else float("nan")  # noqa: E731
    weight = FAMILIES[family]
    a = N - 2 if weight is None else weight
    M, S = args.population, args.sweeps - args.burn_in
    var = float(theory.exact_variance(N, weight_exponent=weight))
    try:
        stretch = float(theory.exact_tail_stretch(N, weight_exponent=weight))
    except ValueError:  # N = 3 with λ²: power-law tail
        stretch = None
    factors = col("mean_factor")
    out = {
        "N": N,
        "weight_exponent": a,
        "renormalised": weight is not None,
        "paper_claim_n": float(theory.paper_claim_n(N)),
        "n": float(col("n").mean()),
        "n_err": float(col("n_err").mean() / np.sqrt(len(rows))),  # of the seed mean
        "n_err_per_seed": float(col("n_err").mean()),
        "n_seed_sd": sd("n"),
        "exact_moment_n": float(theory.exact_moment_n(N, weight_exponent=weight)),
        "variance": float(col("variance").mean()),
        "exact_variance": var,
        "ks_distance": float(col("ks_distance").mean()),
        "ks_distance_max": float(col("ks_distance").max()),
        "ks_noise_floor": 0.87 / np.sqrt(M),
        "ks_critical_1pct": 1.63 / np.sqrt(M),
        "tail_slope": float(col("tail_slope").mean()),
        "tail_slope_seed_sd": sd("tail_slope"),
        "small_f_n0": float(col("small_f_n0").mean()),
        "small_f_n0_err": float(col("small_f_n0_err").mean() / np.sqrt(len(rows))),
        "exact_small_f_n0": float(theory.exact_small_f_exponent(N, weight_exponent=weight)),
        "exact_tail_stretch": stretch,
        "mean_factor": float(factors.mean()),
        "exact_mean_factor": (N - 1) / (a + 1),
        # mean over seeds of S independent factors each: its standard error from the measured sd
        "mean_factor_err": float(col("mean_factor_sd").mean() / np.sqrt(S * len(rows))),
        "wall_s_per_seed": float(col("wall_s").mean()),
        "seeds": rows,
    }
    if weight is None:
        k = (N - 1) / (N - 2)
        out["exact_tail_slope"] = gamma_tail_slope(k)
        # a new member given the old population: a draw from the fixed point, Var f/f̄² = 1/k
        out["exact_mean_factor_sd"] = float(np.sqrt(var / M))
    return out


def print_table(summary: dict, args) -> None:
    M = args.population
    print(f"# theory population dynamics — {describe()}, jax {jax.__version__} on {jax.default_backend()}")
    print(f"# M = {M:.0e}, {args.sweeps} sweeps ({args.burn_in} burn-in), {args.seeds} seeds; n ± error of the "
          f"seed mean [seed sd]; KS: mean over seeds, floor 0.87/√M = {0.87 / np.sqrt(M):.5f}, "
          f"1 % critical 1.63/√M = {1.63 / np.sqrt(M):.5f}")
    print("## paper's family f = Σ λ^{N−2} f_i (no renormalisation)")
    print(f"{'N':>2} {'exact n':>8} {'measured n (MLE)':>26} {'KS dist':>8} {'KS/floor':>8} {'var':>7} "
          f"{'exact':>7} {'mean factor':>20} {'small-f n0':>15} {'tail slope':>10} {'exact':>7} {'s/seed':>6}")
    for s in summary["paper_family"]:
        measured = f"{s['n']:.4f} ± {s['n_err']:.4f} [{s['n_seed_sd']:.4f}]"
        factor = f"{s['mean_factor']:.6f} ± {s['mean_factor_err']:.6f}"
        small = f"{s['small_f_n0']:.3f} ± {s['small_f_n0_err']:.3f}"
        print(f"{s['N']:>2} {s['paper_claim_n']:>8.4f} {measured:>26} {s['ks_distance']:>8.5f} "
              f"{s['ks_distance'] / s['ks_noise_floor']:>8.2f} {s['variance']:>7.4f} {s['exact_variance']:>7.4f} "
              f"{factor:>20} {small:>15} {s['tail_slope']:>10.4f} {s['exact_tail_slope']:>7.4f} "
              f"{s['wall_s_per_seed']:>6.1f}")
    print("## λ² variant f ∝ Σ λ² f_i (mean renormalised)")
    print(f"{'N':>2} {'claim n':>8} {'measured n (MLE)':>26} {'(5N-18)/4':>9} {'KS dist':>8} {'KS/floor':>8} "
          f"{'var':>7} {'4/(5N-14)':>9} {'mean factor':>20} {'(N-1)/3':>7} {'small-f n0':>15} {'(N-3)/2':>7} "
          f"{'s/seed':>6}")
    for s in summary["lambda2_variant"]:
        measured = f"{s['n']:.4f} ± {s['n_err']:.4f} [{s['n_seed_sd']:.4f}]"
        factor = f"{s['mean_factor']:.6f} ± {s['mean_factor_err']:.6f}"
        small = f"{s['small_f_n0']:.3f} ± {s['small_f_n0_err']:.3f}"
        print(f"{s['N']:>2} {s['paper_claim_n']:>8.4f} {measured:>26} {s['exact_moment_n']:>9.3f} "
              f"{s['ks_distance']:>8.5f} {s['ks_distance'] / s['ks_noise_floor']:>8.2f} {s['variance']:>7.4f} "
              f"{s['exact_variance']:>9.4f} {factor:>20} {s['exact_mean_factor']:>7.4f} {small:>15} "
              f"{s['exact_small_f_n0']:>7.2f} {s['wall_s_per_seed']:>6.1f}")


def _densities(ax, rows, pooled, title, exact):
    bins = np.linspace(0.0, 6.0, 121)
    centres = 0.5 * (bins[1:] + bins[:-1])
    f = np.linspace(1e-3, 6.0, 600)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(rows)))
    for i, (s, c) in enumerate(zip(rows, colours)):
        offset = 10.0 ** (-i)  # shift each N down a decade so the curves do not overlap
        hist, _ = np.histogram(pooled[s["N"]], bins=bins, density=True)
        keep = hist > 0
        ax.semilogy(centres[keep], offset * hist[keep], "o", ms=2.5, color=c, label=f"N = {s['N']}")
        if exact:
            ax.semilogy(f, offset * np.asarray(theory.gamma_law(f, s["paper_claim_n"])), "-", color=c, lw=1)
        else:
            ax.semilogy(f, offset * np.asarray(theory.gamma_law(f, s["n"])), "-", color=c, lw=1)
            ax.semilogy(f, offset * np.asarray(theory.gamma_law(f, s["paper_claim_n"])), "--", color=c, lw=1)
    ax.set_ylim(1e-10, 10)
    ax.set_xlabel("f / f̄")
    ax.set_ylabel("P(f)  (shifted down 10× per N)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)


def plot(summary: dict, pooled: dict) -> None:
    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(17, 5.2))
    paper, variant = summary["paper_family"], summary["lambda2_variant"]
    _densities(left, paper, pooled["paper_family"],
               "paper's family f = Σ λ^{N−2} f_i: population (dots),\nexact law n = 1/(N−2) (lines)", True)
    _densities(middle, variant, pooled["lambda2_variant"],
               "λ² variant (mean renormalised): population (dots),\nMLE Gamma fit (solid), n = 1/(N−2) (dashed)", False)

    Nc = np.linspace(2.8, 8.5, 200)
    err = lambda rows: [max(s["n_err"], s["n_seed_sd"] / np.sqrt(len(s["seeds"]))) for s in rows]  # noqa: E731
    right.plot(Nc, 1.0 / (Nc - 2.0), "-", color="C3", lw=1.5, label="paper: n = 1/(N−2) (exact for its family)")
    right.errorbar([s["N"] for s in paper], [s["n"] for s in paper], yerr=err(paper), fmt="o", color="C3",
                   ms=6, mfc="none", label="paper's family: measured n (Gamma MLE)")
    right.errorbar([s["N"] for s in variant], [s["n"] for s in variant], yerr=err(variant), fmt="s", color="k",
                   ms=4, label="λ² variant: measured n (Gamma MLE)")
    Nv = np.linspace(3.6, 8.5, 200)
    right.plot(Nv, (5 * Nv - 18) / 4, ":", color="0.4", label="λ² variant: moment-matched (5N−18)/4")
    right.plot(Nc, (Nc - 3) / 2, "-.", color="0.4", label="λ² variant: small-f exponent (N−3)/2")
    right.axhline(0.9, color="C0", lw=1, ls="--", label="experiment n = 0.9")
    right.set_ylim(-0.7, 5.8)
    right.set_xlabel("N (contacts)")
    right.set_ylabel("n")
    right.set_title("fit exponent n vs N", fontsize=10)
    right.legend(fontsize=7.5)
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    tmp = FIGURE.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    os.replace(tmp, FIGURE)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--population", type=int, default=300_000)
    parser.add_argument("--sweeps", type=int, default=150)
    parser.add_argument("--burn-in", type=int, default=50)
    parser.add_argument("--record", type=int, default=20_000, help="members pooled per post-burn-in sweep")
    parser.add_argument("--n-smallest", type=int, default=2_000, help="order statistics for the small-f fit")
    parser.add_argument("--seeds", type=int, default=3)
    results_option(parser, "theory_population.json")
    args = parser.parse_args()
    global RESULTS
    RESULTS = results_file(args, "theory_population.json", read=False)

    start = time.perf_counter()
    summary, pooled = {}, {}
    for family in FAMILIES:
        summary[family], pooled[family] = [], {}
        for N in CONTACTS:
            rows = []
            for seed in range(args.seeds):
                row, samples = run_one(N, family, seed, args)
                rows.append(row)
                pooled[family].setdefault(N, samples)  # the first seed's pooled samples, for the plot
            summary[family].append(summarise(N, family, rows, args))
    print_table(summary, args)

    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    payload = {"machine": describe(), "jax": f"jax {jax.__version__} on {jax.default_backend()}",
               "parameters": {k: v for k, v in vars(args).items() if k != "results"}, "keys": "jax.random.fold_in(jax.random.key(seed), 10 N + map index)",
               "wall_s": time.perf_counter() - start, **summary}
    tmp = RESULTS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2))
    os.replace(tmp, RESULTS)
    plot(summary, pooled)
    print(f"wrote {RESULTS} and {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
