"""jamjax side by side with LAMMPS: same machine, same model, same random start, same criteria.

Model (both codes): N bidisperse spheres, radii 1.05 / 0.95 (reduced by their mean ⟨R⟩ = 1),
3D periodic cube, pair energy E = K (rc − r)² for r < rc = R_i + R_j with K = π/2 — LAMMPS
``pair_style harmonic/cut`` (``pair_coeff I J K rc`` per type pair), which is jamjax's Princen
α = 1 law U = π δ²/2, f = π δ (force unit σ⟨R⟩). Reduced pressure P* = P·(2⟨R⟩)/K = 4P/π, so
P* = 1e-4 is jamjax's p̂ = π·1e-4/4 (Π = p̂ σ/⟨R⟩ = p̂ · 9.8e3 Pa for σ = 9.8e-3 N/m, ⟨R⟩ = 1 µm).
LAMMPS: ``units lj``, ``atom_style atomic``, masses 1, ``neighbor 0.3 bin``,
``neigh_modify every 1 delay 0 check yes``, ``min_modify norm max`` (max per-atom |F|),
``minimize 0.0 ftol maxiter maxeval``. jamjax: float64, ``run.pairs = "auto"`` (cell list).

Same start: jamjax's own random start, ``jamjax._jam._setup(scene, seed)`` — fractional
positions s0 (the same for every scene of the seed) times the box side at the scene's φ (fixed
volume) or at run.initial_volume_fraction = 0.45 (fixed pressure) — written as a LAMMPS data file
(%.17g, so both codes start from bit-identical coordinates) and passed to ``jamjax.relax``.

Same force criterion: max_i |F_i| < ftol = 1e-10 (absolute, σ⟨R⟩). jamjax's ``relax`` takes it
as ``force_tolerance``; its relative criterion max|F|/⟨f⟩ < run.tolerance is OR-ed with it, so
run.tolerance is set *below* ftol/⟨f⟩ (1e-13 at fixed volume, 0.1·ftol/(3.3 p̂) at fixed
pressure) so that the absolute criterion is the one that stops it. ``jamjax.jam`` has no
absolute criterion: it runs with run.tolerance = 0.5·ftol/(3.3 p̂), which bounds both
max|F|/⟨f⟩ and |P/P_t − 1| (stricter than LAMMPS' 1e-5 on the pressure). Every final state, from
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
* whole process: ``python -m jamjax.cli jam bidisperse --set ...`` (import, compile with a
  cold and then a warm compilation cache, the default protocol, output without plots/GSD)
  against a whole LAMMPS process (Python + LAMMPS start-up + reading the data file + the secant
  reference), both as subprocesses.

Both codes run on one core: this process pins itself (``os.sched_setaffinity``) before JAX
initialises and every subprocess inherits the mask; LAMMPS runs serially (1 MPI task, no
OpenMP). jamjax timings exclude compilation: a throw-away short ``relax`` per ensemble compiles
first, and any compilation that still happens during a timed call (JAX's compile events: trace,
lowering, backend compile) is measured and subtracted (and reported). LAMMPS times are those of
the ``minimize`` commands (setup included), measured around the library calls.

    python benchmarks/lammps_peer.py [--n 2000] [--seeds 0 1 2] [--pressures 1e-3 1e-4]
    python benchmarks/lammps_peer.py --quick       # N = 500, 2 seeds, P* = 1e-3: a few minutes
    python benchmarks/lammps_peer.py --replot      # figure from the JSON

Writes benchmarks/results/lammps_peer.json and docs/figures/lammps_peer.png (``--quick``:
lammps_peer_quick.*; ``--results``/``--figure`` override). Skips with a message (exit 0) when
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
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "lammps_peer.json"
FIGURE = ROOT / "docs" / "figures" / "lammps_peer.png"

K_SPRING = math.pi / 2        # LAMMPS harmonic/cut K: E = K δ², f = 2 K δ = π δ
SIGMA = 9.8e-3                # N/m
R_MEAN_UM = 1.0               # µm; reduced lengths are µm
PA_PER_PHAT = SIGMA / (R_MEAN_UM * 1e-6)   # Π in Pa of p̂ = 1
PHI_FIXED = 0.66
FTOL = 1e-10
PTOL = 1e-5
MEAN_FORCE_PER_P = 3.3        # ⟨f⟩ ≈ 3.3 p̂ near jamming (Z ≈ 6, φ ≈ 0.64)
SECANT_FIRST_PHI = 0.66
SECANT_SLOPE_GUESS = 1.0      # dP/dφ guess for the first secant step (P ~ (φ − φ_J))
SECANT_MAX_STEP = 0.03
WARMUP_STEPS = 300


def p_hat_of(p_star: float) -> float:
    """jamjax's reduced pressure p̂ (σ/⟨R⟩) of P* = P·2⟨R⟩/K."""
    return p_star * K_SPRING / 2.0


