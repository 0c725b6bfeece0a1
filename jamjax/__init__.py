"""jamjax: differentiable simulator of jammed emulsions and soft-sphere packings in JAX.

Droplets with (generalised) Princen contact forces f = σ R̃ (A/R̃²)^α are compressed at a fixed
osmotic pressure (or volume fraction) in a periodic box until they jam; the packing, its
contact forces and their distribution P(f) are the result (Brujić, Edwards, Hopkinson & Makse,
Physica A 327, 201 (2003)).

Importing jamjax changes nothing in the process: jamjax's own computations run in 64-bit mode
inside ``jax.enable_x64(True)``, the caller's JAX code keeps its precision, and no XLA flag or
environment variable is set or read. Layers, lowest first: ``physics`` (the contact law, once),
``neighbors``, ``minimize``, ``backends`` (the ``jax`` and ``numba`` engines), ``protocols``
(jam, relax, ensemble), ``results`` and ``contacts``, the analysis (``observables``,
``mechanics``, ``column``, ``microscope``, ``theory``, ``grad``, ``inference``: the last three
imported when asked for), ``io`` (scenes, files, plots) and
``apps`` (the CLI).
"""

from . import column, io, mechanics, observables, physics
from .contacts import find_contacts, packing_from_positions
from .io.scene import (PRESETS, Material, Output, Particles, Run, Scene, SceneError, State,
                       load_scene, parse_overrides)
from .microscope import Microscope, observe
from .physics.units import Units
from .protocols import (Ensemble, JamWarning, ensemble, jam, random_start, relax, relax_ensemble,
                        sample_radii_um)
from .results import Contacts, Packing

__version__ = "0.1.0"

__all__ = [
    "jam",
    "observe",
    "Microscope",
    "relax",
    "ensemble",
    "relax_ensemble",
    "Ensemble",
    "Scene",
    "Particles",
    "Material",
    "State",
    "Run",
    "Output",
    "SceneError",
    "load_scene",
    "parse_overrides",
    "PRESETS",
    "Packing",
    "Contacts",
    "find_contacts",
    "packing_from_positions",
    "random_start",
    "Units",
    "JamWarning",
    "sample_radii_um",
    "observables",
    "mechanics",
    "column",
    "physics",
    "io",
]
