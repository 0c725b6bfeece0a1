"""Sphere–plane geometry of a packing: the droplet volume above a height, a column's surface.

Shared by ``jamjax.observables`` (a column's volume fraction) and ``jamjax.column`` (profiles);
reduced units.
"""

from __future__ import annotations

import numpy as np

from .results import Packing

__all__ = ["volume_above", "surface_height"]


def volume_above(p: Packing, z) -> np.ndarray:
    """Droplet volume above each height in ``z`` (array), the droplets a plane cuts split by it
    (spherical caps in 3D, circular segments in 2D)."""
    z = np.atleast_1d(np.asarray(z, np.float64))
    c, R = p.positions[:, -1][None, :], p.radii[None, :]
    t = np.clip(z[:, None] - c, -R, R)          # plane height relative to the centre
    if p.dim == 3:
        h = R - t                               # cap height above the plane
        v = np.pi * h**2 * (3.0 * R - h) / 3.0
    else:
        v = R**2 * np.arccos(t / R) - t * np.sqrt(np.maximum(R**2 - t**2, 0.0))
    return v.sum(axis=1)


def surface_height(p: Packing, bin_width: float = 0.5) -> float:
    """Height of the free surface: the top of the column where φ (in bins of ``bin_width``)
    last exceeds half of its median over the lower half of the column."""
    if p.column is None:
        raise ValueError("not a column packing (its scene has no state.body_force_g)")
    top = float(np.max(p.positions[:, -1] + p.radii))
    edges = np.arange(0.0, top + bin_width, bin_width)
    va = volume_above(p, edges)
    phi = (va[:-1] - va[1:]) / (float(np.prod(p.box[:-1])) * bin_width)
    mid = 0.5 * (edges[:-1] + edges[1:])
    lower = (mid > 4.0) & (mid < 0.5 * top)
    ref = float(np.median(phi[lower])) if lower.any() else float(np.max(phi))
    dense = np.nonzero(phi >= 0.5 * ref)[0]
    return float(edges[dense[-1] + 1]) if dense.size else top
