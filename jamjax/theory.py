"""Mean-field theory of the force distribution (Brujić et al. 2003, Section 3).

The paper's map.  A droplet carries a force f balanced by the other contacts, each
force f_i transmitted with a random weight; for N = 4 contacts the paper writes

    f = λ1² f1 + λ2² f2 + λ3² f3,      λ_i ~ U[0, 1],  f_i ~ P  independent,      (1)

and finds the fixed point P(f) = (2/√π) f^{1/2} p^{−3/2} e^{−f/p} for every scale p
(Gamma, shape 3/2: n = 1/2).  For N contacts it states P(f) ∝ f^{1/(N−2)} e^{−f/p}.
That law is the exact fixed point of the mean-conserving family

    f = Σ_{i=1}^{N−1} λ_i^{N−2} f_i,    (N − 1) E[λ^{N−2}] = 1,                 (2)

which is Eq. (1) at N = 4 and needs no renormalisation (the mean is kept for every
N).  This module reads the paper's general-N map as Eq. (2), the "paper's family".

Derivation (every N ≥ 3).  With φ(s) = E[e^{−s f}] and a = N − 2, Eq. (2) reads

    φ(s) = [∫_0^1 φ(λ^a s) dλ]^{N−1}.                                            (3)

Try a Gamma law, φ(s) = (1 + θs)^{−k} with k = 1 + 1/a.  Since
d/dλ [λ (1 + bλ^a)^{−1/a}] = (1 + bλ^a)^{−1−1/a},

    ∫_0^1 (1 + bλ^a)^{−(1+1/a)} dλ = (1 + b)^{−1/a},

so the right side of (3) is [(1 + θs)^{−1/a}]^{N−1} = (1 + θs)^{−(N−1)/(N−2)} = φ(s):
a fixed point for every scale θ.  P is Gamma of shape k = (N − 1)/(N − 2), i.e.

    P(f) ∝ f^{1/(N−2)} e^{−f/θ},   n = 1/(N − 2),   Var f / f̄² = (N − 2)/(N − 1),

exactly the paper's claim (N = 4: n = 1/2, θ = p).  N = 3 (weight λ¹, two forces)
gives n = 1, the paper's "2D theoretical model" that its Discussion compares with
the experiment's n = 0.9.  The general results below reduce to this law at
a = N − 2 (variance, small-f exponent 1/(N − 2), exponential tail).

The λ² variant (a different map, kept for comparison: ``weight_exponent=2``).
Keeping the weight λ² of Eq. (1) for every N, with N − 1 parents, is another
reading (jamjax's first one); that map multiplies the mean by (N − 1)/3, so the
mean has to be renormalised each sweep.
For a general weight λ^a with N − 1 parents and the mean renormalised,

    f = c Σ_{i=1}^{N−1} λ_i^a f_i,   c = (a + 1)/(N − 1),                          (4)

the mean-1 fixed point has (a = N − 2 gives c = 1, back to Eq. (2)):
  - second moment m2 = ((N−2)/(N−1)) / (1 − (a+1)²/((N−1)(2a+1))), Var = m2 − 1
    (infinite when (a+1)² ≥ (N−1)(2a+1)); a = 2: 4/(5N − 14);
    a = N − 2: (N − 2)/(N − 1) = 1/k;
  - small-f law P(f) ∝ f^{n0}, n0 = (N − 1)/a − 1 (f is small only if all N − 1
    terms are, P(λ^a f_i < ε) ∝ ε^{1/a}); a = 2: (N − 3)/2;
  - tail ln P ∝ −f^γ, γ = ln(N − 1)/ln(a + 1) for a + 1 ≤ N − 1 (from ln E e^{tf} ∝ t^β
    with (N − 1) c^β = 1, γ = β/(β − 1)); γ = 1 for the paper's family, compressed
    (γ > 1) for a + 1 < N − 1, and a power-law tail when a + 1 > N − 1 (c > 1,
    e.g. N = 3 with λ²).
  No Gamma law solves Eq. (4) unless a = N − 2: ∫_0^1 (1 + bλ^a)^{−k} dλ =
  ₂F₁(k, 1/a; 1 + 1/a; −b) is a power of (1 + b) only for k = 1 + 1/a (match the b
  and b² terms), and then (1 + cθs)^{−(N−1)/a} = (1 + θs)^{−1−1/a} needs c = 1 and
  a = N − 2.  So the λ² variant's fixed point is Gamma only at N = 4; its effective
  n grows with N (between the small-f (N − 3)/2 and the moment-matched (5N − 18)/4)
  instead of falling as 1/(N − 2).  That
  is a property of the variant, not a failure of the paper's law.

Forces are dimensionless here, in units of a free scale p (or of the mean f̄).

Functions: analytic densities (`pf_n4`, `gamma_law`), the paper's exponent
(`paper_claim_n`), exact predictions for either family (`exact_*`, keyword
``weight_exponent``: None = the paper's family, a number a = Eq. (4)), a
population-dynamics solver (`population_dynamics`, same keyword), and estimators to
compare them (`effective_n`, `tail_slope`, `small_f_exponent`).  The analytic forms
are jittable jax.numpy functions; the estimators run on the host with numpy/scipy.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import gammaln
from scipy import optimize, special, stats

from ._x64 import x64

__all__ = [
    "GammaFit",
    "PopulationResult",
    "TailFit",
    "effective_n",
    "exact_moment_n",
    "exact_small_f_exponent",
    "exact_tail_stretch",
    "exact_variance",
    "gamma_law",
    "paper_claim_n",
    "pf_n4",
    "population_dynamics",
    "small_f_exponent",
    "tail_slope",
]


# ----------------------------------------------------------------------------- analytic forms


def gamma_law(f, n, fbar=1.0):
    """The paper's fit family, a normalised Gamma law of shape k = n + 1 and mean f̄.

        P(f) = ((n+1)/f̄)^{n+1} f^n e^{−(n+1) f/f̄} / Γ(n+1),   f ≥ 0,  n > −1.

    Units: f and f̄ in the same force unit; P in 1/(that unit).  P = 0 for f < 0.
    At f = 0: 0 for n > 0, 1/f̄ for n = 0, +inf for −1 < n < 0 (the true value).
    Finite, NaN-free and differentiable in f, n, f̄ at f = 0 (double-where).
    """
    f, n, fbar = jnp.asarray(f), jnp.asarray(n), jnp.asarray(fbar)
    k = n + 1.0
    positive = f > 0
    f_safe = jnp.where(positive, f, 1.0)
    log_p = k * jnp.log(k / fbar) + n * jnp.log(f_safe) - k * f_safe / fbar - gammaln(k)
    at_zero = jnp.where(n > 0, 0.0, jnp.where(n == 0, 1.0 / fbar, jnp.inf))
    return jnp.where(positive, jnp.exp(log_p), jnp.where(f == 0, at_zero, 0.0))


def pf_n4(f, p=1.0):
    """Exact N = 4 fixed point of Eq. (1): P(f) = (2/√π) f^{1/2} p^{−3/2} e^{−f/p}.

    Gamma(shape 3/2, scale p); mean 3p/2, variance 3p²/2.  Units: f, p in the same
    force unit.  The mean-1 solution has p = 2/3.  P(0) = 0, P(f < 0) = 0.
    """
    f, p = jnp.asarray(f), jnp.asarray(p)
    positive = f > 0
    f_safe = jnp.where(positive, f, 1.0)
    value = 2.0 / math.sqrt(math.pi) * jnp.sqrt(f_safe) * p**-1.5 * jnp.exp(-f_safe / p)
    return jnp.where(positive, value, 0.0)


def _check_contacts(N) -> None:
    if np.any(np.asarray(N) < 3):
        raise ValueError(f"N (contacts per droplet) must be >= 3, got {N}")


def _check_weight(weight_exponent) -> None:
    """None, or a finite real number > 0 (scalar or array)."""
    if weight_exponent is None:
        return
    if isinstance(weight_exponent, bool):
        raise ValueError(f"weight_exponent must be None or a finite number > 0, got {weight_exponent!r}")
    try:
        a = np.asarray(weight_exponent, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"weight_exponent must be None or a finite number > 0, got {weight_exponent!r}") from None
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"weight_exponent must be None or a finite number > 0, got {weight_exponent!r}")


def _exponent(N, weight_exponent):
    """(N, a) as float arrays: a = N − 2 (the paper's family) for None."""
    _check_contacts(N)
    _check_weight(weight_exponent)
    n = jnp.asarray(N, dtype=float)
    a = n - 2.0 if weight_exponent is None else jnp.asarray(weight_exponent, dtype=float)
    return n, a


def paper_claim_n(N):
    """The paper's exponent for N contacts, n = 1/(N − 2).

    Exact for the paper's family f = Σ_{i<N} λ_i^{N−2} f_i (Eq. (2); N = 4 is the
    paper's λ² equation): its fixed point is Gamma of shape (N − 1)/(N − 2) for every
    N ≥ 3 (N = 3: n = 1).  Equal to ``exact_moment_n(N)`` and
    ``exact_small_f_exponent(N)``; the λ² variant (``weight_exponent=2``) is a
    different map whose fixed point has another n for N ≠ 4.
    """
    _check_contacts(N)
    return 1.0 / (jnp.asarray(N, dtype=float) - 2.0)


def exact_variance(N, weight_exponent=None):
    """Exact Var f / f̄² of the fixed point (mean 1).

    weight_exponent=None (the paper's family, weight λ^{N−2}): (N − 2)/(N − 1), the
    Gamma law of shape (N − 1)/(N − 2) (N = 4: 2/3).
    weight_exponent=a (Eq. (4), mean renormalised): m2 − 1 with
    m2 = ((N−2)/(N−1)) / (1 − (a+1)²/((N−1)(2a+1))), from
    E f² = c²[(N−1) E λ^{2a} E f² + (N−1)(N−2) (E λ^a)²], c = (a+1)/(N−1),
    E λ^a = 1/(a+1), E λ^{2a} = 1/(2a+1).  a = 2 gives 4/(5N − 14).  +inf where
    (a+1)² ≥ (N−1)(2a+1) (the second moment diverges, e.g. N = 3 with a ≥ 3).
    """
    n, a = _exponent(N, weight_exponent)
    ratio = (a + 1.0) ** 2 / ((n - 1.0) * (2.0 * a + 1.0))
    finite = ratio < 1.0
    m2 = ((n - 2.0) / (n - 1.0)) / jnp.where(finite, 1.0 - ratio, 1.0)
    return jnp.where(finite, m2 - 1.0, jnp.inf)


def exact_moment_n(N, weight_exponent=None):
    """n = k − 1 of the Gamma law with the fixed point's mean and variance: 1/Var − 1.

    The paper's family (None): 1/(N − 2), exact (the fixed point is that Gamma law).
    λ² variant (weight_exponent=2): (5N − 18)/4, only a moment match (the fixed
    point is not Gamma for N ≠ 4).  NaN where the variance is infinite.
    """
    var = exact_variance(N, weight_exponent)
    return jnp.where(jnp.isfinite(var), 1.0 / var - 1.0, jnp.nan)


def exact_small_f_exponent(N, weight_exponent=None):
    """Exact small-force exponent n0, P(f) ∝ f^{n0} as f → 0: n0 = (N − 1)/a − 1.

    a = N − 2 for the paper's family (None): n0 = 1/(N − 2), the Gamma law's n.
    a = 2: (N − 3)/2.  All N − 1 terms λ_i^a f_i must be small, each with
    P(λ^a f_i < ε) ∝ ε^{1/a}; equivalently φ(s) ∝ s^{−(N−1)/a} as s → ∞.
    """
    n, a = _exponent(N, weight_exponent)
    return (n - 1.0) / a - 1.0


def exact_tail_stretch(N, weight_exponent=None):
    """Exponent γ of the large-force tail ln P(f) ∝ −f^γ: γ = ln(N − 1)/ln(a + 1).

    From the moment generating function: ln E e^{tf} ∝ t^β with (N − 1) c^β = 1,
    c = (a + 1)/(N − 1), and γ = β/(β − 1).  The paper's family (None, a = N − 2,
    c = 1) has γ = 1 (exponential tail e^{−f/θ}); a + 1 < N − 1 gives a compressed
    exponential (a = 2: ln(N − 1)/ln 3 for N ≥ 4).  a + 1 > N − 1 (c > 1, e.g. N = 3
    with λ²) has a power-law tail instead: ValueError.
    """
    n, a = _exponent(N, weight_exponent)
    if np.any(np.asarray(a) + 1.0 > np.asarray(n) - 1.0):
        raise ValueError(f"weight_exponent + 1 > N − 1 (N = {N}, weight_exponent = {weight_exponent}): "
                         "the mean-renormalised map has a power-law tail, not ln P ∝ −f^γ")
    return jnp.log(n - 1.0) / jnp.log(a + 1.0)


# ----------------------------------------------------------------------------- population dynamics


class PopulationResult(NamedTuple):
    """Output of `population_dynamics` (a pytree of arrays).

    population:  f64[M]  final population.  With a weight exponent (mean
                         renormalised) its mean is 1; for the paper's family
                         (weight_exponent=None) the mean is left to itself: it
                         starts at 1 and wanders as the product of the mean factors
                         (relative drift ~ √(S (N−2)/((N−1) M)) after S sweeps).
    mean_factor: f64[S]  mean of each sweep's new population over the mean of the
                         old one (before any renormalisation).  Paper's family: 1
                         exactly in expectation, sd √((N−2)/((N−1) M)) per sweep;
                         weight λ^a: (N − 1)/(a + 1), e.g. (N − 1)/3 for λ².
    samples:     f64[(S − burn_in) * record]  the first `record` members of every
                         post-burn-in sweep, each in units of its sweep's mean,
                         pooled (nearly independent: a member's parents are
                         redrawn every sweep).
    """

    population: jax.Array
    mean_factor: jax.Array
    samples: jax.Array


@functools.partial(jax.jit, static_argnames=("n_contacts", "population", "sweeps", "burn_in", "record",
                                             "weight", "renormalise"))
def _population_dynamics(key, n_contacts, population, sweeps, burn_in, record, weight, renormalise):
    n_parents = n_contacts - 1

    def sweep(state, sweep_key):
        f, old_mean = state
        # One bits call for both draws: ~2x faster on CPU than randint + uniform.
        bits = jax.random.bits(sweep_key, (2, n_parents, population), dtype=jnp.uint32)
        # Multiply-shift maps 32 random bits to [0, M) (bias <= M / 2^32 per index).
        parents = ((bits[0].astype(jnp.uint64) * population) >> 32).astype(jnp.int32)
        lam = (bits[1].astype(f.dtype) + 0.5) * 2.0**-32  # U(0, 1), never exactly 0
        new = jnp.sum(lam**weight * f[parents], axis=0)  # int weight: lax.integer_pow
        mean = jnp.mean(new)
        if renormalise:  # the old mean is 1 (to rounding): the factor is the new mean
            return (new / mean, 1.0), (mean, new[:record] / mean)
        return (new, mean), (mean / old_mean, new[:record] / mean)

    f0 = jnp.ones(population, dtype=jnp.float64)
    keys = jax.random.split(key, sweeps)
    (f, _), (mean_factor, recorded) = jax.lax.scan(sweep, (f0, jnp.float64(1.0)), keys)
    return PopulationResult(f, mean_factor, recorded[burn_in:].reshape(-1))


@x64
def population_dynamics(
    key: jax.Array,
    N: int,
    population: int = 200_000,
    sweeps: int = 200,
    burn_in: int = 50,
    *,
    record: int = 1_000,
    weight_exponent: float | None = None,
) -> PopulationResult:
    """Solve the mean-field fixed point for N contacts by population dynamics.

    Each sweep, every one of the M members is replaced by f = Σ_{i<N} w_i f_{j_i}
    with N − 1 parents j_i drawn with replacement from the previous sweep and
    λ_i ~ U(0, 1):
      - weight_exponent=None, the paper's family (module docstring, Eq. (2)):
        w = λ^{N−2}.  The map keeps the mean, so nothing is renormalised; the
        fixed point is exactly Gamma of shape (N − 1)/(N − 2) (n = 1/(N − 2)).
      - weight_exponent=a > 0 (Eq. (4)): w = λ^a, and the new population is divided
        by its mean (the bare map multiplies the mean by (N − 1)/(a + 1)).  a = 2
        is the λ² variant, whose fixed point is Gamma(3/2) only at N = 4.
    Starts from f = 1; the second moment relaxes by (a + 1)²/((N − 1)(2a + 1)) per
    sweep ((N − 1)/(2N − 3) for the paper's family: 2/3 at N = 3; 9/(5(N − 1)) for
    λ²).  Runs in 64-bit mode (its arrays are float64) whatever the caller's
    precision.  Shapes, N and the weight exponent are static (changing them
    recompiles).  Cost ~ (N − 1) M sweeps: about 2.5 s for N = 4, M = 2e5, 200
    sweeps on 2 CPU cores.

    Example:
        >>> res = population_dynamics(jax.random.key(0), 4, 10_000, 40, 20)
        >>> res.population.shape, res.mean_factor.shape, res.samples.shape
        ((10000,), (40,), (20000,))
    """
    if isinstance(N, bool) or not float(N).is_integer():
        raise ValueError(f"N (contacts per droplet) must be an integer >= 3, got {N}")
    _check_contacts(N)
    _check_weight(weight_exponent)
    if np.ndim(weight_exponent) != 0:
        raise ValueError(f"weight_exponent must be None or one number, got {weight_exponent!r}")
    if population < 2:
        raise ValueError(f"population must be >= 2, got {population}")
    if not 0 <= burn_in < sweeps:
        raise ValueError(f"need 0 <= burn_in < sweeps, got burn_in={burn_in}, sweeps={sweeps}")
    if not 0 < record <= population:
        raise ValueError(f"record must be in [1, population={population}], got {record}")
    a = int(N) - 2 if weight_exponent is None else float(weight_exponent)
    weight = int(a) if float(a).is_integer() else float(a)  # integer powers stay exact (x*x for λ²)
    return _population_dynamics(
        key, n_contacts=int(N), population=int(population), sweeps=int(sweeps),
        burn_in=int(burn_in), record=int(record), weight=weight, renormalise=weight_exponent is not None,
    )


# ----------------------------------------------------------------------------- estimators


class GammaFit(NamedTuple):
    """Maximum-likelihood Gamma fit of force samples (see `effective_n`)."""

    n: float  # k − 1, the paper's exponent
    n_err: float  # standard error of n (Fisher information, iid samples)
    shape: float  # k
    scale: float  # θ = f̄ / k, in the samples' unit
    ks_distance: float  # sup |F_emp − F_Gamma(k, θ)|
    ks_pvalue: float  # nominal; optimistic because k, θ are fitted (Lilliefors)
    n_samples: int


class TailFit(NamedTuple):
    """Exponential fit of the tail above the mean (see `tail_slope`)."""

    slope: float  # rate in units of 1/f̄: P(f) ∝ e^{−slope f/f̄} for f > f̄
    slope_err: float
    n_tail: int


def _positive_samples(samples) -> np.ndarray:
    x = np.asarray(samples, dtype=np.float64).reshape(-1)
    if x.size < 2 or not np.all(np.isfinite(x)) or np.any(x <= 0):
        raise ValueError("samples must be at least 2 finite, strictly positive forces")
    return x


def effective_n(samples) -> GammaFit:
    """Fit P(f) ∝ f^n e^{−(n+1) f/f̄} (Gamma, shape k = n + 1) by maximum likelihood.

    k solves ln k − ψ(k) = ln⟨f⟩ − ⟨ln f⟩; θ = ⟨f⟩/k.  The error of k̂ (and n̂) is
    1/√(M (ψ′(k) − 1/k)) for M iid samples (members of one population are weakly
    correlated through shared parents, so treat it as a lower bound).  The KS
    distance to the fitted law tells whether a Gamma law describes the samples at
    all; its noise floor is ≈ 0.87/√M.  Unit-free in n; θ in the samples' unit.
    """
    x = _positive_samples(samples)
    mean = x.mean()
    s = math.log(mean) - np.log(x).mean()
    if not s > 0:
        raise ValueError("samples are all equal: the Gamma shape is undefined")
    k = optimize.brentq(lambda k: math.log(k) - special.digamma(k) - s, 1e-8, 1e10, xtol=1e-14, rtol=1e-13)
    k_err = 1.0 / math.sqrt(x.size * (special.polygamma(1, k) - 1.0 / k))
    ks = stats.kstest(x, "gamma", args=(k, 0.0, mean / k))
    return GammaFit(k - 1.0, k_err, k, mean / k, float(ks.statistic), float(ks.pvalue), x.size)


def tail_slope(samples) -> TailFit:
    """MLE exponential slope of the tail above the mean, in units of 1/f̄.

    slope = f̄ / ⟨f − f̄ | f > f̄⟩ (rate of an exponential fitted to the excess),
    error slope/√M_tail.  For an exact exponential tail e^{−f/p} it tends to f̄/p
    (for the N = 4 law, f̄/p = 3/2, approached from below because of the f^{1/2}).
    """
    x = _positive_samples(samples)
    fbar = x.mean()
    excess = x[x > fbar] - fbar
    if excess.size < 2:
        raise ValueError("fewer than 2 samples above the mean")
    slope = fbar / excess.mean()
    return TailFit(float(slope), float(slope / math.sqrt(excess.size)), int(excess.size))


def small_f_exponent(samples, n_smallest: int = 1_000) -> tuple[float, float]:
    """Hill estimate of n0 in P(f) ∝ f^{n0} as f → 0, from the `n_smallest` forces.

    If F(f) ∝ f^a below f_(m), the log-spacings ln(f_(m)/f_(i)), i < m, are iid
    exponential of rate a, so â = (m − 2)/Σ ln(f_(m)/f_(i)) (unbiased) with error
    â/√(m − 1);
    returns (â − 1, error).  Biased if f_(m) lies outside the power-law regime.
    """
    x = np.sort(_positive_samples(samples))
    m = int(n_smallest)
    if not 2 < m <= x.size:
        raise ValueError(f"n_smallest must be in (2, {x.size}], got {n_smallest}")
    logs = np.log(x[m - 1] / x[: m - 1])
    a = (m - 2) / logs.sum()
    return float(a - 1.0), float(a / math.sqrt(m - 1))
