"""jax-md's ``partition`` and ``space`` modules, imported without the rest of jax-md.

``import jax_md`` runs the package ``__init__``, which imports ``rigid_body``, ``energy`` and the
neural-network modules (flax, e3nn, pymatgen): about 8 s on the 2-core CI machine, against
about 1 s for the two modules we use. We load them under a temporary bare ``jax_md`` package and
then remove that stand-in from ``sys.modules``, so a later ``import jax_md`` by the user still
runs the real ``__init__`` (which finds these submodules already imported and reuses them).
"""

from __future__ import annotations

import importlib.util
import sys
import types

if "jax_md" in sys.modules:
    from jax_md import partition, space  # noqa: F401
else:
    _spec = importlib.util.find_spec("jax_md")
    if _spec is None or _spec.submodule_search_locations is None:
        raise ImportError("jamjax needs jax-md (pip install 'jax-md>=0.2.29,<0.3')")
    _stub = types.ModuleType("jax_md")
    _stub.__path__ = list(_spec.submodule_search_locations)
    sys.modules["jax_md"] = _stub
    try:
        from jax_md import partition, space  # noqa: F401
    finally:
        if sys.modules.get("jax_md") is _stub:
            del sys.modules["jax_md"]

__all__ = ["partition", "space"]
