"""A whole jam on 1 and on K numba threads in one process, their engine calls taken in turn: a
speed-up that the machine's drift between two processes minutes apart does not move.

    python benchmarks/studies/thread_jam_pairs.py [--n 32000] [--seeds 0 1] [--threads 2]

Bidisperse N at ``--pressure-pa`` (10 Pa), the default protocol to LAMMPS' criteria
(``jamjax.jam(..., force_tolerance=1e-10, pressure_tolerance=1e-5)``, as threads.py's
``--criterion lammps``), numba engine. The two jams of a seed, ``run.threads`` = 1 and K, run in
two Python threads of one process; every call either makes to its engine (start, restage, run,
report, stop, positions: all of a jam's compiled work and its list upkeep) waits for its turn,
and the turns alternate call by call, the 1-thread jam first for even seeds. The two jams take
the same steps to the bit, so they make the same calls: call i of one and call i of the other
step the same stretch of the same trajectory, a few seconds apart at most. Compile excluded (a
10-step jam on each first). Per seed: the steps, each jam's time in its engine calls, the
speed-up (their ratio) and the median of the per-call ratios over the calls longer than 50 ms,
whether the packings agree to the bit (steps and the SHA-1 of the positions), and the machine's
ceiling for two threads just before and just after (``vcpu_pair.probe``, 10 rounds). Writes
benchmarks/results/<machine>/thread_jam_pairs.json (``--results``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import threading
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
sys.path.insert(0, str(Path(__file__).resolve().parent))      # studies/
from machine import describe, results_file, results_option  # noqa: E402
from vcpu_pair import probe  # noqa: E402

CALLS = ("start", "restage", "run", "report", "stop", "positions")


class Turns:
    """Two parties' calls in strict alternation; a party that has finished lets the other run
    freely."""

    def __init__(self, first: int):
        self.turn, self.done = first, [False, False]
        self.cond = threading.Condition()

    def take(self, who: int):
        with self.cond:
            self.cond.wait_for(lambda: self.turn == who or self.done[1 - who])

    def give(self, who: int):
        with self.cond:
            self.turn = 1 - who
            self.cond.notify_all()

    def finish(self, who: int):
        with self.cond:
            self.done[who] = True
            self.cond.notify_all()


def pair(n: int, seed: int, threads: int, pressure_pa: float) -> dict:
    import numpy as np

    import jamjax
    import jamjax.backends.numba as nb

    turns = Turns(0 if seed % 2 == 0 else 1)
    party = threading.local()
    spent = [[], []]                     # per party: (call, seconds) in order
    originals = {name: getattr(nb.NumbaEngine, name) for name in CALLS}

    def wrapped(name):
        original = originals[name]

        def call(self, *args, **kwargs):
            who = getattr(party, "who", None)
            if who is None or party.depth:    # from outside the pair, or inside a call
                return original(self, *args, **kwargs)
            turns.take(who)
            party.depth = 1
            try:
                t0 = time.perf_counter()
                out = original(self, *args, **kwargs)
                spent[who].append((name, time.perf_counter() - t0))
                return out
            finally:
                party.depth = 0
                turns.give(who)
        return call

    base = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": n, "state.pressure_Pa": pressure_pa, "run.seed": seed})
    scenes = [base.updated({"run.threads": 1}), base.updated({"run.threads": threads})]
    for sc in scenes:                    # compiles
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            jamjax.jam(sc.updated({"run.max_steps": 10}), progress=False)
    packings = [None, None]

    def run(who):
        party.who, party.depth = who, 0
        try:
            packings[who] = jamjax.jam(scenes[who], progress=False, force_tolerance=1e-10,
                                       pressure_tolerance=1e-5)
        finally:
            turns.finish(who)

    for name in CALLS:
        setattr(nb.NumbaEngine, name, wrapped(name))
    try:
        t0 = time.perf_counter()
        workers = [threading.Thread(target=run, args=(w,)) for w in (0, 1)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        wall = time.perf_counter() - t0
    finally:
        for name, fn in originals.items():
            setattr(nb.NumbaEngine, name, fn)
    digest = [hashlib.sha1(np.ascontiguousarray(p.positions).tobytes()).hexdigest()
              for p in packings]
    total = [sum(t for _, t in spent[w]) for w in (0, 1)]
    same_calls = [c for c, _ in spent[0]] == [c for c, _ in spent[1]]
    per_call = [a[1] / b[1] for a, b in zip(*spent) if a[1] > 0.05] if same_calls else []
    return {"n": n, "seed": seed, "threads": threads, "pressure_Pa": pressure_pa,
            "steps": [p.steps for p in packings], "converged": [p.converged for p in packings],
            "engine_s": {"1": total[0], str(threads): total[1]}, "wall_s": wall,
            "calls": len(spent[0]), "same_calls": same_calls,
            "speedup": total[0] / total[1],
            "per_call_speedup_median": float(np.median(per_call)) if per_call else None,
            "per_call_speedup_range": [float(min(per_call)), float(max(per_call))]
            if per_call else None,
            "same_packing": packings[0].steps == packings[1].steps and digest[0] == digest[1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[32000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--pressure-pa", type=float, default=10.0)
    results_option(ap, "thread_jam_pairs.json")
    args = ap.parse_args(argv)
    args.results = results_file(args, "thread_jam_pairs.json")
    rows = []
    print(f"# {describe('both cores')}; bidisperse at {args.pressure_pa:g} Pa, LAMMPS' criteria, "
          f"1 and {args.threads} threads in turn, call by call")
    print(f"| N | seed | steps | 1 thread, s | {args.threads} threads, s | speed-up | per call, "
          "median [range] | same packing | the machine's ceiling, before / after |\n"
          "|---|---|---|---|---|---|---|---|---|")
    for n in args.n:
        for seed in args.seeds:
            before = probe(10)
            r = pair(n, seed, args.threads, args.pressure_pa)
            after = probe(10)
            r["ceiling"] = [before["ceiling_median"], after["ceiling_median"]]
            r["probes"] = [before, after]
            rows.append(r)
            rng = r["per_call_speedup_range"] or [float("nan")] * 2
            print(f"| {n} | {seed} | {r['steps'][0]} | {r['engine_s']['1']:.1f} | "
                  f"{r['engine_s'][str(args.threads)]:.1f} | **{r['speedup']:.2f}** | "
                  f"{r['per_call_speedup_median'] or float('nan'):.2f} "
                  f"[{rng[0]:.2f}–{rng[1]:.2f}] | {r['same_packing']} | "
                  f"{r['ceiling'][0]:.2f} / {r['ceiling'][1]:.2f} |", flush=True)
            args.results.parent.mkdir(parents=True, exist_ok=True)
            args.results.write_text(json.dumps({"machine": describe("both cores"),
                                                "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
