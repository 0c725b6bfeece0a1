"""The numba engine's list kernels: pruning the outer pair list into the inner one
(``prune``) and the largest displacement since a list's reference positions
(``max_displacement``, for ``neighbors.lists.list_margin``). ``threaded_kernels`` prunes by
chunks on numba's threads with the same helpers, to the bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernels import _empty_slot

__all__ = ["prune", "max_displacement"]


@numba.njit(inline="always", cache=True, error_model="numpy")
def _within(s, box, radii, equal, r_eq, i, j, skin, dim):
    """Whether droplets i and j are closer than R_i + R_j + ``skin`` (``prune``'s test)."""
    r2 = 0.0
    for a in range(dim):
        x = s[i, a] - s[j, a]
        x = (x - np.rint(x)) * box[a]
        r2 += x * x
    r = math.sqrt(r2) if r2 > 0.0 else 0.0
    contact = 2.0 * r_eq if equal else radii[i] + radii[j]
    return contact - r > -skin


@numba.njit(inline="always", cache=True, error_model="numpy")
def _list_pair(s, i, j, slot, idx, shift, dim):
    """Pair (i, j) into list slot ``slot``, with its periodic image −rint(s_i − s_j)."""
    idx[0, slot] = i
    idx[1, slot] = j
    for a in range(dim):
        shift[a, slot] = -np.rint(s[i, a] - s[j, a])


@numba.njit(inline="always", cache=True, error_model="numpy")
def _pad(idx, shift, count, n, dim):
    """List slots from ``count`` on: empty (index N, image 0)."""
    for k in range(min(count, idx.shape[1]), idx.shape[1]):
        idx[0, k] = n
        idx[1, k] = n
        for a in range(dim):
            shift[a, k] = 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def prune(s, box, radii, outer, skin, idx, shift):
    """The pairs of ``outer`` (2, P) closer than R_i + R_j + ``skin``, in order, into the first
    slots of ``idx`` (2, cap), the rest N, and their periodic images −rint(s_i − s_j) into
    ``shift`` (d, cap; ``pair_forces``), the rest 0. Returns their number (> cap: the list
    overflowed)."""
    n, dim = s.shape
    equal = radii.ndim == 0
    r_eq = radii[()] if equal else 0.0
    cap = idx.shape[1]
    count = 0
    for k in range(outer.shape[1]):
        i = outer[0, k]
        j = outer[1, k]
        if _empty_slot(i, j, n):
            continue
        if _within(s, box, radii, equal, r_eq, i, j, skin, dim):
            if count < cap:
                _list_pair(s, i, j, count, idx, shift, dim)
            count += 1
    _pad(idx, shift, count, n, dim)
    return count


@numba.njit(cache=True, nogil=True, error_model="numpy")
def max_displacement(s, box, ref_s):
    """The largest minimum-image displacement of fractional positions ``s`` since ``ref_s``."""
    n, dim = s.shape
    m2 = 0.0
    for i in range(n):
        d2 = 0.0
        for a in range(dim):
            ds = s[i, a] - ref_s[i, a]
            ds = (ds - np.rint(ds)) * box[a]
            d2 += ds * ds
        if d2 > m2 or d2 != d2:
            m2 = d2
    return math.sqrt(m2)
