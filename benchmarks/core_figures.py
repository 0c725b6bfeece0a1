"""The core issue's figures: the paper's presets jammed with the default protocol.

Runs the bidisperse preset (N = 2000, float64, tol 1e-8) at Π = 1 Pa and 1 kPa for 3 seeds,
and the polydisperse (10 Pa) and experiment (125 Pa) presets for 3 seeds; prints a table,
writes benchmarks/results/<machine>/core_figures.json and the P(f)/network plots of seed 0 into
docs/figures/. Each run is one process (``jamjax jam``; the numba engine runs on one core),
so wall times include import and compilation as a user sees them.

    python benchmarks/core_figures.py            # ~15 min on the 2-core CI machine
    python benchmarks/core_figures.py --quick    # N = 500
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import FIGURES, describe, results_file, results_option

ROOT = Path(__file__).resolve().parents[1]
CASES = [
    ("bidisperse", {"state.pressure_Pa": 1.0}),
    ("bidisperse", {"state.pressure_Pa": 1000.0}),
    ("polydisperse", {}),
    ("experiment", {}),
]


def run_case(preset, overrides, seed, n, out):
    sets = [f"{k}={v}" for k, v in overrides.items()] + [f"run.seed={seed}"]
    if n:
        sets.append(f"particles.n={n}")
    cmd = [sys.executable, "-m", "jamjax", "jam", preset, "--out", str(out), "--quiet", "--force"]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if not (out / "summary.json").exists():
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    data = json.loads((out / "summary.json").read_text())
    data["process_s"] = wall
    data["command"] = "jamjax jam " + preset + "".join(f" --set {s}" for s in sets)
    return data


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="N = 500 instead of the presets' 2000")
    ap.add_argument("--seeds", type=int, default=3)
    results_option(ap, "core_figures.json")
    args = ap.parse_args()
    n = 500 if args.quick else None
    machine = describe("one core per run")
    print(f"# machine: {machine}")
    print(f"{'case':<28} {'seed':>4} {'conv':>5} {'steps':>7} {'wall s':>7} {'proc s':>7} "
          f"{'phi':>7} {'Z_nr':>6} {'rattl':>6} {'|P/Pi-1|':>9} {'maxres':>9} {'n':>12}")
    rows = []
    tmp = Path(tempfile.mkdtemp())
    for preset, overrides in CASES:
        for seed in range(args.seeds):
            out = tmp / f"{preset}-{seed}-{len(rows)}"
            d = run_case(preset, overrides, seed, n, out)
            label = preset + "".join(f" {v:g}Pa" for v in overrides.values())
            d["case"] = label
            rows.append(d)
            print(f"{label:<28} {seed:>4} {str(d['converged']):>5} {d['steps']:>7} {d['wall_s']:>7.1f} "
                  f"{d['process_s']:>7.1f} {d['phi']:>7.4f} {d['Z_no_rattlers']:>6.3f} "
                  f"{d['rattler_fraction']:>6.3f} {abs(d['pressure_Pa'] / d['pressure_target_Pa'] - 1):>9.1e} "
                  f"{d['max_force_residual']:>9.1e} {d['fit_n']:>6.3f}±{d['fit_n_err']:.3f}", flush=True)
            if seed == 0 and not args.quick:
                tag = label.replace(" ", "_")
                for name in ("pf.png", "network.png"):
                    if (out / name).exists():
                        shutil.copy(out / name, FIGURES / f"{tag}_{name}")
    keep = ("case", "command", "seed", "converged", "status", "steps", "wall_s", "process_s", "phi",
            "Z", "Z_no_rattlers", "Z_isostatic", "n_rattlers", "rattler_fraction", "pressure_Pa",
            "pressure_target_Pa", "pressure_reduced", "max_force_residual", "fit_n", "fit_n_err",
            "tail_slope", "stress_anisotropy", "n_particles", "mean_radius_um")
    result = {"machine": machine, "quick": args.quick,
              "rows": [{k: r.get(k) for k in keep} for r in rows]}
    name = "core_figures_quick.json" if args.quick else "core_figures.json"
    results_file(args, name).write_text(json.dumps(result, indent=1) + "\n")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
