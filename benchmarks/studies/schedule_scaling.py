"""Continuation schedules and FIRE's constants at large N.

minimiser_stages.py compared schedules and FIRE constants at N = 2000 only; the steps that grow
with N are in the last continuation stage (benchmarks/jam_scaling.py). This runs the same
variants (``minimiser_stages._jam``: the driver's public pieces, no patching) at larger N and
jam_scaling.py's pressure (bidisperse, 10 Pa: p̂ = 1.02e-3, run.tolerance 1e-8), numba engine,
one core. The default variant reproduces jam_scaling.py's steps to the step.

    python benchmarks/studies/schedule_scaling.py --n 8000 16000 --seeds 0 1 --core 0
    python benchmarks/studies/schedule_scaling.py --n 8000 --variants "stage factor 3" --seeds 2 3

Writes benchmarks/results/<machine>/schedule_scaling.json (``--results``; merged by N, Π, variant and seed; read at the
start and rewritten after each jam, so run one at a time). ``--table`` prints its paired table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, results_file, results_option  # noqa: E402
from minimiser_stages import _jam  # noqa: E402

# label: (stage factor, intermediate tolerance, FIRE constants)
VARIANTS = {
    "default (factor 10, stages to 1e-3)": (10.0, 1e-3, {}),
    "stage factor 3": (3.0, 1e-3, {}),
    "stage factor 1.5": (1.5, 1e-3, {}),
    "stages to 1e-2": (10.0, 1e-2, {}),
    "FIRE a_start 0.1": (10.0, 1e-3, {"a_start": 0.1}),
    "a_start 0.1 and stages to 1e-2": (10.0, 1e-2, {"a_start": 0.1}),
    "FIRE a_start 0.05": (10.0, 1e-3, {"a_start": 0.05}),
}


def table(runs) -> None:
    """Per (N, Π, tol) and variant: median and range of the steps, the median of the per-seed
    ratio to the default variant's steps, and how many runs converged."""
    print(f"\n{'N':>6} {'Pa':>7} {'tol':>7} {'variant':36s} {'seeds':>5} {'median steps':>12} "
          f"{'range':>17} {'paired ratio':>12} {'converged':>9}")
    for case in sorted({(x["n"], x["pressure_Pa"], x["tol"]) for x in runs}):
        at = [x for x in runs if (x["n"], x["pressure_Pa"], x["tol"]) == case]
        base = {x["seed"]: x["steps"] for x in at if x["variant"].startswith("default")}
        for label in VARIANTS:
            sub = [x for x in at if x["variant"] == label]
            if not sub:
                continue
            paired = [x["steps"] / base[x["seed"]] for x in sub if x["seed"] in base]
            steps = [x["steps"] for x in sub]
            ok = sum(x["status"] == "converged" for x in sub)
            print(f"{case[0]:>6} {case[1]:>7g} {case[2]:>7g} {label:36s} {len(sub):>5} "
                  f"{np.median(steps):>12.0f} {min(steps):>8d}-{max(steps):<8d} "
                  f"{np.median(paired) if paired else float('nan'):>12.2f} {ok:>5}/{len(sub)}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[8000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--pressure-pa", type=float, default=10.0)
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--cap", type=int, default=2_000_000)
    ap.add_argument("--core", type=int, default=None)
    ap.add_argument("--table", action="store_true", help="print the table of the JSON only")
    results_option(ap, "schedule_scaling.json")
    a = ap.parse_args()
    results = results_file(a, "schedule_scaling.json", read=a.table)
    if a.table:
        table(json.loads(results.read_text())["runs"])
        return 0
    if a.core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.core})
    _jam(0, 10.0, 1e-3, {}, 1.0, 1.0, tol=a.tol, n=64, pressure_pa=a.pressure_pa)   # compile
    runs = json.loads(results.read_text())["runs"] if results.exists() else []
    results.parent.mkdir(parents=True, exist_ok=True)
    for n in a.n:
        for label in a.variants:
            factor, stol, fire = VARIANTS[label]
            for seed in a.seeds:
                r, wall, _ = _jam(seed, factor, stol, fire, 1.0, 1.0, tol=a.tol, cap=a.cap, n=n,
                                  pressure_pa=a.pressure_pa)
                row = dict(n=n, pressure_Pa=a.pressure_pa, tol=a.tol, variant=label, seed=seed,
                           steps=int(r.steps[0]), wall_s=wall,
                           stages=[h["steps"] for h in r.history[0]],
                           status=r.history[0][-1]["status"], machine=describe("one core"))
                key = (n, a.pressure_pa, a.tol, label, seed)
                runs = [x for x in runs
                        if (x["n"], x["pressure_Pa"], x["tol"], x["variant"], x["seed"]) != key]
                runs.append(row)
                results.write_text(json.dumps({"runs": runs}, indent=1) + "\n")
                print(f"N={n} {label:36s} seed {seed}: {row['steps']:8d} steps {row['stages']} "
                      f"{wall:7.1f} s {row['status']}", flush=True)
    table(runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
