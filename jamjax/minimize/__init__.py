"""Minimisers: FIRE 2.0 and damped dynamics on pytrees (``fire``, JAX: imported when first
used), and the engine-independent description of a minimisation (``problem``): its static
structure, parameters and status."""

from .._lazy import lazy_attributes
from .problem import (UNJAMMED_FORCE, FireConfig, Params, Problem, Status, box_mass, residuals)

__all__ = ["FireConfig", "FireState", "fire_init", "fire_step", "damped_step", "Problem",
           "Params", "Status", "UNJAMMED_FORCE", "box_mass", "residuals"]

__getattr__, __dir__ = lazy_attributes(
    __name__, dict.fromkeys(("FireState", "fire_init", "fire_step", "damped_step"), ".fire"))
