"""One numba force pass on a jammed packing: what the inner list's skin and the pair images cost.

    python benchmarks/studies/pair_pass.py [--core 0] [--reps 3000]

Jams bidisperse N = 2000 at P* = 1e-4 (0.7697 Pa, tol 5e-7, seed 0), then times
``kernels.pair_forces`` (median of 5 rounds of ``--reps`` calls, one core) on its inner list
pruned at skins 0.2 … 0.005: the pairs listed, the contacts, µs per pass with the stored
periodic images and with the minimum image (``rint`` per pair, the dense path), and with the
list's padding slots (a capacity sized at skin 0.2, as the engine's first list has) or
without. Writes benchmarks/results/<machine>/pair_pass.json (``--results``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, pin_to_core, results_file, results_option  # noqa: E402

SKINS = (0.2, 0.1, 0.05, 0.02, 0.01, 0.005)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--reps", type=int, default=3000)
    results_option(ap, "pair_pass.json")
    args = ap.parse_args(argv)
    args.results = results_file(args, "pair_pass.json")
    pin_to_core(args.core)
    import jamjax
    from jamjax.backends import kernels as K
    from jamjax.backends import list_kernels as LK
    from jamjax.neighbors.cells import periodic_pairs
    from jamjax.neighbors.lists import bucket

    scene = jamjax.load_scene("bidisperse", {"particles.n": 2000, "state.pressure_Pa": 0.7697,
                                             "run.tolerance": 5e-7, "run.seed": 0})
    p = jamjax.jam(scene, backend="numba", progress=False)
    box = np.asarray(p.box, float)                     # reduced units (jam's Packing)
    s = np.ascontiguousarray(np.mod(p.positions / box, 1.0))
    radii = np.asarray(p.radii, float)
    outer = np.ascontiguousarray(periodic_pairs(s * box, box, 2 * radii.max() + 0.7).T)
    force, stats, dims = np.zeros_like(s), np.zeros(s.shape[1] + 3), (0,) * s.shape[1]

    def timed(*a):
        K.pair_forces(s, box, radii, 1.0, True, False, *a, force, stats, dims)
        out = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(args.reps):
                K.pair_forces(s, box, radii, 1.0, True, False, *a, force, stats, dims)
            out.append((time.perf_counter() - t0) / args.reps * 1e6)
        return float(np.median(out))

    big = outer.shape[1]
    count02 = LK.prune(s, box, radii, outer, 0.2, np.zeros((2, big), np.int32), np.zeros((3, big)))
    cap = bucket(1.25 * count02 + 16)
    rows = []
    print(f"# {describe('one core')}; N = 2000 jammed at P* = 1e-4 ({p.steps} steps); "
          f"median of 5 x {args.reps} passes")
    print(" skin   pairs  contacts  images us  rint us  padded to %d us" % cap)
    for skin in SKINS:
        idx, shift = np.zeros((2, cap), np.int32), np.zeros((3, cap))
        n = LK.prune(s, box, radii, outer, skin, idx, shift)
        exact, exact_shift = np.ascontiguousarray(idx[:, :n]), np.ascontiguousarray(shift[:, :n])
        row = dict(skin=skin, pairs=int(n), images_us=timed(exact, exact_shift))
        row["contacts"] = int(stats[-1])
        row["rint_us"] = timed(exact, np.zeros(0))
        row["padded_us"] = timed(idx, shift)
        rows.append(row)
        print(f"{skin:5g} {n:7d} {row['contacts']:9d} {row['images_us']:10.1f} "
              f"{row['rint_us']:8.1f} {row['padded_us']:10.1f}", flush=True)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(dict(machine=describe("one core"), capacity=cap, runs=rows),
                                  indent=1))
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
