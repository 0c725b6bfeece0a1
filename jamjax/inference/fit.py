"""The fit: :func:`fit_alpha`'s search of the objective (:mod:`jamjax.inference.objective`)
in ln α (and ln Π), its error bars from the curvature and the sampling (``_sandwich``), the
curvature at a point (:func:`joint_curvature`) and the loss scan (:func:`loss_scan`)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._x64 import x64
from ..force_balance import _Balance
from ..grad.implicit import dy_dalpha, dy_dpressure
from ..observations import Observed
from ..optimizers import minimise_few
from ..protocols.ensemble import ensemble, relax_ensemble
from ..results import Packing
from ..scene import Scene, SceneError, load_scene
from .objective import (ALPHA_RANGE, H_FD, N_BOOT, N_QUANTILES, OBSERVATIONS, PRESSURE_SPAN,
                        _bar, _facet_values, _make_problem, _Problem, _quantiles, _sigma,
                        _State, _tangents, _target, _w2_noise)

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
        from ..microscope import load_microscope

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
    from ..microscope import load_microscope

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
        from ..microscope import load_microscope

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
        from ..microscope import load_microscope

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
