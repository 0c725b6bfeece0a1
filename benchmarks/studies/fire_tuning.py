"""Steps to jam for FIRE settings: bidisperse preset, N = 500, from the default random start.

Runs are capped at 300,000 steps. (A light box, M² = 0.1 V, was measured separately: at N = 64,
p̂ = 1e-6 its median was 434k steps, one seed hit 2M; it is not in the default set.)

Each configuration is a JSON object overriding FireConfig fields ("fire"), the box mass
("box_mass"), the continuation constants of jamjax.protocols.schedule (CONTINUATION_START, STAGE_FACTOR,
STAGE_TOLERANCE), a dt_max scale ("dt_scale") or the pressure ("P", Pa). Step counts do not
depend on the machine; they do depend on the seed a lot, so medians over seeds are compared.

    python benchmarks/studies/fire_tuning.py                      # the comparison in docs/minimizer.md
    python benchmarks/studies/fire_tuning.py '{"fire": {"n_delay": 5}}' --seeds 6
    python benchmarks/studies/fire_tuning.py '{}' '{"fire": {"f_inc": 1.2}}' --n 2000 --pressure 0.7697 --seeds 8 --first-seed 8
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import sys
import time
from pathlib import Path

import numpy as np

import jamjax
import jamjax.observables as obs
from jamjax.protocols import schedule as _schedule

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, results_file, results_option  # noqa: E402

_jam = importlib.import_module("jamjax.protocols.jam")     # the module (jamjax.protocols.jam is also a function)
DEFAULT = [
    # box mass M² = c N L² (the first scaling, c = 0.05) against M² = c V; FIRE constants
    {"box_scaling": "NL2", "box_mass": 0.05},
    {"box_mass": 0.35}, {"box_mass": 0.5}, {"box_mass": 1.0},
    {"box_mass": 0.5, "fire": {"n_delay": 5, "a_start": 0.1}},
]


def run(cfg: dict, seeds: list[int], n: int, pressure: float = 1.0) -> dict:
    orig_problem, orig_dt = _jam.problem_of, _schedule.dt_max
    consts = {k: getattr(_schedule, k) for k in ("CONTINUATION_START", "STAGE_FACTOR",
                                                 "STAGE_TOLERANCE")}
    try:
        def problem(scene, *setups):
            p = orig_problem(scene, *setups)
            if "box_mass" in cfg:
                mass = cfg["box_mass"]
                if cfg.get("box_scaling") == "NL2":  # M² = c N L²  →  c_V = c N L² / V
                    side = float(np.mean(setups[0].box0)) * (0.45 / 0.64) ** (1 / 3)
                    mass = mass * p.n * side**2 / side**3
                p = dataclasses.replace(p, box_mass=mass)
            if "fire" in cfg:
                p = dataclasses.replace(p, fire=p.fire._replace(**cfg["fire"]))
            return p
        _jam.problem_of = problem
        if "dt_scale" in cfg:
            _schedule.dt_max = lambda a, p: min(1.0, orig_dt(a, p) * cfg["dt_scale"])  # noqa: E731
        for k in consts:
            if k in cfg:
                setattr(_schedule, k, cfg[k])
        scene = jamjax.Scene.preset("bidisperse").updated(
            {"particles.n": n, "state.pressure_Pa": cfg.get("P", pressure),
             "run.max_steps": 300_000})
        rows = []
        for seed in seeds:
            t = time.perf_counter()
            p = jamjax.jam(scene, seed, progress=False)
            rows.append({"seed": seed, "steps": p.steps, "stages": [h["steps"] for h in p.history],
                         "converged": p.converged, "phi": obs.volume_fraction(p),
                         "Z": obs.coordination(p), "wall_s": time.perf_counter() - t})
    finally:
        _jam.problem_of, _schedule.dt_max = orig_problem, orig_dt
        for k, v in consts.items():
            setattr(_schedule, k, v)
    return {"config": cfg, "median_steps": float(np.median([r["steps"] for r in rows])), "runs": rows}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("configs", nargs="*", help="JSON configurations (default: the documented set)")
    ap.add_argument("--seeds", type=int, default=6, help="how many seeds")
    ap.add_argument("--first-seed", type=int, default=0, help="seeds --first-seed, +1, …")
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--pressure", type=float, default=1.0, help="Pa (overridden by a config P)")
    results_option(ap, "fire_tuning_n<N>_P<P>.json")
    args = ap.parse_args()
    configs = [json.loads(c) for c in args.configs] or DEFAULT
    results = []
    print(f"{'configuration':<70} {'median steps':>12}  steps per seed")
    for cfg in configs:
        r = run(cfg, list(range(args.first_seed, args.first_seed + args.seeds)), args.n,
                args.pressure)
        results.append(r)
        print(f"{json.dumps(cfg):<70} {r['median_steps']:>12.0f}  {[x['steps'] for x in r['runs']]}",
              flush=True)
    out = results_file(args, f"fire_tuning_n{args.n}_P{args.pressure:g}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": describe("one core"), "n": args.n, "results": results},
                              indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
