"""Optimisers for the few-parameter, expensive losses of ``jamjax.inference`` (each loss
evaluation relaxes a whole ensemble): :func:`minimise_few`, the trust-region quasi-Newton search
the fits use (it keeps the best point and says when it stalls), and two optax transformations
(a secant step for one parameter, BFGS for a few) for optax users."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["scale_by_secant", "scale_by_bfgs", "minimise_few", "Minimum", "Trial"]


class _SecantState(NamedTuple):
    prev_params: jax.Array
    prev_grad: jax.Array
    count: jax.Array


class _BfgsState(NamedTuple):
    prev_params: jax.Array
    prev_grad: jax.Array
    inverse_hessian: jax.Array
    count: jax.Array


def scale_by_bfgs(learning_rate: float, max_step: float = 0.1):
    """An optax transformation for a smooth loss of a few parameters: quasi-Newton steps
    −H⁻¹ g with the inverse Hessian built by BFGS updates from successive gradients (the first
    update also sets its scale, sᵀy/yᵀy), gradient steps of ``learning_rate`` until then or when
    the curvature is not positive; each component clipped to ``max_step``. For the joint fit
    of α and Π, whose loss valley is long and narrow (the areas fix mostly Π^{1/α})."""
    import optax

    def init(params):
        n = params.size
        return _BfgsState(params, jnp.zeros_like(params), jnp.eye(n), jnp.zeros((), jnp.int32))

    def update(grads, state, params):
        s = params - state.prev_params
        y = grads - state.prev_grad
        sy = jnp.vdot(s, y)
        ok = (state.count > 0) & (sy > 1e-300)
        H0 = jnp.where(state.count == 1, jnp.vdot(s, y) / jnp.maximum(jnp.vdot(y, y), 1e-300)
                       * jnp.eye(params.size), state.inverse_hessian)
        rho = 1.0 / jnp.where(ok, sy, 1.0)
        eye = jnp.eye(params.size)
        Hn = (eye - rho * jnp.outer(s, y)) @ H0 @ (eye - rho * jnp.outer(y, s)) + rho * jnp.outer(s, s)
        H = jnp.where(ok, Hn, state.inverse_hessian)
        step = jnp.where(ok, -H @ grads, -learning_rate * grads)
        step = jnp.clip(step, -max_step, max_step)
        return step, _BfgsState(params, grads, H, state.count + 1)

    return optax.GradientTransformation(init, update)


def scale_by_secant(learning_rate: float, max_step: float = 0.1):
    """An optax transformation for a smooth one-parameter loss: a Newton step with the
    curvature estimated from the last two gradients (secant), falling back to a gradient step
    of size ``learning_rate`` while the curvature is unknown or not positive; every step is
    clipped to ``max_step``. Each loss evaluation is a relaxation of the whole ensemble, so
    few iterations matter more than optax's usual adaptive first-order steps (Adam with
    momentum oscillated for 40 iterations around α = 1.25 in a test)."""
    import optax

    def init(params):
        return _SecantState(params, jnp.zeros_like(params), jnp.zeros((), jnp.int32))

    def update(grads, state, params):
        dp = params - state.prev_params
        dg = grads - state.prev_grad
        curvature_ok = (state.count > 0) & (dp * dg > 0)
        newton = -grads * dp / jnp.where(curvature_ok, dg, 1.0)
        step = jnp.where(curvature_ok, newton, -learning_rate * grads)
        step = jnp.clip(step, -max_step, max_step)
        return step, _SecantState(params, grads, state.count + 1)

    return optax.GradientTransformation(init, update)




class Trial(NamedTuple):
    """One evaluation of :func:`minimise_few`: the point, the value, the gradient, whether it
    became the best point, and what the caller attached (``info``)."""

    theta: "np.ndarray"
    value: float
    grad: "np.ndarray"
    accepted: bool
    info: object


class Minimum(NamedTuple):
    """The best point of :func:`minimise_few` and how the search ended: ``status`` is
    ``"converged"`` (the Newton step from the best point is below ``tol``, or the decrease it
    predicts is below ``noise``), ``"stalled"`` (``max_rejections`` trial steps in a row did
    not improve on the best point, or the trust radius shrank below ``tol``) or
    ``"max_iterations"``."""

    theta: "np.ndarray"
    value: float
    grad: "np.ndarray"
    hessian: "np.ndarray"
    info: object
    status: str
    trials: tuple


def _positive_definite(H, floor: float):
    """H with its eigenvalues replaced by max(|λ|, floor · max|λ|): a descent metric."""
    import numpy as np

    H = 0.5 * (H + H.T)
    lam, V = np.linalg.eigh(H)
    top = max(float(np.max(np.abs(lam))), 1e-300)
    lam = np.maximum(np.abs(lam), floor * top)
    return (V * lam) @ V.T


def minimise_few(evaluate, theta0, hessian0, *, tol, lower=None, upper=None, radius=0.25,
                 max_radius=1.0, max_iterations=40, max_rejections=4, noise=0.0,
                 on_trial=None, on_bound=None):
    """Minimise an expensive, smooth function of a few parameters: trust-region quasi-Newton
    steps from the best point found so far, so the search never walks away from it.

    ``evaluate(theta, best_info) -> (value, grad, info)`` (``best_info``: what the best point's
    evaluation attached, e.g. the packings to relax from); ``hessian0`` its curvature at
    ``theta0`` (a finite-difference Hessian), updated by BFGS from every trial (accepted or
    not: its curvature holds either way). Each step −H⁻¹g is cut to the trust ``radius``
    (doubled after a good step, halved after a failed one) and into [``lower``, ``upper``]
    (``on_bound(k, value)`` is told when a component is held there). ``tol`` (per parameter):
    a Newton step smaller than it is convergence; ``noise``: a predicted decrease below it is
    convergence too (the value's own jitter, e.g. from contacts that open and close).
    ``on_trial(trial, n)`` sees every evaluation. Returns a :class:`Minimum`: the best point,
    never the last one."""
    import numpy as np

    tol = np.broadcast_to(np.asarray(tol, float), np.shape(theta0))
    lo = np.full(np.shape(theta0), -np.inf) if lower is None else np.asarray(lower, float)
    hi = np.full(np.shape(theta0), np.inf) if upper is None else np.asarray(upper, float)
    theta = np.clip(np.asarray(theta0, float), lo, hi)
    value, grad, info = evaluate(theta, None)
    grad = np.asarray(grad, float)
    trials = [Trial(theta, value, grad, True, info)]
    if on_trial:
        on_trial(trials[-1], 1)
    H = _positive_definite(np.asarray(hessian0, float), 1e-6)
    best = trials[-1]
    rejections, status = 0, "max_iterations"
    for _ in range(max_iterations):
        newton = -np.linalg.solve(H, best.grad)
        predicted = -(best.grad @ newton + 0.5 * newton @ H @ newton)
        if np.all(np.abs(newton) < tol) or predicted < noise:
            status = "converged"
            break
        step = newton
        scale = float(np.max(np.abs(step)))
        if scale > radius:
            step = step * (radius / scale)
        target = np.clip(best.theta + step, lo, hi)
        if on_bound is not None:
            for k in np.flatnonzero(target != best.theta + step):
                on_bound(int(k), float(target[k]))
        step = target - best.theta
        if np.all(np.abs(step) < tol):
            status = "converged"              # the bound holds the best point
            break
        value, grad, info = evaluate(target, best.info)
        grad = np.asarray(grad, float)
        model = -(best.grad @ step + 0.5 * step @ H @ step)
        better = bool(np.isfinite(value) and value < best.value)
        s, y = step, grad - best.grad
        if np.isfinite(value) and s @ y > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
            Hs = H @ s
            H = H - np.outer(Hs, Hs) / (s @ Hs) + np.outer(y, y) / (s @ y)
            H = _positive_definite(H, 1e-6)
        trials.append(Trial(target, value, grad, better, info))
        if on_trial:
            on_trial(trials[-1], len(trials))
        if better:
            ratio = (best.value - value) / max(model, 1e-300)
            best = trials[-1]
            rejections = 0
            if ratio > 0.75 and float(np.max(np.abs(step))) >= 0.99 * radius:
                radius = min(2.0 * radius, max_radius)
            elif ratio < 0.25:
                radius = 0.5 * radius
        else:
            rejections += 1
            radius = 0.5 * float(np.max(np.abs(step)))
            if rejections >= max_rejections or np.all(radius < tol):
                status = "stalled"
                break
    return Minimum(best.theta, best.value, best.grad, H, best.info, status, tuple(trials))
