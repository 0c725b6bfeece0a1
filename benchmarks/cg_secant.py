"""The last continuation stage by LAMMPS' own method, on jamjax's force kernel (issue 18, item 2).

Does jamjax's FIRE fall behind at large N because of FIRE, or because of the landscape? Here
the fixed-pressure reference of benchmarks/lammps_peer.py — the bracketed secant (Illinois) loop
on φ of ``lammps_driver._secant``, unchanged — drives a fixed-volume nonlinear CG written after
LAMMPS' ``min_style cg`` (Polak–Ribière, ``linemin quadratic``: backtracking with a secant
projection of F·h, dmax 0.1, ``min_modify norm max``) on the numba engine's force kernel
(``kernels.pair_forces``; a cKDTree pair list with skin 0.3, rebuilt when a droplet has moved
half of it). Per case (bidisperse, N, Π, seed, one core):

  * ``fire``: jamjax's default protocol (numba engine), its steps per stage;
  * ``cg_last``: from FIRE's state after the first stage (p̂ = 1e-2, tol 1e-3), the secant-CG to
    jamjax's own last-stage criteria (max|F| < tol ⟨f⟩, |P/Π − 1| < ``--ptol``): force
    evaluations against FIRE's last-stage steps (one force evaluation each);
  * ``cg_all`` (``--all``): the whole LAMMPS protocol from the random start (quench at φ = 0.66,
    then the secant) to LAMMPS' criteria, to check this CG against LAMMPS' counts
    (benchmarks/results/jam_scaling.json).

    python benchmarks/cg_secant.py --n 2000 8000 --seeds 0 1 --core 1 [--all]

Writes benchmarks/results/cg_secant.json (merged by case).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from jam_scaling import _scene  # noqa: E402  (the same bidisperse scene as §9)
from machine import describe  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "cg_secant.json"

# LAMMPS' min_linesearch.cpp constants
ALPHA_MAX, ALPHA_REDUCE, BACKTRACK_SLOPE, QUADRATIC_TOL = 1.0, 0.5, 0.4, 0.1
EMACH, EPS_QUAD = 1e-8, 1e-28
DMAX = 0.1
SKIN = 0.3


class KernelCG:
    """Fixed-volume CG on the numba force kernel; the duck type ``lammps_driver._secant`` drives
    (``set_side``, ``minimize``, ``state``)."""

    def __init__(self, x, box, radii):
        from jamjax.backends import kernels as K
        self.K = K
        self.x = np.ascontiguousarray(x, np.float64)           # real coordinates, in [0, L)
        self.L = float(box[0])
        self.radii = np.ascontiguousarray(radii, np.float64)
        self.n, self.d = self.x.shape
        self.force = np.zeros_like(self.x)
        self.stats = np.zeros(self.d + 3)
        self.evaluations = 0
        self.rebuilds = 0
        self._build()

    # -- pair list and forces ---------------------------------------------------------------
    def _build(self):
        from scipy.spatial import cKDTree
        L = self.L
        tree = cKDTree(np.mod(self.x, L), boxsize=L)
        cut = 2.0 * self.radii.max() + SKIN
        self.pairs = np.ascontiguousarray(tree.query_pairs(cut, output_type="ndarray").T,
                                          np.int32)
        self.x_ref = self.x.copy()
        self.rebuilds += 1

    def _evaluate(self, x):
        if np.max(np.sum((x - self.x_ref) ** 2, axis=1)) > (0.5 * SKIN) ** 2:
            self.x[:] = x
            self._build()
        L = self.L
        s = x / L
        self.K.pair_forces(s, np.full(self.d, L), self.radii, 1.0, True, False, self.pairs,
                           np.zeros(0), self.force, self.stats, (0,) * self.d)
        self.evaluations += 1
        return float(self.stats[self.d])

    def pressure(self):
        return float(np.sum(self.stats[:self.d])) / (self.d * self.L ** self.d)

    def mean_force(self):
        nc = self.stats[self.d + 2]
        return float(self.stats[self.d + 1] / nc) if nc else 0.0

    # -- the driver's interface ---------------------------------------------------------------
    def set_side(self, L):
        self.x *= L / self.L
        self.L = float(L)
        self._build()

    def state(self):
        return np.mod(self.x, self.L), np.full(self.d, self.L)

    def minimize(self, style, ftol, maxiter, timeout_s, rel_ftol=None):
        t0 = time.perf_counter()
        ev0 = self.evaluations
        x = self.x.copy()
        e = self._evaluate(x)
        f = self.force.copy()
        g = f.copy()
        h = f.copy()
        gg = float(np.vdot(f, f))
        nlimit = min(2**31 - 1, x.size)
        stop = "max iterations"
        it = 0

        def fmax():
            return float(np.sqrt(np.max(np.sum(self.force ** 2, axis=1))))

        def tol():
            return ftol if rel_ftol is None else max(ftol, rel_ftol * self.mean_force())

        if fmax() < tol():
            stop = "force tolerance"
        else:
            while it < maxiter:
                it += 1
                x, e, f, fail = self._linemin(x, e, f, h)
                if fail:
                    stop = fail
                    break
                if fmax() < tol():
                    stop = "force tolerance"
                    break
                if timeout_s and time.perf_counter() - t0 > timeout_s:
                    stop = "timeout"
                    break
                ff, fg = float(np.vdot(f, f)), float(np.vdot(f, g))
                beta = max(0.0, (ff - fg) / gg)
                if (it + 1) % nlimit == 0:
                    beta = 0.0
                gg = ff
                g = f.copy()
                h = g + beta * h
                if float(np.vdot(g, h)) <= 0.0:
                    h = g.copy()
        self.x[:] = x
        return {"style": "kernel-cg", "wall_s": time.perf_counter() - t0, "iterations": it,
                "evaluations": self.evaluations - ev0, "stop": stop, "P": self.pressure(),
                "energy": e, "volume": self.L ** self.d, "max_F": fmax(),
                "mean_f": self.mean_force()}

    def _linemin(self, x0, e0, f0, h):
        """LAMMPS' ``linemin_quadratic``: returns (x, E, F, failure or None)."""
        fdothall = float(np.vdot(f0, h))
        if fdothall <= 0.0:
            return x0, e0, f0, "search direction is not downhill"
        hmax = float(np.max(np.abs(h)))
        if hmax == 0.0:
            return x0, e0, f0, "forces are zero"
        alpha_max = min(ALPHA_MAX, DMAX / hmax)
        alpha, alphaprev, fhprev, engprev = alpha_max, 0.0, fdothall, e0

        def step(a):
            x = x0 + a * h
            return x, self._evaluate(x), self.force.copy()

        while True:
            x, e, f = step(alpha)
            fh = float(np.vdot(f, h))
            delfh = fh - fhprev
            if abs(fh) < EPS_QUAD or abs(delfh) < EPS_QUAD:
                x, e, f = step(0.0)
                return x, e, f, "linesearch alpha is zero (quadratic)"
            relerr = abs(1.0 - (0.5 * (alpha - alphaprev) * (fh + fhprev) + e) / engprev)
            alpha0 = alpha - (alpha - alphaprev) * fh / delfh
            if relerr <= QUADRATIC_TOL and 0.0 < alpha0 < alpha_max:
                x, e, f = step(alpha0)
                if e - e0 < EMACH:
                    return x, e, f, None
            de_ideal = -BACKTRACK_SLOPE * alpha * fdothall
            if e - e0 <= de_ideal:
                return x, e, f, None
            fhprev, engprev, alphaprev = fh, e, alpha
            alpha *= ALPHA_REDUCE
            if alpha <= 0.0 or de_ideal >= -EMACH:
                x, e, f = step(0.0)
                return x, e, f, "linesearch alpha is zero"


