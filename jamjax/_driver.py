"""The batched stage loop: runs FIRE chunks until every replica has stopped, stage by stage.

Each replica has its own schedule of (p̂, tol) stages — its own pressure continuation — so any
replicas that share the static structure (N, dimension, box degrees of freedom, pair method,
precision) can be minimised in one batch and still follow exactly the protocol of a single run:
a replica's trajectory does not depend on what it is batched with (list rebuilds, decided for
the whole batch, only add or drop pairs that are not in contact).
"""

from __future__ import annotations

import functools
import os
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._minimize import Params, Problem, Status
from ._neighbors import NEEDS_OUTER
from ._progress import Progress

__all__ = ["Schedule", "BatchResult", "minimise_batch", "resolution_floor"]

STALL_STEPS = 20_000    # no 2x progress for this long, near the resolution floor: stalled
STALL_FLOOR_FACTOR = 30.0
EXPECTED_PHI = 0.68     # lists are sized for this density when a packing is compressed
START_SLACK = 1.3       # extra list capacity while a random start rearranges
CALM_RESIDUAL = 1e-2    # below this residual the lists are re-sized tightly, once a stage


class Schedule(NamedTuple):
    """One replica's stages and parameters (reduced units)."""

    stages: tuple[tuple[float, float], ...]   # ((p̂, tol), ...); p̂ ignored at fixed volume
    alpha: float
    max_steps: int
    dt_max: tuple[float, ...]                 # per stage
    force_tol: float = 0.0                    # absolute max|F| criterion of the last stage
    pressure_tol: float | None = None         # |P/Π − 1| of the last stage (default: its tol)


class BatchResult(NamedTuple):
    s: np.ndarray          # (B, N, d) fractional positions
    box: np.ndarray        # (B, d)
    status: np.ndarray     # (B,) Status
    steps: np.ndarray      # (B,) total FIRE steps over all stages
    res_f: np.ndarray
    res_p: np.ndarray
    energy: np.ndarray
    history: list          # per replica: [{pressure_reduced, tolerance, steps, status}, ...]


@functools.lru_cache(maxsize=32)
def _init_fn(problem: Problem, batched_radii: bool):
    p_axes = Params(0, 0, 0, 0, 0, 0 if batched_radii else None, 0, 0)
    return jax.jit(jax.vmap(problem.init_replica, in_axes=(0, 0, p_axes)))


@functools.lru_cache(maxsize=32)
def _state_fn(problem: Problem):
    return jax.jit(jax.vmap(problem.state_of))


@functools.lru_cache(maxsize=32)
def _residuals_fn(problem: Problem):
    """(force, pressure) residuals of a batch, compiled (an eager vmap re-traces every chunk)."""
    return jax.jit(jax.vmap(problem.residuals))


def resolution_floor(dtype, box_max, mean_force, alpha):
    """The smallest force residual the precision can resolve.

    Positions are known to eps·L (L the box side), so an overlap δ — and with it a contact
    force — to a relative eps·L/δ; the net force on a droplet, a sum of such forces, cannot be
    balanced better than ~2 eps L / δ of ⟨f⟩. With ⟨f⟩ = (π δ)^α (R̃ ≈ 1), δ = ⟨f⟩^(1/α)/π.
    Near jamming δ ∝ p̂ and the floor rises: ≈ 3e-8 at p̂ = 1e-7 in float64 for L ≈ 7.
    """
    eps = float(np.finfo(dtype).eps)
    delta = np.maximum(np.asarray(mean_force, np.float64), 1e-300) ** (1.0 / alpha) / np.pi
    return 2.0 * eps * np.asarray(box_max) / delta


def _device(x, dtype) -> jax.Array:
    """``x`` as a device array of ``dtype``, converted on the host and transferred: no JAX op
    to trace (``jnp.asarray`` of a host array stages it through a compiled identity, one per
    shape and dtype)."""
    return jax.device_put(np.asarray(x, dtype))


def _volume_fraction(radii, box, problem: Problem) -> float:
    r = np.asarray(radii)
    r = np.broadcast_to(r[0] if r.ndim == 2 else r, (problem.n,))
    v = np.pi * r**2 if problem.dim == 2 else 4.0 / 3.0 * np.pi * r**3
    return float(np.sum(v) / np.prod(np.asarray(box)[0]))


