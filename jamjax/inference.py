"""Fit the force-law exponent α back from observed contact data.

Two routes:

* :func:`fit_alpha` — by gradient descent (optax) on a distance between the observed and the
  simulated P(f), the simulation being a vmapped ensemble of fixed-pressure jammed states at
  the scene's pressure, size distribution and σ; gradients come from implicit differentiation at
  the enthalpy minimum (``_implicit``).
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
before the distance is taken. The facets seen are chosen at each α (a stop-gradient selection,
like the contact list); their measured values are differentiable functions of the packing's
coordinates and α, so the gradient runs simulation → microscope → distance. The quantity
compared is the microscope's force (Princen's σ A/R̃ on measured values for ``forces =
"princen"``, the ``areas`` model; the true law for ``"true"``, the ``forces`` model).

The distance is the squared 2-Wasserstein distance between the two distributions, computed from
K matched quantiles of the values divided by the observed mean (so both scale and shape count):
L = (1/K) Σ_k (Q_sim(u_k) − Q_obs(u_k))². It needs no bandwidth or binning, is differentiable
in every simulated value (through the sort), and is pooled over all replicas.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import observables as obs
from ._x64 import x64
from .grad.implicit import adjoint_terms, dy_dalpha, dy_dpressure, stationary_point
from .scene import Scene, SceneError, load_scene
from .physics.pairs import pair_area, pair_force, pair_geometry
from .protocols.ensemble import ensemble, relax_ensemble
from .force_balance import ForceBalanceFit, fit_force_balance
from .optimizers import scale_by_bfgs, scale_by_secant
from .results import Packing

__all__ = ["Observed", "load_observed", "FitResult", "fit_alpha", "alpha_loss", "loss_scan",
           "loss_and_grads", "simulated_values", "scale_by_secant", "scale_by_bfgs", "ForceBalanceFit", "fit_force_balance",
           "OBSERVATIONS"]

OBSERVATIONS = ("areas", "forces")
N_QUANTILES = 200


@dataclasses.dataclass(frozen=True)
class Observed:
    """Observed contacts, pooled over packings (SI units: N, µm², µm)."""

    force_N: np.ndarray | None
    area_um2: np.ndarray | None
    reduced_radius_um: np.ndarray | None
    n_packings: int
    sigma: float | None = None

    def values(self, observation: str, sigma: float) -> np.ndarray:
        """The observed quantity in newtons: σ A/R̃ (areas) or the force (forces)."""
        if observation == "areas":
            if self.area_um2 is None or self.reduced_radius_um is None:
                raise SceneError("observed: the 'areas' model needs fields area and "
                                 "reduced_radius (or radii, i, j) in the contacts file")
            return sigma * (self.area_um2 * 1e-12) / (self.reduced_radius_um * 1e-6)
        if self.force_N is None:
            raise SceneError("observed: the 'forces' model needs a field force (N)")
        return self.force_N


def load_observed(paths: str | Path | Sequence[str | Path]) -> Observed:
    """Read one or more contacts.npz files (from ``jamjax jam`` or an experiment's table with the
    same fields: force [N], area [µm²], reduced_radius [µm] — or radii, i, j to derive it).
    Contacts of several files are pooled; a ``force_bearing`` field, if present, selects
    contacts between non-rattlers."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    forces, areas, radii, sigmas = [], [], [], []
    for path in paths:
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise SceneError(f"{path}: not a contacts .npz file ({err})") from None
        keep = np.asarray(data["force_bearing"], bool) if "force_bearing" in data else None
        pick = (lambda a: a[keep]) if keep is not None else (lambda a: a)  # noqa: E731
        if "reduced_radius" in data:
            rt = np.asarray(data["reduced_radius"], float)
        elif {"radii", "i", "j"} <= set(data.files):
            r = np.asarray(data["radii"], float)
            ri, rj = r[data["i"]], r[data["j"]]
            rt = 2 * ri * rj / (ri + rj)
        else:
            rt = None
        forces.append(pick(np.asarray(data["force"], float)) if "force" in data else None)
        areas.append(pick(np.asarray(data["area"], float)) if "area" in data else None)
        radii.append(pick(rt) if rt is not None else None)
        sigmas.append(float(data["sigma"]) if "sigma" in data else None)
    cat = lambda parts: None if any(p is None for p in parts) else np.concatenate(parts)  # noqa: E731
    obsd = Observed(cat(forces), cat(areas), cat(radii), len(paths),
                    sigmas[0] if sigmas[0] is not None and len(set(sigmas)) == 1 else None)
    for name, arr in (("force", obsd.force_N), ("area", obsd.area_um2)):
        if arr is not None and (arr.size < 10 or not np.all(np.isfinite(arr)) or np.any(arr < 0)):
            raise SceneError(f"observed {name}: needs at least 10 finite, non-negative values")
    return obsd


