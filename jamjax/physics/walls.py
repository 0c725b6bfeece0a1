"""A column's extra terms, in JAX: flat walls along z and a buoyant body force (the reference).

Only a scene with ``state.body_force_g`` has them. The last axis (z) is bounded by flat walls at
z = 0 and z = ``height``; the periodic box along z is longer than ``height`` by more than a pair
cutoff, so no pair interacts across it. Each droplet carries its buoyant weight
w = Bo · v towards z = 0 (``law.buoyant_weight``) and touches a wall as its mirror image would
(``law.wall_overlaps``, R̃ = R: the facet on a wall carries the same Laplace pressure as one
between two equal droplets).
"""

from __future__ import annotations

from typing import NamedTuple

from . import law

__all__ = ["ColumnTerms", "column_forces"]


class ColumnTerms(NamedTuple):
    """The static description of a column: wall ``height`` (⟨R⟩) and the Bond number
    ``bond`` = Δρ g ⟨R⟩² / σ, the buoyant weight per unit reduced volume."""

    height: float
    bond: float


def column_forces(s, box, radii, alpha, column: ColumnTerms, unit_alpha=None):
    """Body force and wall forces of a column: (force (N, d), energy, Σ wall forces, number of
    wall contacts). Energy: Σ_i w_i z_i + Σ_walls f δ / (2 (α + 1))."""
    import jax.numpy as jnp   # here, so that ColumnTerms is known without JAX

    from .pairs import pair_force

    n, dim = s.shape
    r = jnp.broadcast_to(radii, (n,))
    z = s[:, -1] * box[-1]
    weight = law.buoyant_weight(column.bond, law.sphere_volume(r, dim))
    d_bot, d_top = law.wall_overlaps(z, r, column.height)
    f_bot = pair_force(d_bot, r, alpha, unit_alpha)
    f_top = pair_force(d_top, r, alpha, unit_alpha)
    force = jnp.zeros_like(s).at[:, -1].set(f_bot - f_top - weight)
    u = (jnp.sum(weight * z) + jnp.sum(law.wall_energy(f_bot, jnp.maximum(d_bot, 0.0), alpha))
         + jnp.sum(law.wall_energy(f_top, jnp.maximum(d_top, 0.0), alpha)))
    n_wall = jnp.sum(f_bot > 0) + jnp.sum(f_top > 0)
    return force, u, jnp.sum(f_bot) + jnp.sum(f_top), n_wall.astype(s.dtype)
