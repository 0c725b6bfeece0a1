"""The stage loop: minimises a batch with an engine, stage by stage, in chunks, until every
replica has stopped.

Each replica has its own schedule of (p̂, tol) stages — its own pressure continuation — so any
replicas that share the static structure can be minimised in one batch and still follow exactly
the protocol of a single run: an engine steps each replica on its own parameters, and list
rebuilds only add or drop pairs that are not in contact. Chunk lengths depend on the batch's
work, never on the clock, so a trajectory does not depend on how fast the machine is.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from ..backends.base import Engine
from ..minimize.problem import Params, Status
from ..physics import law
from .progress import Progress

__all__ = ["Schedule", "BatchResult", "minimise", "resolution_floor"]

STALL_STEPS = 20_000    # no 2x progress for this long, near the resolution floor: stalled
# Runs the precision limits hover at 1.0-1.1x the estimated floor (N = 128: float64 at
# p̂ = 1e-7, float32 at p̂ = 1e-3); an N = 8 000 last stage at p̂ = 1e-5 creeps at ~10x it for
# 250 000 steps (-4 % per 20 000) and converges: within 5x of the floor is "at the floor".
STALL_FLOOR_FACTOR = 5.0
STALL_AWAY_FACTOR = 10.0  # a residual this far above the best: a rearrangement, not a stall
CHUNK_WORK = 5e6        # droplet-steps per chunk, at most (~1 s at N = 2000)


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
    box: np.ndarray        # (B, d), or (B, d, d) box matrices
    status: np.ndarray     # (B,) Status
    steps: np.ndarray      # (B,) total steps over all stages
    res_f: np.ndarray
    res_p: np.ndarray
    energy: np.ndarray
    history: list          # per replica: [{pressure_reduced, tolerance, steps, status}, ...]
    backend: str = ""


def resolution_floor(dtype, box_max, mean_force, alpha, law_name="princen"):
    """The smallest force residual the precision can resolve.

    Positions are known to eps·L (L the box side), so an overlap δ — and with it a contact
    force — to a relative eps·L/δ; the net force on a droplet, a sum of such forces, cannot be
    balanced better than ~2 eps L / δ of ⟨f⟩, δ = ``law.typical_overlap`` (Princen's
    ⟨f⟩ = (π δ)^α with R̃ ≈ 1: δ = ⟨f⟩^(1/α)/π).
    Near jamming δ ∝ p̂ and the floor rises: ≈ 3e-8 at p̂ = 1e-7 in float64 for L ≈ 7.
    """
    eps = float(np.finfo(dtype).eps)
    delta = law.typical_overlap(np.maximum(np.asarray(mean_force, np.float64), 1e-300), alpha,
                                law_name)
    return 2.0 * eps * np.asarray(box_max) / delta


def stall_watch(best, since, residual, steps, floor):
    """One check of the stall rule, per replica (arrays of equal length; returns new ones).

    ``best`` is the best residual of the stage so far and ``since`` the step the current
    window began: when the residual halves the best, or climbs above ``STALL_AWAY_FACTOR``
    times it (the packing is rearranging, which is progress of its own), the window starts
    again. A replica is stalled when its window is
    longer than ``STALL_STEPS`` and its best residual is within ``STALL_FLOOR_FACTOR`` of the
    precision's resolution floor: it hovers there and cannot get lower. Returns
    (best, since, stalled)."""
    best, since = np.array(best, np.float64), np.array(since, np.int64)
    residual, steps = np.asarray(residual, np.float64), np.asarray(steps, np.int64)
    better = residual < 0.5 * best
    best[better] = residual[better]
    restart = better | (residual > STALL_AWAY_FACTOR * best)
    since[restart] = steps[restart]
    stalled = (steps - since > STALL_STEPS) & (best < STALL_FLOOR_FACTOR * np.asarray(floor))
    return best, since, stalled


def _stage_params(schedules, k: int, remaining, radii) -> Params:
    last = [k >= len(sc.stages) - 1 for sc in schedules]
    # a replica with fewer stages repeats its last one: it is converged there, so no step
    stage = [sc.stages[min(k, len(sc.stages) - 1)] for sc in schedules]
    tols = np.array([tol for _, tol in stage])
    return Params(
        pressure=np.array([p for p, _ in stage]), alpha=np.array([sc.alpha for sc in schedules]),
        tol=tols, dt_max=np.array([sc.dt_max[min(k, len(sc.stages) - 1)] for sc in schedules]),
        max_steps=np.asarray(remaining, np.int64), radii=radii,
        force_tol=np.array([sc.force_tol if l else 0.0 for sc, l in zip(schedules, last)]),
        pressure_tol=np.array([sc.pressure_tol if l and sc.pressure_tol is not None else t
                               for sc, l, t in zip(schedules, last, tols)]))


def minimise(engine: Engine, schedules: Sequence[Schedule], s, box, radii, dtype, *,
             label: str, progress: bool | None) -> BatchResult:
    """Minimise a batch: s (B, N, d) fractional, box (B, d) (or (B, d, d) box matrices),
    radii () / (N,) / (B, N)."""
    B, n = len(schedules), engine.problem.n
    n_stages = max(len(sc.stages) for sc in schedules)
    max_steps = np.array([sc.max_steps for sc in schedules], np.int64)
    alpha = np.array([sc.alpha for sc in schedules])
    steps_used = np.zeros(B, np.int64)
    final = np.full(B, int(Status.RUNNING))       # a replica that failed a stage stays stopped
    history: list[list[dict]] = [[] for _ in range(B)]
    last_tol = min(sc.stages[-1][1] for sc in schedules)
    bar = Progress(label, n_stages, last_tol, enabled=progress)
    chunk_max = int(np.clip(CHUNK_WORK / (n * B), 500, 50_000))
    state = None
    for k in range(n_stages):
        params = _stage_params(schedules, k, np.maximum(max_steps - steps_used, 0), radii)
        state = (engine.start(s, box, radii, params) if state is None
                 else engine.restage(state, params))
        frozen = final != Status.RUNNING
        if frozen.any():
            state = engine.stop(state, frozen, final)
        bar.start_stage(k, float(np.min(params.pressure)))
        chunk = 200
        best = np.full(B, np.inf)            # stall detection (stall_watch): best residual ...
        since = np.zeros(B, np.int64)        # ... and the step its window began
        while True:
            state = engine.run(state, chunk)
            rep = engine.report(state)
            residual = np.maximum(rep.res_f, rep.res_p)
            floor = resolution_floor(dtype, np.max(rep.box.reshape(B, -1), axis=1),
                                     rep.mean_force, alpha, engine.problem.law)
            best, since, stuck = stall_watch(best, since, residual, rep.steps, floor)
            stalled = (rep.status == Status.RUNNING) & stuck
            status = rep.status
            if stalled.any():
                status = np.where(stalled, int(Status.STALLED), rep.status)
                state = engine.stop(state, stalled, status)
            bar.update(steps_used + np.where(frozen, 0, rep.steps), rep.res_f, rep.res_p, status)
            if not np.any(status == Status.RUNNING):
                break
            chunk = min(2 * chunk, chunk_max)
        steps_used += np.where(frozen, 0, rep.steps)
        for b, sc in enumerate(schedules):
            if not frozen[b] and k < len(sc.stages):
                history[b].append(dict(pressure_reduced=float(params.pressure[b]),
                                       tolerance=float(params.tol[b]), steps=int(rep.steps[b]),
                                       status=Status(int(status[b])).name.lower()))
        final = np.where(status == Status.CONVERGED, final, status)
        s, box = engine.positions(state)
        if not np.any(final == Status.RUNNING):
            break
    bar.close()
    rep = engine.report(state)
    status = np.where(final == Status.RUNNING, Status.CONVERGED, final)
    return BatchResult(s, box, status, steps_used, rep.res_f, rep.res_p, rep.energy, history,
                       engine.name)
