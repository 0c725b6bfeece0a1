"""From a scene to jammed packings: ``jam`` (from the random start), ``relax`` (from a given
configuration), and the protocols both run (``schedule``).

Neither imports JAX on the numba engine; what computes with JAX (the JAX engine's methods, the
draws of ``setup`` that JAX makes) enters ``jax.enable_x64(True)`` itself."""

from __future__ import annotations

import dataclasses
import sys
import time
import warnings

import numpy as np

from ..contacts import packing_from_positions
from ..scene import Scene, SceneError, load_scene
from ..minimize.problem import Problem, Status
from ..physics import box as boxes
from ..physics import law
from ..results import Packing
from . import schedule as sch
from .driver import BatchResult, Schedule, minimise
from .setup import Setup, bottom_pressure, dtype_of, engine_of, problem_of, setup

__all__ = ["jam", "relax", "run_protocol", "to_packing", "batch_radii", "JamWarning",
           "PRINCEN_RANGE"]

PRINCEN_RANGE = 0.1           # mean δ/R̃ above which A = π R̃ δ is no longer a small deformation


class JamWarning(UserWarning):
    """A packing that did not converge, or a force law used outside its range."""


def batch_radii(setups) -> np.ndarray:
    """The radii argument of a batch: a scalar when every droplet of every replica is equal,
    (N,) when the replicas share radii, else (B, N)."""
    radii = np.stack([s.radii for s in setups])
    if np.all(radii == radii[0, 0]):
        return radii[0, 0]
    return radii[0] if np.all(radii == radii[0]) else radii


def run_protocol(scene: Scene, problem: Problem, setups, schedules, s0, box0, radii, *,
                 label: str, progress: bool | None, backend: str | None = None,
                 **options) -> BatchResult:
    """Minimise a batch with the scene's protocol (``fire``: the schedules as given;
    ``damped_md``: strain cycles, then the schedules integrated with damped dynamics) on the
    engine of ``backend`` (default: the scene's run.backend), with the scene's run.threads."""
    dtype = dtype_of(scene)
    options.setdefault("threads", scene.run.threads)
    if scene.run.protocol != "damped_md":
        engine = engine_of(scene, problem, backend, **options)
        return minimise(engine, schedules, s0, box0, radii, dtype, label=label, progress=progress)
    r_min = float(min(np.min(st.radii) for st in setups))
    problem = dataclasses.replace(problem, integrator="damped_md",
                                  drag=sch.md_drag(scene, setups[0].units.length_um))
    name = scene.material.law
    schedules = [sc._replace(dt_max=tuple(sch.md_dt(sc.alpha, p if scene.fixed_pressure else 1e-2,
                                                    r_min, name) for p, _ in sc.stages))
                 for sc in schedules]
    s, box = np.asarray(s0, np.float64), np.asarray(box0, np.float64)
    used = np.zeros(len(schedules), np.int64)
    legs = []
    if scene.fixed_pressure:
        engine = engine_of(scene, dataclasses.replace(problem, box_dof="none"), backend, **options)
        volume = np.array([np.sum(law.sphere_volume(st.radii, problem.dim)) for st in setups])
        phi_now = volume / np.prod(box, axis=1)
        leg = [Schedule(((0.0, sch.STAGE_TOLERANCE),), sc.alpha, sch.MD_LEG_STEPS,
                        (sch.md_dt(sc.alpha, 1e-2, r_min, name),)) for sc in schedules]
        for phi_to in sch.MD_CYCLE:
            before = int(used[0])
            for phi in np.linspace(phi_now, phi_to, sch.MD_LEG_INCREMENTS + 1)[1:]:
                box = np.repeat(((volume / phi) ** (1.0 / problem.dim))[:, None], problem.dim, 1)
                r = minimise(engine, leg, s, box, radii, dtype, label=f"{label} cycle",
                             progress=False)
                s, used = r.s, used + r.steps
            phi_now = np.full(len(schedules), phi_to)
            legs.append({"volume_fraction": float(phi_to), "steps": int(used[0]) - before,
                         "status": "strain leg"})
    schedules = [sc._replace(max_steps=max(int(sc.max_steps - u), 1))
                 for sc, u in zip(schedules, used)]
    engine = engine_of(scene, problem, backend, **options)
    result = minimise(engine, schedules, s, box, radii, dtype, label=label, progress=progress)
    return result._replace(steps=result.steps + used,
                           history=[legs + list(h) for h in result.history])


def jam(scene: Scene | str, key=None, *, backend: str | None = None,
        progress: bool | None = None, force_tolerance: float = 0.0,
        pressure_tolerance: float | None = None) -> Packing:
    """Minimise one packing of ``scene`` from its random start; ``key`` is a JAX PRNG key or an
    int seed (default: ``scene.run.seed``), ``backend`` overrides ``run.backend``. Returns a
    :class:`Packing` in reduced units (``packing.units`` converts). ``force_tolerance`` and
    ``pressure_tolerance`` apply to the last stage as in :func:`relax` (another code's absolute
    criterion: LAMMPS' ``minimize`` ftol is max_i |F_i| in its force unit).

    Example::

        >>> import jamjax
        >>> p = jamjax.jam("bidisperse")                          # doctest: +SKIP
        >>> p.converged, jamjax.observables.coordination(p)       # doctest: +SKIP
    """
    scene = load_scene(scene)
    t0 = time.perf_counter()
    st = setup(scene, key)
    problem = problem_of(scene, st)
    p_hat = st.units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
    if scene.column:
        p_hat = 0.5 * bottom_pressure(st)
    schedule = sch.schedule_of(scene, p_hat)._replace(force_tol=force_tolerance,
                                                      pressure_tol=pressure_tolerance)
    result = run_protocol(scene, problem, [st], [schedule], st.s0[None],
                          st.box0[None], batch_radii([st]),
                          label=scene.name, progress=progress, backend=backend)
    return to_packing(scene, st, result, 0, time.perf_counter() - t0, p_hat)


