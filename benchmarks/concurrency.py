"""Two ``jamjax jam`` processes at once on a 2-core machine against one alone: does each keep
its solo speed (the OS spreads them over the cores; jamjax pins nothing)?

    python benchmarks/concurrency.py [--repeats 3] [--preset bidisperse] [--seeds 1 2]

Per repeat: seed 1 alone, then seeds 1 and 2 started together; each a whole CLI process
(``python -m jamjax jam PRESET --set run.seed=S --set output.plots=false``, warm caches: one
untimed run of each seed first), timed from start to exit. Prints the medians and the ratio
solo / concurrent for seed 1 (1 = no slow-down), and writes benchmarks/results/<machine>/concurrency.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe, results_file, results_option, results_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("concurrency.json")     # main() sets it from --results


def command(preset, seed, out):
    return [sys.executable, "-m", "jamjax", "jam", preset, "--set", f"run.seed={seed}",
            "--set", "output.plots=false", "--out", str(out), "--quiet", "--force"]


def timed(cmds):
    """Start every command at once; each one's wall time to its exit."""
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for c in cmds]
    times = [None] * len(procs)
    while any(t is None for t in times):
        for k, p in enumerate(procs):
            if times[k] is None and p.poll() is not None:
                times[k] = time.perf_counter() - t0
                if p.returncode != 0:
                    raise RuntimeError(p.stderr.read().decode()[-2000:])
        time.sleep(0.005)
    return times


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--preset", default="bidisperse")
    ap.add_argument("--seeds", type=int, nargs=2, default=[1, 2])
    results_option(ap, "concurrency.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "concurrency.json", read=False)
    a, b = args.seeds
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        timed([command(args.preset, a, out / "a"), command(args.preset, b, out / "b")])  # warm
        solo, pair_a, pair_b = [], [], []
        for _ in range(args.repeats):
            solo.append(timed([command(args.preset, a, out / "solo")])[0])
            ta, tb = timed([command(args.preset, a, out / "a"), command(args.preset, b, out / "b")])
            pair_a.append(ta)
            pair_b.append(tb)
        steps = {s: json.loads((out / d / "summary.json").read_text())["steps"]
                 for s, d in ((a, "a"), (b, "b"))}
    med = statistics.median
    data = {"machine": describe(),
            "preset": args.preset, "seeds": [a, b], "steps": steps, "solo_s": solo,
            "concurrent_s": {str(a): pair_a, str(b): pair_b},
            "ratio_solo_over_concurrent": med(solo) / med(pair_a)}
    print(f"# {data['machine']}; {args.preset}, whole processes, medians of {args.repeats}")
    print(f"seed {a} alone {med(solo):.2f} s; together with seed {b}: seed {a} {med(pair_a):.2f} s, "
          f"seed {b} {med(pair_b):.2f} s; seed {a} keeps {data['ratio_solo_over_concurrent']:.2f}x "
          f"its solo speed (steps: {steps})")
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    main()
