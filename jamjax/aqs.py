"""Athermal quasistatic simple shear (AQS) of a packing, and gradients through a sheared state.

Each step tilts the box by Δγ in xy (x displaced ∝ y: LAMMPS' ``xy`` tilt grows by Δγ Ly, as
``fix deform`` does), moves every droplet with it (affinely: fractional positions kept) and
minimises again at the new tilt (Maloney & Lemaître, PRE 74, 016118 (2006)), either

* ``fixed="volume"`` (default): at fixed box, the volume fraction of the start; or
* ``fixed="pressure"``: at the start's osmotic pressure Π, the box scaling isotropically
  (H = λ H_γ: the strain xy/Ly is kept, the volume follows), as a barostat that leaves the
  tilt to the deformation.

The shear stress is τ = −σ_xy (``observables.stress_tensor`` is positive in compression, so τ
grows with γ). The shear modulus G_xy is the initial slope, measured by probe steps of ±h
about the start re-minimised to ``PROBE_TOLERANCE`` (a central difference; ``probe_strain``:
h = 0.1 % of the typical overlap, within [1e-9, 1e-5]: near jamming contacts open at strains
of the order of the overlaps, and a larger probe leaves linear response — at p̂ = 1e-3,
N = 256, h = 1e-5 gave G 12 % off, 1e-6 within 1e-6 of the prediction), and predicted by
``mechanics.simple_shear_modulus`` from C. A first step of the path can hold a plastic event. A
plastic event is a step whose stress falls (against the direction of shear) by more than
``event_threshold`` × P. A tilt past
half the box side is flipped (b ← b − a, LAMMPS' box flip): the same lattice, the strain
counted on. Minimisation uses the packing's scene (engine, tolerance, law, α) with the start
in the scene's protocol replaced by one FIRE stage per step, warm-started.

``shear_gradients`` gives dτ/dα and dG_xy/dα of a (sheared) packing by implicit
differentiation at its minimum (``grad.implicit``), the box held at fixed strain: at fixed
volume, or scaling isotropically at fixed pressure.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
import warnings
from typing import NamedTuple, Sequence

import numpy as np

from . import observables as obs
from .contacts import packing_from_positions
from .neighbors.tilted import check_range
from .physics import box as boxes
from .physics import law
from .physics.units import Units
from .protocols import schedule as sch
from .protocols.driver import Schedule, minimise
from .protocols.jam import JamWarning, batch_radii
from .protocols.setup import Setup, dtype_of, engine_of, problem_of
from .results import Packing
from .scene import Scene, SceneError, State

__all__ = ["FIXED", "ShearEvent", "ShearResult", "shear", "strain_path", "probe_strain",
           "shear_gradients", "ShearGradients", "EVENT_THRESHOLD"]

FIXED = ("volume", "pressure")
EVENT_THRESHOLD = 1e-4      # a stress drop larger than this × P is a plastic event
PROBE_TOLERANCE = 1e-10     # the probe step's force tolerance (or the run's, if lower)


class ShearEvent(NamedTuple):
    """A plastic event: the step that ends at ``strain``, its stress drop Δτ > 0 and the energy
    it released (below the elastic extrapolation U_{k−1} + V τ_{k−1} Δγ; the enthalpy at fixed
    pressure), reduced units."""

    step: int
    strain: float
    stress_drop: float
    energy_drop: float


@dataclasses.dataclass(frozen=True, eq=False)
class ShearResult:
    """An AQS run, per point of the strain path (the start first), in reduced units
    (``units`` converts): τ = −σ_xy, P, U, Z (rattlers excluded), φ, FIRE steps, converged;
    the boxes (K+1, d, d) and fractional positions (K+1, N, d); the events; the packings kept."""

    strain: np.ndarray
    shear_stress: np.ndarray
    pressure: np.ndarray
    energy: np.ndarray
    Z: np.ndarray
    volume_fraction: np.ndarray
    steps: np.ndarray
    converged: np.ndarray
    boxes: np.ndarray
    fractional: np.ndarray
    events: tuple
    fixed: str
    units: Units
    packings: dict
    shear_modulus: float                  # G_xy, the initial slope (probe step; reduced)
    probe_strain: float
    shear_modulus_predicted: float | None
    wall_s: float
    event_threshold: float = EVENT_THRESHOLD
    backend: str = ""

    @property
    def first_step_modulus(self) -> float:
        """The slope of the path's first step, Δτ/Δγ (reduced)."""
        return float((self.shear_stress[1] - self.shear_stress[0])
                     / (self.strain[1] - self.strain[0]))

    def flow(self, flow_strain: float | None = None) -> tuple[float, float, int]:
        """(mean τ, its standard error, points) over the plastic flow, the points with
        γ ≥ ``flow_strain`` (default: half the largest strain) on the forward path: the yield
        stress. The error takes the points as independent and so underestimates the scatter
        between packings."""
        g = self.strain
        lim = 0.5 * float(np.max(g)) if flow_strain is None else float(flow_strain)
        forward = np.concatenate([[True], np.diff(g) > 0])
        sel = forward & (g >= lim)
        tau = self.shear_stress[sel]
        if tau.size < 2:
            return float("nan"), float("nan"), int(tau.size)
        return float(np.mean(tau)), float(np.std(tau, ddof=1) / math.sqrt(tau.size)), int(tau.size)

    def to_json(self, flow_strain: float | None = None) -> dict:
        """shear.json (SPEC §3 names, physical units)."""
        u = self.units
        pa, joule = u.pressure_Pa, u.energy_J
        tau_y, tau_err, n_flow = self.flow(flow_strain)
        g = self.shear_modulus
        return {
            "fixed": self.fixed,
            "strain": self.strain.tolist(),
            "shear_stress_Pa": (self.shear_stress * pa).tolist(),
            "pressure_Pa": (self.pressure * pa).tolist(),
            "energy_J": (self.energy * joule).tolist(),
            "Z": self.Z.tolist(),
            "phi": self.volume_fraction.tolist(),
            "steps": self.steps.tolist(),
            "converged": [bool(c) for c in self.converged],
            "events": [{"step": e.step, "strain": e.strain, "stress_drop_Pa": e.stress_drop * pa,
                        "energy_drop_J": e.energy_drop * joule} for e in self.events],
            "n_events": len(self.events),
            "event_threshold": self.event_threshold,
            "shear_modulus_Pa": g * pa,
            "shear_modulus_reduced": g,
            "probe_strain": self.probe_strain,
            "first_step_modulus_Pa": self.first_step_modulus * pa,
            "shear_modulus_predicted_Pa": (None if self.shear_modulus_predicted is None
                                           else self.shear_modulus_predicted * pa),
            "yield_stress_Pa": tau_y * pa,
            "yield_stress_err_Pa": tau_err * pa,
            "yield_stress_reduced": tau_y,
            "yield_strain": tau_y / g if g > 0 else None,
            "flow_points": n_flow,
            "pressure_start_Pa": float(self.pressure[0] * pa),
            "box_um": (self.boxes[-1] * u.length_um).tolist(),
            "wall_s": self.wall_s,
            "backend": self.backend,
        }


