"""Fitting α back from synthetic observations, both observation models, and what it costs.

For α_true ∈ {1.0, 1.25, 1.5}: 4 observed packings (seeds 100–103) of the bidisperse preset at
Π = 100 Pa; fits with 4 other replicas (seeds 0–3) starting 0.25 away (below for 1.5, above
otherwise), from areas and from forces. Also the force-balance fit of one observed snapshot,
clean and with 5 % area noise. Prints a table; writes benchmarks/results/<machine>/inference_fits.json.

    python benchmarks/inference_fits.py           # N = 128, ~20 min on the 2-core CI machine
    python benchmarks/inference_fits.py --n 256

Cost: the gradient's time (all adjoint solves of one iteration) against one forward ensemble
minimisation from the random start, as a ratio, per fit.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import describe, pin_to_core, results_file, results_option

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=128)
    results_option(ap, "inference_fits.json")
    args = ap.parse_args()
    pin_to_core()
    import jamjax
    from jamjax import inference, io

    machine = describe("one core")
    print(f"# machine: {machine}; N = {args.n}, bidisperse, 100 Pa, 4 observed + 4 fitted replicas")
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": args.n, "state.pressure_Pa": 100.0})
    rows = []
    print(f"{'alpha_true':>10} {'model':>7} {'start':>6} {'alpha':>8} {'err':>7} {'|d|':>6} "
          f"{'iters':>5} {'fit s':>7} {'grad/forward':>12}")
    for alpha_true in (1.0, 1.25, 1.5):
        truth = jamjax.ensemble(scene.updated({"material.alpha": alpha_true}), list(range(100, 104)))
        tmp = Path(tempfile.mkdtemp())
        paths = []
        for k, p in enumerate(truth):
            paths.append(tmp / f"c{k}.npz")
            io.write_contacts(p, paths[-1])
        observed = inference.load_observed(paths)
        start = alpha_true - 0.25 if alpha_true > 1.4 else alpha_true + 0.25
        for model in ("areas", "forces"):
            t0 = time.perf_counter()
            fit = inference.fit_alpha(observed, scene.updated({"material.alpha": start}),
                                      observation=model, replicas=4)
            wall = time.perf_counter() - t0
            grad_per_iter = fit.timing["gradient_s"] / fit.iterations
            ratio = grad_per_iter / fit.timing["first_ensemble_s"]
            row = {"alpha_true": alpha_true, "observation": model, "start": start,
                   "alpha": fit.alpha, "alpha_err": fit.alpha_err, "iterations": fit.iterations,
                   "converged": fit.converged, "wall_s": wall, "timing": fit.timing,
                   "gradient_over_forward": ratio, "loss": fit.loss}
            rows.append(row)
            print(f"{alpha_true:>10.2f} {model:>7} {start:>6.2f} {fit.alpha:>8.4f} {fit.alpha_err:>7.4f} "
                  f"{abs(fit.alpha - alpha_true):>6.3f} {fit.iterations:>5} {wall:>7.0f} {ratio:>12.2f}",
                  flush=True)
        p = truth[0]
        c, ell = p.contacts, p.units.length_um
        for noise in (0.0, 0.05):
            area = c.area * ell**2 * (1 + noise * np.random.default_rng(1).standard_normal(c.n))
            fb = inference.fit_force_balance(p.positions * ell, p.radii * ell, p.box * ell, c.i, c.j,
                                             area, pressure_Pa=100.0)
            rows.append({"alpha_true": alpha_true, "observation": f"force balance, {noise:.0%} noise",
                         "alpha": fb.alpha, "alpha_err": fb.alpha_err, "alpha_naive": fb.alpha_naive,
                         "area_noise": fb.area_noise, "prefactor": fb.prefactor})
            print(f"{alpha_true:>10.2f} {'balance':>7} {noise:>6.0%} {fb.alpha:>8.4f} {fb.alpha_err:>7.4f} "
                  f"{abs(fb.alpha - alpha_true):>6.3f}   (naive {fb.alpha_naive:.4f}, noise {fb.area_noise:.3f})",
                  flush=True)
    results_file(args, "inference_fits.json").write_text(
        json.dumps({"machine": machine, "n": args.n, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
