"""jamjax: differentiable simulator of jammed emulsions and soft-sphere packings in JAX.

Droplets with (generalised) Princen contact forces f = σ R̃ (A/R̃²)^α are compressed at a fixed
osmotic pressure (or volume fraction) in a periodic box until they jam; the packing, its
contact forces and their distribution P(f) are the result (Brujić, Edwards, Hopkinson & Makse,
Physica A 327, 201 (2003)).

Importing jamjax changes nothing in the process: jamjax's own computations run in 64-bit mode
inside ``jax.enable_x64(True)``, the caller's JAX code keeps its precision, and no XLA flag or
environment variable is set or read. Layers, lowest first: ``physics`` (the contact law, once);
``scene`` (what to simulate, and its checks), ``neighbors`` and ``results`` (a Packing as plain
data); ``minimize``; ``backends`` (the ``jax`` and ``numba`` engines) and ``contacts``;
``observables``; ``protocols`` (jam, relax, ensemble), ``grad``, ``theory``; the analysis
(``mechanics``, ``column``, ``microscope``); ``inference`` and ``aqs`` (quasistatic shear,
``jamjax.shear``); ``io`` (files and plots) and ``apps``
(the CLI). Imports point down the stack only (tests/test_layers.py). ``mechanics``, ``theory``,
``grad`` and ``inference`` (JAX's autodiff) are imported when first used, and JAX with them:
``jamjax.jam`` on the numba engine, its analysis and its files run without importing JAX.
"""

from ._lazy import lazy_attributes
from . import column, io, observables, physics, scene
from .contacts import find_contacts, packing_from_positions
from .scene import (PRESETS, Material, Output, Particles, Run, Scene, SceneError, State,
                       load_scene, parse_overrides)
from .microscope import Microscope, observe
from .physics.units import Units
from .protocols import (Ensemble, JamWarning, ensemble, jam, random_start, relax, relax_ensemble,
                        sample_radii_um)
from .results import Contacts, Packing
from .aqs import shear

__version__ = "0.1.0"

__all__ = [
    "jam",
    "shear",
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
    "scene",
]

__getattr__, __dir__ = lazy_attributes(
    __name__, {m: f".{m}" for m in ("mechanics", "theory", "grad", "inference")})
