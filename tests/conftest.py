"""Shared test set-up: x64 on (importing jamjax does it), seeded keys, small systems."""

import jax
import pytest

import jamjax  # noqa: F401  (turns on jax_enable_x64)

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)
