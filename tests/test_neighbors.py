"""Pair lists on the device (the JAX backend's, jax-md): equal to all pairs, complete after box
changes, rebuilt or reallocated when they must be; and compressions that keep every contact."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax.neighbors import device
from jamjax.neighbors.lists import ERROR_INNER, ERROR_OUTER, ListSpec, list_margin
from jamjax.physics import forces_and_virial

pytestmark = pytest.mark.usefixtures("x64")
N = 400
SPEC = ListSpec("cell_list", N, 3, 2.1)


@pytest.fixture(scope="module")
def system():
    """400 bidisperse droplets at φ = 0.45 (NumPy float64; each test runs in x64)."""
    rng = np.random.default_rng(3)
    radii = np.where(np.arange(N) % 2 == 0, 1.05, 0.95)
    side = float((np.sum(4 / 3 * np.pi * radii**3) / 0.45) ** (1 / 3))
    return rng.random((1, N, 3)), np.full((1, 3), side), radii


def one(pl):
    return jax.tree_util.tree_map(lambda x: x[0], pl)


def all_pairs_forces(s, box, radii):
    i, j = np.triu_indices(N, 1)
    return forces_and_virial(jnp.asarray(s), jnp.asarray(box), jnp.asarray(radii), 1.0,
                             jnp.asarray(np.stack([i, j])))


def list_forces(s, box, radii, pl):
    return forces_and_virial(jnp.asarray(s), jnp.asarray(box), jnp.asarray(radii), 1.0,
                             pl.inner[0])


def assert_same(a, b):
    np.testing.assert_allclose(a.force, b.force, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(a.virial, b.virial, rtol=1e-12)
    assert int(a.n_contacts) == int(b.n_contacts)


def allocate(s, box, radii, **kw):
    return device.allocate(SPEC, jnp.asarray(s), jnp.asarray(box), jnp.asarray(radii), **kw)


def test_list_equals_all_pairs(system):
    s, box, radii = system
    pl = allocate(s, box, radii)
    assert int(pl.error[0]) == 0 and int(pl.count[0]) > N
    assert_same(list_forces(s[0], box[0], radii, pl), all_pairs_forces(s[0], box[0], radii))


def test_the_margin_accounts_for_motion_and_a_shrinking_box():
    """``list_margin``: the skin, less twice the largest displacement, less what a shrink of
    the box can bring into range (c_max (1 − ρ)); a growing box adds nothing."""
    assert list_margin(0.0, 1.0, 0.2, 2.1) == pytest.approx(0.2)
    assert list_margin(0.05, 1.0, 0.2, 2.1) == pytest.approx(0.1)
    assert list_margin(0.0, 0.97, 0.2, 2.1) == pytest.approx(0.2 * 0.97 - 2.1 * 0.03)
    assert list_margin(0.0, 1.05, 0.2, 2.1) == pytest.approx(0.2 * 1.05)


def test_small_box_change_keeps_the_list_complete(system):
    """A 3 % shrink stays inside the inner list's margin (and the forces are exact); 10 % does
    not, but the outer list still holds every pair the inner one needs."""
    s, box, radii = system
    pl = one(allocate(s, box, radii))
    s0 = jnp.asarray(s[0])
    small = box[0] * 0.97
    assert bool(device.is_complete(SPEC, s0, jnp.asarray(small), pl))
    assert_same(forces_and_virial(s0, jnp.asarray(small), jnp.asarray(radii), 1.0, pl.inner),
                all_pairs_forces(s[0], small, radii))
    assert not bool(device.is_complete(SPEC, s0, jnp.asarray(box[0] * 0.9), pl))
    assert bool(device.outer_valid(SPEC, s0, jnp.asarray(box[0] * 0.97), pl))


@pytest.mark.parametrize("shrink", [0.9, 0.7])
def test_box_shrink_is_detected_and_the_list_rebuilt(system, shrink):
    """A box shrink with no droplet motion (which jax-md's displacement trigger would not see):
    the margin flags the list; a rebuild, or — past the cell grid's headroom, or when the
    denser box holds more pairs than the outer list — a reallocation, makes it equal to all
    pairs again."""
    s, box, radii = system
    pl = one(allocate(s, box, radii))
    small = jnp.asarray(box[0] * shrink)
    s0 = jnp.asarray(s[0])
    exact = all_pairs_forces(s[0], small, radii)
    if shrink == 0.7:
        stale = forces_and_virial(s0, small, jnp.asarray(radii), 1.0, pl.inner)
        assert int(stale.n_contacts) < int(exact.n_contacts)   # the stale list misses contacts
    assert not bool(device.is_complete(SPEC, s0, small, pl))
    # 10 %: the outer list still holds every pair in reach; 30 %: it must be rebuilt
    assert bool(device.outer_valid(SPEC, s0, small, pl)) == (shrink == 0.9)
    pl = device.rebuild_outer(SPEC, s0, small, pl)
    if shrink < SPEC.headroom:
        assert int(pl.error) & ERROR_OUTER      # jax-md's cells are too fine now: reallocate
        pl = one(allocate(s, small[None], radii))
    else:
        pl = device.prune(SPEC, s0, small, jnp.asarray(radii), pl)
        assert int(pl.error) == 0
    assert bool(device.is_complete(SPEC, s0, small, pl))
    assert_same(forces_and_virial(s0, small, jnp.asarray(radii), 1.0, pl.inner), exact)


def test_capacity_overflow_is_flagged_then_reallocated(system):
    s, box, radii = system
    pl = one(allocate(s, box, radii))
    tiny = device.prune(SPEC, jnp.asarray(s[0]), jnp.asarray(box[0]), jnp.asarray(radii),
                        pl._replace(inner=pl.inner[:, :64]))
    assert int(tiny.error) & ERROR_INNER
    pl2 = allocate(s, box, radii, capacity=64)         # asks for too little: grows
    assert pl2.inner.shape[-1] > 64 and int(pl2.error[0]) == 0
    assert_same(list_forces(s[0], box[0], radii, pl2), all_pairs_forces(s[0], box[0], radii))


@pytest.mark.parametrize("backend", ["jax", "numba"])
def test_compression_from_a_dilute_start_keeps_every_contact(backend):
    """Fixed pressure from φ0 = 0.3: the box shrinks by more than 30 % while the lists are in
    use. The packing's contacts are then found independently (the host cell list): if the
    minimiser had missed a pair, the forces would not balance."""
    s = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": N, "state.pressure_Pa": 100.0, "run.pairs": "cell_list",
        "run.initial_volume_fraction": 0.3, "run.tolerance": 1e-9, "run.backend": backend})
    p = jamjax.jam(s, progress=False)
    assert p.converged, p.status
    L0 = (np.sum(4 / 3 * np.pi * p.radii**3) / 0.3) ** (1 / 3)
    assert p.box[0] < 0.8 * L0
    assert np.max(obs.net_force_residual(p)) < 1e-9
    assert abs(obs.pressure(p) / p.pressure_target - 1) < 1e-9
