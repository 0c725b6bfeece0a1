"""The numba engine for a box matrix (``Problem.tilted``: ``state.box = "triclinic"``, or a box
sheared by ``jamjax.shear``): the JAX engine's minimisation (``backends.jax``) by the serial
kernels of ``tilted_kernels``, on the host.

One pair list per replica, the pairs closer than R_i + R_j + ``ListSpec.skin`` from a host search
in fractional coordinates (``neighbors.tilted``), rebuilt when the kernels say that it may no
longer hold every pair that can touch (the displacement since the build and the box's stretch
bound); the dense list (N ≤ 64) is every pair at its minimum image. A triclinic stage starts
with any tilt past half a side flipped (``physics.box.flip``), as the JAX engine's does. Each
replica is stepped serially (``run.threads`` does not apply here) and in its own order.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..minimize.problem import UNJAMMED_FORCE, Params, Problem, Status
from ..neighbors.tilted import tilted_pairs
from ..physics import box as boxes
from ..physics.law import law_code
from . import kernels as K
from . import tilted_kernels as TK
from .base import Report
from .numba import NumbaEngine, kernel_report

__all__ = ["TiltedNumbaEngine"]


@dataclasses.dataclass(eq=False)
class _Replica:
    x: np.ndarray          # (N, d) H_ref s
    v: np.ndarray
    fpos: np.ndarray
    bdof: np.ndarray       # (3, max(n_box, 1)) box coordinate, velocity, force
    fs: np.ndarray         # kernels' float state
    tfs: np.ndarray        # the deviatoric stress
    st: np.ndarray         # kernels' int state
    H: np.ndarray          # (d, d) the box now
    H_ref: np.ndarray
    H_ref_inv: np.ndarray
    radii: np.ndarray
    prm: np.ndarray
    iprm: np.ndarray
    pairs: np.ndarray      # (2, P) int32
    ref_s: np.ndarray      # positions at the list's build
    H_build_inv: np.ndarray
    scratch: tuple         # s (N, d), raw forces (N, d), virial (d, d)
    tint: np.ndarray | None = None   # tilted_kernels' integer parameters


def _as_radii(r) -> np.ndarray:
    r = np.asarray(r, np.float64).reshape(-1)
    return np.array(r[0]) if r.size == 1 or np.all(r == r[0]) else r.copy()


class TiltedNumbaEngine:
    """``jamjax.backends.base.Engine`` for a box matrix, by numba kernels on the host."""

    name = "numba"

    def __init__(self, problem: Problem, *, threads: int = 1):
        if problem.integrator != "fire" or not problem.tilted:
            raise ValueError("TiltedNumbaEngine: FIRE in a box matrix (Problem.tilted)")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a whole number >= 1, not {threads!r}")
        self.problem = problem
        self.threads = 1

    def _prm(self, params: Params, b: int):
        pb, cfg = self.problem, self.problem.fire
        prm = np.zeros(K.N_FLOAT)
        for k, value in ((K.P_PRESSURE, params.pressure[b]), (K.P_ALPHA, params.alpha[b]),
                         (K.P_TOL, params.tol[b]), (K.P_DT_MAX, params.dt_max[b]),
                         (K.P_FORCE_TOL, params.force_tol[b]),
                         (K.P_PRESSURE_TOL, params.pressure_tol[b]), (K.P_SKIN, pb.pairs.skin),
                         (K.P_CONTACT_MAX, pb.pairs.contact_max), (K.P_BOX_MASS, pb.box_mass),
                         (K.P_MAX_STEP, cfg.max_step), (K.P_MAX_BOX_STEP, cfg.max_box_step),
                         (K.P_F_INC, cfg.f_inc), (K.P_F_DEC, cfg.f_dec),
                         (K.P_A_START, cfg.a_start), (K.P_F_A, cfg.f_a),
                         (K.P_DT_MIN_FRACTION, cfg.dt_min_fraction),
                         (K.P_UNJAMMED, UNJAMMED_FORCE)):
            prm[k] = value
        iprm = np.zeros(K.N_INT, np.int64)
        iprm[K.I_MAX_STEPS] = params.max_steps[b]
        iprm[K.I_UNIT] = params.alpha[b] == 1.0
        iprm[K.I_DENSE] = pb.pairs.method == "dense"
        iprm[K.I_N_DELAY] = cfg.n_delay
        iprm[K.I_N_BOX] = pb.n_box
        iprm[K.I_LAW] = law_code(pb.law)
        tint = np.zeros(TK.N_TINT, np.int64)
        tint[TK.T_N_BOX] = pb.n_box
        tint[TK.T_TRICLINIC] = pb.box_dof == "triclinic"
        return prm, iprm, tint

    # ------------------------------------------------------------------ lists
    def _build(self, rep: _Replica, s) -> None:
        pb = self.problem
        if pb.pairs.method == "dense":
            i, j = np.triu_indices(pb.n, 1)
            rep.pairs = np.ascontiguousarray(np.stack([i, j]).astype(np.int32))
        else:
            skin = pb.pairs.skin
            cand = tilted_pairs(s, rep.H, pb.pairs.contact_max + skin)
            if rep.radii.ndim:
                i, j = cand[:, 0], cand[:, 1]
                dr = boxes.minimum_image(s[i] - s[j], rep.H)
                keep = np.sqrt(np.einsum("pa,pa->p", dr, dr)) < rep.radii[i] + rep.radii[j] + skin
                cand = cand[keep]
            rep.pairs = np.ascontiguousarray(cand.T.astype(np.int32))
        rep.ref_s = s.copy()
        rep.H_build_inv = np.linalg.inv(rep.H)

    def _refresh(self, rep: _Replica) -> None:
        s, raw, W = rep.scratch
        TK.tilted_refresh(rep.x, rep.v, rep.fpos, rep.bdof, rep.fs, rep.tfs, rep.st, s, raw, W,
                          rep.H, rep.H_ref, rep.H_ref_inv, rep.radii, rep.prm, rep.iprm,
                          rep.tint, rep.pairs)

    def _at_rest(self, rep: _Replica, params: Params, b: int, s, H) -> None:
        """A new stage at rest at (s, H): H_ref = H."""
        rep.prm, rep.iprm, rep.tint = self._prm(params, b)
        rep.H_ref = H.copy()
        rep.H_ref_inv = np.linalg.inv(H)
        rep.H = H.copy()
        rep.x = np.ascontiguousarray(s @ H.T)
        rep.v = np.zeros_like(rep.x)
        rep.fpos = np.zeros_like(rep.x)
        rep.bdof = np.zeros((3, max(self.problem.n_box, 1)))
        rep.fs = np.zeros(K.N_FS)
        rep.tfs = np.zeros(TK.N_TFS)
        rep.fs[K.F_DT] = rep.prm[K.P_DT_MAX] * self.problem.fire.dt_start_fraction
        rep.fs[K.F_A] = self.problem.fire.a_start
        rep.st = np.array([0, 0, int(Status.RUNNING), 0, 1], np.int64)
        self._build(rep, s)
        self._refresh(rep)

    def _fractional(self, rep: _Replica) -> np.ndarray:
        return rep.x @ rep.H_ref_inv.T

    # ------------------------------------------------------------------ the interface
    def start(self, s, box, radii, params: Params) -> list[_Replica]:
        s = np.asarray(s, np.float64)
        box = np.asarray(box, np.float64)
        if box.ndim == 2:                     # side lengths given for a box matrix
            box = np.stack([np.diag(b) for b in box])
        radii = np.asarray(radii, np.float64)
        reps = []
        for b in range(s.shape[0]):
            sb = np.mod(s[b], 1.0)
            n, d = sb.shape
            rep = _Replica(*(None,) * 16, scratch=(np.zeros((n, d)), np.zeros((n, d)),
                                                   np.zeros((d, d))))
            rep.radii = _as_radii(radii[b] if radii.ndim == 2 else radii)
            self._at_rest(rep, params, b, sb, box[b].copy())
            reps.append(rep)
        return reps

    def restage(self, state: list[_Replica], params: Params) -> list[_Replica]:
        for b, rep in enumerate(state):
            s, H = self._fractional(rep), rep.H.copy()
            if self.problem.box_dof == "triclinic":
                s, H = (a[0] for a in boxes.flip_batch(s[None], H[None]))
            self._at_rest(rep, params, b, s, H)
        return state

    def run(self, state: list[_Replica], n_steps: int) -> list[_Replica]:
        for rep in state:
            left = int(n_steps)
            while left > 0 and rep.st[K.S_STATUS] == Status.RUNNING:
                rep.iprm[K.I_BUDGET] = left
                s, raw, W = rep.scratch
                TK.tilted_run(rep.x, rep.v, rep.fpos, rep.bdof, rep.fs, rep.tfs, rep.st, s, raw,
                              W, rep.H, rep.H_ref, rep.H_ref_inv, rep.ref_s, rep.H_build_inv,
                              rep.radii, rep.prm, rep.iprm, rep.tint, rep.pairs)
                left -= int(rep.st[K.S_TAKEN])
                if not rep.st[K.S_COMPLETE]:
                    self._build(rep, self._fractional(rep))
                    self._refresh(rep)
        return state

    def report(self, state: list[_Replica]) -> Report:
        dev = (np.array([r.tfs[TK.T_DEV] for r in state])
               if self.problem.box_dof == "triclinic" else None)
        return kernel_report(state, self.problem.n_box, [r.H for r in state], dev)

    stop = NumbaEngine.stop      # the kernels' int state, as the orthogonal engine's

    def positions(self, state: list[_Replica]) -> tuple[np.ndarray, np.ndarray]:
        return (np.stack([self._fractional(r) for r in state]),
                np.stack([r.H.copy() for r in state]))
