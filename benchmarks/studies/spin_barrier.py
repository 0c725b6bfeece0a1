"""Two threads on one pass: numba's tbb launches against two persistent threads that meet at a
spin barrier, on the same work.

    python benchmarks/studies/spin_barrier.py [--n 16000] [--launches 4000] [--runs 8]

The work is a pair pass's shape: N values, 12 neighbours each within ±64 places (as in Morton
order), a gather, a square and a store per neighbour, the two halves one per thread. Three ways,
in blocks of ``--launches``/8 passes, their order reversed every other block: the whole pass on
one thread; ``numba.prange`` over the two halves (``parallel=True``, numba's tbb layer: a launch
per pass, as ``run.threads`` steps); two threads started once (``threading``, each calling one
nogil kernel that runs every pass of the block) that meet before and after each pass at a
counter raised by an atomic add and read by atomic loads (``numba.extending.intrinsic`` and
llvmlite's ``atomic_rmw``/``load_atomic``), spinning in between, so that no thread sleeps between
passes. ``--runs`` processes in a row; each prints µs per pass (medians over its blocks) and the
paired ratio spin/tbb. Writes benchmarks/results/<machine>/spin_barrier.json (``--results``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, results_file, results_option  # noqa: E402


def child(n: int, launches: int) -> dict:
    import threading
    import time

    import numba
    import numpy as np
    from llvmlite import ir
    from numba import njit, prange
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    def _pointer(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]])

    @intrinsic
    def atomic_add(typingctx, arr, idx, val):
        def codegen(context, builder, signature, args):
            return builder.atomic_rmw("add", _pointer(context, builder, signature, args),
                                      args[2], "seq_cst")
        return types.int64(arr, idx, val), codegen

    @intrinsic
    def atomic_load(typingctx, arr, idx):
        def codegen(context, builder, signature, args):
            return builder.load_atomic(_pointer(context, builder, signature, args), "acquire", 8)
        return types.int64(arr, idx), codegen

    @njit(nogil=True)
    def work(x, f, nb, lo, hi):
        for i in range(lo, hi):
            acc = 0.0
            for k in range(nb.shape[1]):
                d = x[i] - x[nb[i, k]]
                acc += d * d
            f[i] = acc

    @njit(parallel=True, nogil=True)
    def launch(x, f, nb, half):
        for c in prange(2):
            work(x, f, nb, c * half, (c + 1) * half)

    @njit(nogil=True)
    def barrier(counter, target):
        atomic_add(counter, 0, 1)
        while atomic_load(counter, 0) < target:
            pass

    @njit(nogil=True)
    def persistent(x, f, nb, half, c, counter, passes):
        for k in range(passes):
            barrier(counter, 2 * (2 * k + 1))
            work(x, f, nb, c * half, (c + 1) * half)
            barrier(counter, 2 * (2 * k + 2))

    numba.set_num_threads(2)
    rng = np.random.default_rng(0)
    x, f = rng.random(n), np.zeros(n)
    nb = np.clip(np.arange(n)[:, None] + rng.integers(-64, 65, (n, 12)), 0, n - 1)
    half, block = n // 2, max(2, launches // 8)

    def one_thread():
        for _ in range(block // 2):
            work(x, f, nb, 0, n)
        return block // 2

    def tbb():
        for _ in range(block):
            launch(x, f, nb, half)
        return block

    def spin():
        counter = np.zeros(8, np.int64)
        other = threading.Thread(target=persistent, args=(x, f, nb, half, 1, counter, block))
        other.start()
        persistent(x, f, nb, half, 0, counter, block)
        other.join()
        return block

    ways = {"one thread": one_thread, "tbb": tbb, "spin barrier": spin}
    for way in ways.values():
        way()                                   # compiles
    us = {name: [] for name in ways}
    for b in range(8):
        for name in (list(ways) if b % 2 == 0 else list(ways)[::-1]):
            t = time.perf_counter()
            passes = ways[name]()
            us[name].append((time.perf_counter() - t) / passes * 1e6)
    return {"us_per_pass": us, "layer": numba.threading_layer()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--launches", type=int, default=4000)
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    results_option(ap, "spin_barrier.json")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.n, args.launches)))
        return 0
    import numpy as np

    args.results = results_file(args, "spin_barrier.json")
    runs = []
    print(f"# {describe('both cores')}; N = {args.n}, µs per pass (medians of 8 blocks)")
    print("| run | one thread | tbb | spin barrier | tbb speed-up | spin speed-up | spin / tbb, "
          "paired |\n|---|---|---|---|---|---|---|")
    for r in range(args.runs):
        out = subprocess.run([sys.executable, __file__, "--child", "--n", str(args.n),
                              "--launches", str(args.launches)], stdout=subprocess.PIPE,
                             text=True, check=True).stdout
        row = json.loads(out.strip().splitlines()[-1])
        us = row["us_per_pass"]
        med = {k: float(np.median(v)) for k, v in us.items()}
        paired = float(np.median(np.array(us["spin barrier"]) / np.array(us["tbb"])))
        runs.append(row | {"medians": med, "spin_over_tbb": paired})
        print(f"| {r} | {med['one thread']:.1f} | {med['tbb']:.1f} | {med['spin barrier']:.1f} | "
              f"{med['one thread'] / med['tbb']:.2f} | {med['one thread'] / med['spin barrier']:.2f} "
              f"| {paired:.3f} |", flush=True)
    ratios = [r["spin_over_tbb"] for r in runs]
    print(f"spin / tbb over the runs: median {np.median(ratios):.3f}, "
          f"{min(ratios):.3f}–{max(ratios):.3f}")
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps({"machine": describe("both cores"), "n": args.n,
                                        "launches": args.launches, "runs": runs}, indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
