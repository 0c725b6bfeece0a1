"""The paper's simulation figure as a sweep: bidisperse and polydisperse presets, N = 2000,
Π ∈ {1, 10, 100, 1000} Pa × 4 seeds, with ``jamjax sweep`` (two worker processes, one core
each); and the vmapped ensemble against a Python loop over the same seeds.

    python benchmarks/sweep_figures.py                 # ~1 h on two cores
    python benchmarks/sweep_figures.py --n 500 --seeds 2
    python benchmarks/sweep_figures.py --replot        # the figures from the kept JSON

Prints per preset and Π: φ, Z (no rattlers) and the fitted n (mean ± sd over seeds), the
pooled fit, the tail depletion, steps and wall time; writes
benchmarks/results/<machine>/sweep_figures.json (``--results``; N ≠ 2000: sweep_figures_n<N>.json)
and docs/figures/sweep_{pf,z_phi_n}.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import FIGURES, describe, results_file, results_option

PRESETS = ("bidisperse", "polydisperse")


def run_sweep(preset: str, n: int, seeds: int, pressures, out: Path, workers: int) -> float:
    spec = out.parent / f"{preset}.toml"
    spec.write_text(f'scene = "{preset}"\nseeds = {seeds}\nbatch_size = {seeds}\n[grid]\n'
                    f'"state.pressure_Pa" = {list(pressures)}\n[set]\n"particles.n" = {n}\n')
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "jamjax", "sweep", str(spec), "--out", str(out),
                    "--workers", str(workers), "--quiet"], check=False)
    return time.perf_counter() - t0


def pooled(point_dir: Path):
    import jamjax.observables as obs  # noqa: F401

    forces = []
    for d in sorted(point_dir.glob("seed-*")):
        c = np.load(d / "contacts.npz")
        f = c["force"][c["force_bearing"]]
        forces.append(f / f.mean())
    return np.concatenate(forces)


def tail_depletion(f, fit_n):
    """Observed number of forces above 3⟨f⟩ over the number the fitted Gamma law predicts."""
    from scipy import stats

    k = fit_n + 1
    return float(np.sum(f > 3) / (f.size * stats.gamma(k, scale=1 / k).sf(3)))


def throughput(n: int, seeds: int, pressure: float) -> dict:
    """Packings per second: one vmapped ensemble vs a loop of jam() over the same seeds, in
    this process (compiled once before timing)."""
    import jamjax

    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": n, "state.pressure_Pa": pressure})
    jamjax.ensemble(scene, seeds, progress=False)  # compile
    jamjax.jam(scene, 0, progress=False)
    t0 = time.perf_counter()
    ens = jamjax.ensemble(scene, seeds, progress=False)
    t_ens = time.perf_counter() - t0
    t0 = time.perf_counter()
    loop = [jamjax.jam(scene, k, progress=False) for k in range(seeds)]
    t_loop = time.perf_counter() - t0
    return {"n": n, "replicas": seeds, "pressure_Pa": pressure,
            "ensemble_s": t_ens, "loop_s": t_loop, "ensemble_steps": ens.steps.tolist(),
            "loop_steps": [p.steps for p in loop],
            "ensemble_packings_per_s": seeds / t_ens, "loop_packings_per_s": seeds / t_loop,
            "ratio_ensemble_over_loop": (seeds / t_ens) / (seeds / t_loop)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--pressures", default="1,10,100,1000")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="keep the sweep directories here")
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--presets", default=",".join(PRESETS),
                    help="run these presets only; the others are kept from the existing JSON")
    ap.add_argument("--replot", action="store_true", help="the figures from the kept JSON")
    results_option(ap, "sweep_figures.json")
    args = ap.parse_args()
    name = "sweep_figures.json" if args.n == 2000 else f"sweep_figures_n{args.n}.json"
    if args.replot:
        return plot(json.loads(results_file(args, name, read=True).read_text()))
    run_presets = [p for p in args.presets.split(",") if p]
    pressures = [float(x) for x in args.pressures.split(",")]
    base = args.out or Path(tempfile.mkdtemp())
    base.mkdir(parents=True, exist_ok=True)
    machine = describe()
    print(f"# machine: {machine}; N = {args.n}, {args.seeds} seeds, {args.workers} worker processes")
    previous = results_file(args, name)
    result = {"machine": machine, "n": args.n, "seeds": args.seeds, "presets": {}}
    if set(run_presets) != set(PRESETS) and previous.exists():
        result = json.loads(previous.read_text())
        for entry in result["presets"].values():
            entry.setdefault("seeds", result.get("seeds"))
    for preset in run_presets:
        out = base / preset
        wall = run_sweep(preset, args.n, args.seeds, pressures, out, args.workers)
        with open(out / "results.csv") as fh:
            rows = list(csv.DictReader(fh))
        points = []
        print(f"\n{preset}: sweep wall time {wall:.0f} s")
        print(f"{'Pi (Pa)':>8} {'phi':>15} {'Z_no_rattlers':>15} {'n':>13} {'pooled n':>14} "
              f"{'tail':>6} {'steps':>14} {'conv':>5}")
        for k, P in enumerate(pressures):
            rs = [r for r in rows if float(r["state.pressure_Pa"]) == P]
            val = lambda key: np.array([float(r[key]) for r in rs if r[key] not in ("", None)])  # noqa: E731
            pdir = next((out / "points").glob(f"p{k:03d}-*"))
            point = json.loads((pdir / "point.json").read_text())
            f = pooled(pdir)
            entry = {"pressure_Pa": P, "phi": [val("phi").mean(), val("phi").std(ddof=1)],
                     "Z_no_rattlers": [val("Z_no_rattlers").mean(), val("Z_no_rattlers").std(ddof=1)],
                     "fit_n": [val("fit_n").mean(), val("fit_n").std(ddof=1)],
                     "pooled_fit_n": [point["pooled_fit_n"], point["pooled_fit_n_err"]],
                     "tail_depletion": tail_depletion(f, point["pooled_fit_n"]),
                     "steps": val("steps").astype(int).tolist(),
                     "converged": sum(r["converged"] == "True" for r in rs), "replicas": len(rs),
                     "forces": np.histogram(f, bins=40, range=(0, 4), density=True)[0].tolist()}
            points.append(entry)
            print(f"{P:>8g} {entry['phi'][0]:>8.4f}±{entry['phi'][1]:.4f} "
                  f"{entry['Z_no_rattlers'][0]:>8.3f}±{entry['Z_no_rattlers'][1]:.3f} "
                  f"{entry['fit_n'][0]:>6.3f}±{entry['fit_n'][1]:.3f} "
                  f"{entry['pooled_fit_n'][0]:>7.3f}±{entry['pooled_fit_n'][1]:.3f} "
                  f"{entry['tail_depletion']:>6.2f} {int(np.median(entry['steps'])):>14} "
                  f"{entry['converged']}/{entry['replicas']}", flush=True)
        result["presets"][preset] = {"wall_s": wall, "points": points, "seeds": args.seeds}
    if not args.skip_throughput:
        tp = throughput(args.n, args.seeds, 10.0)
        result["throughput"] = tp
        print(f"\nthroughput, bidisperse N = {args.n}, {args.seeds} seeds at 10 Pa, one process: "
              f"ensemble {tp['ensemble_packings_per_s']:.4f}/s, loop {tp['loop_packings_per_s']:.4f}/s, "
              f"ratio {tp['ratio_ensemble_over_loop']:.2f}")
    previous.write_text(json.dumps(result, indent=1) + "\n")
    plot(result)


def plot(result):
    """Pooled P(f) per preset and Π (sweep_pf.png); Z, φ and n against Π (sweep_z_phi_n.png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    centres = (np.arange(40) + 0.5) * 0.1
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for ax, preset in zip(axes, PRESETS):
        for pt in result["presets"][preset]["points"]:
            ax.semilogy(centres, np.maximum(pt["forces"], 1e-5), "o-", ms=3,
                        label=f"Π = {pt['pressure_Pa']:g} Pa, n = {pt['pooled_fit_n'][0]:.2f}")
        ax.set_ylim(1e-4, 2)
        ax.set_xlabel(r"$f/\langle f\rangle$")
        ax.set_ylabel("P(f)")
        seeds = result["presets"][preset].get("seeds", result["seeds"])
        ax.set_title(f"{preset}, N = {result['n']}, {seeds} seeds pooled", fontsize=10)
        ax.legend(frameon=False, fontsize=8)
    fig.suptitle(result["machine"], fontsize=9)
    fig.savefig(FIGURES / "sweep_pf.png", dpi=150)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    for preset in PRESETS:
        pts = result["presets"][preset]["points"]
        P = [p["pressure_Pa"] for p in pts]
        for ax, key, label in zip(axes, ("Z_no_rattlers", "phi", "fit_n"), ("⟨Z⟩ (no rattlers)", "φ", "fitted n")):
            ax.errorbar(P, [p[key][0] for p in pts], yerr=[p[key][1] for p in pts], fmt="o-",
                        capsize=3, label=preset)
            ax.set_xscale("log")
            ax.set_xlabel("Π (Pa)")
            ax.set_ylabel(label)
    axes[0].axhline(6, color="k", ls=":", lw=1)
    axes[0].legend(frameon=False)
    fig.suptitle(result["machine"], fontsize=9)
    fig.savefig(FIGURES / "sweep_z_phi_n.png", dpi=150)
    print(f"wrote {FIGURES / 'sweep_pf.png'} and {FIGURES / 'sweep_z_phi_n.png'}")


if __name__ == "__main__":
    main()
