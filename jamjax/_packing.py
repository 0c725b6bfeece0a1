"""The result of a minimisation: a ``Packing`` and its contact list.

A Packing holds reduced-unit numpy arrays (lengths in ⟨R⟩, forces in σ⟨R⟩; see ``_units``) and
the ``Units`` to convert them. Contacts are found from positions, radii and box alone (a periodic
k-d tree), so a Packing can also be made from external data with :func:`packing_from_positions`.
The contact force and area use the same law as the simulation (``_energy``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from ._energy import contact_area, reduced_radius, sphere_volume, wall_force, wall_overlaps
from ._neighbors import periodic_pairs
from ._units import Units

__all__ = ["Contacts", "Packing", "find_contacts", "packing_from_positions", "WallContacts",
           "wall_contacts", "external_forces"]


class Contacts(NamedTuple):
    """All touching pairs (δ > 0), i < j. ``branch`` points from i to j (minimum image); the
    force on j from i is ``force * branch / distance`` (repulsive)."""

    i: np.ndarray               # (C,) int
    j: np.ndarray               # (C,) int
    branch: np.ndarray          # (C, d) r_j − r_i
    distance: np.ndarray        # (C,)
    overlap: np.ndarray         # (C,) δ = R_i + R_j − r
    reduced_radius: np.ndarray  # (C,) R̃
    force: np.ndarray           # (C,) f (σ⟨R⟩)
    area: np.ndarray            # (C,) A = π R̃ δ (⟨R⟩²)

    @property
    def n(self) -> int:
        return int(self.i.size)


def find_contacts(positions, radii, box, alpha) -> Contacts:
    """Touching pairs of droplets in a periodic orthorhombic box (reduced units)."""
    positions = np.asarray(positions, np.float64)
    radii = np.broadcast_to(np.asarray(radii, np.float64), positions.shape[:1])
    box = np.asarray(box, np.float64)
    wrapped = np.mod(positions, box)
    wrapped = np.where(wrapped >= box, wrapped - box, wrapped)  # mod can round up to L
    pairs = periodic_pairs(wrapped, box, 2.0 * float(radii.max())).astype(np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    branch = wrapped[j] - wrapped[i]
    branch -= box * np.round(branch / box)
    distance = np.linalg.norm(branch, axis=-1)
    overlap = radii[i] + radii[j] - distance
    keep = overlap > 0
    i, j, branch, distance, overlap = i[keep], j[keep], branch[keep], distance[keep], overlap[keep]
    order = np.lexsort((j, i))
    i, j, branch, distance, overlap = i[order], j[order], branch[order], distance[order], overlap[order]
    rt = reduced_radius(radii[i], radii[j])
    # pair_force and contact_area in NumPy (every overlap here is positive): the same formulae
    # without the trace, lowering and cache load of each eager jnp op in a fresh process.
    force = rt * (np.pi * (overlap / rt)) ** float(alpha)
    area = np.pi * rt * overlap
    return Contacts(i, j, branch, distance, overlap, rt, force, area)


@dataclasses.dataclass(frozen=True, eq=False)
class Packing:
    """A (jammed) packing in reduced units, with how it was obtained.

    Attributes:
      positions: (N, d) droplet centres, wrapped into [0, L).
      radii: (N,) radii.
      box: (d,) box side lengths.
      alpha: force-law exponent.
      units: reduced ↔ SI conversion.
      contacts: every touching pair.
      energy: total contact energy U.
      pressure_target: target p̂ at fixed pressure, else None.
      volume_fraction_target: target φ at fixed volume, else None.
      steps, converged, status, wall_s: how the minimisation ended.
      force_residual, pressure_residual: the two convergence residuals at the end.
      seed, scene, protocol: provenance.
      column: a column's walls and body force (``_energy.ColumnTerms``: wall height, Bond
        number), else None; see ``jamjax.column``.
    """

    positions: np.ndarray
    radii: np.ndarray
    box: np.ndarray
    alpha: float
    units: Units
    contacts: Contacts
    energy: float = float("nan")
    pressure_target: float | None = None
    volume_fraction_target: float | None = None
    steps: int = 0
    converged: bool = False
    status: str = "not minimised"
    wall_s: float = 0.0
    force_residual: float = float("nan")
    pressure_residual: float = float("nan")
    seed: int | None = None
    scene: Any = None
    protocol: str = ""
    history: tuple = ()
    column: Any = None

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    @property
    def dim(self) -> int:
        return int(self.positions.shape[1])

    @property
    def volume(self) -> float:
        return float(np.prod(self.box))

    @property
    def fixed_pressure(self) -> bool:
        return self.pressure_target is not None


def packing_from_positions(positions, radii, box, *, alpha: float = 1.0,
                           units: Units | None = None, **meta) -> Packing:
    """A Packing from reduced-unit positions (N, d), radii (N,) or (), and box (d,) or ()."""
    positions = np.asarray(positions, np.float64)
    n, d = positions.shape
    radii = np.broadcast_to(np.asarray(radii, np.float64), (n,)).copy()
    box = np.broadcast_to(np.asarray(box, np.float64), (d,)).copy()
    contacts = find_contacts(positions, radii, box, alpha)
    wrapped = np.mod(positions, box)
    units = units or Units(1.0, 9.8e-3)
    energy = float(np.sum(contacts.force * contacts.overlap) / (alpha + 1.0))
    return Packing(wrapped, radii, box, float(alpha), units, contacts, energy=energy, **meta)


class WallContacts(NamedTuple):
    """Droplets touching a column's walls. ``overlap`` is the mirror-pair overlap δ = 2 (R − h)
    (h the centre's distance from the wall), so that force and area follow the pair law with
    R̃ = R (``_energy.wall_force``); the droplet indents the wall by δ/2."""

    i: np.ndarray          # (W,) droplet
    side: np.ndarray       # (W,) 0: bottom wall (z = 0), 1: top wall (z = height)
    overlap: np.ndarray    # (W,)
    force: np.ndarray      # (W,) f (σ⟨R⟩), along +z on the droplet at the bottom, −z at the top
    area: np.ndarray       # (W,) A = π R δ (⟨R⟩²)

    @property
    def n(self) -> int:
        return int(self.i.size)


def wall_contacts(p: Packing) -> WallContacts:
    """The wall contacts of a column packing (empty for a periodic box)."""
    if p.column is None:
        e = np.zeros(0)
        return WallContacts(np.zeros(0, np.int64), np.zeros(0, np.int64), e, e, e)
    z = p.positions[:, -1]
    d_bot, d_top = (np.asarray(x) for x in wall_overlaps(z, p.radii, p.column.height))
    side = np.concatenate([np.zeros(p.n, np.int64), np.ones(p.n, np.int64)])
    i = np.concatenate([np.arange(p.n)] * 2)
    delta = np.concatenate([d_bot, d_top])
    keep = delta > 0
    i, side, delta = i[keep], side[keep], delta[keep]
    r = p.radii[i]
    force = np.asarray(wall_force(delta, r, p.alpha), np.float64)
    area = np.asarray(contact_area(delta, r), np.float64)
    return WallContacts(i, side, delta, force, area)


def external_forces(p: Packing) -> np.ndarray:
    """Body force and wall forces on each droplet of a column, (N, d) (zero for a periodic box)."""
    out = np.zeros_like(p.positions)
    if p.column is None:
        return out
    out[:, -1] -= p.column.bond * np.asarray(sphere_volume(p.radii, p.dim))
    w = wall_contacts(p)
    np.add.at(out[:, -1], w.i, np.where(w.side == 0, w.force, -w.force))
    return out
