"""optax transformations for the few-parameter, expensive losses of ``jamjax.inference`` (each
loss evaluation relaxes a whole ensemble): a secant step for one parameter, BFGS for a few."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["scale_by_secant", "scale_by_bfgs"]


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


