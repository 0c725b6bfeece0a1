"""Fit the force-law exponent α — and the osmotic pressure Π — back from observed data.

Routes:

* :func:`fit_alpha` — gradient-based fits on jammed ensembles: the simulation is a batch of
  fixed-pressure jammed states at the scene's pressure, size distribution and σ; gradients
  come from implicit differentiation at the enthalpy minimum (``jamjax.grad``). At a known Π it
  fits α from the distribution of the observed values; with ``fit_pressure=True`` it fits α and
  Π together, adding the droplets' force balance (below).
* :func:`fit_force_balance` — from one static configuration (positions, radii, contact areas):
  the α that best balances the forces on every droplet. No simulation (``jamjax.force_balance``).

Observation models (what the observed numbers are):

* ``"areas"`` (the experiment's case): contact areas A. The experimenter's "forces" are the
  Princen-apparent forces σ A / R̃; the simulation produces the same apparent quantity from its
  own areas (σ A/R̃ = π σ δ whatever α is), so α shows only through the geometry: the overlaps a
  packing needs to carry its load at pressure Π scale like (Π⟨R⟩/σ)^{1/α}.
* ``"forces"``: true contact forces in newtons. At fixed Π their scale is fixed by the virial
  theorem whatever α is, and the shape of P(f/⟨f⟩) is nearly universal near jamming: α is only
  weakly identifiable from forces. The loss-vs-α plot shows it.

Through a microscope (``microscope=``, :mod:`jamjax.microscope`): the simulated packings are
observed as the data were — the same imaging volume, detection limit and measurement errors —
before they are compared. The facets seen are chosen at each evaluation (a stop-gradient
selection, like the contact list); their measured values are differentiable functions of the
packing's coordinates and α, so the gradient runs simulation → microscope → loss.

**The distribution term.** The squared 2-Wasserstein distance between the observed and the
simulated values, from K matched quantiles of the values divided by the observed mean (so both
scale and shape count): W = (1/K) Σ_k (Q_sim(u_k) − Q_obs(u_k))², pooled over the replicas. It
needs no bandwidth or binning and is differentiable in every simulated value (through the
sort). At a known Π the fit minimises W. The areas' scale fixes one combination of α and Π
(δ/R̃ ∝ p̂^{1/α}): with both free, W alone has a long valley, and the shape of P(A) is a weak
second handle.

**The force-balance term** (``fit_pressure=True``). On the droplets wholly inside the imaging
volume, α' minimises the force-balance residual Σ_i |Σ_j f_ij(α') n̂_ij|² / Σ f² of the measured
facets and located centres (``jamjax.force_balance``). Π scales every force alike and cancels:
α' sees α and not Π. It is biased (a droplet wholly inside still misses facets: partners whose
centre is outside, facets below the detection limit), so it is measured like for like: α'_sim
of the simulated replicas seen through the same microscope, selected by the same rule from
what was measured, against α'_obs of the data; the bias cancels. α'_sim is differentiable: at
its minimiser ∂r/∂α' = 0, so dα'/dy = −(∂²r/∂α'∂y)/(∂²r/∂α'²).

**The joint objective**, one function so that its curvature is the fit's Fisher matrix:

    L(α, Π) = W / τ + (α'_sim − α'_obs)² / s²,

each term in units of its own noise: τ is the W of the data against a resample of itself,
scaled by (1 + M_obs/M_sim) for the simulation's own sampling; s² the bootstrap variance of
α'_obs plus that of α'_sim (over droplets). At the truth each term is about 1. One objective,
not stages, because the two handles are not separable: α'_sim moves with Π too (the facets a
droplet misses depend on the overlaps), and W fixes Π only given α. Minimised in
(ln α, ln Π) by a trust-region quasi-Newton search (``jamjax.optimizers.minimise_few``) that
keeps its best point.

**Errors.** Cov(θ) = K⁻¹ C K⁻¹ (θ = ln α, ln Π): K the curvature of L by finite differences of
its gradient, C the covariance of ∇L under the sampling of the data and of the replicas — for W
from the packing-to-packing spread of the quantiles of more packings jammed at the fit, for α'
from a bootstrap over droplets (``_sandwich``). docs/paper.md tabulates, over a grid of (α, Π),
how often the truth lies within 2σ of the fit (benchmarks/joint_fit.py).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import observables as obs
from ._x64 import x64
from .force_balance import (ForceBalanceFit, _Balance, balance_forces, balance_sums,
                            fit_force_balance)
from .grad.implicit import adjoint_terms, dy_dalpha, dy_dpressure, stationary_point
from .observations import Observed, load_observed
from .optimizers import minimise_few, scale_by_bfgs, scale_by_secant
from .physics.pairs import pair_area, pair_force, pair_geometry
from .protocols.ensemble import ensemble, relax_ensemble
from .results import Packing
from .scene import Scene, SceneError, load_scene

__all__ = ["Observed", "load_observed", "FitResult", "fit_alpha", "alpha_loss", "loss_scan",
           "loss_and_grads", "loss_and_grad", "simulated_values", "joint_curvature", "Selection",
           "scale_by_secant", "scale_by_bfgs", "ForceBalanceFit", "fit_force_balance",
           "OBSERVATIONS", "ALPHA_RANGE"]

OBSERVATIONS = ("areas", "forces")
N_QUANTILES = 200
N_BOOT = 200
# The fits and scans keep α inside this range. Below 0.85 the contact stiffness α f/δ ∝
# δ^(α−1) diverges as δ → 0 and FIRE's relaxations need 10–100x the steps (experiment
# preset, N = 500: 92 000 to 2 000 000 steps at α = 0.7, 3 000–13 000 at 0.85); above 2 it
# vanishes at small overlaps and relaxations stall too (2 000 000 steps were not enough at
# α = 2.34). The physical range is 1–1.5 (Princen; Lacasse et al.).
ALPHA_RANGE = (0.85, 2.0)
PRESSURE_SPAN = 10.0        # Π kept within [Π0 / 10, 10 Π0] of the scene's
H_FD = 0.01                 # finite-difference step of the curvature, in ln α and ln Π


# --------------------------------------------------------------------------- the problem


@dataclasses.dataclass(frozen=True)
class _Problem:
    """What the simulation is compared with: the observed quantiles (``q_obs``, values over
    their mean ``scale``), the microscope, and for the joint objective the data's α'
    (``alpha_obs`` ± ``alpha_obs_err`` over ``n_balanced`` droplets), the W noise ``tau`` and
    the α' variance ``fb_var`` (module docstring). ``tau = 1`` and no α': the plain W."""

    observation: str
    levels: np.ndarray
    q_obs: np.ndarray
    scale: float
    microscope: Any = None
    tau: float = 1.0
    alpha_obs: float | None = None
    alpha_obs_err: float | None = None
    n_balanced: int = 0
    fb_var: float = 1.0
    values: np.ndarray | None = None      # observed values / scale (for the bootstrap)

    @property
    def balance(self) -> bool:
        return self.alpha_obs is not None

    def with_weights(self, tau: float, fb_var: float) -> "_Problem":
        return dataclasses.replace(self, tau=float(tau), fb_var=float(fb_var))


def _make_problem(observed: Observed, observation: str, sigma: float, microscope=None, *,
                  balance: bool = False) -> _Problem:
    if microscope is not None:
        observation = "areas" if microscope.forces == "princen" else "forces"
    if observation not in OBSERVATIONS:
        raise SceneError(f"--observe = {observation!r}: must be one of {', '.join(OBSERVATIONS)}")
    vals = observed.values(observation, sigma)
    vals = vals[vals > 0]
    scale = float(np.mean(vals))
    levels = (np.arange(N_QUANTILES) + 0.5) / N_QUANTILES
    prob = _Problem(observation, levels, np.quantile(vals / scale, levels), scale, microscope,
                    values=vals / scale)
    if balance:
        a, err, n = observed.force_balance()
        prob = dataclasses.replace(prob, alpha_obs=a, alpha_obs_err=err, n_balanced=n)
    return prob


def _w2_noise(prob: _Problem, n_sim: int, n_boot: int = N_BOOT) -> float:
    """τ: the mean W of the observed values against bootstrap resamples of themselves, times
    (1 + M_obs/M_sim) for the simulation's own sampling noise."""
    rng = np.random.default_rng(1)
    v = prob.values
    w = [np.mean((np.quantile(rng.choice(v, v.size), prob.levels) - prob.q_obs) ** 2)
         for _ in range(n_boot)]
    return float(np.mean(w) * (1.0 + v.size / max(n_sim, 1)))


