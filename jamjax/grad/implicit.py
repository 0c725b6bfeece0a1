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

import dataclasses
import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .. import observables as obs
from .._x64 import x64
from ..physics import box as boxes
from ..physics.pairs import energy, pair_force, pair_geometry
from ..results import Packing

__all__ = ["Stationary", "stationary_point", "implicit_grad", "adjoint_term", "adjoint_terms",
           "dy_dalpha", "dy_dpressure"]

RIDGE = 1e-10           # Tikhonov shift, relative to the mean contact stiffness


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=["y", "alpha", "pressure", "box0", "mass", "radii", "pairs", "mask"],
                   meta_fields=["n", "dim", "n_box", "law"])
@dataclasses.dataclass(frozen=True)
class Stationary:
    """A packing's minimum as a differentiable function of α (reduced units).

    ``y`` = (positions s·L0 (N·d), M ln(L/L0) (1, fixed pressure only)), flattened; ``mask`` is
    1 for the degrees of freedom kept in the solve (non-rattlers, box) and 0 for rattlers.
    A box matrix H0 (a triclinic or sheared packing): positions H0 s, and the box H = T H0 with
    T = e^{y/M} I (``n_box`` 1: the shape kept) or upper-triangular, T_aa = e^{y_aa/M},
    T_ab = y_ab/M (``n_box`` d(d+1)/2: the shape relaxes too), as the minimiser's
    (``minimize.problem``)."""

    y: jax.Array
    alpha: jax.Array
    pressure: jax.Array        # p̂ (0 at fixed volume)
    box0: jax.Array            # (d,) reference box L0, or (d, d) a box matrix H0
    mass: jax.Array            # M of the box coordinate
    radii: jax.Array
    pairs: jax.Array           # (2, C) contact pairs
    mask: jax.Array            # (N·d + n_box,)
    n: int
    dim: int
    n_box: int
    law: str = "princen"

    def replace(self, **kw) -> "Stationary":
        return dataclasses.replace(self, **kw)

    def unpack(self, y):
        """(fractional positions s (N, d), box (d,) or (d, d)) from y."""
        pos = y[: self.n * self.dim].reshape(self.n, self.dim)
        if self.box0.ndim == 2:
            return pos @ jnp.linalg.inv(self.box0).T, self._deformation(y) @ self.box0
        box = self.box0 * jnp.exp(y[-1] / self.mass) if self.n_box else self.box0
        return pos / self.box0, box

    def _deformation(self, y):
        d = self.dim
        if self.n_box == 0:
            return jnp.eye(d, dtype=y.dtype)
        if self.n_box == 1:
            return jnp.exp(y[-1] / self.mass) * jnp.eye(d, dtype=y.dtype)
        rows, cols = boxes.upper_indices(d)
        yb = y[self.n * d:]
        values = jnp.concatenate([jnp.exp(yb[:d] / self.mass), yb[d:] / self.mass])
        return jnp.zeros((d, d), y.dtype).at[rows, cols].set(values)

    def enthalpy(self, y, alpha):
        s, box = self.unpack(y)
        H = energy(s, box, self.radii, alpha, self.pairs, self.law)
        if self.n_box:
            H = H + self.pressure * boxes.volume(box, jnp)
        return H


