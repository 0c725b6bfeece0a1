"""``jax.random``'s draws that jamjax makes, in NumPy, to the bit: a seed's radii and random
start without importing JAX.

JAX's default PRNG is Threefry-2x32 with 20 rounds (Salmon, Moraes, Dror & Shaw, SC'11,
"Parallel random numbers: as easy as 1, 2, 3"), with ``jax_threefry_partitionable`` on (the
default since jax 0.5): the counter of element k of a draw of shape S is k as a 64-bit integer,
its high and low words the hash's two inputs. A key is two uint32 words; for an int seed s,
``jax.random.PRNGKey(s)`` is (s >> 32, s & 0xFFFFFFFF) of s as a 64-bit integer (jamjax draws in
64-bit mode). Here:

* ``key(seed)`` = ``jax.random.PRNGKey(seed)``, ``split(key)`` = ``jax.random.split(key)``;
* ``uniform(key, shape)`` = ``jax.random.uniform(key, shape, float64)``: the 52 high bits of
  each 64-bit word as the mantissa of a float in [1, 2), minus 1;
* ``randint(key, shape, high)`` = ``jax.random.randint(key, shape, 0, high)`` in int64: two
  64-bit words per element, reduced modulo ``high`` as JAX reduces them.

tests/test_prng.py ties each to ``jax.random`` bit for bit over many seeds and shapes, in 2D
and 3D. ``matches_jax()`` says whether a process's JAX, if it is loaded, draws the same: another
default PRNG (``jax_default_prng_impl``), ``jax_threefry_partitionable`` off or a seed offset
make it draw otherwise, and jamjax then draws with JAX (``protocols.setup``), so a seed gives in
every process what ``jax.random`` gives there.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["key", "split", "uniform", "randint", "threefry2x32", "matches_jax", "raw_key"]

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)          # Threefry's key-schedule constant
_ONE_BITS = np.uint64(0x3FF0000000000000)  # the bits of 1.0 (float64)
_MASK32 = np.uint64(0xFFFFFFFF)


def threefry2x32(k1, k2, x1, x2):
    """Threefry-2x32, 20 rounds, of the counters (x1, x2) (uint32 arrays of one shape) under
    the key (k1, k2): the two uint32 output words, as ``jax.random``'s threefry2x32 primitive."""
    k1, k2 = np.uint32(k1), np.uint32(k2)
    ks = (k1, k2, k1 ^ k2 ^ _PARITY)
    with np.errstate(over="ignore"):
        a = np.asarray(x1, np.uint32) + ks[0]
        b = np.asarray(x2, np.uint32) + ks[1]
        for i in range(5):
            for r in _ROTATIONS[i % 2]:
                a = a + b
                b = (b << np.uint32(r)) | (b >> np.uint32(32 - r))
                b = a ^ b
            a = a + ks[(i + 1) % 3]
            b = b + ks[(i + 2) % 3] + np.uint32(i + 1)
    return a, b


def key(seed: int) -> np.ndarray:
    """``jax.random.PRNGKey(seed)`` in 64-bit mode: (2,) uint32. OverflowError outside
    [-2**63, 2**63), as JAX."""
    word = int(np.int64(seed)) & 0xFFFFFFFFFFFFFFFF
    return np.array([word >> 32, word & 0xFFFFFFFF], np.uint32)


def _bits(k, shape) -> tuple[np.ndarray, np.ndarray]:
    """The two uint32 words of each element of a draw of ``shape`` (partitionable counters)."""
    count = np.arange(int(np.prod(shape, dtype=np.int64)), dtype=np.uint64).reshape(shape)
    return threefry2x32(k[0], k[1], (count >> np.uint64(32)).astype(np.uint32),
                        (count & _MASK32).astype(np.uint32))


def _bits64(k, shape) -> np.ndarray:
    hi, lo = _bits(k, shape)
    return (hi.astype(np.uint64) << np.uint64(32)) | lo.astype(np.uint64)


def split(k, num: int = 2) -> np.ndarray:
    """``jax.random.split(k, num)``: (num, 2) uint32 keys."""
    hi, lo = _bits(np.asarray(k, np.uint32), (num,))
    return np.stack([hi, lo], axis=1)


def uniform(k, shape) -> np.ndarray:
    """``jax.random.uniform(k, shape, dtype=float64)``: floats in [0, 1)."""
    bits = (_bits64(np.asarray(k, np.uint32), tuple(shape)) >> np.uint64(12)) | _ONE_BITS
    return bits.view(np.float64) - 1.0


def randint(k, shape, high: int) -> np.ndarray:
    """``jax.random.randint(k, shape, 0, high)`` in 64-bit mode: int64 in [0, high), from two
    64-bit words per element (JAX's modulo reduction, bias and all)."""
    k1, k2 = split(k)
    higher, lower = _bits64(k1, tuple(shape)), _bits64(k2, tuple(shape))
    span = np.uint64(max(int(high), 1))
    with np.errstate(over="ignore"):
        multiplier = np.uint64(2**32) % span
        multiplier = (multiplier * multiplier) % span
        offset = ((higher % span) * multiplier + lower % span) % span
    return offset.astype(np.int64)


def matches_jax() -> bool:
    """Whether ``jax.random`` draws in this process what this module draws: JAX not loaded
    (its defaults then hold), or loaded with its default PRNG settings."""
    jax = sys.modules.get("jax")
    if jax is None:
        return True
    cfg = jax.config
    return (str(getattr(cfg, "jax_default_prng_impl", "threefry2x32")) == "threefry2x32"
            and bool(getattr(cfg, "jax_threefry_partitionable", True))
            and not getattr(cfg, "jax_random_seed_offset", 0))


def raw_key(k) -> np.ndarray | None:
    """The (2,) uint32 words of a Threefry key ``k`` (a raw uint32 key array, a typed
    ``jax.random.key``, or NumPy's), or None for a key of another PRNG."""
    jax, dtype = sys.modules.get("jax"), getattr(k, "dtype", None)
    if jax is not None and dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
        if k.shape != () or "threefry2x32" not in str(jax.random.key_impl(k)):
            return None
        k = jax.random.key_data(k)
    words = np.asarray(k)
    if words.shape != (2,) or words.dtype != np.uint32:
        return None
    return words
