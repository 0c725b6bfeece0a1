"""Engines behind one interface (``base.Engine``): which one runs a problem, and making it.

* ``jax`` (``backends.jax``): the reference. Pure JAX, every term (contacts, box, walls, body
  force, drag), jit/vmap/grad, any device; its pair lists from jax-md, built on the device.
* ``numba`` (``backends.numba``): the fast CPU engine, for the terms it supports: FIRE with
  contacts, the box and a column's walls and body force, in float64; a box matrix (triclinic
  or sheared) by ``backends.numba_tilted``'s serial kernels.
* ``auto``: numba where JAX's default device is the CPU and the problem allows it, else jax.
  Without an accelerator plugin for JAX installed the default device is the CPU, and ``auto``
  picks numba without importing JAX (``jax_default_is_cpu``).

tests/test_backends.py runs both against the same physics.
"""

from __future__ import annotations

import sys

import numpy as np

from ..minimize.problem import Problem
from .base import Engine, Report

__all__ = ["BACKENDS", "resolve_backend", "make_engine", "numba_unsupported",
           "jax_default_is_cpu", "Engine", "Report"]

BACKENDS = ("auto", "jax", "numba")


def numba_unsupported(problem: Problem, dtype) -> str | None:
    """Why the numba engine cannot run ``problem`` in ``dtype``, or None if it can."""
    if problem.integrator != "fire":
        return f"it runs FIRE only, not {problem.integrator!r} (run.protocol)"
    if np.dtype(dtype) != np.float64:
        return f"it is float64 only, not {np.dtype(dtype).name} (run.precision)"
    if problem.dim not in (2, 3):
        return f"it handles 2D and 3D, not {problem.dim}D"
    try:
        import numba  # noqa: F401
    except ImportError:
        return "numba is not installed"
    return None


def jax_default_is_cpu() -> bool:
    """Whether JAX's default device is the CPU; without importing JAX where it can be nothing
    else: JAX not loaded, and no PJRT plugin (the ``jax_plugins`` namespace or entry points:
    CUDA, ROCm, Metal) nor libtpu installed."""
    if "jax" not in sys.modules:
        from importlib.metadata import entry_points
        from importlib.util import find_spec

        if not (find_spec("jax_plugins") or find_spec("libtpu")
                or entry_points(group="jax_plugins")):
            return True
    import jax

    return jax.default_backend() == "cpu"


def resolve_backend(choice: str, problem: Problem, dtype) -> str:
    """``"jax"`` or ``"numba"`` for a requested backend; ValueError (one line) for an unknown
    choice or a numba request the problem does not allow."""
    if choice not in BACKENDS:
        raise ValueError(f"must be one of {', '.join(map(repr, BACKENDS))}")
    why = numba_unsupported(problem, dtype)
    if choice == "auto":
        return "numba" if why is None and jax_default_is_cpu() else "jax"
    if choice == "numba" and why is not None:
        raise ValueError(f"the numba backend cannot run this scene: {why}; use 'jax' or 'auto'")
    return choice


def make_engine(name: str, problem: Problem, dtype, *, threads: int = 1, **options) -> Engine:
    """The engine ``name`` ("jax" or "numba") for ``problem``; ``threads`` go to the numba
    engine (``run.threads``: the JAX engine's threads are XLA's), ``options`` to the JAX
    engine (``batching``)."""
    if name == "numba":
        if problem.tilted:      # a box matrix: the serial kernels of tilted_kernels
            from .numba_tilted import TiltedNumbaEngine

            return TiltedNumbaEngine(problem, threads=threads)
        from .numba import NumbaEngine

        return NumbaEngine(problem, threads=threads)
    from .jax import JaxEngine

    return JaxEngine(problem, dtype, **options)
