"""Force evaluations to quench a random start at fixed volume, against N: jamjax's FIRE beside
LAMMPS' FIRE and CG (is it FIRE that needs more steps at large N?).

The random quench is where the pressure continuation's first stage and LAMMPS' secant loop both
begin (benchmarks/jam_scaling.py): ``bidisperse`` droplets (radii 1.05 / 0.95), jamjax's random
start of the seed at φ = 0.66 (``jamjax.random_start``, written for LAMMPS with %.17g), relaxed
at that fixed volume to max_i |F_i| < 1e-10 σ⟨R⟩ by

* jamjax: ``jamjax.relax`` (FIRE 2.0, the numba engine, ``force_tolerance`` = 1e-10 and
  run.tolerance = 1e-13, so that the absolute criterion stops it), in this process after an
  untimed call at N = 64 (compilation excluded);
* LAMMPS (benchmarks/lammps_driver.py, one serial process per job): ``min_style fire``
  (FIRE 2.0; ``timestep`` = jamjax's dt_max/10 so that its tmax = 10 gives jamjax's dt_max)
  and ``min_style cg`` (Polak–Ribière, quadratic line search), ``min_modify norm max dmax 0.1``.

One core: this process pins itself (``--core``) and LAMMPS' workers pin themselves to it.
Iterations and force evaluations do not depend on the machine; times do (medians of the seeds).

    python benchmarks/studies/quench_scaling.py --n 2000 4000 8000 16000 --seeds 0 1 2
    python benchmarks/studies/quench_scaling.py --replot

Writes benchmarks/results/<machine>/quench_scaling.json (merged by (N, seed); ``--results``) and
docs/figures/quench_scaling.png. Skips the LAMMPS legs (with a message) when LAMMPS cannot be
imported.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from lammps_driver import FTOL  # noqa: E402  (max|F| < 1e-10, lammps_peer.py's criterion)
from machine import (FIGURES, describe, merge_row, n_ticks, pin_to_core,  # noqa: E402
                     power_exponent as _fit, results_file, results_option, save_figure)

FIGURE = FIGURES / "quench_scaling.png"
PHI = 0.66


def _scene(n, seed):
    from jamjax.scene import load_scene
    return load_scene("bidisperse", {"particles.n": n, "state.volume_fraction": PHI,
                                     "run.seed": seed, "run.tolerance": 1e-13,
                                     "run.max_steps": 5_000_000, "run.backend": "numba"})


def jamjax_leg(n, seed):
    import jamjax
    scene = _scene(n, seed)
    start = jamjax.random_start(scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        p = jamjax.relax(scene, start.positions_um, start.box_um, start.radii_um, progress=False,
                         force_tolerance=FTOL)
        wall = time.perf_counter() - t0
    return dict(steps=int(p.steps), evaluations=int(p.steps), wall_s=wall,
                converged=bool(p.converged))


def lammps_leg(n, seed, style, core, time_cap):
    import jamjax
    from lammps_driver import lammps_job, run_lammps, write_data_file
    start = jamjax.random_start(_scene(n, seed))
    ell = float(np.mean(start.radii_um))
    work = Path(tempfile.mkdtemp(prefix="quench_scaling_"))
    try:
        types = write_data_file(work / "start.data", start.positions_um / ell,
                                float(start.box_um[0] / ell), start.radii_um / ell)
        job = lammps_job(style, work / "start.data", types, core, maxiter=5_000_000,
                         time_cap=time_cap)
        r = run_lammps(job, work, f"{style}_n{n}_s{seed}", time_cap)
        return {k: r.get(k) for k in ("ok", "error", "iterations", "evaluations", "wall_s",
                                      "force_criterion_met", "stop")}
    finally:
        shutil.rmtree(work, ignore_errors=True)


LEGS = (("jamjax", "jamjax FIRE", "o-"), ("lammps_fire", "LAMMPS FIRE", "s--"),
        ("lammps_cg", "LAMMPS CG", "^-."))


def table(rows):
    print(f"{'N':>7} {'seeds':>5} | " + " | ".join(f"{lab:>26}" for _, lab, _ in LEGS))
    print(f"{'':>7} {'':>5} | " + " | ".join(f"{'evaluations (median)':>18} {'s':>7}"
                                            for _ in LEGS))
    out = {}
    for n in sorted({r["n"] for r in rows}):
        sub = [r for r in rows if r["n"] == n]
        cells = []
        for key, _, _ in LEGS:
            ok = [r[key] for r in sub if r.get(key, {}).get("evaluations")]
            ev = np.median([x["evaluations"] for x in ok]) if ok else float("nan")
            wt = np.median([x["wall_s"] for x in ok]) if ok else float("nan")
            out.setdefault(key, []).append((n, ev, wt))
            cells.append(f"{ev:18.0f} {wt:7.1f}")
        print(f"{n:7d} {len(sub):5d} | " + " | ".join(cells))
    for key, lab, _ in LEGS:
        pts = [(n, e, w) for n, e, w in out.get(key, []) if np.isfinite(e)]
        if len(pts) > 1:
            print(f"{lab}: evaluations ∝ N^{_fit([p[0] for p in pts], [p[1] for p in pts]):.2f}, "
                  f"time ∝ N^{_fit([p[0] for p in pts], [p[2] for p in pts]):.2f}")
    return out


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for key, lab, style in LEGS:
        pts = [(r["n"], r[key]["evaluations"], r[key]["wall_s"]) for r in rows
               if r.get(key, {}).get("evaluations")]
        if not pts:
            continue
        n, ev, wt = (np.array(x, float) for x in zip(*pts))
        ns = np.unique(n)
        med_e = [np.median(ev[n == m]) for m in ns]
        med_t = [np.median(wt[n == m]) for m in ns]
        line, = axes[0].loglog(ns, med_e, style, label=f"{lab} (∝ N^{_fit(ns, med_e):.2f})")
        axes[0].loglog(n, ev, ".", color=line.get_color(), alpha=0.5)
        axes[1].loglog(ns, med_t, style, color=line.get_color(),
                       label=f"{lab} (∝ N^{_fit(ns, med_t):.2f})")
        axes[1].loglog(n, wt, ".", color=line.get_color(), alpha=0.5)
    axes[0].set(xlabel="N", ylabel="force evaluations", title=f"quench at φ = {PHI} to max|F| < 1e-10")
    axes[1].set(xlabel="N", ylabel="time (s, one core)", title="time to the minimum")
    n_ticks(axes, [r["n"] for r in rows], 8)
    save_figure(fig, FIGURE, rows[0]["machine"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2000, 4000, 8000, 16000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--lammps-time-cap", type=float, default=1800.0)
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--replot", action="store_true")
    results_option(ap, "quench_scaling.json")
    args = ap.parse_args()
    results = results_file(args, "quench_scaling.json", read=args.replot)
    if not args.replot:
        pin_to_core(args.core)
        core = sorted(os.sched_getaffinity(0))[0]     # LAMMPS' workers pin to it too
        import jamjax
        from lammps_driver import run_lammps
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            jamjax_leg(64, 0)                       # compile (numba's cache load)
        have_lammps = not args.no_lammps
        if have_lammps:
            probe_dir = Path(tempfile.mkdtemp(prefix="quench_probe_"))
            probe = run_lammps({"task": "probe", "core": None}, probe_dir, "probe", 60)
            shutil.rmtree(probe_dir, ignore_errors=True)
            if not probe.get("ok"):
                print(f"LAMMPS not available ({probe.get('error')}): jamjax only")
                have_lammps = False
        for n in args.n:
            for seed in args.seeds:
                row = dict(n=n, seed=seed, phi=PHI, ftol=FTOL, machine=describe("one core"),
                           jamjax_version=jamjax.__version__, load_start=list(os.getloadavg()))
                row["jamjax"] = jamjax_leg(n, seed)
                if have_lammps:
                    for style in ("fire", "cg"):
                        row[f"lammps_{style}"] = lammps_leg(n, seed, style, core,
                                                            args.lammps_time_cap)
                print(f"N = {n:6d} seed {seed}: " + ", ".join(
                    f"{lab} {row[k].get('evaluations')} evaluations {row[k].get('wall_s', 0):.1f} s"
                    for k, lab, _ in LEGS if k in row), flush=True)
                merge_row(results, row, lambda r: (r["n"], r["seed"]))
    rows = json.loads(results.read_text())["runs"]
    table(rows)
    plot(rows)


if __name__ == "__main__":
    main()
