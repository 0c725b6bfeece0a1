"""Time, peak memory and FIRE steps to jam a whole packing against N, stage by stage.

``bidisperse`` packings (radii 1.05 / 0.95 µm) jammed by the default protocol
(pressure continuation from p̂ = 1e-2) on the numba engine, one core, each N in its own
subprocess (its peak resident memory, ``ru_maxrss``, is the whole process's: Python, JAX,
numba and the packing). Per N: wall time of ``jamjax.jam`` (compilation excluded by a warm-up
jam at N = 64 in the same process), steps per continuation stage, ns per droplet-step, and with
``--restarts`` a second, instrumented run that steps the engine one step per call and counts
FIRE's restarts (steps with F·v ≤ 0, after which the velocities are zeroed) per stage: does
the restart rate grow with N?

With ``--lammps`` the same random start (``jamjax.random_start``, written with %.17g) is also
jammed by LAMMPS' fixed-pressure reference of benchmarks/lammps_peer.py — the secant/Illinois
loop on φ around fixed-volume CG (benchmarks/lammps_driver.py), serial, on the same core, capped
at ``--lammps-time-cap`` s — to its criteria max_i |F_i| < 1e-10 σ⟨R⟩ and |P/Π − 1| < 1e-5
(jamjax's default run.tolerance = 1e-8 is stricter on both: max|F| < 1e-8 ⟨f⟩ ≈ 3e-11 at
p̂ = 1e-3). Its final state is re-checked by jamjax's own analysis; its peak memory is the
LAMMPS worker process's. ``--no-jamjax`` runs only the LAMMPS leg (the jamjax rows stay); it
may run beside the jamjax leg, one per core: whichever ends second joins the two in one row.

The two criteria in one unit (σ⟨R⟩, the force unit of both codes here: LAMMPS' harmonic/cut
with K = π/2 is f = π δ): jamjax's run.tolerance is relative, max_i |F_i| < tol ⟨f⟩ with
⟨f⟩ = 3.2e-3 at p̂ = 1.02e-3 (10 Pa; 3.3 p̂ at every pressure measured), i.e. 3.2e-11 at the
default 1e-8, and |P/Π − 1| < tol; LAMMPS' ftol = 1e-10 is absolute (``min_modify norm max``:
max_i |F_i|), 3.1e-8 ⟨f⟩ at 10 Pa, 3.9e-7 ⟨f⟩ at P* = 1e-4 and 3.0e-6 ⟨f⟩ at p̂ = 1e-5, with
|P/Π − 1| < 1e-5. ``--criterion lammps`` jams jamjax to LAMMPS' criteria (the last stage's
``force_tolerance`` = 1e-10 and ``pressure_tolerance`` = 1e-5, run.tolerance 0.1 ftol/(3.3 p̂)
so that the absolute criterion is the one that stops it, as benchmarks/lammps_peer.py's
``relax``); rows are kept per criterion. ``--threads K`` jams
on K threads (``run.threads``; the child pinned to cores --core … --core + K − 1) and
``--lammps-np K`` runs LAMMPS' leg as ``mpirun -np K`` on the same cores; rows are kept per
thread count (benchmarks/threads.py pairs 1 and K in one run).

    python benchmarks/jam_scaling.py --n 2000 4000 8000 16000 --pressure-pa 10 --restarts
    python benchmarks/jam_scaling.py --n 2000 8000 16000 --pressure-pa 10 --lammps --no-jamjax
    python benchmarks/jam_scaling.py --replot
    python benchmarks/jam_scaling.py --n 2000 32000 100000 1000000 --probe-steps 2000

``--probe-steps K`` does not jam: it runs the same protocol capped at K steps (``run.max_steps``),
for the sizes too large to jam here (N = 10⁶: days of one core), and records the wall time of that
``jamjax.jam`` call, the time of the same call capped at one step (its fixed cost: random start,
Morton sort, cell list, the packing's analysis), the time per droplet-step of the rest, and the
process's peak memory, into
benchmarks/results/<machine>/jam_scaling_probes.json (merged by (N, Π, seed, K, threads); ``--probes``). The first K steps of a jam are
its dearest (the random start's overlaps move every droplet, and the lists are rebuilt often), so
compare a probe with probes at other N and the same K, not with whole jams.

Writes benchmarks/results/<machine>/jam_scaling.json (``--results``; merged by (N, Π, seed) with
earlier runs; a LAMMPS leg adds ``lammps`` to its row) and docs/figures/jam_scaling.png
(``--replot``: from the kept JSON).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from machine import (FIGURES, describe, load_rows, merge_row, n_ticks, power_exponent as _fit, results_file,
                     results_option, save_figure)

FIGURE = FIGURES / "jam_scaling.png"
JAM_CAP = 5_000_000     # steps: far above any jam measured here (10⁵: 911 301)


CRITERIA = ("jamjax", "lammps")    # --criterion: jamjax's default run.tolerance, or LAMMPS'


def _scene(n, pressure_pa, seed, max_steps=JAM_CAP, threads=1, criterion="jamjax"):
    from jamjax.scene import load_scene
    over = {"particles.n": n, "state.pressure_Pa": pressure_pa, "run.seed": seed,
            "run.backend": "numba", "run.max_steps": max_steps, "run.threads": threads}
    if criterion == "lammps":      # 0.1 of ftol/⟨f⟩: the absolute criterion decides
        from lammps_driver import FTOL, MEAN_FORCE_PER_P, PA_PER_PHAT
        over["run.tolerance"] = 0.1 * FTOL / (MEAN_FORCE_PER_P * pressure_pa / PA_PER_PHAT)
    return load_scene("bidisperse", overrides=over)


def _criterion_keywords(criterion):
    """jamjax.jam's keywords for a criterion: LAMMPS' absolute max|F| and its |P/Π − 1|."""
    if criterion != "lammps":
        return {}
    from lammps_driver import FTOL, PTOL
    return {"force_tolerance": FTOL, "pressure_tolerance": PTOL}


def row_key(r):
    """The key a row is merged by: (N, Π, seed, threads, criterion)."""
    return (r["n"], r["pressure_Pa"], r["seed"], r.get("threads", 1),
            r.get("criterion", "jamjax"))


def _restarts(n, pressure_pa, seed):
    """Steps and FIRE restarts per stage, the engine stepped one step per call."""
    from jamjax.backends import kernels as K
    from jamjax.protocols import schedule as sch
    from jamjax.protocols.driver import _stage_params
    from jamjax.protocols.jam import batch_radii
    from jamjax.protocols.setup import engine_of, problem_of, setup
    scene = _scene(n, pressure_pa, seed)
    st = setup(scene)
    engine = engine_of(scene, problem_of(scene, st), "numba")
    schedule = sch.schedule_of(scene, st.units.reduced_pressure(pressure_pa))
    radii = batch_radii([st])
    s, box, state, out = st.s0[None], st.box0[None], None, []
    for k in range(len(schedule.stages)):
        params = _stage_params([schedule], k, np.array([schedule.max_steps]), radii)
        state = (engine.start(s, box, radii, params) if state is None
                 else engine.restage(state, params))
        restarts = 0
        while True:
            state = engine.run(state, 1)
            rep = state[0]
            restarts += int(rep.st[K.S_NPOS] == 0)
            if rep.st[K.S_STATUS] != 0:
                break
        out.append(dict(pressure_reduced=schedule.stages[k][0], steps=int(rep.st[K.S_STEP]),
                        restarts=restarts))
        s, box = engine.positions(state)
    return out


def child(n, pressure_pa, seed, restarts, progress=False, probe_steps=None, threads=1,
          criterion="jamjax"):
    import resource
    import warnings

    import jamjax
    from jamjax.backends.numba import THREADS_MIN_N
    jamjax.jam(_scene(64, pressure_pa, seed), progress=False)      # compile
    if threads > 1:     # the threaded passes compile at a size that uses them
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", jamjax.JamWarning)
            jamjax.jam(_scene(THREADS_MIN_N, pressure_pa, seed, 20, threads), progress=False)
    kw = _criterion_keywords(criterion)
    probing = probe_steps is not None   # a probe: the step cap is the point
    with warnings.catch_warnings():
        if probing:
            warnings.simplefilter("ignore", jamjax.JamWarning)
            # the same call capped at one step, twice (the first compiles the random start's
            # draw for this N): the second is the call's fixed cost
            for _ in range(2):
                t0 = time.perf_counter()
                jamjax.jam(_scene(n, pressure_pa, seed, 1), progress=False)
                fixed = time.perf_counter() - t0
        t0 = time.perf_counter()
        p = jamjax.jam(_scene(n, pressure_pa, seed, probe_steps or JAM_CAP, threads, criterion),
                       progress=progress, **kw)
    wall = time.perf_counter() - t0
    import hashlib
    row = dict(n=n, pressure_Pa=pressure_pa, p_hat=p.pressure_target, seed=seed,
               threads=threads, criterion=criterion, max_force=float(p.force_residual
                                                                     * _mean_force(p)),
               force_residual=p.force_residual, pressure_residual=p.pressure_residual,
               positions_sha1=hashlib.sha1(np.ascontiguousarray(p.positions)).hexdigest(),
               steps=p.steps, wall_s=wall, converged=p.converged,
               stages=[dict(pressure_reduced=h["pressure_reduced"], steps=h["steps"])
                       for h in p.history],
               ns_per_droplet_step=1e9 * wall / (p.steps * n),
               peak_rss_MiB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    if probing:
        row["fixed_s"] = fixed
        row["ns_per_droplet_step_stepping"] = 1e9 * (wall - fixed) / (max(p.steps - 1, 1) * n)
    if restarts:
        row["restart_stages"] = _restarts(n, pressure_pa, seed)
    print(json.dumps(row))


def _mean_force(p):
    f = np.asarray(p.contacts.force)
    return float(np.mean(f)) if f.size else 0.0


def lammps_leg(n, pressure_pa, seed, core, time_cap, ranks=1):
    """LAMMPS' secant-CG reference from jamjax's random start (module docstring); ``ranks`` > 1:
    ``mpirun -np ranks`` on cores ``core`` … ``core + ranks − 1``."""
    import math
    import shutil
    import tempfile

    import jamjax
    from lammps_driver import FTOL, PTOL, check_state, lammps_job, run_lammps, write_data_file
    scene = _scene(n, pressure_pa, seed)
    start = jamjax.random_start(scene)          # µm
    ell = float(np.mean(start.radii_um))        # reduced lengths: units of ⟨R⟩
    pos, box, radii = (np.asarray(a, np.float64) / ell
                       for a in (start.positions_um, start.box_um, start.radii_um))
    p_hat = scene.material.units(ell).reduced_pressure(pressure_pa)
    work = Path(tempfile.mkdtemp(prefix="jam_scaling_lammps_"))
    try:
        types = write_data_file(work / "start.data", pos, float(box[0]), radii)
        job = lammps_job("secant", work / "start.data", types, core, P_target=p_hat, ptol=PTOL,
                         particle_volume=float(np.sum(4.0 / 3.0 * math.pi * radii**3)),
                         maxiter=5_000_000, max_evals=60, time_cap=time_cap,
                         cores=_cores(core, ranks))
        r = run_lammps(job, work, f"secant_n{n}", time_cap, ranks=ranks)
        out = {k: r.get(k) for k in ("ok", "error", "converged", "wall_s", "iterations",
                                     "evaluations", "n_minimisations", "process_wall_s",
                                     "peak_rss_MiB", "version", "mpi_ranks")}
        out["minimisations"] = [dict(phi=e.get("phi"), iterations=e.get("iterations"),
                                     evaluations=e.get("evaluations"), P=e.get("P"))
                                for e in r.get("evals", [])]
        if r.get("state"):
            st = np.load(r["state"])
            out.update(check_state(st["positions"], radii, st["box"], p_hat))
            out["criteria_met"] = bool(out["max_F"] < FTOL and out["pressure_residual"] < PTOL)
        if out.get("iterations"):
            out["ns_per_droplet_evaluation"] = 1e9 * out["wall_s"] / (max(out["evaluations"], 1) * n)
        return out
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _median_by_n(points):
    """(N, value) pairs -> sorted N, the median value per N."""
    ns = sorted({n for n, _ in points})
    return ns, [float(np.median([v for m, v in points if m == n])) for n in ns]


def _groups(rows):
    """The rows by (Π, criterion, threads)."""
    keys = sorted({(r["pressure_Pa"], r.get("criterion", "jamjax"), r.get("threads", 1))
                   for r in rows})
    return [(k, [r for r in rows if (r["pressure_Pa"], r.get("criterion", "jamjax"),
                                      r.get("threads", 1)) == k]) for k in keys]


def table(rows):
    """Per pressure, criterion, thread count and N: medians (and ranges) over the seeds,
    jamjax beside LAMMPS, and the exponents of least-squares fits of the medians against N."""
    for (p_pa, crit, threads), sub in _groups(rows):
        print(f"\nΠ = {p_pa:g} Pa (p̂ = {sub[0]['p_hat']:.2e}), jamjax to {crit}'s criterion on "
              f"{threads} thread(s); medians over seeds [range]")
        print(f"{'N':>6} {'seeds':>5} | {'jamjax steps':>24} {'time s':>8} {'ns/dr-step':>10} "
              f"{'MiB':>5} | {'LAMMPS CG its':>14} {'evals':>8} {'time s':>8} {'MiB':>5} | "
              f"{'jamjax/LAMMPS':>13}")
        for n in sorted({r["n"] for r in sub}):
            rs = [r for r in sub if r["n"] == n]
            st = [r["steps"] for r in rs]
            lam = [r["lammps"] for r in rs if r.get("lammps", {}).get("criteria_met")]
            ratio = [r["wall_s"] / r["lammps"]["wall_s"] for r in rs
                     if r.get("lammps", {}).get("criteria_met")]
            lam_txt = (f"{np.median([x['iterations'] for x in lam]):14.0f} "
                       f"{np.median([x['evaluations'] for x in lam]):8.0f} "
                       f"{np.median([x['wall_s'] for x in lam]):8.1f} "
                       f"{np.median([x['peak_rss_MiB'] for x in lam]):5.0f}" if lam
                       else f"{'—':>14} {'':>8} {'':>8} {'':>5}")
            print(f"{n:6d} {len(rs):5d} | {np.median(st):9.0f} [{min(st)}–{max(st)}] "
                  f"{np.median([r['wall_s'] for r in rs]):8.1f} "
                  f"{np.median([r['ns_per_droplet_step'] for r in rs]):10.1f} "
                  f"{np.median([r['peak_rss_MiB'] for r in rs]):5.0f} | {lam_txt} | "
                  + (f"{np.median(ratio):6.2f} ({len(ratio)})" if ratio else "—"))
        for label, pts in (
                ("jamjax time", [(r["n"], r["wall_s"]) for r in sub]),
                ("jamjax steps", [(r["n"], r["steps"]) for r in sub]),
                ("LAMMPS time", [(r["n"], r["lammps"]["wall_s"]) for r in sub
                                 if r.get("lammps", {}).get("criteria_met")]),
                ("LAMMPS evaluations", [(r["n"], r["lammps"]["evaluations"]) for r in sub
                                        if r.get("lammps", {}).get("criteria_met")])):
            ns, med = _median_by_n(pts)
            if len(ns) > 1:
                print(f"  {label} ∝ N^{_fit(ns, med):.2f} (medians, N = {ns[0]}–{ns[-1]})")


def plot(rows, figure=FIGURE):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4))
    for (p_pa, crit, threads), sub in _groups([r for r in rows if r.get("threads", 1) == 1]):
        tag = f"p̂ = {sub[0]['p_hat']:.0e}" + ("" if crit == "jamjax" else ", LAMMPS' criterion")
        lam = [r for r in sub if r.get("lammps", {}).get("criteria_met")]
        series = [
            (0, f"jamjax, {tag}", "o-", [(r["n"], r["wall_s"]) for r in sub]),
            (0, f"LAMMPS secant-CG, {tag}", "s--", [(r["n"], r["lammps"]["wall_s"]) for r in lam]),
            (1, f"jamjax FIRE steps, {tag}", "o-", [(r["n"], r["steps"]) for r in sub]),
            (1, f"LAMMPS force evaluations, {tag}", "s--",
             [(r["n"], r["lammps"]["evaluations"]) for r in lam]),
            (2, f"jamjax, {tag}", "o-", [(r["n"], r["ns_per_droplet_step"]) for r in sub]),
            (2, f"LAMMPS, {tag}", "s--",
             [(r["n"], r["lammps"]["ns_per_droplet_evaluation"]) for r in lam])]
        for k, label, style, pts in series:
            if not pts:
                continue
            ns, med = _median_by_n(pts)
            fit = f" (∝ N^{_fit(ns, med):.2f})" if k < 2 and len(ns) > 1 else ""
            line, = axes[k].plot(ns, med, style, label=label + fit)
            axes[k].plot(*zip(*pts), ".", color=line.get_color(), alpha=0.5)
    for ax in axes[:2]:
        ax.set_xscale("log")
        ax.set_yscale("log")
    axes[2].set_xscale("log")
    axes[0].set(xlabel="N", ylabel="time to the jammed state (s, one core)",
                title="time to jam (medians; dots: seeds)")
    axes[1].set(xlabel="N", ylabel="force evaluations", title="force evaluations per jam")
    axes[2].set(xlabel="N", ylabel="ns per droplet per force evaluation",
                title="cost of a step", ylim=(0, None))
    n_ticks(axes, [r["n"] for r in rows], 7)
    machines = {}
    for r in rows:
        machines.setdefault(r["machine"], set()).add(r["n"])
    title = "; ".join(m if len(machines) == 1 else
                      f"{m}: N = {', '.join(f'{n:,}' for n in sorted(ns))}"
                      for m, ns in machines.items())
    save_figure(fig, figure, title + ("\n(jamjax's times from different machines: compare "
                                      "ratios within one N)" if len(machines) > 1 else ""))


def _cores(core, k):
    """``k`` cores from ``core`` on (wrapping round the machine's)."""
    import os
    return [(core + i) % (os.cpu_count() or 1) for i in range(k)]


def _run_child(args, n, p_pa, extra, threads=None, criterion=None):
    """One N's jam in its own subprocess pinned to ``--core`` (``threads`` cores from it): its
    row, with the machine."""
    threads = args.threads if threads is None else threads
    criterion = args.criterion if criterion is None else criterion
    cmd = [sys.executable, __file__, "--child", str(n), str(p_pa), "--seed", str(args.seed),
           "--threads", str(threads), "--criterion", criterion]
    cmd += extra + (["--progress"] if args.progress else [])
    if sys.platform.startswith("linux"):
        cmd = ["taskset", "-c", ",".join(map(str, _cores(args.core, threads)))] + cmd
    out = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=True,
                         stderr=None if args.progress else subprocess.PIPE)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["machine"] = describe("one core" if threads == 1 else f"{threads} cores")
    return row


