"""The numba engine's kernels for a box matrix (``Problem.tilted``: a triclinic or sheared box).

The same minimisation as the JAX engine's (``minimize.problem``'s coordinates pos = H_ref s,
H = T H_ref; FIRE 2.0 of ``minimize.fire``; its step limits and convergence test), serial, on
NumPy arrays: pairs are taken at the minimum image in fractional coordinates,
r_ij = H (s_i − s_j − rint(s_i − s_j)), and the virial is the whole tensor W_ab. The contact law
is ``physics.law``'s and FIRE's power step ``kernels._power``, compiled in; tests/test_backends.py
holds this engine and the JAX engine to the same trajectory.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..physics import law
from . import kernels as K

__all__ = ["tilted_forces", "tilted_run", "tilted_refresh", "T_N_BOX", "T_TRICLINIC"]

_jit = numba.njit(inline="always", cache=True, error_model="numpy")
_virial_pressure = _jit(law.virial_pressure)
_overlap_energy = _jit(law.overlap_energy)

# extra integer parameters beside kernels' iprm: the box's coordinates, and whether its shape
# relaxes (triclinic: the deviatoric stress enters the pressure residual)
T_N_BOX, T_TRICLINIC, N_TINT = range(3)
# extra float state beside kernels' fs: the largest |σ_ab − P δ_ab|
T_DEV, N_TFS = range(2)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def tilted_forces(s, H, radii, alpha, unit, soft, pairs, force, W):
    """Contact forces of the listed pairs in the box matrix ``H`` (``physics.pairs``):
    ``force`` (N, d) and the virial tensor ``W`` (d, d) overwritten. Returns (U, Σ f, contacts).
    Empty slots (an index ≥ N), self pairs and non-touching pairs are skipped; two droplets at
    the same point are pushed apart along +x."""
    n, dim = s.shape
    equal = radii.ndim == 0
    r_eq = radii[()] if equal else 0.0
    force[:, :] = 0.0
    W[:, :] = 0.0
    u = 0.0
    fsum = 0.0
    nc = 0
    ds = np.empty(dim)
    x = np.empty(dim)
    for k in range(pairs.shape[1]):
        i = pairs[0, k]
        j = pairs[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        for a in range(dim):
            t = s[i, a] - s[j, a]
            ds[a] = t - np.rint(t)
        r2 = 0.0
        for a in range(dim):
            xa = 0.0
            for b in range(dim):
                xa += H[a, b] * ds[b]
            x[a] = xa
            r2 += xa * xa
        if equal:
            contact, rt = 2.0 * r_eq, r_eq
        else:
            contact = radii[i] + radii[j]
            rt = 2.0 * radii[i] * radii[j] / contact
        if not r2 < contact * contact:
            continue
        r = math.sqrt(r2)
        delta = contact - r
        f = K._contact_force(delta, contact, rt, alpha, unit, soft)
        if not f > 0.0:
            continue
        nc += 1
        fsum += f
        u += _overlap_energy(f, delta, alpha)
        if r > 0.0:
            g = f / r
            for a in range(dim):
                fa = g * x[a]
                force[i, a] += fa
                force[j, a] -= fa
                for b in range(dim):
                    W[a, b] += fa * x[b]
        else:
            force[i, 0] += f
            force[j, 0] -= f
    return u, fsum, nc


@numba.njit(inline="always", cache=True, error_model="numpy")
def _deformation(bdof, mass, n_box, triclinic, T, dim):
    """T of H = T H_ref from the box coordinates (``backends.jax.deformation``)."""
    for a in range(dim):
        for b in range(dim):
            T[a, b] = 0.0
    if n_box == 0:
        for a in range(dim):
            T[a, a] = 1.0
    elif not triclinic:
        e = math.exp(bdof[0, 0] / mass)
        for a in range(dim):
            T[a, a] = e
    else:
        for a in range(dim):
            T[a, a] = math.exp(bdof[0, a] / mass)
        c = dim
        for a in range(dim):
            for b in range(a + 1, dim):
                T[a, b] = bdof[0, c] / mass
                c += 1


@numba.njit(inline="always", cache=True, error_model="numpy")
def _times_t(A, B, out):
    """out = A Bᵀ for A (m, d), B (d, d): rows of A mapped by B (positions: s = pos H_ref⁻ᵀ)."""
    m, dim = A.shape
    for i in range(m):
        for a in range(dim):
            t = 0.0
            for b in range(dim):
                t += A[i, b] * B[a, b]
            out[i, a] = t


@numba.njit(inline="always", cache=True, error_model="numpy")
def _matmul(A, B, out, dim):
    """out = A B for (d, d) matrices."""
    _times_t(A, B.T, out)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _force_pass(v, fpos, bdof, fs, tfs, s, raw, W, H, H_ref_inv, radii, prm, iprm, tint, pairs,
                mass, T, Tinv):
    """Generalised forces at (s, H) (``backends.jax._tilted_generalised``): droplets F_i T,
    the box −∂H/∂T = (W − Π V I) T⁻ᵀ along its coordinates; the Aux and FIRE's F·v, v·v, F·F
    (the box leaf first, as in jax's tree order) into ``fs``; returns the three products."""
    n, dim = s.shape
    u, fsum, nc = tilted_forces(s, H, radii, prm[K.P_ALPHA], iprm[K.I_UNIT] != 0,
                                iprm[K.I_LAW] != 0, pairs, raw, W)
    _matmul(H, H_ref_inv, T, dim)               # T = H H_ref⁻¹, as the JAX engine forms it
    volume = 1.0
    trace = 0.0
    for a in range(dim):
        volume *= H[a, a]
        trace += W[a, a]
    pressure = _virial_pressure(trace, dim, volume)
    dev = 0.0
    for a in range(dim):
        for b in range(dim):
            e = W[a, b] / volume - (pressure if a == b else 0.0)
            dev = max(dev, abs(e))
    n_box = tint[T_N_BOX]
    if n_box == 1:
        bdof[2, 0] = (trace - dim * prm[K.P_PRESSURE] * volume) / mass
    elif n_box > 1:
        Tinv[:, :] = np.linalg.inv(T)
        c = 0
        for pass_ in range(2):                  # the diagonal first, then xy (, xz, yz)
            for a in range(dim):
                for b in range(a, dim):
                    if (pass_ == 0) != (a == b):
                        continue
                    g = 0.0                     # G_ab = Σ_c (W − Π V I)_ac Tinv_bc
                    for e in range(dim):
                        wae = W[a, e] - (prm[K.P_PRESSURE] * volume if a == e else 0.0)
                        g += wae * Tinv[b, e]
                    bdof[2, c] = g * (T[a, a] if a == b else 1.0) / mass
                    c += 1
    fv, vv, ff = K.box_leaf_products(bdof, n_box)
    max2 = 0.0
    for i in range(n):
        f2 = 0.0
        for a in range(dim):
            f2 += raw[i, a] * raw[i, a]
        for b in range(dim):
            g = 0.0
            for a in range(dim):
                g += raw[i, a] * T[a, b]
            fpos[i, b] = g
            w = v[i, b]
            fv += g * w
            vv += w * w
            ff += g * g
        max2 = K._worse(max2, f2)
    fs[K.F_PRESSURE] = pressure
    fs[K.F_MEAN] = fsum / max(float(nc), 1.0)
    fs[K.F_MAX] = math.sqrt(max2)
    fs[K.F_ENERGY] = u
    fs[K.F_NC] = nc
    fs[K.F_FV] = fv
    fs[K.F_VV] = vv
    fs[K.F_FF] = ff
    tfs[T_DEV] = dev
    return fv, vv, ff


@numba.njit(inline="always", cache=True, error_model="numpy")
def _status(fs, tfs, step, status, prm, iprm, tint):
    """``Problem``'s convergence test (``kernels.status_of``; a triclinic box: the deviatoric
    stress too)."""
    return K.status_of(fs, step, status, prm, tint[T_N_BOX], iprm[K.I_MAX_STEPS], tfs[T_DEV],
                       tint[T_TRICLINIC] != 0)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def tilted_refresh(x, v, fpos, bdof, fs, tfs, st, s, raw, W, H, H_ref, H_ref_inv, radii, prm,
                   iprm, tint, pairs):
    """Forces, Aux and status at the current coordinates (a new stage, a new list)."""
    dim = x.shape[1]
    mass = _mass(H_ref, prm, dim)
    T = np.empty((dim, dim))
    _deformation(bdof, mass, tint[T_N_BOX], tint[T_TRICLINIC] != 0, T, dim)
    _matmul(T, H_ref, H, dim)
    _times_t(x, H_ref_inv, s)
    _force_pass(v, fpos, bdof, fs, tfs, s, raw, W, H, H_ref_inv, radii, prm, iprm, tint, pairs,
                mass, T, np.empty((dim, dim)))
    st[K.S_STATUS] = _status(fs, tfs, st[K.S_STEP], st[K.S_STATUS], prm, iprm, tint)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _mass(H_ref, prm, dim):
    vref = 1.0
    for a in range(dim):
        vref *= H_ref[a, a]
    return (prm[K.P_BOX_MASS] * vref) ** 0.5


@numba.njit(cache=True, nogil=True, error_model="numpy")
def tilted_run(x, v, fpos, bdof, fs, tfs, st, s, raw, W, H, H_ref, H_ref_inv, ref_s,
               H_build_inv, radii, prm, iprm, tint, pairs):
    """Up to ``iprm[I_BUDGET]`` FIRE 2.0 steps of one replica in a box matrix, in place,
    stopping when it stops or its list may no longer hold every touching pair (the largest
    displacement since the build, ``ref_s``, and the stretch bound 1 − ‖H H_build⁻¹ − I‖_F:
    ``neighbors.lists.list_margin``)."""
    n, dim = x.shape
    dt = fs[K.F_DT]
    a_mix = fs[K.F_A]
    n_pos = st[K.S_NPOS]
    step = st[K.S_STEP]
    status = st[K.S_STATUS]
    taken = 0
    complete = 1
    n_box = tint[T_N_BOX]
    triclinic = tint[T_TRICLINIC] != 0
    mass = _mass(H_ref, prm, dim)
    T = np.empty((dim, dim))
    Tinv = np.empty((dim, dim))
    F = np.empty((dim, dim))
    max_step = prm[K.P_MAX_STEP]
    fv, vv, ff = fs[K.F_FV], fs[K.F_VV], fs[K.F_FF]
    while taken < iprm[K.I_BUDGET] and status == K.RUNNING:
        dt, a_mix, n_pos, c_v, c_f, back = K._power(fv, vv, ff, dt, a_mix, n_pos, step, prm, iprm)
        for c in range(n_box):
            vo = bdof[1, c]
            vn = c_v * vo + c_f * bdof[2, c]
            scale = min(1.0, prm[K.P_MAX_BOX_STEP] / max(abs(dt * vn) / mass, 1e-300))
            bdof[0, c] = bdof[0, c] + back * vo + scale * dt * vn
            bdof[1, c] = scale * vn
        _deformation(bdof, mass, n_box, triclinic, T, dim)
        _matmul(T, H_ref, H, dim)
        for i in range(n):
            d2 = 0.0
            for a in range(dim):
                vn = c_v * v[i, a] + c_f * fpos[i, a]
                d2 += (dt * vn) * (dt * vn)
            scale = min(1.0, max_step / max(math.sqrt(d2), 1e-300))
            for a in range(dim):
                vo = v[i, a]
                vn = c_v * vo + c_f * fpos[i, a]
                x[i, a] = x[i, a] + back * vo + scale * dt * vn
                v[i, a] = scale * vn
        _times_t(x, H_ref_inv, s)
        fv, vv, ff = _force_pass(v, fpos, bdof, fs, tfs, s, raw, W, H, H_ref_inv, radii, prm,
                                 iprm, tint, pairs, mass, T, Tinv)
        step += 1
        taken += 1
        if iprm[K.I_DENSE] == 0:
            m2 = 0.0
            for i in range(n):
                d2 = 0.0
                for a in range(dim):
                    t = 0.0
                    for b in range(dim):
                        u = s[i, b] - ref_s[i, b]
                        t += H[a, b] * (u - np.rint(u))
                    d2 += t * t
                m2 = K._worse(m2, d2)
            _matmul(H, H_build_inv, F, dim)
            dev2 = 0.0
            for a in range(dim):
                for b in range(dim):
                    e = F[a, b] - (1.0 if a == b else 0.0)
                    dev2 += e * e
            rho = 1.0 - math.sqrt(dev2)
            if not K._list_margin(math.sqrt(m2), rho, prm[K.P_SKIN], prm[K.P_CONTACT_MAX]) > 0.0:
                complete = 0
                break
        status = _status(fs, tfs, step, status, prm, iprm, tint)
    fs[K.F_DT] = dt
    fs[K.F_A] = a_mix
    st[K.S_NPOS] = n_pos
    st[K.S_STEP] = step
    st[K.S_STATUS] = status
    st[K.S_TAKEN] = taken
    st[K.S_COMPLETE] = complete
