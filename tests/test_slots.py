"""The runner steps over the prefix of the inner list that holds its pairs (PairSearch.slot_sizes):
the same trajectory as stepping over the whole list, whichever prefix is in use."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
from jamjax._jam import _dt_max, _problem, _setup
from jamjax._minimize import Params
from jamjax._neighbors import PairSearch


def test_slot_sizes_descend_from_the_capacity_to_its_floor():
    search = PairSearch("cell_list", 2000, 3, 2.1)
    sizes = search.slot_sizes(13553)
    assert sizes[0] == 13553 and list(sizes) == sorted(sizes, reverse=True)
    assert all(m % 64 == 0 for m in sizes[1:])
    assert sizes[-1] >= 0.4 * 13553 and sizes[-1] * 0.8 < 0.4 * 13553 + 64
    # the shortest length that holds c pairs leaves at most 25 % of its slots idle (+ rounding)
    for c in range(sizes[-1], 13554, 7):
        m = min(x for x in sizes if x >= c)
        assert m <= c / 0.8 + 64, (c, m)
    assert search.slot_sizes(3000) == (3000,)                       # small lists: one length
    assert PairSearch("dense", 2000, 3, 2.1).slot_sizes(13553) == (13553,)


def _relax(problem, st, n_steps, B):
    """``n_steps`` FIRE steps at fixed pressure from the dilute random start of ``st``, the
    lists rebuilt whenever the runner asks; returns positions, boxes and the final lists."""
    s = jnp.broadcast_to(jnp.asarray(st.s0), (B,) + st.s0.shape)
    box = jnp.broadcast_to(jnp.asarray(st.box0), (B, st.s0.shape[1]))
    radii = jnp.asarray(st.radii)
    params = Params(jnp.full(B, 1e-2), jnp.ones(B), jnp.full(B, 1e-30),
                    jnp.full(B, _dt_max(1.0, 1e-2)), jnp.full(B, 10**8, jnp.int32), radii,
                    jnp.zeros(B), jnp.ones(B))
    init = jax.vmap(problem.init_replica, in_axes=(0, 0, Params(0, 0, 0, 0, 0, None, 0, 0)))
    reps = init(s, box, params)
    search = problem.search
    pl, _ = search.allocate(s, box, radii, slack=1.3)
    run, state_of = problem.make_runner(), jax.vmap(problem.state_of)
    counts = []
    while int(reps.fire.step[0]) < n_steps:
        reps, pl = run(reps, pl, params, n_steps - int(reps.fire.step[0]))
        counts.append(int(jnp.max(pl.count)))
        if bool(jnp.any(pl.error != 0)):
            sa, ba = state_of(reps)
            pl = search.rebuild_lists(sa, ba, radii, pl)
            assert not bool(jnp.any(pl.error != 0))
    s, box = state_of(reps)
    return np.asarray(s), np.asarray(box), pl, counts


@pytest.mark.parametrize("B", [1, 2])
def test_stepping_over_the_used_prefix_equals_stepping_over_the_whole_list(B):
    """Bidisperse N = 128 compressed at fixed pressure from φ0 = 0.45 (its pair count grows
    from ~45 % of the list's capacity): 600 steps with prefixes (forced on at this size) give
    the positions and box of 600 steps over the whole list to 1e-9 (the virial's sum over a
    shorter array rounds differently; nothing else changes). B = 2 is a batch (``map`` on CPU,
    one prefix for the batch, sized by its largest count)."""
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128, "state.pressure_Pa": 100.0,
                                                       "run.pairs": "cell_list"})
    st = _setup(scene, 0)
    # the JAX kernel: with the numba kernel the runner always steps over the whole list
    whole = dataclasses.replace(_problem(scene, st), pair_kernel="jax")
    prefix = dataclasses.replace(whole, search=dataclasses.replace(whole.search, slot_branch_min=64))
    s0, b0, pl0, _ = _relax(whole, st, 600, B)
    s1, b1, pl1, counts = _relax(prefix, st, 600, B)
    cap = pl1.idx.shape[-1]
    sizes = prefix.search.slot_sizes(cap)
    assert whole.search.slot_sizes(cap) == (cap,) and len(sizes) >= 3
    # prefixes shorter than the list were in use, and more than one of them
    used = {min(m for m in sizes if m >= c) for c in counts}
    assert len(used) >= 2 and min(used) < cap, (counts, sizes)
    d = np.mod(s1 - s0 + 0.5, 1.0) - 0.5
    np.testing.assert_allclose(d * b0[:, None, :], 0.0, atol=1e-9)
    np.testing.assert_allclose(b1, b0, rtol=1e-10)
    np.testing.assert_array_equal(np.asarray(pl1.count), np.asarray(pl0.count))
