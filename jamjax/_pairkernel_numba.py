"""numba half of ``_pairkernel``: the typed XLA FFI handlers — the pair kernel, the fused FIRE
inner loop, the inner-list pruning — (imported only when they are used). The host cell list is
in ``_celllist``.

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

from . import _numbacache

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


@numba.njit(inline="always", cache=True)
def _executing(cf):
    """False for a call frame the handler only answers: a metadata query (extension type 1,
    answered with API version 0.3, no traits, no state) or a stage other than execute."""
    if cf[_EXT] != 0:
        ext = carray(ptr(cf[_EXT]), (4,), dtype=np.int64)
        if (ext[1] & 0xFFFFFFFF) == 1:          # XLA_FFI_Extension_Metadata
            md = carray(ptr(ext[3]), (6,), dtype=np.int64)
            md[1] = 32                          # api_version.struct_size
            md[2] = 0                           # api_version.extension_start
            md[3] = _API_MINOR << 32            # major 0, minor
            md[4] = 0                           # traits
            md[5] = 0                           # state_type_id: none
        return False
    return (cf[_STAGE] & 0xFFFFFFFF) == _EXECUTE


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

    @_numbacache.cfunc(types.voidptr(types.voidptr), nopython=True, error_model="numpy")
    def handler(frame):
        cf = carray(frame, (15,), dtype=i64)
        if not _executing(cf):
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


# ------------------------------------------------------------------ FIRE inner loop

# float parameters (``fire_params``) and int32 parameters of the fused inner loop, by index
(P_PRESSURE, P_ALPHA, P_TOL, P_DT_MAX, P_FORCE_TOL, P_PRESSURE_TOL, P_SKIN, P_CONTACT_MAX,
 P_BOX_MASS, P_MAX_STEP, P_MAX_BOX_STEP, P_F_INC, P_F_DEC, P_A_START, P_F_A, P_DT_MIN_FRACTION,
 P_UNJAMMED, N_FLOAT_PARAMS) = range(18)
(I_MAX_STEPS, I_BUDGET, I_UNIT, I_DENSE, I_N_DELAY, N_INT_PARAMS) = range(6)
RUNNING, CONVERGED, DIVERGED, STEP_CAP = 0, 1, 2, 3


@numba.njit(inline="always", cache=True)
def _data(buffers, k):
    """The data pointer of the k-th XLA_FFI_Buffer of an argument or result array."""
    return ptr(carray(ptr(buffers[k]), (6,), dtype=np.int64)[_DATA])


@numba.njit(inline="always", cache=True)
def _box_products(fb, vb, n_box):
    """F·v, v·v, F·F of the box coordinates (the first terms of FIRE's scalar products)."""
    fv = 0.0
    vv = 0.0
    ff = 0.0
    for c in range(n_box):
        fv += fb[c] * vb[c]
        vv += vb[c] * vb[c]
        ff += fb[c] * fb[c]
    return fv, vv, ff


@numba.njit(inline="always", error_model="numpy", cache=True)
def fire_loop(x, v, fpos, xb, vb, fb, fs, st, s, raw, stats, box, box_ref, ref_s, ref_box, radii,
              prm, iprm, pairs, n, m, dim, equal_radii, n_box):
    """Up to ``iprm[I_BUDGET]`` FIRE 2.0 steps of one replica (``_fire.fire_step`` with
    ``_minimize.Problem``'s force function, step limit and status), in place, stopping when the
    replica stops or its inner list stops being complete (``PairSearch.is_complete``).
    ``fs`` = (dt, a, Aux...), ``st`` = (n_pos, step, status, steps taken, complete).

    Two passes over the droplets a step besides the pair kernel: the update (mixed Euler step and
    clip, fractional positions, the list's margin) and the force pass (generalised forces, the
    largest force, and the next step's F·v, |v|², |F|²). The box coordinates move first: they do
    not depend on the positions."""
    dt = fs[0]
    a_mix = fs[1]
    n_pos = st[0]
    step = st[1]
    status = st[2]
    taken = 0
    complete = 1
    unit = iprm[I_UNIT] != 0
    vref = 1.0
    for a in range(dim):
        vref *= box_ref[a]
    mass = math.sqrt(prm[P_BOX_MASS] * vref)
    dt_max = prm[P_DT_MAX]
    n_delay = iprm[I_N_DELAY]
    max_step = prm[P_MAX_STEP]
    free2 = (0.99 * max_step) ** 2      # a droplet moving less is not clipped (scale exactly 1)
    # the scalar products of the state at entry (then: accumulated in each step's force pass),
    # box leaf first (as jax's tree order)
    fv, vv, ff = _box_products(fb, vb, n_box)
    for i in range(n):
        for a in range(dim):
            f = fpos[i, a]
            u = v[i, a]
            fv += f * u
            vv += u * u
            ff += f * f
    while taken < iprm[I_BUDGET] and status == RUNNING:
        # (1) power: time step and mixing
        uphill = fv <= 0.0
        past_delay = step >= n_delay
        if uphill:
            n_pos = 0
        else:
            n_pos += 1
        grow = (not uphill) and n_pos > n_delay
        shrink = uphill and past_delay
        if grow:
            dt = min(dt * prm[P_F_INC], dt_max)
            a_mix = a_mix * prm[P_F_A]
        elif shrink:
            dt = max(dt * prm[P_F_DEC], dt_max * prm[P_DT_MIN_FRACTION])
            a_mix = prm[P_A_START]
        keep = 0.0 if uphill else 1.0
        v1 = math.sqrt(max(keep * vv + 2.0 * dt * keep * fv + dt * dt * ff, 0.0))
        if ff > 0.0:
            mix = a_mix * v1 / math.sqrt(ff)
        else:
            mix = 0.0
        c_v = (1.0 - a_mix) * keep
        c_f = (1.0 - a_mix) * dt + mix
        back = -0.5 * dt if uphill else 0.0
        # (2) the box coordinates, the new box
        for c in range(n_box):
            vo = vb[c]
            vn = c_v * vo + c_f * fb[c]
            d_box = abs(dt * vn) / mass
            scale = min(1.0, prm[P_MAX_BOX_STEP] / max(d_box, 1e-300))
            xb[c] = xb[c] + back * vo + scale * dt * vn
            vb[c] = scale * vn
        for a in range(dim):
            if n_box == 0:
                box[a] = box_ref[a]
            elif n_box == 1:
                box[a] = box_ref[a] * math.exp(xb[0] / mass)
            else:
                box[a] = box_ref[a] * math.exp(xb[a] / mass)
        # (3) the droplets: mixed Euler step, each droplet's displacement clipped; fractional
        # positions; the largest displacement since the list was built (PairSearch.margin)
        m2 = 0.0
        for i in range(n):
            d2 = 0.0
            for a in range(dim):
                vn = c_v * v[i, a] + c_f * fpos[i, a]
                d2 += (dt * vn) * (dt * vn)
            if d2 < free2:
                scale = 1.0
            else:
                scale = min(1.0, max_step / max(math.sqrt(d2), 1e-300))
            dm2 = 0.0
            for a in range(dim):
                vo = v[i, a]
                vn = c_v * vo + c_f * fpos[i, a]
                xi = x[i, a] + back * vo + scale * dt * vn
                x[i, a] = xi
                v[i, a] = scale * vn
                si = xi / box_ref[a]
                s[i, a] = si
                ds = si - ref_s[i, a]
                ds = (ds - np.rint(ds)) * box[a]
                dm2 += ds * ds
            if dm2 > m2 or dm2 != dm2:
                m2 = dm2
        # (4) forces (Problem.force_fn)
        kernel(s, box, radii, prm[P_ALPHA], unit, pairs, raw, stats, n, m, dim, equal_radii)
        volume = 1.0
        wsum = 0.0
        for a in range(dim):
            volume *= box[a]
            wsum += stats[a]
        if n_box == 1:
            fb[0] = (wsum - dim * prm[P_PRESSURE] * volume) / mass
        elif n_box == dim:
            for a in range(dim):
                fb[a] = (stats[a] - prm[P_PRESSURE] * volume) / mass
        fv, vv, ff = _box_products(fb, vb, n_box)
        max2 = 0.0
        for i in range(n):
            f2 = 0.0
            for a in range(dim):
                f = raw[i, a]
                f2 += f * f
                g = f * (box[a] / box_ref[a])
                fpos[i, a] = g
                u = v[i, a]
                fv += g * u
                vv += u * u
                ff += g * g
            if f2 > max2 or f2 != f2:
                max2 = f2
        nc = stats[dim + 2]
        pressure = wsum / (dim * volume)
        mean_f = stats[dim + 1] / max(nc, 1.0)
        max_f = math.sqrt(max2)
        fs[2] = pressure
        fs[3] = mean_f
        fs[4] = max_f
        fs[5] = stats[dim]
        fs[6] = nc
        step += 1
        taken += 1
        # (5) the list must still hold every pair that can touch (PairSearch.margin)
        if iprm[I_DENSE] == 0:
            rho = box[0] / ref_box[0]
            for a in range(1, dim):
                rho = min(rho, box[a] / ref_box[a])
            margin = (prm[P_SKIN] * rho - prm[P_CONTACT_MAX] * max(0.0, 1.0 - rho)
                      - 2.0 * math.sqrt(m2))
            if not margin > 0.0:
                complete = 0
                break
        # (6) status (Problem.status_of)
        if nc > 0.0:
            res_f = max_f / max(mean_f, 1e-300)
        elif max_f > 0.0:
            res_f = np.inf
        else:
            res_f = 0.0
        res_p = abs(pressure / prm[P_PRESSURE] - 1.0) if n_box > 0 else 0.0
        finite = np.isfinite(fs[5]) and np.isfinite(max_f) and np.isfinite(pressure)
        converged = (res_f < prm[P_TOL] or max_f < prm[P_FORCE_TOL]) and res_p < prm[P_PRESSURE_TOL]
        if n_box == 0 and mean_f < prm[P_UNJAMMED]:
            converged = True
        if not finite:
            status = DIVERGED
        elif converged:
            status = CONVERGED
        elif step >= iprm[I_MAX_STEPS]:
            status = STEP_CAP
    fs[0] = dt
    fs[1] = a_mix
    st[0] = n_pos
    st[1] = step
    st[2] = status
    st[3] = taken
    st[4] = complete


@functools.lru_cache(maxsize=None)
def make_fire_handler(dim: int, equal_radii: bool, n_box: int):
    """The FFI handler of the fused FIRE inner loop (``_pairkernel.fire_inner``).

    Arguments: x (N, d), v (N, d), force (N, d), xvf_box (3, max(n_box, 1)), fs (7,) float,
    st (3,) int32, box_ref (d,), ref_s (N, d), ref_box (d,), radii (1,) or (N,),
    prm (N_FLOAT_PARAMS,), iprm (N_INT_PARAMS,) int32, pairs (2, M) int32.
    Results: x, v, force, xvf_box, fs, st (5,) int32, scratch (2, N, d), scratch (d + 3 + d,)."""
    f64, i64, i32 = np.float64, np.int64, np.int32
    nb1 = max(n_box, 1)

    @_numbacache.cfunc(types.voidptr(types.voidptr), nopython=True, error_model="numpy")
    def handler(frame):
        cf = carray(frame, (15,), dtype=i64)
        if not _executing(cf):
            return ptr(0)
        args = carray(ptr(cf[_ARGS]), (13,), dtype=i64)
        rets = carray(ptr(cf[_RETS]), (8,), dtype=i64)
        b_x = carray(ptr(args[0]), (6,), dtype=i64)
        b_p = carray(ptr(args[12]), (6,), dtype=i64)
        n = carray(ptr(b_x[_DIMS]), (2,), dtype=i64)[0]
        m = carray(ptr(b_p[_DIMS]), (2,), dtype=i64)[1]

        x = carray(_data(rets, 0), (n, dim), dtype=f64)
        v = carray(_data(rets, 1), (n, dim), dtype=f64)
        fpos = carray(_data(rets, 2), (n, dim), dtype=f64)
        xvf = carray(_data(rets, 3), (3, nb1), dtype=f64)
        fs = carray(_data(rets, 4), (7,), dtype=f64)
        st = carray(_data(rets, 5), (5,), dtype=i32)
        scratch = carray(_data(rets, 6), (2, n, dim), dtype=f64)
        small = carray(_data(rets, 7), (2 * dim + 3,), dtype=f64)
        x[:, :] = carray(_data(args, 0), (n, dim), dtype=f64)
        v[:, :] = carray(_data(args, 1), (n, dim), dtype=f64)
        fpos[:, :] = carray(_data(args, 2), (n, dim), dtype=f64)
        xvf[:, :] = carray(_data(args, 3), (3, nb1), dtype=f64)
        fs[:] = carray(_data(args, 4), (7,), dtype=f64)
        st[:3] = carray(_data(args, 5), (3,), dtype=i32)
        box_ref = carray(_data(args, 6), (dim,), dtype=f64)
        ref_s = carray(_data(args, 7), (n, dim), dtype=f64)
        ref_box = carray(_data(args, 8), (dim,), dtype=f64)
        radii = carray(_data(args, 9), (1 if equal_radii else n,), dtype=f64)
        prm = carray(_data(args, 10), (N_FLOAT_PARAMS,), dtype=f64)
        iprm = carray(_data(args, 11), (N_INT_PARAMS,), dtype=i32)
        pairs = carray(ptr(b_p[_DATA]), (2, m), dtype=i32)
        fire_loop(x, v, fpos, xvf[0], xvf[1], xvf[2], fs, st, scratch[0], scratch[1],
                  small[:dim + 3], small[dim + 3:], box_ref, ref_s, ref_box, radii, prm, iprm,
                  pairs, n, m, dim, equal_radii, n_box)
        return ptr(0)

    return handler


# ------------------------------------------------------------------ inner-list pruning

@numba.njit(inline="always", error_model="numpy", cache=True)
def prune(s, box, radii, outer, skin, idx, n, p, cap, dim, equal_radii):
    """``PairSearch.prune``'s selection: the outer pairs with R_i + R_j − r > −skin, in order,
    into the first slots of ``idx`` (the rest N). Returns how many there are (> cap: overflow)."""
    count = 0
    for k in range(p):
        i = outer[0, k]
        j = outer[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        r2 = 0.0
        for a in range(dim):
            x = s[i, a] - s[j, a]
            x = (x - np.rint(x)) * box[a]
            r2 += x * x
        r = math.sqrt(r2) if r2 > 0.0 else 0.0
        if equal_radii:
            contact = 2.0 * radii[0]
        else:
            contact = radii[i] + radii[j]
        if contact - r > -skin:
            if count < cap:
                idx[0, count] = i
                idx[1, count] = j
            count += 1
    for k in range(min(count, cap), cap):
        idx[0, k] = n
        idx[1, k] = n
    return count


@functools.lru_cache(maxsize=None)
def make_prune_handler(dim: int, equal_radii: bool):
    """The FFI handler of ``prune``: arguments s (N, d), box (d,), radii (1,) or (N,),
    outer (2, P) int32, skin (1,); results idx (2, cap) int32, count (1,) int32."""
    f64, i64, i32 = np.float64, np.int64, np.int32

    @_numbacache.cfunc(types.voidptr(types.voidptr), nopython=True, error_model="numpy")
    def handler(frame):
        cf = carray(frame, (15,), dtype=i64)
        if not _executing(cf):
            return ptr(0)
        args = carray(ptr(cf[_ARGS]), (5,), dtype=i64)
        rets = carray(ptr(cf[_RETS]), (2,), dtype=i64)
        b_s = carray(ptr(args[0]), (6,), dtype=i64)
        b_o = carray(ptr(args[3]), (6,), dtype=i64)
        b_i = carray(ptr(rets[0]), (6,), dtype=i64)
        n = carray(ptr(b_s[_DIMS]), (2,), dtype=i64)[0]
        p = carray(ptr(b_o[_DIMS]), (2,), dtype=i64)[1]
        cap = carray(ptr(b_i[_DIMS]), (2,), dtype=i64)[1]
        s = carray(ptr(b_s[_DATA]), (n, dim), dtype=f64)
        box = carray(_data(args, 1), (dim,), dtype=f64)
        radii = carray(_data(args, 2), (1 if equal_radii else n,), dtype=f64)
        outer = carray(ptr(b_o[_DATA]), (2, p), dtype=i32)
        skin = carray(_data(args, 4), (1,), dtype=f64)[0]
        idx = carray(ptr(b_i[_DATA]), (2, cap), dtype=i32)
        count = carray(_data(rets, 1), (1,), dtype=i32)
        count[0] = prune(s, box, radii, outer, skin, idx, n, p, cap, dim, equal_radii)
        return ptr(0)

    return handler
