"""Minimisers: FIRE 2.0 and damped dynamics on pytrees (``fire``), and the engine-independent
description of a minimisation (``problem``): its static structure, parameters and status."""

from .fire import FireConfig, FireState, damped_step, fire_init, fire_step
from .problem import (UNJAMMED_FORCE, Params, Problem, Status, box_mass, residuals)

__all__ = ["FireConfig", "FireState", "fire_init", "fire_step", "damped_step", "Problem",
           "Params", "Status", "UNJAMMED_FORCE", "box_mass", "residuals"]
