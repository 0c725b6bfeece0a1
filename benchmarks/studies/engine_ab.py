"""This checkout's engine against another git revision's, in one process, interleaved.

    python benchmarks/studies/engine_ab.py --rev 7ef6a9c [--rounds 4] [--core 0] [--backend numba]
        [--case "particles.n=2000 state.pressure_Pa=0.7697 run.tolerance=5e-7 run.seed=1" ...]

For a change that should leave trajectories as they are and only make them faster, the one
comparison the shared machine does not blur: both packages imported side by side (the other
revision's ``jamjax`` copied out of ``git archive`` and imported as ``jamjax_<rev>``; its
modules import each other relatively), one untimed warm-up jam each, then ``--rounds`` rounds of
every case, the order of the two alternating between rounds, one core. Prints per case the
steps of each (they must agree), the median times, the ratio of medians and the median of the
per-round ratios; writes benchmarks/results/<machine>/engine_ab.json (``--results``). Defaults: the
bidisperse N = 2000 jams of lammps_peer.py (P* = 1e-4, seeds 0 and 1) and of accuracy_vs_time.py
(10 Pa, seed 0).
"""

from __future__ import annotations

import argparse
import importlib
import io
import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, pin_to_core, results_file, results_option  # noqa: E402

CASES = [
    "particles.n=2000 state.pressure_Pa=0.7697 run.tolerance=5e-7 run.seed=0",
    "particles.n=2000 state.pressure_Pa=0.7697 run.tolerance=5e-7 run.seed=1",
    "particles.n=2000 state.pressure_Pa=10.0 run.seed=0",
]


def import_revision(rev: str, where: Path):
    """The package ``jamjax`` of git revision ``rev``, imported as ``jamjax_<rev>``."""
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "jamjax"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(where, filter="data")
    name = f"jamjax_{rev}"
    shutil.move(str(where / "jamjax"), str(where / name))
    sys.path.insert(0, str(where))
    return importlib.import_module(name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rev", required=True, help="the git revision to compare against")
    ap.add_argument("--case", nargs="+", default=CASES,
                    help="bidisperse scene overrides, one string per case")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--backend", default="numba")
    results_option(ap, "engine_ab.json")
    args = ap.parse_args(argv)
    args.results = results_file(args, "engine_ab.json")
    pin_to_core(args.core)
    import jamjax
    with tempfile.TemporaryDirectory() as tmp:
        other = import_revision(args.rev, Path(tmp))
        pkgs = {"this": jamjax, args.rev: other}
        for m in pkgs.values():        # compile or load the kernels, outside the timing
            m.jam(m.load_scene("bidisperse", m.parse_overrides(["particles.n=500"])),
                  backend=args.backend, progress=False)
        out = []
        for case in args.case:
            times = {k: [] for k in pkgs}
            steps = {}
            for r in range(args.rounds):
                order = list(pkgs.items()) if r % 2 == 0 else list(pkgs.items())[::-1]
                for name, m in order:
                    scene = m.load_scene("bidisperse", m.parse_overrides(case.split()))
                    t0 = time.perf_counter()
                    p = m.jam(scene, backend=args.backend, progress=False)
                    times[name].append(time.perf_counter() - t0)
                    steps[name] = int(p.steps)
            this, that = np.array(times["this"]), np.array(times[args.rev])
            row = dict(case=case, steps=steps, same_steps=len(set(steps.values())) == 1,
                       times=times, median_this=float(np.median(this)),
                       median_other=float(np.median(that)),
                       ratio_of_medians=float(np.median(this) / np.median(that)),
                       paired_median=float(np.median(this / that)))
            out.append(row)
            print(f"{case}\n  steps {steps}  this {row['median_this']:.2f} s  {args.rev} "
                  f"{row['median_other']:.2f} s  ratio {row['ratio_of_medians']:.3f} "
                  f"(paired {row['paired_median']:.3f})", flush=True)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(dict(machine=describe("one core"), rev=args.rev,
                                            backend=args.backend, rounds=args.rounds, runs=out),
                                       indent=1))
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