def strain_path(strain: float, steps: int, *, back: bool = False) -> np.ndarray:
    """γ_k = k γ_max / K, k = 1 … K (and back to 0 in K more steps with ``back``)."""
    if not (math.isfinite(strain) and strain != 0):
        raise ValueError(f"--strain = {strain!r}: the largest strain, a finite number other than 0")
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ValueError(f"--steps = {steps!r}: the number of strain steps, an integer >= 1")
    out = np.linspace(0.0, strain, int(steps) + 1)[1:]
    return np.concatenate([out, out[::-1][1:], [0.0]]) if back else out


def _check(p: Packing, strains, fixed: str, keep) -> tuple[np.ndarray, list]:
    if not isinstance(p, Packing):
        raise TypeError(f"shear: expected a jamjax.Packing, got {type(p).__name__}")
    if p.column is not None:
        raise ValueError("shear: a column has walls; shear a periodic packing")
    if fixed not in FIXED:
        raise ValueError(f"fixed = {fixed!r}: one of {', '.join(FIXED)}")
    if p.dim not in (2, 3):
        raise ValueError(f"shear: a {p.dim}D packing; simple shear needs 2D or 3D")
    g = np.atleast_1d(np.asarray(strains, np.float64))
    if g.ndim != 1 or g.size == 0 or not np.all(np.isfinite(g)):
        raise ValueError("strains: a non-empty 1D sequence of finite strains γ (0 is the packing "
                         "as given)")
    path = np.concatenate([[0.0], g])
    if np.any(np.diff(path) == 0):
        raise ValueError("strains: two equal strains in a row (every step must change γ)")
    kept = [float(k) for k in np.atleast_1d(np.asarray(keep if keep is not None else [],
                                                       np.float64))]
    for k in kept:
        if not math.isfinite(k):
            raise ValueError(f"keep = {k!r}: strains at which to keep the packing, finite")
    if fixed == "volume" and p.contacts.n == 0:
        raise ValueError("shear: the packing has no contacts (nothing to shear)")
    return path, kept


