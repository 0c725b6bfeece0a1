"""Contacts of droplets from their positions: pairs, walls, and the forces they carry.

Functions of positions, radii and box alone (reduced units), with the contact law of
``jamjax.physics.law`` evaluated in NumPy; they make a :class:`jamjax.Packing` from any
configuration, a jammed one of jamjax or one measured elsewhere.
"""

from __future__ import annotations

import numpy as np

from .neighbors.cells import periodic_pairs
from .neighbors.tilted import check_range, tilted_pairs
from .physics import box as boxes
from .physics import law as contact_law
from .physics.units import Units
from .results import Contacts, Packing, WallContacts

__all__ = ["find_contacts", "packing_from_positions", "wall_contacts", "external_forces", "wrap"]


def find_contacts(positions, radii, box, alpha, law_name: str = "princen") -> Contacts:
    """Touching pairs of droplets in a periodic box (reduced units): side lengths (d,), or an
    upper-triangular box matrix (d, d) (triclinic, ``physics.box``); their forces under the
    named law with exponent α (f ∝ δ^α)."""
    positions = np.asarray(positions, np.float64)
    radii = np.broadcast_to(np.asarray(radii, np.float64), positions.shape[:1])
    box = np.asarray(box, np.float64)
    if box.ndim == 2:
        i, j, branch = _tilted_branches(positions, radii, box)
    else:
        wrapped = np.mod(positions, box)
        wrapped = np.where(wrapped >= box, wrapped - box, wrapped)  # mod can round up to L
        pairs = periodic_pairs(wrapped, box, 2.0 * float(radii.max())).astype(np.int64)
        i, j = pairs[:, 0], pairs[:, 1]
        branch = wrapped[j] - wrapped[i]
        branch -= box * np.round(branch / box)
    distance = np.linalg.norm(branch, axis=-1)
    overlap = radii[i] + radii[j] - distance
    keep = overlap > 0      # periodic_pairs' (i, j) order is kept
    i, j, branch, distance, overlap = i[keep], j[keep], branch[keep], distance[keep], overlap[keep]
    rt = contact_law.reduced_radius(radii[i], radii[j])
    scale = contact_law.length_scale(rt, radii[i] + radii[j], law_name)
    force = contact_law.law_force(overlap, scale, float(alpha), law_name)
    return Contacts(i, j, branch, distance, overlap, rt, force, contact_law.contact_area(overlap, rt))


def _tilted_branches(positions, radii, box):
    """(i, j, branch r_j − r_i) of the pairs within contact range in a box matrix."""
    reach = 2.0 * float(radii.max())
    check_range(box, reach)
    s = boxes.fractional(positions, box)
    pairs = tilted_pairs(s, box, reach).astype(np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    return i, j, boxes.minimum_image(s[j] - s[i], box)


def wrap(positions, box) -> np.ndarray:
    """Positions wrapped into the periodic box: [0, L) per axis, or H [0, 1)^d for a box matrix."""
    positions = np.asarray(positions, np.float64)
    if np.ndim(box) == 2:
        s = np.mod(boxes.fractional(positions, box), 1.0)
        return boxes.cartesian(np.where(s >= 1.0, 0.0, s), box)
    return np.mod(positions, box)


def packing_from_positions(positions, radii, box, *, alpha: float | None = None,
                           law: str = "princen", exponent: float | None = None,
                           epsilon: float = 1.0, units: Units | None = None, **meta) -> Packing:
    """A Packing from reduced-unit positions (N, d), radii (N,) or (), and box (d,) or (), or
    an upper-triangular box matrix (d, d) for a triclinic box (columns the box vectors, LAMMPS
    and HOOMD's convention; ``physics.box``) (any consistent length unit; ``units`` converts it to SI, default ⟨R⟩ = 1 µm and
    σ = 9.8e-3 N/m), with its contacts and energy.

    ``law = "princen"`` (default): the force-law exponent ``alpha`` (default 1), forces in σ⟨R⟩.
    ``law = "soft_sphere"``: U = (ε/a)(1 − r/σ_ij)^a with a = ``exponent`` (default 2) and
    ε = ``epsilon``; forces, energy and stresses are then in units of ε (the Packing's ``alpha``
    is a − 1). For SI figures pass ``units=Units.from_energy(ℓ_µm, ε_J)`` with ``epsilon=1``."""
    positions = np.asarray(positions, np.float64)
    n, d = positions.shape
    radii = np.broadcast_to(np.asarray(radii, np.float64), (n,)).copy()
    box = boxes.check_box(box, d).copy()
    law_name = law
    alpha = _force_exponent(law_name, alpha, exponent)
    contacts = find_contacts(positions, radii, box, alpha, law_name)
    if epsilon != 1.0:
        if law_name != "soft_sphere":
            raise ValueError("epsilon: the soft-sphere law's energy scale; Princen's law has none")
        contacts = contacts._replace(force=contacts.force * float(epsilon))
    wrapped = wrap(positions, box)
    units = units or Units(1.0, 9.8e-3)
    energy = float(np.sum(contact_law.overlap_energy(contacts.force, contacts.overlap, alpha)))
    return Packing(wrapped, radii, box, float(alpha), units, contacts, energy=energy,
                   law=law_name, epsilon=float(epsilon), **meta)


def _force_exponent(law_name: str, alpha, exponent) -> float:
    """α of f ∝ δ^α from the keywords of ``packing_from_positions``, checked."""
    if law_name not in contact_law.LAWS:
        raise ValueError(f"law = {law_name!r}: one of {', '.join(contact_law.LAWS)}")
    if law_name == "princen":
        if exponent is not None:
            raise ValueError("exponent: the soft-sphere law's a; Princen's law takes alpha")
        alpha = 1.0 if alpha is None else float(alpha)
        if not alpha > 0:
            raise ValueError(f"alpha = {alpha!r}: must be > 0")
        return alpha
    if alpha is not None:
        raise ValueError("alpha: Princen's exponent; the soft-sphere law takes exponent (a)")
    a = 2.0 if exponent is None else float(exponent)
    if not a > 1:
        raise ValueError(f"exponent = {exponent!r}: must be > 1 (2 harmonic, 2.5 Hertz)")
    return a - 1.0


def wall_contacts(p: Packing) -> WallContacts:
    """The wall contacts of a column packing (empty for a periodic box)."""
    if p.column is None:
        e = np.zeros(0)
        return WallContacts(np.zeros(0, np.int64), np.zeros(0, np.int64), e, e, e)
    z = p.positions[:, -1]
    d_bot, d_top = contact_law.wall_overlaps(z, p.radii, p.column.height)
    side = np.concatenate([np.zeros(p.n, np.int64), np.ones(p.n, np.int64)])
    i = np.concatenate([np.arange(p.n)] * 2)
    delta = np.concatenate([d_bot, d_top])
    keep = delta > 0
    i, side, delta = i[keep], side[keep], delta[keep]
    r = p.radii[i]
    return WallContacts(i, side, delta, contact_law.overlap_force(delta, r, p.alpha),
                        contact_law.contact_area(delta, r))


def external_forces(p: Packing) -> np.ndarray:
    """Body force and wall forces on each droplet of a column, (N, d) (zero for a periodic box)."""
    out = np.zeros_like(p.positions)
    if p.column is None:
        return out
    out[:, -1] -= contact_law.buoyant_weight(p.column.bond, contact_law.sphere_volume(p.radii, p.dim))
    w = wall_contacts(p)
    np.add.at(out[:, -1], w.i, np.where(w.side == 0, w.force, -w.force))
    return out
