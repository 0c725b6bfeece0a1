"""jamjax side by side with LAMMPS: same machine, same model, same random start, same criteria.

Model (both codes): N bidisperse spheres, radii 1.05 / 0.95 (reduced by their mean ⟨R⟩ = 1),
3D periodic cube, pair energy E = K (rc − r)² for r < rc = R_i + R_j with K = π/2 — LAMMPS
``pair_style harmonic/cut`` (``pair_coeff I J K rc`` per type pair), which is jamjax's Princen
α = 1 law U = π δ²/2, f = π δ (force unit σ⟨R⟩). Reduced pressure P* = P·(2⟨R⟩)/K = 4P/π, so
P* = 1e-4 is jamjax's p̂ = π·1e-4/4 (Π = p̂ σ/⟨R⟩ = p̂ · 9.8e3 Pa for σ = 9.8e-3 N/m, ⟨R⟩ = 1 µm).
LAMMPS: ``units lj``, ``atom_style atomic``, masses 1, ``neighbor 0.3 bin``,
``neigh_modify every 1 delay 0 check yes``, ``min_modify norm max`` (max per-atom |F|),
``minimize 0.0 ftol maxiter maxeval``. jamjax: float64, ``run.pairs = "auto"`` (cell list).

Same start: jamjax's own random start, ``jamjax.random_start(scene, seed)`` — fractional
positions (the same for every scene of the seed) times the box side at the scene's φ (fixed
volume) or at run.initial_volume_fraction = 0.45 (fixed pressure) — written as a LAMMPS data file
(%.17g, so both codes start from bit-identical coordinates) and passed to ``jamjax.relax``.

Same force criterion: max_i |F_i| < ftol = 1e-10 (absolute, σ⟨R⟩). jamjax's ``relax`` takes it
as ``force_tolerance``; its relative criterion max|F|/⟨f⟩ < run.tolerance is OR-ed with it, so
run.tolerance is set *below* ftol/⟨f⟩ (1e-13 at fixed volume, 0.1·ftol/(3.3 p̂) at fixed
pressure) so that the absolute criterion is the one that stops it. ``jamjax.jam`` and the
whole-process leg (the CLI, which takes no absolute criterion) run with run.tolerance =
0.5·ftol/(3.3 p̂), which bounds both max|F|/⟨f⟩ and |P/P_t − 1| (stricter than LAMMPS' 1e-5 on
the pressure); ``--jamjax-criterion jamjax`` runs them at jamjax's default run.tolerance = 1e-8
instead (1e-10 = 3.9e-7 ⟨f⟩ at P* = 1e-4, measured, and ~3.9e-8 ⟨f⟩ at P* = 1e-3: the default
is ~39x and ~4x stricter on the force, 1000x on the pressure). Every final state, from
both codes, is re-checked by the same code: ``jamjax.packing_from_positions`` and
``jamjax.observables`` (φ, Z without rattlers, max per-particle |F|, virial P).

Runs, per seed (interleaved, so machine load hits both codes alike):

* fixed volume φ = 0.66: jamjax FIRE 2.0 (``relax``) vs LAMMPS ``min_style fire`` (FIRE 2.0,
  defaults; ``timestep`` = jamjax's dt_max/10 so that LAMMPS' tmax = 10 gives jamjax's dt_max =
  0.45/√π and tmin = 0.02 its dt_min; ``dmax 0.1`` = jamjax's per-step displacement cap) and
  ``min_style cg``: iterations, time per iteration, time to converge.
* fixed pressure P* (default 1e-3 and 1e-4), |P/P_t − 1| < 1e-5 and max|F| < 1e-10:
  - jamjax ``relax`` (one FIRE stage at the target from the φ0 = 0.45 start) and ``jam`` (the
    default protocol: the same start and a pressure continuation from p̂ = 1e-2);
  - the LAMMPS reference: a secant/Illinois loop on φ (box side L) around fixed-volume CG —
    at each L ``change_box ... remap``, ``minimize`` with CG to ftol, the virial pressure from
    ``compute pressure NULL virial`` — from the start compressed to φ = 0.66 until
    |P/P_t − 1| < 1e-5 (iterations summed over all minimisations);
  - LAMMPS ``fix box/relax iso P_t`` with ``min_style cg`` from the same start, capped
    (``--boxrelax-iters``, ``--boxrelax-time``): where it stops (criterion, P, max|F|);
    ``min_style fire`` with box/relax is tried to record LAMMPS' answer.
* whole process: ``python -m jamjax jam bidisperse --set ...`` (import, compile with a
  cold and then a warm compilation cache, the default protocol, output without plots/GSD)
  against a whole LAMMPS process (Python + LAMMPS start-up + reading the data file + the secant
  reference), both as subprocesses; jamjax's modules byte-compiled first, as LAMMPS' Python
  module is (``machine.compile_bytecode``).

Both codes run on one core: this process pins itself (``os.sched_setaffinity``) before JAX
initialises and every subprocess inherits the mask; LAMMPS runs serially (1 MPI task, no
OpenMP). jamjax timings exclude compilation: a throw-away short ``relax`` per ensemble compiles
first, and any compilation that still happens during a timed call (JAX's compile events: trace,
lowering, backend compile) is measured and subtracted (and reported). LAMMPS times are those of
the ``minimize`` commands (setup included), measured around the library calls.

    python benchmarks/lammps_peer.py [--n 2000] [--seeds 0 1 2] [--pressures 1e-3 1e-4]
    python benchmarks/lammps_peer.py --quick       # N = 500, 2 seeds, P* = 1e-3: a few minutes
    python benchmarks/lammps_peer.py --replot      # figure from the JSON

The LAMMPS side (instance, minimisers, secant loop, box/relax, data file, worker process) is
benchmarks/lammps_driver.py; the table and the figure, benchmarks/lammps_report.py.

Writes benchmarks/results/<machine>/lammps_peer.json and docs/figures/lammps_peer.png (``--quick``:
lammps_peer_quick.*; ``--results``/``--figure`` override; ``--replot`` reads the kept JSON). Skips with a message (exit 0) when
LAMMPS (``pip install 'lammps[mpi]'``; its libraries need LD_LIBRARY_PATH=<venv>/lib, which this
script adds for its LAMMPS subprocesses) cannot be imported.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lammps_driver import (FTOL, K_SPRING, MEAN_FORCE_PER_P, PA_PER_PHAT, PHI_FIXED, PTOL,
                           R_MEAN_UM, ROOT, WARMUP_STEPS, _steady_slope, check_state,
                           lammps_job, run_lammps, worker, write_data_file)
from lammps_report import _print_fp, _print_fv, plot, print_report, summarise
from machine import FIGURES, compile_bytecode, results_file, results_option


def p_hat_of(p_star: float) -> float:
    """jamjax's reduced pressure p̂ (σ/⟨R⟩) of P* = P·2⟨R⟩/K."""
    return p_star * K_SPRING / 2.0