# =============================================================================== LAMMPS worker
# Runs in a subprocess (``--worker JOB.json``): imports numpy and lammps only.


def _lmp_version_info() -> dict:
    from importlib.metadata import PackageNotFoundError, version
    try:
        dist = version("lammps")
    except PackageNotFoundError:
        dist = "?"
    return {"lammps_dist": dist}


class _Lammps:
    """One LAMMPS instance holding the system of a data file."""

    def __init__(self, job: dict, log: str):
        from lammps import lammps

        self.log = log
        self._log_pos = 0
        self.lmp = lammps(cmdargs=["-nocite", "-log", log, "-screen", "none"])
        cmds = ["units lj", "atom_style atomic", "boundary p p p", "atom_modify map array",
                f"read_data {job['data']}", "pair_style harmonic/cut"]
        types = job["type_radii"]
        for a in range(len(types)):
            for b in range(a, len(types)):
                cmds.append(f"pair_coeff {a + 1} {b + 1} {K_SPRING:.17g} "
                            f"{types[a] + types[b]:.17g}")
        cmds += [f"neighbor {job.get('skin', 0.3)} bin", "neigh_modify every 1 delay 0 check yes",
                 f"timestep {job['timestep']:.17g}",
                 "compute pvir all pressure NULL virial",
                 "thermo_style custom step pe c_pvir fmax fnorm vol", "thermo 0",
                 "thermo_modify norm no"]
        self.lmp.commands_list(cmds)
        self.version = self.lmp.version()

    def minimize(self, style: str, ftol: float, maxiter: int, timeout_s: float | None) -> dict:
        lmp = self.lmp
        lmp.command(f"min_style {style}")
        lmp.command("min_modify norm max dmax 0.1")
        lmp.command(f"timer timeout {int(math.ceil(timeout_s))}" if timeout_s else "timer timeout off")
        t0 = time.perf_counter()
        lmp.command(f"minimize 0.0 {ftol:.17g} {int(maxiter)} {int(10 * maxiter)}")
        wall = time.perf_counter() - t0
        stats = self._last_stats()
        thermo = lmp.last_thermo()
        return {"style": style, "wall_s": wall, "iterations": stats["iterations"],
                "evaluations": stats["evaluations"], "stop": stats["stop"],
                "P": float(thermo["c_pvir"]), "fmax_component": float(thermo["Fmax"]),
                "energy": float(thermo["PotEng"]), "volume": float(thermo["Volume"])}

    def _last_stats(self) -> dict:
        self.lmp.flush_buffers()
        with open(self.log, encoding="utf-8", errors="replace") as fh:
            fh.seek(self._log_pos)
            text = fh.read()
            self._log_pos = fh.tell()
        self.last_text = text
        out = {"stop": "?", "iterations": -1, "evaluations": -1}
        block = text.rsplit("Minimization stats:", 1)
        if len(block) == 2:
            for line in block[1].splitlines():
                if "Stopping criterion" in line:
                    out["stop"] = line.split("=", 1)[1].strip()
                elif "Iterations, force evaluations" in line:
                    it, ev = line.split("=", 1)[1].split()
                    out["iterations"], out["evaluations"] = int(it), int(ev)
        return out

    def thermo_history(self) -> list[dict]:
        """The thermo rows (step, P, fmax component, volume) the last ``minimize`` printed."""
        rows, cols = [], None
        for line in getattr(self, "last_text", "").splitlines():
            parts = line.split()
            if parts[:1] == ["Step"]:
                cols = parts
                continue
            if cols and len(parts) == len(cols):
                try:
                    vals = [float(x) for x in parts]
                except ValueError:
                    cols = None
                    continue
                d = dict(zip(cols, vals))
                rows.append({"step": int(d["Step"]), "P": d.get("c_pvir"), "fmax": d.get("Fmax"),
                             "volume": d.get("Volume")})
            elif cols and parts[:2] == ["Loop", "time"]:
                cols = None
        return rows

    def set_side(self, L: float) -> None:
        self.lmp.command(f"change_box all x final 0 {L:.17g} y final 0 {L:.17g} "
                         f"z final 0 {L:.17g} remap units box")

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        n = int(self.lmp.extract_setting("nlocal"))
        ids = np.array(self.lmp.numpy.extract_atom("id"), copy=True)[:n]
        x = np.array(self.lmp.numpy.extract_atom("x"), copy=True)[:n]
        boxlo, boxhi = self.lmp.extract_box()[:2]
        box = np.asarray(boxhi) - np.asarray(boxlo)
        return (x[np.argsort(ids)] - np.asarray(boxlo)), box

    def close(self):
        self.lmp.close()


