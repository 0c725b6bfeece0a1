"""The numba engine: the fast CPU engine, for the terms it supports.

Each replica lives in NumPy arrays on the host; the compiled kernels (``kernels``) step FIRE
until the replica stops or its inner pair list must be re-pruned, and this module's Python loop
re-prunes it (or rebuilds the outer list with the host cell list) and goes on. No JAX is
involved: the forward minimisation is outside differentiation, and its only product is the
final configuration.

Supports: contacts (α any, Princen's α = 1 without the power), the box at fixed pressure
(isotropic or orthorhombic) or fixed volume, and a column's walls and body force, in float64.
Damped dynamics (``run.protocol = "damped_md"``) and float32 are the JAX backend's. Replicas of
a batch are stepped one after another, each with its own lists (``ensemble(..., devices=k)``
runs k shards in threads: the kernels release the GIL); from ``SORT_MIN_N`` droplets each is
relabelled in Morton order while it is minimised (results come back in its own order).

The inner list's skin is tuned per replica as it runs (HOOMD-blue tunes its buffer the same
way): at each re-prune it is set so that, at the rate the droplets moved while the last list
held, the new list lasts ~``LIST_LIFETIME`` steps, between ``MIN_SKIN`` and the problem's
``ListSpec.skin``; a list that outlives that by far is re-pruned early with a narrower skin.
A narrow skin leaves fewer non-touching pairs in the force loop (at a jammed N = 2000 packing
8 990 pairs at skin 0.2, 6 719 at 0.02, for 5 950 contacts; the pass 1.3–1.5x faster on the
Intel Xeon: benchmarks/studies/pair_pass.py), and a re-prune costs about three steps. The
trajectory does not depend on it: every list holds every touching pair, in the same order, so
the forces are the same to the bit.

``threads`` > 1 (``run.threads``) steps each replica with the threaded passes
(``threaded_kernels``) on that many of numba's threads (set for the engine's own calls and
restored after them), its lists too (the outer cell list in chunks of cells, the re-prune in
chunks of the outer list): the same numbers as one thread, to the bit, on any number of threads,
so a seed gives the same packing however many threads step it: from ``THREADS_MIN_N``
droplets the kernels take the sums (the virial, FIRE's F·v, v·v, F·F) per block of
``SUM_BLOCK`` droplets and add the blocks' sums in turn, on one thread as on many. Below
``THREADS_MIN_N`` droplets a replica is stepped serially whatever ``threads`` says (a step is
too short to share), with one running sum. numba's threading layer is numba's choice
(``NUMBA_THREADING_LAYER``; by default tbb, else OpenMP, else its own workqueue); with the
``tbb`` wheel installed (``pip install 'jamjax[threads]'``) the engine makes tbb findable
(``_tbb_findable``): two threads take ~176 µs a step there at N = 8 000 against ~206 on
OpenMP (AMD EPYC, docs/performance.md §7). workqueue does not allow two threads to launch parallel
work at once, so there the engine's threaded calls take turns (``ensemble(..., devices=k)``).
K threads want K idle cores: a thread that waits for a descheduled one waits a time slice.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading

import numpy as np

from ..minimize.problem import UNJAMMED_FORCE, Params, Problem, Status, residuals
from ..neighbors.cells import morton_order, periodic_pairs
from ..neighbors.lists import bucket, list_margin
from ..physics.law import law_code
from . import kernels as K
from . import list_kernels as LK
from . import threaded_kernels as TK
from .base import Report

__all__ = ["NumbaEngine", "forces_and_virial", "SORT_MIN_N"]

SORT_MIN_N = 8000   # one replica this large is minimised with its droplets in Morton order
LIST_LIFETIME = 100  # steps an inner list is sized to last (its skin tuned to the motion)
MIN_SKIN = 0.01     # the narrowest inner skin (reduced length)
# a replica smaller than this is stepped serially whatever ``threads`` says: below SORT_MIN_N the
# droplets are not in Morton order, most pairs would cross chunks and be computed twice
THREADS_MIN_N = SORT_MIN_N
# the threaded passes' chunks per thread (numba hands each thread an equal run of them; more
# chunks only add crossing pairs, computed twice; no effect on results)
CHUNKS_PER_THREAD = 1
# from THREADS_MIN_N droplets the kernels sum (virial, FIRE's products) per block of this many
# droplets and add the blocks' sums in turn (kernels.I_BLOCK), on one thread or many: the order
# the threads can share without a serial pass over every pair
SUM_BLOCK = 128
_LAUNCH = threading.Lock()  # the workqueue layer's launches, one at a time


@dataclasses.dataclass(eq=False)
class _Replica:
    """One replica's arrays (mutated in place by the kernels). Per-droplet arrays are in the
    engine's order (``order``: the caller's index of each row, or None)."""

    x: np.ndarray          # (N, d) s · L_ref
    v: np.ndarray
    fpos: np.ndarray       # generalised forces on x
    bdof: np.ndarray       # (3, max(n_box, 1)) box coordinate, velocity, force
    fs: np.ndarray         # (N_FS,) dt, a, pressure, ⟨f⟩, max|F|, U, contacts, F·v, v·v, F·F
    st: np.ndarray         # (5,) n_pos, step, status, steps taken, list complete
    box_ref: np.ndarray    # (d,) L_ref
    radii: np.ndarray      # () equal radii, or (N,)
    prm: np.ndarray        # (N_FLOAT,)
    iprm: np.ndarray       # (N_INT,)
    inner: np.ndarray      # (2, cap) int32
    shift: np.ndarray      # (d, cap) each listed pair's periodic image; (0,) for the dense list
    ref_s: np.ndarray      # (N, d) positions at the last inner build
    ref_box: np.ndarray
    outer: np.ndarray      # (2, P) int32
    outer_s: np.ndarray
    outer_box: np.ndarray
    order: np.ndarray | None
    scratch: tuple         # s (N, d), raw forces (N, d), stats (d + 3,), box (d,)
    skin: float = 0.0      # the inner list's skin (tuned: module docstring)
    age: int = 0           # steps since the inner list was pruned
    # the listed pairs alone, (2, count) and (d, count): what the kernels loop over. ``inner``
    # keeps its capacity (sized when the skin was widest) so that a re-prune need not
    # allocate; its padding slots, ~40 % of them once the skin has narrowed, would cost the
    # pair loop ~5 % of a step at N = 2000 to skip one by one.
    live: np.ndarray | None = None
    live_shift: np.ndarray | None = None
    work: tuple = ()       # threaded_kernels.threaded_work's buffers (threaded), or () (serial)


def _tbb_findable() -> None:
    """Where numba has not started its threads yet and the ``tbb`` wheel's libtbb sits in this
    environment's lib/ (``pip install tbb``; numba's tbb layer looks for it on the loader's
    path only), load it, so that numba's own first choice of layer, tbb, is found: two threads
    step N = 8 000 droplets in ~176 µs a step on it, ~206 on OpenMP (libgomp, its default wait
    policy; medians of 8 alternating rounds of benchmarks/studies/thread_steps.py, AMD EPYC),
    and workqueue's launches cost ~30-70 µs each. A layer the user chose
    (NUMBA_THREADING_LAYER) or one numba already runs is left alone."""
    import ctypes
    import os
    import sys

    import numba

    try:
        numba.threading_layer()
        return                       # numba's threads run already: its layer is chosen
    except ValueError:
        pass
    if numba.config.THREADING_LAYER not in ("default", "tbb", "safe", "threadsafe", "forksafe"):
        return
    lib = os.path.join(sys.prefix, "lib", "libtbb.so.12")
    if os.path.exists(lib):
        try:
            ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
        except OSError:
            pass


def _pool_size() -> int:
    """The threads numba's pool has (NUMBA_NUM_THREADS; read without starting the pool)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def _as_radii(r) -> np.ndarray:
    """Equal radii as a 0-d array (the kernels then fold the per-pair branch away), else (N,)."""
    r = np.asarray(r, np.float64).reshape(-1)
    return np.array(r[0]) if r.size == 1 or np.all(r == r[0]) else r.copy()


