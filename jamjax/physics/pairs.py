"""The contact law over a list of pairs in a periodic box, in JAX (the reference).

Positions are fractional, s ∈ [0, 1)^d, and the box is given by its side lengths L (shape (d,)),
r_ij = (s_i − s_j − round(s_i − s_j)) · L, or by an upper-triangular box matrix H (d, d), a
triclinic box, r_ij = H (s_i − s_j − round(s_i − s_j)) (``physics.box``). Pairs are index arrays ``(2, M)``; an index equal to
N marks an empty slot of a padded list. The law itself is ``jamjax.physics.law``; ``law`` (a
static Python string, one of ``law.LAWS``) picks Princen's (length scale R̃) or the soft
sphere's (length scale σ_ij = R_i + R_j), both f ∝ δ^α.

Every function here is finite, with finite gradients in positions, box and α, at δ = 0, for
non-touching pairs, for empty slots and for two droplets at the same point: the law is
evaluated at a safe overlap where δ ≤ 0 and the result masked (the double-``where`` pattern; a
naive ``where(δ > 0, δ**a, 0)`` gives NaN gradients, jax-md issue #258).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import law

__all__ = ["pair_force", "pair_energy", "pair_stiffness", "pair_area", "PairGeometry",
           "pair_geometry", "energy", "ForceResult", "forces_and_virial", "check_law"]


def check_law(law_name):
    """Refuse an unknown contact law in one line naming the choices."""
    if law_name not in law.LAWS:
        raise ValueError(f"law = {law_name!r}: one of {', '.join(law.LAWS)}")
    return law_name


def _unit_force(delta, scale, law_name):
    if law_name == "soft_sphere":
        return law.harmonic_force(delta, scale)
    return law.princen_force(delta)


def pair_force(delta, scale, alpha, unit_alpha=None, law_name="princen"):
    """Contact force f(δ) for δ > 0, else 0: ``law.overlap_force`` (Princen, σ⟨R⟩; ``scale``
    = R̃) or ``law.soft_sphere_force`` (ε/⟨R⟩; ``scale`` = σ_ij), ``PairGeometry.scale``.

    ``unit_alpha``: None, or a traced bool that is not batched; when true (α = 1 for the whole
    batch: Princen, or the harmonic soft sphere) the power is skipped at run time
    (``lax.cond``), ~a third of a step's cost with a traced α on CPU."""
    touching = delta > 0
    safe = jnp.where(touching, delta, 1.0)
    if unit_alpha is None:
        f = law.law_force(safe, scale, alpha, law_name)
    else:
        f = jax.lax.cond(unit_alpha, lambda d: _unit_force(d, scale, law_name),
                         lambda d: law.law_force(d, scale, alpha, law_name), safe)
    return jnp.where(touching, f, 0.0)


def pair_energy(delta, scale, alpha, law_name="princen"):
    """Contact energy U(δ) (``law.overlap_energy``) for δ > 0, else 0 (σ⟨R⟩², or ε)."""
    return law.overlap_energy(pair_force(delta, scale, alpha, law_name=law_name),
                              jnp.maximum(delta, 0.0), alpha)


def pair_stiffness(delta, scale, alpha, law_name="princen"):
    """Contact stiffness k = df/dδ (``law.overlap_stiffness``) for δ > 0, else 0."""
    touching = delta > 0
    safe = jnp.where(touching, delta, 1.0)
    k = law.overlap_stiffness(law.law_force(safe, scale, alpha, law_name), safe, alpha)
    return jnp.where(touching, k, 0.0)


def pair_area(delta, rt):
    """Contact area A = π R̃ δ for δ > 0, else 0 (⟨R⟩²)."""
    return law.contact_area(jnp.maximum(delta, 0.0), rt)


