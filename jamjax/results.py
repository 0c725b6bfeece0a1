"""The result of a minimisation: a ``Packing`` and its contacts, as plain data.

A Packing holds reduced-unit NumPy arrays (lengths in ⟨R⟩, forces in σ⟨R⟩; ``jamjax.Units``)
and the ``Units`` to convert them. It imports no engine: contacts are found from positions,
radii and box alone (``jamjax.contacts``), so a Packing can also be made from external data.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from .physics.units import Units

__all__ = ["Contacts", "Packing", "WallContacts"]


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


@dataclasses.dataclass(frozen=True, eq=False)
class Packing:
    """A (jammed) packing in reduced units, with how it was obtained.

    Attributes:
      positions: (N, d) droplet centres, wrapped into [0, L) (a box matrix: H [0, 1)^d).
      radii: (N,) radii.
      box: (d,) box side lengths, or a triclinic box's upper-triangular matrix (d, d), its
        columns the box vectors (LAMMPS and HOOMD-blue's convention; ``physics.box``).
      alpha: force-law exponent α of f ∝ δ^α (Princen's α; for the soft sphere a − 1).
      units: reduced ↔ SI conversion.
      contacts: every touching pair.
      energy: total contact energy U.
      pressure_target: target p̂ at fixed pressure, else None.
      volume_fraction_target: target φ at fixed volume, else None.
      steps, converged, status, wall_s: how the minimisation ended.
      force_residual, pressure_residual: the two convergence residuals at the end.
      seed, scene, protocol, backend: provenance (``backend``: the engine that ran).
      column: a column's walls and body force (``jamjax.physics.ColumnTerms``: wall height, Bond
        number), else None; see ``jamjax.column``.
      law: the contact law, ``"princen"`` or ``"soft_sphere"`` (``jamjax.physics.law``); a
        soft-sphere packing's units have the energy unit ε (``Units.from_energy``).
      epsilon: the soft-sphere law's ε in the packing's reduced energy unit (1 for a jam;
        ``packing_from_positions(..., epsilon=)``).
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
    backend: str = ""
    law: str = "princen"
    epsilon: float = 1.0

    @property
    def exponent(self) -> float:
        """The soft-sphere law's a = α + 1 (U ∝ δ^a); for Princen's law too (U ∝ δ^(α+1))."""
        return self.alpha + 1.0

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    @property
    def dim(self) -> int:
        return int(self.positions.shape[1])

    @property
    def volume(self) -> float:
        if self.box.ndim == 2:
            return float(np.prod(np.diagonal(self.box)))
        return float(np.prod(self.box))

    @property
    def triclinic(self) -> bool:
        """Whether the box is a matrix (a triclinic box), not side lengths."""
        return self.box.ndim == 2

    @property
    def box_matrix(self) -> np.ndarray:
        """The box as a (d, d) matrix (diag(L) for side lengths)."""
        return self.box if self.box.ndim == 2 else np.diag(self.box)

    @property
    def fractional(self) -> np.ndarray:
        """Fractional positions s ∈ [0, 1)^d, r = H s."""
        if self.box.ndim == 2:
            return np.mod(self.positions @ np.linalg.inv(self.box).T, 1.0)
        return np.mod(self.positions / self.box, 1.0)

    @property
    def fixed_pressure(self) -> bool:
        return self.pressure_target is not None


class WallContacts(NamedTuple):
    """Droplets touching a column's walls. ``overlap`` is the mirror-pair overlap δ = 2 (R − h)
    (h the centre's distance from the wall), so that force and area follow the pair law with
    R̃ = R (``physics.law.wall_overlaps``); the droplet indents the wall by δ/2."""

    i: np.ndarray          # (W,) droplet
    side: np.ndarray       # (W,) 0: bottom wall (z = 0), 1: top wall (z = height)
    overlap: np.ndarray    # (W,)
    force: np.ndarray      # (W,) f (σ⟨R⟩), along +z on the droplet at the bottom, −z at the top
    area: np.ndarray       # (W,) A = π R δ (⟨R⟩²)

    @property
    def n(self) -> int:
        return int(self.i.size)
