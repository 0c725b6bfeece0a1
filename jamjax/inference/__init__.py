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

from ..force_balance import ForceBalanceFit, fit_force_balance
from ..observations import Observed, load_observed
from ..optimizers import scale_by_bfgs, scale_by_secant
from .fit import FitResult, fit_alpha, joint_curvature, loss_scan, simulated_values, summary_line
from .objective import (ALPHA_RANGE, OBSERVATIONS, Selection, alpha_loss, loss_and_grad,
                        loss_and_grads)
from .objective import _make_problem, _select, _State  # noqa: F401  (the tests' handles)

__all__ = ["Observed", "load_observed", "FitResult", "fit_alpha", "alpha_loss", "loss_scan",
           "loss_and_grads", "loss_and_grad", "simulated_values", "joint_curvature", "Selection",
           "scale_by_secant", "scale_by_bfgs", "ForceBalanceFit", "fit_force_balance",
           "OBSERVATIONS", "ALPHA_RANGE"]
