"""``jamjax jam`` beside an independent LAMMPS driver of the fixed-pressure jam, whole processes
and loops, alternating on one core.

    LD_LIBRARY_PATH=$VIRTUAL_ENV/lib python benchmarks/studies/planners_driver.py \\
        [--driver ../shared/peers/lammps/run_lammps_pfix.py] [--seeds 1 2 3 4 5] [--rounds 2]

The driver is not part of jamjax and is not copied into it: ``--driver`` names its script (the
planners' ``run_lammps_pfix.py``: bidisperse spheres from NumPy's ``default_rng(seed)`` at
φ = 0.60, compressed to 0.66, a secant loop on φ around fixed-volume CG, inner tolerance 1e-8
while |P/Π − 1| > 1e-2, then 1e-10, until |P/Π − 1| < 1e-5; K = 1, P* = P σ/K with σ = 2). It
runs with ``--inner cg --Pstar P* --seed s`` and reports its own LAMMPS loop (``wall_s_total``:
set-up, every minimisation and the secant) and iterations; jamjax runs the scene its README
names for it, ``jamjax jam bidisperse`` at Π = 0.7697 Pa (P* = 1e-4), ``run.tolerance`` 5e-7,
seed s, with no plots and no GSD (benchmarks/lammps_peer.py's whole-process row; ``--outputs``: all). The
two codes start from their own random states (the seeds name different packings), so only the
ratios of medians over seeds mean anything, not a seed's pair.

Per round and seed: the driver's process, then jamjax's (the order reversed every other round),
each pinned to ``--core`` and timed from its start to its exit; a first jamjax run fills the
numba cache and is not counted, and jamjax is byte-compiled first (``machine.compile_bytecode``).
Prints each run and the medians, with the ratios jamjax / driver: the jam (summary.json
``wall_s``) over the driver's loop, and process over process. Writes
benchmarks/results/<machine>/planners_driver.json (``--results``).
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
from lammps_driver import K_SPRING, PA_PER_PHAT  # noqa: E402
from machine import compile_bytecode, describe, results_file, results_option  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DRIVER = ROOT.parent / "shared" / "peers" / "lammps" / "run_lammps_pfix.py"


def pressure_pa(p_star: float) -> float:
    """jamjax's Π in Pa of P* = P·2⟨R⟩/K (lammps_peer.py's p̂ = P* K/2; 0.7697 Pa at 1e-4)."""
    return p_star * K_SPRING / 2.0 * PA_PER_PHAT


def timed(cmd, env, cwd) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=str(cwd), capture_output=True, text=True)
    return time.perf_counter() - t0, proc


def driver_run(seed: int, args) -> dict:
    cmd = ["taskset", "-c", str(args.core), sys.executable, str(args.driver), "--inner", "cg",
           "--Pstar", repr(args.pstar), "--seed", str(seed), "--n", str(args.n)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    wall, proc = timed(cmd, env, args.driver.parent)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise SystemExit(f"the driver failed (is LD_LIBRARY_PATH=$VIRTUAL_ENV/lib set?): "
                         f"{proc.stderr.strip()[-500:]}")
    res = json.loads(lines[-1][len("RESULT "):])
    chk = res.get("check", {})
    return {"code": "driver", "seed": seed, "process_wall_s": wall,
            "loop_s": res["wall_s_total"], "lammps_loop_s": res["lammps_loop_s"],
            "iterations": res["iterations_total"], "outer_steps": res["outer_steps"],
            "phi": chk.get("phi"), "P_star": chk.get("P_star"), "Z": chk.get("Z")}


def jamjax_run(seed: int, args, scratch: Path) -> dict:
    out = scratch / f"out_{seed}"
    cmd = ["taskset", "-c", str(args.core), sys.executable, "-m", "jamjax", "jam", "bidisperse",
           "--set", f"particles.n={args.n}", "--set", f"state.pressure_Pa={pressure_pa(args.pstar)!r}",
           "--set", f"run.tolerance={args.tolerance!r}", "--set", f"run.seed={seed}",
           "--out", str(out), "--quiet", "--force"]
    if args.bare:
        cmd += ["--set", "output.plots=false", "--set", "output.gsd=none"]
    env = dict(os.environ, JAMJAX_CACHE_DIR=str(scratch / "cache"))
    wall, proc = timed(cmd, env, ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
    summary = json.loads((out / "summary.json").read_text())
    return {"code": "jamjax", "seed": seed, "process_wall_s": wall, "loop_s": summary["wall_s"],
            "steps": summary["steps"], "phi": summary.get("phi"), "Z": summary.get("Z"),
            "backend": summary["backend"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--driver", type=Path, default=DRIVER)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--pstar", type=float, default=1e-4)
    ap.add_argument("--tolerance", type=float, default=5e-7)
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--outputs", dest="bare", action="store_false",
                    help="jamjax writes every output (default: no plots and no GSD)")
    results_option(ap, "planners_driver.json")
    args = ap.parse_args(argv)
    args.driver = args.driver.resolve()
    if not args.driver.exists():
        raise SystemExit(f"--driver {args.driver}: no such file (the planners' LAMMPS driver)")
    args.results = results_file(args, "planners_driver.json")
    compile_bytecode()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        jamjax_run(args.seeds[0], args, scratch)                    # fills the numba cache
        for r in range(args.rounds):
            for seed in args.seeds:
                legs = (lambda: driver_run(seed, args), lambda: jamjax_run(seed, args, scratch))
                for leg in (legs if r % 2 == 0 else legs[::-1]):
                    row = leg()
                    runs.append(row | {"round": r})
                    print(f"round {r} seed {seed} {row['code']:<7} process {row['process_wall_s']:7.3f} s"
                          f"  loop {row['loop_s']:7.3f} s  "
                          f"{row.get('iterations', row.get('steps'))} "
                          f"{'CG iterations' if row['code'] == 'driver' else 'FIRE steps'}",
                          flush=True)

    def med(code, key):
        return float(np.median([x[key] for x in runs if x["code"] == code]))

    table = {code: {"process_wall_median_s": med(code, "process_wall_s"),
                    "loop_median_s": med(code, "loop_s")} for code in ("jamjax", "driver")}
    ratios = {"loop": table["jamjax"]["loop_median_s"] / table["driver"]["loop_median_s"],
              "process": (table["jamjax"]["process_wall_median_s"]
                          / table["driver"]["process_wall_median_s"])}
    print(f"\nmedians: jamjax jam {table['jamjax']['loop_median_s']:.3f} s, process "
          f"{table['jamjax']['process_wall_median_s']:.3f} s; driver loop "
          f"{table['driver']['loop_median_s']:.3f} s, process "
          f"{table['driver']['process_wall_median_s']:.3f} s")
    print(f"jamjax / driver: jam / loop {ratios['loop']:.3f}, process / process "
          f"{ratios['process']:.3f}")
    args.results.write_text(json.dumps({
        "machine": describe(f"one core (taskset -c {args.core})"), "driver": str(args.driver),
        "n": args.n, "pstar": args.pstar, "jamjax_tolerance": args.tolerance, "bare": args.bare,
        "rounds": args.rounds, "seeds": args.seeds, "medians": table, "ratios": ratios,
        "runs": runs}, indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
