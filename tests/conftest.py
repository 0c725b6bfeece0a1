"""Shared test set-up: seeded keys, small systems, and 64-bit JAX where a test calls JAX itself.

x64 is not turned on for the whole session: jamjax must run its own computations in 64-bit
mode however the caller's JAX is set up, and the suite checks that it does (tests/test_guest.py).
Tests that call JAX functions directly use the ``x64`` fixture."""

import jax
import pytest


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)
