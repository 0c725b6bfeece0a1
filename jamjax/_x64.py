"""jamjax's own computations run in 64-bit mode, without turning it on for the process."""

from __future__ import annotations

import functools

import jax

__all__ = ["x64"]


def x64(fn):
    """``fn`` run inside ``jax.enable_x64(True)`` (JAX's thread-local context manager): near
    jamming the pressure is ~1e-4 σ/⟨R⟩ and float32 cannot resolve it, while the caller's own
    JAX code keeps its precision. A scene's ``run.precision = "float32"`` still gets float32
    arrays (explicit dtypes)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with jax.enable_x64(True):
            return fn(*args, **kwargs)
    return wrapper
