"""From a scene to jammed packings: radii, random start, FIRE stages, Packing.

Protocol ``fire`` (the default): droplets are placed uniformly at random at volume fraction
``run.initial_volume_fraction`` (overlaps and all) and the enthalpy is minimised with FIRE 2.0.
At fixed pressure below p̂ = 1e-2 this is a pressure continuation: jam at p̂ = 1e-2, then lower the
target by at most a factor 10 per stage, each stage warm-started from the last and converged to
a loose tolerance, the last one to ``run.tolerance``. (Preparation shifts φ_J by up to ~0.01 —
Chaudhuri, Berthier & Sastry, PRL 104, 165701 (2010) — so results say which protocol made them.)

Protocol ``damped_md`` (the paper's own): Newtonian dynamics of the droplets (mass ρ 4/3 π R³)
with Stokes drag 6πηR from the continuous phase. From the same random start, strain-controlled
compress/expand cycles at fixed volume below jamming (φ legs MD_CYCLE, each in MD_LEG_INCREMENTS
affine increments of MD_LEG_STEPS steps), then the box is released as a damped piston at the
target Π (the same pressure continuation as FIRE when p̂ < 1e-2) until SPEC's static criteria
hold. Only this protocol builds the drag and mass terms.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._driver import BatchResult, Schedule, minimise_batch, resolution_floor
from ._energy import ColumnTerms
from ._minimize import Problem, Status
from ._neighbors import PairSearch
from ._packing import Packing, packing_from_positions
from ._scene import Particles, Scene, SceneError, load_scene
from ._units import Units

__all__ = ["jam", "relax", "sample_radii_um", "schedule_of", "JamWarning", "PRINCEN_RANGE"]

CONTINUATION_START = 1e-2     # p̂ of the first stage of a pressure continuation
STAGE_FACTOR = 10.0           # largest pressure ratio between stages
STAGE_TOLERANCE = 1e-3        # tolerance of the intermediate stages
PRINCEN_RANGE = 0.1           # mean δ/R̃ above which A = π R̃ δ is no longer a small deformation
DENSE_MAX_N = 64              # "auto" uses all pairs up to this N
MD_CYCLE = (0.55, 0.50, 0.60, 0.55, 0.62)  # damped_md: φ of the fixed-volume strain legs
MD_LEG_INCREMENTS = 5         # affine box increments per leg
MD_LEG_STEPS = 400            # damped steps after each increment
G_STANDARD = 9.80665          # m/s², the unit of state.body_force_g
COLUMN_PHI = 0.64             # φ used to size a column (default width; expected height)


class JamWarning(UserWarning):
    """A packing that did not converge, or a force law used outside its range."""


# --------------------------------------------------------------------------- radii


def sample_radii_um(particles: Particles, key) -> np.ndarray:
    """Droplet radii in µm, (n,), drawn with ``key`` where the distribution is random."""
    n = particles.n
    d = particles.distribution
    if d == "monodisperse":
        return np.full(n, particles.radii_um[0])
    if d == "bidisperse":
        exact = np.asarray(particles.fractions) * n
        counts = np.floor(exact).astype(int)
        counts[np.argsort(counts - exact)[: n - counts.sum()]] += 1  # largest remainders
        return np.repeat(np.asarray(particles.radii_um), counts)
    if d == "gaussian":
        if particles.sd_um == 0:
            return np.full(n, particles.mean_um)
        lo = (particles.min_um - particles.mean_um) / particles.sd_um
        hi = (particles.max_um - particles.mean_um) / particles.sd_um
        z = jax.random.truncated_normal(key, lo, hi, (n,), dtype=jnp.float64)
        return particles.mean_um + particles.sd_um * np.asarray(z, np.float64)
    radii = _read_radii_file(particles.file)
    if radii.size == n:
        return radii
    return radii[np.asarray(jax.random.randint(key, (n,), 0, radii.size))]


def _read_radii_file(path: str) -> np.ndarray:
    p = Path(path)
    try:
        radii = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, comments="#", ndmin=1)
    except (OSError, ValueError) as err:
        raise SceneError(f"particles.file = {path!r}: cannot read radii ({err})") from None
    radii = np.asarray(radii, np.float64).ravel()
    if radii.size == 0 or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise SceneError(f"particles.file = {path!r}: radii must be positive finite numbers (µm)")
    return radii


def _sphere_volumes(radii, dim):
    return np.pi * radii**2 if dim == 2 else 4.0 / 3.0 * np.pi * radii**3


# --------------------------------------------------------------------------- set-up


class _Setup(NamedTuple):
    units: Units
    radii: np.ndarray          # (N,) reduced
    equal: bool                # all radii equal: use a scalar radius
    s0: np.ndarray             # (N, d) fractional start
    box0: np.ndarray           # (d,)
    seed: int | None
    column: ColumnTerms | None = None


# The radii's key and the random start in [0, 1)^d, from a key or from an integer seed, each one
# compiled call: the same numbers as eager PRNGKey, split and uniform, which cost a trace, a
# lowering and a cache load each in every process (tests/test_minimize.py checks they agree).
def _split_and_draw(key, n: int, dim: int):
    k_radii, k_pos = jax.random.split(key)
    return k_radii, jax.random.uniform(k_pos, (n, dim), dtype=jnp.float64)


def _seed_split_and_draw(seed, n: int, dim: int):
    return _split_and_draw(jax.random.PRNGKey(seed), n, dim)


_draws = jax.jit(_split_and_draw, static_argnums=(1, 2))
_draws_from_seed = jax.jit(_seed_split_and_draw, static_argnums=(1, 2))


def _random_start(key, scene: Scene):
    """(radii's key, random start (N, d) in [0, 1), seed or None) for ``key``: None (the
    scene's seed), an integer seed or a JAX key."""
    n, dim = scene.particles.n, scene.run.dimension
    seed = scene.run.seed if key is None else int(key) if isinstance(key, (int, np.integer)) else None
    if seed is None:
        return (*_draws(key, n, dim), None)
    if 0 <= seed < 2**63:
        return (*_draws_from_seed(np.int64(seed), n, dim), seed)
    return (*_draws(jax.random.PRNGKey(seed), n, dim), seed)


def _setup(scene: Scene, key) -> _Setup:
    k_radii, s_random, seed = _random_start(key, scene)
    radii_um = sample_radii_um(scene.particles, k_radii)
    mean_um = float(np.mean(radii_um))
    units = Units(mean_um, scene.material.interfacial_tension_N_per_m)
    radii = radii_um / mean_um
    dim = scene.run.dimension
    if scene.column:
        return _column_setup(scene, units, radii, s_random, seed)
    phi0 = scene.state.volume_fraction if not scene.fixed_pressure else scene.run.initial_volume_fraction
    side = (np.sum(_sphere_volumes(radii, dim)) / phi0) ** (1.0 / dim)
    # Periodic images must not touch each other even when the packing is dense (φ ≈ 1).
    side_min = (np.sum(_sphere_volumes(radii, dim)) / 1.0) ** (1.0 / dim)
    if side_min < 4.0 * radii.max():
        raise SceneError(f"particles.n = {scene.particles.n}: too few droplets for a periodic box "
                         f"(a droplet would touch its own image); use more droplets")
    s0 = np.asarray(s_random)
    setup = _Setup(units, radii, bool(np.all(radii == radii[0])), s0, np.full(dim, side), seed)
    _check_resolution(scene, setup)
    return setup


def bond_number(scene: Scene, units: Units) -> float:
    """Buoyant weight per unit reduced volume, Δρ g ⟨R⟩² / σ (σ⟨R⟩ per ⟨R⟩³)."""
    g = scene.state.body_force_g * G_STANDARD
    return scene.material.density_difference_kg_per_m3 * g * units.length_m**2 / units.sigma_N_per_m


def _column_setup(scene: Scene, units: Units, radii, s_random, seed) -> _Setup:
    """A column: square cross-section of side W (periodic), walls at z = 0 and z = H, where
    H holds the droplets at run.initial_volume_fraction; the periodic box along z is H plus a
    gap wider than any pair cutoff, so no pair interacts through it. The random start fills
    [R_max, H − R_max]."""
    dim = scene.run.dimension
    volume = float(np.sum(_sphere_volumes(radii, dim)))
    r_max = float(radii.max())
    if scene.state.column_width_um is not None:
        width = scene.state.column_width_um / units.length_um
    else:
        width = (volume / COLUMN_PHI) ** (1.0 / dim)
    if width < 4.0 * r_max:
        raise SceneError(f"state.column_width_um = {width * units.length_um:.3g}: narrower than 4 of "
                         f"the largest droplet's radii ({4 * r_max * units.length_um:.3g} µm), so a "
                         "droplet would touch its own periodic image; widen the column")
    phi0 = scene.run.initial_volume_fraction
    height = max(volume / (phi0 * width ** (dim - 1)), 6.0 * r_max)
    gap = 3.0 * (2.0 * r_max) + 4.0
    box = np.array([width] * (dim - 1) + [height + gap])
    s0 = np.array(s_random)
    s0[:, -1] = (r_max + s0[:, -1] * (height - 2.0 * r_max)) / box[-1]
    column = ColumnTerms(float(height), float(bond_number(scene, units)))
    return _Setup(units, radii, bool(np.all(radii == radii[0])), s0, box, seed, column)


def bottom_pressure(setup: _Setup) -> float:
    """Reduced pressure on a column's bottom wall: the droplets' buoyant weight over the area."""
    volume = float(np.sum(_sphere_volumes(setup.radii, len(setup.box0))))
    return setup.column.bond * volume / float(np.prod(setup.box0[:-1]))


def _check_resolution(scene: Scene, setup: _Setup) -> None:
    """Refuse a tolerance far below what the precision resolves at the target pressure
    (``_driver.resolution_floor``, with ⟨f⟩ ≈ 3.3 p̂ and the box of a jammed packing); a
    tolerance just below it is attempted, and stops as 'stalled' if it cannot be reached."""
    if not scene.fixed_pressure:
        return
    p_hat = setup.units.reduced_pressure(scene.state.pressure_Pa)
    dim = scene.run.dimension
    side = (np.sum(_sphere_volumes(setup.radii, dim)) / 0.64) ** (1.0 / dim)
    floor = float(resolution_floor(_dtype(scene), side, 3.3 * p_hat, scene.material.alpha))
    if scene.run.tolerance < floor / 3:
        raise SceneError(
            f"run.tolerance = {scene.run.tolerance:g}: below what {scene.run.precision} resolves "
            f"at p̂ = {p_hat:.2g} for {scene.particles.n} droplets (about {floor:.1g}: overlaps of "
            f"~{(3.3 * p_hat) ** (1 / scene.material.alpha) / np.pi:.1g}⟨R⟩ in a box of "
            f"{side:.0f}⟨R⟩); use run.tolerance >= {floor:.1g}")


def _problem(scene: Scene, *setups: _Setup) -> Problem:
    """The static structure shared by the replicas ``setups`` of one scene."""
    n, dim = scene.particles.n, scene.run.dimension
    method = scene.run.pairs
    contact_max = 2.0 * max(float(s.radii.max()) for s in setups)
    if method == "auto":
        # All pairs only for tiny systems. Otherwise the two-level list pays off even when the
        # box is too small for jax-md's cell grid (jax-md then builds from all pairs, but only
        # at the rare outer rebuilds, and the force kernel still loops over the short list).
        method = "dense" if n <= DENSE_MAX_N else "cell_list"
    box_dof = "none" if not scene.fixed_pressure else scene.state.box
    column = None
    if scene.column:
        if len(setups) != 1:
            raise SceneError("state.body_force_g: a column is jammed one replica at a time "
                             "(jamjax.jam); ensembles and sweeps of columns are not supported")
        column = setups[0].column
    return Problem(n, dim, box_dof, PairSearch(method, n, dim, contact_max), column=column)


def _dt_max(alpha: float, pressure: float) -> float:
    """0.45/√k for the typical contact stiffness k = dF/dδ at this pressure, capped at 1.

    With ⟨f⟩ ≈ 3.3 p̂ (Z ≈ 6, φ ≈ 0.64) and f = (π δ)^α, k = α π (⟨f⟩)^((α−1)/α).
    """
    f = max(3.3 * pressure, 1e-12)
    k = alpha * math.pi * f ** ((alpha - 1.0) / alpha)
    return min(1.0, 0.45 / math.sqrt(k))


def schedule_of(scene: Scene, p_hat: float | None, *, continuation: bool = True) -> Schedule:
    """The stages of one replica: at fixed pressure below CONTINUATION_START a continuation
    from p̂ = CONTINUATION_START down by at most STAGE_FACTOR per stage, intermediate stages to
    STAGE_TOLERANCE; otherwise one stage at the scene's tolerance."""
    tol = scene.run.tolerance
    alpha = scene.material.alpha
    if scene.column:
        # one fixed-volume stage; the time step of the contact stiffness half-way down
        return Schedule(((0.0, tol),), alpha, scene.run.max_steps, (_dt_max(alpha, p_hat),))
    if not scene.fixed_pressure:
        stages = [(0.0, tol)]
    elif not continuation or p_hat >= CONTINUATION_START:
        stages = [(p_hat, tol)]
    else:
        k = math.ceil(math.log(CONTINUATION_START / p_hat) / math.log(STAGE_FACTOR) - 1e-9)
        ps = np.geomspace(CONTINUATION_START, p_hat, k + 1)
        stages = [(float(p), max(tol, STAGE_TOLERANCE)) for p in ps[:-1]] + [(p_hat, tol)]
    dt = tuple(_dt_max(alpha, p if scene.fixed_pressure else 1e-2) for p, _ in stages)
    return Schedule(tuple(stages), alpha, scene.run.max_steps, dt)


def md_drag(scene: Scene, setup: _Setup) -> float:
    """Reduced Stokes drag of a droplet of radius ⟨R⟩: γ̂ = 6πη⟨R⟩ t₀/m₀ with m₀ = ρ 4/3 π ⟨R⟩³
    and the time unit t₀ = √(m₀/σ) (mass m₀, force σ⟨R⟩, length ⟨R⟩). Water (1 mPa s) and
    1 µm oil droplets give γ̂ ≈ 2.9, near critical damping of a contact (2√π ≈ 3.5)."""
    r = setup.units.length_um * 1e-6
    m0 = scene.material.density_kg_per_m3 * 4.0 / 3.0 * math.pi * r**3
    return 6.0 * math.pi * scene.material.viscosity_Pa_s * r / math.sqrt(m0 * scene.material.interfacial_tension_N_per_m)


def md_dt(alpha: float, pressure: float, r_min: float) -> float:
    """Time step of damped_md: 0.15 √(m_min/k) (k the contact stiffness at this pressure, as
    in _dt_max; the lightest droplet has m = r_min³): a droplet with ~12 contacts has
    ω ≈ √(24 k/m), and symplectic Euler needs dt < 2/ω ≈ 0.4 √(m/k)."""
    f = max(3.3 * pressure, 1e-12)
    k = alpha * math.pi * f ** ((alpha - 1.0) / alpha)
    return 0.15 * math.sqrt(r_min**3 / k)


def run_protocol(scene: Scene, problem: Problem, setups, schedules, s0, box0, radii, *,
                 label: str, progress: bool | None) -> BatchResult:
    """Minimise a batch with the scene's protocol (``fire``: the schedules as given;
    ``damped_md``: strain cycles, then the schedules integrated with damped dynamics)."""
    dtype = _dtype(scene)
    if scene.run.protocol != "damped_md":
        return minimise_batch(problem, schedules, s0, box0, radii, dtype, label=label,
                              progress=progress)
    r_min = float(min(np.min(st.radii) for st in setups))
    problem = dataclasses.replace(problem, integrator="damped_md", drag=md_drag(scene, setups[0]))
    schedules = [sc._replace(dt_max=tuple(md_dt(sc.alpha, p if scene.fixed_pressure else 1e-2, r_min)
                                          for p, _ in sc.stages)) for sc in schedules]
    s, box = np.asarray(s0, np.float64), np.asarray(box0, np.float64)
    used = np.zeros(len(schedules), np.int64)
    legs = []
    if scene.fixed_pressure:
        fixed_v = dataclasses.replace(problem, box_dof="none")
        volume = np.array([np.sum(_sphere_volumes(st.radii, problem.dim)) for st in setups])
        phi_now = volume / np.prod(box, axis=1)
        leg_sched = [Schedule(((0.0, STAGE_TOLERANCE),), sc.alpha, MD_LEG_STEPS,
                              (md_dt(sc.alpha, 1e-2, r_min),)) for sc in schedules]
        for phi_to in MD_CYCLE:
            before = int(used[0])
            for phi in np.linspace(phi_now, phi_to, MD_LEG_INCREMENTS + 1)[1:]:
                box = np.repeat(((volume / phi) ** (1.0 / problem.dim))[:, None], problem.dim, axis=1)
                r = minimise_batch(fixed_v, leg_sched, s, box, radii, dtype, label=f"{label} cycle",
                                   progress=False)
                s, used = r.s, used + r.steps
            phi_now = np.full(len(schedules), phi_to)
            legs.append({"volume_fraction": float(phi_to), "steps": int(used[0]) - before,
                         "status": "strain leg"})
    schedules = [sc._replace(max_steps=max(int(sc.max_steps - u), 1)) for sc, u in zip(schedules, used)]
    result = minimise_batch(problem, schedules, s, box, radii, dtype, label=label, progress=progress)
    return result._replace(steps=result.steps + used,
                           history=[legs + list(h) for h in result.history])


def batch_radii(setups) -> np.ndarray:
    """The radii argument of a batch: a scalar when every droplet of every replica is equal,
    (N,) when the replicas share radii, else (B, N)."""
    radii = np.stack([s.radii for s in setups])
    if all(s.equal for s in setups) and np.all(radii == radii[0, 0]):
        return radii[0, 0]
    return radii[0] if np.all(radii == radii[0]) else radii


def _dtype(scene: Scene):
    return jnp.float64 if scene.run.precision == "float64" else jnp.float32


def jam(scene: Scene | str, key=None, *, progress: bool | None = None) -> Packing:
    """Minimise one packing of ``scene``; ``key`` is a jax PRNG key or an int seed
    (default: ``scene.run.seed``). Returns a :class:`Packing` in reduced units.

    Example::

        >>> import jamjax
        >>> p = jamjax.jam("bidisperse")            # doctest: +SKIP
        >>> p.converged, jamjax.observables.coordination(p)   # doctest: +SKIP
    """
    scene = load_scene(scene)
    t0 = time.perf_counter()
    setup = _setup(scene, key)
    problem = _problem(scene, setup)
    p_hat = setup.units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
    if scene.column:
        p_hat = 0.5 * bottom_pressure(setup)
    result = run_protocol(scene, problem, [setup], [schedule_of(scene, p_hat)], setup.s0[None],
                          setup.box0[None], setup.radii[0] if setup.equal else setup.radii,
                          label=scene.name, progress=progress)
    return _to_packing(scene, setup, result, 0, time.perf_counter() - t0, p_hat)


def relax(scene: Scene | str, positions_um, box_um, radii_um, *,
          progress: bool | None = None, force_tolerance: float = 0.0,
          pressure_tolerance: float | None = None) -> Packing:
    """Minimise from a given configuration (one FIRE stage at the scene's target, no
    continuation): positions (N, d), box side lengths (d,) or scalar, radii (N,), all in µm.
    The scene's particle count and dimension must match; its size distribution is not used.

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
    box_um = np.broadcast_to(np.asarray(box_um, np.float64), (dim,))
    if not (np.all(np.isfinite(positions)) and np.all(radii_um > 0) and np.all(box_um > 0)):
        raise SceneError("positions/radii/box: must be finite, with positive radii and box")
    if scene.fixed_pressure and scene.state.box == "isotropic" and np.ptp(box_um) > 0:
        raise SceneError("box: an isotropic box must be cubic; use state.box = 'orthorhombic'")
    mean_um = float(np.mean(radii_um))
    units = Units(mean_um, scene.material.interfacial_tension_N_per_m)
    radii = radii_um / mean_um
    setup = _Setup(units, radii, bool(np.all(radii == radii[0])),
                   np.mod(positions / box_um, 1.0), box_um / mean_um, None)
    problem = _problem(scene, setup)
    p_hat = units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
    schedule = schedule_of(scene, p_hat, continuation=False)._replace(
        force_tol=force_tolerance, pressure_tol=pressure_tolerance)
    result = minimise_batch(problem, [schedule], setup.s0[None], setup.box0[None],
                            radii[0] if setup.equal else radii, _dtype(scene), label=scene.name,
                            progress=progress)
    return _to_packing(scene, setup, result, 0, time.perf_counter() - t0, p_hat)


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


def _to_packing(scene: Scene, setup: _Setup, r: BatchResult, b: int, wall: float,
                p_hat: float | None) -> Packing:
    positions = r.s[b] * r.box[b]
    status = int(r.status[b])
    text = _status_text(status, int(r.steps[b]), float(r.res_f[b]), float(r.res_p[b]))
    packing = packing_from_positions(
        positions, setup.radii, r.box[b], alpha=scene.material.alpha, units=setup.units,
        pressure_target=p_hat if scene.fixed_pressure else None,
        volume_fraction_target=scene.state.volume_fraction,
        column=setup.column,
        steps=int(r.steps[b]), converged=status == Status.CONVERGED, status=text, wall_s=wall,
        force_residual=float(r.res_f[b]), pressure_residual=float(r.res_p[b]),
        seed=setup.seed, scene=scene, protocol=scene.run.protocol, history=tuple(r.history[b]))
    if status != Status.CONVERGED:
        warnings.warn(f"{scene.name}: {text}", JamWarning, stacklevel=3)
    c = packing.contacts
    if c.n and float(np.mean(c.overlap / c.reduced_radius)) > PRINCEN_RANGE:
        warnings.warn(f"{scene.name}: mean overlap δ/R̃ = {np.mean(c.overlap / c.reduced_radius):.2f} "
                      f"> {PRINCEN_RANGE}: the small-deformation contact law A = π R̃ δ is used "
                      "outside its range", JamWarning, stacklevel=3)
    return packing
