"""The fit's objective: the observation problem, the simulated side seen through the
microscope, and the differentiable terms of the loss (the 2-Wasserstein distance of the values,
the force balance) with their gradients through jammed states; the package docstring says what
they are. :mod:`jamjax.inference.fit` searches it."""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import observables as obs
from .._x64 import x64
from ..force_balance import _Balance, balance_forces, balance_sums
from ..grad.implicit import adjoint_terms, stationary_point
from ..observations import Observed
from ..physics.pairs import pair_area, pair_force, pair_geometry
from ..results import Packing
from ..scene import SceneError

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
    from .. import microscope as mic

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
        from .. import microscope as mic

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
            from ..microscope import centre_draws, draws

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
        from ..microscope import measure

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
