"""The numba engine's threaded kernels (``run.threads`` > 1): ``fire_run_threaded``,
``refresh_threaded``, ``threaded_work`` and ``prune_threaded``, the same steps, forces and lists
as ``kernels``' serial ``fire_run``, ``refresh`` and ``prune``, to the bit, on any number of
numba's threads.

The droplets are cut into chunks of consecutive labels (whole blocks of the sums, below) and
the pair list, sorted by its first index with i < j (``prune``'s order), into the pairs of each
chunk's droplets; a chunk is handled by one of numba's threads (``numba.prange`` over chunks:
each chunk writes only its own droplets' rows, its own blocks' sums and its own entry of the
per-chunk arrays). Two parallel launches a step, the update and then the forces, with only
sums over blocks between them.
  * Each droplet's force is summed in list order, as ``pair_forces`` sums it: its chunk first
    adds the pairs (i, m) that reach it from earlier chunks ("crossing" pairs, which all
    precede its own pairs in the list; the chunk of i computes the same pair too, to the bit),
    then goes through its own pairs in order.
  * The virial, Σ f and Σ f δ over pairs, and FIRE's F·v, v·v, F·F over droplets, are summed
    per block of ``iprm[I_BLOCK]`` droplets (a pair in its first droplet's block) by the
    block's chunk, and the blocks' sums added in turn: the serial kernels' order with
    ``I_BLOCK`` set, which the engine sets from ``THREADS_MIN_N`` droplets on any thread count.
  * max |F|² and the largest displacement: per chunk, then over chunks (a maximum).

They compile in ``kernels``' FIRE steps and contact force and ``list_kernels``' helpers; numba's
cache is keyed by each file, so after editing either (or what they compile in) in a development
checkout, touch this file too.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernels import (I_BLOCK, I_BUDGET, I_COLUMN, I_LAW, I_UNIT, P_ALPHA, P_BOND, P_HEIGHT,
                      P_MAX_STEP, RUNNING, S_STATUS, S_STEP, _aux, _box_terms, _contact_force,
                      _empty_slot, _fire_box, _fire_end, _fire_save, _fire_state,
                      _move_droplet, _pair_stats, _refresh_box, _separation, _status, _worse,
                      column_terms, scaled_rows)
from .list_kernels import _list_pair, _within

__all__ = ["fire_run_threaded", "refresh_threaded", "threaded_work", "prune_threaded"]

_pjit = numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
CROSS_COST = 2.0    # a crossing pair's cost in a chunk's bounds, in listed pairs (``_chunking``)


def prune_threaded(s, box, radii, outer, skin, chunks):
    """``prune`` by chunks of the outer list on numba's threads: the same pairs and periodic
    images, to the bit, as arrays of exactly the kept pairs, (2, P) int32 and (d, P)."""
    n, dim = s.shape
    keep = np.empty(outer.shape[1], np.uint8)
    counts = np.zeros(max(1, chunks), np.int64)
    _prune_marks(s, box, radii, outer, skin, keep, counts)
    start = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts, out=start[1:])
    idx = np.empty((2, int(start[-1])), np.int32)
    shift = np.empty((dim, int(start[-1])))
    _prune_fill(s, outer, keep, start, idx, shift)
    return idx, shift


@_pjit
def _prune_marks(s, box, radii, outer, skin, keep, counts):
    """Which outer pairs ``prune`` keeps, by chunk; each chunk's count."""
    n, dim = s.shape
    equal = radii.ndim == 0
    r_eq = radii[()] if equal else 0.0
    chunks = counts.shape[0]
    for c in numba.prange(chunks):
        lo, hi = c * outer.shape[1] // chunks, (c + 1) * outer.shape[1] // chunks
        m = 0
        for k in range(lo, hi):
            i = outer[0, k]
            j = outer[1, k]
            keep[k] = (not _empty_slot(i, j, n)) and _within(s, box, radii, equal, r_eq, i, j,
                                                             skin, dim)
            m += keep[k]
        counts[c] = m


@_pjit
def _prune_fill(s, outer, keep, start, idx, shift):
    """The kept pairs of each chunk into the list from the chunk's first slot ``start[c]``."""
    dim = s.shape[1]
    chunks = start.shape[0] - 1
    for c in numba.prange(chunks):
        lo, hi = c * outer.shape[1] // chunks, (c + 1) * outer.shape[1] // chunks
        slot = start[c]
        for k in range(lo, hi):
            if keep[k]:
                _list_pair(s, outer[0, k], outer[1, k], slot, idx, shift, dim)
                slot += 1



