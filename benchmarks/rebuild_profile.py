"""Where the time of the first steps from a random start goes: the compiled FIRE loop against
the list rebuilds between its calls.

    python benchmarks/rebuild_profile.py --n 32000 [--mode phi|pi] [--cap 3000]
    JAMJAX_SPATIAL_SORT=0 python benchmarks/rebuild_profile.py --n 32000   # without Morton order

Runs ``jamjax.jam`` on the bidisperse preset (fixed φ = 0.66 or Π = 10 Pa, seed 0) capped at
``--cap`` steps, twice (the first compiles; the second is reported), with timing wrappers around
the runner calls, ``PairSearch.rebuild_lists`` (outer rebuild + prune between runner calls) and
the host pair search inside it, and counts the inner and outer list builds. Also prints the time
per step the way ``benchmarks/scaling.py`` measures it (a run capped at ``--cap`` steps minus one
capped at 1 step). One core. Prints a table; writes nothing.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=32000)
    ap.add_argument("--mode", choices=["phi", "pi"], default="phi")
    ap.add_argument("--cap", type=int, default=3000)
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import jax
    import jamjax
    from jamjax import _minimize, _neighbors

    sys.path.insert(0, os.path.dirname(__file__))
    from scaling import per_step

    spent, calls = collections.defaultdict(float), collections.Counter()

    def wrap(owner, name, label):
        f = getattr(owner, name)

        def timed(*a, **k):
            t0 = time.perf_counter()
            out = jax.block_until_ready(f(*a, **k))
            spent[label] += time.perf_counter() - t0
            calls[label] += 1
            return out
        setattr(owner, name, timed)

    wrap(_neighbors.PairSearch, "rebuild_lists", "rebuild_lists (between runner calls)")
    wrap(_neighbors, "_host_pairs", "  of which host pair search")
    builds = {}
    make_runner = _minimize.Problem.make_runner

    def runner(self):
        run = make_runner(self)

        def timed(*a):
            t0 = time.perf_counter()
            out = jax.block_until_ready(run(*a))
            spent["runner calls (FIRE steps, re-prunes)"] += time.perf_counter() - t0
            calls["runner calls (FIRE steps, re-prunes)"] += 1
            builds["inner, outer"] = np.asarray(out[1].builds).max(axis=0).tolist()
            return out
        return timed
    _minimize.Problem.make_runner = runner

    over = {"state.volume_fraction": 0.66} if args.mode == "phi" else {"state.pressure_Pa": 10.0}
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": args.n, **over})
    capped = scene.updated({"run.max_steps": args.cap})
    import warnings
    warnings.simplefilter("ignore")
    for _ in range(2):
        spent.clear()
        calls.clear()
        t0 = time.perf_counter()
        p = jamjax.jam(capped, 0, progress=False)
        total = time.perf_counter() - t0
    sort = os.environ.get("JAMJAX_SPATIAL_SORT", "1") != "0"
    print(f"N = {args.n}, {args.mode}, {p.steps} steps, Morton order "
          f"{'on' if sort and args.n >= 8000 else 'off'}: whole jam {total:.2f} s")
    for k, v in spent.items():
        print(f"  {k:40s} {v:7.2f} s  ({calls[k]} calls)")
    print(f"  list builds since the last allocation (inner, outer): {builds.get('inner, outer')}")
    _minimize.Problem.make_runner = make_runner
    dsteps, t = per_step(scene, 0, args.cap)
    print(f"  time per step (scaling.py's way): {1e3 * t / dsteps:.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
