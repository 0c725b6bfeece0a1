"""Ensembles: many replicas minimised as one batch — the one batching entry point (``jamjax
sweep`` calls it too).

Replicas share one static problem (and, on the JAX backend, one compiled minimiser); each
follows its own protocol and stops on its own criteria. Pooled observables combine the contacts
of all replicas, each normalised by its own mean force, as one would pool the forces of several
experimental samples.

JAX is imported only where a batch uses it (the JAX engine, JAX keys, devices), and computes in
``jax.enable_x64(True)`` there (the JAX engine's methods enter it).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Sequence

import numpy as np

from .. import observables as obs
from ..scene import Scene, SceneError, load_scene
from ..results import Packing
from . import schedule as sch
from .driver import BatchResult, minimise
from .jam import batch_radii, run_protocol, to_packing
from .setup import Setup, dtype_of, engine_of, problem_of, setup

__all__ = ["Ensemble", "ensemble", "relax_ensemble", "replica_keys", "static_key"]


def replica_keys(scene: Scene, keys) -> list:
    """Normalise ``keys``: an int B (seeds run.seed … run.seed + B − 1), a sequence of int
    seeds, or a batch of PRNG keys."""
    if isinstance(keys, (int, np.integer)):
        if keys < 1:
            raise SceneError(f"keys = {keys}: the number of replicas must be >= 1")
        return [scene.run.seed + k for k in range(int(keys))]
    jax = sys.modules.get("jax")      # a JAX array of keys implies a loaded JAX
    if jax is not None and isinstance(keys, jax.Array):
        if keys.ndim >= 1 and not jax.numpy.issubdtype(keys.dtype, jax.numpy.integer):
            return list(keys)  # typed PRNG keys
        if keys.ndim == 2:
            return [keys[b] for b in range(keys.shape[0])]  # raw uint32 keys, (B, 2)
    keys = list(keys)
    if not keys:
        raise SceneError("keys: at least one replica is needed")
    return keys


def static_key(scene: Scene) -> tuple:
    """What replicas minimised in one batch must share (the rest may differ per replica)."""
    r, m = scene.run, scene.material
    return (scene.particles.n, r.dimension, scene.fixed_pressure, scene.state.box, r.pairs,
            r.precision, r.protocol, r.backend, scene.column,
            (m.viscosity_Pa_s, m.density_kg_per_m3) if r.protocol == "damped_md" else None)


@dataclasses.dataclass(frozen=True, eq=False)
class Ensemble(Sequence):
    """The packings of an ensemble, in replica order, with batched views and pooled statistics."""

    packings: tuple[Packing, ...]
    wall_s: float

    def __len__(self) -> int:
        return len(self.packings)

    def __getitem__(self, k):
        return self.packings[k]

    @property
    def converged(self) -> np.ndarray:
        return np.array([p.converged for p in self.packings])

    @property
    def steps(self) -> np.ndarray:
        return np.array([p.steps for p in self.packings])

    @property
    def positions(self) -> np.ndarray:
        """(B, N, d) reduced positions."""
        return np.stack([p.positions for p in self.packings])

    @property
    def boxes(self) -> np.ndarray:
        return np.stack([p.box for p in self.packings])

    def pooled_forces(self, force_bearing_only: bool = True) -> np.ndarray:
        """f/⟨f⟩ of every (force-bearing) contact of every replica, each replica normalised by
        its own mean."""
        parts = [obs.normalized_forces(p, force_bearing_only) for p in self.packings]
        return np.concatenate(parts) if parts else np.zeros(0)

    def fit_force_distribution(self) -> obs.GammaFit:
        """The paper's Gamma fit of the pooled P(f)."""
        return obs.fit_gamma(self.pooled_forces())

    def table(self) -> list[dict]:
        """One row per replica: φ, Z, rattlers, pressure, n, steps, converged."""
        rows = []
        for p in self.packings:
            fit = obs.fit_force_distribution(p)
            rows.append(dict(seed=p.seed, converged=p.converged, status=p.status, steps=p.steps,
                             phi=obs.volume_fraction(p), Z=obs.coordination(p, False),
                             Z_no_rattlers=obs.coordination(p),
                             n_rattlers=int(np.sum(obs.rattlers(p))),
                             pressure_Pa=obs.pressure(p) * p.units.pressure_Pa,
                             fit_n=fit.n, fit_n_err=fit.n_err, wall_s=p.wall_s))
        return rows


def _shards(devices, engine_name: str, B: int) -> list:
    """Where the shards of a batch run: [None] (one batch, here); on the JAX backend the first
    k local devices (an int k) or the given devices; on the numba backend k host threads."""
    if devices is None:
        return [None]
    if engine_name == "numba":
        k = int(devices) if isinstance(devices, (int, np.integer)) else len(devices)
        if k < 1:
            raise SceneError(f"devices = {devices}: at least one is needed")
        return [None] * min(k, B)
    import jax

    if isinstance(devices, (int, np.integer)):
        local = jax.local_devices()
        if not 1 <= devices <= len(local):
            raise SceneError(
                f"devices = {devices}: this process has {len(local)} local JAX device(s) (on "
                f"CPU, XLA_FLAGS=--xla_force_host_platform_device_count={devices} before JAX "
                f"starts gives {devices})")
        return local[:devices]
    return list(devices)


