"""Protocols: from a scene to jammed packings. Set-up (radii, random start, column), the stage
loop over an engine (``driver``), the schedules, ``jam`` / ``relax`` and ``ensemble``."""

from .ensemble import Ensemble, ensemble, relax_ensemble
from .jam import JamWarning, jam, relax
from .setup import random_start, sample_radii_um

__all__ = ["jam", "relax", "ensemble", "relax_ensemble", "Ensemble", "JamWarning",
           "random_start", "sample_radii_um"]
