"""Steady FIRE stepping on 1 and 2 numba threads: the threaded passes' speed without a jam's
stages, and how it moves with the machine's state.

    python benchmarks/studies/thread_steps.py [--n 8000] [--rounds 6] [--steps 2000]

Bidisperse N at fixed volume φ = 0.66, relaxed for 3 000 FIRE steps from its seed-0 random
start on one thread (numba engine, α = 1); from there, per round and each in its own process
(numba picks its threading layer once per process), the engine is stepped ``--steps`` steps
three times in a row (after 1 000 untimed ones) on 1 thread, on 2 threads with one chunk per
thread (the default), on 2 threads with four (more crossing pairs, each computed twice), and as
two 1-thread processes at once, one pinned to each of cores 0 and 1 (the median of both
processes' calls); the variants alternate within every round. Prints µs per step per process
(the median of its three calls) and writes benchmarks/results/<machine>/thread_steps.json. The
rounds show the two-thread speed's two modes (docs/performance.md §4), and that two processes
side by side keep one thread's speed in them; compare variants within one round.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, results_file, results_option  # noqa: E402

VARIANTS = {"1 thread": (1, 1), "2 threads, 1 chunk each": (2, 1),
            "2 threads, 4 chunks each": (2, 4)}
TOGETHER = "two 1-thread processes at once (each)"   # one per core, started together


def child(n: int, threads: int, chunks: int, steps: int, start: Path) -> None:
    import time

    import numpy as np

    import jamjax
    import jamjax.backends.numba as nb
    from jamjax.minimize import Params
    from jamjax.protocols.schedule import dt_max
    from jamjax.protocols.setup import problem_of, setup

    nb.CHUNKS_PER_THREAD = chunks
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": n,
                                                       "state.volume_fraction": 0.66})
    st = setup(scene, 0)
    problem = problem_of(scene, st)
    params = Params(np.zeros(1), np.ones(1), np.full(1, 1e-30), np.full(1, dt_max(1.0, 1e-2)),
                    np.full(1, 10**9), st.radii, np.zeros(1), np.ones(1))
    if not start.exists():
        warm = nb.NumbaEngine(problem)
        state = warm.run(warm.start(st.s0[None], st.box0[None], st.radii, params), 3000)
        np.savez(start, *warm.positions(state))
    saved = np.load(start)
    engine = nb.NumbaEngine(problem, threads=threads)
    state = engine.run(engine.start(saved["arr_0"], saved["arr_1"], st.radii, params), 1000)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        state = engine.run(state, steps)
        times.append((time.perf_counter() - t0) / steps * 1e6)
    print(json.dumps({"us_per_step": times}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=8000)
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--child", nargs=3, type=int, metavar=("THREADS", "CHUNKS", "N"))
    ap.add_argument("--start", type=Path)
    ap.add_argument("--pin", type=int, help="(child) run on this core only")
    results_option(ap, "thread_steps.json")
    args = ap.parse_args(argv)
    if args.child:
        threads, chunks, n = args.child
        if args.pin is not None:
            os.sched_setaffinity(0, {args.pin})
        child(n, threads, chunks, args.steps, args.start)
        return 0
    args.results = results_file(args, "thread_steps.json")
    start = args.results.parent / f"thread_steps_start_{args.n}.npz"
    rounds = []
    print(f"# {describe('both cores')}; N = {args.n}, φ = 0.66, {args.steps} steps x 3 per "
          "process, µs per step (median of the three)")
    names = [*VARIANTS, TOGETHER]
    print("| round | " + " | ".join(names) + " |\n|---|" + "---|" * len(names))

    def child_cmd(threads, chunks):
        return [sys.executable, __file__, "--child", str(threads), str(chunks), str(args.n),
                "--steps", str(args.steps), "--start", str(start)]

    def us(stdout):
        return json.loads(stdout.strip().splitlines()[-1])["us_per_step"]

    for r in range(args.rounds):
        row = {}
        for name, (threads, chunks) in VARIANTS.items():
            row[name] = us(subprocess.run(child_cmd(threads, chunks), stdout=subprocess.PIPE,
                                          text=True, check=True).stdout)
        both = [subprocess.Popen(child_cmd(1, 1) + ["--pin", str(core)], stdout=subprocess.PIPE,
                                 text=True) for core in (0, 1)]
        row[TOGETHER] = [t for p in both for t in us(p.communicate()[0])]
        rounds.append(row)
        print(f"| {r} | " + " | ".join(f"{statistics.median(row[k]):.0f}" for k in names)
              + " |", flush=True)
    start.unlink(missing_ok=True)
    args.results.write_text(json.dumps(dict(machine=describe("both cores"), n=args.n, phi=0.66,
                                            steps=args.steps, rounds=rounds), indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
