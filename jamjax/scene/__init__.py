"""Scenes: what to simulate, and the checks on every value.

The lowest layer above ``physics``: protocols, the microscope, inference and the file writers
import it; it imports nothing of jamjax but ``physics``. ``model`` holds the scene's sections
(:class:`Particles`, :class:`Material`, :class:`State`, :class:`Run`, :class:`Output`), the
:class:`Scene` itself, presets and ``--set`` overrides; ``fields`` the one-line value checks that
raise :class:`SceneError`.
"""

from .fields import SceneError
from .model import (BACKENDS, BOXES, DISTRIBUTIONS, PRECISIONS, PRESETS, PROTOCOLS, Material,
                    Output, Particles, Run, Scene, State, apply_overrides, load_scene,
                    parse_overrides)

__all__ = ["SceneError", "Particles", "Material", "State", "Run", "Output", "Scene",
           "load_scene", "parse_overrides", "apply_overrides", "PRESETS", "DISTRIBUTIONS",
           "PRECISIONS", "BACKENDS", "PROTOCOLS", "BOXES"]