def _scene_of(p: Packing, fixed: str, p_hat: float, tolerance, backend) -> Scene:
    """The scene each step minimises: the packing's own, or one made from its law and α."""
    scene = p.scene
    if scene is None:
        law_keys = ({"material.alpha": p.alpha} if p.law == "princen"
                    else {"material.law": "soft_sphere", "material.exponent": p.exponent})
        scene = Scene.preset("bidisperse").updated({"particles.n": p.n, "run.dimension": p.dim,
                                                    **law_keys})
    if scene.particles.n != p.n or scene.run.dimension != p.dim:
        scene = scene.updated({"particles.n": p.n, "run.dimension": p.dim})
    if fixed == "volume":
        state = State(volume_fraction=min(obs.volume_fraction(p), 2.0))
    else:
        state = State(pressure_Pa=p_hat * p.units.pressure_Pa, box="isotropic")
    scene = dataclasses.replace(scene, state=state)
    run = {}
    if tolerance is not None:
        run["run.tolerance"] = float(tolerance)
    if backend is not None:
        run["run.backend"] = backend
    return scene.updated(run) if run else scene


def shear(p: Packing, strains: Sequence[float], *, fixed: str = "volume", keep=None,
          tolerance: float | None = None, backend: str | None = None,
          event_threshold: float = EVENT_THRESHOLD, predict: bool = True,
          progress: bool | None = None) -> ShearResult:
    """Shear packing ``p`` quasistatically along the strains ``strains`` (γ after each step,
    the packing itself at γ = 0; e.g. ``strain_path(0.2, 200)``, or out and back), at fixed
    ``volume`` or fixed ``pressure`` (module docstring). ``keep``: strains whose packings to
    return (the nearest point of the path). ``tolerance`` and ``backend`` override the scene's
    run.tolerance and run.backend. ``predict``: also predict the initial slope G_xy at fixed
    volume from ``mechanics`` (the start's elastic constants).

    Example::

        >>> p = jamjax.jam(jamjax.Scene.preset("bidisperse").updated({"particles.n": 256}))
        >>> r = jamjax.shear(p, jamjax.aqs.strain_path(0.2, 200))      # doctest: +SKIP
        >>> r.shear_modulus, r.flow()[0], len(r.events)                # doctest: +SKIP
    """
    path, kept = _check(p, strains, fixed, keep)
    if not (event_threshold >= 0):
        raise ValueError(f"event_threshold = {event_threshold!r}: must be >= 0 (× P)")
    t0 = time.perf_counter()
    p_hat = float(p.pressure_target if p.pressure_target is not None else obs.pressure(p))
    if fixed == "pressure" and not p_hat > 0:
        raise ValueError("shear(fixed='pressure'): the packing's pressure is not positive")
    scene = _scene_of(p, fixed, p_hat, tolerance, backend)
    H = np.array(p.box_matrix, np.float64)
    s = p.fractional
    reach = float(2.0 * np.max(p.radii))
    st = Setup(p.units, p.radii, s, H, p.seed)
    problem = problem_of(scene, st)
    try:
        engine = engine_of(scene, problem, threads=scene.run.threads)
    except SceneError as err:
        raise ValueError(str(err)) from None
    alpha, law_name = p.alpha, p.law
    dt = sch.dt_max(alpha, max(p_hat, 1e-12), law_name)
    stage = Schedule(((p_hat, scene.run.tolerance),), alpha, scene.run.max_steps, (dt,))
    radii, dtype = batch_radii([st]), dtype_of(scene)
    step = functools.partial(_minimise, engine, stage, radii, dtype)
    probe = probe_strain(p_hat, alpha, law_name)
    G0 = _probe(p, step, s, H, probe,
                stage._replace(stages=((p_hat, min(PROBE_TOLERANCE, scene.run.tolerance)),)))
    rows = [_observe(p)]
    steps, conv, box_out, s_out = [0], [bool(p.converged)], [H.copy()], [s.copy()]
    packings = {}
    mark = {k: int(np.argmin(np.abs(path - k))) for k in kept}
    if 0 in mark.values():
        packings.update({k: p for k, i in mark.items() if i == 0})
    bar = _bar(len(path) - 1, progress)
    for k in range(1, len(path)):
        sheared = boxes.with_shear(H, path[k] - path[k - 1])[None]
        s, H = (a[0] for a in boxes.flip_batch(s[None], sheared))   # tilts within half a side
        try:
            check_range(H, reach, "the sheared box")
        except ValueError as err:
            raise ValueError(f"shear at γ = {path[k]:.4g}: {err}") from None
        s, H, pk = step(p, s, H, scene, p_hat if fixed == "pressure" else None)
        rows.append(_observe(pk))
        steps.append(pk.steps)
        conv.append(pk.converged)
        box_out.append(H.copy())
        s_out.append(s.copy())
        packings.update({g: pk for g, i in mark.items() if i == k})
        if bar is not None:
            bar.update(1)
            tau_k, P_k = rows[-1][0], rows[-1][1]
            bar.set_postfix_str(f"γ = {path[k]:.4f}  " + (f"τ/P = {tau_k / P_k:.3g}" if P_k > 0
                                                           else "unjammed (P = 0)"),
                                refresh=False)
    if bar is not None:
        bar.close()
    tau, P, U, Z, phi, V = (np.array(c) for c in zip(*rows))
    events = _events(path, tau, P, U, V, p_hat if fixed == "pressure" else 0.0, event_threshold)
    failed = int(np.sum(~np.asarray(conv[1:], bool)))
    if failed:
        warnings.warn(f"shear: {failed} of {len(path) - 1} steps did not converge", JamWarning,
                      stacklevel=2)
    predicted = _predicted(p) if predict else None
    return ShearResult(path, tau, P, U, Z, phi, np.array(steps), np.array(conv, bool),
                       np.array(box_out), np.array(s_out), tuple(events), fixed, p.units,
                       packings, G0, probe, predicted, time.perf_counter() - t0,
                       float(event_threshold),
                       engine.name)


