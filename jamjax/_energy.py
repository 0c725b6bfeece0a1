"""Droplet contact law and pair kernels in a periodic orthorhombic box.

All quantities are reduced (see ``_units``): lengths in ⟨R⟩, forces in σ⟨R⟩, energies in σ⟨R⟩².

Two droplets i, j with radii R_i, R_j at distance r overlap by δ = R_i + R_j − r. With the
reduced radius R̃ = 2 R_i R_j / (R_i + R_j) the small-deformation contact disk has area
A = π R̃ δ, and the generalised Princen law (SPEC §1; Princen α = 1, Morse–Witten/Lacasse α > 1)
is

    f = σ R̃ (A / R̃²)^α = σ R̃ (π δ / R̃)^α,      U = σ R̃² π^α (δ / R̃)^(α+1) / (α + 1),

so that at α = 1, f = π σ δ and U = π σ δ² / 2 (a harmonic spring of stiffness πσ).

Positions are fractional, s ∈ [0, 1)^d, and the box is given by its side lengths L (shape (d,)):
r_ij = (s_i − s_j − round(s_i − s_j)) · L. Pairs are index arrays ``(2, M)``; an index equal to
N marks an empty slot of a padded neighbour list.

Every function here is finite, with finite gradients in positions, box and α, at δ = 0, for
non-touching pairs, for empty slots and for two droplets at the same point (double-``where``
guards; a naive ``where(δ > 0, δ**a, 0)`` gives NaN gradients, cf. jax-md issue #258).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "pair_force",
    "pair_energy",
    "contact_area",
    "reduced_radius",
    "PairGeometry",
    "pair_geometry",
    "energy",
    "ForceResult",
    "forces_and_virial",
    "ColumnTerms",
    "column_forces",
    "wall_force",
    "wall_overlaps",
    "sphere_volume",
]


def reduced_radius(Ri, Rj):
    """R̃ = 2 R_i R_j / (R_i + R_j) (equal radii: R̃ = R)."""
    return 2.0 * Ri * Rj / (Ri + Rj)


def _power(y, alpha, unit_alpha=None):
    """y**α for y > 0. ``unit_alpha`` (a traced bool that is not batched, or None): when it is
    true — α = 1 for the whole batch, Princen's law — the transcendental is skipped at run time
    (``lax.cond``), and otherwise y**α is taken as exp(α ln y). A traced α costs XLA:CPU's
    ``pow`` ~10 ns per list slot: a third of a FIRE step at N = 2000 (benchmarks/step_profile.py)."""
    if unit_alpha is None:
        return y ** alpha
    return jax.lax.cond(unit_alpha, lambda y: y, lambda y: jnp.exp(alpha * jnp.log(y)), y)


def pair_force(delta, rt, alpha, unit_alpha=None):
    """Contact force magnitude f = R̃ (π δ / R̃)^α for δ > 0, else 0 (reduced units).
    ``unit_alpha``: see ``_power`` (the minimiser's fast path for α = 1)."""
    x = delta / rt
    touching = x > 0
    x_safe = jnp.where(touching, x, 1.0)
    return jnp.where(touching, rt * _power(jnp.pi * x_safe, alpha, unit_alpha), 0.0)


def pair_energy(delta, rt, alpha):
    """Contact energy U = R̃² π^α (δ/R̃)^(α+1) / (α+1) = f δ / (α+1) (reduced units)."""
    return pair_force(delta, rt, alpha) * jnp.maximum(delta, 0.0) / (alpha + 1.0)


def contact_area(delta, rt):
    """Small-deformation contact area A = π R̃ δ for δ > 0, else 0 (reduced units, ⟨R⟩²)."""
    return jnp.pi * rt * jnp.maximum(delta, 0.0)


class PairGeometry(NamedTuple):
    """Per-pair geometry; padded slots have ``valid = False`` and δ < 0."""

    dr: jax.Array      # (M, d) minimum-image r_i − r_j
    r: jax.Array       # (M,) distance (0 where the two centres coincide)
    delta: jax.Array   # (M,) overlap R_i + R_j − r
    rt: jax.Array      # (M,) or () reduced radius R̃
    valid: jax.Array   # (M,) bool


def pair_geometry(s, box, radii, pairs) -> PairGeometry:
    """Geometry of the listed pairs.

    Args:
      s: (N, d) fractional positions.
      box: (d,) box side lengths.
      radii: () for equal droplets (no per-pair R̃ is formed) or (N,) radii.
      pairs: (2, M) int indices; the value N marks an empty slot.
    """
    n = s.shape[0]
    i, j = pairs[0], pairs[1]
    valid = (i < n) & (j < n) & (i != j)
    # The barrier keeps XLA:CPU from fusing the two gathers into the arithmetic that follows,
    # which it then runs ~2.5x slower (measured when the kernel was written; no script kept).
    si, sj = jax.lax.optimization_barrier((s[i], s[j]))
    ds = si - sj
    ds = ds - jnp.round(ds)
    dr = ds * box
    r2 = jnp.sum(dr * dr, axis=-1)
    nonzero = r2 > 0
    r = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, r2, 1.0)), 0.0)
    if jnp.ndim(radii) == 0:
        contact = 2.0 * radii
        rt = radii
    else:
        Ri, Rj = jax.lax.optimization_barrier((radii[i], radii[j]))
        contact = Ri + Rj
        rt = reduced_radius(Ri, Rj)
    delta = jnp.where(valid, contact - r, -1.0)
    return PairGeometry(dr, r, delta, rt, valid)