def kernel_report(state, n_box: int, boxes, deviatoric=None) -> Report:
    """The Report of replicas whose kernels keep their state in ``fs`` and ``st`` (the
    orthogonal and the box-matrix numba engines): ``boxes`` per replica, ``deviatoric`` a box
    matrix's largest |σ_ab − P δ_ab| per replica, or None."""
    fs = np.stack([r.fs for r in state])
    st = np.stack([r.st for r in state])
    target = np.array([r.prm[K.P_PRESSURE] for r in state])
    res_f, res_p = residuals(fs[:, K.F_MAX], fs[:, K.F_MEAN], fs[:, K.F_NC],
                             fs[:, K.F_PRESSURE], target, n_box, np, deviatoric)
    return Report(st[:, K.S_STEP].copy(), st[:, K.S_STATUS].copy(), res_f, res_p,
                  fs[:, K.F_MEAN].copy(), fs[:, K.F_MAX].copy(), fs[:, K.F_ENERGY].copy(),
                  np.stack([np.array(b, copy=True) for b in boxes]))


class NumbaEngine:
    """``jamjax.backends.base.Engine`` by numba kernels on the host (float64)."""

    name = "numba"

    def __init__(self, problem: Problem, *, sort_min_n: int = SORT_MIN_N, threads: int = 1,
                 threads_min_n: int | None = None):
        if problem.integrator != "fire":
            raise ValueError(f"the numba backend runs FIRE only, not {problem.integrator!r}")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a whole number >= 1, not {threads!r}")
        self.problem = problem
        self.sort_min_n = sort_min_n
        self.dims = (0,) * problem.dim    # the dimension as a type (kernels.fire_run)
        small = problem.n < (THREADS_MIN_N if threads_min_n is None else threads_min_n)
        self.threads = 1 if small else int(threads)    # the threaded passes' chunks follow it
        self.block = 0 if small else SUM_BLOCK          # the sums' order (kernels.I_BLOCK)
        # numba's pool has NUMBA_NUM_THREADS threads (the cores, by default): at most that many
        # run at once (the same numbers on any number)
        self.numba_threads = min(self.threads, _pool_size())
        self._chunks = max(1, int(CHUNKS_PER_THREAD * self.threads))    # droplet chunks

    # ------------------------------------------------------------------ set-up
    def _prm(self, params: Params, b: int) -> tuple[np.ndarray, np.ndarray]:
        pb, cfg = self.problem, self.problem.fire
        spec = pb.pairs
        col = pb.column
        prm = np.zeros(K.N_FLOAT)
        for k, value in ((K.P_PRESSURE, params.pressure[b]), (K.P_ALPHA, params.alpha[b]),
                         (K.P_TOL, params.tol[b]), (K.P_DT_MAX, params.dt_max[b]),
                         (K.P_FORCE_TOL, params.force_tol[b]),
                         (K.P_PRESSURE_TOL, params.pressure_tol[b]), (K.P_SKIN, spec.skin),
                         (K.P_CONTACT_MAX, spec.contact_max), (K.P_BOX_MASS, pb.box_mass),
                         (K.P_MAX_STEP, cfg.max_step), (K.P_MAX_BOX_STEP, cfg.max_box_step),
                         (K.P_F_INC, cfg.f_inc), (K.P_F_DEC, cfg.f_dec),
                         (K.P_A_START, cfg.a_start), (K.P_F_A, cfg.f_a),
                         (K.P_DT_MIN_FRACTION, cfg.dt_min_fraction),
                         (K.P_UNJAMMED, UNJAMMED_FORCE),
                         (K.P_HEIGHT, col.height if col else 0.0),
                         (K.P_BOND, col.bond if col else 0.0)):
            prm[k] = value
        iprm = np.zeros(K.N_INT, np.int64)
        iprm[K.I_MAX_STEPS] = params.max_steps[b]
        iprm[K.I_UNIT] = params.alpha[b] == 1.0
        iprm[K.I_DENSE] = spec.method == "dense"
        iprm[K.I_N_DELAY] = cfg.n_delay
        iprm[K.I_N_BOX] = pb.n_box
        iprm[K.I_COLUMN] = col is not None
        iprm[K.I_LAW] = law_code(pb.law)
        iprm[K.I_BLOCK] = self.block
        return prm, iprm

    def _at_rest(self, rep: _Replica, params: Params, b: int) -> None:
        """A new stage at rest where the replica is: L_ref = the current box."""
        rep.prm, rep.iprm = self._prm(params, b)
        rep.prm[K.P_SKIN] = rep.skin
        box = rep.scratch[3]
        s = rep.x / rep.box_ref
        rep.box_ref = box.copy()
        rep.x = s * rep.box_ref
        rep.v = np.zeros_like(rep.x)
        rep.bdof = np.zeros_like(rep.bdof)
        rep.fs = np.zeros(K.N_FS)
        rep.fs[K.F_DT] = rep.prm[K.P_DT_MAX] * self.problem.fire.dt_start_fraction
        rep.fs[K.F_A] = self.problem.fire.a_start
        rep.st = np.array([0, 0, int(Status.RUNNING), 0, 1], np.int64)
        self._ensure_lists(rep)
        self._refresh(rep)

    def _start(self, s, box, radii, params: Params) -> list[_Replica]:
        pb = self.problem
        s = np.asarray(s, np.float64)
        box = np.asarray(box, np.float64)
        radii = np.asarray(radii, np.float64)
        reps = []
        for b in range(s.shape[0]):
            sb = np.mod(s[b], 1.0)
            rb = _as_radii(radii[b] if radii.ndim == 2 else radii)
            order = None
            if pb.n >= self.sort_min_n and pb.pairs.method != "dense":
                order = morton_order(sb)
                sb = sb[order]
                rb = rb[order] if rb.ndim else rb
            n, d = sb.shape
            scratch = (np.zeros((n, d)), np.zeros((n, d)), np.zeros(d + 3), box[b].copy())
            rep = _Replica(x=sb * box[b], v=np.zeros((n, d)), fpos=np.zeros((n, d)),
                           bdof=np.zeros((3, max(pb.n_box, 1))), fs=np.zeros(K.N_FS),
                           st=np.zeros(5, np.int64), box_ref=box[b].copy(), radii=rb,
                           prm=np.zeros(K.N_FLOAT), iprm=np.zeros(K.N_INT, np.int64),
                           inner=np.zeros((2, 0), np.int32), shift=np.zeros(0),
                           ref_s=sb.copy(),
                           ref_box=box[b].copy(), outer=np.zeros((2, 0), np.int32),
                           outer_s=sb.copy(), outer_box=box[b].copy(), order=order,
                           scratch=scratch, skin=pb.pairs.skin)
            self._build_outer(rep, sb, box[b])
            self._prune(rep, sb, box[b], rep.skin)
            self._at_rest(rep, params, b)
            reps.append(rep)
        return reps

    # ------------------------------------------------------------------ lists
    def _build_outer(self, rep: _Replica, s, box) -> None:
        spec = self.problem.pairs
        if spec.method == "dense":
            i, j = np.triu_indices(self.problem.n, 1)
            rep.outer = np.ascontiguousarray(np.stack([i, j]).astype(np.int32))
        else:
            rep.outer = np.ascontiguousarray(periodic_pairs(s * box, box, spec.outer_cutoff,
                                                            chunks=self._chunks).T)
        rep.outer_s, rep.outer_box = s.copy(), box.copy()

    def _prune(self, rep: _Replica, s, box, skin: float) -> None:
        spec = self.problem.pairs
        if spec.method == "dense":
            rep.inner, rep.shift = rep.outer, np.zeros(0)   # the minimum image per pair
            rep.live, rep.live_shift = rep.inner, rep.shift
        elif self.threads > 1:      # the kept pairs straight into arrays of their size
            rep.live, rep.live_shift = TK.prune_threaded(s, box, rep.radii, rep.outer, skin,
                                                         self._chunks)
        else:
            if rep.shift.shape != (s.shape[1], rep.inner.shape[1]):
                rep.shift = np.zeros((s.shape[1], rep.inner.shape[1]))
            count = LK.prune(s, box, rep.radii, rep.outer, skin, rep.inner, rep.shift)
            if count > rep.inner.shape[1]:
                cap = bucket(spec.capacity_factor * count + 16)
                rep.inner, rep.shift = np.zeros((2, cap), np.int32), np.zeros((s.shape[1], cap))
                LK.prune(s, box, rep.radii, rep.outer, skin, rep.inner, rep.shift)
            rep.live = np.ascontiguousarray(rep.inner[:, :count])
            rep.live_shift = np.ascontiguousarray(rep.shift[:, :count])
        rep.work = self._work(rep)
        rep.ref_s, rep.ref_box = s.copy(), box.copy()
        rep.skin, rep.age = skin, 0
        rep.prm[K.P_SKIN] = skin

    def _work(self, rep: _Replica) -> tuple:
        if self.threads == 1:
            return ()
        work = TK.threaded_work(rep.live, self.problem.n, self._chunks, self.block,
                                rep.work or None)
        return () if work is None else work

    def _margin(self, rep: _Replica, s, box, ref_s, ref_box, skin) -> float:
        rho = float(np.min(box / ref_box))
        return float(list_margin(LK.max_displacement(s, box, ref_s), rho, skin,
                                 self.problem.pairs.contact_max))

    def _ensure_lists(self, rep: _Replica, early: bool = False) -> bool:
        """Re-prune the inner list (from the outer one while it holds, else from a new outer
        list) unless it still holds every pair that can touch; with ``early``, also a list
        that has lasted over 4 ``LIST_LIFETIME`` steps if its skin would now be under half as
        wide. The new skin: the margin the last list used up, per step, times
        ``LIST_LIFETIME`` (module docstring). Returns whether the list was re-pruned."""
        spec = self.problem.pairs
        if spec.method == "dense":
            return False
        s, box = rep.x / rep.box_ref, rep.scratch[3]
        margin = self._margin(rep, s, box, rep.ref_s, rep.ref_box, rep.skin)
        if margin > 0 and not (early and rep.age > 4 * LIST_LIFETIME and rep.skin > MIN_SKIN):
            return False
        used = max(rep.skin - margin, 0.0) / max(rep.age, 1)
        skin = float(np.clip(used * LIST_LIFETIME, MIN_SKIN, spec.skin))
        if margin > 0 and not skin < 0.5 * rep.skin:
            return False
        if self._margin(rep, s, box, rep.outer_s, rep.outer_box, spec.outer_skin) < skin:
            self._build_outer(rep, s, box)
        self._prune(rep, s, box, skin)
        return True

    def _refresh(self, rep: _Replica) -> None:
        s, raw, stats, box = rep.scratch
        args = (rep.x, rep.v, rep.fpos, rep.bdof, rep.fs, rep.st, s, raw, stats, box,
                rep.box_ref, rep.radii, rep.prm, rep.iprm, rep.live, rep.live_shift, self.dims)
        if rep.work:
            TK.refresh_threaded(*args, rep.work, rep.radii.reshape(-1),
                                (0,) if rep.radii.ndim == 0 else ())
        else:
            K.refresh(*args)

    # ------------------------------------------------------------------ stepping
    @contextlib.contextmanager
    def _threads(self):
        """numba's threads for this engine's calls (numba's setting is per calling thread), and
        on the workqueue layer the launch lock; both as they were afterwards."""
        if self.threads == 1:
            yield
            return
        import numba

        _tbb_findable()
        before = numba.get_num_threads()
        lock = _LAUNCH if numba.threading_layer() == "workqueue" else contextlib.nullcontext()
        with lock:
            numba.set_num_threads(self.numba_threads)
            try:
                yield
            finally:
                numba.set_num_threads(before)

    def start(self, s, box, radii, params: Params) -> list[_Replica]:
        with self._threads():
            return self._start(s, box, radii, params)

    def restage(self, state: list[_Replica], params: Params) -> list[_Replica]:
        with self._threads():
            for b, rep in enumerate(state):
                self._at_rest(rep, params, b)
        return state

    def run(self, state: list[_Replica], n_steps: int) -> list[_Replica]:
        with self._threads():
            return self._run(state, n_steps)

    def _run(self, state: list[_Replica], n_steps: int) -> list[_Replica]:
        for rep in state:
            if rep.st[K.S_STATUS] == Status.RUNNING and self._ensure_lists(rep, early=True):
                self._refresh(rep)       # the same forces, to the bit (the list holds them all)
            left = int(n_steps)
            while left > 0 and rep.st[K.S_STATUS] == Status.RUNNING:
                rep.iprm[K.I_BUDGET] = left
                s, raw, stats, box = rep.scratch
                args = (rep.x, rep.v, rep.fpos, rep.bdof, rep.fs, rep.st, s, raw, stats, box,
                        rep.box_ref, rep.ref_s, rep.ref_box, rep.radii, rep.prm, rep.iprm,
                        rep.live, rep.live_shift, self.dims)
                if rep.work:
                    TK.fire_run_threaded(*args, rep.work, rep.radii.reshape(-1),
                                        (0,) if rep.radii.ndim == 0 else ())
                else:
                    K.fire_run(*args)
                left -= int(rep.st[K.S_TAKEN])
                rep.age += int(rep.st[K.S_TAKEN])
                if not rep.st[K.S_COMPLETE]:
                    # the last forces may miss a pair: new lists, then forces and status again
                    self._ensure_lists(rep)
                    self._refresh(rep)
        return state

    def report(self, state: list[_Replica]) -> Report:
        return kernel_report(state, self.problem.n_box, [r.scratch[3] for r in state])

    def stop(self, state: list[_Replica], mask, status) -> list[_Replica]:
        for rep, m, code in zip(state, mask, status):
            if m:
                rep.st[K.S_STATUS] = int(code)
        return state

    def positions(self, state: list[_Replica]) -> tuple[np.ndarray, np.ndarray]:
        out = []
        for rep in state:
            s = rep.x / rep.box_ref
            if rep.order is not None:
                back = np.empty_like(s)
                back[rep.order] = s
                s = back
            out.append(s)
        return np.stack(out), np.stack([r.scratch[3].copy() for r in state])


def forces_and_virial(s, box, radii, alpha, pairs, column=None, law_name="princen") -> ForceResult:
    """``jamjax.physics.forces_and_virial`` (plus ``column_forces`` for a column) by the
    numba kernels, on NumPy arrays: what the engine's force pass computes."""
    from ..physics.pairs import ForceResult   # JAX's module: imported only here

    s = np.ascontiguousarray(s, np.float64)
    n, d = s.shape
    box = np.asarray(box, np.float64)
    radii = _as_radii(radii)
    force, stats = np.zeros((n, d)), np.zeros(d + 3)
    unit = float(alpha) == 1.0
    dims = (0,) * d
    K.pair_forces(s, box, radii, float(alpha), unit, law_code(law_name) != 0,
                  np.ascontiguousarray(pairs, np.int32), np.zeros(0), force, stats, dims)
    if column is not None:
        K.column_terms(s, box, radii, float(alpha), unit, float(column.height),
                       float(column.bond), force, stats, dims)
    return ForceResult(force, stats[:d].copy(), stats[d], stats[d + 1], stats[d + 2])
