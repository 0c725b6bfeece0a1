"""Hard cases: each either gives the right packing or says clearly why it could not.

Systems are small (N = 64–200) so that each case stays hard but runs in seconds.
"""

import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax.neighbors import device
from jamjax.neighbors.lists import ListSpec
from jamjax.physics import energy, forces_and_virial

SIGMA = 9.8e-3


def pa(p_hat, mean_radius_um=1.0):
    """Π in Pa for a reduced pressure p̂ = Π⟨R⟩/σ."""
    return p_hat * SIGMA / (mean_radius_um * 1e-6)


def bidisperse(n, **overrides):
    return jamjax.Scene.preset("bidisperse").updated({"particles.n": n, **overrides})


def contacts_beyond_isostatic(p):
    """N_c − (d (N' − 1) + 1): contacts above the isostatic count of N' non-rattlers with the
    box as one more degree of freedom (fixed pressure)."""
    alive = int(np.sum(~obs.rattlers(p)))
    n_c = int(np.sum(obs.force_bearing(p)))
    return n_c - (p.dim * (alive - 1) + 1)


# --------------------------------------------------------------------------- 1. near jamming


@pytest.mark.parametrize("p_hat, tol", [(1e-6, 1e-8), (1e-7, 5e-8)])
def test_near_jamming_converges_isostatic(p_hat, tol):
    """p̂ = 1e-6 and 1e-7 in float64. At 1e-7 overlaps are ~1e-7⟨R⟩ and positions are known
    to eps·L ≈ 2e-15, so force balance is resolved to ~3e-8 only: tolerance 5e-8 there (and 1e-8
    is refused, next test)."""
    p = jamjax.jam(bidisperse(64, **{"state.pressure_Pa": pa(p_hat), "run.tolerance": tol}),
                   progress=False)
    assert p.converged, p.status
    assert np.all(np.isfinite(p.positions)) and np.all(np.isfinite(p.contacts.force))
    assert abs(obs.pressure(p) / p.pressure_target - 1) < tol
    assert np.max(obs.net_force_residual(p)) < 2 * tol  # recomputed independently
    assert 0 <= contacts_beyond_isostatic(p) <= 2
    assert 0.62 < obs.volume_fraction(p) < 0.65


def test_tolerance_below_float64_resolution_is_refused():
    with pytest.raises(jamjax.SceneError, match="run.tolerance = 1e-08: below what float64 resolves"):
        jamjax.jam(bidisperse(64, **{"state.pressure_Pa": pa(1e-7)}), progress=False)


# --------------------------------------------------------------------------- 2. polydispersity


@pytest.fixture(scope="module", params=[("paper", 1.44, 1.0, 6.6), ("ratio10", 2.0, 0.7, 7.0)],
                ids=lambda p: p[0])
def polydisperse_packing(request):
    _, sd, lo, hi = request.param
    scene = jamjax.Scene.preset("polydisperse").updated({
        "particles.n": 200, "particles.sd_um": sd, "particles.min_um": lo, "particles.max_um": hi,
        "state.pressure_Pa": 30.0, "run.pairs": "cell_list"})
    return scene, jamjax.jam(scene, progress=False)


def test_extreme_polydispersity_converges_small_droplets_rattle(polydisperse_packing):
    scene, p = polydisperse_packing
    assert p.converged, p.status
    ratio = scene.particles.max_um / scene.particles.min_um
    assert p.radii.max() / p.radii.min() > 0.8 * ratio
    r = obs.rattlers(p)
    assert r.sum() > 0 and p.radii[r].mean() < 0.8 * p.radii.mean()  # small ones in holes
    assert np.max(obs.net_force_residual(p)) < 1e-8  # no pair was missed by the lists