def _minimize_until(sim: _Lammps, style: str, ftol: float, maxiter: int, deadline: float,
                    restarts: int = 20) -> dict:
    """``minimize`` repeated (LAMMPS restarts its search directions) until the force
    criterion is met, the iteration budget is spent or the deadline passes."""
    runs = []
    left = maxiter
    while True:
        timeout = max(1.0, deadline - time.perf_counter())
        r = sim.minimize(style, ftol, left, timeout)
        runs.append(r)
        left -= max(r["iterations"], 0)
        done = r["stop"].startswith("force tolerance")
        if done or left <= 0 or time.perf_counter() >= deadline or len(runs) > restarts:
            break
    last = runs[-1]
    return {"wall_s": sum(r["wall_s"] for r in runs),
            "iterations": sum(max(r["iterations"], 0) for r in runs),
            "evaluations": sum(max(r["evaluations"], 0) for r in runs),
            "minimize_calls": len(runs), "stop": last["stop"],
            "force_criterion_met": last["stop"].startswith("force tolerance"),
            "P": last["P"], "volume": last["volume"], "energy": last["energy"]}


def _secant(sim: _Lammps, job: dict, deadline: float) -> dict:
    """Fixed pressure by a bracketed secant (Illinois) loop on φ around fixed-volume CG."""
    v_part = job["particle_volume"]
    P_t, ptol, ftol = job["P_target"], job["ptol"], job["ftol"]
    side = lambda phi: (v_part / phi) ** (1.0 / 3.0)  # noqa: E731
    evals, lo, hi = [], None, None
    illinois_side = None
    phi = job.get("first_phi", SECANT_FIRST_PHI)
    converged = False
    while time.perf_counter() < deadline and len(evals) < job["max_evals"]:
        t0 = time.perf_counter()
        sim.set_side(side(phi))
        r = _minimize_until(sim, "cg", ftol, job["maxiter"], deadline)
        r.update(phi=phi, change_box_s=time.perf_counter() - t0 - r["wall_s"])
        evals.append(r)
        P = r["P"]
        res = P / P_t - 1.0
        r["pressure_residual"] = abs(res)
        if abs(res) < ptol and r["force_criterion_met"]:
            converged = True
            break
        f = P - P_t
        if f > 0:
            if lo is not None and illinois_side == "hi":
                lo = (lo[0], 0.5 * lo[1])         # Illinois: the same end moved twice
            hi, illinois_side = (phi, f), "hi"
        else:
            if hi is not None and illinois_side == "lo":
                hi = (hi[0], 0.5 * hi[1])
            lo, illinois_side = (phi, f), "lo"
        if lo is not None and hi is not None:
            phi = hi[0] - hi[1] * (hi[0] - lo[0]) / (hi[1] - lo[1])
        elif hi is not None:      # above the target only: go down along the secant
            slope = SECANT_SLOPE_GUESS
            ups = [e for e in evals if e["P"] > P_t]
            if len(ups) >= 2 and ups[-1]["phi"] != ups[-2]["phi"]:
                s = (ups[-1]["P"] - ups[-2]["P"]) / (ups[-1]["phi"] - ups[-2]["phi"])
                slope = s if s > 0 else slope
            phi = hi[0] - min(hi[1] / slope, SECANT_MAX_STEP)
        else:                     # below the target only: compress
            phi = lo[0] + 0.02
    last = evals[-1]
    positions, box = sim.state()
    return {"converged": converged, "evals": evals, "n_minimisations": len(evals),
            "wall_s": sum(e["wall_s"] + e["change_box_s"] for e in evals),
            "iterations": sum(e["iterations"] for e in evals),
            "evaluations": sum(e["evaluations"] for e in evals),
            "P": last["P"], "pressure_residual": last["pressure_residual"], "stop": last["stop"],
            "_positions": positions, "_box": box}


def _box_relax(sim: _Lammps, job: dict, style: str) -> dict:
    lmp = sim.lmp
    try:
        lmp.command(f"fix relax all box/relax iso {job['P_target']:.17g} vmax 0.001")
        lmp.command(f"thermo {max(100, job['maxiter'] // 40)}")
        r = sim.minimize(style, job["ftol"], job["maxiter"], job["time_cap"])
        r["history"] = sim.thermo_history()
    except Exception as err:  # LAMMPS raises on a refused combination
        return {"refused": True, "error": str(err).strip().splitlines()[0]}
    positions, box = sim.state()
    r.update(refused=False, pressure_residual=abs(r["P"] / job["P_target"] - 1.0),
             _positions=positions, _box=box)
    return r


