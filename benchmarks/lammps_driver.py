"""The LAMMPS side of benchmarks/lammps_peer.py: a LAMMPS instance driven through its Python
module (one serial process per job), the fixed-volume minimisers, the secant loop on φ around
fixed-volume CG (the fixed-pressure reference), ``fix box/relax``, and the data file of the
common random start. ``python benchmarks/lammps_driver.py JOB.json`` runs one job (the worker
that lammps_peer.py starts with LD_LIBRARY_PATH set); ``run_lammps(..., ranks=k)`` runs it as
``mpirun -np k`` (the ``lammps[mpi]`` wheel's MPICH): every rank runs the same driver on the same
global numbers (thermo, the log after a collective sync), rank 0 writes the results.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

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
        self.size = int(self.lmp.extract_setting("world_size"))
        if self.size > 1:       # a collective evaluation: every rank reads the log after it
            self.lmp.command("variable jamjax_sync equal count(all)")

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
        if self.size > 1:       # rank 0 has flushed the log once this returns on any rank
            self.lmp.extract_variable("jamjax_sync")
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
        boxlo, boxhi = self.lmp.extract_box()[:2]
        box = np.asarray(boxhi) - np.asarray(boxlo)
        if self.size > 1:       # every rank's atoms, by id, on every rank
            x = np.ctypeslib.as_array(self.lmp.gather_atoms("x", 1, 3)).reshape(-1, 3)
            return x.copy() - np.asarray(boxlo), box
        n = int(self.lmp.extract_setting("nlocal"))
        ids = np.array(self.lmp.numpy.extract_atom("id"), copy=True)[:n]
        x = np.array(self.lmp.numpy.extract_atom("x"), copy=True)[:n]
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
    rank = int(os.environ.get("PMI_RANK", "0"))         # MPICH's rank of this process
    cores = job.get("cores") or ([job["core"]] if job.get("core") is not None else [])
    if cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {int(cores[rank % len(cores)])})
    if rank:                # rank 0 writes the results; the others, beside them
        job = dict(job, out=f"{job['out']}.rank{rank}")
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


def run_lammps(job: dict, workdir: Path, name: str, timeout: float, ranks: int = 1) -> dict:
    """Run one LAMMPS job in a fresh process (``ranks`` > 1: ``mpirun -np ranks``, rank r on
    ``job["cores"][r]`` where given); adds the whole wall time and the ranks."""
    job = dict(job, out=str(workdir / f"{name}.json"), log=str(workdir / f"{name}.log"))
    path = workdir / f"{name}.job.json"
    path.write_text(json.dumps(job))
    cmd = [sys.executable, str(Path(__file__).resolve()), str(path)]
    if ranks > 1:
        mpirun = Path(sys.executable).parent / "mpirun"
        cmd = [str(mpirun) if mpirun.exists() else "mpirun", "-np", str(ranks)] + cmd
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd,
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
    out["mpi_ranks"] = ranks
    return out


def lammps_job(task: str, data, types: list, core, *, skin: float = 0.3, **kw) -> dict:
    """A worker job with the settings every comparison shares: the data file and its type radii,
    the core, ``timestep`` = jamjax's dt_max / 10 (LAMMPS FIRE's tmax = 10 gives jamjax's dt_max),
    ftol = FTOL, the neighbour skin; ``kw`` adds the task's own (maxiter, P_target, ...)."""
    from jamjax.protocols.schedule import dt_max
    return dict(task=task, data=str(data), type_radii=types, core=core,
                timestep=float(dt_max(1.0, 1e-2)) / 10.0, ftol=FTOL, skin=skin, **kw)


def check_state(positions, radii, box, p_target=None) -> dict:
    """jamjax's own analysis of a final state (either code's): φ, Z, rattlers, the largest net
    force, the virial pressure (and P* = 4P/π), ⟨f⟩, and |P/P_t − 1| when a target is given."""
    import jamjax
    from jamjax import observables as obs
    pk = jamjax.packing_from_positions(positions, radii, box)
    f = np.linalg.norm(obs.net_forces(pk), axis=-1)
    P = obs.pressure(pk)
    out = {"phi": obs.volume_fraction(pk), "Z": obs.coordination(pk),
           "rattlers": int(np.sum(obs.rattlers(pk))), "max_F": float(f.max()),
           "P": P, "P_star": 4.0 * P / math.pi,
           "mean_f": float(np.mean(pk.contacts.force)) if pk.contacts.n else 0.0}
    if p_target is not None:
        out["pressure_residual"] = abs(P / p_target - 1.0)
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


if __name__ == "__main__":
    sys.exit(worker(sys.argv[1]))
