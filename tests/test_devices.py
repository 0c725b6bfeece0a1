"""The replica axis split over two XLA host devices (JAMJAX_CPU_DEVICES=2, in a subprocess:
the device count is fixed when JAX initialises)."""

import json
import os
import subprocess
import sys

SCRIPT = r"""
import json, jax, numpy as np, jamjax, jamjax.observables as obs
sc = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128, "state.pressure_Pa": 100.0})
two = jamjax.ensemble(sc, 4, progress=False, devices=2)   # first: its threads register the kernels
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


def test_ensemble_split_over_two_host_devices():
    env = dict(os.environ, JAMJAX_CPU_DEVICES="2")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["devices"] == 2
    assert r["converged"] == [True] * 4 and r["seeds"] == [0, 1, 2, 3]
    # a shard is a smaller batch: equal to rounding, then the descent may drift (same state kind)
    assert max(abs(a - b) for a, b in zip(r["phi_one"], r["phi_two"])) < 2e-3
    assert "devices = 3" in r["error"] and "JAMJAX_CPU_DEVICES=3" in r["error"]
