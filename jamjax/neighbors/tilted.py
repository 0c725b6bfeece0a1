"""Pairs of droplets closer than a cutoff in a triclinic box (a box matrix H), on the host.

The search runs in fractional coordinates: a pair at Cartesian distance ≤ c is at fractional
distance ≤ c / σ_min(H) (σ_min the smallest singular value), so ``cells.periodic_pairs`` in
the unit cube at that range finds every candidate, and the Cartesian minimum image
(``physics.box``) keeps the pairs within c, in the same (i, j) order. A box tilted by γ
stretches the range by ~1 + γ/2; the minimum image is exact while c is below half the box's
smallest perpendicular width, which ``check_range`` asks for.
"""

from __future__ import annotations

import numpy as np

from ..physics import box as boxes
from .cells import periodic_pairs

__all__ = ["tilted_pairs", "check_range"]


def check_range(box, cutoff: float, what: str = "box") -> None:
    """ValueError (one line) when a pair at ``cutoff`` could be nearer to another image of its
    partner than to the minimum image: the box's smallest perpendicular width under 2 cutoffs."""
    width = float(np.min(boxes.perpendicular_widths(box)))
    if width < 2.0 * cutoff:
        raise ValueError(f"{what}: its smallest perpendicular width {width:.4g} is under twice the "
                         f"pair range {cutoff:.4g} (too tilted or too small for its droplets); "
                         "flip its tilt (physics.box.flip) or use more droplets")


def tilted_pairs(s, box, cutoff: float) -> np.ndarray:
    """The (P, 2) pairs i < j of fractional positions ``s`` (N, d) in the box matrix ``box``
    (d, d) closer than ``cutoff`` (distance ≤ cutoff), sorted by (i, j)."""
    box = np.asarray(box, np.float64)
    s = np.mod(np.asarray(s, np.float64), 1.0)
    s = np.where(s >= 1.0, 0.0, s)
    sigma_min = float(np.linalg.svd(box, compute_uv=False)[-1])
    reach = cutoff / sigma_min * (1.0 + 1e-12)
    if reach < 0.25:
        cand = periodic_pairs(s, np.ones(s.shape[1]), reach)
    else:                   # a box a few droplets wide: every pair is a candidate
        i, j = np.triu_indices(s.shape[0], 1)
        cand = np.stack([i, j], axis=1).astype(np.int32)
    if cand.size == 0:
        return cand.reshape(0, 2)
    dr = boxes.minimum_image(s[cand[:, 0]] - s[cand[:, 1]], box)
    return cand[np.einsum("pa,pa->p", dr, dr) <= cutoff * cutoff]
