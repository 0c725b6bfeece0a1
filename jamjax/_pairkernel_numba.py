"""numba half of ``_pairkernel``: the typed XLA FFI handler (imported only when it is used).

numba compiles each (dimension, equal radii) variant once per machine and keeps it in its on-disk
cache (``cache=True``; ``NUMBA_CACHE_DIR`` moves it).
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
from numba import carray, types
from numba.extending import intrinsic

__all__ = ["make_handler"]


@intrinsic
def ptr(typingctx, addr):
    """An int64 address as a void pointer (for ``carray``)."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.voidptr))
    return types.voidptr(types.int64), codegen


# XLA_FFI_CallFrame (xla/ffi/api/c_api.h, FFI API 0.x) read as int64 words on a 64-bit host:
# [1] extension_start, [4] stage (low 32 bits), [9] args.args, [14] rets.rets. An XLA_FFI_Buffer
# is [3] data, [5] dims. A metadata query (extension type 1) is answered with API version 0.3.
_EXT, _STAGE, _ARGS, _RETS = 1, 4, 9, 14
_DATA, _DIMS = 3, 5
_EXECUTE = 3
_API_MINOR = 3


@numba.njit(inline="always", error_model="numpy", cache=True)
def kernel(s, box, radii, alpha, unit, pairs, force, stats, n, m, dim, equal_radii):
    """The pair loop (``dim`` and ``equal_radii`` are the handler's constants, folded in when
    it is inlined there)."""
    force[:, :] = 0.0
    u = 0.0
    fsum = 0.0
    nc = 0
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    pi = math.pi
    for k in range(m):
        i = pairs[0, k]
        j = pairs[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        x0 = s[i, 0] - s[j, 0]
        x0 = (x0 - np.rint(x0)) * box[0]
        x1 = s[i, 1] - s[j, 1]
        x1 = (x1 - np.rint(x1)) * box[1]
        r2 = x0 * x0 + x1 * x1
        x2 = 0.0
        if dim == 3:
            x2 = s[i, 2] - s[j, 2]
            x2 = (x2 - np.rint(x2)) * box[2]
            r2 += x2 * x2
        if equal_radii:
            rt = radii[0]
            contact = 2.0 * rt
        else:
            ri = radii[i]
            rj = radii[j]
            contact = ri + rj
            rt = 2.0 * ri * rj / contact
        if not r2 < contact * contact:
            continue
        r = math.sqrt(r2)
        delta = contact - r
        if unit:
            f = pi * delta
        else:
            f = rt * math.exp(alpha * math.log(pi * (delta / rt)))
        if not f > 0.0:
            continue
        nc += 1
        fsum += f
        u += f * delta
        if r > 0.0:
            g = f / r
            f0 = g * x0
            f1 = g * x1
            force[i, 0] += f0
            force[j, 0] -= f0
            force[i, 1] += f1
            force[j, 1] -= f1
            v0 += f0 * x0
            v1 += f1 * x1
            if dim == 3:
                f2 = g * x2
                force[i, 2] += f2
                force[j, 2] -= f2
                v2 += f2 * x2
        else:   # coincident centres: pushed apart along +x, as in the JAX kernel
            force[i, 0] += f
            force[j, 0] -= f
    stats[0] = v0
    stats[1] = v1
    if dim == 3:
        stats[2] = v2
    stats[dim] = u / (alpha + 1.0)
    stats[dim + 1] = fsum
    stats[dim + 2] = nc


@functools.lru_cache(maxsize=None)
def make_handler(dim: int, equal_radii: bool):
    """The FFI handler for ``dim``-D float64 positions, equal radii (one R) or per-droplet radii."""
    f64, i64 = np.float64, np.int64

    @numba.cfunc(types.voidptr(types.voidptr), nopython=True, error_model="numpy", cache=True)
    def handler(frame):
        cf = carray(frame, (15,), dtype=i64)
        if cf[_EXT] != 0:
            ext = carray(ptr(cf[_EXT]), (4,), dtype=i64)
            if (ext[1] & 0xFFFFFFFF) == 1:          # XLA_FFI_Extension_Metadata
                md = carray(ptr(ext[3]), (6,), dtype=i64)
                md[1] = 32                          # api_version.struct_size
                md[2] = 0                           # api_version.extension_start
                md[3] = _API_MINOR << 32            # major 0, minor
                md[4] = 0                           # traits
                md[5] = 0                           # state_type_id: none
            return ptr(0)
        if (cf[_STAGE] & 0xFFFFFFFF) != _EXECUTE:
            return ptr(0)
        args = carray(ptr(cf[_ARGS]), (6,), dtype=i64)
        rets = carray(ptr(cf[_RETS]), (2,), dtype=i64)
        b_s = carray(ptr(args[0]), (6,), dtype=i64)
        b_p = carray(ptr(args[5]), (6,), dtype=i64)
        n = carray(ptr(b_s[_DIMS]), (2,), dtype=i64)[0]
        m = carray(ptr(b_p[_DIMS]), (2,), dtype=i64)[1]
        s = carray(ptr(b_s[_DATA]), (n, dim), dtype=f64)
        box = carray(ptr(carray(ptr(args[1]), (6,), dtype=i64)[_DATA]), (dim,), dtype=f64)
        radii = carray(ptr(carray(ptr(args[2]), (6,), dtype=i64)[_DATA]),
                       (1 if equal_radii else n,), dtype=f64)
        alpha = carray(ptr(carray(ptr(args[3]), (6,), dtype=i64)[_DATA]), (1,), dtype=f64)[0]
        unit = carray(ptr(carray(ptr(args[4]), (6,), dtype=i64)[_DATA]), (1,), dtype=np.bool_)[0]
        pairs = carray(ptr(b_p[_DATA]), (2, m), dtype=np.int32)
        force = carray(ptr(carray(ptr(rets[0]), (6,), dtype=i64)[_DATA]), (n, dim), dtype=f64)
        stats = carray(ptr(carray(ptr(rets[1]), (6,), dtype=i64)[_DATA]), (dim + 3,), dtype=f64)
        kernel(s, box, radii, alpha, unit, pairs, force, stats, n, m, dim, equal_radii)
        return ptr(0)

    return handler


@numba.njit(cache=True, error_model="numpy")
def cell_pairs(x, box, cutoff, ncell, cap):
    """Pairs i < j of positions ``x`` (N, d) in the periodic box ``box`` (d,) closer than
    ``cutoff``, from a cell list of ``ncell`` (d,) cells per side (each ≥ 3 and at least
    ``cutoff`` wide), sorted by (i, j). Returns (pairs (P, 2) int32, P); P > cap means the
    output did not fit (call again with cap ≥ P)."""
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
    # droplets grouped by cell (counting sort)
    start = np.zeros(ncell_total + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(ncell_total):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[cell[i]]] = i
        fill[cell[i]] += 1
    xs = np.empty((n, dim), x.dtype)        # positions in cell order: contiguous per cell
    for m in range(n):
        for d in range(dim):
            xs[m, d] = x[members[m], d]
    inv = np.empty(dim, x.dtype)
    for d in range(dim):
        inv[d] = 1.0 / box[d]
    out = np.empty((cap, 2), np.int32)
    buf = np.empty(64, np.int64)
    cut2 = cutoff * cutoff
    count = 0
    coords = np.empty(dim, np.int64)
    for i in range(n):
        c = cell[i]
        for d in range(dim - 1, -1, -1):
            coords[d] = c % ncell[d]
            c //= ncell[d]
        nb = 0
        n_off = 3 ** dim
        for o in range(n_off):
            q = o
            cc = 0
            for d in range(dim):
                k = coords[d] + (q % 3) - 1
                q //= 3
                if k < 0:
                    k += ncell[d]
                elif k >= ncell[d]:
                    k -= ncell[d]
                cc = cc * ncell[d] + k
            for m in range(start[cc], start[cc + 1]):
                j = members[m]
                if j <= i:
                    continue
                r2 = 0.0
                for d in range(dim):
                    u = x[i, d] - xs[m, d]
                    u -= box[d] * np.rint(u * inv[d])
                    r2 += u * u
                if r2 <= cut2:
                    if nb == buf.shape[0]:
                        grown = np.empty(2 * nb, np.int64)
                        grown[:nb] = buf
                        buf = grown
                    buf[nb] = j
                    nb += 1
        # insertion sort of this droplet's partners (a few tens)
        for a in range(1, nb):
            v = buf[a]
            b = a - 1
            while b >= 0 and buf[b] > v:
                buf[b + 1] = buf[b]
                b -= 1
            buf[b + 1] = v
        for a in range(nb):
            if count < cap:
                out[count, 0] = i
                out[count, 1] = buf[a]
            count += 1
    return out, count
