"""A vmapped batch shrinks as its replicas finish (compaction) and still gives their packings."""

import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax import _driver


def test_compaction_keeps_running_replicas_in_a_power_of_two_batch():
    run = np.array([True, False, False, True, False, False, True, False])
    keep = _driver._compaction(run, 2000)
    assert keep.sum() == 4 and np.all(keep[run])          # 3 running, padded to 4
    assert _driver._compaction(run, 500) is None           # small systems: never
    assert _driver._compaction(np.array([True, True, False, False, False]), 2000).sum() == 2
    assert _driver._compaction(np.array([True, True, True, False]), 2000) is None   # > half
    assert _driver._compaction(np.array([False, False]), 2000) is None              # all done


def test_a_shrinking_batch_gives_the_packings_of_the_full_one(monkeypatch):
    """Polydisperse N = 96 at 10 Pa (per-replica radii, a two-stage continuation), 4 replicas:
    with compaction forced on, the batch shrinks (4 → 2 → 1) and every replica still converges
    to the packing of the batch that kept all four — same steps and φ to rounding."""
    scene = jamjax.Scene.preset("polydisperse").updated({"particles.n": 96, "state.pressure_Pa": 10.0})
    monkeypatch.setenv("JAMJAX_BATCHING", "vmap")   # compaction is for vmapped batches
    monkeypatch.setattr(_driver, "CHUNK_WORK", 1.0)
    full = jamjax.ensemble(scene, 4, progress=False)
    calls = []
    original = _driver._compaction

    def spy(running, n):
        keep = original(running, 10**9)   # as if the droplets were many
        if keep is not None:
            calls.append(int(keep.sum()))
        return keep

    monkeypatch.setattr(_driver, "_compaction", spy)
    monkeypatch.setattr(_driver, "CHUNK_WORK", 1.0)    # check every 500 steps
    shrunk = jamjax.ensemble(scene, 4, progress=False)
    assert calls, "the batch never shrank"
    assert all(c < 4 for c in calls)
    assert shrunk.converged.all() and full.converged.all()
    for a, b in zip(full, shrunk):
        assert b.steps == pytest.approx(a.steps, rel=0.02)
        assert obs.volume_fraction(b) == pytest.approx(obs.volume_fraction(a), abs=1e-4)
        assert len(b.history) == len(a.history) == 2


def test_a_large_cpu_ensemble_runs_replica_by_replica_and_equals_jam(monkeypatch):
    """On CPU (batching "map") a batch of many droplets is run one replica at a time: with the
    threshold lowered to this small scene, an ensemble of 2 gives exactly what ``jam`` gives for
    each seed (same steps, same positions), the replicas in order."""
    monkeypatch.setenv("JAMJAX_BATCHING", "map")
    monkeypatch.setattr(_driver, "SPLIT_MIN_N", 1)
    calls = []
    original = _driver.minimise_batch

    def spy(problem, schedules, *a, **k):
        calls.append(len(schedules))
        return original(problem, schedules, *a, **k)

    monkeypatch.setattr(_driver, "minimise_batch", spy)
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 64, "state.pressure_Pa": 100.0})
    ens = jamjax.ensemble(scene, [3, 4], progress=False)
    assert calls == [1, 1]       # the batch of 2 (called from _jam) split into two of 1
    for seed, p in zip([3, 4], ens):
        alone = jamjax.jam(scene, seed, progress=False)
        assert p.steps == alone.steps
        np.testing.assert_array_equal(p.positions, alone.positions)