def case(n, pressure_pa, seed, ptol, do_all, time_cap):
    import lammps_driver as LD
    from jamjax.protocols import schedule as sch
    from jamjax.protocols.driver import Schedule
    from jamjax.protocols.jam import batch_radii, run_protocol
    from jamjax.protocols.setup import problem_of, setup

    scene = _scene(n, pressure_pa, seed)
    st = setup(scene)
    problem = problem_of(scene, st)
    p_hat = st.units.reduced_pressure(pressure_pa)
    full = sch.schedule_of(scene, p_hat)
    radii = batch_radii([st])
    out = {"n": n, "pressure_Pa": pressure_pa, "p_hat": p_hat, "seed": seed, "ptol": ptol,
           "machine": describe() + ", one core"}
    t0 = time.perf_counter()
    r = run_protocol(scene, problem, [st], [full], st.s0[None], st.box0[None], radii,
                     label="fire", progress=False)
    out["fire"] = {"wall_s": time.perf_counter() - t0, "steps": int(r.steps[0]),
                   "stages": [h["steps"] for h in r.history[0]],
                   "status": [h["status"] for h in r.history[0]]}
    first = Schedule(full.stages[:1], full.alpha, full.max_steps, full.dt_max[:1])
    r1 = run_protocol(scene, problem, [st], [first], st.s0[None], st.box0[None], radii,
                      label="stage 1", progress=False)
    assert int(r1.steps[0]) == out["fire"]["stages"][0], (r1.steps, out["fire"]["stages"])
    rad = np.asarray(st.radii, np.float64)
    vol = float(np.sum(4.0 / 3.0 * math.pi * rad ** 3))
    box1 = np.asarray(r1.box[0])
    tol = scene.run.tolerance
    sim = KernelCG(np.asarray(r1.s[0]) * box1, box1, rad)
    minimize = sim.minimize
    sim.minimize = lambda style, ftol, maxiter, timeout: minimize(style, 0.0, maxiter, timeout,
                                                                    rel_ftol=tol)
    job = {"particle_volume": vol, "P_target": p_hat, "ptol": ptol, "ftol": 0.0,
           "first_phi": vol / float(np.prod(box1)), "max_evals": 60, "maxiter": 5_000_000}
    t0 = time.perf_counter()
    res = LD._secant(sim, job, time.perf_counter() + time_cap)
    out["cg_last"] = _summary(res, sim, time.perf_counter() - t0, rad, p_hat, n)
    out["cg_last"]["fire_last_stage_steps"] = out["fire"]["stages"][-1]
    if do_all:
        sim = KernelCG(np.asarray(st.s0) * np.asarray(st.box0), np.asarray(st.box0), rad)
        job = {"particle_volume": vol, "P_target": p_hat, "ptol": LD.PTOL, "ftol": LD.FTOL,
               "first_phi": LD.SECANT_FIRST_PHI, "max_evals": 60, "maxiter": 5_000_000}
        t0 = time.perf_counter()
        res = LD._secant(sim, job, time.perf_counter() + time_cap)
        out["cg_all"] = _summary(res, sim, time.perf_counter() - t0, rad, p_hat, n)
    return out