# --------------------------------------------------------------------------- the loss


def _simulated_values(st, y, alpha, observation: str, force_unit_N: float):
    """A replica's force-bearing contact values in newtons, as a function of (y, α)."""
    s, box = st.unpack(y)
    g = pair_geometry(s, box, st.radii, st.pairs)
    if observation == "areas":
        reduced = pair_area(g.delta, g.rt) / g.rt      # σ A / R̃: the Princen-apparent force
    else:
        reduced = pair_force(g.delta, g.rt, alpha)
    return reduced * force_unit_N


def _w2(sim, q_obs, levels):
    return jnp.mean((jnp.quantile(sim, levels) - q_obs) ** 2)


@dataclasses.dataclass(frozen=True)
class _Problem:
    observation: str
    levels: np.ndarray
    q_obs: np.ndarray        # observed quantiles / observed mean
    scale: float             # observed mean (N)
    microscope: Any = None   # a jamjax.microscope.Microscope, or None (every contact, exactly)


def _make_problem(observed: Observed, observation: str, sigma: float,
                  microscope=None) -> _Problem:
    if microscope is not None:
        observation = "areas" if microscope.forces == "princen" else "forces"
    if observation not in OBSERVATIONS:
        raise SceneError(f"--observe = {observation!r}: must be one of {', '.join(OBSERVATIONS)}")
    vals = observed.values(observation, sigma)
    vals = vals[vals > 0]
    scale = float(np.mean(vals))
    levels = (np.arange(N_QUANTILES) + 0.5) / N_QUANTILES
    return _Problem(observation, levels, np.quantile(vals / scale, levels), scale, microscope)


def _microscope_values(p: Packing, st, m, scale: float, pairs=None):
    """A replica's values as the microscope sees them, in units of the observed mean, as a
    function of (y, α): the facets seen now (or the given ``pairs`` (2, F)) measured through
    ``jamjax.microscope.measure``."""
    from . import microscope as mic

    win = mic.window(p, m)
    if pairs is None:
        c = p.contacts
        sel = mic.seen_contacts(p, m)
        pairs = np.stack([c.i[sel], c.j[sel]])
    pairs = np.asarray(pairs, np.int64).reshape(2, -1)
    z_area, z_radius = mic.draws(m, pairs[0], pairs[1], p.n)
    ell = p.units.length_um
    voxel = np.asarray(m.voxel_um[: p.dim], float)
    origin = jnp.asarray(win.origin)
    periodic = np.asarray(win.periodic)
    width = np.asarray(win.width)
    unit = p.units.sigma_N_per_m * 1e-6 / scale          # σ · µm in units of the observed mean
    jp = jnp.asarray(pairs)
    radii = jnp.broadcast_to(st.radii, (p.n,))
    Ri, Rj = radii[jp[0]], radii[jp[1]]
    za, zi, zj = (jnp.asarray(z) for z in (z_area, z_radius[pairs[0]], z_radius[pairs[1]]))

    def values(y, alpha):
        s, box = st.unpack(y)
        g = pair_geometry(s, box, st.radii, jp)
        normal = -g.dr / g.r[:, None]                     # from i to j
        x_i = (g.r**2 + Ri**2 - Rj**2) / (2.0 * g.r)
        pos_i = s[jp[0]] * box * ell - origin
        u_i = jnp.where(periodic, jnp.mod(pos_i, box * ell), pos_i)
        *_, force = mic.measure(
            jnp, area=pair_area(g.delta, g.rt) * ell**2, normal=normal,
            facet_centre=u_i + (x_i * ell)[:, None] * normal, width=width, cut_axes=win.cut,
            radius_i=Ri * ell, radius_j=Rj * ell, alpha=alpha, z_area=za, z_i=zi, z_j=zj, m=m,
            voxel=voxel)
        return force * unit

    return values