def _stall_check(reps, status, residual, best, best_step, box, alpha, dtype):
    """Stop replicas whose residual has not halved in STALL_STEPS steps while within
    STALL_FLOOR_FACTOR of the resolution floor (they would otherwise run to the step cap)."""
    residual = np.asarray(residual, np.float64)
    step = np.asarray(reps.fire.step)
    better = residual < 0.5 * best
    best[better] = residual[better]
    best_step[better] = step[better]
    floor = resolution_floor(dtype, np.max(np.asarray(box), axis=1),
                             np.asarray(reps.fire.aux.mean_force), np.asarray(alpha))
    stalled = ((status == Status.RUNNING) & (step - best_step > STALL_STEPS)
               & (best < STALL_FLOOR_FACTOR * floor))
    if stalled.any():
        status = np.where(stalled, int(Status.STALLED), status)
        reps = reps._replace(status=jnp.asarray(status, jnp.int32))
    return reps, status


CHUNK_WORK = 5e6        # droplet-steps per chunk of the stage loop, at most (~2 s at N = 2000)
COMPACT_MIN_N = 1000    # batches of replicas this large shrink as their replicas finish


def _compaction(running: np.ndarray, n: int) -> np.ndarray | None:
    """Which replicas to keep when the batch should shrink, else None.

    A vmapped batch costs its size per step, whoever in it is still running; once half of it
    has stopped, the running replicas continue in a batch of the next power of two (padded
    with stopped ones, so a batch of 8 compiles for 8, 4, 2 and 1 at most). Only for large
    droplet counts, where a step's work, not its dispatch, dominates and a compile (per batch
    size) is paid back."""
    size, n_run = running.size, int(running.sum())
    if n < COMPACT_MIN_N or size < 2 or n_run == 0 or n_run > size // 2:
        return None
    target = 1 << (n_run - 1).bit_length()
    keep = running.copy()
    for b in np.nonzero(~running)[0][: target - n_run]:
        keep[b] = True
    return keep


def _take(tree, keep: np.ndarray):
    """The replicas ``keep`` (a boolean mask) of a batched pytree."""
    idx = jnp.asarray(np.nonzero(keep)[0])
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def _take_params(params: Params, keep: np.ndarray) -> Params:
    idx = jnp.asarray(np.nonzero(keep)[0])
    radii = params.radii[idx] if params.radii.ndim > 1 else params.radii
    return Params(*(a[idx] for a in params[:5]), radii, params.force_tol[idx],
                  params.pressure_tol[idx])


SPLIT_MIN_N = 1000      # map batches of replicas this large run one replica at a time
SORT_MIN_N = 8000       # one replica this large is minimised with its droplets in Morton order


def morton_order(s: np.ndarray, bits: int = 10) -> np.ndarray:
    """The permutation that puts fractional positions ``s`` (N, d) in Morton (Z-curve) order
    of a 2^bits grid: droplets close in space get close labels, so the pair kernel's reads and
    writes of partners stay in cache (what LAMMPS' ``atom_modify sort`` does). A stable sort:
    ties keep their order."""
    q = np.clip(np.floor(np.mod(s, 1.0) * (1 << bits)), 0, (1 << bits) - 1).astype(np.uint64)
    n, dim = q.shape
    code = np.zeros(n, np.uint64)
    for b in range(bits):
        for a in range(dim):
            code |= ((q[:, a] >> np.uint64(b)) & np.uint64(1)) << np.uint64(b * dim + a)
    return np.argsort(code, kind="stable")


def _spatially_sorted(problem: Problem, B: int) -> bool:
    """Whether a batch is minimised in Morton order (``morton_order``): one replica from
    ``SORT_MIN_N`` droplets on a neighbour list (measured: docs/performance.md §3; below that
    size the positions fit in cache and relabelling gains nothing). JAMJAX_SPATIAL_SORT=0
    turns it off. The result is returned in the caller's order."""
    return (B == 1 and problem.n >= SORT_MIN_N and problem.search.method != "dense"
            and os.environ.get("JAMJAX_SPATIAL_SORT", "1") != "0")


