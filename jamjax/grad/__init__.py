"""Gradients through jammed states: implicit differentiation at the enthalpy minimum."""

from .implicit import Stationary, adjoint_term, dy_dalpha, implicit_grad, stationary_point

__all__ = ["Stationary", "stationary_point", "implicit_grad", "adjoint_term", "dy_dalpha"]