# --------------------------------------------------------------------------- the simulated side


@dataclasses.dataclass(frozen=True)
class _Spec:
    """What the compiled functions are specialised on (hashable; not traced)."""

    mode: str                 # "micro" (through a microscope) | "exact" (every contact)
    observation: str
    n: int
    dim: int
    n_box: int
    cut: tuple
    periodic: tuple
    microscope: Any
    voxel: tuple
    balance: bool


class _Batch(NamedTuple):
    """The replicas' arrays at fixed shapes (leading axis: replica). ``pairs`` (2, F) are the
    facets seen, padded with copies of the first one at ``weight`` 0; ``rows`` (N,) the
    droplets the force balance sums (1) or not (0)."""

    y: jax.Array
    box0: jax.Array
    mass: jax.Array
    radii: jax.Array
    pairs: jax.Array
    weight: jax.Array
    z_area: jax.Array
    z_i: jax.Array
    z_j: jax.Array
    cerr: jax.Array
    rows: jax.Array
    origin: jax.Array
    width: jax.Array
    ell: jax.Array


class _Target(NamedTuple):
    q_obs: jax.Array
    levels: jax.Array
    unit: jax.Array           # σ · 1e-6 / observed mean: σ-free µm → units of the mean
    tau: jax.Array
    alpha_obs: jax.Array
    fb_var: jax.Array


class Selection(NamedTuple):
    """Per replica: the facets a microscope sees (``pairs`` (2, F), droplet indices) and the
    droplets the force balance sums (``rows`` (N,) bool); held fixed, they make the loss a
    smooth function of (α, Π) (the finite-difference checks use it)."""

    pairs: np.ndarray
    rows: np.ndarray


def _select(p: Packing, prob: _Problem) -> Selection:
    """What is seen of packing ``p`` now: the facets and the droplets wholly inside."""
    m = prob.microscope
    c = p.contacts
    if m is None:
        keep = obs.force_bearing(p)
        return Selection(np.stack([c.i[keep], c.j[keep]]), ~obs.rattlers(p))
    from . import microscope as mic

    win = mic.window(p, m)
    sel = mic.seen_contacts(p, m)
    u, r = mic.located(p, m, win)
    seen = win.contains(win.coordinates(p.positions * p.units.length_um,
                                        p.box * p.units.length_um))
    return Selection(np.stack([c.i[sel], c.j[sel]]), seen & mic.wholly_inside(u, r, win))


def _as_selection(p: Packing, prob: _Problem, given) -> Selection:
    if given is None:
        return _select(p, prob)
    if isinstance(given, Selection):
        return given
    pairs = np.asarray(given, np.int64).reshape(2, -1)
    return Selection(pairs, _select(p, prob).rows)