def minimise_batch(problem: Problem, schedules: Sequence[Schedule], s, box, radii, dtype, *,
                   label: str, progress: bool | None) -> BatchResult:
    """Minimise a batch: s (B, N, d) fractional, box (B, d), radii () / (N,) / (B, N)."""
    B = len(schedules)
    if B > 1 and problem.n >= SPLIT_MIN_N and problem.batch_mode() == "map":
        # On CPU, from ~1000 droplets a replica's step is its own work whatever it is batched
        # with, and a replica alone has the fastest loop (no batch axis, its own list
        # rebuilds and chunk lengths): the batch is run one replica after another.
        # benchmarks/ensembles.py, docs/performance.md §4.
        parts = [minimise_batch(problem, schedules[b:b + 1], np.asarray(s)[b:b + 1],
                                np.asarray(box)[b:b + 1],
                                np.asarray(radii)[b:b + 1] if np.ndim(radii) == 2 else radii,
                                dtype, label=f"{label} [{b + 1}/{B}]", progress=progress)
                 for b in range(B)]
        return BatchResult(*(np.concatenate([getattr(p, f) for p in parts])
                             for f in BatchResult._fields[:-1]),
                           [h for p in parts for h in p.history])
    if _spatially_sorted(problem, B):
        order = morton_order(np.asarray(s, np.float64)[0])
        r_np = np.asarray(radii)
        r_sorted = r_np[..., order] if r_np.ndim else r_np
        out = _minimise(problem, schedules, np.asarray(s)[:, order], box, r_sorted, dtype,
                        label=label, progress=progress)
        back = np.empty_like(order)
        back[order] = np.arange(order.size)
        return out._replace(s=out.s[:, back])
    return _minimise(problem, schedules, s, box, radii, dtype, label=label, progress=progress)