def worker(job_path: str) -> int:
    job = json.loads(Path(job_path).read_text())
    if job.get("core") is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {int(job["core"])})
    t0 = time.perf_counter()
    out: dict = {"task": job["task"]}
    try:
        import lammps  # noqa: F401
    except Exception as err:  # ImportError, or OSError from its shared libraries
        out.update(ok=False, error=f"import lammps: {err}")
        Path(job["out"]).write_text(json.dumps(out))
        return 0
    out["import_s"] = time.perf_counter() - t0
    deadline = time.perf_counter() + job.get("time_cap", 3600.0)
    if job["task"] == "probe":
        from lammps import lammps
        try:
            lmp = lammps(cmdargs=["-nocite", "-log", "none", "-screen", "none"])
            have = {f"{cat} {name}": bool(lmp.has_style(cat, name)) for cat, name in
                    [("pair", "harmonic/cut"), ("minimize", "fire"), ("minimize", "cg"),
                     ("fix", "box/relax")]}
            out.update(ok=all(have.values()), styles=have, version=lmp.version(),
                       mpi=bool(lmp.has_mpi_support), **_lmp_version_info(),
                       error=None if all(have.values()) else f"missing styles: {have}")
            lmp.close()
        except Exception as err:
            out.update(ok=False, error=f"LAMMPS start-up: {err}")
        Path(job["out"]).write_text(json.dumps(out))
        return 0
    if job["task"] == "steady":
        runs = []
        for m in job["steps"]:      # a fresh instance per count: the slope is the marginal cost
            sim = _Lammps(job, f"{job['log']}.{m}")
            r = sim.minimize("fire", 0.0, m, None)
            runs.append({"requested": m, "iterations": r["iterations"], "wall_s": r["wall_s"],
                         "evaluations": r["evaluations"], "stop": r["stop"]})
            out["version"] = sim.version
            sim.close()
        out.update(ok=True, runs=runs, **_steady_slope(runs), worker_wall_s=time.perf_counter() - t0)
        out["peak_rss_MiB"] = _peak_rss()
        Path(job["out"]).write_text(json.dumps(out))
        return 0
    try:
        sim = _Lammps(job, job["log"])
    except Exception as err:
        out.update(ok=False, error=f"LAMMPS set-up: {err}")
        Path(job["out"]).write_text(json.dumps(out))
        return 0
    out.update(ok=True, version=sim.version, **_lmp_version_info())
    task = job["task"]
    if task in ("fire", "cg"):
        r = _minimize_until(sim, task, job["ftol"], job["maxiter"], deadline)
        out.update(r)
        out["_positions"], out["_box"] = sim.state()
    elif task == "secant":
        out.update(_secant(sim, job, deadline))
    elif task == "boxrelax":
        out.update(_box_relax(sim, job, job.get("style", "cg")))
    sim.close()
    if "_positions" in out:
        np.savez(job["out"] + ".npz", positions=out.pop("_positions"), box=out.pop("_box"))
        out["state"] = job["out"] + ".npz"
    out["worker_wall_s"] = time.perf_counter() - t0
    out["peak_rss_MiB"] = _peak_rss()
    Path(job["out"]).write_text(json.dumps(out))
    return 0


def _peak_rss() -> float | None:
    try:
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    except (ImportError, OSError):
        return None


def _steady_slope(runs) -> dict:
    """Marginal time per iteration between the shortest and the longest run."""
    a, b = runs[0], runs[-1]
    d_it = b["iterations"] - a["iterations"]
    slope = (b["wall_s"] - a["wall_s"]) / d_it if d_it > 0 else float("nan")
    return {"per_iter_ms": 1e3 * slope, "per_iter_ms_longest_run": 1e3 * b["wall_s"] / max(b["iterations"], 1)}


# =============================================================================== orchestration


def _lammps_env() -> dict:
    env = dict(os.environ)
    lib = Path(sys.prefix) / "lib"
    parts = [p for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    if lib.is_dir() and str(lib) not in parts:
        env["LD_LIBRARY_PATH"] = os.pathsep.join([str(lib)] + parts)
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def run_lammps(job: dict, workdir: Path, name: str, timeout: float) -> dict:
    """Run one LAMMPS job in a fresh process; adds the process's whole wall time."""
    job = dict(job, out=str(workdir / f"{name}.json"), log=str(workdir / f"{name}.log"))
    path = workdir / f"{name}.job.json"
    path.write_text(json.dumps(job))
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", str(path)],
                              env=_lammps_env(), capture_output=True, text=True,
                              timeout=timeout + 120)
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": f"LAMMPS process timed out after {timeout + 120:.0f} s"}
    wall = time.perf_counter() - t0
    try:
        out = json.loads(Path(job["out"]).read_text())
    except (OSError, ValueError):
        tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-3:]
        return {"ok": False, "error": f"LAMMPS process exited {proc.returncode}: {' | '.join(tail)}"}
    out["process_wall_s"] = wall
    return out