def relax(scene: Scene | str, positions_um, box_um, radii_um, *, backend: str | None = None,
          progress: bool | None = None, force_tolerance: float = 0.0,
          pressure_tolerance: float | None = None) -> Packing:
    """Minimise from a given configuration (one FIRE stage at the scene's target, no
    continuation): positions (N, d), box side lengths (d,) or scalar, or an upper-triangular
    box matrix (d, d) (a triclinic or sheared box: it then relaxes as state.box says, its
    shape kept unless 'triclinic'), radii (N,), all in µm. The scene's particle count and
    dimension must match; its size distribution is not used.

    ``force_tolerance`` (reduced, σ⟨R⟩) also accepts max_i |F_i| below it as force balance, and
    ``pressure_tolerance`` replaces run.tolerance for |P/Π − 1| — as other codes' absolute
    force criteria do (benchmarks/lammps_peer.py)."""
    scene = load_scene(scene)
    if scene.column:
        raise SceneError("state.body_force_g: relax() works on periodic boxes; a column is made "
                         "with jamjax.jam")
    t0 = time.perf_counter()
    positions = np.asarray(positions_um, np.float64)
    n, dim = scene.particles.n, scene.run.dimension
    if positions.shape != (n, dim):
        raise SceneError(f"positions: shape {positions.shape} does not match particles.n = {n} "
                         f"and run.dimension = {dim}")
    radii_um = np.broadcast_to(np.asarray(radii_um, np.float64), (n,))
    try:
        box_um = boxes.check_box(box_um, dim, "box_um")
    except ValueError as err:
        raise SceneError(str(err)) from None
    if not (np.all(np.isfinite(positions)) and np.all(radii_um > 0)):
        raise SceneError("positions/radii/box: must be finite, with positive radii and box")
    if (scene.fixed_pressure and scene.state.box == "isotropic" and box_um.ndim == 1
            and np.ptp(box_um) > 0):
        raise SceneError("box: an isotropic box must be cubic; use state.box = 'orthorhombic'")
    mean_um = float(np.mean(radii_um))
    units = scene.material.units(mean_um)
    radii = radii_um / mean_um
    box = box_um / mean_um
    if scene.fixed_pressure and scene.state.box == "triclinic" and box.ndim == 1:
        box = np.diag(box)
    s0 = np.mod(boxes.fractional(positions, box_um), 1.0)
    st = Setup(units, radii, s0, box, None)
    problem = problem_of(scene, st)
    p_hat = units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
    schedule = sch.schedule_of(scene, p_hat, continuation=False)._replace(
        force_tol=force_tolerance, pressure_tol=pressure_tolerance)
    engine = engine_of(scene, problem, backend, threads=scene.run.threads)
    result = minimise(engine, [schedule], st.s0[None], st.box0[None],
                      batch_radii([st]), dtype_of(scene), label=scene.name,
                      progress=progress)
    return to_packing(scene, st, result, 0, time.perf_counter() - t0, p_hat)


def _warn(message: str) -> None:
    """A JamWarning attributed to the caller's line: the first frame outside jamjax."""
    frame, level = sys._getframe(1), 2   # stacklevel 2: the caller of _warn
    while frame is not None and frame.f_globals.get("__name__", "").startswith("jamjax"):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, JamWarning, stacklevel=level)


def _status_text(status: int, steps: int, res_f: float, res_p: float) -> str:
    if status == Status.CONVERGED:
        return "converged"
    if status == Status.DIVERGED:
        return f"diverged: non-finite forces or pressure after {steps} steps"
    if status == Status.STALLED:
        return (f"not converged: stalled at force residual {res_f:.2e}, pressure residual "
                f"{res_p:.2e} after {steps} steps, at the resolution of the precision "
                "(overlaps are only known to eps·L; lower run.tolerance cannot be reached)")
    if status == Status.STEP_CAP:
        return (f"not converged: step cap reached after {steps} steps "
                f"(force residual {res_f:.2e}, pressure residual {res_p:.2e})")
    return "not converged"


def to_packing(scene: Scene, st: Setup, r: BatchResult, b: int, wall: float,
               p_hat: float | None) -> Packing:
    """Replica ``b`` of a batch result as a Packing (with a JamWarning if it did not converge,
    or if its overlaps are beyond the small-deformation law's range)."""
    status = int(r.status[b])
    text = _status_text(status, int(r.steps[b]), float(r.res_f[b]), float(r.res_p[b]))
    packing = packing_from_positions(
        boxes.cartesian(r.s[b], r.box[b]), st.radii, r.box[b], units=st.units,
        **scene.material.law_keywords(),
        pressure_target=p_hat if scene.fixed_pressure else None,
        volume_fraction_target=scene.state.volume_fraction, column=st.column,
        steps=int(r.steps[b]), converged=status == Status.CONVERGED, status=text, wall_s=wall,
        force_residual=float(r.res_f[b]), pressure_residual=float(r.res_p[b]), seed=st.seed,
        scene=scene, protocol=scene.run.protocol, history=tuple(r.history[b]),
        backend=r.backend)
    if status != Status.CONVERGED:
        _warn(f"{scene.name}: {text}")
    c = packing.contacts
    if (packing.law == "princen" and c.n
            and float(np.mean(c.overlap / c.reduced_radius)) > PRINCEN_RANGE):
        _warn(f"{scene.name}: mean overlap δ/R̃ = {np.mean(c.overlap / c.reduced_radius):.2f} > "
              f"{PRINCEN_RANGE}: the small-deformation contact law A = π R̃ δ is used outside its "
              "range")
    return packing
