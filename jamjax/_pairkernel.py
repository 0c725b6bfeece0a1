"""The minimiser's pair kernel on CPU as an XLA custom call compiled by numba.

XLA:CPU runs ``_energy.forces_and_virial`` as gathers, fused arithmetic and two serial
scatter-adds over every list slot: ~0.19 ms per force evaluation at N = 2000 (φ = 0.66), ~2.7x
LAMMPS' ``harmonic/cut``. The same loop written once over the listed pairs — skip an empty or
non-touching slot, accumulate the two droplets' forces in place — runs in ~0.06 ms. numba compiles
it (LLVM, shipped in its wheel: no compiler is needed at install) to a typed XLA FFI handler
(``jax.ffi``), so it runs inside the compiled FIRE loop like any other op, with no Python or
host-callback round trip. numba's on-disk cache keeps the machine code between processes.

It computes exactly what ``_energy.forces_and_virial`` does (same contact law, padding rule,
minimum image, the +x push of coincident centres, f > 0 counting a contact) and agrees with it to
rounding (tests/test_pairkernel.py). It is used only by the minimiser (``Problem.pair_kernel``),
only for float64 on the CPU backend; everything that is differentiated (energies, the virial
tests, implicit gradients) keeps the JAX kernel, and a JVP of this one is the JAX kernel's.

``JAMJAX_PAIR_KERNEL`` = ``auto`` (numba where it applies), ``jax`` (never) or ``numba`` (an error
where it cannot be used) sets the default for every problem.
"""

from __future__ import annotations

import ctypes
import functools
import os
import threading

import jax
import jax.numpy as jnp
import numpy as np

from ._energy import ForceResult, forces_and_virial as _forces_jax

__all__ = ["resolve", "forces_and_virial", "available"]

_CHOICES = ("auto", "jax", "numba")


@functools.lru_cache(maxsize=1)
def _numba():
    """The numba module, or None where it cannot be imported (the JAX kernel is used then)."""
    try:
        import numba
    except Exception:  # noqa: BLE001 - any import failure means "not available"
        return None
    return numba


def available() -> bool:
    """Whether the numba kernel can be built here (numba importable, CPU backend)."""
    return _numba() is not None and jax.default_backend() == "cpu"


def resolve(choice: str, dtype) -> str:
    """"numba" or "jax" for a problem's ``pair_kernel`` and coordinate dtype."""
    mode = choice if choice != "auto" else os.environ.get("JAMJAX_PAIR_KERNEL", "auto")
    if mode not in _CHOICES:
        raise ValueError(f"pair_kernel = {mode!r}: use 'auto', 'jax' or 'numba' "
                         "(JAMJAX_PAIR_KERNEL sets it for every problem)")
    usable = available() and np.dtype(dtype) == np.float64
    if mode == "numba" and not usable:
        why = ("numba is not installed" if _numba() is None else
               f"the backend is {jax.default_backend()!r}, not 'cpu'"
               if jax.default_backend() != "cpu" else f"the dtype is {np.dtype(dtype).name}, "
               "not float64")
        raise ValueError(f"pair_kernel = 'numba' cannot be used: {why}")
    if mode == "auto":
        return "numba" if usable else "jax"
    return mode


# ------------------------------------------------------------------ the handler

_TARGETS: dict[tuple, str] = {}
# The replicas of ``ensemble(..., devices=k)`` are traced in k threads at once: without the lock
# two of them could each compile a handler and the second registration of the name would fail
# ("Duplicate FFI handler registration ... with different bundle addresses").
_TARGETS_LOCK = threading.Lock()


def _target(kind: str, dim: int, equal_radii: bool, n_box: int = 0) -> str:
    """Compile (or load from numba's cache) the handler of ``kind`` — "pairs" (the pair kernel),
    "fire" (the fused FIRE loop, for ``n_box`` box coordinates) or "prune" (the inner-list
    pruning) — register it as an XLA CPU target and return the target's name (once per process,
    whichever thread asks first)."""
    key = (kind, int(dim), bool(equal_radii), int(n_box))
    with _TARGETS_LOCK:
        if key not in _TARGETS:
            _TARGETS[key] = _register(*key)
        return _TARGETS[key]


def _register(kind: str, dim: int, equal_radii: bool, n_box: int) -> str:
    if dim not in (2, 3):
        raise ValueError(f"the numba {kind} handler handles 2D and 3D, not {dim}D")
    from . import _pairkernel_numba as nb

    handler = {"pairs": lambda: nb.make_handler(dim, equal_radii),
               "fire": lambda: nb.make_fire_handler(dim, equal_radii, n_box),
               "prune": lambda: nb.make_prune_handler(dim, equal_radii)}[kind]()
    name = f"jamjax_{kind}_f64_{dim}d_{'equal' if equal_radii else 'radii'}_box{n_box}"
    new_capsule = ctypes.pythonapi.PyCapsule_New
    new_capsule.restype = ctypes.py_object
    new_capsule.argtypes = (ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p)
    jax.ffi.register_ffi_target(name, new_capsule(handler.address, None, None), platform="cpu")
    return name


