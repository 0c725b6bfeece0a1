"""The README's main job, timed: ``jamjax jam bidisperse`` as a whole process, plots included.

    python benchmarks/default_run.py [--repeats 3]

Warm: numba's and JAX's caches as a user has them after a first run (one untimed run first),
median of ``--repeats``. Cold: a first run on a machine, with empty numba and JAX caches
(``NUMBA_CACHE_DIR`` and ``JAMJAX_CACHE_DIR`` pointed at fresh folders). Prints both and writes
benchmarks/results/<machine>/default_run.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe, results_file, results_option, results_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("default_run.json")     # main() sets it from --results


def timed(out: Path, env=None) -> float:
    cmd = [sys.executable, "-m", "jamjax", "jam", "bidisperse", "--out", str(out), "--force",
           "--quiet"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    results_option(ap, "default_run.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "default_run.json", read=False)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        cold_env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba"),
                        JAMJAX_CACHE_DIR=str(Path(tmp) / "jax"))
        cold = timed(out, cold_env)
        timed(out)                                   # the user's own caches, warm
        warm = [timed(out) for _ in range(args.repeats)]
        summary = json.loads((out / "summary.json").read_text())
    data = {"machine": describe(), "command": "jamjax jam bidisperse", "warm_s": warm,
            "warm_median_s": statistics.median(warm), "cold_s": cold,
            "steps": summary["steps"], "phi": summary["phi"], "backend": summary["backend"]}
    print(f"# machine: {data['machine']}")
    print(f"jamjax jam bidisperse: warm {min(warm):.2f}-{max(warm):.2f} s "
          f"(median of {len(warm)}: {data['warm_median_s']:.2f} s), cold {cold:.1f} s; "
          f"{data['steps']} steps on {data['backend']}, phi = {data['phi']:.4f}")
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    main()
