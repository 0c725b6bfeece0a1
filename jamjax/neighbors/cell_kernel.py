"""The host cell list, compiled by numba (``cells.periodic_pairs`` uses it; imported only there,
so that importing jamjax does not import numba): ``cell_pairs`` on one thread,
``cell_pairs_threaded`` by chunks of cells on numba's threads — the same pairs in the same order
(a set of pairs, sorted by (i, j), whatever order they were found in)."""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["cell_pairs", "cell_pairs_threaded"]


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


@numba.njit(inline="always", error_model="numpy", cache=True, nogil=True)
def _cells(x, box, ncell):
    """The cell list: (cells, start (cells + 1,), members (N,) in cell order, xs (N, d) their
    positions, contiguous per cell, half (3^d // 2, d) the forward half of the 3^d stencil
    (offsets after 0 in lexicographic order), 1 / box)."""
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
    xs = np.empty((n, dim), x.dtype)
    for m in range(n):
        for d in range(dim):
            xs[m, d] = x[members[m], d]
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
    return ncell_total, start, members, xs, half, inv


@numba.njit(inline="always", error_model="numpy", cache=True, nogil=True)
def _cell_search(c, ncell, start, members, xs, half, box, inv, cut2, pi_, pj_, off, count, cap,
                 coords):
    """The pairs of cell ``c`` with itself and with the cells of its forward half-stencil, as
    (smaller, larger label) at ``pi_``/``pj_``[off + count …] while count < cap; returns the
    new count (which may pass cap: then the pairs past it were not written)."""
    dim = xs.shape[1]
    q = c
    for d in range(dim - 1, -1, -1):
        coords[d] = q % ncell[d]
        q //= ncell[d]
    a0, a1 = start[c], start[c + 1]
    for h in range(-1, half.shape[0]):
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
                            pi_[off + count] = i
                            pj_[off + count] = j
                        else:
                            pi_[off + count] = j
                            pj_[off + count] = i
                    count += 1
    return count


@numba.njit(inline="always", error_model="numpy", cache=True, nogil=True)
def _partners_in_order(out, first, i0, i1):
    """Rows first[i] … first[i + 1] − 1 of ``out`` for i in [i0, i1): the label i, and its
    partners (a few tens) put in increasing order by insertion."""
    for i in range(i0, i1):
        for a in range(first[i], first[i + 1]):
            out[a, 0] = i
        for a in range(first[i] + 1, first[i + 1]):
            v = out[a, 1]
            b = a - 1
            while b >= first[i] and out[b, 1] > v:
                out[b + 1, 1] = out[b, 1]
                b -= 1
            out[b + 1, 1] = v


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
    ncell_total, start, members, xs, half, inv = _cells(x, box, ncell)
    cut2 = cutoff * cutoff
    pi_ = np.empty(cap, np.int32)   # found pairs (smaller, larger label)
    pj_ = np.empty(cap, np.int32)
    coords = np.empty(dim, np.int64)
    count = 0
    for c in range(ncell_total):
        count = _cell_search(c, ncell, start, members, xs, half, box, inv, cut2, pi_, pj_, 0,
                             count, cap, coords)
    out = np.empty((cap, 2), np.int32)
    if count > cap:
        return out, count
    first = _bucket_starts(pi_, count, n)
    put = first[:-1].copy()
    for k in range(count):
        i = pi_[k]
        out[put[i], 1] = pj_[k]
        put[i] += 1
    _partners_in_order(out, first, 0, n)
    return out, count


@numba.njit(parallel=True, error_model="numpy", cache=True, nogil=True)
def cell_pairs_threaded(x, box, cutoff, ncell, caps):
    """``cell_pairs`` in ``len(caps)`` chunks on numba's threads, the same (P, 2) pairs: chunk
    k searches a run of cells holding about N / chunks droplets into its own ``caps[k]`` rows,
    then each chunk of labels sorts its pairs by (i, j). Returns (pairs, counts (chunks,));
    a count over its cap means the output did not fit (call again with caps ≥ counts)."""
    n, dim = x.shape
    chunks = caps.shape[0]
    ncell_total, start, members, xs, half, inv = _cells(x, box, ncell)
    cut2 = cutoff * cutoff
    cb = np.empty(chunks + 1, np.int64)     # chunk k: cells cb[k] … cb[k + 1] − 1
    c = 0
    for k in range(chunks):
        while c < ncell_total and start[c] < k * n // chunks:
            c += 1
        cb[k] = c
    cb[chunks] = ncell_total
    off = np.zeros(chunks + 1, np.int64)
    for k in range(chunks):
        off[k + 1] = off[k] + caps[k]
    pi_ = np.empty(off[chunks], np.int32)
    pj_ = np.empty(off[chunks], np.int32)
    counts = np.zeros(chunks, np.int64)
    for k in numba.prange(chunks):
        coords = np.empty(dim, np.int64)
        m = 0
        for c in range(cb[k], cb[k + 1]):
            m = _cell_search(c, ncell, start, members, xs, half, box, inv, cut2, pi_, pj_,
                             off[k], m, caps[k], coords)
        counts[k] = m
    total = 0
    for k in range(chunks):
        if counts[k] > caps[k]:
            return np.empty((0, 2), np.int32), counts
        total += counts[k]
    first = np.zeros(n + 1, np.int64)       # a counting sort on i, as cell_pairs'
    for k in range(chunks):
        for e in range(off[k], off[k] + counts[k]):
            first[pi_[e] + 1] += 1
    for i in range(n):
        first[i + 1] += first[i]
    out = np.empty((total, 2), np.int32)
    for t in numba.prange(chunks):          # labels [t N / chunks, (t + 1) N / chunks)
        i0, i1 = t * n // chunks, (t + 1) * n // chunks
        put = first[i0:i1].copy()
        for k in range(chunks):
            for e in range(off[k], off[k] + counts[k]):
                i = pi_[e]
                if i0 <= i < i1:
                    out[put[i - i0], 1] = pj_[e]
                    put[i - i0] += 1
        _partners_in_order(out, first, i0, i1)
    return out, counts