def _capacity(count: int, cap: int | None = None) -> int:
    """Padded facet slots: a multiple of 256 with a quarter to spare, kept once chosen."""
    need = max(256, -(-int(math.ceil(1.25 * count)) // 256) * 256)
    return need if cap is None or count > cap else cap


def _spec_and_batch(packings, sts, sels, prob: _Problem, cap: int):
    """The static description and the fixed-shape arrays of the replicas."""
    p0 = packings[0]
    n, d = p0.n, p0.dim
    m = prob.microscope
    rows = []
    if m is not None:
        from . import microscope as mic

        wins = [mic.window(p, m) for p in packings]
        cut, periodic = wins[0].cut, wins[0].periodic
        if any(w.cut != cut for w in wins):
            raise SceneError("fit-alpha: the imaging volume cuts the replicas' boxes along "
                             "different axes; use replicas of one size")
        voxel = tuple(float(v) for v in np.asarray(m.voxel_um, float)[:d])
    else:
        wins, cut, periodic, voxel = None, (False,) * d, (True,) * d, ()
    spec = _Spec("exact" if m is None else "micro", prob.observation, n, d, sts[0].n_box, cut,
                 periodic, m, voxel, prob.balance)
    for k, (p, st, sel) in enumerate(zip(packings, sts, sels)):
        f = sel.pairs.shape[1]
        pairs = np.zeros((2, cap), np.int64)
        if f:
            pairs[:, :f] = sel.pairs
            pairs[:, f:] = sel.pairs[:, :1]
        else:
            pairs[0], pairs[1] = 0, 1
        weight = np.zeros(cap)
        weight[:f] = 1.0
        z_area = np.zeros(cap)
        z_i = np.zeros(cap)
        z_j = np.zeros(cap)
        cerr = np.zeros((n, d))
        if m is not None:
            from .microscope import centre_draws, draws

            za, zr = draws(m, pairs[0], pairs[1], n)
            z_area, z_i, z_j = za, zr[pairs[0]], zr[pairs[1]]
            cerr = centre_draws(m, n, d)
            origin, width = wins[k].origin, wins[k].width
        else:
            origin, width = np.zeros(d), p.box * p.units.length_um
        rows.append(dict(y=np.asarray(st.y), box0=np.asarray(st.box0), mass=np.asarray(st.mass),
                         radii=np.broadcast_to(np.asarray(st.radii), (n,)), pairs=pairs,
                         weight=weight, z_area=z_area, z_i=z_i, z_j=z_j, cerr=cerr,
                         rows=np.asarray(sel.rows, float), origin=np.asarray(origin, float),
                         width=np.asarray(width, float), ell=np.asarray(p.units.length_um)))
    batch = _Batch(**{k: jax.device_put(np.stack([r[k] for r in rows])) for k in _Batch._fields})
    return spec, batch


def _target(prob: _Problem, sigma: float) -> _Target:
    return _Target(jnp.asarray(prob.q_obs), jnp.asarray(prob.levels),
                   jnp.asarray(sigma * 1e-6 / prob.scale), jnp.asarray(prob.tau),
                   jnp.asarray(prob.alpha_obs if prob.balance else 0.0),
                   jnp.asarray(prob.fb_var))


def _measure_one(spec: _Spec, b, alpha):
    """One replica's facets as measured: (value σ-free in µm: A/R̃ or the force; measured
    area µm²; measured R̃ µm; unit vector from i to j between the located centres)."""
    n, d = spec.n, spec.dim
    s = b.y[: n * d].reshape(n, d) / b.box0
    box = b.box0 * jnp.exp(b.y[-1] / b.mass) if spec.n_box else b.box0
    i, j = b.pairs[0], b.pairs[1]
    g = pair_geometry(s, box, b.radii, b.pairs)
    ell = b.ell
    area = pair_area(g.delta, g.rt) * ell**2
    toward = -g.dr                                     # from i to j (reduced units)
    if spec.mode == "exact":
        rt = g.rt * ell
        value = (area / rt if spec.observation == "areas"
                 else pair_force(g.delta, g.rt, alpha) * ell)
        branch = toward * ell
    else:
        from .microscope import measure

        Ri, Rj = b.radii[i], b.radii[j]
        normal = toward / g.r[:, None]
        x_i = (g.r**2 + Ri**2 - Rj**2) / (2.0 * g.r)
        pos_i = s[i] * box * ell - b.origin
        u_i = jnp.where(jnp.asarray(spec.periodic), jnp.mod(pos_i, box * ell), pos_i)
        area, rt, _, _, value = measure(
            jnp, area=area, normal=normal, facet_centre=u_i + (x_i * ell)[:, None] * normal,
            width=b.width, cut_axes=spec.cut, radius_i=Ri * ell, radius_j=Rj * ell,
            alpha=alpha, z_area=b.z_area, z_i=b.z_i, z_j=b.z_j, m=spec.microscope,
            voxel=np.asarray(spec.voxel))
        branch = toward * ell + b.cerr[j] - b.cerr[i]
    norm = jnp.sqrt(jnp.sum(branch * branch, axis=1))
    return value, area, rt, branch / norm[:, None]


def _measure(spec, batch, alpha):
    return jax.vmap(lambda b: _measure_one(spec, b, alpha))(batch)


def _quantiles(v, w, levels):
    """Linear-interpolation quantiles (numpy's default) of the values with weight 1."""
    n = jnp.sum(w > 0)
    srt = jnp.sort(jnp.where(w > 0, v, jnp.inf))
    pos = levels * (n - 1)
    lo = jnp.clip(jnp.floor(pos).astype(jnp.int32), 0, v.size - 1)
    hi = jnp.clip(jnp.minimum(lo + 1, n - 1), 0, v.size - 1)
    frac = pos - lo
    return srt[lo] * (1.0 - frac) + srt[hi] * frac


def _w2(v, w, q_obs, levels):
    return jnp.mean((_quantiles(v, w, levels) - q_obs) ** 2)


def _balance_ratio(spec, batch, measured, a):
    """r(a) pooled over the replicas: Σ_r num_r / Σ_r den_r (``jamjax.force_balance``)."""
    _, area, rt, nhat = measured

    def one(area_r, rt_r, nhat_r, w_r, pairs_r, rows_r):
        f = balance_forces(jnp, area_r * w_r, rt_r, a)
        return balance_sums(jnp, f, nhat_r, pairs_r[0], pairs_r[1], spec.n, rows_r)

    num, den = jax.vmap(one)(area, rt, nhat, batch.weight, batch.pairs, batch.rows)
    return jnp.sum(num) / jnp.sum(den)


def _terms(spec, batch, target, y, alpha, a_star):
    """(W, α'_sim) at the replicas' coordinates y: α'_sim = a* − r'(a*)/r''(a*), with the
    curvature held (the implicit derivative of the minimiser; value a* to rounding)."""
    measured = _measure(spec, batch._replace(y=y), alpha)
    v = (measured[0] * target.unit).reshape(-1)
    w2 = _w2(v, batch.weight.reshape(-1), target.q_obs, target.levels)
    if not spec.balance:
        return w2, a_star
    ratio = lambda a: _balance_ratio(spec, batch, measured, a)  # noqa: E731
    d1 = jax.grad(ratio)
    d2 = jax.grad(d1)
    return w2, a_star - d1(a_star) / jax.lax.stop_gradient(d2(a_star))


def _objective(spec, batch, target, y, alpha, a_star):
    w2, a_sim = _terms(spec, batch, target, y, alpha, a_star)
    value = w2 / target.tau
    if spec.balance:
        value = value + (a_sim - target.alpha_obs) ** 2 / target.fb_var
    return value, (w2, a_sim)


@functools.partial(jax.jit, static_argnums=0)
def _value_and_grad(spec, batch, target, alpha, a_star):
    """The objective's two terms (W/τ, force balance) and their gradients in (y, α)."""
    def terms(y, a):
        w2, a_sim = _terms(spec, batch, target, y, a, a_star)
        fb = (a_sim - target.alpha_obs) ** 2 / target.fb_var if spec.balance else 0.0 * w2
        return jnp.stack([w2 / target.tau, fb]), (w2, a_sim)

    parts, vjp, aux = jax.vjp(terms, batch.y, alpha, has_aux=True)
    grads = [vjp(jnp.asarray([1.0, 0.0])), vjp(jnp.asarray([0.0, 1.0]))]
    return parts, aux, grads


@functools.partial(jax.jit, static_argnums=0)
def _value(spec, batch, target, alpha, a_star):
    return _objective(spec, batch, target, batch.y, alpha, a_star)


@functools.partial(jax.jit, static_argnums=0)
def _ratio(spec, batch, alpha, a):
    return _balance_ratio(spec, batch, _measure(spec, batch, alpha), a)


@functools.partial(jax.jit, static_argnums=0)
def _tangents(spec, batch, target, alpha, a_star, dy, dalpha):
    """Directional derivatives of the scaled values (R, F) and of α'_sim along (dy, dα)."""
    def f(y, a):
        measured = _measure(spec, batch._replace(y=y), a)
        _, a_sim = _terms(spec, batch, target, y, a, a_star)
        return measured[0] * target.unit, a_sim

    return jax.jvp(f, (batch.y, alpha), (dy, dalpha))


@functools.partial(jax.jit, static_argnums=0)
def _facet_values(spec, batch, target, alpha):
    """Scaled values (R, F) and the numpy-side balance inputs of every replica."""
    value, area, rt, nhat = _measure(spec, batch, alpha)
    return value * target.unit, area, rt, nhat


class _State:
    """Replicas at one point: packings, their stationary points and what is seen of them,
    compiled to fixed shapes (``cap`` facet slots; kept while the counts fit)."""

    def __init__(self, packings, prob: _Problem, sigma: float, cap=None, selections=None):
        self.packings = list(packings)
        self.prob = prob
        self.sigma = sigma
        self.sts = _stationaries(self.packings)
        self.sels = [_as_selection(p, prob, None if selections is None else selections[k])
                     for k, p in enumerate(self.packings)]
        counts = [s.pairs.shape[1] for s in self.sels]
        self.cap = _capacity(max(counts), cap)
        self.spec, self.batch = _spec_and_batch(self.packings, self.sts, self.sels, prob,
                                                self.cap)
        self.target = _target(prob, sigma)
        self.alpha = jnp.asarray(float(self.packings[0].alpha))
        self.n_facets = int(sum(counts))
        self.n_balanced = int(sum(int(np.sum(s.rows)) for s in self.sels))
        self.a_star = self._a_star() if prob.balance else 0.0

    def _a_star(self) -> float:
        from scipy import optimize

        res = optimize.minimize_scalar(
            lambda a: float(_ratio(self.spec, self.batch, self.alpha, jnp.asarray(a))),
            bounds=(0.3, 3.0), method="bounded", options={"xatol": 1e-9})
        return float(res.x)

    def value(self):
        v, (w2, a_sim) = _value(self.spec, self.batch, self.target, self.alpha,
                                jnp.asarray(self.a_star))
        return float(v), float(w2), float(a_sim)

    def value_and_grad(self, tol: float = 1e-10, progress=None, parts: bool = False):
        """(L, dL/dα, dL/d ln Π, W, α'_sim, CG residual) through the minima: one linear
        solve per replica (two with ``parts``: then dL/dα and dL/d ln Π are pairs, per term:
        W/τ and the force balance)."""
        terms, (w2, a_sim), grads = _value_and_grad(self.spec, self.batch, self.target,
                                                    self.alpha, jnp.asarray(self.a_star))
        if not parts:
            grads = [(grads[0][0] + grads[1][0], grads[0][1] + grads[1][1])]
        out_a, out_p, residuals = [], [], []
        bar = _bar(len(self.sts) * len(grads), "gradient solves", progress)
        for g_y, g_a in grads:
            d_alpha, d_lnp = float(g_a), 0.0
            for st, g in zip(self.sts, g_y):
                ta, tp, res = adjoint_terms(st, g, tol=tol)
                d_alpha += float(ta)
                d_lnp += float(tp) * float(st.pressure)
                residuals.append(res)
                bar.update()
            out_a.append(d_alpha)
            out_p.append(d_lnp)
        bar.close()
        v = float(jnp.sum(terms))
        if parts:
            return v, tuple(out_a), tuple(out_p), float(w2), float(a_sim), max(residuals)
        return v, out_a[0], out_p[0], float(w2), float(a_sim), max(residuals)

    def sim_values(self) -> np.ndarray:
        v, *_ = _facet_values(self.spec, self.batch, self.target, self.alpha)
        w = np.asarray(self.batch.weight) > 0
        return np.asarray(v)[w] * self.prob.scale

    def sim_balance(self) -> tuple[_Balance, np.ndarray]:
        """The replicas' force balance as NumPy sees it (pooled, droplet r·N + i) and rows."""
        _, area, rt, nhat = (np.asarray(a) for a in
                             _facet_values(self.spec, self.batch, self.target, self.alpha))
        w = np.asarray(self.batch.weight) > 0
        n = self.spec.n
        pairs = np.asarray(self.batch.pairs)
        off = (np.arange(len(self.sts)) * n)[:, None]
        bal = _Balance.from_branches(nhat[w], rt[w], (pairs[:, 0] + off)[w],
                                     (pairs[:, 1] + off)[w], area[w], n * len(self.sts))
        rows = np.flatnonzero(np.concatenate([s.rows for s in self.sels]))
        return bal, rows


def _stationaries(packings: Sequence[Packing]):
    """Stationary points over the force-bearing contacts of each packing."""
    out = []
    for p in packings:
        st = stationary_point(p)
        keep = obs.force_bearing(p)
        c = p.contacts
        out.append(st.replace(pairs=jax.device_put(np.stack([c.i[keep], c.j[keep]]))))
    return out


class _NoBar:
    def update(self, n=1):
        pass

    def set_postfix_str(self, s, refresh=True):
        pass

    def close(self):
        pass


def _bar(total: int, desc: str, enabled):
    """A progress bar on stderr (tqdm; drawn after 3 s) or nothing."""
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, delay=3.0, file=sys.stderr, leave=False,
                dynamic_ncols=True)


# --------------------------------------------------------------------------- public losses


@x64
def loss_and_grads(packings: Sequence[Packing], prob: _Problem, *, tol: float = 1e-10,
                   selections=None, sigma: float | None = None):
    """The loss, dL/dα and dL/d ln Π through the minima (Π common to the replicas' scene: the
    sum over replicas of p̂_r ∂L/∂p̂_r), one linear solve per replica. ``selections``: per
    replica the facets (2, F) a microscope sees, or a :class:`Selection` (default: what it sees
    now). Returns (loss, dL/dα, dL/d ln Π, CG residual)."""
    state = _State(packings, prob, _sigma(packings, sigma), selections=selections)
    v, da, dp, _, _, res = state.value_and_grad(tol)
    return v, da, dp, res


def loss_and_grad(packings: Sequence[Packing], prob: _Problem, *, tol: float = 1e-10,
                  selections=None):
    """(loss, dL/dα, residual) of :func:`loss_and_grads`."""
    value, d_alpha, _, residual = loss_and_grads(packings, prob, tol=tol, selections=selections)
    return value, d_alpha, residual


@x64
def alpha_loss(packings: Sequence[Packing], prob: _Problem, selections=None) -> float:
    """The loss at these packings (no gradient)."""
    return _State(packings, prob, _sigma(packings), selections=selections).value()[0]


def _sigma(packings, sigma=None) -> float:
    return float(sigma if sigma is not None else packings[0].units.sigma_N_per_m)


# --------------------------------------------------------------------------- fitting


@dataclasses.dataclass(frozen=True)
class FitResult:
    """``alpha`` ± ``alpha_err`` (and with ``fit_pressure`` ``pressure_Pa`` ±
    ``pressure_err_Pa``, their ``correlation``; ``alpha_err_data``, ``pressure_err_data_Pa``:
    the part the data's own sampling gives): the best point found, its loss, how the search
    ended (``status``: converged, stalled or max_iterations; ``converged`` is status ==
    "converged"), every evaluation (``history``) and, for the joint fit, the force balance's
    α' of the data (``alpha_force_balance`` ± ``alpha_force_balance_err``, over
    ``n_droplets_balanced`` droplets wholly inside) and of the simulation at the fit
    (``alpha_force_balance_simulated``), the curvature K of the objective in (ln α, ln Π) with
    and without the force-balance term."""

    alpha: float
    alpha_err: float
    observation: str
    loss: float
    iterations: int
    history: tuple[dict, ...]
    converged: bool
    packings: tuple[Packing, ...]
    wall_s: float
    timing: dict
    microscope: Any = None
    pressure_Pa: float | None = None
    pressure_err_Pa: float | None = None
    correlation: float | None = None
    status: str = "converged"
    alpha_force_balance: float | None = None
    alpha_force_balance_err: float | None = None
    n_droplets_balanced: int | None = None
    alpha_force_balance_simulated: float | None = None
    curvature: np.ndarray | None = None
    curvature_distribution: np.ndarray | None = None
    covariance: np.ndarray | None = None
    terms: dict | None = None           # the joint objective's terms and weights
    alpha_err_data: float | None = None  # the errors from the data's sampling alone (the
    pressure_err_data_Pa: float | None = None  # limit of many replicas)

    def to_json(self) -> dict:
        out = {"alpha": self.alpha, "alpha_err": self.alpha_err, "observation": self.observation,
               "pressure_Pa": self.pressure_Pa, "pressure_err_Pa": self.pressure_err_Pa,
               "alpha_pressure_correlation": self.correlation,
               "alpha_err_data": self.alpha_err_data,
               "pressure_err_data_Pa": self.pressure_err_data_Pa,
               "alpha_force_balance": self.alpha_force_balance,
               "alpha_force_balance_err": self.alpha_force_balance_err,
               "n_droplets_balanced": self.n_droplets_balanced,
               "alpha_force_balance_simulated": self.alpha_force_balance_simulated,
               "microscope": None if self.microscope is None else self.microscope.to_dict(),
               "loss": self.loss, "loss_terms": self.terms, "status": self.status,
               "iterations": self.iterations, "converged": self.converged,
               "wall_s": self.wall_s, "timing": self.timing, "history": list(self.history)}
        for key, mat in (("curvature_ln_alpha_ln_pressure", self.curvature),
                         ("curvature_without_force_balance", self.curvature_distribution),
                         ("covariance_ln_alpha_ln_pressure", self.covariance)):
            if mat is not None:
                out[key] = np.asarray(mat).tolist()
        if self.curvature is not None and self.curvature_distribution is not None:
            out["identifiability"] = {"with_force_balance": _conditioning(self.curvature),
                                      "without_force_balance":
                                          _conditioning(self.curvature_distribution)}
        return out


def _conditioning(K) -> dict:
    """Condition number of a curvature matrix and the correlation of the parameters it
    implies (−K01/√(K00 K11), that of K⁻¹)."""
    K = np.asarray(K, float)
    lam = np.linalg.eigvalsh(0.5 * (K + K.T))
    cond = float(abs(lam[-1]) / abs(lam[0])) if lam[0] != 0 else float("inf")
    corr = float(-K[0, 1] / math.sqrt(K[0, 0] * K[1, 1])) if K[0, 0] > 0 and K[1, 1] > 0 \
        else float("nan")
    return {"condition_number": cond, "correlation": corr,
            "eigenvalues": [float(x) for x in lam]}


class _Fitter:
    """One fit's evaluations: relax the replicas to θ from the best point's packings, select
    what is seen, compile once per facet capacity, value and gradient in θ."""

    def __init__(self, scene, prob, sigma, free_pressure, log, progress, timing):
        self.scene = scene
        self.prob = prob
        self.sigma = sigma
        self.free_pressure = free_pressure
        self.log = log or (lambda m: None)
        self.progress = progress
        self.timing = timing
        self.cap = None
        self.history = []

    def params(self, theta):
        alpha = float(np.exp(theta[0]))
        P = float(np.exp(theta[1])) if self.free_pressure else self.scene.state.pressure_Pa
        return alpha, P

    def relax(self, theta, packings):
        alpha, P = self.params(theta)
        sc = self.scene.updated({"material.alpha": alpha, "state.pressure_Pa": P})
        t = time.perf_counter()
        ens = relax_ensemble(sc, packings, progress=self.progress)
        self.timing["relax_s"] += time.perf_counter() - t
        if not all(p.converged for p in ens):
            bad = next(p for p in ens if not p.converged)
            raise _NotRelaxed(f"a replica did not converge at alpha = {alpha:.4f}, pressure = "
                              f"{P:.4g} Pa ({bad.status})")
        return ens.packings

    def state(self, packings, selections=None) -> _State:
        t = time.perf_counter()
        st = _State(packings, self.prob, self.sigma, self.cap, selections)
        self.cap = st.cap
        self.timing["select_s"] += time.perf_counter() - t
        return st

    def evaluate(self, theta, packings, *, parts: bool = False):
        """(value, gradient in θ, info) at θ from ``packings`` (relaxed there first); with
        ``parts`` the gradient of each term (rows: W/τ, force balance)."""
        packings = self.relax(theta, packings)
        state = self.state(packings)
        t = time.perf_counter()
        v, da, dp, w2, a_sim, res = state.value_and_grad(progress=self.progress, parts=parts)
        self.timing["gradient_s"] += time.perf_counter() - t
        alpha, P = self.params(theta)
        if parts:
            grad = np.array([[a * alpha, p] if self.free_pressure else [a * alpha]
                             for a, p in zip(da, dp)])
            da, dp = sum(da), sum(dp)
        else:
            grad = np.array([da * alpha, dp] if self.free_pressure else [da * alpha])
        row = {"alpha": alpha, "loss": v, "dloss_dalpha": da, "cg_residual": res,
               "n_facets_simulated": state.n_facets}
        if self.free_pressure:
            row.update(pressure_Pa=P, dloss_dlnP=dp, distance=w2,
                       distance_term=w2 / self.prob.tau, alpha_force_balance_simulated=a_sim,
                       force_balance_term=(a_sim - self.prob.alpha_obs) ** 2 / self.prob.fb_var
                       if self.prob.balance else None,
                       n_droplets_balanced_simulated=state.n_balanced)
        return v, grad, {"packings": packings, "state": state, "row": row}

    def hessian(self, theta, packings, bar_label="curvature"):
        """K = ∂²L/∂θ² by central differences of the gradient (2 evaluations per parameter),
        relaxed from ``packings``; and the same for W/τ alone."""
        n = len(theta)
        K = np.zeros((n, n))
        Kw = np.zeros((n, n))
        bar = _bar(2 * n, bar_label, self.progress)
        for k in range(n):
            g = []
            for sign in (1.0, -1.0):
                th = np.array(theta, float)
                th[k] += sign * H_FD
                g.append(self.evaluate(th, packings, parts=True)[1])
                bar.update()
            K[:, k] = (g[0].sum(axis=0) - g[1].sum(axis=0)) / (2 * H_FD)
            Kw[:, k] = (g[0][0] - g[1][0]) / (2 * H_FD)
        bar.close()
        return 0.5 * (K + K.T), 0.5 * (Kw + Kw.T)


class _NotRelaxed(RuntimeError):
    pass


@x64
def fit_alpha(observed: Observed, scene: Scene | str, *, observation: str = "areas",
              replicas: int = 4, seed: int | None = None, learning_rate: float = 0.1,
              max_iterations: int = 40, alpha_tol: float = 2e-3, tolerance: float = 1e-10,
              microscope=None, fit_pressure: bool = False, progress: bool = False,
              log=None, pressure_tol: float = 2e-3, error_replicas: int = 12) -> FitResult:
    """Fit α (and with ``fit_pressure`` Π) to the observations (module docstring).

    The scene gives Π, the size distribution and σ; its ``material.alpha`` (and
    ``state.pressure_Pa``) is the start. ``replicas`` packings (seeds ``seed`` …, default the
    scene's run.seed) are jammed once and then relaxed to each new point from the best point
    so far. The search (``jamjax.optimizers.minimise_few``) starts from the curvature by finite
    differences, keeps α inside :data:`ALPHA_RANGE` and Π within a factor
    :data:`PRESSURE_SPAN` of the start (a one-line message when a step is held there), and
    stops when its Newton step is below ``alpha_tol`` (absolute, in α) and ``pressure_tol``
    (relative, in Π), or when it stalls; it returns the best point. ``microscope`` (a preset
    name, file, mapping or Microscope): the simulated packings are observed through it first,
    and it sets the observation model. ``fit_pressure`` needs the droplets seen (positions,
    radii, facets' i, j: ``observed.npz`` of ``jamjax observe`` or a dataset directory): the
    force balance pins α. The gradient allows isotropic box changes only. ``learning_rate``
    is the first trust radius in ln α and ln Π (0.1 to 0.5). ``error_replicas``: packings
    jammed at the fit (other seeds) for the error bars' sampling noise (``_sandwich``)."""
    scene = load_scene(scene)
    if not scene.fixed_pressure:
        raise SceneError("state: fit-alpha needs a fixed-pressure scene (state.pressure_Pa)")
    if scene.material.law != "princen":
        raise SceneError(f"material.law = {scene.material.law!r}: fit-alpha fits Princen's "
                         "exponent from facet areas; set material.law = \"princen\"")
    if scene.state.box != "isotropic":
        raise SceneError(f"state.box = {scene.state.box!r}: fit-alpha's implicit gradient "
                         "allows only isotropic box changes; use state.box = \"isotropic\"")
    lo, hi = ALPHA_RANGE
    if not lo <= scene.material.alpha <= hi:
        raise SceneError(f"material.alpha = {scene.material.alpha:g}: fit-alpha starts and stays "
                         f"within [{lo:g}, {hi:g}] (relaxations below {lo:g} and above {hi:g} "
                         "take 10–100x the steps)")
    if microscope is not None:
        from .microscope import load_microscope

        microscope = load_microscope(microscope)
    if fit_pressure and not observed.has_droplets:
        raise SceneError("--fit-pressure needs the droplets seen (positions, radii and the "
                         "facets' i, j: observed.npz from 'jamjax observe', or a directory with "
                         "droplets.csv, facets.csv, volume.toml): areas alone fix only one "
                         "combination of alpha and the pressure")
    say = log or (lambda m: None)
    t0 = time.perf_counter()
    timing = {"first_ensemble_s": 0.0, "relax_s": 0.0, "select_s": 0.0, "gradient_s": 0.0,
              "curvature_s": 0.0, "errors_s": 0.0}
    scene = scene.updated({"run.tolerance": min(scene.run.tolerance, tolerance)})
    base = seed if seed is not None else scene.run.seed
    t = time.perf_counter()
    scene = scene.updated({"run.seed": base})
    ens = ensemble(scene, list(range(base, base + replicas)), progress=progress)
    timing["first_ensemble_s"] = time.perf_counter() - t
    if not all(p.converged for p in ens):
        raise RuntimeError(f"fit-alpha: a replica did not jam at the start ({ens[0].status})")
    fitter, first = _prepare(observed, scene, observation, microscope, fit_pressure,
                             ens.packings, say, progress, timing)
    prob = fitter.prob
    theta0 = np.log([scene.material.alpha, scene.state.pressure_Pa] if fit_pressure
                    else [scene.material.alpha])
    P0 = scene.state.pressure_Pa
    lower = np.log([lo, P0 / PRESSURE_SPAN] if fit_pressure else [lo])
    upper = np.log([hi, P0 * PRESSURE_SPAN] if fit_pressure else [hi])
    tol = np.array([alpha_tol / scene.material.alpha] + ([pressure_tol] if fit_pressure else []))
    t = time.perf_counter()
    K0, _ = fitter.hessian(theta0, ens.packings, "curvature at the start")
    timing["curvature_s"] += time.perf_counter() - t
    bar = _bar(max_iterations + 1, "fit", progress)

    def evaluate(theta, best):
        try:
            return fitter.evaluate(theta, ens.packings if best is None else best["packings"])
        except _NotRelaxed as err:
            if best is None:
                raise RuntimeError(f"fit-alpha: {err}") from None
            say(f"fit-alpha: {err}; the step is rejected")
            alpha, P = fitter.params(theta)
            row = {"alpha": alpha, "loss": float("inf"), "failed": str(err)}
            if fit_pressure:
                row["pressure_Pa"] = P
            return float("inf"), np.zeros(len(theta)), dict(best, row=row)

    def on_trial(trial, n):
        r = dict(trial.info["row"], iteration=n - 1, accepted=trial.accepted)
        fitter.history.append(r)
        text = (f"alpha = {r['alpha']:.4f}" +
                (f", Pi = {r['pressure_Pa']:.4g} Pa" if fit_pressure else "") +
                f", loss = {trial.value:.4e}" + ("" if trial.accepted else " (not better)"))
        say(f"iteration {n - 1}: {text}")
        bar.update()
        bar.set_postfix_str(text)

    def on_bound(k, value):
        name = "alpha" if k == 0 else "pressure"
        x = math.exp(value)
        say(f"fit-alpha: the step holds {name} at {x:.4g}{' Pa' if k else ''}, the edge of the "
            f"range it keeps to ({'ALPHA_RANGE' if k == 0 else 'PRESSURE_SPAN'})")

    result = minimise_few(evaluate, theta0, K0, tol=tol, lower=lower, upper=upper,
                          radius=min(max(learning_rate, 0.05), 0.5),
                          max_iterations=max_iterations, noise=fitter.noise,
                          on_trial=on_trial, on_bound=on_bound)
    bar.close()
    best = result.info
    state = best["state"]
    packings = best["packings"]
    alpha, P = fitter.params(result.theta)
    if result.status != "converged":
        say(f"fit-alpha: {result.status} after {len(result.trials)} evaluations; the best point "
            f"is returned (alpha = {alpha:.4f}{f', Pi = {P:.4g} Pa' if fit_pressure else ''})")
    t = time.perf_counter()
    K, Kw = fitter.hessian(result.theta, packings, "curvature at the fit")
    timing["curvature_s"] += time.perf_counter() - t
    t = time.perf_counter()
    cov, cov_data, fb_sim_err = _sandwich(state, fitter, K, result.theta, error_replicas)
    timing["errors_s"] += time.perf_counter() - t
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    sd = np.where(np.diag(cov) > 0, sd, np.nan)
    sd_data = np.sqrt(np.abs(np.diag(cov_data)))
    extra = {"alpha_err_data": float(alpha * sd_data[0])}
    if fit_pressure:
        corr = float(cov[0, 1] / (sd[0] * sd[1])) if np.all(sd > 0) else float("nan")
        row = best["row"]
        extra.update(pressure_Pa=P, pressure_err_Pa=float(P * sd[1]), correlation=corr,
                     pressure_err_data_Pa=float(P * sd_data[1]),
                     alpha_force_balance=prob.alpha_obs,
                     alpha_force_balance_err=prob.alpha_obs_err,
                     n_droplets_balanced=prob.n_balanced,
                     alpha_force_balance_simulated=row["alpha_force_balance_simulated"],
                     curvature=K, curvature_distribution=Kw, covariance=cov,
                     terms={"distance": row["distance_term"],
                            "force_balance": row["force_balance_term"],
                            "tau": prob.tau, "force_balance_variance": prob.fb_var,
                            "force_balance_simulated_err": fb_sim_err,
                            "n_droplets_balanced_simulated": state.n_balanced,
                            "n_facets_observed": int(prob.values.size),
                            "n_facets_simulated": state.n_facets})
    return FitResult(alpha, float(alpha * sd[0]), prob.observation, result.value,
                     len(result.trials), tuple(fitter.history), result.status == "converged",
                     tuple(packings), time.perf_counter() - t0, timing, microscope,
                     status=result.status, **extra)


def _prepare(observed, scene, observation, microscope, fit_pressure, packings, say, progress,
             timing):
    """The problem and its evaluator at the replicas' start; for the joint objective the data's
    α', the W noise τ and the α' variance s² (module docstring), fixed for the whole fit."""
    say = say or (lambda m: None)
    sigma = scene.material.interfacial_tension_N_per_m
    prob = _make_problem(observed, observation, sigma, microscope, balance=fit_pressure)
    fitter = _Fitter(scene, prob, sigma, fit_pressure, say, progress, timing)
    fitter.seed = scene.run.seed
    first = fitter.state(packings)
    tau = _w2_noise(prob, first.n_facets)
    if fit_pressure:
        bal, rows = first.sim_balance()
        prob = prob.with_weights(tau, prob.alpha_obs_err**2 + _balance_bootstrap_var(bal, rows))
        fitter.prob = first.prob = prob
        first.target = _target(prob, sigma)
        say(f"force balance of the data: alpha' = {prob.alpha_obs:.4f} ± "
            f"{prob.alpha_obs_err:.4f} over {prob.n_balanced} droplets wholly inside; "
            f"simulated at the start: {first.a_star:.4f} over {first.n_balanced}")
    # a predicted decrease below this is within the loss's jitter (facets that cross the
    # detection limit, contacts that open and close): 2 % of the noise of one term
    fitter.noise = 0.02 * (1.0 if fit_pressure else tau)
    return fitter, first


def _balance_bootstrap_var(bal: _Balance, rows: np.ndarray, n_boot: int = N_BOOT // 2) -> float:
    """Variance of α' over bootstrap resamples of the droplets ``rows``."""
    rng = np.random.default_rng(2)
    boots = [bal.minimiser(rng.choice(rows, rows.size)) for _ in range(n_boot)]
    return float(np.var(boots, ddof=1))


def _sandwich(state: _State, fitter: _Fitter, K: np.ndarray, theta, error_replicas: int):
    """Cov(θ) = K⁻¹ C K⁻¹ (module docstring) and the bootstrap error of α'_sim (joint fit).

    C, the covariance of ∇θ L under the sampling of the data and of the replicas:

    * the distribution term, to first order δ∇θ W = (2/K) Σ_k ∂Q_k/∂θ (δQ_sim,k − δQ_obs,k),
      with ∂Q/∂θ the pooled quantiles' total derivatives (one linear solve per replica and
      parameter). A packing's quantiles δQ vary from packing to packing by more than a
      resample of its facets says (at N = 1000 the mean seen area's spread over seeds is 1.45x
      its facet bootstrap error: the packing as a whole fluctuates too), so their covariance
      comes from ``error_replicas`` more packings jammed at the fit (other seeds), as many
      independent packings as the data: Cov(δQ_sim − δQ_obs) = (1/R + 1/D) Cov₁, D the data's
      facets over a packing's;
    * the force-balance term, 4 v/s⁴ J Jᵀ with J = dα'_sim/dθ and v the variance of
      α'_sim − α'_obs, each from a bootstrap over droplets (over seeds α' scatters by 0.86x its
      droplet bootstrap error: droplets are nearly independent there);

    the two taken as independent. Also the covariance from the data's sampling alone (the
    limit of many replicas: what the data can say)."""
    prob = fitter.prob
    alpha, P = fitter.params(theta)
    a = jnp.asarray(alpha)
    a_star = jnp.asarray(state.a_star)
    dirs = [(jnp.stack([dy_dalpha(st) for st in state.sts]) * alpha, a)]
    if fitter.free_pressure:
        dirs.append((jnp.stack([dy_dpressure(st) * st.pressure for st in state.sts]),
                     jnp.zeros_like(a)))
    values, *_ = _facet_values(state.spec, state.batch, state.target, a)
    v = values.reshape(-1)
    w = state.batch.weight.reshape(-1)
    levels = jnp.asarray(prob.levels)
    dq, da = [], []
    for dy, dalpha in dirs:
        (_, _), (dv_k, da_k) = _tangents(state.spec, state.batch, state.target, a, a_star, dy,
                                         dalpha)
        dq.append(np.asarray(_quantile_tangent(v, w, levels, dv_k.reshape(-1))))
        da.append(float(da_k))
    dq = np.stack(dq, axis=1)                                   # (K, parameters)
    # per-packing quantiles of packings jammed afresh at the fit
    sc = fitter.scene.updated({"material.alpha": alpha, "state.pressure_Pa": P})
    seeds = [fitter.seed + 10_000 + k for k in range(error_replicas)]
    extra = ensemble(sc, seeds, progress=fitter.progress).packings
    ok = [p for p in extra if p.converged]
    xs = _State(ok, dataclasses.replace(prob, alpha_obs=None), fitter.sigma)
    xv = np.asarray(_facet_values(xs.spec, xs.batch, xs.target, jnp.asarray(alpha))[0])
    xw = np.asarray(xs.batch.weight) > 0
    Q = np.stack([np.quantile(xv[r][xw[r]], prob.levels) for r in range(len(ok))])
    dg = 2.0 / prob.levels.size * (Q - Q.mean(axis=0)) @ dq       # (packings, parameters)
    per_packing = float(np.mean(xw.sum(axis=1)))
    D = prob.values.size / per_packing
    C1 = np.atleast_2d(np.cov(dg.T)) / prob.tau**2
    C, C_data = C1 * (1.0 / len(state.sts) + 1.0 / D), C1 / D
    sim_err = None
    if prob.balance:
        bal, rows = state.sim_balance()
        sim_var = _balance_bootstrap_var(bal, rows)
        sim_err = math.sqrt(sim_var)
        JJ = 4.0 * np.outer(da, da) / prob.fb_var**2
        C, C_data = C + JJ * (prob.alpha_obs_err**2 + sim_var), C_data + JJ * prob.alpha_obs_err**2
    try:
        if np.any(np.linalg.eigvalsh(K) <= 0):
            raise np.linalg.LinAlgError
        Kinv = np.linalg.inv(K)
    except np.linalg.LinAlgError:
        return np.full_like(K, np.nan), np.full_like(K, np.nan), sim_err
    return Kinv @ C @ Kinv, Kinv @ C_data @ Kinv, sim_err


@jax.jit
def _quantile_tangent(v, w, levels, dv):
    """d Q(u_k) along the values' tangent dv (the quantiles of the values with weight 1)."""
    return jax.jvp(lambda x: _quantiles(x, w, levels), (v,), (dv,))[1]


@x64
def joint_curvature(packings: Sequence[Packing], observed: Observed, scene: Scene | str,
                    microscope="paper") -> dict:
    """The curvature of the joint objective in (ln α, ln Π) at these packings' α and the
    scene's Π — the fit's Fisher matrix — with and without the force-balance term, and their
    conditioning (``condition_number``, the parameters' ``correlation``)."""
    scene = load_scene(scene).updated({"material.alpha": float(packings[0].alpha)})
    from .microscope import load_microscope

    m = None if microscope is None else load_microscope(microscope)
    timing = dict.fromkeys(("relax_s", "select_s", "gradient_s"), 0.0)
    fitter, _ = _prepare(observed, scene, "areas", m, True, packings, None, False, timing)
    theta = np.log([scene.material.alpha, scene.state.pressure_Pa])
    K, Kw = fitter.hessian(theta, list(packings))
    return {"with_force_balance": K, "without_force_balance": Kw,
            "conditioning": {"with_force_balance": _conditioning(K),
                             "without_force_balance": _conditioning(Kw)},
            "tau": fitter.prob.tau, "force_balance_variance": fitter.prob.fb_var}


@x64
def loss_scan(packings: Sequence[Packing], observed: Observed, scene: Scene,
              alphas: Sequence[float], microscope=None, *, pressures: Sequence[float] = (),
              fit_pressure: bool = False, weights: tuple[float, float] | None = None,
              progress: bool = False) -> dict[str, list[float]]:
    """The loss at each α of ``alphas`` at the scene's Π (identifiability): of both observation
    models, or of the one a ``microscope`` sets (key ``"<model> through <name>"``). With
    ``fit_pressure``, the joint objective's terms (``"total"``, ``"distance"`` (W/τ),
    ``"force_balance"``, and ``"alpha_force_balance_simulated"``) along α and, for
    ``pressures``, along Π at the scene's α (keys suffixed ``" (pressure)"``). The packings
    are relaxed from one point to the next, in the order given. α must lie inside
    :data:`ALPHA_RANGE`. ``weights``: the joint objective's (τ, s²), e.g. a fit's
    (``FitResult.terms``); by default they are estimated here."""
    scene = load_scene(scene)
    sigma = scene.material.interfacial_tension_N_per_m
    lo, hi = ALPHA_RANGE
    outside = [a for a in alphas if not lo - 1e-12 <= a <= hi + 1e-12]
    if outside:
        raise SceneError(f"loss_scan: alpha = {outside[0]:g} lies outside [{lo:g}, {hi:g}] "
                         "(inference.ALPHA_RANGE: relaxations there take 10-100x the steps)")
    m = None
    if microscope is not None:
        from .microscope import load_microscope

        m = load_microscope(microscope)
    if fit_pressure:
        timing = dict.fromkeys(("relax_s", "select_s", "gradient_s"), 0.0)
        fitter, _ = _prepare(observed, scene, "areas", m, True, packings, None, False, timing)
        probs = {"joint": fitter.prob if weights is None else fitter.prob.with_weights(*weights)}
    else:
        probs = {}
        if m is not None:
            prob = _make_problem(observed, "areas", sigma, m)
            probs[f"{prob.observation} through '{m.name}'"] = prob
        for model in OBSERVATIONS if m is None else ():
            try:
                probs[model] = _make_problem(observed, model, sigma)
            except SceneError:
                pass
    points = [("", scene.updated({"material.alpha": float(a)})) for a in alphas]
    points += [(" (pressure)", scene.updated({"state.pressure_Pa": float(P)})) for P in pressures]
    out: dict[str, list] = {}
    bar = _bar(len(points), "loss scan", progress)
    current, last = list(packings), None
    for suffix, sc in points:
        if suffix != last:
            current, last = list(packings), suffix
        current = list(relax_ensemble(sc, current, progress=progress))
        for name, prob in probs.items():
            v, w2, a_sim = _State(current, prob, sigma).value()
            if fit_pressure:
                for key, x in (("total", v), ("distance", w2 / prob.tau),
                               ("force_balance", (a_sim - prob.alpha_obs) ** 2 / prob.fb_var),
                               ("alpha_force_balance_simulated", a_sim)):
                    out.setdefault(key + suffix, []).append(x)
            else:
                out.setdefault(name + suffix, []).append(v)
        bar.update()
    bar.close()
    return out


@x64
def simulated_values(packings: Sequence[Packing], observation: str,
                     microscope=None) -> np.ndarray:
    """The simulated counterpart of the observations (N), pooled: π σ δ or f of every
    force-bearing contact, or the values a ``microscope`` measures of the facets it sees."""
    m = None
    if microscope is not None:
        from .microscope import load_microscope

        m = load_microscope(microscope)
        observation = "areas" if m.forces == "princen" else "forces"
    levels = (np.arange(N_QUANTILES) + 0.5) / N_QUANTILES
    prob = _Problem(observation, levels, levels, 1.0, m)
    return _State(packings, prob, _sigma(packings)).sim_values()


def summary_line(fit: FitResult) -> str:
    through = "" if fit.microscope is None else f" through microscope '{fit.microscope.name}'"
    pressure = ("" if fit.pressure_Pa is None else
                f", Pi = {fit.pressure_Pa:.4g} ± {fit.pressure_err_Pa:.2g} Pa (correlation "
                f"{fit.correlation:.2f})")
    balance = ("" if fit.alpha_force_balance is None else
               f"; force balance alpha' = {fit.alpha_force_balance:.3f} ± "
               f"{fit.alpha_force_balance_err:.3f} over {fit.n_droplets_balanced} droplets")
    return (f"alpha = {fit.alpha:.4f} ± {fit.alpha_err:.4f}{pressure} ({fit.observation}{through}, "
            f"{fit.iterations} evaluations, {fit.status}, loss {fit.loss:.3e}){balance}")