def _minimise(engine, stage, radii, dtype, p: Packing, s, H, scene, target, stages=None):
    """One minimisation at fixed tilt from (s, H): (s, H, its Packing)."""
    r = minimise(engine, [stage if stages is None else stages], s[None], H[None], radii, dtype,
                 label="shear", progress=False)
    s, H = r.s[0], r.box[0]
    pk = packing_from_positions(boxes.cartesian(s, H), p.radii, H, units=p.units,
                                **_law_keywords(p), pressure_target=target,
                                steps=int(r.steps[0]), converged=int(r.status[0]) == 1,
                                status="shear step", force_residual=float(r.res_f[0]),
                                pressure_residual=float(r.res_p[0]), seed=p.seed, scene=scene,
                                protocol="shear", backend=r.backend)
    return s, H, pk


def probe_strain(p_hat: float, alpha: float, law_name: str = "princen") -> float:
    """The probe steps' strain h: 0.1 % of the typical overlap (``physics.law.typical_overlap``
    at ⟨f⟩ ≈ 3.3 p̂), within [1e-9, 1e-5] (module docstring)."""
    delta = law.typical_overlap(3.3 * max(p_hat, 1e-300), alpha, law_name)
    return float(min(max(1e-3 * delta, 1e-9), 1e-5))


def _probe(p: Packing, step, s, H, h: float, tight) -> float:
    """The initial slope (τ(+h) − τ(−h)) / 2h about the start re-minimised to the probe
    tolerance, each side minimised the same way."""
    scene, target = None, p.pressure_target
    s0, H0, _ = step(p, s, H, scene, target, stages=tight)
    _, _, a = step(p, s0, boxes.with_shear(H0, h), scene, target, stages=tight)
    _, _, b = step(p, s0, boxes.with_shear(H0, -h), scene, target, stages=tight)
    return float((obs.stress_tensor(b)[0, 1] - obs.stress_tensor(a)[0, 1]) / (2.0 * h))