def threaded_work(pairs: np.ndarray, n: int, chunks: int, block: int,
                  old: tuple | None = None, cross_cost: float = CROSS_COST) -> tuple | None:
    """``fire_run``'s ``work`` for the threaded passes over the listed ``pairs`` (2, P), or
    None where the list is not in ``prune``'s order (every slot a pair i < j, sorted by i):
    chunk bounds in droplets (multiples of ``block``, the sums' blocks: ``kernels.I_BLOCK``)
    and in pairs, which pairs cross chunks, the crossing pairs per droplet j, the blocks' sums
    (pairs: virial terms, Σ f, Σ f δ; droplets: F·v, v·v, F·F; ``old``'s reused where the
    same size), per-chunk contact counts and maxima."""
    if block < 1:
        raise ValueError(f"the threaded passes sum in blocks of >= 1 droplets, not {block}")
    p = pairs.shape[1]
    blocks = -(-n // block)
    chunks = max(1, min(chunks, blocks))
    lo = np.empty(chunks + 1, np.int64)
    klo = np.empty(chunks + 1, np.int64)
    cross = np.empty(p, np.uint8)
    jlo = np.empty(n + 1, np.int64)
    count = _chunking(pairs, n, block, lo, klo, cross, jlo, float(cross_cost))
    if count < 0:
        return None
    by_j = np.empty(count, np.int64)
    _crossing_by_j(pairs, cross, jlo, by_j)
    same = old is not None and old[5].shape == (blocks, 5)
    psum = old[5] if same else np.zeros((blocks, 5))
    dsum = old[6] if same else np.zeros((blocks, 3))
    return (lo, klo, cross, by_j, jlo, psum, dsum, np.zeros(chunks, np.int64), np.zeros(chunks))


@numba.njit(cache=True, nogil=True)
def _chunking(pairs, n, block, lo, klo, cross, jlo, cross_cost):
    """``threaded_work``'s chunks: droplet bounds ``lo``, multiples of ``block``, that split the
    pairs' cost about evenly (a chunk's pairs are those of its first droplets, ``klo``; a pair
    that reaches a chunk from an earlier one costs it ``cross_cost`` listed pairs: it is read
    by index, and the chunk of its first droplet computes it too), which pairs cross chunks,
    and the start of each droplet j's crossing pairs in ``jlo``; returns the number of crossing
    pairs, or −1 where the list is not in ``prune``'s order."""
    p = pairs.shape[1]
    chunks = lo.shape[0] - 1
    for k in range(p):
        i, j = pairs[0, k], pairs[1, k]
        if not (0 <= i < j < n) or (k > 0 and i < pairs[0, k - 1]):
            return -1
    lo[0] = 0
    lo[chunks] = n
    for c in range(1, chunks):
        at = pairs[0, c * p // chunks] if p else c * n // chunks
        lo[c] = max(lo[c - 1], (at // block) * block)
    if chunks > 1 and p:
        # the bounds again, by cost: a droplet's own pairs, and ``cross_cost`` for each pair that
        # reaches it from an earlier chunk (read by index; the chunk of i computes it too)
        cost = np.zeros(n)
        c = 0
        for k in range(p):
            i, j = pairs[0, k], pairs[1, k]
            cost[i] += 1.0
            while i >= lo[c + 1]:
                c += 1
            if j >= lo[c + 1]:
                cost[j] += cross_cost
        total = 0.0
        for m in range(n):
            total += cost[m]
        c, run = 1, 0.0
        for m in range(n):
            run += cost[m]
            while c < chunks and run >= c * total / chunks:
                lo[c] = max(lo[c - 1], ((m + 1) // block) * block)
                c += 1
        while c < chunks:
            lo[c] = n
            c += 1
    k = 0
    for c in range(chunks + 1):
        while k < p and pairs[0, k] < lo[c]:
            k += 1
        klo[c] = k
    jlo[:] = 0
    count = 0
    c = 0
    for k in range(p):
        while k >= klo[c + 1]:
            c += 1
        cross[k] = pairs[1, k] >= lo[c + 1]
        if cross[k]:
            jlo[pairs[1, k] + 1] += 1
            count += 1
    for m in range(n):
        jlo[m + 1] += jlo[m]
    return count


@numba.njit(cache=True, nogil=True)
def _crossing_by_j(pairs, cross, jlo, by_j):
    """The crossing pairs by droplet j, each droplet's in list order."""
    fill = jlo[:-1].copy()
    for k in range(pairs.shape[1]):
        if cross[k]:
            j = pairs[1, k]
            by_j[fill[j]] = k
            fill[j] += 1


@numba.njit(inline="always", cache=True, error_model="numpy")
def _chunk_max(cmax):
    m = 0.0
    for c in range(cmax.shape[0]):
        m = _worse(m, cmax[c])
    return m


@numba.njit(inline="always", cache=True, error_model="numpy")
def _pair_vector(k, s, pairs, shift, listed, dim, l0, l1, l2, radii, equal, r_eq, alpha, unit,
                 soft):
    """Pair ``k``'s (f, δ, f_ij, x_ij) as ``pair_forces`` computes them; f = 0 when the two do
    not touch (then f_ij = 0), x_ij = 0 for coincident centres (pushed apart along +x)."""
    i = np.uint64(pairs[0, k])
    j = np.uint64(pairs[1, k])
    x0, x1, x2, r2, contact, rt = _separation(s, i, j, k, shift, listed, dim, l0, l1, l2,
                                              radii, equal, r_eq)
    if not r2 < contact * contact:     # (the crossing pairs of ``_chunk_pairs``)
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r = math.sqrt(r2)
    delta = contact - r
    f = _contact_force(delta, contact, rt, alpha, unit, soft)
    if not f > 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if not r > 0.0:
        return f, delta, f, 0.0, 0.0, 0.0, 0.0, 0.0
    g = f / r
    return f, delta, g * x0, g * x1, g * x2, x0, x1, x2


@numba.njit(cache=True, nogil=True, error_model="numpy")    # called, not inlined, in the prange
def _chunk_forces(c, s, v, radii, eq, alpha, unit, soft, pairs, shift, lo, klo, cross, by_j, jlo,
                  block, psum, dsum, raw, fpos, q0, q1, q2, counts, cmax, scale, dims, l0, l1,
                  l2):
    """Chunk ``c``'s droplet forces into ``raw``: the crossing pairs that reach them from
    earlier chunks, then its own pairs in list order (section comment); the sums of its
    blocks' pairs (Σ f_ij,a x_ij,a, Σ f, Σ f δ) into their rows of ``psum``, its contacts into
    ``counts[c]``; with ``scale``, also the generalised forces F L/L_ref into ``fpos``, its
    blocks' F·v, v·v, F·F into ``dsum`` and its largest |F|² into ``cmax[c]``. ``radii``
    (N,), or (1,) with ``eq`` = (0,) for equal droplets (a prange hands 0-d arrays on as
    numbers)."""
    dim = len(dims)
    equal = len(eq) == 1
    listed = shift.ndim == 2
    r_eq = radii[0] if equal else 0.0
    for m in range(np.uint64(lo[c]), np.uint64(lo[c + 1])):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for e in range(np.uint64(jlo[m]), np.uint64(jlo[m + 1])):
            k = np.uint64(by_j[e])
            f, delta, f0, f1, f2, x0, x1, x2 = _pair_vector(
                k, s, pairs, shift, listed, dim, l0, l1, l2, radii, equal, r_eq, alpha,
                unit, soft)
            if f > 0.0:
                a0 -= f0
                a1 -= f1
                a2 -= f2
        raw[m, 0] = a0
        raw[m, 1] = a1
        if dim == 3:
            raw[m, 2] = a2
    for b in range(lo[c] // block, -(-lo[c + 1] // block)):
        for a in range(5):
            psum[b, a] = 0.0
    width = np.uint64(block)
    edge = np.uint64(lo[c])     # the current block's end (``kernels.pair_forces``)
    cur = np.uint64(0)
    v0 = v1 = v2 = fsum = fdsum = 0.0
    nc = 0
    for k in range(np.uint64(klo[c]), np.uint64(klo[c + 1])):
        i = np.uint64(pairs[0, k])
        j = np.uint64(pairs[1, k])
        if i >= edge:
            if edge > lo[c]:
                _block_sums(psum, cur, v0, v1, v2, fsum, fdsum)
            v0 = v1 = v2 = fsum = fdsum = 0.0
            cur = i // width
            edge = (cur + np.uint64(1)) * width
        x0, x1, x2, r2, contact, rt = _separation(s, i, j, k, shift, listed, dim, l0, l1,
                                                  l2, radii, equal, r_eq)
        if not r2 < contact * contact:
            continue
        r = math.sqrt(r2)
        delta = contact - r
        f = _contact_force(delta, contact, rt, alpha, unit, soft)
        if not f > 0.0:
            continue
        nc += 1
        fsum += f
        fdsum += f * delta
        if r > 0.0:
            g = f / r
            f0 = g * x0
            f1 = g * x1
            raw[i, 0] += f0
            raw[i, 1] += f1
            v0 += f0 * x0
            v1 += f1 * x1
            if not cross[k]:
                raw[j, 0] -= f0
                raw[j, 1] -= f1
            if dim == 3:
                f2 = g * x2
                raw[i, 2] += f2
                if not cross[k]:
                    raw[j, 2] -= f2
                v2 += f2 * x2
        else:       # coincident centres: pushed apart along +x
            raw[i, 0] += f
            if not cross[k]:
                raw[j, 0] -= f
    if klo[c + 1] > klo[c]:
        _block_sums(psum, cur, v0, v1, v2, fsum, fdsum)
    counts[c] = nc
    if scale:
        cmax[c] = _chunk_rows(raw, fpos, v, lo[c], lo[c + 1], block, dsum, q0, q1, q2, dim)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _block_sums(psum, b, v0, v1, v2, fsum, fdsum):
    psum[b, 0] = v0
    psum[b, 1] = v1
    psum[b, 2] = v2
    psum[b, 3] = fsum
    psum[b, 4] = fdsum


@numba.njit(inline="always", cache=True, error_model="numpy")
def _chunk_rows(raw, fpos, v, lo, hi, block, dsum, q0, q1, q2, dim):
    """Rows [lo, hi) (whole blocks, but the last) of F L/L_ref into ``fpos``, each block's
    F·v, v·v, F·F into ``dsum`` (``kernels._force_pass``' blocks); returns the largest |F|²."""
    m = 0.0
    for b0 in range(lo, hi, block):
        fv, vv, ff, m = scaled_rows(raw, fpos, v, b0, min(b0 + block, hi), q0, q1, q2, dim,
                                    0.0, 0.0, 0.0, m)
        b = b0 // block
        dsum[b, 0] = fv
        dsum[b, 1] = vv
        dsum[b, 2] = ff
    return m


@numba.njit(inline="always", cache=True, error_model="numpy")
def _pair_sums(psum, counts, stats, alpha, dim):
    """The virial, U and Σ f of ``pair_forces`` from the blocks' sums, added in turn."""
    v0 = v1 = v2 = fsum = fdsum = 0.0
    for b in range(psum.shape[0]):
        v0 += psum[b, 0]
        v1 += psum[b, 1]
        v2 += psum[b, 2]
        fsum += psum[b, 3]
        fdsum += psum[b, 4]
    nc = 0
    for c in range(counts.shape[0]):
        nc += counts[c]
    _pair_stats(stats, v0, v1, v2, fdsum, fsum, nc, alpha, dim)


@_pjit
def fire_run_threaded(x, v, fpos, bdof, fs, st, s, raw, stats, box, box_ref, ref_s, ref_box,
                      radii, prm, iprm, pairs, shift, dims, work, radii1, eq):
    """``fire_run`` on numba's threads (section comment): the same steps, to the bit, with
    ``threaded_work``'s ``work`` for the list ``pairs``; ``radii1``, ``eq``: the radii as
    ``_chunk_forces`` takes them. Two parallel launches a step: the update, then the forces (a
    column's walls and weights: a third)."""
    lo, cmax = work[0], work[8]
    chunks = cmax.shape[0]
    dim = len(dims)
    max_step = prm[P_MAX_STEP]
    free2 = (0.99 * max_step) ** 2
    r0, r1, r2 = box_ref[0], box_ref[1], box_ref[dim - 1]
    dt, a_mix, n_pos, step, status, mass, fv, vv, ff = _fire_state(fs, st, box_ref, prm, dims)
    taken, complete = 0, 1
    while taken < iprm[I_BUDGET] and status == RUNNING:
        dt, a_mix, n_pos, c_v, c_f, back = _fire_box(fv, vv, ff, dt, a_mix, n_pos, step, prm,
                                                     iprm, bdof, box_ref, mass, box, dims)
        l0, l1, l2 = box[0], box[1], box[dim - 1]
        for c in numba.prange(chunks):          # the update (``_move``)
            m2c = 0.0
            for i in range(lo[c], lo[c + 1]):
                m2c = _worse(m2c, _move_droplet(i, x, v, fpos, s, ref_s, r0, r1, r2, l0, l1, l2,
                                                c_v, c_f, dt, back, max_step, free2, dim))
            cmax[c] = m2c
        m2 = _chunk_max(cmax)
        fv, vv, ff = _force_pass_threaded(v, fpos, bdof, fs, s, raw, stats, box, box_ref, radii,
                                          prm, iprm, pairs, shift, mass, dims, work, radii1, eq)
        step, taken, status, complete = _fire_end(fs, step, taken, status, m2, box, ref_box, prm,
                                                  iprm, dims)
        if not complete:
            break
    _fire_save(fs, st, dt, a_mix, n_pos, step, status, taken, complete)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _force_pass_threaded(v, fpos, bdof, fs, s, raw, stats, box, box_ref, radii, prm, iprm,
                         pairs, shift, mass, dims, work, radii1, eq):
    """``kernels._force_pass`` by chunks: one parallel launch (a column's walls and weights: a
    second), the blocks' sums added in turn; returns FIRE's F·v, v·v, F·F."""
    lo, klo, cross, by_j, jlo, psum, dsum, counts, cmax = work
    chunks = counts.shape[0]
    dim = len(dims)
    block = iprm[I_BLOCK]
    alpha = prm[P_ALPHA]
    unit = iprm[I_UNIT] != 0
    column = iprm[I_COLUMN] != 0
    soft = iprm[I_LAW] != 0
    l0, l1, l2 = box[0], box[1], box[dim - 1]
    q0, q1, q2 = l0 / box_ref[0], l1 / box_ref[1], l2 / box_ref[dim - 1]
    for c in numba.prange(chunks):
        _chunk_forces(c, s, v, radii1, eq, alpha, unit, soft, pairs, shift, lo, klo, cross,
                      by_j, jlo, block, psum, dsum, raw, fpos, q0, q1, q2, counts, cmax,
                      not column, dims, l0, l1, l2)
    _pair_sums(psum, counts, stats, alpha, dim)
    if column:
        column_terms(s, box, radii, alpha, unit, prm[P_HEIGHT], prm[P_BOND], raw, stats, dims)
        for c in numba.prange(chunks):
            cmax[c] = _chunk_rows(raw, fpos, v, lo[c], lo[c + 1], block, dsum, q0, q1, q2, dim)
    wsum, volume, fv, vv, ff = _box_terms(bdof, stats, box, prm, iprm, mass, dim)
    for b in range(dsum.shape[0]):          # FIRE's products: the blocks' in turn
        fv += dsum[b, 0]
        vv += dsum[b, 1]
        ff += dsum[b, 2]
    _aux(fs, stats, wsum, volume, _chunk_max(cmax), fv, vv, ff, dim)
    return fv, vv, ff


@_pjit
def refresh_threaded(x, v, fpos, bdof, fs, st, s, raw, stats, box, box_ref, radii, prm, iprm,
                     pairs, shift, dims, work, radii1, eq):
    """``kernels.refresh`` with ``fire_run_threaded``'s force pass: the same numbers, to the
    bit."""
    dim = len(dims)
    mass = _refresh_box(bdof, box_ref, prm, iprm, box, dims)
    lo = work[0]
    for c in numba.prange(lo.shape[0] - 1):
        for i in range(lo[c], lo[c + 1]):
            for a in range(dim):
                s[i, a] = x[i, a] / box_ref[a]
    _force_pass_threaded(v, fpos, bdof, fs, s, raw, stats, box, box_ref, radii, prm, iprm, pairs,
                         shift, mass, dims, work, radii1, eq)
    st[S_STATUS] = _status(fs, st[S_STEP], st[S_STATUS], prm, iprm)
