"""What two threads can gain on this machine at this moment: the same serial work on core 0 alone,
on core 1 alone, and on both at once.

    python benchmarks/studies/vcpu_pair.py [--rounds 20] [--repeat 3] [--pause 20]

The work is a pair pass's shape (8 000 values, 12 gathers each within ±64 places), 400 passes a
call, compiled with numba (nogil). Per round: one call pinned to core 0, one pinned to core 1,
then two at once, one per core, on arrays of their own (two Python threads: no data shared). A
round's ceiling is 2 t_alone / t_both, with t_alone the faster core alone and t_both the slower
of the two at once: the speed-up that two threads of any program doing this work could reach in
that round. ``--repeat`` probes, ``--pause`` seconds apart. Prints µs per pass per round and the
median ceiling; writes benchmarks/results/<machine>/vcpu_pair.json (``--results``).
``probe()`` is what benchmarks/studies/thread_jam_pairs.py runs beside its jams.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, results_file, results_option  # noqa: E402

_KERNEL = None


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        from numba import njit

        @njit(nogil=True)
        def passes(x, f, nb, count):
            for _ in range(count):
                for i in range(x.shape[0]):
                    acc = 0.0
                    for k in range(nb.shape[1]):
                        d = x[i] - x[nb[i, k]]
                        acc += d * d
                    f[i] = acc

        _KERNEL = passes
    return _KERNEL


def probe(rounds: int = 20, n: int = 8000, count: int = 400) -> dict:
    """µs per pass on core 0 alone, core 1 alone and both at once, per round, and the ceiling
    2 t_alone / t_both (module docstring). Restores the calling thread's affinity."""
    import numpy as np

    passes = _kernel()
    rng = np.random.default_rng(0)

    def arrays():
        x = rng.random(n)
        nb = np.clip(np.arange(n)[:, None] + rng.integers(-64, 65, (n, 12)), 0, n - 1)
        return x, np.zeros(n), nb

    mine = [arrays(), arrays()]
    passes(*mine[0], 1)
    before = os.sched_getaffinity(0)

    def timed(core, arrs, out=None):
        os.sched_setaffinity(0, {core})
        t = time.perf_counter()
        passes(*arrs, count)
        us = (time.perf_counter() - t) / count * 1e6
        if out is not None:
            out[core] = us
        return us

    rows = []
    try:
        for _ in range(rounds):
            alone = [timed(0, mine[0]), timed(1, mine[0])]
            out = {}
            other = threading.Thread(target=timed, args=(1, mine[1], out))
            other.start()
            timed(0, mine[0], out)
            other.join()
            both = [out[0], out[1]]
            rows.append({"alone": alone, "both": both, "ceiling": 2 * min(alone) / max(both)})
    finally:
        os.sched_setaffinity(0, before)
    return {"rounds": rows, "ceiling_median": float(np.median([r["ceiling"] for r in rows])),
            "alone_median": [float(np.median([r["alone"][c] for r in rows])) for c in (0, 1)],
            "both_median": float(np.median([max(r["both"]) for r in rows]))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pause", type=float, default=20.0)
    results_option(ap, "vcpu_pair.json")
    args = ap.parse_args(argv)
    args.results = results_file(args, "vcpu_pair.json")
    probes = []
    for p in range(args.repeat):
        if p:
            time.sleep(args.pause)
        r = probe(args.rounds)
        r["time"] = time.strftime("%Y-%m-%d %H:%M:%S")
        probes.append(r)
        print(f"# probe {p} at {r['time']}: µs per pass, core 0 alone / core 1 alone / both at "
              "once (the slower)")
        print(" ".join(f"{q['alone'][0]:.0f}/{q['alone'][1]:.0f}/{max(q['both']):.0f}"
                       for q in r["rounds"]))
        print(f"medians: core 0 alone {r['alone_median'][0]:.1f}, core 1 alone "
              f"{r['alone_median'][1]:.1f}, both at once {r['both_median']:.1f}; ceiling "
              f"**{r['ceiling_median']:.2f}x**", flush=True)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps({"machine": describe("both cores"), "probes": probes},
                                       indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
