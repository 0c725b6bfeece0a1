"""From a scene and a seed to what a minimisation starts from: radii, units, the random start,
a column's walls, the static problem and its engine.

Droplets are placed uniformly at random (overlaps and all) at volume fraction
``run.initial_volume_fraction`` (fixed pressure, a column) or at the scene's
``state.volume_fraction``; the radii and the start are ``jax.random``'s draws from the seed, so
a seed gives the same packing on every machine and backend. They are drawn in NumPy (``prng``,
equal to ``jax.random`` to the bit) without importing JAX, except a gaussian size distribution
(``jax.random.truncated_normal``: its erf and erf⁻¹ are XLA's own, which NumPy does not
reproduce to the bit) and a process whose JAX draws otherwise (``prng.matches_jax``), where JAX
draws them.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..backends import make_engine, resolve_backend
from ..scene import Particles, Scene, SceneError
from ..minimize.problem import FireConfig, Problem
from ..neighbors.lists import ListSpec
from ..physics import law
from ..physics.units import Units
from ..physics.walls import ColumnTerms
from . import prng
from .driver import resolution_floor

__all__ = ["Setup", "setup", "draw", "Start", "random_start", "sample_radii_um", "problem_of",
           "engine_of",
           "dtype_of", "bottom_pressure"]

DENSE_MAX_N = 64              # run.pairs = "auto" uses all pairs up to this N
G_STANDARD = 9.80665          # m/s², the unit of state.body_force_g
COLUMN_PHI = 0.64             # φ used to size a column (default width)


def dtype_of(scene: Scene):
    return np.float64 if scene.run.precision == "float64" else np.float32


# --------------------------------------------------------------------------- radii


def sample_radii_um(particles: Particles, key) -> np.ndarray:
    """Droplet radii in µm, (n,), drawn with ``key`` (a JAX PRNG key, or its two uint32 words)
    where the distribution is random."""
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
        import jax

        with jax.enable_x64(True):
            z = jax.random.truncated_normal(key, lo, hi, (n,), dtype=np.float64)
        return particles.mean_um + particles.sd_um * np.asarray(z, np.float64)
    radii = _read_radii_file(particles.file)
    if radii.size == n:
        return radii
    words = prng.raw_key(key)
    if words is not None and prng.matches_jax():
        return radii[prng.randint(words, (n,), radii.size)]
    import jax

    with jax.enable_x64(True):
        pick = jax.random.randint(key, (n,), 0, radii.size)
    return radii[np.asarray(pick)]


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


# --------------------------------------------------------------------------- the start


class Setup(NamedTuple):
    """One replica's starting point (reduced units)."""

    units: Units
    radii: np.ndarray          # (N,)
    s0: np.ndarray             # (N, d) fractional start
    box0: np.ndarray           # (d,), or (d, d) a box matrix
    seed: int | None
    column: ColumnTerms | None = None


def draw(scene: Scene, key=None):
    """(the radii's key, the random start (N, d) in [0, 1), the seed or None) for ``key``: None
    (the scene's run.seed), an integer seed or a JAX PRNG key. ``jax.random``'s split and
    uniform draws, by ``prng`` in NumPy (the key then two uint32 words) unless this process's
    JAX draws otherwise (``prng.matches_jax``) or the key is another PRNG's."""
    n, dim = scene.particles.n, scene.run.dimension
    seed = (scene.run.seed if key is None
            else int(key) if isinstance(key, (int, np.integer)) else None)
    words = prng.key(seed) if seed is not None else prng.raw_key(key)
    if words is None or not prng.matches_jax():
        return _jax_draw(key, seed, n, dim)
    k_radii, k_pos = prng.split(words)
    return k_radii, prng.uniform(k_pos, (n, dim)), seed


def _jax_draw(key, seed, n: int, dim: int):
    """``draw`` by JAX: the radii's key and the random start, each one compiled call (the same
    numbers as eager PRNGKey, split and uniform, which cost a trace, a lowering and a cache
    load each)."""
    import jax

    draws, draws_from_seed = _jax_draws()
    with jax.enable_x64(True):
        if seed is None:
            k, s = draws(key, n, dim)
        elif 0 <= seed < 2**63:
            k, s = draws_from_seed(np.int64(seed), n, dim)
        else:
            k, s = draws(jax.random.PRNGKey(seed), n, dim)
        return k, np.asarray(s), seed


@functools.cache
def _jax_draws():
    import jax
    import jax.numpy as jnp

    def split_and_draw(key, n: int, dim: int):
        k_radii, k_pos = jax.random.split(key)
        return k_radii, jax.random.uniform(k_pos, (n, dim), dtype=jnp.float64)

    def seed_split_and_draw(seed, n: int, dim: int):
        return split_and_draw(jax.random.PRNGKey(seed), n, dim)

    return (jax.jit(split_and_draw, static_argnums=(1, 2)),
            jax.jit(seed_split_and_draw, static_argnums=(1, 2)))


def setup(scene: Scene, key=None) -> Setup:
    """Radii, units and random start of one replica of ``scene``."""
    k_radii, s_random, seed = draw(scene, key)
    radii_um = sample_radii_um(scene.particles, k_radii)
    mean_um = float(np.mean(radii_um))
    units = scene.material.units(mean_um)
    radii = radii_um / mean_um
    dim = scene.run.dimension
    if scene.column:
        return _column_setup(scene, units, radii, s_random, seed)
    volume = float(np.sum(law.sphere_volume(radii, dim)))
    phi0 = scene.state.volume_fraction if not scene.fixed_pressure else scene.run.initial_volume_fraction
    side = (volume / phi0) ** (1.0 / dim)
    # periodic images must not touch each other even when the packing is dense (φ ≈ 1)
    if volume ** (1.0 / dim) < 4.0 * radii.max():
        raise SceneError(f"particles.n = {scene.particles.n}: too few droplets for a periodic box "
                         f"(a droplet would touch its own image); use more droplets")
    out = Setup(units, radii, s_random, np.full(dim, side), seed)
    _check_resolution(scene, out)
    return out