def _replicas(packings: Sequence[Packing], prob: _Problem, selections=None):
    """Per replica: (stationary point, values(y, α) in units of the observed mean)."""
    out = []
    for k, (p, st) in enumerate(zip(packings, _stationaries(packings))):
        if prob.microscope is None:
            u = p.units.force_N / prob.scale
            fn = (lambda y, a, st=st, u=u: _simulated_values(st, y, a, prob.observation, u))
        else:
            fn = _microscope_values(p, st, prob.microscope, prob.scale,
                                    None if selections is None else selections[k])
        out.append((st, fn))
    return out


def _stationaries(packings: Sequence[Packing]):
    """Stationary points over the force-bearing contacts of each packing."""
    out = []
    for p in packings:
        st = stationary_point(p)
        keep = obs.force_bearing(p)
        c = p.contacts
        out.append(st.replace(pairs=jnp.asarray(np.stack([c.i[keep], c.j[keep]]))))
    return out


@x64
def loss_and_grads(packings: Sequence[Packing], prob: _Problem, *, tol: float = 1e-10,
                   selections=None):
    """The loss, dL/dα and dL/dp̂ (the reduced pressure, common to the replicas' scene) through
    the minima, one linear solve per replica. Returns (loss, dL/dα, dL/dp̂ per replica summed
    as d/d ln Π: Σ_r p̂_r ∂L/∂p̂_r, residual)."""
    reps = _replicas(packings, prob, selections)
    sts = [st for st, _ in reps]
    alpha = jnp.asarray(float(packings[0].alpha))

    def loss(ys, a):
        sim = jnp.concatenate([fn(y, a) for (_, fn), y in zip(reps, ys)])
        return _w2(sim, jnp.asarray(prob.q_obs), jnp.asarray(prob.levels))

    value, (g_ys, g_a) = jax.value_and_grad(loss, argnums=(0, 1))([st.y for st in sts], alpha)
    d_alpha, d_lnp, residuals = g_a, 0.0, []
    for st, g in zip(sts, g_ys):
        ta, tp, res = adjoint_terms(st, g, tol=tol)
        d_alpha = d_alpha + ta
        d_lnp = d_lnp + tp * st.pressure
        residuals.append(res)
    return float(value), float(d_alpha), float(d_lnp), max(residuals)


def loss_and_grad(packings: Sequence[Packing], prob: _Problem, *, tol: float = 1e-10,
                  selections=None):
    """The loss at these packings' α, and dL/dα through their minima (implicit adjoint):
    (loss, dL/dα, residual) of :func:`loss_and_grads`. ``selections``: per replica the facets
    (2, F) a microscope sees (default: what it sees now)."""
    value, d_alpha, _, residual = loss_and_grads(packings, prob, tol=tol, selections=selections)
    return value, d_alpha, residual


@x64
def alpha_loss(packings: Sequence[Packing], prob: _Problem, selections=None) -> float:
    sim = jnp.concatenate([fn(st.y, st.alpha) for st, fn in _replicas(packings, prob, selections)])
    return float(_w2(sim, jnp.asarray(prob.q_obs), jnp.asarray(prob.levels)))


