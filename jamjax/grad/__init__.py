"""Gradients through jammed states: implicit differentiation at the enthalpy minimum."""

from .implicit import (Stationary, adjoint_term, adjoint_terms, dy_dalpha, dy_dpressure,
                       implicit_grad, stationary_point)

__all__ = ["Stationary", "stationary_point", "implicit_grad", "adjoint_term", "adjoint_terms",
           "dy_dalpha", "dy_dpressure"]
