"""Scaling: time per FIRE step and time to converge against N, and steps against pressure.

* N = 500 … 32 000, bidisperse, one core: fixed φ = 0.66 (random start, tol 1e-8) and fixed
  Π = 10 Pa (the default protocol). Time per step is the whole minimisation's run time over its
  steps (list rebuilds included, compilation excluded: each size is compiled by a first run
  and timed on a second one with the same seed). The exponent of time per step in N is a
  least-squares fit of log t against log N.
* Steps to converge against p̂ = 1e-6 … 1e-1 at N = 500 (3 seeds).

    python benchmarks/scaling.py                 # ~6 min on one core
    (time per step from runs capped at --cap steps at every N; runs to convergence up to
    --converge-max-n)
    python benchmarks/scaling.py --quick         # N up to 4000, 1 seed
    python benchmarks/scaling.py --replot        # the figure from the kept JSON

Writes benchmarks/results/<machine>/scaling.json (``--results``; ``--quick``: scaling_quick.json)
and docs/figures/scaling.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from machine import FIGURES, describe, pin_to_core, results_file, results_option


def timed(scene, seed):
    import jamjax

    jamjax.jam(scene, seed, progress=False)       # compile (same shapes as the timed run)
    t0 = time.perf_counter()
    p = jamjax.jam(scene, seed, progress=False)
    return p, time.perf_counter() - t0


def per_step(scene, seed, steps):
    """Time per step of the first ``steps`` steps from the random start, set-up excluded:
    t(run capped at ``steps``) − t(run capped at 1 step), each timed on a repeat of itself (an
    identical run, so it compiles nothing), over steps − 1. The same cap at every N, so the
    exponent compares like with like; list rebuilds in those steps are included."""
    import jamjax

    out = []
    for cap in (1, steps):
        s = scene.updated({"run.max_steps": cap})
        jamjax.jam(s, seed, progress=False)
        t0 = time.perf_counter()
        p = jamjax.jam(s, seed, progress=False)
        out.append((p.steps, time.perf_counter() - t0))
    (s1, t1), (s2, t2) = out
    return s2 - s1, t2 - t1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cap", type=int, default=3000, help="steps of the per-step timing runs")
    ap.add_argument("--converge-max-n", type=int, default=8000,
                    help="largest N that is also run to convergence")
    ap.add_argument("--replot", action="store_true", help="the figure from the kept JSON")
    results_option(ap, "scaling.json")
    args = ap.parse_args()
    results = results_file(args, "scaling_quick.json" if args.quick else "scaling.json", read=args.replot)
    if args.replot:
        return plot(json.loads(results.read_text()), args.cap)
    pin_to_core()
    import warnings

    import jamjax

    warnings.simplefilter("ignore", jamjax.JamWarning)   # the capped runs stop at the cap
    sizes = [500, 1000, 2000, 4000] if args.quick else [500, 1000, 2000, 4000, 8000, 16000, 32000]
    machine = describe("one core")
    print(f"# machine: {machine}; time per step over the first {args.cap} steps (set-up excluded); runs to "
          f"convergence up to N = {args.converge_max_n}")
    base = jamjax.Scene.preset("bidisperse")
    rows = []
    print(f"{'N':>6} {'mode':>12} {'ms/step':>8} {'us/step/N':>10} {'conv steps':>10} {'conv s':>8} {'conv':>5}")
    for n in sizes:
        for mode, over in (("phi=0.66", {"state.volume_fraction": 0.66}),
                           ("Pi=10Pa", {"state.pressure_Pa": 10.0})):
            scene = base.updated({"particles.n": n, **over})
            dsteps, t = per_step(scene, 0, args.cap)
            row = {"n": n, "mode": mode, "marginal_steps": dsteps, "marginal_s": t,
                   "ms_per_step": 1e3 * t / dsteps}
            if n <= args.converge_max_n:
                q, tc = timed(scene, 0)
                row.update(steps=q.steps, run_s=tc, converged=q.converged,
                           ms_per_step_converge=1e3 * tc / q.steps)
            rows.append(row)
            print(f"{n:>6} {mode:>12} {row['ms_per_step']:>8.3f} {1e6 * t / dsteps / n:>10.4f} "
                  f"{row.get('steps', '-'):>10} {row.get('run_s', float('nan')):>8.2f} "
                  f"{str(row.get('converged', '-')):>5}", flush=True)
    fits = {}
    for mode in ("phi=0.66", "Pi=10Pa"):
        r = [x for x in rows if x["mode"] == mode]
        k, _ = np.polyfit(np.log([x["n"] for x in r]), np.log([x["ms_per_step"] for x in r]), 1)
        fits[mode] = k
        print(f"time per step ∝ N^{k:.3f} ({mode})")
    pressures = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1]
    seeds = [0] if args.quick else [0, 1, 2]
    prow = []
    print(f"\n{'p_hat':>8} {'median steps':>13} {'steps':>30}")
    for p_hat in pressures:
        scene = base.updated({"particles.n": 500, "state.pressure_Pa": p_hat * 9.8e3})
        tol = scene.run.tolerance
        try:
            jamjax.jam(scene.updated({"run.max_steps": 1}), 0, progress=False)
        except jamjax.SceneError:          # below float64's resolution at this p̂ and N
            tol = 1e-7
            scene = scene.updated({"run.tolerance": tol})
        steps = [jamjax.jam(scene, s, progress=False).steps for s in seeds]
        prow.append({"p_hat": p_hat, "steps": steps, "tolerance": tol})
        print(f"{p_hat:>8.0e} {np.median(steps):>13.0f} {str(steps):>30}  tol {tol:g}", flush=True)
    out = {"machine": machine, "cap": args.cap, "sizes": rows, "exponent": fits, "pressure": prow}
    results.write_text(json.dumps(out, indent=1) + "\n")
    plot(out, args.cap)


def plot(out, cap):
    """Time per step against N per mode, and steps to converge against p̂ (scaling.png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for mode, k in out["exponent"].items():
        r = [x for x in out["sizes"] if x["mode"] == mode]
        axes[0].loglog([x["n"] for x in r], [x["ms_per_step"] for x in r], "o-",
                       label=f"{mode}: ∝ N^{k:.2f}")
    axes[0].set_xlabel("N")
    axes[0].set_ylabel(f"ms per FIRE step, first {out.get('cap', cap)} steps (rebuilds incl.)")
    axes[0].legend(frameon=False)
    prow = out["pressure"]
    axes[1].loglog([r["p_hat"] for r in prow], [np.median(r["steps"]) for r in prow], "o-")
    axes[1].set_xlabel("p̂ = Π⟨R⟩/σ")
    axes[1].set_ylabel("FIRE steps to converge (N = 500, median)")
    fig.suptitle(out["machine"], fontsize=9)
    fig.savefig(FIGURES / "scaling.png", dpi=150)
    print(f"wrote {FIGURES / 'scaling.png'}")


if __name__ == "__main__":
    main()
