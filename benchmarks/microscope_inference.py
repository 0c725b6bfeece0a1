"""α fitted back through the microscope, the bias when the fit ignores it, and the bias of a
wrong pressure.

Synthetic data: 4 packings (seeds 100–103) of the ``experiment`` preset (N = ``--n``, 125 Pa)
at α_true, observed through the ``paper`` microscope (its volume, detection limit, errors,
Princen forces). Fits (4 other replicas, seeds 0–3, start 1.25):

* through ``paper`` (``fit_alpha(..., microscope="paper")``): the simulated replicas are seen
  the same way;
* ignoring the microscope: the seen areas compared with every contact of the simulation (the
  ``areas`` model);
* at the last α_true: through ``paper`` with the scene's Π wrong by a factor 2 either way (the
  experiment's Π is uncertain; the areas fix α mostly through their scale against σ and Π), and
  with Π fitted too (``fit_pressure=True``: the droplets' force balance pins α), started from
  2 Π. benchmarks/joint_fit.py tabulates the joint fit over a grid of (α, Π).

Prints a table and writes benchmarks/results/<machine>/microscope_inference.json.

    python benchmarks/microscope_inference.py [--n 500]        # ~10 min on this machine
    python benchmarks/microscope_inference.py --only joint       # only the joint fits, added
                                                                  # to the stored table
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from machine import describe, results_file, results_option, results_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("microscope_inference.json")     # main() sets it from --results


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--alphas", type=float, nargs="+", default=[1.0, 1.5])
    ap.add_argument("--only", choices=["joint"], default=None,
                    help="run only these fits and replace their rows in the stored table")
    results_option(ap, "microscope_inference.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "microscope_inference.json", read=False)
    import jamjax
    from jamjax import inference
    from jamjax import microscope as mic
    from jamjax.observations import Observed

    scene = jamjax.Scene.preset("experiment").updated({"particles.n": args.n})
    rows = []
    print(f"# machine: {describe()}; experiment preset N = {args.n}, 125 Pa; data: 4 packings "
          f"seen through 'paper'; fits: 4 replicas from alpha = 1.25")
    print(f"{'alpha_true':>10} {'fit':>26} {'alpha':>8} {'err':>7} {'bias':>7} {'iters':>5} "
          f"{'forces':>7} {'s':>6}")
    for alpha_true in args.alphas:
        truth = jamjax.ensemble(scene.updated({"material.alpha": alpha_true}), [100, 101, 102, 103])
        seen = [mic.observe(p, "paper") for p in truth]
        observed = Observed.from_observation(seen, 9.8e-3)
        start = scene.updated({"material.alpha": 1.25})
        cases = [("through paper", start, "paper", False),
                 ("ignoring the microscope", start, None, False)]
        if alpha_true == args.alphas[-1]:
            # the wrong-Π fits at the larger α: a factor 2 would push α_true = 1 below 0.7,
            # where the contact stiffness α f/δ diverges at small δ and FIRE's relaxations
            # need up to millions of steps (N = 500 × 4 at α = 0.7: 92 178 … 2 000 000 steps,
            # 3 081 … 12 708 at α = 0.85; the implicit solve costs the same at every α)
            cases += [(f"through paper, Pi x {f:g}", start.updated({"state.pressure_Pa": 125.0 * f}),
                       "paper", False) for f in (0.5, 2.0)]
            cases.append(("through paper, Pi fitted from x 2",
                          start.updated({"state.pressure_Pa": 250.0}), "paper", True))
        if args.only == "joint":
            cases = [c for c in cases if c[3]]
        for label, sc, micro, joint in cases:
            t = time.perf_counter()
            row = {"alpha_true": alpha_true, "fit": label, "pressure_Pa": sc.state.pressure_Pa,
                   "microscope": micro, "n_observed": int(observed.force_N.size)}
            try:
                fit = inference.fit_alpha(observed, sc, observation="areas", replicas=4,
                                          microscope=micro, fit_pressure=joint)
            except RuntimeError as err:          # a replica that does not converge
                row.update(alpha=None, alpha_err=None, bias=None, iterations=None,
                           converged=False, error=str(err), wall_s=time.perf_counter() - t)
                rows.append(row)
                print(f"{alpha_true:>10.2f} {label:>26} failed: {err}", flush=True)
                save(args, rows)
                continue
            row.update(alpha=fit.alpha, alpha_err=fit.alpha_err, bias=fit.alpha - alpha_true,
                       iterations=fit.iterations, converged=fit.converged,
                       fitted_pressure_Pa=fit.pressure_Pa, fitted_pressure_err_Pa=fit.pressure_err_Pa,
                       alpha_pressure_correlation=fit.correlation, wall_s=time.perf_counter() - t)
            rows.append(row)
            extra = ("" if fit.pressure_Pa is None else
                     f"  Pi = {fit.pressure_Pa:.1f} ± {fit.pressure_err_Pa:.1f} Pa, corr {fit.correlation:.2f}")
            print(f"{alpha_true:>10.2f} {label:>26} {fit.alpha:>8.4f} {fit.alpha_err:>7.4f} "
                  f"{row['bias']:>+7.3f} {fit.iterations:>5} {row['n_observed']:>7} "
                  f"{row['wall_s']:>6.0f}{extra}", flush=True)
            save(args, rows)


def save(args, rows):
    """Write the table (after every fit, so a failure later loses nothing)."""
    if args.only and RESULTS.exists():
        old = json.loads(RESULTS.read_text())["rows"]
        labels = {(r["alpha_true"], r["fit"]) for r in rows}
        rows = [r for r in old if (r["alpha_true"], r["fit"]) not in labels] + rows
    RESULTS.write_text(json.dumps({"machine": describe(), "n": args.n, "rows": rows}, indent=1)
                       + "\n")


if __name__ == "__main__":
    main()