# =============================================================================== LAMMPS worker
# Runs in a subprocess (``--worker JOB.json``): imports numpy and lammps only.


class Bench:
    """The jamjax side (in this process) and the bookkeeping."""

    def __init__(self, args, workdir: Path):
        import jax

        import jamjax
        from jamjax import observables
        from jamjax.protocols.schedule import dt_max

        self.jamjax, self.jax = jamjax, jax
        self.obs, self._dt_max = observables, dt_max
        self.args, self.workdir = args, workdir
        self.compile_s = 0.0
        # JAX's compile events (jax.monitoring; the numba backend compiles nothing of JAX's
        # but the random start, and its own kernels come from numba's cache)
        events = {"/jax/core/compile/jaxpr_trace_duration",
                  "/jax/core/compile/jaxpr_to_mlir_module_duration",
                  "/jax/core/compile/backend_compile_duration"}

        def listener(event, duration_secs, **kwargs):
            if event in events:
                self.compile_s += duration_secs
        jax.monitoring.register_event_duration_secs_listener(listener)
        self.base = jamjax.Scene.preset("bidisperse").updated(
            {"particles.n": args.n, "run.max_steps": args.max_steps})

    # ---------------------------------------------------------------- scenes and starts
    def scene_volume(self):
        return self.base.updated({"state.volume_fraction": PHI_FIXED, "run.tolerance": 1e-13})

    def scene_pressure(self, p_star: float, tol: float):
        return self.base.updated({"state.pressure_Pa": p_hat_of(p_star) * PA_PER_PHAT,
                                  "run.tolerance": tol})

    def start(self, scene, seed: int):
        s = self.jamjax.random_start(scene, seed)    # mean radius 1 µm: reduced = µm
        return s.positions_um, float(s.box_um[0]), np.asarray(s.radii_um, np.float64)

    # ---------------------------------------------------------------- timing
    def timed(self, fn):
        """(result, wall s, compile s during the call)."""
        c0 = self.compile_s
        t0 = time.perf_counter()
        r = fn()
        wall = time.perf_counter() - t0
        return r, wall, self.compile_s - c0

    def warm_up(self, scene, seed):
        import warnings
        pos, box, radii = self.start(scene, seed)
        short = scene.updated({"run.max_steps": WARMUP_STEPS})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, wall, comp = self.timed(lambda: self.jamjax.relax(
                short, pos, box, radii, progress=False, force_tolerance=FTOL,
                pressure_tolerance=PTOL if scene.fixed_pressure else None))
        return {"wall_s": wall, "compile_s": comp}

    # ---------------------------------------------------------------- observables
    def check(self, positions, radii, box, p_target=None) -> dict:
        return check_state(positions, radii, box, p_target)

    def jamjax_run(self, label, call, radii, p_target=None) -> dict:
        """Time ``call``; if it compiled for longer than --rerun-threshold s (new pair-list
        capacities retrace the runner), time an identical second call, which compiles nothing,
        and keep the first call's wall − compile as a cross-check."""
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            p, wall, comp = self.timed(call)
            first = {"wall_s": wall, "compile_s": comp, "minus_compile_s": wall - comp,
                     "steps": int(p.steps)}
            rerun = comp > self.args.rerun_threshold and comp > 0.05 * wall
            if rerun:   # (where compile is < 5 % of the call, subtracting it is accurate enough)
                p, wall, comp = self.timed(call)
        self.last_packing = p
        t = wall - comp
        out = {"label": label, "steps": int(p.steps), "converged": bool(p.converged),
               "status": p.status, "wall_s": wall, "compile_s": comp, "time_s": t,
               "per_iter_ms": 1e3 * t / max(p.steps, 1), "stages": list(p.history),
               "first_call": first, "rerun": rerun,
               "warnings": sorted({str(w.message) for w in caught})}
        out.update(self.check(p.positions, radii, p.box, p_target))
        out["criteria_met"] = bool(out["max_F"] < FTOL and (
            p_target is None or out["pressure_residual"] < PTOL))
        return out

    def steady(self, seed, scene, packing, radii, types) -> dict:
        """Per-iteration cost near a minimum, where neither code rebuilds its lists often: from
        jamjax's converged fixed-volume packing, every centre moved by 1e-3 ⟨R⟩ (Gaussian), run
        exactly M and 2M FIRE iterations (no force criterion can stop them) in both codes; the
        slope (t(2M) − t(M)) / M is the marginal time per iteration, free of set-up costs."""
        import warnings
        m = self.args.steady_steps
        rng = np.random.default_rng(1000 + seed)
        box = float(packing.box[0])
        pos = np.mod(packing.positions + 1e-3 * rng.normal(size=packing.positions.shape), box)
        data = self.workdir / f"steady_s{seed}.data"
        write_data_file(data, pos, box, radii)
        jj = []
        for steps in (m, 2 * m):
            sc = scene.updated({"run.max_steps": steps})
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                call = lambda: self.jamjax.relax(sc, pos, box, radii, progress=False,  # noqa: E731
                                                 force_tolerance=0.0)
                p, wall, comp = self.timed(call)
                if comp > 0.05 * wall:
                    p, wall, comp = self.timed(call)
            jj.append({"requested": steps, "iterations": int(p.steps), "wall_s": wall - comp,
                       "compile_s": comp})
        out = {"perturbation": 1e-3, "jamjax": dict(runs=jj, **_steady_slope(jj))}
        lam = run_lammps(self.lammps_job("steady", data, types, steps=[m, 2 * m]), self.workdir,
                         f"steady_s{seed}", self.args.lammps_time_cap)
        out["lammps_fire"] = lam
        j, lm = out["jamjax"]["per_iter_ms"], lam.get("per_iter_ms", float("nan"))
        out["ratio"] = j / lm if lm and math.isfinite(lm) and lm > 0 else float("nan")
        return out

    # ---------------------------------------------------------------- LAMMPS jobs
    def lammps(self, name, job, radii, p_target=None, timeout=None):
        r = run_lammps(job, self.workdir, name, timeout or self.args.lammps_time_cap)
        if r.get("state"):
            st = np.load(r["state"])
            r.update(self.check(st["positions"], radii, st["box"], p_target))
            r["criteria_met"] = bool(r["max_F"] < FTOL and (
                p_target is None or r["pressure_residual"] < PTOL))
        if "iterations" in r and "wall_s" in r:
            r["time_s"] = r["wall_s"]
            r["per_iter_ms"] = 1e3 * r["wall_s"] / max(r["iterations"], 1)
            r["per_eval_ms"] = 1e3 * r["wall_s"] / max(r.get("evaluations", 1), 1)
        return r

    def lammps_job(self, task, data, types, **kw):
        return lammps_job(task, data, types, self.args.core_id, skin=self.args.skin, **kw)

    @property
    def dt_max(self):
        return float(self._dt_max(1.0, 1e-2))   # α = 1: 0.45/√π at every pressure

    # ---------------------------------------------------------------- whole process
    def cli(self, p_star, seed, tol, cache_dir: str) -> dict:
        out_dir = self.workdir / f"cli_P{p_star:g}_s{seed}"
        cmd = [sys.executable, "-m", "jamjax", "jam", "bidisperse",
               "--set", f"particles.n={self.args.n}",
               "--set", f"state.pressure_Pa={p_hat_of(p_star) * PA_PER_PHAT!r}",
               "--set", f"run.tolerance={tol!r}", "--set", f"run.seed={seed}",
               "--set", f"run.max_steps={self.args.max_steps}",
               "--set", "output.plots=false", "--set", "output.gsd=none",
               "--out", str(out_dir), "--quiet", "--force"]
        env = dict(os.environ, JAMJAX_CACHE_DIR=cache_dir)
        cold = not cache_dir or not os.listdir(cache_dir)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=str(ROOT))
        wall = time.perf_counter() - t0
        out = {"process_wall_s": wall, "returncode": proc.returncode,
               "cache": "cold" if cold else "warm"}
        try:
            summ = json.loads((out_dir / "summary.json").read_text())
            c = np.load(out_dir / "contacts.npz")
            out.update(steps=summ.get("steps"), jam_wall_s=summ.get("wall_s"),
                       converged=summ.get("converged"))
            out.update(self.check(c["positions"] / R_MEAN_UM, c["radii"] / R_MEAN_UM,
                                  c["box"] / R_MEAN_UM, p_hat_of(p_star)))
            out["criteria_met"] = bool(out["max_F"] < FTOL and out["pressure_residual"] < PTOL)
        except (OSError, ValueError, KeyError) as err:
            out["error"] = f"{err}; stderr: {proc.stderr.strip()[-300:]}"
        shutil.rmtree(out_dir, ignore_errors=True)
        return out


