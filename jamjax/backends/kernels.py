"""The numba engine's compiled kernels: contact forces and FIRE's inner loop.

Plain ``numba.njit`` functions on NumPy arrays (float64 positions, int32 pair lists), called by
``jamjax.backends.numba`` from the Python stage loop; numba's on-disk cache keeps their machine
code between processes (``NUMBA_CACHE_DIR`` moves it). The contact law, the walls, the body
force and the box term are ``jamjax.physics.law``'s functions, compiled in; FIRE, its step
limits and its convergence test are those of ``jamjax.minimize`` and the JAX backend, written
as loops over the droplets (tests/test_backends.py holds the two to the same trajectory).
``threaded_kernels`` holds the same steps and lists on numba's threads, to the bit; these
serial kernels call nothing parallel; ``list_kernels`` prunes the pair lists.

numba's cache is keyed by this file: after editing ``physics/law.py``, ``minimize/problem.py``
or ``neighbors/lists.py`` in a development checkout, touch this file (or clear its
``__pycache__``) so that the kernels are compiled anew.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..minimize import problem as _problem
from ..neighbors import lists as _lists
from ..physics import law

__all__ = ["pair_forces", "column_terms", "fire_run", "refresh"]

_jit = numba.njit(inline="always", cache=True, error_model="numpy")
_overlap_force = _jit(law.overlap_force)
_princen_force = _jit(law.princen_force)
_soft_sphere_force = _jit(law.soft_sphere_force)
_harmonic_force = _jit(law.harmonic_force)
_overlap_energy = _jit(law.overlap_energy)
_wall_overlaps = _jit(law.wall_overlaps)
_wall_energy = _jit(law.wall_energy)
_buoyant_weight = _jit(law.buoyant_weight)
_sphere_volume = _jit(law.sphere_volume)
_box_force = _jit(law.box_force)
_virial_pressure = _jit(law.virial_pressure)
_box_mass = _jit(_problem.box_mass)
_list_margin = _jit(_lists.list_margin)


# indices of the float parameters (``prm``) and of the integer ones (``iprm``)
(P_PRESSURE, P_ALPHA, P_TOL, P_DT_MAX, P_FORCE_TOL, P_PRESSURE_TOL, P_SKIN, P_CONTACT_MAX,
 P_BOX_MASS, P_MAX_STEP, P_MAX_BOX_STEP, P_F_INC, P_F_DEC, P_A_START, P_F_A, P_DT_MIN_FRACTION,
 P_UNJAMMED, P_HEIGHT, P_BOND, N_FLOAT) = range(20)
(I_MAX_STEPS, I_BUDGET, I_UNIT, I_DENSE, I_N_DELAY, I_N_BOX, I_COLUMN, I_LAW, I_BLOCK,
 N_INT) = range(10)
# fs (float state): dt, a, then the Aux of the last force evaluation and FIRE's F·v, v·v, F·F
F_DT, F_A, F_PRESSURE, F_MEAN, F_MAX, F_ENERGY, F_NC, F_FV, F_VV, F_FF, N_FS = range(11)
# st (int state): n_pos, step, status, steps taken in the last call, list complete
S_NPOS, S_STEP, S_STATUS, S_TAKEN, S_COMPLETE = range(5)
RUNNING, CONVERGED, DIVERGED, STEP_CAP = (int(_problem.Status.RUNNING), int(_problem.Status.CONVERGED),
                                          int(_problem.Status.DIVERGED), int(_problem.Status.STEP_CAP))


@numba.njit(inline="always", cache=True)
def _empty_slot(i, j, n):
    """A list slot that holds no pair: padding (an index ≥ N, or negative) or a self pair."""
    return i >= n or j >= n or i == j or i < 0 or j < 0


@numba.njit(inline="always", cache=True, error_model="numpy")
def _separation(s, i, j, k, shift, listed, dim, l0, l1, l2, radii, equal, r_eq):
    """Listed pair ``k`` = (i, j) of ``pair_forces``: x_ij, |x_ij|², R_i + R_j and R̃."""
    x0 = s[i, 0] - s[j, 0]
    x1 = s[i, 1] - s[j, 1]
    x2 = 0.0
    if dim == 3:
        x2 = s[i, 2] - s[j, 2]
    if listed:
        x0 = (x0 + shift[0, k]) * l0
        x1 = (x1 + shift[1, k]) * l1
        if dim == 3:
            x2 = (x2 + shift[2, k]) * l2
    else:
        x0 = (x0 - np.rint(x0)) * l0
        x1 = (x1 - np.rint(x1)) * l1
        if dim == 3:
            x2 = (x2 - np.rint(x2)) * l2
    r2 = x0 * x0 + x1 * x1
    if dim == 3:
        r2 += x2 * x2
    if equal:
        rt = r_eq
        contact = 2.0 * rt
    else:
        contact = radii[i] + radii[j]
        rt = 2.0 * radii[i] * radii[j] / contact
    return x0, x1, x2, r2, contact, rt


@numba.njit(inline="always", cache=True, error_model="numpy")
def _contact_force(delta, contact, rt, alpha, unit, soft):
    """The pair's force at overlap δ (Princen's law of R̃, or the soft sphere's of σ_ij)."""
    if soft:
        return _harmonic_force(delta, contact) if unit else _soft_sphere_force(delta, contact,
                                                                               alpha)
    return _princen_force(delta) if unit else _overlap_force(delta, rt, alpha)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _pair_stats(stats, v0, v1, v2, fdsum, fsum, nc, alpha, dim):
    """``pair_forces``' stats: the virial W_aa, U = Σ f δ / (α + 1), Σ f and the contacts."""
    stats[0] = v0
    stats[1] = v1
    if dim == 3:
        stats[2] = v2
    stats[dim] = _overlap_energy(fdsum, 1.0, alpha)
    stats[dim + 1] = fsum
    stats[dim + 2] = nc


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pair_forces(s, box, radii, alpha, unit, soft, pairs, shift, force, stats, dims, block=None):
    """Contact forces of the listed pairs (``physics.pairs.forces_and_virial``): ``force``
    (N, d) is overwritten; ``stats`` = (W_00 … W_dd, U, Σ f, contacts). ``radii`` is a 0-d
    array (equal droplets) or (N,), and ``dims`` a tuple of d entries: their types make the
    two cases and the dimension compile-time constants, which the pair loop needs to run at
    full speed (12 % at N = 2000). ``unit``: α = 1, the law without the power; ``soft``: the
    soft-sphere law (length scale σ_ij) instead of Princen's (R̃). ``shift`` (d, P) is each
    listed pair's periodic image, −rint(s_i − s_j) when ``prune`` listed it (fixed while the
    list holds: no pair in it moves by half a box): x_ij = (s_i − s_j + shift) L, the same
    numbers as the minimum image (s_i − s_j − rint(s_i − s_j)) L, to the bit, without three
    ``rint`` per pair (0.83–0.86x a pass at N = 2000, Intel Xeon: benchmarks/studies/pair_pass.py). A 1-d
    ``shift`` (the dense list, whose images change): the minimum image per pair. Empty slots
    (an index ≥ N), self pairs and non-touching pairs are skipped; two droplets at the same
    point are pushed apart along +x. ``block`` (an int > 0): the sums (virial, Σ f, Σ f δ) are
    taken per block of ``block`` consecutive first indices i, in list order, and the blocks'
    sums added in turn (the order ``threaded_kernels`` computes on any number of threads, for a
    list sorted by i); None: one running sum over the list. None is a type of its own, so each
    case compiles to a loop of its own: one loop testing ``block`` inside ran a jam's steps
    ~10 % slower at N = 2 000 (AMD EPYC)."""
    n = s.shape[0]
    dim = len(dims)
    equal = radii.ndim == 0
    listed = shift.ndim == 2
    force[:, :] = 0.0
    # the box and equal radii in locals: the loop's stores to ``force`` could alias them for
    # all the compiler knows
    l0, l1, l2 = box[0], box[1], box[dim - 1]
    r_eq = radii[()] if equal else 0.0
    fdsum = 0.0     # Σ f δ: U = Σ f δ / (α + 1), one division for all pairs
    fsum = 0.0
    nc = 0
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    # the sums of the blocks before the current one (every term is >= +0: adding a block's
    # 0.0, or one running sum's total to 0.0, changes no bit)
    t0 = t1 = t2 = tf = tfd = 0.0
    if block is None:
        width = np.uint64(1)
    else:
        width = np.uint64(block)
    edge = np.uint64(0)     # the current block's end
    for k in range(pairs.shape[1]):
        i = pairs[0, k]
        j = pairs[1, k]
        if _empty_slot(i, j, n):
            continue
        # unsigned from here on: numba then indexes without its negative-index wraparound
        # (a signed index from memory gets two extra selects per access; 0.87x a pass)
        i = np.uint64(i)
        j = np.uint64(j)
        if block is not None and i >= edge:     # a new block: the last one's sums into the totals
            t0 += v0
            t1 += v1
            t2 += v2
            tf += fsum
            tfd += fdsum
            v0 = v1 = v2 = fsum = fdsum = 0.0
            edge = (i // width + np.uint64(1)) * width
        x0, x1, x2, r2, contact, rt = _separation(s, i, j, k, shift, listed, dim, l0, l1, l2,
                                                  radii, equal, r_eq)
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
        else:   # coincident centres: pushed apart along +x
            force[i, 0] += f
            force[j, 0] -= f
    _pair_stats(stats, t0 + v0, t1 + v1, t2 + v2, tfd + fdsum, tf + fsum, nc, alpha, dim)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def column_terms(s, box, radii, alpha, unit, height, bond, force, stats, dims):
    """A column's walls (at z = 0 and ``height``) and buoyant weights
    (``physics.walls.column_forces``), added to ``force`` and ``stats``."""
    n = s.shape[0]
    dim = len(dims)
    equal = radii.ndim == 0
    u = 0.0
    fsum = 0.0
    nc = 0
    for i in range(n):
        r = radii[()] if equal else radii[i]
        z = s[i, dim - 1] * box[dim - 1]
        w = _buoyant_weight(bond, _sphere_volume(r, dim))
        d_bot, d_top = _wall_overlaps(z, r, height)
        fz = -w
        u += w * z
        if d_bot > 0.0:
            f = _princen_force(d_bot) if unit else _overlap_force(d_bot, r, alpha)
            fz += f
            u += _wall_energy(f, d_bot, alpha)
            fsum += f
            nc += 1
        if d_top > 0.0:
            f = _princen_force(d_top) if unit else _overlap_force(d_top, r, alpha)
            fz -= f
            u += _wall_energy(f, d_top, alpha)
            fsum += f
            nc += 1
        force[i, dim - 1] += fz
    stats[dim] += u
    stats[dim + 1] += fsum
    stats[dim + 2] += nc


@numba.njit(inline="always", cache=True, error_model="numpy")
def _box_of(bdof, box_ref, mass, n_box, box, dims):
    """The box from its coordinate M ln(L / L_ref) (``Problem``'s generalised coordinates)."""
    for a in range(len(dims)):
        if n_box == 0:
            box[a] = box_ref[a]
        elif n_box == 1:
            box[a] = box_ref[a] * math.exp(bdof[0, 0] / mass)
        else:
            box[a] = box_ref[a] * math.exp(bdof[0, a] / mass)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _box_terms(bdof, stats, box, prm, iprm, mass, dim):
    """The box's generalised force from the virial (into ``bdof``), and its leaf of FIRE's
    F·v, v·v, F·F (the box leaf first, as in jax's tree order). Returns (W, V, F·v, v·v, F·F)."""
    n_box = iprm[I_N_BOX]
    volume = 1.0
    wsum = 0.0
    for a in range(dim):
        volume *= box[a]
        wsum += stats[a]
    if n_box == 1:
        bdof[2, 0] = _box_force(wsum, dim, prm[P_PRESSURE], volume) / mass
    elif n_box == dim:
        for a in range(dim):
            bdof[2, a] = _box_force(stats[a], 1, prm[P_PRESSURE], volume) / mass
    fv, vv, ff = box_leaf_products(bdof, n_box)
    return wsum, volume, fv, vv, ff


@numba.njit(inline="always", cache=True, error_model="numpy")
def box_leaf_products(bdof, n_box):
    """FIRE's F·v, v·v, F·F over the box's degrees of freedom (``bdof`` rows: x, v, F)."""
    fv = 0.0
    vv = 0.0
    ff = 0.0
    for c in range(n_box):
        fv += bdof[2, c] * bdof[1, c]
        vv += bdof[1, c] * bdof[1, c]
        ff += bdof[2, c] * bdof[2, c]
    return fv, vv, ff


@numba.njit(inline="always", cache=True, error_model="numpy")
def _aux(fs, stats, wsum, volume, max2, fv, vv, ff, dim):
    """The Aux of a force pass (P, ⟨f⟩, max |F|, U, contacts) and FIRE's products into ``fs``."""
    nc = stats[dim + 2]
    fs[F_PRESSURE] = _virial_pressure(wsum, dim, volume)
    fs[F_MEAN] = stats[dim + 1] / max(nc, 1.0)
    fs[F_MAX] = math.sqrt(max2)
    fs[F_ENERGY] = stats[dim]
    fs[F_NC] = nc
    fs[F_FV] = fv
    fs[F_VV] = vv
    fs[F_FF] = ff


@numba.njit(inline="always", cache=True, error_model="numpy")
def _worse(m, f2):
    """The running maximum of |F|² over droplets, NaN once any is NaN (the divergence test)."""
    return f2 if (f2 > m or f2 != f2) else m


@numba.njit(inline="always", cache=True, error_model="numpy")
def _force_pass(v, fpos, bdof, fs, s, raw, stats, box, box_ref, radii, prm, iprm, pairs, shift,
                mass, dims):
    """Forces at (s, box): the generalised forces (droplets: F L/L_ref; box: −∂H/∂ coordinate),
    the Aux (P, ⟨f⟩, max |F|, U, contacts) and FIRE's F·v, v·v, F·F (the box's first, as in
    jax's tree order) into ``fs``; returns the three products."""
    n = s.shape[0]
    dim = len(dims)
    block = iprm[I_BLOCK]
    if block > 0:
        pair_forces(s, box, radii, prm[P_ALPHA], iprm[I_UNIT] != 0, iprm[I_LAW] != 0, pairs,
                    shift, raw, stats, dims, block)
    else:
        pair_forces(s, box, radii, prm[P_ALPHA], iprm[I_UNIT] != 0, iprm[I_LAW] != 0, pairs,
                    shift, raw, stats, dims, None)
    if iprm[I_COLUMN] != 0:
        column_terms(s, box, radii, prm[P_ALPHA], iprm[I_UNIT] != 0, prm[P_HEIGHT], prm[P_BOND],
                     raw, stats, dims)
    wsum, volume, fv, vv, ff = _box_terms(bdof, stats, box, prm, iprm, mass, dim)
    # L/L_ref per axis, once: the loop's stores could alias ``box`` for all the compiler knows
    q0 = box[0] / box_ref[0]
    q1 = box[1] / box_ref[1]
    q2 = box[dim - 1] / box_ref[dim - 1]
    if block > 0:       # per block of droplets, the blocks' sums in turn (``pair_forces``)
        max2 = 0.0
        for lo in range(0, n, block):
            bfv, bvv, bff, max2 = scaled_rows(raw, fpos, v, lo, min(lo + block, n), q0, q1, q2,
                                              dim, 0.0, 0.0, 0.0, max2)
            fv += bfv
            vv += bvv
            ff += bff
    else:
        fv, vv, ff, max2 = scaled_rows(raw, fpos, v, 0, n, q0, q1, q2, dim, fv, vv, ff, 0.0)
    _aux(fs, stats, wsum, volume, max2, fv, vv, ff, dim)
    return fv, vv, ff


@numba.njit(inline="always", cache=True, error_model="numpy")
def scaled_rows(raw, fpos, v, lo, hi, q0, q1, q2, dim, fv, vv, ff, max2):
    """Rows [lo, hi) of the generalised forces F L/L_ref into ``fpos``, and FIRE's F·v, v·v,
    F·F and the largest |F|² running on from ``fv``, ``vv``, ``ff``, ``max2``."""
    for i in range(lo, hi):
        f2 = 0.0
        for a in range(dim):
            f = raw[i, a]
            f2 += f * f
            g = f * (q0 if a == 0 else (q1 if a == 1 else q2))
            fpos[i, a] = g
            u = v[i, a]
            fv += g * u
            vv += u * u
            ff += g * g
        max2 = _worse(max2, f2)
    return fv, vv, ff, max2


@numba.njit(inline="always", cache=True, error_model="numpy")
def status_of(fs, step, status, prm, n_box, max_steps, deviatoric, check_deviatoric):
    """``Problem``'s convergence test: the new status of a running replica. With
    ``check_deviatoric`` (a triclinic box) the deviatoric stress ``deviatoric`` counts against
    the pressure tolerance too, relative to the target pressure."""
    if status != RUNNING:
        return status
    max_f = fs[F_MAX]
    mean_f = fs[F_MEAN]
    pressure = fs[F_PRESSURE]
    if fs[F_NC] > 0.0:
        res_f = max_f / max(mean_f, 1e-300)
    elif max_f > 0.0:
        res_f = np.inf
    else:
        res_f = 0.0
    res_p = abs(pressure / prm[P_PRESSURE] - 1.0) if n_box > 0 else 0.0
    if check_deviatoric:
        res_p = max(res_p, deviatoric / prm[P_PRESSURE])
    finite = np.isfinite(fs[F_ENERGY]) and np.isfinite(max_f) and np.isfinite(pressure)
    converged = (res_f < prm[P_TOL] or max_f < prm[P_FORCE_TOL]) and res_p < prm[P_PRESSURE_TOL]
    if n_box == 0 and mean_f < prm[P_UNJAMMED]:
        converged = True
    if not finite:
        return DIVERGED
    if converged:
        return CONVERGED
    if step >= max_steps:
        return STEP_CAP
    return RUNNING


@numba.njit(inline="always", cache=True, error_model="numpy")
def _status(fs, step, status, prm, iprm):
    """``status_of`` for an orthogonal box."""
    return status_of(fs, step, status, prm, iprm[I_N_BOX], iprm[I_MAX_STEPS], 0.0, False)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _refresh_box(bdof, box_ref, prm, iprm, box, dims):
    """``refresh``'s box: its sides from the box coordinates ``bdof``; returns the box mass."""
    vref = 1.0
    for a in range(len(dims)):
        vref *= box_ref[a]
    mass = _box_mass(prm[P_BOX_MASS], vref)
    _box_of(bdof, box_ref, mass, iprm[I_N_BOX], box, dims)
    return mass


@numba.njit(cache=True, nogil=True, error_model="numpy")
def refresh(x, v, fpos, bdof, fs, st, s, raw, stats, box, box_ref, radii, prm, iprm, pairs,
            shift, dims):
    """Forces, Aux and status at the current coordinates (a fresh replica, a new list)."""
    n = x.shape[0]
    dim = len(dims)
    mass = _refresh_box(bdof, box_ref, prm, iprm, box, dims)
    for i in range(n):
        for a in range(dim):
            s[i, a] = x[i, a] / box_ref[a]
    _force_pass(v, fpos, bdof, fs, s, raw, stats, box, box_ref, radii, prm, iprm, pairs, shift,
                mass, dims)
    st[S_STATUS] = _status(fs, st[S_STEP], st[S_STATUS], prm, iprm)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _power(fv, vv, ff, dt, a_mix, n_pos, step, prm, iprm):
    """FIRE 2.0's step (1): from the power F·v the new dt, mixing a and n_pos, and the update's
    coefficients v_new = c_v v + c_f F, x_new = x + back v + dt v_new (``minimize.fire``)."""
    dt_max = prm[P_DT_MAX]
    uphill = fv <= 0.0
    if uphill:
        n_pos = 0
    else:
        n_pos += 1
    if (not uphill) and n_pos > iprm[I_N_DELAY]:
        dt = min(dt * prm[P_F_INC], dt_max)
        a_mix = a_mix * prm[P_F_A]
    elif uphill and step >= iprm[I_N_DELAY]:
        dt = max(dt * prm[P_F_DEC], dt_max * prm[P_DT_MIN_FRACTION])
        a_mix = prm[P_A_START]
    keep = 0.0 if uphill else 1.0
    v1 = math.sqrt(max(keep * vv + 2.0 * dt * keep * fv + dt * dt * ff, 0.0))
    mix = a_mix * v1 / math.sqrt(ff) if ff > 0.0 else 0.0
    c_v = (1.0 - a_mix) * keep
    c_f = (1.0 - a_mix) * dt + mix
    back = -0.5 * dt if uphill else 0.0
    return dt, a_mix, n_pos, c_v, c_f, back


@numba.njit(inline="always", cache=True, error_model="numpy")
def _move_droplet(i, x, v, fpos, s, ref_s, r0, r1, r2, l0, l1, l2, c_v, c_f, dt, back, max_step,
                  free2, dim):
    """``_move`` for droplet ``i``: returns its displacement² since the list was built."""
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
        si = xi / (r0 if a == 0 else (r1 if a == 1 else r2))
        s[i, a] = si
        ds = si - ref_s[i, a]
        ds = (ds - np.rint(ds)) * (l0 if a == 0 else (l1 if a == 1 else l2))
        dm2 += ds * ds
    return dm2


@numba.njit(inline="always", cache=True, error_model="numpy")
def _move(x, v, fpos, s, ref_s, box, box_ref, c_v, c_f, dt, back, max_step, dims):
    """FIRE's update of the droplets: the mixed Euler step, each droplet's displacement clipped
    to ``max_step``; their fractional positions; returns the largest displacement² since the
    list was built (``ref_s``)."""
    free2 = (0.99 * max_step) ** 2      # a droplet moving less is not clipped (scale exactly 1)
    dim = len(dims)
    # the boxes' entries in locals: the loop's stores could alias them for all the compiler knows
    r0, r1, r2 = box_ref[0], box_ref[1], box_ref[dim - 1]
    l0, l1, l2 = box[0], box[1], box[dim - 1]
    m2 = 0.0
    for i in range(x.shape[0]):
        m2 = _worse(m2, _move_droplet(i, x, v, fpos, s, ref_s, r0, r1, r2, l0, l1, l2, c_v, c_f,
                                      dt, back, max_step, free2, dim))
    return m2


@numba.njit(inline="always", cache=True, error_model="numpy")
def _box_step(bdof, c_v, c_f, dt, back, mass, n_box, prm):
    """FIRE's update of the box coordinates (the step clipped to ``P_MAX_BOX_STEP``)."""
    for c in range(n_box):
        vo = bdof[1, c]
        vn = c_v * vo + c_f * bdof[2, c]
        scale = min(1.0, prm[P_MAX_BOX_STEP] / max(abs(dt * vn) / mass, 1e-300))
        bdof[0, c] = bdof[0, c] + back * vo + scale * dt * vn
        bdof[1, c] = scale * vn


@numba.njit(inline="always", cache=True, error_model="numpy")
def _fire_box(fv, vv, ff, dt, a_mix, n_pos, step, prm, iprm, bdof, box_ref, mass, box, dims):
    """A step's start: FIRE's power step (``_power``), the box coordinates' update and the new
    box; returns ``_power``'s values."""
    dt, a_mix, n_pos, c_v, c_f, back = _power(fv, vv, ff, dt, a_mix, n_pos, step, prm, iprm)
    _box_step(bdof, c_v, c_f, dt, back, mass, iprm[I_N_BOX], prm)
    _box_of(bdof, box_ref, mass, iprm[I_N_BOX], box, dims)
    return dt, a_mix, n_pos, c_v, c_f, back


@numba.njit(inline="always", cache=True, error_model="numpy")
def _list_broken(m2, box, ref_box, prm, iprm, dims):
    """Whether the inner list may miss a touching pair (``neighbors.lists.list_margin``)."""
    if iprm[I_DENSE] != 0:
        return False
    rho = box[0] / ref_box[0]
    for a in range(1, len(dims)):
        rho = min(rho, box[a] / ref_box[a])
    return not _list_margin(math.sqrt(m2), rho, prm[P_SKIN], prm[P_CONTACT_MAX]) > 0.0


@numba.njit(inline="always", cache=True, error_model="numpy")
def _fire_end(fs, step, taken, status, m2, box, ref_box, prm, iprm, dims):
    """A step's end: the counters, then either the list no longer holds every pair that can
    touch (complete = 0: stop, the status as it was) or the new status."""
    step += 1
    taken += 1
    if _list_broken(m2, box, ref_box, prm, iprm, dims):
        return step, taken, status, 0
    return step, taken, _status(fs, step, status, prm, iprm), 1


@numba.njit(inline="always", cache=True, error_model="numpy")
def _fire_state(fs, st, box_ref, prm, dims):
    """FIRE's state at the start of a call: dt, a, n_pos, step, status, the box mass and the
    last force pass's F·v, v·v, F·F."""
    vref = 1.0
    for a in range(len(dims)):
        vref *= box_ref[a]
    return (fs[F_DT], fs[F_A], st[S_NPOS], st[S_STEP], st[S_STATUS],
            _box_mass(prm[P_BOX_MASS], vref), fs[F_FV], fs[F_VV], fs[F_FF])


@numba.njit(inline="always", cache=True, error_model="numpy")
def _fire_save(fs, st, dt, a_mix, n_pos, step, status, taken, complete):
    fs[F_DT] = dt
    fs[F_A] = a_mix
    st[S_NPOS] = n_pos
    st[S_STEP] = step
    st[S_STATUS] = status
    st[S_TAKEN] = taken
    st[S_COMPLETE] = complete


@numba.njit(cache=True, nogil=True, error_model="numpy")
def fire_run(x, v, fpos, bdof, fs, st, s, raw, stats, box, box_ref, ref_s, ref_box, radii, prm,
             iprm, pairs, shift, dims):
    """Up to ``iprm[I_BUDGET]`` FIRE 2.0 steps of one replica in place (``minimize.fire``'s
    ``fire_step`` with ``Problem``'s generalised forces, step limits and status), stopping when
    the replica stops or its inner list may no longer hold every touching pair
    (``neighbors.lists.list_margin``, against the list's reference ``ref_s``, ``ref_box``).

    Degrees of freedom: x = s·L_ref (N, d), and the box coordinates M ln(L/L_ref) in
    ``bdof`` = (x, v, F) × max(n_box, 1). Two passes over the droplets per step besides the
    pair kernel: the update (``_move``) and the force pass (``_force_pass``). ``radii``,
    ``shift`` and ``dims`` as in ``pair_forces``. ``threaded_kernels.fire_run_threaded``: the
    same steps on numba's threads."""
    dt, a_mix, n_pos, step, status, mass, fv, vv, ff = _fire_state(fs, st, box_ref, prm, dims)
    taken, complete = 0, 1
    while taken < iprm[I_BUDGET] and status == RUNNING:
        dt, a_mix, n_pos, c_v, c_f, back = _fire_box(fv, vv, ff, dt, a_mix, n_pos, step, prm,
                                                     iprm, bdof, box_ref, mass, box, dims)
        m2 = _move(x, v, fpos, s, ref_s, box, box_ref, c_v, c_f, dt, back, prm[P_MAX_STEP], dims)
        fv, vv, ff = _force_pass(v, fpos, bdof, fs, s, raw, stats, box, box_ref, radii, prm,
                                 iprm, pairs, shift, mass, dims)
        step, taken, status, complete = _fire_end(fs, step, taken, status, m2, box, ref_box, prm,
                                                  iprm, dims)
        if not complete:
            break
    _fire_save(fs, st, dt, a_mix, n_pos, step, status, taken, complete)
