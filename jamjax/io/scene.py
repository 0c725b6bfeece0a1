"""``jamjax.io.scene``: the scenes' former home, kept as an alias of :mod:`jamjax.scene`.

Scenes, their sections, presets and ``--set`` overrides live in :mod:`jamjax.scene` (also
``jamjax.Scene``); importing this module warns once with a :class:`DeprecationWarning` and gives
the same objects.
"""

import warnings

from ..scene import *  # noqa: F401,F403  (the same names)
from ..scene import __all__  # noqa: F401

warnings.warn("jamjax.io.scene is an alias of jamjax.scene: import Scene, load_scene, ... "
              "from jamjax.scene (or jamjax.Scene)", DeprecationWarning, stacklevel=2)
