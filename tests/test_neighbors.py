"""Pair lists: complete after box changes, reallocated on overflow, equal to all pairs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax._energy import forces_and_virial
from jamjax._neighbors import ERROR_CAPACITY, ERROR_JAXMD, PairSearch

N = 400


@pytest.fixture(scope="module")
def system():
    key = jax.random.PRNGKey(3)
    radii = jnp.where(jnp.arange(N) % 2 == 0, 1.05, 0.95)
    side = float((jnp.sum(4 / 3 * jnp.pi * radii**3) / 0.45) ** (1 / 3))
    s = jax.random.uniform(key, (1, N, 3))
    box = jnp.full((1, 3), side)
    return s, box, radii


def all_pairs_forces(s, box, radii):
    i, j = np.triu_indices(N, 1)
    return forces_and_virial(s, box, radii, 1.0, jnp.asarray(np.stack([i, j])))


def list_forces(s, box, radii, pl):
    return forces_and_virial(s, box, radii, 1.0, pl.idx[0])


def assert_same(a, b):
    np.testing.assert_allclose(a.force, b.force, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(a.virial, b.virial, rtol=1e-12)
    assert int(a.n_contacts) == int(b.n_contacts)


def test_list_equals_all_pairs(system):
    s, box, radii = system
    search = PairSearch("cell_list", N, 3, 2.1)
    pl, _ = search.allocate(s, box, radii)
    assert int(pl.error[0]) == 0
    assert_same(list_forces(s[0], box[0], radii, pl), all_pairs_forces(s[0], box[0], radii))


def test_host_outer_list_gives_jaxmds_inner_list(system):
    """The k-d tree outer build (default) and jax-md's build prune to the same inner pairs, in
    an orthorhombic box after the droplets moved, for each replica of a batch of two."""
    import dataclasses

    s, box, radii = system
    s2 = jnp.concatenate([s, jnp.mod(s[::-1] + 0.013, 1.0)])
    box2 = jnp.concatenate([box, box * jnp.asarray([[0.97, 1.02, 1.0]])])
    host = PairSearch("cell_list", N, 3, 2.1)
    device = dataclasses.replace(host, host_outer=False)
    pl, cap = host.allocate(s2, box2, radii)
    pl_d, _ = device.allocate(s2, box2, radii, capacity=cap)
    # the host list holds the pairs in range, jax-md's those of its inflated cutoff
    assert pl.nbrs.idx.shape[-1] < pl_d.nbrs.idx.shape[-1]
    moved = jnp.mod(s2 + 0.004 * jax.random.normal(jax.random.PRNGKey(1), s2.shape), 1.0)
    a = host.rebuild_lists(moved, box2 * 0.99, radii, pl)
    b = device.rebuild_lists(moved, box2 * 0.99, radii, pl_d)
    assert not np.any(np.asarray(a.error)) and not np.any(np.asarray(b.error))
    for r in range(2):
        ia, ib = np.asarray(a.idx[r]), np.asarray(b.idx[r])
        pairs = lambda x: set(map(tuple, x[:, x[0] < N].T.tolist()))  # noqa: E731
        assert pairs(ia) == pairs(ib) and len(pairs(ia)) > N
    assert_same(list_forces(moved[1], box2[1] * 0.99, radii, jax.tree_util.tree_map(lambda x: x[1:], a)),
                all_pairs_forces(moved[1], box2[1] * 0.99, radii))


def test_small_box_change_keeps_the_list_complete(system):
    """A 3 % shrink stays inside the margin: no rebuild is needed and none is asked for."""
    s, box, radii = system
    search = PairSearch("cell_list", N, 3, 2.1)
    pl, _ = search.allocate(s, box, radii)
    small = box * 0.97
    assert bool(search.is_complete(s[0], small[0], jax.tree_util.tree_map(lambda x: x[0], pl)))
    assert_same(list_forces(s[0], small[0], radii, pl), all_pairs_forces(s[0], small[0], radii))


@pytest.mark.parametrize("shrink", [0.9, 0.7])
def test_box_shrink_is_detected_and_the_list_rebuilt_on_the_host(system, shrink):
    """The default outer build (host k-d tree): after a box shrink the margin test flags the
    list; a rebuild, or a reallocation when the denser box holds more pairs than the outer
    list (ERROR_JAXMD), makes it equal to all pairs again."""
    s, box, radii = system
    search = PairSearch("cell_list", N, 3, 2.1)
    pl, _ = search.allocate(s, box, radii)
    small = box * shrink
    exact = all_pairs_forces(s[0], small[0], radii)
    assert not bool(search.is_complete(s[0], small[0], jax.tree_util.tree_map(lambda x: x[0], pl)))
    pl = search.rebuild_lists(s, small, radii, pl)
    if shrink == 0.7:
        assert int(pl.error[0]) & ERROR_JAXMD        # (1/0.7)³ ≈ 2.9x the pairs in range
        pl, _ = search.allocate(s, small, radii)
    assert int(pl.error[0]) == 0
    assert bool(search.is_complete(s[0], small[0], jax.tree_util.tree_map(lambda x: x[0], pl)))
    assert_same(list_forces(s[0], small[0], radii, pl), exact)


@pytest.mark.parametrize("shrink", [0.9, 0.7])
def test_box_shrink_is_detected_and_the_list_rebuilt(system, shrink):
    """jax-md's outer build (``host_outer = False``): a box shrink with no droplet motion: the
    margin test flags the list (jax-md's own trigger would not), a rebuild (or, past the cell
    grid's headroom, a reallocation) makes it equal to all pairs again."""
    import dataclasses

    s, box, radii = system
    search = dataclasses.replace(PairSearch("cell_list", N, 3, 2.1), host_outer=False)
    pl, _ = search.allocate(s, box, radii)
    small = box * shrink
    before = list_forces(s[0], small[0], radii, pl)
    exact = all_pairs_forces(s[0], small[0], radii)
    if shrink == 0.7:
        assert int(before.n_contacts) < int(exact.n_contacts)  # the stale list misses contacts
    assert not bool(search.is_complete(s[0], small[0], jax.tree_util.tree_map(lambda x: x[0], pl)))
    one = jax.tree_util.tree_map(lambda x: x[0], pl)
    one = search.rebuild_outer(s[0], small[0], one)
    if shrink < search.headroom:
        # jax-md's cells are now too fine: flagged, and the caller must reallocate
        assert int(one.error) & ERROR_JAXMD
        pl, _ = search.allocate(s, small, radii)
        one = jax.tree_util.tree_map(lambda x: x[0], pl)
    else:
        assert int(one.error) == 0
        one = search.prune(s[0], small[0], radii, one)
        assert int(one.error) == 0
    assert bool(search.is_complete(s[0], small[0], one))
    assert_same(forces_and_virial(s[0], small[0], radii, 1.0, one.idx), exact)


def test_capacity_overflow_is_flagged_then_reallocated(system):
    s, box, radii = system
    search = PairSearch("cell_list", N, 3, 2.1)
    pl, cap = search.allocate(s, box, radii)
    tiny = jax.tree_util.tree_map(lambda x: x[0], pl)._replace(idx=pl.idx[0][:, :64])
    tiny = search.prune(s[0], box[0], radii, tiny)
    assert int(tiny.error) & ERROR_CAPACITY
    pl2, cap2 = search.allocate(s, box, radii, capacity=64)  # asks for too little: grows
    assert cap2 > 64 and int(pl2.error[0]) == 0
    assert_same(list_forces(s[0], box[0], radii, pl2), all_pairs_forces(s[0], box[0], radii))


def test_compression_from_a_dilute_start_keeps_every_contact():
    """Fixed pressure from φ0 = 0.3: the box shrinks by more than 30 % while the cell list is
    in use. The packing's contacts are then recomputed independently (a periodic k-d tree):
    if the minimiser had missed a pair, the forces would not balance."""
    s = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": N, "state.pressure_Pa": 100.0, "run.pairs": "cell_list",
        "run.initial_volume_fraction": 0.3, "run.tolerance": 1e-9})
    p = jamjax.jam(s, progress=False)
    assert p.converged, p.status
    L0 = (np.sum(4 / 3 * np.pi * p.radii**3) / 0.3) ** (1 / 3)
    assert p.box[0] < 0.8 * L0
    assert np.max(obs.net_force_residual(p)) < 1e-9
    assert abs(obs.pressure(p) / p.pressure_target - 1) < 1e-9
