"""Whole ``jamjax jam`` processes, from ``python`` starting to the last file written, of one or
more source trees side by side (e.g. ``git worktree add /tmp/other <commit>``).

    python benchmarks/studies/cli_process.py [--trees DIR ...] [--seeds 0 1 ... 7] [--rounds 3]

Each run is ``python -m jamjax jam bidisperse`` at N = ``--n`` (2000), Π = ``--pressure-pa``
(0.7697 Pa: P* = 1e-4 of benchmarks/lammps_peer.py), seed s, run in the tree's directory (so
that its jamjax is the one imported), pinned to ``--core``, with every output (plots, GSD) or,
with ``--bare``, none (lammps_peer.py's whole-process row). A first run per tree fills its
numba and JAX caches (its jamjax byte-compiled first, ``machine.compile_bytecode``) and is not
counted; then per round and seed the trees run one after another, their order reversed every
other round, so that the machine's load falls on each alike. Per run: the process's wall time, the jam's own (summary.json ``wall_s``) and the
steps; per tree its commit, the medians, and the paired ratio of each tree to the first. Writes
benchmarks/results/<machine>/cli_process.json, with ``--bare`` cli_process_bare.json
(``--results``).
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import compile_bytecode, describe, results_file, results_option  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def run_once(tree: Path, seed: int, args, scratch: Path) -> dict:
    out = scratch / f"out_{tree.name}_{seed}"
    cmd = ["taskset", "-c", str(args.core), sys.executable, "-m", "jamjax", "jam", "bidisperse",
           "--set", f"particles.n={args.n}", "--set", f"state.pressure_Pa={args.pressure_pa!r}",
           "--set", f"run.seed={seed}", "--out", str(out), "--quiet", "--force"]
    if args.bare:
        cmd += ["--set", "output.plots=false", "--set", "output.gsd=none"]
    env = dict(os.environ, JAMJAX_CACHE_DIR=str(scratch / f"cache_{tree.name}"))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=str(tree), env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{tree}: {' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
    summary = json.loads((out / "summary.json").read_text())
    return {"tree": str(tree), "seed": seed, "process_wall_s": wall,
            "jam_wall_s": summary["wall_s"], "steps": summary["steps"],
            "converged": summary["converged"], "backend": summary["backend"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trees", type=Path, nargs="+", default=[ROOT])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--pressure-pa", type=float, default=0.7697)
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--bare", action="store_true", help="no plots and no GSD")
    results_option(ap, "cli_process.json (--bare: cli_process_bare.json)")
    args = ap.parse_args(argv)
    args.results = results_file(args, "cli_process_bare.json" if args.bare else "cli_process.json")
    trees = [t.resolve() for t in args.trees]
    if len({t.name for t in trees}) != len(trees):
        raise SystemExit("--trees: give directories with different names")
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        for tree in trees:
            compile_bytecode(tree)
            run_once(tree, args.seeds[0], args, scratch)          # fills the caches
        for r in range(args.rounds):
            for seed in args.seeds:
                for tree in (trees if r % 2 == 0 else trees[::-1]):
                    row = run_once(tree, seed, args, scratch) | {"round": r}
                    runs.append(row)
                    print(f"round {r} seed {seed} {tree.name:<16} {row['process_wall_s']:7.3f} s "
                          f"(jam {row['jam_wall_s']:.3f} s, {row['steps']} steps)", flush=True)
    table = []
    first = [x for x in runs if x["tree"] == str(trees[0])]
    for tree in trees:
        mine = [x for x in runs if x["tree"] == str(tree)]
        wall = np.array([x["process_wall_s"] for x in mine])
        jam = np.array([x["jam_wall_s"] for x in mine])
        paired = wall / np.array([x["process_wall_s"] for x in first])
        commit = subprocess.run(["git", "-C", str(tree), "describe", "--always", "--dirty"],
                                capture_output=True, text=True).stdout.strip()
        table.append({"tree": str(tree), "commit": commit, "process_wall_median_s": float(np.median(wall)),
                      "jam_wall_median_s": float(np.median(jam)),
                      "outside_jam_median_s": float(np.median(wall - jam)),
                      "paired_ratio_median": float(np.median(paired)),
                      "steps": dict(sorted({x["seed"]: x["steps"] for x in mine}.items()))})
    same = all(row["steps"] == table[0]["steps"] for row in table)
    print(f"\n{'tree':<28} {'process':>9} {'jam':>8} {'outside':>8} {'ratio':>7}")
    for row in table:
        print(f"{Path(row['tree']).name:<28} {row['process_wall_median_s']:8.3f}s "
              f"{row['jam_wall_median_s']:7.3f}s {row['outside_jam_median_s']:7.3f}s "
              f"{row['paired_ratio_median']:7.3f}")
    print("the same steps per seed in every tree" if same else "STEPS DIFFER between trees")
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps({
        "machine": describe(f"one core (taskset -c {args.core})"), "n": args.n,
        "pressure_Pa": args.pressure_pa, "bare": args.bare, "rounds": args.rounds,
        "same_steps": same, "table": table, "runs": runs}, indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
