"""What a jamjax process spends before and around its first step: imports and a 10-step CLI run.

    python benchmarks/startup.py [--core 0] [--rounds 5]

Each row is a fresh ``python`` process (median of ``--rounds``, pinned to one core): the
interpreter alone, ``import numpy``, ``import ml_dtypes`` (jax's dtype extension, which every
``import jax`` imports), ``import jax``, ``import numba``, ``import jamjax``, and
``python -m jamjax jam bidisperse`` (N = 2000, 10 steps, no plots or GSD, the compilation cache
warm after a first run that is not counted; jamjax's modules byte-compiled first,
``machine.compile_bytecode``): the start-up that docs/performance.md §1's
whole-process ratio pays on top of the jam. Writes benchmarks/results/<machine>/startup.json (``--results``), one entry
per ml_dtypes release measured: ``pip install 'ml_dtypes<0.7'``, run it, ``pip install -U
ml_dtypes``, run it again. jamjax does not bound ml_dtypes itself (SPEC §4: a version bound only
for a known incompatibility; 0.7.0 costs start-up time, it is not incompatible).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import compile_bytecode, describe, results_file, results_option  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd, core, env) -> float:
    """Wall time of ``cmd`` on ``core``; the CLI row's 10 steps do not converge, so its exit
    status is 1 (SPEC §4: not converged) and that is accepted."""
    t0 = time.perf_counter()
    proc = subprocess.run(["taskset", "-c", str(core), *cmd], env=env, cwd=str(ROOT),
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in ((0, 1) if "jamjax" in cmd[1:3] else (0,)):
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
    return wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=5)
    results_option(ap, "startup.json")
    args = ap.parse_args(argv)
    args.results = results_file(args, "startup.json")
    py = sys.executable
    compile_bytecode()
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, JAMJAX_CACHE_DIR=str(Path(tmp) / "cache"))
        cli = [py, "-m", "jamjax", "jam", "bidisperse", "--set", "particles.n=2000",
               "--set", "state.pressure_Pa=0.7697", "--set", "run.max_steps=10",
               "--set", "output.plots=false", "--set", "output.gsd=none",
               "--out", str(Path(tmp) / "out"), "--quiet", "--force"]
        rows = [("python -c pass", [py, "-c", "pass"]),
                ("import numpy", [py, "-c", "import numpy"]),
                ("import ml_dtypes", [py, "-c", "import numpy, ml_dtypes"]),
                ("import jax", [py, "-c", "import jax"]),
                ("import numba", [py, "-c", "import numba"]),
                ("import jamjax", [py, "-c", "import jamjax"]),
                ("jamjax jam, 10 steps (warm cache)", cli)]
        timed(cli, args.core, env)          # fills the compilation caches
        out = []
        for label, cmd in rows:
            walls = [timed(cmd, args.core, env) for _ in range(args.rounds)]
            out.append({"row": label, "median_s": float(np.median(walls)), "all_s": walls})
            print(f"{label:<36} {np.median(walls):7.3f} s   ({min(walls):.3f}-{max(walls):.3f})")
    import importlib.metadata as md
    versions = {k: md.version(k) for k in ("numpy", "ml_dtypes", "jax", "numba")}
    print("versions:", versions)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    old = json.loads(args.results.read_text()) if args.results.exists() else {}
    runs = old.get("by_ml_dtypes", {})      # one entry per ml_dtypes release measured
    runs[versions["ml_dtypes"]] = {"machine": describe(), "core": args.core,
                                   "rounds": args.rounds, "versions": versions, "rows": out}
    args.results.write_text(json.dumps({"by_ml_dtypes": runs}, indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