def _summary(res, sim, wall, radii, p_hat, n):
    import lammps_driver as LD
    s = {"converged": res["converged"], "wall_s": wall, "evaluations": res["evaluations"],
         "iterations": res["iterations"], "n_minimisations": res["n_minimisations"],
         "rebuilds": sim.rebuilds, "ns_per_droplet_evaluation": 1e9 * wall / (res["evaluations"] * n),
         "minimisations": [dict(phi=e["phi"], evaluations=e["evaluations"], P=e["P"],
                                stop=e["stop"]) for e in res["evals"]]}
    s.update(LD.check_state(res["_positions"], radii, res["_box"], p_hat))
    s["lammps_criteria_met"] = bool(s["max_F"] < LD.FTOL and s["pressure_residual"] < LD.PTOL)
    return s


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2000, 8000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--pressure-pa", type=float, default=10.0)
    ap.add_argument("--ptol", type=float, default=1e-8)
    ap.add_argument("--all", action="store_true")
    ap.add_argument("--core", type=int, default=None)
    ap.add_argument("--time-cap", type=float, default=3600.0)
    a = ap.parse_args()
    if a.core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.core})
    runs = json.loads(RESULTS.read_text())["runs"] if RESULTS.exists() else []
    for n in a.n:
        for seed in a.seeds:
            out = case(n, a.pressure_pa, seed, a.ptol, a.all, a.time_cap)
            key = (n, a.pressure_pa, seed, a.ptol)
            runs = [r for r in runs if (r["n"], r["pressure_Pa"], r["seed"], r["ptol"]) != key]
            runs.append(out)
            RESULTS.write_text(json.dumps({"runs": runs}, indent=1) + "\n")
            c = out["cg_last"]
            line = (f"N={n} seed={seed}: FIRE stages {out['fire']['stages']} "
                    f"({out['fire']['wall_s']:.1f} s); CG-secant last stage {c['evaluations']} "
                    f"evaluations in {c['n_minimisations']} minimisations, {c['wall_s']:.1f} s, "
                    f"converged {c['converged']}, max_F/<f> {c['max_F'] / c['mean_f']:.2e}, "
                    f"|P/Pt-1| {c['pressure_residual']:.1e}")
            if "cg_all" in out:
                c = out["cg_all"]
                line += (f"; whole LAMMPS protocol {c['evaluations']} evaluations, "
                         f"{c['wall_s']:.1f} s, converged {c['converged']}")
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
