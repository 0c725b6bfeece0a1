"""jamjax's NumPy copy of ``jax.random`` (``jamjax.protocols.prng``) against JAX itself, bit for
bit: the keys, the random start and the radii a seed gives, so that a seed draws the same packing
whether or not the process imports JAX."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
from jamjax.protocols import prng, setup as su

SEEDS = [0, 1, 2, 3, 7, 42, 1234, 99_991, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**32 + 1,
         2**40 + 12_345, 2**62 + 3, 2**63 - 1, -1, -2**31, -2**63] + list(range(100, 164))
SHAPES = [(1, 2), (1, 3), (2, 3), (3, 2), (5, 3), (64, 2), (257, 3), (2000, 3), (4097, 2)]


def _bits(a) -> np.ndarray:
    return np.asarray(a, np.float64).view(np.uint64)


@pytest.mark.parametrize("seed", SEEDS)
def test_key_split_and_uniform_are_jax_random_s_to_the_bit(seed, x64):
    k = jax.random.PRNGKey(seed)
    np.testing.assert_array_equal(prng.key(seed), np.asarray(k))
    for num in (2, 3, 5):
        np.testing.assert_array_equal(prng.split(prng.key(seed), num),
                                      np.asarray(jax.random.split(k, num)))
    for shape in SHAPES:
        np.testing.assert_array_equal(
            _bits(prng.uniform(prng.key(seed), shape)),
            _bits(jax.random.uniform(k, shape, dtype=jnp.float64)))


@pytest.mark.parametrize("seed", SEEDS[::4])
@pytest.mark.parametrize("high", [1, 2, 3, 10, 500, 2**16 + 1, 2**31 - 1, 2**33 + 5, 2**62 + 7])
def test_randint_is_jax_random_s_to_the_bit(seed, high, x64):
    k = jax.random.split(jax.random.PRNGKey(seed))[0]
    ours = prng.randint(np.asarray(k), (301,), high)
    theirs = np.asarray(jax.random.randint(k, (301,), 0, high))
    assert ours.dtype == theirs.dtype == np.int64
    np.testing.assert_array_equal(ours, theirs)


def test_a_seed_beyond_64_bits_is_refused_as_jax_refuses_it(x64):
    for seed in (2**63, -2**63 - 1):
        with pytest.raises(OverflowError):
            jax.random.PRNGKey(seed)
        with pytest.raises(OverflowError):
            prng.key(seed)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 5, 2**33 + 1])
def test_the_random_start_is_jax_s_from_a_seed_and_from_a_key(dim, seed):
    """``setup.draw`` (NumPy) against its JAX form (``_jax_draw``), from an int seed, a raw key
    and a typed key; a typed key of another PRNG is drawn by JAX."""
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 333, "run.dimension": dim})
    k_ours, s_ours, seed_out = su.draw(scene, seed)
    k_jax, s_jax, _ = su._jax_draw(None, seed, 333, dim)
    assert seed_out == seed and s_ours.shape == (333, dim)
    np.testing.assert_array_equal(_bits(s_ours), _bits(s_jax))
    np.testing.assert_array_equal(k_ours, np.asarray(k_jax))
    with jax.enable_x64(True):       # a seed beyond 32 bits is kept whole in 64-bit mode only
        keys = (jax.random.PRNGKey(seed), jax.random.key(seed))
    for key in keys:
        k, s, none = su.draw(scene, key)
        assert none is None
        np.testing.assert_array_equal(_bits(s), _bits(s_jax))
        np.testing.assert_array_equal(prng.raw_key(k), np.asarray(k_jax))
    rbg = jax.random.key(seed, impl="rbg")
    assert prng.raw_key(rbg) is None
    _, s, _ = su.draw(scene, rbg)
    with jax.enable_x64(True):
        _, expect = jax.random.split(rbg)
        expect = jax.random.uniform(expect, (333, dim), dtype=jnp.float64)
    np.testing.assert_array_equal(_bits(s), _bits(expect))


def test_jax_set_to_draw_otherwise_draws_with_jax():
    """With ``jax_threefry_partitionable`` off JAX draws other numbers for a seed: ``draw``
    then asks JAX, so that a seed gives what jax.random gives in that process."""
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 50})
    _, s_default, _ = su.draw(scene, 3)
    with jax.threefry_partitionable(False):
        assert not prng.matches_jax()
        _, s_other, _ = su.draw(scene, 3)
        with jax.enable_x64(True):
            _, k_pos = jax.random.split(jax.random.PRNGKey(3))
            expect = jax.random.uniform(k_pos, (50, 3), dtype=jnp.float64)
    assert prng.matches_jax()
    np.testing.assert_array_equal(_bits(s_other), _bits(expect))
    assert not np.array_equal(s_other, s_default)


@pytest.mark.parametrize("seed", [0, 3, 11])
def test_radii_from_a_file_are_jax_s_pick(tmp_path, seed, x64):
    """particles.file with more radii than droplets: ``jax.random.randint``'s pick."""
    pool = np.linspace(1.0, 3.0, 997)
    np.savetxt(tmp_path / "radii.txt", pool)
    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.distribution": "file", "particles.file": str(tmp_path / "radii.txt"),
         "particles.n": 400})
    k_radii, _, _ = su.draw(scene, seed)
    ours = su.sample_radii_um(scene.particles, k_radii)
    pick = jax.random.randint(jax.random.split(jax.random.PRNGKey(seed))[0], (400,), 0, pool.size)
    np.testing.assert_array_equal(ours, pool[np.asarray(pick)])
