"""Loading jamjax's numba functions from numba's on-disk cache without numba's full start-up.

``numba.core.caching.Cache.load_overload`` refreshes the CPU target context before it reads a
cached function: it imports and registers the lowering of every numba-supported Python and NumPy
function (numba.np.linalg, which imports scipy.linalg, numba.typed, numba.np.random, ...). A
cached function's machine code needs none of that — only numba's runtime (NRT) symbols, which
``rtsys.initialize`` provides. On this 2-core machine the refresh is ~0.4 s of every process that
runs the minimiser (the first cached function loaded took 0.48–0.55 s with it, 0.08 s without).

``cfunc`` and ``njit`` here are numba's decorators with ``cache=True`` whose cache loads skip the
refresh (for jamjax's functions only: other numba code in the process is untouched). A cache miss
compiles as usual, and numba's compiler refreshes the contexts itself then. Where numba's
internals differ from what this expects (another numba version), the decorators are numba's own.
"""

from __future__ import annotations

import numba

__all__ = ["cfunc", "njit"]


def _skip_refresh(cache) -> None:
    """Make ``cache`` (a numba FunctionCache) load without refreshing the target context."""
    load = getattr(cache, "_load_overload", None)
    guard = getattr(cache, "_guard_against_spurious_io_errors", None)
    if load is None or guard is None:
        return
    try:
        from numba.core.runtime import nrt
    except ImportError:
        return

    def load_overload(sig, target_context):
        nrt.rtsys.initialize(target_context)   # the runtime symbols the machine code links to
        with guard():
            return load(sig, target_context)
        return None   # the guard swallowed an I/O error: compile instead

    cache.load_overload = load_overload


def cfunc(sig, **options):
    """``numba.cfunc(sig, cache=True, **options)``, loading from the cache without a refresh."""
    def wrap(fn):
        try:
            from numba.core import sigutils
            from numba.core.ccallback import CFunc
            res = CFunc(fn, sigutils.normalize_signature(sig), locals={}, options=options)
            res.enable_caching()
        except (ImportError, TypeError, AttributeError):
            return numba.cfunc(sig, cache=True, **options)(fn)
        _skip_refresh(res._cache)
        res.compile()
        return res
    return wrap


def njit(**options):
    """``numba.njit(cache=True, **options)``, loading from the cache without a refresh."""
    def wrap(fn):
        disp = numba.njit(cache=True, **options)(fn)
        cache = getattr(disp, "_cache", None)
        if cache is not None:
            _skip_refresh(cache)
        return disp
    return wrap