# --------------------------------------------------------------------------- fitting


@dataclasses.dataclass(frozen=True)
class FitResult:
    """``alpha`` ± ``alpha_err`` (bootstrap over observed contacts and simulated replicas,
    propagated through the loss curvature), the final loss, the iterations, and the history."""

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
    pressure_Pa: float | None = None        # the fitted Π (``fit_pressure``), else None
    pressure_err_Pa: float | None = None
    correlation: float | None = None        # of the α and ln Π estimates

    def to_json(self) -> dict:
        return {"alpha": self.alpha, "alpha_err": self.alpha_err, "observation": self.observation,
                "pressure_Pa": self.pressure_Pa, "pressure_err_Pa": self.pressure_err_Pa,
                "alpha_pressure_correlation": self.correlation,
                "microscope": None if self.microscope is None else self.microscope.to_dict(),
                "loss": self.loss, "iterations": self.iterations, "converged": self.converged,
                "wall_s": self.wall_s, "timing": self.timing, "history": list(self.history)}


@x64
def fit_alpha(observed: Observed, scene: Scene | str, *, observation: str = "areas",
              replicas: int = 4, seed: int | None = None, learning_rate: float = 0.1,
              max_iterations: int = 40, alpha_tol: float = 2e-3, tolerance: float = 1e-10,
              microscope=None, fit_pressure: bool = False, progress: bool = False,
              log=None) -> FitResult:
    """Fit α by gradient descent on ln α (an optax transformation with secant curvature,
    :func:`scale_by_secant`) on the P(f) distance.

    The scene gives Π, the size distribution and σ; its ``material.alpha`` is the start.
    ``replicas`` packings (seeds ``seed`` …, default the scene's run.seed) are jammed once and
    then relaxed from where they are at each new α. Stops when α moves less than ``alpha_tol``
    for 3 iterations in a row. ``microscope`` (a preset name, file, mapping or Microscope):
    the simulated packings are observed through it first, and it sets the observation model.
    The gradient allows isotropic box changes only: an orthorhombic scene is refused.
    ``fit_pressure``: fit Π together with α (the scene's Π is the start; :func:`scale_by_bfgs`
    on (ln α, ln Π), the gradient in Π from the same implicit solve); the errors then come
    from the bootstrap covariance of both gradient components and the 2 × 2 curvature.
    """
    import optax

    scene = load_scene(scene)
    if not scene.fixed_pressure:
        raise SceneError("state: fit-alpha needs a fixed-pressure scene (state.pressure_Pa)")
    if scene.material.law != "princen":
        raise SceneError(f"material.law = {scene.material.law!r}: fit-alpha fits Princen's "
                         "exponent from facet areas; set material.law = \"princen\"")
    if scene.state.box != "isotropic":
        raise SceneError(f"state.box = {scene.state.box!r}: fit-alpha's implicit gradient "
                         "allows only isotropic box changes; use state.box = \"isotropic\"")
    if microscope is not None:
        from .microscope import load_microscope

        microscope = load_microscope(microscope)
    sigma = scene.material.interfacial_tension_N_per_m
    prob = _make_problem(observed, observation, sigma, microscope)
    observation = prob.observation
    scene = scene.updated({"run.tolerance": min(scene.run.tolerance, tolerance)})
    t0 = time.perf_counter()
    base = seed if seed is not None else scene.run.seed
    t = time.perf_counter()
    ens = ensemble(scene, list(range(base, base + replicas)), progress=progress)
    if fit_pressure:
        return _fit_alpha_pressure(ens, observed, scene, prob, sigma, microscope, learning_rate,
                                   max_iterations, alpha_tol, t0, t, log)
    timing = {"first_ensemble_s": time.perf_counter() - t, "relax_s": 0.0, "gradient_s": 0.0}
    theta = jnp.log(jnp.asarray(scene.material.alpha))
    opt = scale_by_secant(learning_rate)
    state = opt.init(theta)
    history, still = [], 0
    for it in range(max_iterations):
        alpha = float(jnp.exp(theta))
        if it:
            t = time.perf_counter()
            ens = relax_ensemble(scene.updated({"material.alpha": alpha}), ens.packings)
            timing["relax_s"] += time.perf_counter() - t
        if not all(p.converged for p in ens):
            raise RuntimeError(f"fit-alpha: a replica did not converge at alpha = {alpha:.4f}")
        t = time.perf_counter()
        value, grad, residual = loss_and_grad(ens.packings, prob)
        timing["gradient_s"] += time.perf_counter() - t
        history.append({"iteration": it, "alpha": alpha, "loss": value, "dloss_dalpha": grad,
                        "cg_residual": residual})
        if log:
            log(f"iteration {it}: alpha = {alpha:.4f}, loss = {value:.4e}, dL/dalpha = {grad:.3e}")
        update, state = opt.update(jnp.asarray(grad * alpha), state, theta)  # d/d ln α = α d/dα
        new_theta = optax.apply_updates(theta, update)
        still = still + 1 if abs(float(jnp.exp(new_theta)) - alpha) < alpha_tol else 0
        theta = new_theta
        if still >= 3:
            break
    alpha = history[-1]["alpha"]
    err = _bootstrap_error(ens.packings, observed, prob, sigma, alpha, scene)
    return FitResult(alpha, err, observation, history[-1]["loss"], len(history), tuple(history),
                     still >= 3, tuple(ens.packings), time.perf_counter() - t0, timing, microscope)


