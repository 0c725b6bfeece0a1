"""Ensembles: many replicas of one scene minimised together under ``vmap``.

All replicas share one compiled minimiser (same shapes and list capacities); each stops when its
own criteria hold. Pooled observables combine the contacts of all replicas, each normalised by
its own mean force, as one would pool the forces of several experimental samples.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import observables as obs
from ._driver import minimise_batch
from ._jam import _dtype, _problem, _setup, _to_packing, batch_radii, run_protocol, schedule_of
from ._packing import Packing
from ._scene import Scene, SceneError, load_scene

__all__ = ["Ensemble", "ensemble", "relax_ensemble", "replica_keys"]


def replica_keys(scene: Scene, keys) -> list:
    """Normalise ``keys``: an int B (seeds run.seed … run.seed + B − 1), a sequence of int
    seeds, or a batch of PRNG keys."""
    if isinstance(keys, (int, np.integer)):
        if keys < 1:
            raise SceneError(f"keys = {keys}: the number of replicas must be >= 1")
        return [scene.run.seed + k for k in range(int(keys))]
    if isinstance(keys, jax.Array) and keys.ndim >= 1 and not jnp.issubdtype(keys.dtype, jnp.integer):
        return list(keys)  # typed PRNG keys
    if isinstance(keys, jax.Array) and keys.ndim == 2:
        return [keys[b] for b in range(keys.shape[0])]  # raw uint32 keys, (B, 2)
    keys = list(keys)
    if not keys:
        raise SceneError("keys: at least one replica is needed")
    return keys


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


def _devices(devices) -> list:
    """None → [the default device]; an int k → the first k local devices; or a list."""
    if devices is None:
        return [None]
    if isinstance(devices, (int, np.integer)):
        local = jax.local_devices()
        if not 1 <= devices <= len(local):
            raise SceneError(
                f"devices = {devices}: this process has {len(local)} local device(s); on CPU, set "
                f"JAMJAX_CPU_DEVICES={devices} before importing jamjax to get {devices}")
        return local[:devices]
    return list(devices)


def _concat_results(parts):
    """One BatchResult from per-device BatchResults, in replica order."""
    from ._driver import BatchResult

    arrays = [np.concatenate([getattr(r, f) for r in parts]) for f in BatchResult._fields[:-1]]
    return BatchResult(*arrays, [h for r in parts for h in r.history])


def ensemble(scene: Scene | str, keys, *, progress: bool | None = None, devices=None) -> Ensemble:
    """Jam ``len(keys)`` replicas of ``scene`` together (one vmapped minimisation).

    ``keys``: an int B (seeds ``run.seed`` …), a sequence of int seeds, or PRNG keys. Replicas
    with random radii (gaussian, file) each get their own; the reduced pressure p̂ = Π⟨R⟩/σ is then
    per replica, since ⟨R⟩ is.

    ``devices`` (an int k or a list of jax devices) splits the replica axis into k contiguous
    shards, one vmapped minimisation per device, driven concurrently from k threads. On CPU the
    host is one device unless ``JAMJAX_CPU_DEVICES=k`` is set before jamjax is imported (XLA's
    ``--xla_force_host_platform_device_count``); a process pinned to one core gains nothing.
    A shard is a smaller batch, so results agree with the unsharded run to rounding only (the
    descent then drifts apart slightly: the same kind of packing, not the same bits).

    Example::

        >>> ens = jamjax.ensemble(jamjax.Scene.preset("bidisperse"), 4)   # doctest: +SKIP
        >>> ens.converged, ens.fit_force_distribution().n                 # doctest: +SKIP
    """
    scene = load_scene(scene)
    t0 = time.perf_counter()
    setups = [_setup(scene, k) for k in replica_keys(scene, keys)]
    problem = _problem(scene, *setups)
    p_hat = [s.units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
             for s in setups]
    devs = _devices(devices)
    schedules = [schedule_of(scene, p) for p in p_hat]

    def run(idx, device, show):
        sub = [setups[i] for i in idx]
        args = (scene, problem, sub, [schedules[i] for i in idx], np.stack([s.s0 for s in sub]),
                np.stack([s.box0 for s in sub]), batch_radii(sub))
        label = f"{scene.name} x{len(sub)}" + (f" on {device}" if device is not None else "")
        if device is None:
            return run_protocol(*args, label=label, progress=show)
        with jax.default_device(device):
            return run_protocol(*args, label=label, progress=show)

    if len(devs) == 1:
        result = run(list(range(len(setups))), devs[0], progress)
    else:
        from concurrent.futures import ThreadPoolExecutor

        shards = [list(map(int, c)) for c in np.array_split(np.arange(len(setups)), len(devs)) if len(c)]
        with ThreadPoolExecutor(len(shards)) as pool:
            futures = [pool.submit(run, idx, dev, progress if k == 0 else False)
                       for k, (idx, dev) in enumerate(zip(shards, devs))]
            result = _concat_results([f.result() for f in futures])
    wall = time.perf_counter() - t0
    packings = tuple(_to_packing(scene, s, result, b, wall, p_hat[b]) for b, s in enumerate(setups))
    return Ensemble(packings, wall)


def relax_ensemble(scene: Scene | str, packings: Sequence[Packing], *,
                   progress: bool | None = False) -> Ensemble:
    """Re-minimise packings under ``scene`` (e.g. another α), each from where it is: one FIRE
    stage at the scene's target, no continuation; radii, units and seeds are kept."""
    from ._jam import _Setup  # noqa: PLC0415

    scene = load_scene(scene)
    t0 = time.perf_counter()
    setups = [_Setup(p.units, p.radii, bool(np.all(p.radii == p.radii[0])),
                     np.mod(p.positions / p.box, 1.0), p.box, p.seed) for p in packings]
    problem = _problem(scene, *setups)
    radii_arg = batch_radii(setups)
    p_hat = [s.units.reduced_pressure(scene.state.pressure_Pa) if scene.fixed_pressure else None
             for s in setups]
    result = minimise_batch(problem, [schedule_of(scene, p, continuation=False) for p in p_hat],
                            np.stack([s.s0 for s in setups]), np.stack([s.box0 for s in setups]),
                            radii_arg, _dtype(scene), label=f"{scene.name} x{len(setups)}",
                            progress=progress)
    wall = time.perf_counter() - t0
    return Ensemble(tuple(_to_packing(scene, s, result, b, wall, p_hat[b])
                          for b, s in enumerate(setups)), wall)