@x64
def stationary_point(p: Packing, *, box_mass: float = 0.05, shape: bool | None = None
                     ) -> Stationary:
    """Describe packing ``p``'s minimum for implicit differentiation. At fixed pressure the box
    responds: its volume, and its shape too for a triclinic packing jammed with state.box =
    'triclinic' (``shape``: True or False to say otherwise; a sheared box at fixed strain keeps
    its shape)."""
    if p.epsilon != 1.0:
        raise ValueError("stationary_point: a soft-sphere packing with epsilon != 1; make it "
                         "with epsilon = 1 (ε the energy unit)")
    n, d = p.n, p.dim
    box0 = jnp.asarray(p.box)
    fixed_pressure = p.pressure_target is not None
    if p.triclinic:
        if shape is None:
            shape = p.scene is None or p.scene.state.box == "triclinic"
        n_box = (d * (d + 1) // 2 if shape else 1) if fixed_pressure else 0
        y = jnp.concatenate([jnp.asarray(p.positions.reshape(-1)), jnp.zeros(n_box)])
        scale = float(np.mean(np.diagonal(p.box)))
    else:
        if shape:
            raise ValueError("stationary_point: shape = True needs a triclinic packing")
        n_box = 1 if fixed_pressure else 0
        y = jnp.asarray((p.positions / p.box * p.box).reshape(-1))
        if fixed_pressure:
            y = jnp.concatenate([y, jnp.zeros(1)])
        scale = float(np.mean(p.box))
    c = p.contacts
    # device_put, not jnp.asarray: the latter compiles a conversion for every new shape
    pairs = jax.device_put(np.stack([c.i, c.j]) if c.n else np.zeros((2, 0), int))
    rattler = obs.rattlers(p)
    mask = np.repeat(~rattler, d).astype(np.float64)
    mask = np.concatenate([mask, np.ones(n_box)])
    mass = float(np.sqrt(box_mass * n) * scale)
    return Stationary(y, jnp.asarray(float(p.alpha)),
                      jnp.asarray(p.pressure_target if fixed_pressure else 0.0), box0,
                      jnp.asarray(mass), jnp.asarray(p.radii), pairs, jnp.asarray(mask), n, d,
                      n_box, p.law)


def _project(st: Stationary, v):
    """Remove the translation components of the (non-rattler) positions, zero rattlers."""
    v = v * st.mask
    pos = v[: st.n * st.dim].reshape(st.n, st.dim)
    alive = st.mask[: st.n * st.dim].reshape(st.n, st.dim)
    mean = jnp.sum(pos, axis=0) / jnp.maximum(jnp.sum(alive, axis=0), 1.0)
    pos = (pos - mean) * alive
    return jnp.concatenate([pos.reshape(-1), v[st.n * st.dim:]])


def _padded(st: Stationary) -> Stationary:
    """Pad the contact list to a multiple of 256 (index N: an empty slot) so that the compiled
    solve is reused while contacts open and close (padded on the host: an eager pad or
    concatenate would compile anew for every contact count)."""
    pairs = np.asarray(st.pairs)
    c = pairs.shape[1]
    size = max(256, -(-c // 256) * 256)
    if size == c:
        return st
    pad = np.full((2, size - c), st.n, pairs.dtype)
    return st.replace(pairs=jax.device_put(np.concatenate([pairs, pad], axis=1)))


@jax.jit
def _solve(st: Stationary, rhs, tol=1e-10):
    """v with (P H P + ε) v = P rhs, by conjugate gradients on Hessian–vector products."""
    alpha = jnp.asarray(st.alpha)
    y = st.y
    grad_y = jax.grad(st.enthalpy, argnums=0)

    def hvp(v):
        return jax.jvp(lambda q: grad_y(q, alpha), (y,), (v,))[1]

    # scale of the Hessian: the mean contact stiffness k = α f / δ
    s, box = st.unpack(y)
    g = pair_geometry(s, box, st.radii, st.pairs)
    touching = g.delta > 0
    f = pair_force(g.delta, g.scale(st.law), alpha, law_name=st.law)
    k = jnp.where(touching, alpha * f / jnp.where(touching, g.delta, 1.0), 0.0)
    ridge = RIDGE * jnp.maximum(jnp.sum(k) / jnp.maximum(jnp.sum(touching), 1), 1e-300)

    def matvec(v):
        v = _project(st, v)
        return _project(st, hvp(v)) + ridge * v

    rhs = _project(st, rhs)
    v, _ = jax.scipy.sparse.linalg.cg(matvec, rhs, tol=tol, maxiter=20 * y.size)
    residual = jnp.linalg.norm(matvec(v) - rhs) / jnp.maximum(jnp.linalg.norm(rhs), 1e-300)
    return _project(st, v), residual


def _dg_dalpha(st: Stationary):
    grad_y = jax.grad(st.enthalpy, argnums=0)
    return jax.jvp(lambda a: grad_y(st.y, a), (st.alpha,), (jnp.ones_like(st.alpha),))[1]


def _dg_dpressure(st: Stationary):
    """∂(∇_y H)/∂p̂ = ∇_y V (the box coordinate only; zero at fixed volume)."""
    grad_y = jax.grad(lambda y, p: st.replace(pressure=p).enthalpy(y, st.alpha), argnums=0)
    return jax.jvp(lambda p: grad_y(st.y, p), (st.pressure,), (jnp.ones_like(st.pressure),))[1]


@jax.jit
def _adjoint2(st: Stationary, rhs, tol):
    v, residual = _solve(st, rhs, tol)
    return -jnp.vdot(v, _dg_dalpha(st)), -jnp.vdot(v, _dg_dpressure(st)), residual


@x64
def adjoint_terms(st: Stationary, dO_dy, *, tol: float = 1e-10):
    """The parts of dO/dα and dO/dp̂ that flow through the minimum, from one linear solve:
    (−vᵀ ∂_α g, −vᵀ ∂_p̂ g, relative CG residual) with H_yy v = ∂O/∂y."""
    ta, tp, residual = _adjoint2(_padded(st), jnp.asarray(dO_dy), tol)
    return ta, tp, float(residual)


@x64
def dy_dpressure(st: Stationary, *, tol: float = 1e-10):
    """dy*/dp̂ = −H⁻¹ ∇_y V (projected): how the minimum moves with the pressure."""
    stp = _padded(st)
    v, _ = _solve(stp, _dg_dpressure(stp), tol)
    return -v


@jax.jit
def _adjoint(st: Stationary, rhs, tol):
    v, residual = _solve(st, rhs, tol)
    return -jnp.vdot(v, _dg_dalpha(st)), residual


@x64
def dy_dalpha(st: Stationary, *, tol: float = 1e-10):
    """dy*/dα = −H⁻¹ ∂_α g (projected): how the minimum moves with α."""
    stp = _padded(st)
    v, _ = _solve(stp, _dg_dalpha(stp), tol)
    return -v


@x64
def adjoint_term(st: Stationary, dO_dy, *, tol: float = 1e-10):
    """−vᵀ ∂_α g with H_yy v = ∂O/∂y: the part of dO/dα that flows through the minimum.
    Returns (term, relative CG residual)."""
    term, residual = _adjoint(_padded(st), jnp.asarray(dO_dy), tol)
    return term, float(residual)


@x64
def implicit_grad(st: Stationary, observable: Callable, *, tol: float = 1e-10):
    """d observable(y*(α), α) / dα at the packing's minimum.

    ``observable(st, y, alpha) -> scalar`` must be differentiable in y and α. Returns
    ``(value, gradient, info)`` with info = dict(residual) of the linear solve.
    """
    alpha = jnp.asarray(st.alpha)
    value, (dO_dy, dO_da) = jax.value_and_grad(lambda q, a: observable(st, q, a),
                                               argnums=(0, 1))(st.y, alpha)
    term, residual = adjoint_term(st, dO_dy, tol=tol)
    return value, dO_da + term, {"residual": residual}