def _fit_alpha_pressure(ens, observed, scene, prob, sigma, microscope, learning_rate,
                        max_iterations, alpha_tol, t0, t, log) -> FitResult:
    """fit_alpha with Π free too (see there)."""
    import optax

    timing = {"first_ensemble_s": time.perf_counter() - t, "relax_s": 0.0, "gradient_s": 0.0}
    theta = jnp.log(jnp.asarray([scene.material.alpha, scene.state.pressure_Pa]))
    opt = scale_by_bfgs(learning_rate)
    state = opt.init(theta)
    history, still = [], 0
    for it in range(max_iterations):
        alpha, P = (float(x) for x in jnp.exp(theta))
        current = scene.updated({"material.alpha": alpha, "state.pressure_Pa": P})
        if it:
            t = time.perf_counter()
            ens = relax_ensemble(current, ens.packings)
            timing["relax_s"] += time.perf_counter() - t
        if not all(p.converged for p in ens):
            raise RuntimeError(f"fit-alpha: a replica did not converge at alpha = {alpha:.4f}, "
                               f"pressure = {P:.4g} Pa")
        t = time.perf_counter()
        value, g_a, g_lnp, residual = loss_and_grads(ens.packings, prob)
        timing["gradient_s"] += time.perf_counter() - t
        history.append({"iteration": it, "alpha": alpha, "pressure_Pa": P, "loss": value,
                        "dloss_dalpha": g_a, "dloss_dlnP": g_lnp, "cg_residual": residual})
        if log:
            log(f"iteration {it}: alpha = {alpha:.4f}, Pi = {P:.4g} Pa, loss = {value:.4e}")
        update, state = opt.update(jnp.asarray([g_a * alpha, g_lnp]), state, theta)
        new = optax.apply_updates(theta, update)
        moved = np.abs(np.exp(np.asarray(new)) / np.exp(np.asarray(theta)) - 1.0)
        still = still + 1 if moved[0] * alpha < alpha_tol and moved[1] < alpha_tol else 0
        theta = new
        if still >= 3:
            break
    alpha, P = history[-1]["alpha"], history[-1]["pressure_Pa"]
    current = scene.updated({"material.alpha": alpha, "state.pressure_Pa": P})
    cov = _joint_covariance(ens.packings, observed, prob, sigma, current)
    a_err = math.sqrt(cov[0, 0]) if cov[0, 0] > 0 else float("nan")
    lnp_err = math.sqrt(cov[1, 1]) if cov[1, 1] > 0 else float("nan")
    corr = float(cov[0, 1] / (a_err * lnp_err)) if a_err > 0 and lnp_err > 0 else float("nan")
    return FitResult(alpha, a_err, prob.observation, history[-1]["loss"], len(history),
                     tuple(history), still >= 3, tuple(ens.packings), time.perf_counter() - t0,
                     timing, microscope, P, P * lnp_err, corr)


