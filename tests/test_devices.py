"""An ensemble split into shards run concurrently: over two XLA host devices on the JAX backend
(XLA_FLAGS=--xla_force_host_platform_device_count=2, in a subprocess: the device count is fixed
when JAX starts), over two host threads on the numba backend."""

import json
import os
import subprocess
import sys

import numpy as np

import jamjax
import jamjax.observables as obs

SCRIPT = r"""
import json, jax, numpy as np, jamjax, jamjax.observables as obs
sc = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128, "state.pressure_Pa": 100.0,
                                                "run.backend": "jax"})
two = jamjax.ensemble(sc, 4, progress=False, devices=2)
one = jamjax.ensemble(sc, 4, progress=False)
try:
    jamjax.ensemble(sc, 4, progress=False, devices=3)
    err = None
except jamjax.SceneError as e:
    err = str(e)
print(json.dumps({"devices": len(jax.local_devices()),
                  "converged": [bool(p.converged) for p in two],
                  "seeds": [p.seed for p in two],
                  "phi_one": [obs.volume_fraction(p) for p in one],
                  "phi_two": [obs.volume_fraction(p) for p in two],
                  "error": err}))
"""


def test_jax_ensemble_split_over_two_host_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["devices"] == 2
    assert r["converged"] == [True] * 4 and r["seeds"] == [0, 1, 2, 3]
    # a shard is a smaller batch: equal to rounding, then the descent may drift (same state kind)
    assert max(abs(a - b) for a, b in zip(r["phi_one"], r["phi_two"])) < 2e-3
    assert "devices = 3" in r["error"] and "device_count=3" in r["error"]


def test_numba_ensemble_on_two_threads_is_the_same_ensemble():
    """The numba engine's replicas are independent: two threads give exactly the packings of
    one (the kernels release the GIL; each replica has its own arrays)."""
    sc = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128, "state.pressure_Pa": 100.0})
    two = jamjax.ensemble(sc, 4, progress=False, devices=2)
    one = jamjax.ensemble(sc, 4, progress=False)
    assert two.converged.all() and [p.seed for p in two] == [0, 1, 2, 3]
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.positions, b.positions)
        assert obs.volume_fraction(a) == obs.volume_fraction(b)