class Start(NamedTuple):
    """A replica's starting configuration in physical units (µm)."""

    positions_um: np.ndarray   # (N, d), in [0, L)
    box_um: np.ndarray         # (d,)
    radii_um: np.ndarray       # (N,)
    seed: int | None


def random_start(scene: Scene | str, key=None) -> Start:
    """The configuration ``jamjax.jam(scene, key)`` starts from, in µm: the droplets' radii and
    uniformly random positions at run.initial_volume_fraction (fixed pressure, a column) or
    state.volume_fraction, from ``key`` (an int seed, a JAX PRNG key, or None: run.seed) — to
    start another code from the same configuration."""
    from ..scene import load_scene

    scene = load_scene(scene)
    st = setup(scene, key)
    ell = st.units.length_um
    return Start(st.s0 * st.box0 * ell, st.box0 * ell, st.radii * ell, st.seed)


def bond_number(scene: Scene, units: Units) -> float:
    """Buoyant weight per unit reduced volume, Δρ g ⟨R⟩² / σ (σ⟨R⟩ per ⟨R⟩³)."""
    g = scene.state.body_force_g * G_STANDARD
    return scene.material.density_difference_kg_per_m3 * g * units.length_m**2 / units.sigma_N_per_m


def _column_setup(scene: Scene, units: Units, radii, s_random, seed) -> Setup:
    """A column: square cross-section of side W (periodic), walls at z = 0 and z = H, where
    H holds the droplets at run.initial_volume_fraction; the periodic box along z is H plus a
    gap wider than any pair cutoff, so no pair interacts through it. The random start fills
    [R_max, H − R_max]."""
    dim = scene.run.dimension
    volume = float(np.sum(law.sphere_volume(radii, dim)))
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
    return Setup(units, radii, s0, box, seed, column)


def bottom_pressure(st: Setup) -> float:
    """Reduced pressure on a column's bottom wall: the droplets' buoyant weight over the area."""
    volume = float(np.sum(law.sphere_volume(st.radii, len(st.box0))))
    return st.column.bond * volume / float(np.prod(st.box0[:-1]))


def _check_resolution(scene: Scene, st: Setup) -> None:
    """Refuse a tolerance far below what the precision resolves at the target pressure
    (``driver.resolution_floor``, with ⟨f⟩ ≈ 3.3 p̂ and the box of a jammed packing); a
    tolerance just below it is attempted, and stops as 'stalled' if it cannot be reached."""
    if not scene.fixed_pressure:
        return
    p_hat = st.units.reduced_pressure(scene.state.pressure_Pa)
    dim = scene.run.dimension
    side = (np.sum(law.sphere_volume(st.radii, dim)) / 0.64) ** (1.0 / dim)
    alpha, name = scene.material.force_exponent, scene.material.law
    floor = float(resolution_floor(dtype_of(scene), side, 3.3 * p_hat, alpha, name))
    if scene.run.tolerance < floor / 3:
        raise SceneError(
            f"run.tolerance = {scene.run.tolerance:g}: below what {scene.run.precision} resolves "
            f"at p̂ = {p_hat:.2g} for {scene.particles.n} droplets (about {floor:.1g}: overlaps of "
            f"~{law.typical_overlap(3.3 * p_hat, alpha, name):.1g}⟨R⟩ in a box of "
            f"{side:.0f}⟨R⟩); use run.tolerance >= {floor:.1g}")


# --------------------------------------------------------------------------- the problem


def problem_of(scene: Scene, *setups: Setup) -> Problem:
    """The static structure shared by the replicas ``setups`` of one scene."""
    n, dim = scene.particles.n, scene.run.dimension
    method = scene.run.pairs
    contact_max = 2.0 * max(float(s.radii.max()) for s in setups)
    if method == "auto":
        method = "dense" if n <= DENSE_MAX_N else "cell_list"
    box_dof = "none" if not scene.fixed_pressure else scene.state.box
    tilted = box_dof == "triclinic" or any(np.ndim(s.box0) == 2 for s in setups)
    if tilted and box_dof == "orthorhombic":
        raise SceneError("state.box = 'orthorhombic': a box matrix (a sheared or triclinic box) "
                         "relaxes as 'isotropic' or 'triclinic'")
    column = None
    if scene.column:
        if len(setups) != 1:
            raise SceneError("state.body_force_g: a column is jammed one replica at a time "
                             "(jamjax.jam); ensembles and sweeps of columns are not supported")
        column = setups[0].column
    fire = FireConfig(a_start=scene.run.fire_alpha_start)
    return Problem(n, dim, box_dof, ListSpec(method, n, dim, contact_max), column=column,
                   law=scene.material.law, fire=fire, tilted=tilted)


def engine_of(scene: Scene, problem: Problem, backend: str | None = None, **options):
    """The engine that minimises ``problem``: ``backend`` (default: the scene's run.backend)
    resolved against the problem's terms, the precision and JAX's default device."""
    choice = scene.run.backend if backend is None else backend
    try:
        name = resolve_backend(choice, problem, dtype_of(scene))
    except ValueError as err:
        raise SceneError(f"run.backend = {choice!r}: {err}") from None
    return make_engine(name, problem, dtype_of(scene), **options)
