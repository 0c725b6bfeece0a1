"""The host cell list, compiled by numba (``cells.periodic_pairs`` uses it; imported only there,
so that importing jamjax does not import numba)."""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["cell_pairs"]


@numba.njit(inline="always", error_model="numpy", cache=True, nogil=True)
def _bucket_starts(keys, count, n_buckets):
    """Counting sort's offsets: bucket b of ``keys[:count]`` (values in [0, n_buckets)) holds
    positions starts[b] … starts[b + 1] − 1."""
    starts = np.zeros(n_buckets + 1, np.int64)
    for k in range(count):
        starts[keys[k] + 1] += 1
    for b in range(n_buckets):
        starts[b + 1] += starts[b]
    return starts


@numba.njit(error_model="numpy", cache=True, nogil=True)
def cell_pairs(x, box, cutoff, ncell, cap):
    """Pairs i < j of positions ``x`` (N, d) in the periodic box ``box`` (d,) closer than
    ``cutoff``, from a cell list of ``ncell`` (d,) cells per side (each ≥ 3 and at least
    ``cutoff`` wide), sorted by (i, j). Returns (pairs (P, 2) int32, P); P > cap means the
    output did not fit (call again with cap ≥ P).

    Each pair of neighbouring cells is visited once (a cell with itself and with the forward
    half of its 3^d stencil: with ≥ 3 cells a side no two offsets reach the same cell, and no
    cell pair is reached from both ends), over positions stored in cell order; the pairs are
    then put in (i, j) order by a counting sort on i."""
    n, dim = x.shape
    ncell_total = 1
    for d in range(dim):
        ncell_total *= ncell[d]
    cell = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for d in range(dim):
            k = int(x[i, d] / box[d] * ncell[d])
            if k >= ncell[d]:
                k = ncell[d] - 1
            elif k < 0:
                k = 0
            c = c * ncell[d] + k
        cell[i] = c
    start = _bucket_starts(cell, n, ncell_total)
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[cell[i]]] = i
        fill[cell[i]] += 1
    xs = np.empty((n, dim), x.dtype)        # positions in cell order: contiguous per cell
    for m in range(n):
        for d in range(dim):
            xs[m, d] = x[members[m], d]
    # forward half of the 3^d stencil (offsets after 0 in lexicographic order)
    n_off = 3 ** dim
    half = np.empty((n_off // 2, dim), np.int64)
    h = 0
    for o in range(n_off // 2 + 1, n_off):
        q = o
        for d in range(dim - 1, -1, -1):
            half[h, d] = q % 3 - 1
            q //= 3
        h += 1
    inv = np.empty(dim, x.dtype)
    for d in range(dim):
        inv[d] = 1.0 / box[d]
    cut2 = cutoff * cutoff
    pi_ = np.empty(cap, np.int32)   # found pairs (smaller, larger label)
    pj_ = np.empty(cap, np.int32)
    count = 0
    coords = np.empty(dim, np.int64)
    for c in range(ncell_total):
        q = c
        for d in range(dim - 1, -1, -1):
            coords[d] = q % ncell[d]
            q //= ncell[d]
        a0, a1 = start[c], start[c + 1]
        for h in range(-1, n_off // 2):
            if h < 0:
                cc = c
            else:
                cc = 0
                for d in range(dim):
                    k = coords[d] + half[h, d]
                    if k < 0:
                        k += ncell[d]
                    elif k >= ncell[d]:
                        k -= ncell[d]
                    cc = cc * ncell[d] + k
            b1 = start[cc + 1]
            for a in range(a0, a1):
                b0 = a + 1 if h < 0 else start[cc]
                for b in range(b0, b1):
                    r2 = 0.0
                    for d in range(dim):
                        u = xs[a, d] - xs[b, d]
                        u -= box[d] * np.rint(u * inv[d])
                        r2 += u * u
                    if r2 <= cut2:
                        if count < cap:
                            i = members[a]
                            j = members[b]
                            if i < j:
                                pi_[count] = i
                                pj_[count] = j
                            else:
                                pi_[count] = j
                                pj_[count] = i
                        count += 1
    out = np.empty((cap, 2), np.int32)
    if count > cap:
        return out, count
    # sorted by (i, j): counting sort by i, then each droplet's partners (a few tens) in order
    first = _bucket_starts(pi_, count, n)
    put = first[:-1].copy()
    for k in range(count):
        i = pi_[k]
        out[put[i], 1] = pj_[k]
        put[i] += 1
    for i in range(n):
        for a in range(first[i], first[i + 1]):
            out[a, 0] = i
        for a in range(first[i] + 1, first[i + 1]):
            v = out[a, 1]
            b = a - 1
            while b >= first[i] and out[b, 1] > v:
                out[b + 1, 1] = out[b, 1]
                b -= 1
            out[b + 1, 1] = v
    return out, count
