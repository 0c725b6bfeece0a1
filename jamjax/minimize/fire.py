"""FIRE 2.0 (Guénolé et al., Comput. Mater. Sci. 175, 109584, 2020) on mass-weighted pytrees.

``fire_step`` advances one replica by one step, given its generalised force function. The
coordinates are already mass-weighted (unit masses), so the power P = F·v and the mixing
v ← (1 − a) v + a |v| F/|F| are plain Euclidean sums over all leaves.

Per step: (1) P = F·v; if P > 0 for more than ``n_delay`` steps, dt ← min(f_inc dt, dt_max) and
a ← f_a a; if P ≤ 0 (after the initial delay) dt ← max(f_dec dt, dt_min), a ← a_start, the
coordinates go back half a step and v ← 0. (2) Semi-implicit Euler: v ← v + dt F, mixing,
x ← x + dt v, with each droplet's step clipped to ``max_step`` and the box's log-size change to
``max_box_step`` (keeps heavily overlapped starts from blowing up). (3) New forces.

Why our own FIRE rather than jax-md's ``minimize.fire_descent_box``: see docs/minimizer.md
(measured with benchmarks/fire_vs_jaxmd.py).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .problem import FireConfig

__all__ = ["FireConfig", "FireState", "fire_init", "fire_step", "damped_step"]

tree_map = jax.tree_util.tree_map


class FireState(NamedTuple):
    """One replica's minimiser state; x, v and force are pytrees of equal structure."""

    x: object
    v: object
    force: object
    aux: object
    dt: jax.Array
    a: jax.Array
    n_pos: jax.Array
    step: jax.Array


def _dots(F, v):
    """(F·v, v·v, F·F) over all leaves, in one pass per leaf (one fused reduction)."""
    out = 0.0
    for f, u in zip(jax.tree_util.tree_leaves(F), jax.tree_util.tree_leaves(v)):
        out = out + jnp.sum(jnp.stack([f * u, u * u, f * f]).reshape(3, -1), axis=1)
    return out[0], out[1], out[2]


def fire_init(x, force, aux, dt_max, cfg: FireConfig = FireConfig()) -> FireState:
    """A state at rest at x with the given force (and auxiliary data) there."""
    dtype = jax.tree_util.tree_leaves(x)[0].dtype
    dt_max = jnp.asarray(dt_max, dtype)
    return FireState(x, tree_map(jnp.zeros_like, x), force, aux, dt_max * cfg.dt_start_fraction,
                     jnp.asarray(cfg.a_start, dtype), jnp.zeros((), jnp.int32),
                     jnp.zeros((), jnp.int32))


def fire_step(state: FireState, force_fn: Callable, dt_max, step_limit: Callable,
              cfg: FireConfig = FireConfig()) -> FireState:
    """One FIRE 2.0 step. ``step_limit(dx) -> scale`` (a pytree of per-element factors ≤ 1)
    bounds the displacement of this step.

    The three scalar products the step needs (F·v, |v|², |F|²) are taken in one pass before
    anything moves: after the uphill reset v' = 0 or v, the Euler velocity v1 = v' + dt F has
    |v1|² = |v'|² + 2 dt F·v' + dt² |F|², and the mixed velocity is c_v v' + c_f F. So a step is
    one reduction and one elementwise update, not five passes (a third of the step's cost at
    N = 2000 on CPU went into those passes)."""
    x, v, F = state.x, state.v, state.force
    dt, a, n_pos = state.dt, state.a, state.n_pos
    fv, vv, ff = _dots(F, v)
    uphill = fv <= 0
    past_delay = state.step >= cfg.n_delay
    n_pos = jnp.where(uphill, 0, n_pos + 1)
    grow = (~uphill) & (n_pos > cfg.n_delay)
    shrink = uphill & past_delay
    dt = jnp.where(grow, jnp.minimum(dt * cfg.f_inc, dt_max),
                   jnp.where(shrink, jnp.maximum(dt * cfg.f_dec, dt_max * cfg.dt_min_fraction), dt))
    a = jnp.where(grow, a * cfg.f_a, jnp.where(shrink, cfg.a_start, a))
    keep = jnp.where(uphill, 0.0, 1.0)                    # v' = keep · v
    v1_norm = jnp.sqrt(jnp.maximum(keep * vv + 2.0 * dt * keep * fv + dt * dt * ff, 0.0))
    f_norm = jnp.sqrt(jnp.where(ff > 0, ff, 1.0))
    mix = jnp.where(ff > 0, a * v1_norm / f_norm, 0.0)
    c_v = (1.0 - a) * keep                                 # v_new = c_v v + c_f F
    c_f = (1.0 - a) * dt + mix
    back = jnp.where(uphill, -0.5 * dt, 0.0)               # uphill: back off half a step
    v = tree_map(lambda vi, fi: c_v * vi + c_f * fi, v, F)
    scale = step_limit(tree_map(lambda vi: dt * vi, v))
    x = tree_map(lambda xi, vi, vn, si: xi + back * vi + si * dt * vn, x, state.v, v, scale)
    v = tree_map(lambda vi, si: si * vi, v, scale)
    F, aux = force_fn(x)
    return FireState(x, v, F, aux, dt, a, n_pos, state.step + 1)


def damped_step(state: FireState, force_fn: Callable, dt, step_limit: Callable, mass, drag
                ) -> FireState:
    """One step of Newtonian dynamics with a viscous drag −γ v (the ``damped_md`` protocol):
    semi-implicit Euler with the drag taken implicitly, v ← (v + dt F/m) / (1 + dt γ/m),
    x ← x + dt v (stable for any γ dt/m), with the same per-step displacement clip as FIRE.
    ``mass`` and ``drag`` are pytrees like x (per element, broadcastable). FIRE's dt/a/n_pos
    fields are carried unchanged."""
    v = tree_map(lambda vi, fi, mi, gi: (vi + dt * fi / mi) / (1.0 + dt * gi / mi),
                 state.v, state.force, mass, drag)
    scale = step_limit(tree_map(lambda vi: dt * vi, v))
    x = tree_map(lambda xi, vi, si: xi + si * dt * vi, state.x, v, scale)
    v = tree_map(lambda vi, si: si * vi, v, scale)
    F, aux = force_fn(x)
    return FireState(x, v, F, aux, state.dt, state.a, state.n_pos, state.step + 1)
