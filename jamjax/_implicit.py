"""Gradients through a jammed state by implicit differentiation at the enthalpy minimum.

At a minimum y*(α) of H(y; α) = U(y; α) + Π V(y) the generalised force vanishes,
g(y*, α) = ∇_y H = 0, so dy*/dα = −H_yy⁻¹ ∂_α g and, for an observable O(y, α),

    dO/dα = ∂_α O − vᵀ ∂_α g,      H_yy v = ∇_y O          (one linear solve per observable).

The unknowns y are the droplet positions *and* the box (at fixed pressure the box responds to
α: the packing swells or shrinks to keep P = Π), in the minimiser's mass-weighted coordinates.
The solve uses only Hessian–vector products (forward-over-reverse autodiff of the enthalpy over
the packing's contacts) with conjugate gradients. H_yy is singular: d global translations, and
rattlers (droplets with fewer than d + 1 contacts, which the force network does not hold). Both
are projected out — translations by removing the mean displacement, rattlers by freezing their
coordinates — and a tiny Tikhonov shift (1e-10 of the mean contact stiffness) guards against
the remaining soft modes, so the solve never returns NaN. The forward minimisation is not
differentiated (it is a stop-gradient black box): only its fixed point is.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import observables as obs
from ._energy import energy
from ._packing import Packing

__all__ = ["Stationary", "stationary_point", "implicit_grad", "CONTACT_MARGIN"]

CONTACT_MARGIN = 1e-9   # pairs closer than contact + margin (reduced) enter the Hessian
RIDGE = 1e-10           # Tikhonov shift, relative to the mean contact stiffness


class Stationary(NamedTuple):
    """A packing's minimum as a differentiable function of α (reduced units).

    ``y`` = (positions s·L (N·d), M ln(L/L0) (1 or 0)), flattened; ``mask`` is 1 for the
    degrees of freedom kept in the solve (non-rattlers, box) and 0 for rattlers."""

    y: jax.Array
    alpha: float
    pressure: float | None     # p̂ at fixed pressure, None at fixed volume
    box0: jax.Array            # (d,) reference box L0
    mass: float                # M of the box coordinate
    radii: jax.Array
    pairs: jax.Array           # (2, C) contact pairs
    mask: jax.Array            # (N·d + n_box,)
    n: int
    dim: int

    @property
    def n_box(self) -> int:
        return 0 if self.pressure is None else 1

    def unpack(self, y):
        """(fractional positions s (N, d), box (d,)) from y."""
        pos = y[: self.n * self.dim].reshape(self.n, self.dim)
        if self.n_box:
            box = self.box0 * jnp.exp(y[-1] / self.mass)
        else:
            box = self.box0
        return pos / self.box0, box

    def enthalpy(self, y, alpha):
        s, box = self.unpack(y)
        H = energy(s, box, self.radii, alpha, self.pairs)
        if self.n_box:
            H = H + self.pressure * jnp.prod(box)
        return H


def stationary_point(p: Packing, *, box_mass: float = 0.05) -> Stationary:
    """Describe packing ``p``'s minimum for implicit differentiation."""
    n, d = p.n, p.dim
    box0 = jnp.asarray(p.box)
    y = jnp.asarray((p.positions / p.box * p.box).reshape(-1))
    fixed_pressure = p.pressure_target is not None
    if fixed_pressure:
        y = jnp.concatenate([y, jnp.zeros(1)])
    c = p.contacts
    pairs = jnp.asarray(np.stack([c.i, c.j]) if c.n else np.zeros((2, 0), int))
    rattler = obs.rattlers(p)
    mask = np.repeat(~rattler, d).astype(np.float64)
    if fixed_pressure:
        mask = np.concatenate([mask, [1.0]])
    mass = float(np.sqrt(box_mass * n) * np.mean(p.box))
    return Stationary(y, float(p.alpha), p.pressure_target if fixed_pressure else None, box0,
                      mass, jnp.asarray(p.radii), pairs, jnp.asarray(mask), n, d)


def _project(st: Stationary, v):
    """Remove the translation components of the (non-rattler) positions, zero rattlers."""
    v = v * st.mask
    pos = v[: st.n * st.dim].reshape(st.n, st.dim)
    alive = st.mask[: st.n * st.dim].reshape(st.n, st.dim)
    mean = jnp.sum(pos, axis=0) / jnp.maximum(jnp.sum(alive, axis=0), 1.0)
    pos = (pos - mean) * alive
    return jnp.concatenate([pos.reshape(-1), v[st.n * st.dim:]])


def implicit_grad(st: Stationary, observable: Callable, *, tol: float = 1e-10,
                  maxiter: int | None = None):
    """d observable(y*(α), α) / dα at the packing's minimum, and the solve's diagnostics.

    ``observable(st, y, alpha) -> scalar`` must be differentiable in y and α. Returns
    ``(value, gradient, info)`` with info = dict(cg_iterations, residual).
    """
    alpha = jnp.asarray(st.alpha)
    y = st.y
    grad_y = jax.grad(st.enthalpy, argnums=0)

    def hvp(v):
        return jax.jvp(lambda q: grad_y(q, alpha), (y,), (v,))[1]

    # the scale of the Hessian: mean contact stiffness k = α f/δ
    from ._energy import pair_geometry, pair_force
    s, box = st.unpack(y)
    g = pair_geometry(s, box, st.radii, st.pairs)
    f = pair_force(g.delta, g.rt, alpha)
    k_mean = jnp.mean(jnp.where(g.delta > 0, alpha * f / jnp.maximum(g.delta, 1e-300), 0.0))
    ridge = RIDGE * jnp.maximum(k_mean, 1e-300)

    def matvec(v):
        v = _project(st, v)
        return _project(st, hvp(v)) + ridge * v

    value, (dO_dy, dO_da) = jax.value_and_grad(lambda q, a: observable(st, q, a),
                                               argnums=(0, 1))(y, alpha)
    rhs = _project(st, dO_dy)
    maxiter = maxiter or 20 * int(y.size)
    v, _ = jax.scipy.sparse.linalg.cg(matvec, rhs, tol=tol, maxiter=maxiter)
    residual = jnp.linalg.norm(matvec(v) - rhs) / jnp.maximum(jnp.linalg.norm(rhs), 1e-300)
    dg_da = jax.jvp(lambda a: grad_y(y, a), (alpha,), (jnp.ones_like(alpha),))[1]
    grad = dO_da - jnp.vdot(_project(st, v), dg_da)
    return value, grad, {"residual": float(residual)}