def _joint_covariance(packings, observed: Observed, prob: _Problem, sigma: float, scene: Scene,
                      n_boot: int = 200, h: float = 0.01) -> np.ndarray:
    """Cov(α, ln Π) = K⁻¹ C K⁻¹: C the bootstrap covariance of (∂L/∂α, ∂L/∂ln Π) over resampled
    observed contacts and replicas, K the curvature from gradients at α ± h and Π e^{±h}."""
    reps = _replicas(packings, prob)
    a0 = jnp.asarray(float(packings[0].alpha))
    values = observed.values(prob.observation, sigma)
    values = values[values > 0] / prob.scale
    rng = np.random.default_rng(0)
    levels = jnp.asarray(prob.levels)
    per_replica = [fn(st.y, a0) for st, fn in reps]
    dqa, dqp = [], []
    for st, fn in reps:
        ya, yp = dy_dalpha(st), dy_dpressure(st) * st.pressure
        dqa.append(np.asarray(jax.jvp(fn, (st.y, a0), (ya, jnp.ones_like(a0)))[1]))
        dqp.append(np.asarray(jax.jvp(lambda y, st=st, fn=fn: fn(y, a0), (st.y,), (yp,))[1]))
    grads = []
    for _ in range(n_boot):
        pick = rng.integers(0, len(reps), len(reps))
        sim = jnp.concatenate([per_replica[b] for b in pick])
        q_obs = jnp.quantile(jnp.asarray(rng.choice(values, values.size)), levels)
        g = np.asarray(jax.grad(lambda v: _w2(v, q_obs, levels))(sim))
        grads.append([float(g @ np.concatenate([dqa[b] for b in pick])),
                      float(g @ np.concatenate([dqp[b] for b in pick]))])
    C = np.cov(np.asarray(grads).T)
    alpha, P = float(packings[0].alpha), scene.state.pressure_Pa
    K = np.zeros((2, 2))
    for col, (da, f) in enumerate(((h, 1.0), (0.0, math.exp(h)))):
        g = []
        for sign in (1, -1):
            sc = scene.updated({"material.alpha": alpha + sign * da,
                                "state.pressure_Pa": P * f ** sign})
            ens = relax_ensemble(sc, packings)
            g.append(np.array(loss_and_grads(ens.packings, prob)[1:3]))
        K[:, col] = (g[0] - g[1]) / (2 * h)
    K = 0.5 * (K + K.T)
    try:
        Kinv = np.linalg.inv(K)
    except np.linalg.LinAlgError:
        return np.full((2, 2), np.nan)
    return Kinv @ C @ Kinv