def _ffi_forces(s, box, radii, alpha, pairs, unit):
    n, d = s.shape
    equal = jnp.ndim(radii) == 0
    call = jax.ffi.ffi_call(
        _target("pairs", d, bool(equal)),
        (jax.ShapeDtypeStruct((n, d), s.dtype), jax.ShapeDtypeStruct((d + 3,), s.dtype)),
        vmap_method="sequential")
    force, stats = call(s, box, jnp.reshape(radii, (-1,)).astype(s.dtype),
                        jnp.reshape(jnp.asarray(alpha, s.dtype), (1,)),
                        jnp.reshape(jnp.asarray(unit, jnp.bool_), (1,)),
                        jnp.asarray(pairs, jnp.int32))
    return ForceResult(force, stats[:d], stats[d], stats[d + 1], stats[d + 2])


@jax.custom_jvp
def _forces(s, box, radii, alpha, pairs, unit):
    return _ffi_forces(s, box, radii, alpha, pairs, unit)


@_forces.defjvp
def _forces_jvp(primals, tangents):
    # Differentiating the minimiser's forces is not something jamjax does, but it stays correct:
    # value and tangent are the JAX kernel's (equal to the custom call's value to rounding).
    s, box, radii, alpha, pairs, _ = primals
    ref = lambda s, box, radii, alpha: _forces_jax(s, box, radii, alpha, pairs)  # noqa: E731
    return jax.jvp(ref, (s, box, radii, alpha), tangents[:4])


def forces_and_virial(s, box, radii, alpha, pairs, unit_alpha=None) -> ForceResult:
    """``_energy.forces_and_virial`` by the numba kernel (float64, CPU; see ``resolve``)."""
    if s.dtype != jnp.float64:
        raise ValueError(f"the numba pair kernel is float64 only, got {s.dtype}")
    alpha = jnp.asarray(alpha, s.dtype)
    unit = (alpha == 1.0) if unit_alpha is None else unit_alpha
    return _forces(s, box, jnp.asarray(radii, s.dtype), alpha, pairs, unit)


# ------------------------------------------------------------------ the fused FIRE inner loop

def fire_inner(n_box, x, v, force, xvf_box, fs, st, box_ref, ref_s, ref_box, radii, prm, iprm,
               pairs):
    """Run the fused FIRE inner loop of one replica (``_pairkernel_numba.fire_loop``; packing
    and meaning of the arguments in ``make_fire_handler``). Returns (x, v, force, xvf_box, fs,
    st) with st = (n_pos, step, status, steps taken, complete)."""
    n, d = x.shape
    f64 = x.dtype
    if f64 != jnp.float64:
        raise ValueError(f"the numba FIRE loop is float64 only, got {f64}")
    equal = radii.size == 1
    sds = jax.ShapeDtypeStruct
    call = jax.ffi.ffi_call(
        _target("fire", d, bool(equal), int(n_box)),
        (sds((n, d), f64), sds((n, d), f64), sds((n, d), f64), sds(xvf_box.shape, f64),
         sds((7,), f64), sds((5,), jnp.int32), sds((2, n, d), f64), sds((2 * d + 3,), f64)),
        vmap_method="sequential")
    out = call(x, v, force, xvf_box, fs, st.astype(jnp.int32), box_ref, ref_s, ref_box,
               jnp.reshape(radii, (-1,)).astype(f64), prm.astype(f64), iprm.astype(jnp.int32),
               jnp.asarray(pairs, jnp.int32))
    return out[:6]


# ------------------------------------------------------------------ inner-list pruning

def prune_pairs(s, box, radii, outer, skin, capacity: int):
    """The pairs of ``outer`` (2, P) closer than contact + ``skin``, compacted in order into a
    (2, capacity) list padded with N, and their count (> capacity: overflow) — what
    ``PairSearch.prune`` selects with ``_energy.pair_geometry``, in one pass (float64, CPU)."""
    n, d = s.shape
    equal = jnp.ndim(radii) == 0
    call = jax.ffi.ffi_call(
        _target("prune", d, bool(equal)),
        (jax.ShapeDtypeStruct((2, capacity), jnp.int32), jax.ShapeDtypeStruct((1,), jnp.int32)),
        vmap_method="sequential")
    idx, count = call(s, box.astype(s.dtype), jnp.reshape(radii, (-1,)).astype(s.dtype),
                      jnp.asarray(outer, jnp.int32), jnp.reshape(jnp.asarray(skin, s.dtype), (1,)))
    return idx, count[0]