def _minimise(problem: Problem, schedules: Sequence[Schedule], s, box, radii, dtype, *,
              label: str, progress: bool | None) -> BatchResult:
    B = len(schedules)
    n_stages = max(len(sc.stages) for sc in schedules)
    # A replica with fewer stages repeats its last one: it is converged there already, so the
    # repetition takes no step.
    stages = [[sc.stages[min(k, len(sc.stages) - 1)] for sc in schedules] for k in range(n_stages)]
    dts = [[sc.dt_max[min(k, len(sc.stages) - 1)] for sc in schedules] for k in range(n_stages)]
    run = problem.make_runner()
    state_of = _state_fn(problem)
    residuals = _residuals_fn(problem)
    init = _init_fn(problem, jnp.ndim(radii) > 1)
    # Host arrays go to the device by transfer: every eager jnp op (jnp.asarray of a host
    # array too) costs a trace, a lowering and a cache load (~10 ms each in a fresh process).
    s = _device(s, dtype)
    box = _device(box, dtype)
    radii = _device(radii, dtype)
    alpha = _device([sc.alpha for sc in schedules], dtype)
    max_steps = np.array([sc.max_steps for sc in schedules], np.int64)
    steps_used = np.zeros(B, np.int64)
    final = np.full(B, int(Status.RUNNING))       # a replica that failed a stage stays stopped
    history: list[list[dict]] = [[] for _ in range(B)]
    bar = Progress(label, n_stages, min(st[1] for st in stages[-1]), enabled=progress)
    # A random start first rearranges violently and, at fixed pressure, densifies to
    # φ ≈ 0.64–0.7: the first lists are sized for that, and tightened once the motion calms.
    phi0 = _volume_fraction(radii, box, problem)
    shrink = min(1.0, phi0 / EXPECTED_PHI) ** (1.0 / problem.dim) if problem.n_box else 1.0
    search = problem.search
    vmapped = problem.batch_mode() == "vmap"   # a vmapped batch pays for its stopped replicas
    fused = problem.fused(dtype, problem.batch_mode() if B > 1 else "map")
    pl, capacity = search.allocate(s, box, radii, shrink=shrink, slack=START_SLACK)
    for k in range(n_stages):
        remaining = np.maximum(max_steps - steps_used, 0)
        last = [k >= len(sc.stages) - 1 for sc in schedules]
        tols = [tol for _, tol in stages[k]]
        pressures = [p for p, _ in stages[k]]
        params = Params(_device(pressures, dtype), alpha,
                        _device(tols, dtype), _device(dts[k], dtype),
                        _device(remaining, np.int32), radii,
                        _device([sc.force_tol if l else 0.0 for sc, l in zip(schedules, last)], dtype),
                        _device([sc.pressure_tol if l and sc.pressure_tol is not None else tol
                                 for sc, l, tol in zip(schedules, last, tols)], dtype))
        reps = init(s, box, params)
        frozen = final != Status.RUNNING
        if frozen.any():
            reps = reps._replace(status=_device(np.where(frozen, final, np.asarray(reps.status)),
                                                np.int32))
        bar.start_stage(k, float(np.min(pressures)))
        chunk, tightened = 200, False
        chunk_max = int(np.clip(CHUNK_WORK / (problem.n * B), 500, 50_000))
        best = np.full(B, np.inf)            # stall detection: best residual so far ...
        best_step = np.zeros(B, np.int64)    # ... and the step it was reached at
        # The batch may shrink (compaction): ``act`` are the replicas still in it, ``parked``
        # the ones taken out, with their final state.
        act, parked = np.arange(B), []
        p_act, r_act = params, radii
        shown = (steps_used.copy(), np.zeros(B), np.zeros(B), final.copy())
        while True:
            reps, pl = run(reps, pl, p_act, chunk)
            jax.block_until_ready(reps.status)
            if np.any(np.asarray(pl.error) != 0):
                s_a, box_a = state_of(reps)
                if np.all(np.isin(np.asarray(pl.error), (0, NEEDS_OUTER))):
                    pl = search.rebuild_lists(s_a, box_a, r_act, pl)
                if np.any(np.asarray(pl.error) != 0):
                    pl, capacity = search.allocate(s_a, box_a, r_act, slack=START_SLACK)
                continue
            res_f, res_p = residuals(reps.fire.aux, p_act._replace(radii=None))
            status = np.asarray(reps.status)
            running = status == Status.RUNNING
            worst = float(np.max(np.where(running, np.maximum(res_f, res_p), 0.0)))
            if worst < CALM_RESIDUAL and not tightened:
                tightened = True
                # The fused numba loop skips an idle slot for ~0.2 ns (an oversized list costs
                # it nothing measurable), so its lists are not re-sized: that would cost a new
                # allocation and a second trace and compile of the runner in every process.
                if search.oversized(pl, capacity) and not fused:
                    s_a, box_a = state_of(reps)
                    pl, capacity = search.allocate(s_a, box_a, r_act)
            b_act, bs_act = best[act], best_step[act]
            reps, status = _stall_check(reps, status, np.maximum(res_f, res_p), b_act, bs_act,
                                        state_of(reps)[1], p_act.alpha, dtype)
            best[act], best_step[act] = b_act, bs_act
            running = status == Status.RUNNING
            shown[0][act] = steps_used[act] + np.asarray(reps.fire.step)
            shown[1][act], shown[2][act], shown[3][act] = np.asarray(res_f), np.asarray(res_p), status
            bar.update(*shown)
            if not running.any():
                break
            # Chunks double up to a size fixed by the batch's work (never by the clock): where
            # a chunk ends, lists may be re-sized and stalls checked, so the trajectory must
            # not depend on how fast the machine is.
            chunk = min(2 * chunk, chunk_max)
            keep = _compaction(running, problem.n) if vmapped else None   # ``map`` skips them
            if keep is not None:
                parked.append((act[~keep], _take(reps, ~keep)))
                reps, pl, act = _take(reps, keep), _take(pl, keep), act[keep]
                p_act = _take_params(p_act, keep)
                r_act = p_act.radii
        if parked:   # the whole batch again, in its order
            order = np.argsort(np.concatenate([act] + [ix for ix, _ in parked]))
            reps = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[order], reps,
                                          *[r for _, r in parked])
            status = np.asarray(reps.status)
            if k + 1 < n_stages:
                s_all, box_all = state_of(reps)
                pl, capacity = search.allocate(s_all, box_all, radii)
        steps = np.asarray(reps.fire.step)
        steps_used += np.where(frozen, 0, steps)
        s, box = state_of(reps)
        for b, sc in enumerate(schedules):
            if not frozen[b] and k < len(sc.stages):
                history[b].append(dict(pressure_reduced=float(pressures[b]),
                                       tolerance=float(tols[b]), steps=int(steps[b]),
                                       status=Status(int(status[b])).name.lower()))
        final = np.where(status == Status.CONVERGED, final, status)
        if not np.any(final == Status.RUNNING):
            break
    bar.close()
    status = np.where(final == Status.RUNNING, Status.CONVERGED, final)
    res_f, res_p = residuals(reps.fire.aux, params._replace(radii=None))
    return BatchResult(np.asarray(s, np.float64), np.asarray(box, np.float64), status, steps_used,
                       np.asarray(res_f), np.asarray(res_p), np.asarray(reps.fire.aux.energy),
                       history)