def _bootstrap_error(packings, observed: Observed, prob: _Problem, sigma: float, alpha: float,
                     scene: Scene, n_boot: int = 200, h: float = 0.01) -> float:
    """σ_α = sd(∂L_b/∂α) / (∂²L/∂α²): gradients of the loss with resampled observed contacts and
    resampled replicas, at the fit (one linear solve per replica and resample is avoided: the
    adjoint is linear in ∂L/∂y), over the curvature from gradients at α ± h."""
    reps = _replicas(packings, prob)
    a0 = jnp.asarray(alpha)
    values = observed.values(prob.observation, sigma)
    values = values[values > 0] / prob.scale
    rng = np.random.default_rng(0)
    levels = jnp.asarray(prob.levels)
    per_replica = [fn(st.y, a0) for st, fn in reps]

    # dL/dα = Σ_c ∂L/∂q_c · dq_c/dα, with the total derivative of every contact value
    # dq_c/dα = ∂_α q_c + ∂_y q_c · dy*/dα (one linear solve per replica, one jvp)
    dq = []
    for st, fn in reps:
        dy = dy_dalpha(st)
        dq.append(np.asarray(jax.jvp(fn, (st.y, a0), (dy, jnp.ones_like(a0)))[1]))
    sts = [st for st, _ in reps]
    grads = []
    for _ in range(n_boot):
        pick = rng.integers(0, len(sts), len(sts))
        sim = jnp.concatenate([per_replica[b] for b in pick])
        dsim = np.concatenate([dq[b] for b in pick])
        q_obs = jnp.quantile(jnp.asarray(rng.choice(values, values.size)), levels)
        g = jax.grad(lambda v: _w2(v, q_obs, levels))(sim)
        grads.append(float(np.dot(np.asarray(g), dsim)))
    curv = _curvature(packings, prob, scene, alpha, h)
    return float(np.std(grads, ddof=1) / curv) if curv > 0 else float("nan")


def _curvature(packings, prob, scene, alpha, h) -> float:
    grads = []
    for a in (alpha - h, alpha + h):
        ens = relax_ensemble(scene.updated({"material.alpha": a}), packings)
        grads.append(loss_and_grad(ens.packings, prob)[1])
    return (grads[1] - grads[0]) / (2 * h)


@x64
def loss_scan(packings: Sequence[Packing], observed: Observed, scene: Scene,
              alphas: Sequence[float], microscope=None) -> dict[str, list[float]]:
    """The loss of both observation models at each α (identifiability), or of the one a
    ``microscope`` sets (key ``"<model> through <name>"``): the packings are relaxed from one α
    to the next, in the order given."""
    scene = load_scene(scene)
    sigma = scene.material.interfacial_tension_N_per_m
    probs = {}
    if microscope is not None:
        from .microscope import load_microscope

        m = load_microscope(microscope)
        prob = _make_problem(observed, "areas", sigma, m)
        probs[f"{prob.observation} through '{m.name}'"] = prob
    for model in OBSERVATIONS if microscope is None else ():
        try:
            probs[model] = _make_problem(observed, model, sigma)
        except SceneError:
            pass
    out = {m: [] for m in probs}
    current = list(packings)
    for a in alphas:
        current = list(relax_ensemble(scene.updated({"material.alpha": float(a)}), current))
        for m, prob in probs.items():
            out[m].append(alpha_loss(current, prob))
    return out


def simulated_values(packings: Sequence[Packing], observation: str,
                     microscope=None) -> np.ndarray:
    """The simulated counterpart of the observations (N), pooled: π σ δ or f, or the forces a
    ``microscope`` measures."""
    vals = []
    if microscope is not None:
        from .microscope import observe

        return np.concatenate([observe(p, microscope).force_N for p in packings])
    for p in packings:
        keep = obs.force_bearing(p)
        c = p.contacts
        reduced = (c.area[keep] / c.reduced_radius[keep] if observation == "areas"
                   else c.force[keep])
        vals.append(reduced * p.units.force_N)
    return np.concatenate(vals)


def summary_line(fit: FitResult) -> str:
    through = "" if fit.microscope is None else f" through microscope '{fit.microscope.name}'"
    pressure = ("" if fit.pressure_Pa is None else
                f", Pi = {fit.pressure_Pa:.4g} ± {fit.pressure_err_Pa:.2g} Pa (correlation "
                f"{fit.correlation:.2f})")
    return (f"alpha = {fit.alpha:.4f} ± {fit.alpha_err:.4f}{pressure} ({fit.observation}{through}, "
            f"{fit.iterations} iterations, loss {fit.loss:.3e})")


def _isfinite(x) -> bool:
    return isinstance(x, float) and math.isfinite(x)
