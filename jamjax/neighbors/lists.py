"""Two-level pair lists, shared by both engines: their sizes and when they must be rebuilt.

The *outer* list holds every pair closer than c_max + ``outer_skin`` (c_max = 2 R_max, the
largest contact distance) and is rebuilt rarely; the *inner* list, the one the force kernel
loops over, keeps the outer pairs closer than R_i + R_j + ``skin`` (a narrow skin, per pair, so
a polydisperse packing does not pay for a cutoff sized for its largest droplets) and is
re-pruned from the outer one, at ~1 % of the cost of a build.

When to rebuild is decided here, not by a displacement trigger alone (jax-md's misses pairs
when the box shrinks). A pair absent from a list built with skin w was at least c_ij + w apart
then; with ρ = min_a L_a / L_a(build) and m the largest droplet displacement since, it is now
at least (c_ij + w) ρ − 2m apart. So the list still holds every pair that can touch while

    margin = w ρ − c_max max(0, 1 − ρ) − 2 m > 0,

and the inner list can be re-pruned from the outer one while the outer margin is ≥ the inner
skin.
"""

from __future__ import annotations

import dataclasses
import math

__all__ = ["ListSpec", "list_margin", "bucket", "ERROR_OUTER", "ERROR_INNER"]

ERROR_OUTER = 1     # the outer list (or jax-md's cell grid) overflowed: reallocate
ERROR_INNER = 2     # the inner list overflowed: reallocate


@dataclasses.dataclass(frozen=True)
class ListSpec:
    """Static description of a problem's pair lists (hashable; part of the compiled key).

    Attributes:
      method: ``"dense"`` (all N(N−1)/2 pairs, never rebuilt) or ``"cell_list"``.
      n, dim: droplet count and dimension.
      contact_max: largest contact distance 2 R_max (reduced).
      skin: inner-list skin (reduced length).
      outer_skin: outer-list skin.
      capacity_factor: list capacity over the pair count at allocation.
      headroom: jax-md's cell grid is sized for a box shrunk to this fraction, so that its
        cells stay large enough while a packing is compressed (the JAX backend).
    """

    method: str
    n: int
    dim: int
    contact_max: float
    skin: float = 0.2
    outer_skin: float = 0.7
    capacity_factor: float = 1.25
    headroom: float = 0.85

    @property
    def outer_cutoff(self) -> float:
        """The range of the outer list: c_max + outer_skin."""
        return self.contact_max + self.outer_skin


def list_margin(max_displacement, rho, skin, contact_max):
    """The distance beyond contact that every pair missing from a list is guaranteed to keep
    (module docstring): w ρ − c_max max(0, 1 − ρ) − 2 m. Plain arithmetic: NumPy, JAX, numba."""
    shrink = 1.0 - rho
    return skin * rho - contact_max * 0.5 * (shrink + abs(shrink)) - 2.0 * max_displacement


def bucket(x: float, base: int = 64) -> int:
    """A capacity rounded up to base · 1.25^k, so that re-allocations rarely change shapes."""
    k = math.ceil(math.log(max(x, base) / base) / math.log(1.25) - 1e-9)
    return int(math.ceil(base * 1.25**k))
