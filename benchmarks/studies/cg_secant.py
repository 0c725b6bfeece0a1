"""The last continuation stage by LAMMPS' own method, on jamjax's force kernel.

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
    (jam_scaling.json);
  * ``cg_enthalpy`` (``--modes enthalpy``): from the same state, one CG on the
    enthalpy H = U + Π V with the box as a coordinate (``EnthalpyCG``: the engines' FIRE
    coordinates, LAMMPS' quadratic line search) instead of the secant's minimisations at
    fixed volume, to jamjax's criteria; ``cg_enthalpy_secant`` (``--modes enthalpy-secant``)
    the same with a line search that mostly takes one evaluation per iteration.

    python benchmarks/studies/cg_secant.py --n 2000 8000 --seeds 0 1 --core 1 [--all]
    python benchmarks/studies/cg_secant.py --n 16000 --seeds 0 1 --modes enthalpy --known-fire --core 0
    python benchmarks/studies/cg_secant.py --table

Evaluation counts are deterministic for a case (one BLAS thread, see below) but not robust:
a last-bit change in a dot product sends the CG to another minimum (N = 8 000 seed 0:
25 074 and 41 966 evaluations with two BLAS threads and one), so compare medians over seeds.

Writes benchmarks/results/<machine>/cg_secant.json (merged by case; ``--results``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

# One BLAS thread: the CG's dot products (np.vdot) are then summed in one order on every run.
# With OpenBLAS' default threads (it starts them at import, before --core pins this process)
# vectors of ≳ 10⁴ elements are split between threads, the last bits of F·h change, and a CG
# path on this landscape (chaotic: benchmarks/studies/README.md) goes elsewhere.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from jam_scaling import _scene  # noqa: E402  (the same bidisperse scene as jam_scaling.py)
from machine import describe, kept_results, results_file, results_option  # noqa: E402

RESULTS = None     # main() sets it from --results

# LAMMPS' min_linesearch.cpp constants
ALPHA_MAX, ALPHA_REDUCE, BACKTRACK_SLOPE, QUADRATIC_TOL = 1.0, 0.5, 0.4, 0.1
EMACH, EPS_QUAD = 1e-8, 1e-28
DMAX = 0.1
SLOPE_ACCEPT, SECANT_TRIES = 0.03, 6    # the one-evaluation line search's constants
SKIN = 0.3


def _polak_ribiere(f, g, h, gg, restart):
    """LAMMPS' min_cg update: β = max(0, F·(F − G)/G·G) (0 on a restart), the new direction
    F + β h, reset to F when it is not downhill. Returns (G, h, G·G) for the next iteration."""
    ff, fg = float(np.vdot(f, f)), float(np.vdot(f, g))
    beta = 0.0 if restart else max(0.0, (ff - fg) / gg)
    g = f.copy()
    h = g + beta * h
    if float(np.vdot(g, h)) <= 0.0:
        h = g.copy()
    return g, h, ff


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
                g, h, gg = _polak_ribiere(f, g, h, gg, restart=(it + 1) % nlimit == 0)
        self.x[:] = x
        return {"style": "kernel-cg", "wall_s": time.perf_counter() - t0, "iterations": it,
                "evaluations": self.evaluations - ev0, "stop": stop, "P": self.pressure(),
                "energy": e, "volume": self.L ** self.d, "max_F": fmax(),
                "mean_f": self.mean_force()}

    def _current_force(self):
        return self.force.copy()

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
            return x, self._evaluate(x), self._current_force()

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


class EnthalpyCG(KernelCG):
    """The same CG and line search on the enthalpy H = U + Π V with the box as a coordinate —
    one minimisation at fixed pressure instead of the secant's several at fixed volume.

    Coordinates as the engines' FIRE sees them (``jamjax.minimize.problem``): pos = s L_ref
    (N, d) and b = M ln(L / L_ref), M = √(c V_ref) with the engines' c (``Problem.box_mass``),
    flattened into one vector z; the generalised forces are F_i L / L_ref and
    (W − d Π V) / M (``law.box_force``). Converged when max|F_i| < tol ⟨f⟩ and |P/Π − 1| <
    ptol, jamjax's own criteria. The pair list is rebuilt when a droplet's relative motion
    (its fractional displacement and the box's scaling of the cut-off together) could bring an
    unlisted pair into contact."""

    def __init__(self, x, box, radii, pressure, box_c=0.35, linesearch="quadratic"):
        super().__init__(x, box, radii)
        self.linesearch = linesearch
        self.Lref = self.L
        self.Pt = float(pressure)
        self.M = math.sqrt(box_c * self.Lref ** self.d)
        self.gforce = np.zeros(self.n * self.d + 1)
        self.cut = 2.0 * self.radii.max() + SKIN

    def _build(self):              # (KernelCG.__init__ calls it: s_ref and L_build exist)
        super()._build()
        self.s_ref = self.x / self.L
        self.L_build = self.L

    def z0(self):
        return np.concatenate([(self.x / self.L * self.Lref).ravel(), [0.0]])

    def _evaluate(self, z):
        L = self.Lref * math.exp(z[-1] / self.M)
        s = z[:-1].reshape(self.n, self.d) / self.Lref
        self.L = L
        moved = math.sqrt(float(np.max(np.sum((s - self.s_ref) ** 2, axis=1)))) * L
        if 2.0 * moved + self.cut * abs(L / self.L_build - 1.0) > SKIN:
            self.x = s * L
            self._build()
        self.K.pair_forces(s, np.full(self.d, L), self.radii, 1.0, True, False, self.pairs,
                           np.zeros(0), self.force, self.stats, (0,) * self.d)
        self.evaluations += 1
        vol = L ** self.d
        w = float(np.sum(self.stats[:self.d]))
        self.gforce[:-1] = (self.force * (L / self.Lref)).ravel()
        self.gforce[-1] = (w - self.d * self.Pt * vol) / self.M
        return float(self.stats[self.d]) + self.Pt * vol

    def minimize_enthalpy(self, tol, ptol, maxiter, timeout_s):
        t0 = time.perf_counter()
        z = self.z0()
        e = self._evaluate(z)
        f = self.gforce.copy()
        g, h = f.copy(), f.copy()
        gg = float(np.vdot(f, f))
        stop, it = "max iterations", 0
        trace = []
        alpha, prev_slope = 0.0, 0.0

        def residuals():
            fmax = float(np.sqrt(np.max(np.sum(self.force ** 2, axis=1))))
            return fmax / max(self.mean_force(), 1e-300), abs(self.pressure() / self.Pt - 1.0)

        def done():
            rf, rp = residuals()
            return rf < tol and rp < ptol

        if done():
            stop = "converged"
        else:
            while it < maxiter:
                it += 1
                if self.linesearch == "secant":
                    slope = float(np.vdot(f, h))
                    guess = alpha * prev_slope / slope if alpha and slope > 0 else 0.0
                    z, e, f, alpha, fail = self._linemin_secant(z, e, f, h, guess)
                    prev_slope = slope
                else:
                    z, e, f, fail = self._linemin(z, e, f, h)
                if it % 1000 == 0:
                    trace.append([self.evaluations, *residuals()])
                if fail:
                    stop = fail
                    break
                if done():
                    stop = "converged"
                    break
                if timeout_s and time.perf_counter() - t0 > timeout_s:
                    stop = "timeout"
                    break
                g, h, gg = _polak_ribiere(f, g, h, gg, restart=(it + 1) % z.size == 0)
        rf, rp = residuals()
        self.x = np.mod(z[:-1].reshape(self.n, self.d) / self.Lref, 1.0) * self.L
        return {"wall_s": time.perf_counter() - t0, "iterations": it,
                "evaluations": self.evaluations, "stop": stop, "converged": stop == "converged",
                "force_residual": rf, "pressure_residual": rp, "P": self.pressure(),
                "phi": float(np.sum(4.0 / 3.0 * math.pi * self.radii ** 3)) / self.L ** self.d,
                "rebuilds": self.rebuilds, "trace": trace}

    def _current_force(self):
        return self.gforce.copy()

    def _linemin_secant(self, x0, e0, f0, h, alpha_guess):
        """An inexact line search that mostly needs one evaluation: try ``alpha_guess`` (the
        previous step's α scaled by the ratio of the slopes F·h, Nocedal & Wright's initial
        step for CG), accept it when the slope has fallen to ``SLOPE_ACCEPT`` of its start
        (the strong-Wolfe curvature test) and H has not risen beyond ``EMACH``; else secant
        steps on F·h (at most ``SECANT_TRIES``), then LAMMPS' backtracking from there.
        Returns (x, E, F, α, failure or None)."""
        fh0 = float(np.vdot(f0, h))
        if fh0 <= 0.0:
            return x0, e0, f0, 0.0, "search direction is not downhill"
        hmax = float(np.max(np.abs(h)))
        if hmax == 0.0:
            return x0, e0, f0, 0.0, "forces are zero"
        alpha_max = DMAX / hmax
        a_lo, fh_lo = 0.0, fh0
        alpha = min(alpha_guess, alpha_max) if alpha_guess > 0 else min(ALPHA_MAX, alpha_max)
        for _ in range(SECANT_TRIES):
            x = x0 + alpha * h
            e = self._evaluate(x)
            f = self.gforce.copy()
            fh = float(np.vdot(f, h))
            if abs(fh) <= SLOPE_ACCEPT * fh0 and e - e0 < EMACH:
                return x, e, f, alpha, None
            # secant on the slope between the last two points (bracketing when it changed sign)
            if fh_lo - fh == 0.0:
                break
            a_new = alpha - (alpha - a_lo) * fh / (fh - fh_lo)
            if fh > 0.0:                 # still downhill: extrapolate, but at most 4x, dmax
                a_lo, fh_lo = alpha, fh
                alpha = min(max(a_new, 1.5 * alpha), 4.0 * alpha, alpha_max)
            else:                        # overshot: the secant lies between a_lo and alpha
                alpha = a_new if a_lo < a_new < alpha else 0.5 * (a_lo + alpha)
        x, e, f, fail = self._linemin(x0, e0, f0, h)
        return x, e, f, 0.0, fail


def case(n, pressure_pa, seed, ptol, modes, time_cap):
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
    known = _known_fire(n, pressure_pa, seed) if "known-fire" in modes else None
    if known is not None:       # the default protocol is deterministic: its recorded stages
        out["fire"] = known
    else:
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
    if "enthalpy" in modes:
        sim = EnthalpyCG(np.asarray(r1.s[0]) * box1, box1, rad, p_hat, problem.box_mass)
        out["cg_enthalpy"] = sim.minimize_enthalpy(tol, ptol, 5_000_000, time_cap)
        out["cg_enthalpy"]["fire_last_stage_steps"] = out["fire"]["stages"][-1]
        print(f"N={n} seed={seed}: enthalpy CG {out['cg_enthalpy']['evaluations']} evaluations "
              f"({out['cg_enthalpy']['stop']}, {out['cg_enthalpy']['wall_s']:.1f} s) against "
              f"FIRE's last stage {out['fire']['stages'][-1]}", flush=True)
    if "enthalpy-secant" in modes:
        sim = EnthalpyCG(np.asarray(r1.s[0]) * box1, box1, rad, p_hat, problem.box_mass,
                         linesearch="secant")
        out["cg_enthalpy_secant"] = sim.minimize_enthalpy(tol, ptol, 5_000_000, time_cap)
        out["cg_enthalpy_secant"]["fire_last_stage_steps"] = out["fire"]["stages"][-1]
        c = out["cg_enthalpy_secant"]
        print(f"N={n} seed={seed}: enthalpy CG, secant line search: {c['evaluations']} "
              f"evaluations, {c['iterations']} iterations ({c['stop']}, {c['wall_s']:.1f} s) "
              f"against FIRE's last stage {out['fire']['stages'][-1]}", flush=True)
    if "secant" in modes:
        sim = KernelCG(np.asarray(r1.s[0]) * box1, box1, rad)
        minimize = sim.minimize
        sim.minimize = lambda style, ftol, maxiter, timeout: minimize(style, 0.0, maxiter,
                                                                        timeout, rel_ftol=tol)
        job = {"particle_volume": vol, "P_target": p_hat, "ptol": ptol, "ftol": 0.0,
               "first_phi": vol / float(np.prod(box1)), "max_evals": 60, "maxiter": 5_000_000}
        t0 = time.perf_counter()
        res = LD._secant(sim, job, time.perf_counter() + time_cap)
        out["cg_last"] = _summary(res, sim, time.perf_counter() - t0, rad, p_hat, n)
        out["cg_last"]["fire_last_stage_steps"] = out["fire"]["stages"][-1]
    if "all" in modes:
        sim = KernelCG(np.asarray(st.s0) * np.asarray(st.box0), np.asarray(st.box0), rad)
        job = {"particle_volume": vol, "P_target": p_hat, "ptol": LD.PTOL, "ftol": LD.FTOL,
               "first_phi": LD.SECANT_FIRST_PHI, "max_evals": 60, "maxiter": 5_000_000}
        t0 = time.perf_counter()
        res = LD._secant(sim, job, time.perf_counter() + time_cap)
        out["cg_all"] = _summary(res, sim, time.perf_counter() - t0, rad, p_hat, n)
    return out


def _known_fire(n, pressure_pa, seed):
    """The default protocol's stages for this case from schedule_scaling.json (the same scene
    and engine; steps are deterministic), else None. The first stage is re-run and checked."""
    path = kept_results("schedule_scaling.json")
    for r in json.loads(path.read_text())["runs"] if path.exists() else []:
        if ((r["n"], r["pressure_Pa"], r["seed"]) == (n, pressure_pa, seed)
                and r["variant"].startswith("default") and r["tol"] == 1e-8):
            return {"steps": r["steps"], "stages": r["stages"], "status": r["status"],
                    "wall_s": r["wall_s"], "from": "schedule_scaling.json"}
    path = kept_results("jam_scaling.json")     # jam_scaling.py's rows (tol 1e-8)
    for r in json.loads(path.read_text())["runs"] if path.exists() else []:
        if (r.get("n"), r.get("pressure_Pa"), r.get("seed")) == (n, pressure_pa, seed) \
                and r.get("stages"):
            return {"steps": r["steps"], "stages": [g["steps"] for g in r["stages"]],
                    "wall_s": r.get("wall_s"), "from": "jam_scaling.json"}
    return None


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


def _table() -> int:
    """Per case: FIRE's last-stage steps, each CG's evaluations and their ratio to FIRE; then
    per N and mode the median evaluations and the median of the per-seed ratios."""
    runs = json.loads(RESULTS.read_text())["runs"]
    modes = ("cg_last", "cg_enthalpy", "cg_enthalpy_secant")
    print(f"{'N':>6} {'p_hat':>8} {'seed':>4} {'FIRE last':>10} "
          + " ".join(f"{m:>26}" for m in modes))
    groups = {}
    for r in sorted(runs, key=lambda r: (r["pressure_Pa"], r["n"], r["seed"])):
        fire = r["fire"]["stages"][-1]
        cells = []
        for m in modes:
            c = r.get(m)
            if c is None:
                cells.append(f"{'—':>26}")
                continue
            ok = c["converged"]
            cells.append(f"{c['evaluations']:>12} {c['evaluations'] / fire:>5.2f}"
                         f"{'' if ok else ' (not conv.)':>9}")
            groups.setdefault((r["n"], r["pressure_Pa"], m), []).append(
                (c["evaluations"], c["evaluations"] / fire, fire))
        print(f"{r['n']:>6} {r['p_hat']:>8.2e} {r['seed']:>4} {fire:>10} " + " ".join(cells))
    print("\nmedians: N, mode, seeds, median evaluations, median FIRE last stage, "
          "median per-seed ratio")
    for (n, p, m), v in sorted(groups.items()):
        ev, ra, fi = (np.median([x[i] for x in v]) for i in range(3))
        print(f"{n:>6} {p:>6} {m:>20} {len(v):>2} {ev:>10.0f} {fi:>10.0f} {ra:>6.2f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2000, 8000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--pressure-pa", type=float, default=10.0)
    ap.add_argument("--ptol", type=float, default=1e-8)
    ap.add_argument("--all", action="store_true",
                    help="also LAMMPS' whole protocol from the random start (cg_all)")
    ap.add_argument("--modes", nargs="+", default=["secant"], choices=["secant", "enthalpy", "enthalpy-secant"],
                    help="last-stage minimisers: the secant on φ around fixed-volume CG "
                         "(cg_last), CG on the enthalpy with the box (cg_enthalpy; with the "
                         "one-evaluation line search: cg_enthalpy_secant)")
    ap.add_argument("--known-fire", action="store_true",
                    help="take FIRE's stages from schedule_scaling.json where it has the case "
                         "(re-running only the first stage, checked against them)")
    ap.add_argument("--core", type=int, default=None)
    ap.add_argument("--time-cap", type=float, default=3600.0)
    ap.add_argument("--table", action="store_true", help="print the JSON's cases and exit")
    results_option(ap, "cg_secant.json")
    a = ap.parse_args()
    global RESULTS
    RESULTS = results_file(a, "cg_secant.json", read=a.table)
    if a.table:
        return _table()
    if a.core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.core})
    for n in a.n:
        for seed in a.seeds:
            out = case(n, a.pressure_pa, seed, a.ptol, (set(a.modes) | ({"all"} if a.all else set())
                       | ({"known-fire"} if a.known_fire else set())),
                       a.time_cap)
            key = (n, a.pressure_pa, seed, a.ptol)
            # re-read just before writing: another process may have added its cases meanwhile
            runs = json.loads(RESULTS.read_text())["runs"] if RESULTS.exists() else []
            old = [r for r in runs if (r["n"], r["pressure_Pa"], r["seed"], r["ptol"]) == key]
            runs = [r for r in runs if (r["n"], r["pressure_Pa"], r["seed"], r["ptol"]) != key]
            runs.append({**(old[0] if old else {}), **out})     # keep the other modes' results
            RESULTS.write_text(json.dumps({"runs": runs}, indent=1) + "\n")
            if "cg_last" not in out:
                continue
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