def probe(args):
    """``--probe-steps``: each N capped at K steps, one subprocess each (module docstring)."""
    for p_pa in args.pressure_pa:
        for n in args.n:
            row = _run_child(args, n, p_pa, ["--probe-steps", str(args.probe_steps)])
            row["probe_steps"] = args.probe_steps
            print(f"N = {n:8d}  p̂ = {row['p_hat']:.2e}: {row['steps']} steps (cap "
                  f"{args.probe_steps}), {row['wall_s']:8.1f} s ({row['fixed_s']:.1f} s of it the "
                  f"call's fixed cost), {row['ns_per_droplet_step_stepping']:6.1f} ns/droplet-step "
                  f"stepping, {row['peak_rss_MiB']:6.0f} MiB", flush=True)
            merge_row(args.probes, row,
                      lambda r: (r["n"], r["pressure_Pa"], r["seed"], r["probe_steps"],
                                 r.get("threads", 1)))
    rows = json.loads(args.probes.read_text())["runs"]
    print("\n| N | Π (Pa) | threads | steps | wall s | of it fixed (1-step call) | ns per "
          "droplet-step (stepping) | peak RSS MiB |")
    print("|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["pressure_Pa"], r["probe_steps"], r["n"],
                                         r.get("threads", 1))):
        print(f"| {r['n']:,} | {r['pressure_Pa']:g} | {r.get('threads', 1)} | {r['steps']:,} | "
              f"{r['wall_s']:.1f} | "
              f"{r['fixed_s']:.1f} | {r['ns_per_droplet_step_stepping']:.1f} | "
              f"{r['peak_rss_MiB']:.0f} |")
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2000, 4000, 8000, 16000])
    ap.add_argument("--pressure-pa", type=float, nargs="+", default=[10.0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--restarts", action="store_true")
    ap.add_argument("--core", type=int, default=0, help="the core the subprocesses run on")
    ap.add_argument("--lammps", action="store_true", help="also LAMMPS' secant-CG reference")
    ap.add_argument("--lammps-time-cap", type=float, default=1800.0)
    ap.add_argument("--no-jamjax", action="store_true", help="the LAMMPS leg only")
    ap.add_argument("--progress", action="store_true",
                    help="jamjax's progress bar on stderr (for the long runs)")
    ap.add_argument("--criterion", choices=CRITERIA, default="jamjax",
                    help="jamjax's own run.tolerance (default) or LAMMPS' criteria (max|F| < "
                         "1e-10, |P/Π − 1| < 1e-5) for jamjax's jam")
    ap.add_argument("--threads", type=int, default=1, help="jamjax's run.threads (default 1)")
    ap.add_argument("--lammps-np", type=int, default=1,
                    help="LAMMPS' MPI ranks (mpirun -np; default 1, serial)")
    ap.add_argument("--replot", action="store_true")
    ap.add_argument("--probe-steps", type=int, default=None,
                    help="no jam: the first K steps only (module docstring)")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    results_option(ap, "jam_scaling.json")
    ap.add_argument("--probes", type=Path, default=None,
                    help="the probes' JSON (default: benchmarks/results/<machine>/jam_scaling_probes.json)")
    args = ap.parse_args()
    if args.child:
        return child(int(args.child[0]), float(args.child[1]), args.seed, args.restarts,
                     args.progress, args.probe_steps, args.threads, args.criterion)
    if args.probe_steps:
        args.results = args.probes
        args.probes = results_file(args, "jam_scaling_probes.json")
        return probe(args)
    results = results_file(args, "jam_scaling.json", read=args.replot)
    rows = json.loads(results.read_text())["runs"] if results.exists() else []
    if not args.replot:
        for p_pa in args.pressure_pa:
            for n in args.n:
                key = (n, p_pa, args.seed, args.threads, args.criterion)
                old = [r for r in rows if row_key(r) == key]
                if args.no_jamjax:      # a row of its own until the jamjax leg lands in it
                    row = old[0] if old else dict(n=n, pressure_Pa=p_pa, seed=args.seed,
                                                  threads=args.threads,
                                                  criterion=args.criterion)
                else:
                    row = _run_child(args, n, p_pa, ["--restarts"] if args.restarts else [])
                    old = [r for r in load_rows(results) if row_key(r) == key]   # re-read:
                    if old and "lammps" in old[0] and not args.lammps:  # a LAMMPS leg beside
                        row["lammps"] = old[0]["lammps"]
                    print(f"N = {n:7d}  p̂ = {row['p_hat']:.2e}: {row['steps']:8d} steps "
                          f"{[s['steps'] for s in row['stages']]}  {row['wall_s']:8.1f} s  "
                          f"{row['ns_per_droplet_step']:5.1f} ns/droplet-step  "
                          f"{row['peak_rss_MiB']:6.0f} MiB", flush=True)
                    if "restart_stages" in row:
                        print("          restarts per stage:",
                              [(s["steps"], s["restarts"]) for s in row["restart_stages"]])
                if args.lammps:
                    lam = lammps_leg(n, p_pa, args.seed, args.core, args.lammps_time_cap,
                                     args.lammps_np)
                    lam["machine"] = describe("one core" if args.lammps_np == 1
                                              else f"{args.lammps_np} cores")
                    fresh = [r for r in load_rows(results) if row_key(r) == key and "steps" in r]
                    if args.no_jamjax and fresh:        # the jamjax leg landed meanwhile
                        row = fresh[0]
                    row["lammps"] = lam
                    print(f"          LAMMPS secant-CG: {lam.get('iterations')} CG iterations, "
                          f"{lam.get('evaluations')} force evaluations, "
                          f"{lam.get('wall_s') or float('nan'):8.1f} s, criteria met: "
                          f"{lam.get('criteria_met')}, {lam.get('peak_rss_MiB') or 0:.0f} MiB"
                          + (f" ({lam['error']})" if lam.get("error") else ""), flush=True)
                merge_row(results, row, row_key)
    rows = [r for r in load_rows(results) if "steps" in r]     # not a LAMMPS leg's alone
    table(rows)
    # a figure for another --results beside it, not over the docs' own
    plot(rows, FIGURE if args.results is None else args.results.with_suffix(".png"))


if __name__ == "__main__":
    main()
