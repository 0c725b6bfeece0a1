"""The two engines side by side on whole jams: time per step, and the packings they reach.

    python benchmarks/backends.py [--core 0] [--small-seeds 0 1 2]

* ``jamjax.jam(bidisperse)`` (N = 2000, 10 Pa, seed 1, the default protocol) on each backend,
  in this process after an identical untimed call (compile / cache load excluded): steps,
  wall time, ms per step (the whole jam: list rebuilds, stages and all).
* N = 500, the same scene, seeds 0 1 2 on each backend: φ and Z (no rattlers) per seed and
  their means, and the criteria (every run converged, max residual, |P/Π − 1|).

One core (``--core``); JAX's default device. Writes benchmarks/results/<machine>/backends.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from machine import describe, pin_to_core, results_file, results_option, results_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("backends.json")     # main() sets it from --results
BACKENDS = ("numba", "jax")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--small-seeds", type=int, nargs="+", default=[0, 1, 2])
    results_option(ap, "backends.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "backends.json", read=False)
    pin_to_core(args.core)
    import jax

    import jamjax
    import jamjax.observables as obs

    big = jamjax.Scene.preset("bidisperse")
    rows = {}
    for backend in BACKENDS:
        jamjax.jam(big, args.seed, backend=backend, progress=False)
        t0 = time.perf_counter()
        p = jamjax.jam(big, args.seed, backend=backend, progress=False)
        wall = time.perf_counter() - t0
        rows[backend] = {"converged": p.converged, "steps": p.steps, "wall_s": wall,
                         "ms_per_step": wall / p.steps * 1e3, "phi": obs.volume_fraction(p),
                         "Z": obs.coordination(p), "stages": [h["steps"] for h in p.history]}
        print(f"N = 2000 seed {args.seed}, {backend}: {p.steps} steps in {wall:.2f} s = "
              f"{rows[backend]['ms_per_step']:.4f} ms/step; converged {p.converged}; "
              f"phi {rows[backend]['phi']:.4f}, Z {rows[backend]['Z']:.3f}", flush=True)
    ratio = rows["jax"]["ms_per_step"] / rows["numba"]["ms_per_step"]
    print(f"jax / numba per step: {ratio:.2f}")
    small = big.updated({"particles.n": 500})
    seeds = {}
    for backend in BACKENDS:
        ens = [jamjax.jam(small, s, backend=backend, progress=False) for s in args.small_seeds]
        seeds[backend] = [{"seed": p.seed, "converged": p.converged, "steps": p.steps,
                           "phi": obs.volume_fraction(p), "Z": obs.coordination(p),
                           "max_residual": float(np.max(obs.net_force_residual(p))),
                           "pressure_residual": abs(obs.pressure(p) / p.pressure_target - 1)}
                          for p in ens]
        phi = [r["phi"] for r in seeds[backend]]
        Z = [r["Z"] for r in seeds[backend]]
        print(f"N = 500 seeds {args.small_seeds}, {backend}: converged "
              f"{sum(r['converged'] for r in seeds[backend])}/{len(ens)}; phi "
              + " ".join(f"{x:.4f}" for x in phi) + f" (mean {np.mean(phi):.4f}); Z "
              + " ".join(f"{x:.3f}" for x in Z) + f" (mean {np.mean(Z):.3f})", flush=True)
    RESULTS.write_text(json.dumps({
        "machine": describe("one core"),
        "device": str(jax.devices()[0]), "n2000": rows, "jax_over_numba": ratio,
        "n500": seeds}, indent=1) + "\n")


if __name__ == "__main__":
    main()
