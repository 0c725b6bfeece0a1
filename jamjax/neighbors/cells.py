"""Pairs of droplets closer than a cutoff in a periodic orthorhombic box, on the host.

``periodic_pairs`` is what the numba engine's outer list and a packing's contacts are built
from: a cell list compiled by numba (its on-disk cache keeps the machine code between
processes), or scipy's periodic k-d tree where the box is under 3 cells a side (the same pairs,
in the same order).
"""

from __future__ import annotations

import numpy as np

__all__ = ["periodic_pairs", "morton_order"]


def periodic_pairs(x, box, cutoff, chunks: int = 1) -> np.ndarray:
    """The (P, 2) pairs i < j of positions ``x`` (N, d) in the periodic box ``box`` (d,) closer
    than ``cutoff`` (distance ≤ cutoff), sorted by (i, j): the numba cell list where the box
    holds 3 cells a side, else a periodic k-d tree (tests/test_backends.py: the same pairs).
    ``chunks`` > 1: the cell list in that many chunks on numba's threads (the caller sets their
    number), the same pairs."""
    box = np.asarray(box, np.float64)
    x = np.mod(np.asarray(x, np.float64), box)
    x = np.where(x >= box, 0.0, x)       # mod can round up to the box side
    n = x.shape[0]
    ncell = np.floor(box / cutoff).astype(np.int64)
    if np.all(ncell >= 3):
        if chunks > 1:
            from .cell_kernel import cell_pairs_threaded

            caps = np.full(chunks, max(64, 40 * n // chunks), np.int64)
            pairs, counts = cell_pairs_threaded(x, box, float(cutoff), ncell, caps)
            if np.any(counts > caps):
                pairs, counts = cell_pairs_threaded(x, box, float(cutoff), ncell,
                                                    np.maximum(counts, caps))
            return pairs
        from .cell_kernel import cell_pairs

        cap = max(64, 40 * n)
        pairs, count = cell_pairs(x, box, float(cutoff), ncell, cap)
        if count > cap:
            pairs, count = cell_pairs(x, box, float(cutoff), ncell, count)
        return pairs[:count]
    from scipy.spatial import cKDTree

    # leaves of 8, unbalanced: ~1.5x faster to build and query at N = 2000 than the defaults
    tree = cKDTree(x, leafsize=8, balanced_tree=False, compact_nodes=False, boxsize=box)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    if pairs.size == 0:
        return np.zeros((0, 2), np.int32)
    key = pairs[:, 0].astype(np.int64) * n + pairs[:, 1]
    return pairs[np.argsort(key)].astype(np.int32)       # one key: ~7x faster than a lexsort


def morton_order(s: np.ndarray, bits: int = 10) -> np.ndarray:
    """The permutation that puts fractional positions ``s`` (N, d) in Morton (Z-curve) order
    of a 2^bits grid: droplets close in space get close labels, so a pair kernel's reads and
    writes of partners stay in cache (what LAMMPS' ``atom_modify sort`` does). A stable sort:
    ties keep their order."""
    q = np.clip(np.floor(np.mod(s, 1.0) * (1 << bits)), 0, (1 << bits) - 1).astype(np.uint64)
    n, dim = q.shape
    code = np.zeros(n, np.uint64)
    for b in range(bits):
        for a in range(dim):
            code |= ((q[:, a] >> np.uint64(b)) & np.uint64(1)) << np.uint64(b * dim + a)
    return np.argsort(code, kind="stable")