def _law_keywords(p: Packing) -> dict:
    if p.law == "princen":
        return {"alpha": p.alpha}
    return {"law": "soft_sphere", "exponent": p.exponent, "epsilon": p.epsilon}


def _observe(p: Packing):
    """(τ, P, U, Z, φ, V) of a packing."""
    sigma = obs.stress_tensor(p)
    z = obs.coordination(p)
    return (-float(sigma[0, 1]), float(np.trace(sigma) / p.dim), float(p.energy),
            z if math.isfinite(z) else 0.0, obs.volume_fraction(p), p.volume)


def _events(path, tau, P, U, V, pressure, threshold) -> list:
    """Plastic events: steps whose stress falls against the direction of shear."""
    out = []
    for k in range(1, len(path)):
        dg = path[k] - path[k - 1]
        drop = -(tau[k] - tau[k - 1]) * math.copysign(1.0, dg)
        if drop > threshold * max(P[k], P[k - 1]):
            released = (U[k - 1] + pressure * V[k - 1] + V[k - 1] * tau[k - 1] * dg
                        - U[k] - pressure * V[k])
            out.append(ShearEvent(k, float(path[k]), float(drop), float(released)))
    return out


def _predicted(p: Packing) -> float | None:
    """G_xy of the start from its elastic constants (``mechanics.simple_shear_modulus``)."""
    from . import mechanics

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            C = mechanics.elastic_constants(p)
    except (FloatingPointError, ValueError, MemoryError):
        return None
    return float(mechanics.simple_shear_modulus(C, obs.stress_tensor(p)))


def _bar(total: int, progress: bool | None):
    if progress is False:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, delay=3.0, file=sys.stderr, leave=False, desc="shear",
                dynamic_ncols=True)


# --------------------------------------------------------------------------- gradients


class ShearGradients(NamedTuple):
    """τ = −σ_xy and G_xy of a packing and their total derivatives in α through its minimum
    (reduced units), the box at fixed strain."""

    shear_stress: float
    shear_modulus: float
    dstress_dalpha: float
    dmodulus_dalpha: float
    residual: float       # the larger relative CG residual of the two adjoint solves


def shear_gradients(p: Packing, *, fixed: str = "volume") -> ShearGradients:
    """τ, G_xy (``mechanics.simple_shear_modulus``) and dτ/dα, dG_xy/dα by implicit
    differentiation at the packing's minimum (``grad.implicit_grad``), the box at fixed
    strain: ``fixed="volume"`` (the box held), or ``"pressure"`` (it scales isotropically at
    the packing's pressure target). Dense: packings up to a few hundred droplets."""
    if fixed not in FIXED:
        raise ValueError(f"fixed = {fixed!r}: one of {', '.join(FIXED)}")
    import jax
    import jax.numpy as jnp

    from . import mechanics
    from .grad.implicit import implicit_grad, stationary_point

    with jax.enable_x64(True):
        q = p
        if fixed == "volume" and p.pressure_target is not None:
            q = dataclasses.replace(p, pressure_target=None)
        if fixed == "pressure" and p.pressure_target is None:
            raise ValueError("shear_gradients(fixed='pressure'): the packing has no pressure "
                             "target (it was minimised at fixed volume)")
        st = stationary_point(q, shape=False if q.triclinic else None)
        keep = jnp.asarray(~obs.rattlers(p), jnp.float64)

        def stress(st_, y, a):
            s, box = st_.unpack(y)
            return mechanics._stress_jax(s, box, st_.radii, a, st_.pairs, st_.law)

        def tau(st_, y, a):
            return -stress(st_, y, a)[0, 1]

        def modulus(st_, y, a):
            s, box = st_.unpack(y)
            C = mechanics._elastic_jax(s, box, st_.radii, a, st_.pairs, keep, st_.law)
            return mechanics.simple_shear_modulus(C, stress(st_, y, a))

        t, dt, info_t = implicit_grad(st, tau)
        g, dg, info_g = implicit_grad(st, modulus)
    return ShearGradients(float(t), float(g), float(dt), float(dg),
                          max(info_t["residual"], info_g["residual"]))