def energy(s, box, radii, alpha, pairs):
    """Total contact energy U (reduced) of the listed pairs; differentiable in all arguments."""
    g = pair_geometry(s, box, radii, pairs)
    return jnp.sum(pair_energy(g.delta, g.rt, alpha))


class ForceResult(NamedTuple):
    """Forces and stress of a configuration (reduced units)."""

    force: jax.Array          # (N, d) net force on each droplet, −∂U/∂r_i
    virial: jax.Array         # (d,) W_aa = Σ_pairs f r_a r_a / r  (V σ_aa)
    energy: jax.Array         # () U
    force_sum: jax.Array      # () Σ_contacts f
    n_contacts: jax.Array     # () number of pairs with δ > 0


def forces_and_virial(s, box, radii, alpha, pairs, unit_alpha=None) -> ForceResult:
    """Net forces, diagonal virial, energy and contact-force sum in one pass over the pairs.
    ``unit_alpha``: see ``_power``.

    The virial gives the pressure P = Σ_a W_aa / (d V) = −∂U/∂V and −∂U/∂ln L_a = W_aa.
    Two droplets at the same point repel along +x (the force is −∇U everywhere else).
    """
    n, _ = s.shape
    g = pair_geometry(s, box, radii, pairs)
    f = pair_force(g.delta, g.rt, alpha, unit_alpha)
    touching = f > 0
    inv_r = jnp.where(g.r > 0, 1.0 / jnp.where(g.r > 0, g.r, 1.0), 0.0)
    # unit vector from j to i; for coincident centres (no direction) a fixed one, +x, so the
    # pair is pushed apart rather than stuck (the energy's gradient there is a subgradient)
    e_x = jnp.zeros_like(g.dr[:1]).at[0, 0].set(1.0)
    unit = jnp.where((g.r > 0)[:, None], g.dr * inv_r[:, None], e_x)
    fvec = f[:, None] * unit                         # force on i from j (repulsive)
    i = jnp.where(g.valid, pairs[0], n)
    j = jnp.where(g.valid, pairs[1], n)
    force = (jax.ops.segment_sum(fvec, i, num_segments=n + 1)
             - jax.ops.segment_sum(fvec, j, num_segments=n + 1))[:n]
    virial = jnp.sum(fvec * g.dr, axis=0)
    u = jnp.sum(f * jnp.maximum(g.delta, 0.0)) / (alpha + 1.0)
    return ForceResult(force, virial, u, jnp.sum(f), jnp.sum(touching).astype(s.dtype))


# --------------------------------------------------------------------------- a column


class ColumnTerms(NamedTuple):
    """The static description of a column (only a scene with ``state.body_force_g`` has one).

    The last axis (z) is bounded by flat walls at z = 0 and z = ``height``; the periodic box
    along z is longer than ``height`` by more than a pair cutoff, so no pair interacts across
    it. Each droplet carries a buoyant weight ``bond`` · v_i towards z = 0 (v_i its volume;
    ``bond`` = Δρ g ⟨R⟩² / σ, a Bond number, is the weight per unit reduced volume).
    """

    height: float
    bond: float


def sphere_volume(radii, dim):
    """Volume (3D) or area (2D) of a droplet of radius R."""
    return (4.0 / 3.0 * jnp.pi * radii**3) if dim == 3 else jnp.pi * radii**2


def wall_overlaps(z, radii, height):
    """(bottom, top) overlaps of each droplet with its mirror image in the wall: δ = 2 (R − h),
    h the distance of the centre from the wall (negative when not touching)."""
    return 2.0 * (radii - z), 2.0 * (radii - (height - z))


def wall_force(delta, radii, alpha, unit_alpha=None):
    """Force of a flat wall on a droplet it indents by δ/2: the contact of the droplet with its
    mirror image, R̃ = R and A = π R δ = 2π R (δ/2) — the facet on a wall carries the same
    Laplace pressure as one between two equal droplets."""
    return pair_force(delta, radii, alpha, unit_alpha)


def column_forces(s, box, radii, alpha, column: ColumnTerms, unit_alpha=None):
    """Body force and wall forces of a column: (force (N, d), energy, Σ wall forces, number of
    wall contacts). Energy: Σ_i w_i z_i + Σ_walls f δ / (2 (α + 1)) (half the mirror pair's)."""
    n, dim = s.shape
    r = jnp.broadcast_to(radii, (n,))
    z = s[:, -1] * box[-1]
    weight = column.bond * sphere_volume(r, dim)
    d_bot, d_top = wall_overlaps(z, r, column.height)
    f_bot = wall_force(d_bot, r, alpha, unit_alpha)
    f_top = wall_force(d_top, r, alpha, unit_alpha)
    fz = f_bot - f_top - weight
    force = jnp.zeros_like(s).at[:, -1].set(fz)
    u = (jnp.sum(weight * z)
         + jnp.sum(f_bot * jnp.maximum(d_bot, 0.0) + f_top * jnp.maximum(d_top, 0.0))
         / (2.0 * (alpha + 1.0)))
    n_wall = jnp.sum(f_bot > 0) + jnp.sum(f_top > 0)
    return force, u, jnp.sum(f_bot) + jnp.sum(f_top), n_wall.astype(s.dtype)
