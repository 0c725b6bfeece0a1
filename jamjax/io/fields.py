"""``jamjax.io.fields``: the value checks' former home, kept as an alias of
:mod:`jamjax.scene.fields`; importing it warns once with a :class:`DeprecationWarning`."""

import warnings

from ..scene.fields import *  # noqa: F401,F403  (the same names)
from ..scene.fields import __all__  # noqa: F401

warnings.warn("jamjax.io.fields is an alias of jamjax.scene.fields: import from there",
              DeprecationWarning, stacklevel=2)
