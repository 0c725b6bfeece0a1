"""The physics, written once: the contact law (``law``), its JAX form over pair lists
(``pairs``, imported when first used), a column's walls and body force (``walls``) and the
units (``units``).

Every engine uses these definitions or is tested against them (tests/test_backends.py)."""

from .._lazy import lazy_attributes
from . import law
from .law import (PI, box_force, buoyant_weight, contact_area, overlap_energy, overlap_force,
                  princen_force, reduced_radius, sphere_volume, virial_pressure, wall_energy,
                  wall_overlaps)
from .units import Units
from .walls import ColumnTerms, column_forces

__all__ = [
    "law", "PI", "reduced_radius", "contact_area", "overlap_force", "princen_force",
    "overlap_energy", "sphere_volume", "wall_overlaps", "wall_energy", "buoyant_weight",
    "box_force", "virial_pressure", "pair_force", "pair_energy", "pair_area", "PairGeometry",
    "pair_geometry", "energy", "ForceResult", "forces_and_virial", "ColumnTerms",
    "column_forces", "Units",
]

__getattr__, __dir__ = lazy_attributes(__name__, dict.fromkeys(
    ("ForceResult", "PairGeometry", "energy", "forces_and_virial", "pair_area", "pair_energy",
     "pair_force", "pair_geometry"), ".pairs"))