def _concat(parts: list[BatchResult]) -> BatchResult:
    """One BatchResult from per-shard ones, in replica order."""
    arrays = [np.concatenate([getattr(r, f) for r in parts]) for f in BatchResult._fields[:7]]
    return BatchResult(*arrays, [h for r in parts for h in r.history], parts[0].backend)


def ensemble(scene: Scene | str | Sequence[Scene], keys, *, backend: str | None = None,
             progress: bool | None = None, devices=None, batching: str = "auto") -> Ensemble:
    """Jam ``len(keys)`` replicas of ``scene`` together, as one batch.

    ``keys``: an int B (seeds ``run.seed`` …), a sequence of int seeds, or PRNG keys.
    ``scene`` may also be a sequence of scenes, one per key, that agree on what a batch shares
    (``static_key``: N, dimension, box, pairs, precision, protocol, backend); pressures, α,
    tolerances and size distributions may differ. Replicas with random radii (gaussian, file)
    each get their own; the reduced pressure p̂ = Π⟨R⟩/σ is then per replica, since ⟨R⟩ is.

    ``backend`` overrides run.backend; ``batching`` (the JAX backend: ``vmap``, ``map`` or
    ``auto``) how a batch steps. ``devices`` splits the replicas into k contiguous shards run
    concurrently: on the JAX backend one per device (an int k: the first k local devices, or a
    list of devices), on the numba backend k host threads. A shard is a smaller batch: results
    agree with the unsharded run to rounding (then the descent may drift: the same kind of
    packing, not the same bits).

    Example::

        >>> ens = jamjax.ensemble(jamjax.Scene.preset("bidisperse"), 4)   # doctest: +SKIP
        >>> ens.converged, ens.fit_force_distribution().n                 # doctest: +SKIP
    """
    single = isinstance(scene, (Scene, str)) or not isinstance(scene, Sequence)
    first = load_scene(scene if single else scene[0])
    keys = replica_keys(first, keys)
    scenes = [first] * len(keys) if single else [load_scene(s) for s in scene]
    if len(scenes) != len(keys):
        raise SceneError(f"scene: {len(scenes)} scenes for {len(keys)} keys; give one per key")
    for sc in scenes[1:]:
        if static_key(sc) != static_key(first):
            raise SceneError(f"scene {sc.name!r}: differs from {first.name!r} in what one batch "
                             "shares (N, dimension, box, pairs, precision, protocol, backend)")
    t0 = time.perf_counter()
    setups = [setup(sc, k) for sc, k in zip(scenes, keys)]
    problem = problem_of(first, *setups)
    p_hat = [s.units.reduced_pressure(sc.state.pressure_Pa) if sc.fixed_pressure else None
             for sc, s in zip(scenes, setups)]
    schedules = [sch.schedule_of(sc, p) for sc, p in zip(scenes, p_hat)]
    name = engine_of(first, problem, backend).name
    shards = _shards(devices, name, len(setups))

    def run(idx, device, show):
        sub = [setups[i] for i in idx]
        args = (first, problem, sub, [schedules[i] for i in idx], np.stack([s.s0 for s in sub]),
                np.stack([s.box0 for s in sub]), batch_radii(sub))
        label = f"{first.name} x{len(sub)}" + (f" on {device}" if device is not None else "")
        if device is None:
            return run_protocol(*args, label=label, progress=show, backend=backend,
                                batching=batching)
        import jax

        with jax.default_device(device):
            return run_protocol(*args, label=label, progress=show, backend=backend,
                                batching=batching)

    if len(shards) == 1:
        result = run(list(range(len(setups))), shards[0], progress)
    else:
        from concurrent.futures import ThreadPoolExecutor

        idx = [list(map(int, c)) for c in np.array_split(np.arange(len(setups)), len(shards))]
        with ThreadPoolExecutor(len(shards)) as pool:
            futures = [pool.submit(run, ix, dev, progress if k == 0 else False)
                       for k, (ix, dev) in enumerate(zip(idx, shards)) if ix]
            result = _concat([f.result() for f in futures])
    wall = time.perf_counter() - t0
    return Ensemble(tuple(to_packing(sc, s, result, b, wall, p_hat[b])
                          for b, (sc, s) in enumerate(zip(scenes, setups))), wall)


def relax_ensemble(scene: Scene | str, packings: Sequence[Packing], *,
                   backend: str | None = None, progress: bool | None = False) -> Ensemble:
    """Re-minimise packings under ``scene`` (e.g. another α), each from where it is: one FIRE
    stage at the scene's target, no continuation; radii, units and seeds are kept."""
    scene = load_scene(scene)
    t0 = time.perf_counter()
    setups = [Setup(p.units, p.radii, p.fractional, p.box, p.seed) for p in packings]
    problem = problem_of(scene, *setups)
    p_hat = [s.units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
             for s in setups]
    engine = engine_of(scene, problem, backend, threads=scene.run.threads)
    result = minimise(engine, [sch.schedule_of(scene, p, continuation=False) for p in p_hat],
                      np.stack([s.s0 for s in setups]), np.stack([s.box0 for s in setups]),
                      batch_radii(setups), dtype_of(scene), label=f"{scene.name} x{len(setups)}",
                      progress=progress)
    wall = time.perf_counter() - t0
    return Ensemble(tuple(to_packing(scene, s, result, b, wall, p_hat[b])
                          for b, s in enumerate(setups)), wall)