def write_data_file(path: Path, positions: np.ndarray, box: float, radii: np.ndarray) -> list:
    """LAMMPS data file (atom_style atomic, one type per distinct radius); returns the radius of
    each type."""
    types = np.unique(radii)
    if types.size > 64:
        raise SystemExit(f"{types.size} distinct radii: too many LAMMPS types for this benchmark")
    tid = np.searchsorted(types, radii) + 1
    lines = ["jamjax random start (lammps_peer.py)", "", f"{len(radii)} atoms",
             f"{types.size} atom types", ""]
    lines += [f"0 {box:.17g} {a}lo {a}hi" for a in "xyz"]
    lines += ["", "Masses", ""] + [f"{t + 1} 1" for t in range(types.size)]
    lines += ["", "Atoms # atomic", ""]
    lines += [f"{i + 1} {t} {x:.17g} {y:.17g} {z:.17g}"
              for i, (t, (x, y, z)) in enumerate(zip(tid, positions))]
    path.write_text("\n".join(lines) + "\n")
    return [float(t) for t in types]


class Bench:
    """The jamjax side (in this process) and the bookkeeping."""

    def __init__(self, args, workdir: Path):
        import jamjax  # noqa: I001  (sets XLA flags and x64 before JAX computes anything)
        import jax
        from jax._src import dispatch

        self.jamjax, self.jax = jamjax, jax
        from jamjax import observables
        from jamjax._jam import _dt_max, _setup

        self.obs, self._setup_fn, self._dt_max = observables, _setup, _dt_max
        self.args, self.workdir = args, workdir
        self.compile_s = 0.0
        events = {dispatch.JAXPR_TRACE_EVENT, dispatch.JAXPR_TO_MLIR_MODULE_EVENT,
                  dispatch.BACKEND_COMPILE_EVENT}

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
        s = self._setup_fn(scene, seed)
        box = float(s.box0[0])
        return s.s0 * box, box, np.asarray(s.radii, np.float64)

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
        pk = self.jamjax.packing_from_positions(positions, radii, box)
        f = np.linalg.norm(self.obs.net_forces(pk), axis=-1)
        P = self.obs.pressure(pk)
        out = {"phi": self.obs.volume_fraction(pk), "Z": self.obs.coordination(pk),
               "rattlers": int(np.sum(self.obs.rattlers(pk))), "max_F": float(f.max()),
               "P": P, "P_star": 4.0 * P / math.pi,
               "mean_f": float(np.mean(pk.contacts.force)) if pk.contacts.n else 0.0}
        if p_target is not None:
            out["pressure_residual"] = abs(P / p_target - 1.0)
        return out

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
        return dict(task=task, data=str(data), type_radii=types, core=self.args.core_id,
                    timestep=self.dt_max / 10.0, ftol=FTOL, skin=self.args.skin, **kw)

    @property
    def dt_max(self):
        return float(self._dt_max(1.0, 1e-2))   # α = 1: 0.45/√π at every pressure

    # ---------------------------------------------------------------- whole process
    def cli(self, p_star, seed, tol, cache_dir: str) -> dict:
        out_dir = self.workdir / f"cli_P{p_star:g}_s{seed}"
        cmd = [sys.executable, "-m", "jamjax.cli", "jam", "bidisperse",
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


def _median(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return statistics.median(xs) if xs else float("nan")


def _mean_sd(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    if not xs:
        return float("nan"), float("nan")
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def machine(bench: Bench | None, lammps_info: dict) -> dict:
    import jax
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(),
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


def _get(rows, *keys):
    out = []
    for r in rows:
        v = r
        for k in keys:
            v = v.get(k) if isinstance(v, dict) else None
        out.append(v if isinstance(v, (int, float)) and not isinstance(v, bool) else None)
    return out


def _ratio(num, den):
    a, b = _median(num), _median(den)
    paired = [x / y for x, y in zip(num, den) if x is not None and y is not None and y > 0]
    return {"ratio_of_medians": a / b if b and math.isfinite(b) and b > 0 else float("nan"),
            "median_paired": _median(paired), "paired": paired, "num_median": a, "den_median": b}


def summarise(res: dict) -> dict:
    fv = res["fixed_volume"]
    s = {"ratios": {}, "distributions": {}}
    R = s["ratios"]
    R["fixed volume: time/iteration, jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "jamjax_fire", "per_iter_ms"), _get(fv, "lammps_fire", "per_iter_ms"))
    R["fixed volume: time/iteration near a minimum (marginal), jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "steady", "jamjax", "per_iter_ms"), _get(fv, "steady", "lammps_fire", "per_iter_ms"))
    R["fixed volume: time/iteration, jamjax FIRE / LAMMPS CG force evaluation"] = _ratio(
        _get(fv, "jamjax_fire", "per_iter_ms"), _get(fv, "lammps_cg", "per_eval_ms"))
    R["fixed volume: time to converge, jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "jamjax_fire", "time_s"), _get(fv, "lammps_fire", "time_s"))
    R["fixed volume: time to converge, jamjax FIRE / LAMMPS CG"] = _ratio(
        _get(fv, "jamjax_fire", "time_s"), _get(fv, "lammps_cg", "time_s"))
    R["fixed volume: iterations, jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "jamjax_fire", "steps"), _get(fv, "lammps_fire", "iterations"))
    for key, rows in res["fixed_pressure"].items():
        ls = _get(rows, "lammps_secant", "time_s")
        R[f"P* = {key}: time, jamjax relax / LAMMPS secant-CG"] = _ratio(
            _get(rows, "jamjax_relax", "time_s"), ls)
        R[f"P* = {key}: time, jamjax jam / LAMMPS secant-CG"] = _ratio(
            _get(rows, "jamjax_jam", "time_s"), ls)
        R[f"P* = {key}: whole process, jamjax jam CLI (cold cache) / LAMMPS"] = _ratio(
            _get(rows, "cli_cold", "process_wall_s"), _get(rows, "lammps_secant", "process_wall_s"))
        R[f"P* = {key}: whole process, jamjax jam CLI (warm cache) / LAMMPS"] = _ratio(
            _get(rows, "cli_warm", "process_wall_s"), _get(rows, "lammps_secant", "process_wall_s"))
        R[f"P* = {key}: time/iteration, jamjax relax / LAMMPS CG force evaluation"] = _ratio(
            _get(rows, "jamjax_relax", "per_iter_ms"), _get(rows, "lammps_secant", "per_eval_ms"))
        for code in ("jamjax_relax", "jamjax_jam", "lammps_secant", "lammps_boxrelax", "cli_cold"):
            d = {}
            for q in ("phi", "Z", "max_F", "pressure_residual"):
                m, sd = _mean_sd(_get(rows, code, q))
                d[q] = {"mean": m, "sd": sd, "values": _get(rows, code, q)}
            s["distributions"][f"P* = {key}: {code}"] = d
    for code in ("jamjax_fire", "lammps_fire", "lammps_cg"):
        d = {}
        for q in ("phi", "Z", "P_star", "max_F"):
            m, sd = _mean_sd(_get(fv, code, q))
            d[q] = {"mean": m, "sd": sd, "values": _get(fv, code, q)}
        s["distributions"][f"fixed volume: {code}"] = d
    return s


# =============================================================================== printing


def _fmt(x, spec=".3g"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _line(name, r, iters_key="iterations"):
    if not r or r.get("ok") is False:
        return f"  {name:<22} FAILED: {r.get('error') if r else 'no result'}"
    it = r.get("steps", r.get(iters_key))
    ok = "yes" if r.get("criteria_met") else "NO"
    extra = f" evals {r['evaluations']}" if "evaluations" in r else ""
    comp = f" (compile {r['compile_s']:.2f} s subtracted)" if r.get("compile_s", 0) > 0.01 else ""
    if r.get("rerun"):
        comp += (f" (re-timed: 1st call {r['first_call']['wall_s']:.2f} s incl. "
                 f"{r['first_call']['compile_s']:.2f} s compile)")
    return (f"  {name:<22} iters {_fmt(it, 'd') if isinstance(it, int) else _fmt(it)}{extra} "
            f"time {_fmt(r.get('time_s'), '.3f')} s, {_fmt(r.get('per_iter_ms'), '.4f')} ms/iter; "
            f"phi {_fmt(r.get('phi'), '.5f')} Z {_fmt(r.get('Z'), '.3f')} "
            f"max|F| {_fmt(r.get('max_F'), '.1e')} "
            f"|P/Pt-1| {_fmt(r.get('pressure_residual'), '.1e')} criteria {ok}{comp}")


def _print_fv(row):
    print(f"seed {row['seed']}, fixed volume phi = {PHI_FIXED}:")
    for k in ("jamjax_fire", "lammps_fire", "lammps_cg"):
        print(_line(k, row.get(k)))
    st = row.get("steady")
    if st:
        lam = st["lammps_fire"]
        print(f"  near a minimum, marginal ms/iteration: jamjax {st['jamjax']['per_iter_ms']:.4f}, "
              f"LAMMPS FIRE {_fmt(lam.get('per_iter_ms'), '.4f')} (ratio {_fmt(st['ratio'])}); "
              f"iterations {[r['iterations'] for r in st['jamjax']['runs']]} / "
              f"{[r['iterations'] for r in lam.get('runs', [])]}")
    sys.stdout.flush()


def _print_fp(row):
    print(f"seed {row['seed']}, fixed pressure P* = {row['P_star']:g} (p_hat {row['p_hat']:.4g}):")
    for k in ("jamjax_relax", "jamjax_jam", "lammps_secant"):
        print(_line(k, row.get(k)))
    if "lammps_secant" in row and row["lammps_secant"].get("evals"):
        ev = row["lammps_secant"]["evals"]
        print(f"    secant: {len(ev)} CG minimisations, phi " +
              " -> ".join(f"{e['phi']:.6f}" for e in ev) +
              f"; whole LAMMPS process {row['lammps_secant'].get('process_wall_s', float('nan')):.2f} s")
    br = row.get("lammps_boxrelax")
    if br:
        if br.get("ok") is False or br.get("refused"):
            print(f"  lammps box/relax       FAILED: {br.get('error')}")
        else:
            print(f"  lammps box/relax (cg)  stop '{br.get('stop')}' after {br.get('iterations')} "
                  f"iters ({br.get('wall_s', float('nan')):.1f} s): P* {_fmt(br.get('P_star'))} "
                  f"|P/Pt-1| {_fmt(br.get('pressure_residual'), '.1e')} max|F| "
                  f"{_fmt(br.get('max_F'), '.1e')} phi {_fmt(br.get('phi'), '.4f')} "
                  f"Z {_fmt(br.get('Z'), '.2f')}")
    for k in ("cli_cold", "cli_warm"):
        c = row.get(k)
        if c:
            print(f"  jamjax CLI ({c.get('cache')} cache)  process {c['process_wall_s']:.2f} s "
                  f"(exit {c['returncode']}), steps {c.get('steps')}, max|F| "
                  f"{_fmt(c.get('max_F'), '.1e')} |P/Pt-1| {_fmt(c.get('pressure_residual'), '.1e')}"
                  + (f" ERROR {c['error']}" if c.get("error") else ""))
    sys.stdout.flush()


def _loads(x):
    return "/".join(f"{v:.1f}" for v in x) if x else "?"


def print_report(res: dict) -> None:
    m, cfg = res["machine"], res["config"]
    print()
    print("=" * 100)
    print(f"jamjax vs LAMMPS — {m['platform']}, {m['cpu']}, {m['cpu_count']} CPUs (both codes pinned "
          f"to core {cfg['core']}, serial), Python {m['python']}, jax {m['jax']}, jamjax "
          f"{m['jamjax']}, LAMMPS {m['lammps']} (PyPI lammps {m['lammps_dist']})")
    print(f"N = {cfg['n']} bidisperse 1.05/0.95, harmonic K = pi/2, ftol {cfg['ftol']:g} (max per-"
          f"particle |F|), |P/Pt-1| < {cfg['ptol']:g}; seeds {cfg['seeds']}; load average "
          f"{_loads(m.get('loadavg_start'))} -> {_loads(m.get('loadavg_end'))}; total "
          f"{res['total_wall_s']:.0f} s; peak RSS "
          + ", ".join(f"{k} {v:.0f} MiB" for k, v in (m.get("peak_rss_MiB") or {}).items()))
    print("-" * 100)
    print(f"{'ratio (jamjax / LAMMPS)':<78} {'of medians':>10} {'paired med':>10}  per seed")
    for name, r in res["summary"]["ratios"].items():
        if not r["paired"]:
            continue
        print(f"{name:<78} {_fmt(r['ratio_of_medians']):>10} {_fmt(r['median_paired']):>10}  "
              + " ".join(_fmt(x) for x in r["paired"]))
    print("-" * 100)
    print("medians over seeds: time s, iterations, ms/iteration")
    fv = res["fixed_volume"]
    for code in ("jamjax_fire", "lammps_fire", "lammps_cg"):
        it_key = "steps" if code.startswith("jamjax") else "iterations"
        print(f"  fixed volume {code:<16} time {_fmt(_median(_get(fv, code, 'time_s')))} s, "
              f"iters {_fmt(_median(_get(fv, code, it_key)), '.0f')}, "
              f"{_fmt(_median(_get(fv, code, 'per_iter_ms')), '.4f')} ms/iter, converged "
              f"{sum(bool(r.get(code, {}).get('criteria_met')) for r in fv)}/{len(fv)}")
    for key, rows in res["fixed_pressure"].items():
        for code in ("jamjax_relax", "jamjax_jam", "lammps_secant", "cli_cold", "cli_warm"):
            tkey = "process_wall_s" if code.startswith("cli") else "time_s"
            it_key = "iterations" if code.startswith("lammps") else "steps"
            vals = _get(rows, code, tkey)
            if all(v is None for v in vals):
                continue
            print(f"  P* = {key:<6} {code:<16} time {_fmt(_median(vals))} s, iters "
                  f"{_fmt(_median(_get(rows, code, it_key)), '.0f')}, converged "
                  f"{sum(bool(r.get(code, {}).get('criteria_met')) for r in rows)}/{len(rows)}"
                  + (f", whole process {_fmt(_median(_get(rows, code, 'process_wall_s')))} s"
                     if code == "lammps_secant" else ""))
    print("-" * 100)
    print("jammed states (mean ± sd over seeds; the packings differ, compare distributions)")
    for name, d in res["summary"]["distributions"].items():
        if all(v is None for v in d["phi"]["values"]):
            continue
        print(f"  {name:<34} phi {_fmt(d['phi']['mean'], '.5f')} ± {_fmt(d['phi']['sd'], '.5f')}   "
              f"Z {_fmt(d['Z']['mean'], '.3f')} ± {_fmt(d['Z']['sd'], '.3f')}   max|F| up to "
              f"{_fmt(max([v for v in d['max_F']['values'] if v is not None], default=None), '.1e')}")
    if res.get("boxrelax_fire"):
        b = res["boxrelax_fire"]
        print(f"LAMMPS fix box/relax with min_style fire: "
              f"{'refused: ' + str(b.get('error')) if b.get('refused') or b.get('ok') is False else 'ran, stop ' + str(b.get('stop'))}")
    print("=" * 100)


# =============================================================================== figure


def plot(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ratios = {k: v for k, v in res["summary"]["ratios"].items()
              if v["paired"] and "iterations," not in k}
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.5), gridspec_kw={"width_ratios": [2.2, 1, 1]})
    ax = axes[0]
    names = list(ratios)
    y = np.arange(len(names))
    vals = [ratios[k]["ratio_of_medians"] for k in names]
    ax.barh(y, vals, color=["C0" if v <= 1 else "C3" for v in vals])
    for yi, k in zip(y, names):
        ax.plot(ratios[k]["paired"], [yi] * len(ratios[k]["paired"]), "k.", ms=4)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.axvline(2.5, color="0.5", lw=0.8, ls="--")
    ax.text(2.5, len(names) - 0.4, " 2.5", color="0.4", fontsize=7, va="bottom")
    ax.set_xscale("log")
    ax.set_yticks(y, [k.replace("jamjax ", "").replace("LAMMPS ", "L ") for k in names], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("time ratio jamjax / LAMMPS (bars: ratio of medians; dots: per seed)")
    cfg = res["config"]
    ax.set_title(f"N = {cfg['n']}, one core each, {res['machine']['cpu_count']}-CPU "
                 f"{res['machine']['cpu'][:30]}", fontsize=9)
    for col, q in ((1, "phi"), (2, "Z")):
        ax = axes[col]
        xt, labels, i = [], [], 0
        for key, rows in res["fixed_pressure"].items():
            for code, c in (("jamjax_relax", "C0"), ("jamjax_jam", "C2"), ("lammps_secant", "C3")):
                v = [x for x in _get(rows, code, q) if x is not None]
                ax.plot([i] * len(v), v, "o", color=c, ms=5, alpha=0.8)
                xt.append(i)
                labels.append(f"{code.replace('jamjax_', 'jj ').replace('lammps_', 'L ')}\nP*={key}")
                i += 1
            i += 0.5
        for code, c in (("jamjax_fire", "C0"), ("lammps_fire", "C3"), ("lammps_cg", "C1")):
            v = [x for x in _get(res["fixed_volume"], code, q) if x is not None]
            if q == "Z":
                ax.plot([i] * len(v), v, "s", color=c, ms=5, alpha=0.8)
                xt.append(i)
                labels.append(f"{code.replace('jamjax_', 'jj ').replace('lammps_', 'L ')}\nphi=0.66")
                i += 1
        ax.set_xticks(xt, labels, fontsize=6, rotation=90)
        ax.set_ylabel({"phi": "φ", "Z": "Z (no rattlers)"}[q])
        ax.set_title(f"{'φ' if q == 'phi' else 'Z'} per seed", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# =============================================================================== main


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
    ap.add_argument("--no-boxrelax", action="store_true")
    ap.add_argument("--no-whole-process", action="store_true")
    ap.add_argument("--no-warm-cache", action="store_true",
                    help="whole-process jamjax with a cold compilation cache only")
    ap.add_argument("--results", type=Path, default=None)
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
    results = args.results or RESULTS.with_name(f"lammps_peer{suffix}.json")
    figure = args.figure or FIGURE.with_name(f"lammps_peer{suffix}.png")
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