def test_extreme_polydispersity_lists_equal_all_pairs(polydisperse_packing, x64):
    """At the final packing, the pruned per-pair device list gives the forces of all
    N(N−1)/2 pairs."""
    scene, p = polydisperse_packing
    s = jnp.asarray(p.positions / p.box)[None]
    box = jnp.asarray(p.box)[None]
    radii = jnp.asarray(p.radii)
    pl = device.allocate(ListSpec("cell_list", p.n, 3, 2 * float(p.radii.max())), s, box, radii)
    i, j = np.triu_indices(p.n, 1)
    exact = forces_and_virial(s[0], box[0], radii, 1.0, jnp.asarray(np.stack([i, j])))
    listed = forces_and_virial(s[0], box[0], radii, 1.0, pl.inner[0])
    np.testing.assert_allclose(listed.force, exact.force, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(listed.virial, exact.virial, rtol=1e-12)
    # and the jam on the dense path reaches the same kind of state
    q = jamjax.jam(scene.updated({"run.pairs": "dense"}), progress=False)
    assert q.converged
    assert abs(obs.volume_fraction(q) - obs.volume_fraction(p)) < 0.02


def test_gradients_on_a_packing_with_rattlers(polydisperse_packing, x64):
    _, p = polydisperse_packing
    assert obs.rattlers(p).any()
    s = jnp.asarray(p.positions / p.box)
    pairs = jnp.asarray(np.stack([p.contacts.i, p.contacts.j]))
    g_s, g_alpha = jax.grad(energy, argnums=(0, 3))(s, jnp.asarray(p.box), jnp.asarray(p.radii),
                                                     1.0, pairs)
    assert np.all(np.isfinite(g_s)) and np.isfinite(g_alpha)


# --------------------------------------------------------------------------- 3. heavy overlap


@pytest.mark.parametrize("phi0", [0.95, 1.3])
def test_heavily_overlapping_start_ends_like_a_dilute_one(phi0):
    p = jamjax.jam(bidisperse(128, **{"state.pressure_Pa": 30.0,
                                      "run.initial_volume_fraction": phi0}), progress=False)
    assert p.converged, p.status
    # the same kind of state as from φ0 = 0.45 (0.636 for this seed; packings of 128 droplets
    # scatter by ~0.005 in φ)
    assert 0.62 < obs.volume_fraction(p) < 0.655
    assert obs.coordination(p) == pytest.approx(6.5, abs=0.3)


# --------------------------------------------------------------------------- 4. high pressure


def test_high_pressure_converges_with_a_warning():
    with pytest.warns(jamjax.JamWarning, match="small-deformation contact law"):
        p = jamjax.jam(bidisperse(128, **{"state.pressure_Pa": pa(0.3)}), progress=False)
    assert p.converged, p.status
    assert obs.volume_fraction(p) > 0.8
    assert obs.coordination(p) > 9


# --------------------------------------------------------------------------- 5. precision floor


def test_float32_cannot_reach_1e_10_and_says_so_at_once():
    t0 = time.perf_counter()
    with pytest.raises(jamjax.SceneError, match="float32"):
        bidisperse(64, **{"state.pressure_Pa": pa(1e-5), "run.precision": "float32",
                          "run.tolerance": 1e-10})
    # the loosest tolerance float32 accepts is still far below what it resolves at p̂ = 1e-5
    with pytest.raises(jamjax.SceneError, match="below what float32 resolves"):
        jamjax.jam(bidisperse(64, **{"state.pressure_Pa": pa(1e-5), "run.precision": "float32",
                                     "run.tolerance": 1e-5}), progress=False)
    assert time.perf_counter() - t0 < 10


def test_float32_works_where_it_resolves():
    p = jamjax.jam(bidisperse(64, **{"state.pressure_Pa": pa(0.05), "run.precision": "float32",
                                     "run.tolerance": 1e-3}), progress=False)
    assert p.converged, p.status
    assert abs(obs.pressure(p) / p.pressure_target - 1) < 1e-3


# --------------------------------------------------------------------------- 6. degenerate


def test_coincident_droplets_are_pushed_apart(x64):
    """Two droplets at the same point (no direction to push): they separate, and the packing
    converges."""
    rng = np.random.default_rng(0)
    n = 32
    side = (n * 4 / 3 * np.pi / 0.5) ** (1 / 3)
    pos = rng.uniform(0, side, (n, 3))
    pos[1] = pos[0]
    scene = jamjax.Scene.from_dict({
        "particles": {"n": n, "distribution": "monodisperse", "radii_um": [1.0]},
        "state": {"volume_fraction": 0.5}, "run": {"pairs": "dense"}})
    res = forces_and_virial(jnp.asarray(pos / side), jnp.full(3, side), jnp.asarray(1.0), 1.0,
                            jnp.asarray(np.stack(np.triu_indices(n, 1))))
    assert np.all(np.isfinite(res.force)) and abs(res.force[0, 0] - res.force[1, 0]) > 1
    p = jamjax.relax(scene, pos, side, 1.0)
    assert p.converged, p.status
    assert np.linalg.norm(((p.positions[0] - p.positions[1] + side / 2) % side) - side / 2) > 1.9


def test_exact_touching_gives_zero_force_and_finite_gradients(x64):
    s = jnp.array([[0.1, 0.5, 0.5], [0.2, 0.5, 0.5]])  # 2.0 apart in a box of 20: δ = 0
    box, radii, pairs = jnp.full(3, 20.0), jnp.asarray(1.0), jnp.array([[0], [1]])
    res = forces_and_virial(s, box, radii, 1.25, pairs)
    assert float(jnp.max(jnp.abs(res.force))) == 0.0
    g = jax.grad(energy, argnums=(0, 3))(s, box, radii, 1.25, pairs)
    assert all(np.all(np.isfinite(x)) for x in g)
    h = jax.hessian(lambda q: energy(q, box, radii, 1.5, pairs))(s)
    assert np.all(np.isfinite(h))


# The box shrinking past the skin in one step (no droplet motion) is covered in
# test_neighbors.py::test_box_shrink_is_detected_and_the_list_rebuilt (30 %, past the cell
# grid's headroom, reallocated) and ::test_compression_from_a_dilute_start_keeps_every_contact.


# --------------------------------------------------------------------------- 8. determinism


def test_same_scene_and_seed_give_the_same_packing_bit_for_bit():
    scene = bidisperse(100, **{"state.pressure_Pa": 100.0, "run.pairs": "cell_list"})
    a = jamjax.jam(scene, progress=False)
    b = jamjax.jam(scene, progress=False)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.contacts.force, b.contacts.force)


# --------------------------------------------------------------------------- lost work


def test_interrupted_jam_leaves_nothing_and_the_next_run_completes(tmp_path):
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "jamjax", "jam", "bidisperse", "--out", str(out), "--quiet",
           "--set", "particles.n=300", "--set", "state.pressure_Pa=1.0"]
    env = dict(os.environ, JAMJAX_CACHE_DIR="")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(".res.*.tmp")):
        time.sleep(0.05)
    # the writing has begun (the plots take ~1 s of it, the jam no longer imports JAX): kill
    # it well inside that window
    time.sleep(0.2)
    assert proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists()  # nothing half-written where the results go
    done = subprocess.run(cmd[:-4] + ["--set", "particles.n=64", "--set", "state.pressure_Pa=100"],
                          env=env)
    assert done.returncode == 0 and (out / "summary.json").exists()
    assert not list(tmp_path.glob(".res.*.tmp"))  # the killed run's leftovers are gone
