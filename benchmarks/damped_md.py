"""The paper's protocol against FIRE: damped Newtonian dynamics with Stokes drag (strain cycles
below jamming, then the box released at the target Π) and FIRE 2.0 (the default), same scene,
same seeds, same random starts and static criteria.

    python benchmarks/damped_md.py                 # bidisperse N = 500, 10 Pa, 3 seeds
    python benchmarks/damped_md.py --n 256 --seeds 2

Prints φ, Z (no rattlers), fitted n, steps and run time per protocol and seed (compile
excluded: each protocol is compiled by a first run on a throw-away seed), and the means; writes
benchmarks/results/<machine>/damped_md.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from machine import describe, pin_to_core, results_file, results_option

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--pressure", type=float, default=10.0)
    results_option(ap, "damped_md.json")
    args = ap.parse_args()
    pin_to_core()
    import jamjax
    import jamjax.observables as obs

    machine = describe("one core")
    print(f"# machine: {machine}; bidisperse N = {args.n}, {args.pressure:g} Pa")
    base = jamjax.Scene.preset("bidisperse").updated({"particles.n": args.n,
                                                      "state.pressure_Pa": args.pressure})
    rows = []
    print(f"{'protocol':>10} {'seed':>4} {'conv':>5} {'steps':>8} {'run s':>7} {'phi':>7} "
          f"{'Z_nr':>6} {'n':>12}")
    for protocol in ("fire", "damped_md"):
        scene = base.updated({"run.protocol": protocol})
        jamjax.jam(scene.updated({"run.max_steps": 2000}), 99, progress=False)  # compile
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            p = jamjax.jam(scene, seed, progress=False)
            t = time.perf_counter() - t0
            fit = obs.fit_force_distribution(p)
            row = {"protocol": protocol, "seed": seed, "converged": p.converged, "steps": p.steps,
                   "run_s": t, "phi": obs.volume_fraction(p), "Z_no_rattlers": obs.coordination(p),
                   "n": fit.n, "n_err": fit.n_err, "history": list(p.history)}
            rows.append(row)
            print(f"{protocol:>10} {seed:>4} {str(p.converged):>5} {p.steps:>8} {t:>7.1f} "
                  f"{row['phi']:>7.4f} {row['Z_no_rattlers']:>6.3f} {fit.n:>6.3f}±{fit.n_err:.3f}",
                  flush=True)
    summary = {}
    for protocol in ("fire", "damped_md"):
        rs = [r for r in rows if r["protocol"] == protocol]
        summary[protocol] = {k: (float(np.mean([r[k] for r in rs])), float(np.std([r[k] for r in rs], ddof=1)))
                             for k in ("phi", "Z_no_rattlers", "n", "steps", "run_s")}
        m = summary[protocol]
        print(f"{protocol:>10}: phi {m['phi'][0]:.4f} ± {m['phi'][1]:.4f}, Z {m['Z_no_rattlers'][0]:.3f} ± "
              f"{m['Z_no_rattlers'][1]:.3f}, n {m['n'][0]:.3f} ± {m['n'][1]:.3f}, steps {m['steps'][0]:.0f}, "
              f"run {m['run_s'][0]:.1f} s")
    out = {"machine": machine, "n": args.n, "pressure_Pa": args.pressure, "rows": rows, "summary": summary}
    results_file(args, "damped_md.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