class PairGeometry(NamedTuple):
    """Per-pair geometry; empty slots have ``valid = False`` and δ < 0."""

    dr: jax.Array      # (M, d) minimum-image r_i − r_j
    r: jax.Array       # (M,) distance (0 where the two centres coincide)
    delta: jax.Array   # (M,) overlap R_i + R_j − r
    rt: jax.Array      # (M,) or () reduced radius R̃
    valid: jax.Array   # (M,) bool
    contact: jax.Array  # (M,) or () contact distance σ_ij = R_i + R_j

    def scale(self, law_name="princen"):
        """The law's length scale: R̃ (Princen) or σ_ij (soft sphere)."""
        return law.length_scale(self.rt, self.contact, law_name)


def pair_geometry(s, box, radii, pairs) -> PairGeometry:
    """Geometry of the listed pairs.

    Args:
      s: (N, d) fractional positions.
      box: (d,) box side lengths, or a (d, d) upper-triangular box matrix.
      radii: () for equal droplets (no per-pair R̃ is formed) or (N,) radii.
      pairs: (2, M) int indices; the value N marks an empty slot.
    """
    n = s.shape[0]
    i, j = pairs[0], pairs[1]
    valid = (i < n) & (j < n) & (i != j)
    ds = s[i] - s[j]
    if jnp.ndim(box) == 2:     # triclinic: r = H s (columns of H are the box vectors)
        dr = (ds - jnp.round(ds)) @ box.T
    else:
        dr = (ds - jnp.round(ds)) * box
    r2 = jnp.sum(dr * dr, axis=-1)
    nonzero = r2 > 0
    r = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, r2, 1.0)), 0.0)
    if jnp.ndim(radii) == 0:
        contact, rt = 2.0 * radii, radii
    else:
        Ri, Rj = radii[i], radii[j]
        contact, rt = Ri + Rj, law.reduced_radius(Ri, Rj)
    delta = jnp.where(valid, contact - r, -1.0)
    return PairGeometry(dr, r, delta, rt, valid, contact)


def energy(s, box, radii, alpha, pairs, law_name="princen"):
    """Total contact energy U of the listed pairs (σ⟨R⟩², or ε); differentiable in every
    argument."""
    g = pair_geometry(s, box, radii, pairs)
    return jnp.sum(pair_energy(g.delta, g.scale(law_name), alpha, law_name))


class ForceResult(NamedTuple):
    """Forces and stress of a configuration (reduced units)."""

    force: jax.Array          # (N, d) net force on each droplet, −∂U/∂r_i
    virial: jax.Array         # (d,) W_aa = Σ_pairs f r_a r_a / r  (V σ_aa); a box matrix:
    #                           (d, d) W_ab = Σ_pairs f r_a r_b / r
    energy: jax.Array         # () U
    force_sum: jax.Array      # () Σ_contacts f
    n_contacts: jax.Array     # () number of pairs with f > 0


def forces_and_virial(s, box, radii, alpha, pairs, unit_alpha=None,
                      law_name="princen") -> ForceResult:
    """Net forces, diagonal virial, energy and contact-force sum in one pass over the pairs.
    ``unit_alpha``, ``law_name``: see ``pair_force``.

    The virial gives the pressure P = Σ_a W_aa / (d V) = −∂U/∂V and −∂U/∂ln L_a = W_aa; in a
    triclinic box (``box`` a matrix) it is the whole tensor W (d, d), and −∂U/∂F = W F⁻ᵀ for
    a deformation H = F H_ref at fixed fractional positions. Two droplets at the same point repel along +x (the force is −∇U everywhere else).
    """
    n = s.shape[0]
    g = pair_geometry(s, box, radii, pairs)
    f = pair_force(g.delta, g.scale(law_name), alpha, unit_alpha, law_name)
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
    if jnp.ndim(box) == 2:
        virial = jnp.einsum("pa,pb->ab", fvec, g.dr)
    else:
        virial = jnp.sum(fvec * g.dr, axis=0)
    u = jnp.sum(law.overlap_energy(f, jnp.maximum(g.delta, 0.0), alpha))
    return ForceResult(force, virial, u, jnp.sum(f), jnp.sum(f > 0).astype(s.dtype))