def machine(bench: Bench | None, lammps_info: dict) -> dict:
    import jax
    from machine import cpu_model

    return {"platform": platform.platform(), "cpu": cpu_model(), "cpu_count": os.cpu_count(),
            "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
            "python": platform.python_version(), "jax": jax.__version__,
            "jamjax": bench.jamjax.__version__ if bench else None,
            "lammps": lammps_info.get("version"), "lammps_dist": lammps_info.get("lammps_dist"),
            "lammps_mpi": lammps_info.get("mpi"),
            "loadavg_start": LOAD_START}


LOAD_START = list(os.getloadavg()) if hasattr(os, "getloadavg") else None


def run_benchmark(args) -> dict:
    global LOAD_START
    LOAD_START = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    workdir = Path(tempfile.mkdtemp(prefix="lammps_peer_"))
    compile_bytecode()
    t_total = time.perf_counter()
    probe = run_lammps({"task": "probe", "core": None}, workdir, "probe", 60)
    if not probe.get("ok"):
        print(f"lammps_peer: LAMMPS is not available ({probe.get('error')}); skipping. "
              "Install it with: pip install 'lammps[mpi]' (its libraries need "
              "LD_LIBRARY_PATH=<venv>/lib)")
        shutil.rmtree(workdir, ignore_errors=True)
        return {}
    bench = Bench(args, workdir)
    res = {"config": {"n": args.n, "seeds": args.seeds, "pressures_star": args.pressures,
                      "phi_fixed": PHI_FIXED, "ftol": FTOL, "ptol": PTOL, "K": K_SPRING,
                      "radii": [1.05, 0.95], "jamjax_dt_max": bench.dt_max,
                      "lammps_timestep": bench.dt_max / 10.0, "lammps_skin": args.skin,
                      "boxrelax_iters": args.boxrelax_iters, "boxrelax_time_s": args.boxrelax_time,
                      "max_steps": args.max_steps, "core": args.core_id, "quick": args.quick},
           "fixed_volume": [], "fixed_pressure": {f"{p:g}": [] for p in args.pressures},
           "boxrelax_fire": None, "warmup": {}}
    sv = bench.scene_volume()
    print(f"lammps_peer: N = {args.n}, seeds {args.seeds}, P* {args.pressures}, core "
          f"{args.core_id}; scratch {workdir}", flush=True)
    res["warmup"]["fixed_volume"] = bench.warm_up(sv, args.seeds[0])
    tol_relax = {p: max(1e-13, 0.1 * FTOL / (MEAN_FORCE_PER_P * p_hat_of(p))) for p in args.pressures}
    tol_jam = {p: max(1e-13, 0.5 * FTOL / (MEAN_FORCE_PER_P * p_hat_of(p))) for p in args.pressures}
    if args.jamjax_criterion == "jamjax":     # jamjax's own default instead of LAMMPS'
        tol_jam = {p: float(bench.base.run.tolerance) for p in args.pressures}
    res["config"]["jamjax_criterion"] = args.jamjax_criterion
    res["config"]["jamjax_relax_tolerance"] = {f"{p:g}": tol_relax[p] for p in args.pressures}
    res["config"]["jamjax_jam_tolerance"] = {f"{p:g}": tol_jam[p] for p in args.pressures}
    if args.pressures:
        res["warmup"]["fixed_pressure"] = bench.warm_up(
            bench.scene_pressure(args.pressures[0], tol_relax[args.pressures[0]]), args.seeds[0])
    lam_info = probe
    for seed in args.seeds:
        # ---------------------------------------------------------------- fixed volume
        pos, box, radii = bench.start(sv, seed)
        data = workdir / f"start_phi{PHI_FIXED}_s{seed}.data"
        types = write_data_file(data, pos, box, radii)
        row = {"seed": seed}
        row["jamjax_fire"] = bench.jamjax_run(
            "jamjax FIRE", lambda: bench.jamjax.relax(sv, pos, box, radii, progress=False,
                                                      force_tolerance=FTOL), radii)
        row["_packing"] = bench.last_packing
        for style in ("fire", "cg"):
            row[f"lammps_{style}"] = bench.lammps(
                f"fv_{style}_s{seed}", bench.lammps_job(style, data, types, maxiter=args.max_steps,
                                                        time_cap=args.lammps_time_cap), radii)
        if args.steady_steps:
            row["steady"] = bench.steady(seed, sv, row["_packing"], radii, types)
        row.pop("_packing", None)
        res["fixed_volume"].append(row)
        _print_fv(row)
        # ---------------------------------------------------------------- fixed pressure
        for p_star in args.pressures:
            p_hat = p_hat_of(p_star)
            sp = bench.scene_pressure(p_star, tol_relax[p_star])
            sj = bench.scene_pressure(p_star, tol_jam[p_star])
            pos, box, radii = bench.start(sp, seed)
            data = workdir / f"start_phi0.45_s{seed}.data"
            types = write_data_file(data, pos, box, radii)
            v_part = float(np.sum(4.0 / 3.0 * np.pi * radii**3))
            row = {"seed": seed, "P_star": p_star, "p_hat": p_hat}
            row["jamjax_relax"] = bench.jamjax_run(
                "jamjax relax", lambda: bench.jamjax.relax(
                    sp, pos, box, radii, progress=False, force_tolerance=FTOL,
                    pressure_tolerance=PTOL), radii, p_hat)
            row["jamjax_jam"] = bench.jamjax_run(
                "jamjax jam", lambda: bench.jamjax.jam(sj, seed, progress=False), radii, p_hat)
            row["lammps_secant"] = bench.lammps(
                f"fp{p_star:g}_secant_s{seed}", bench.lammps_job(
                    "secant", data, types, P_target=p_hat, ptol=PTOL, particle_volume=v_part,
                    maxiter=args.max_steps, max_evals=args.secant_max_evals,
                    time_cap=args.lammps_time_cap), radii, p_hat)
            if not args.no_boxrelax:
                row["lammps_boxrelax"] = bench.lammps(
                    f"fp{p_star:g}_boxrelax_s{seed}", bench.lammps_job(
                        "boxrelax", data, types, P_target=p_hat, maxiter=args.boxrelax_iters,
                        time_cap=args.boxrelax_time), radii, p_hat, timeout=args.boxrelax_time)
                if res["boxrelax_fire"] is None:
                    res["boxrelax_fire"] = bench.lammps(
                        "boxrelax_fire", bench.lammps_job(
                            "boxrelax", data, types, P_target=p_hat, style="fire", maxiter=100,
                            time_cap=30), radii, p_hat, timeout=30)
            if not args.no_whole_process:
                cache = workdir / f"jaxcache_P{p_star:g}_s{seed}"
                cache.mkdir()
                row["cli_cold"] = bench.cli(p_star, seed, tol_jam[p_star], str(cache))
                if not args.no_warm_cache:
                    row["cli_warm"] = bench.cli(p_star, seed, tol_jam[p_star], str(cache))
                shutil.rmtree(cache, ignore_errors=True)
            res["fixed_pressure"][f"{p_star:g}"].append(row)
            _print_fp(row)
    res["machine"] = machine(bench, lam_info)
    res["machine"]["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    res["total_wall_s"] = time.perf_counter() - t_total
    try:
        import resource
        lam_rss = [r.get("peak_rss_MiB") for row in res["fixed_volume"]
                   for r in (row.get("lammps_fire", {}), row.get("lammps_cg", {}))]
        lam_rss += [row.get("lammps_secant", {}).get("peak_rss_MiB")
                    for rows in res["fixed_pressure"].values() for row in rows]
        res["machine"]["peak_rss_MiB"] = {
            "jamjax (this process)": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "LAMMPS (largest worker)": max([x for x in lam_rss if x], default=float("nan"))}
    except (ImportError, OSError):
        pass
    res["summary"] = summarise(res)
    if not args.keep:
        shutil.rmtree(workdir, ignore_errors=True)
    else:
        res["scratch"] = str(workdir)
    return res


# =============================================================================== summary


def _to_json(x):
    if isinstance(x, dict):
        return {k: _to_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_to_json(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--pressures", type=float, nargs="*", default=[1e-3, 1e-4],
                    help="P* = P·2⟨R⟩/K targets (default 1e-3 1e-4)")
    ap.add_argument("--quick", action="store_true", help="N = 500, seeds 0 1, P* = 1e-3")
    ap.add_argument("--core", type=int, default=None, help="the core both codes run on "
                    "(default: the first of this process's affinity)")
    ap.add_argument("--max-steps", type=int, default=2_000_000, help="jamjax step / LAMMPS "
                    "iteration cap per minimisation")
    ap.add_argument("--lammps-time-cap", type=float, default=1800.0)
    ap.add_argument("--secant-max-evals", type=int, default=60)
    ap.add_argument("--boxrelax-iters", type=int, default=20_000)
    ap.add_argument("--boxrelax-time", type=float, default=120.0)
    ap.add_argument("--skin", type=float, default=0.3, help="LAMMPS neighbour skin")
    ap.add_argument("--steady-steps", type=int, default=None, help="M of the near-minimum "
                    "per-iteration measurement (M and 2M iterations; default 2000, quick 1000; "
                    "0: skip)")
    ap.add_argument("--rerun-threshold", type=float, default=1.0, help="re-time a jamjax call "
                    "that compiled for longer than this many seconds and > 5 %% of its wall time "
                    "(default 1.0)")
    ap.add_argument("--jamjax-criterion", choices=("lammps", "jamjax"), default="lammps",
                    help="jamjax's jam and whole-process legs to LAMMPS' criteria (default: "
                         "run.tolerance = 0.5 ftol/(3.3 p̂), inside both of LAMMPS' bounds) or "
                         "to jamjax's default run.tolerance (1e-8 of ⟨f⟩ and of Π)")
    ap.add_argument("--no-boxrelax", action="store_true")
    ap.add_argument("--no-whole-process", action="store_true")
    ap.add_argument("--no-warm-cache", action="store_true",
                    help="whole-process jamjax with a cold compilation cache only")
    results_option(ap, "lammps_peer.json")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--replot", action="store_true", help="redraw the figure from the JSON")
    ap.add_argument("--keep", action="store_true", help="keep the scratch directory")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.worker)
    if args.quick:
        args.n, args.seeds, args.pressures = 500, [0, 1], [1e-3]
    if args.steady_steps is None:
        args.steady_steps = 1000 if args.quick else 2000
    suffix = "_quick" if args.quick else ""
    results = results_file(args, f"lammps_peer{suffix}.json", read=args.replot)
    figure = args.figure or FIGURES / f"lammps_peer{suffix}.png"
    if args.replot:
        res = json.loads(results.read_text())
        print_report(res)
        plot(res, figure)
        print(f"wrote {figure}")
        return 0
    # One core for both codes, before JAX initialises (subprocesses inherit the mask).
    if hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        core = args.core if args.core is not None else cores[0]
        os.sched_setaffinity(0, {core})
        args.core_id = core
    else:
        args.core_id = None
    res = run_benchmark(args)
    if not res:
        return 0
    res = _to_json(res)
    results.parent.mkdir(parents=True, exist_ok=True)
    results.write_text(json.dumps(res, indent=1))
    print_report(res)
    plot(res, figure)
    print(f"wrote {results} and {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
