"""Mean-field theory of the force distribution (Brujić et al. 2003, Section 3).

A droplet carries a force f balanced by its N − 1 other contacts,

    f = Σ_{i=1}^{N−1} λ_i² f_i,      λ_i ~ U[0, 1],  f_i ~ P  independent,

so P is the fixed point of

    P(f) = ∫ δ(f − Σ λ_i² f_i) Π_i P(f_i) dλ_i df_i.                        (1)

Forces are dimensionless here, in units of a free scale p (or of the mean f̄).

Laplace transform.  With φ(s) = E[e^{−s f}], Eq. (1) reads

    φ(s) = [∫_0^1 φ(c λ² s) dλ]^{N−1},                                      (2)

where c = 1 for the bare map and c = 3/(N − 1) once the mean is renormalised to 1
(the bare map multiplies the mean by (N − 1)/3).  For a Gamma law of shape k and
scale θ, φ(s) = (1 + θ s)^{−k} and ∫_0^1 (1 + b λ²)^{−k} dλ = ₂F₁(k, ½; 3/2; −b),
which is a power of (1 + b) only for k = 3/2, where it equals (1 + b)^{−1/2}.
Eq. (2) then gives (1 + cθs)^{−(N−1)/2} = (1 + θs)^{−3/2}, i.e. N = 4 and c = 1:

* N = 4: the fixed point is exactly Gamma(3/2, θ = p) for every p,
  P(f) = (2/√π) f^{1/2} p^{−3/2} e^{−f/p} (mean 3p/2); with mean 1, p = 2/3.
* N ≠ 4: no Gamma law solves Eq. (2).  The exact fixed point (mean 1) has
  - variance 4/(5N − 14) (second moment of Eq. (1)), so a moment-matched Gamma
    has n = k − 1 = (5N − 18)/4;
  - small-f behaviour P(f) ∝ f^{(N−3)/2} (f is small only if all N − 1 λ's are,
    P(λ² f_i < ε) ∝ ε^{1/2});
  - for N ≥ 4 a tail ln P ∝ −f^γ with γ = ln(N − 1)/ln 3 (γ = 1 only at N = 4;
    compressed exponential for N > 4); for N = 3 a power-law tail.
  Shortest proof that no Gamma law fits: its shape would have to be k = (N − 1)/2
  (small f) and k = 1/Var = (5N − 14)/4 (mean 1); these agree only at N = 4.
  The paper's general-N claim P ∝ f^{1/(N−2)} e^{−f/p} holds only at N = 4.

Functions: analytic densities (`pf_n4`, `gamma_law`), the paper's claim
(`paper_claim_n`), exact general-N predictions (`exact_*`), a population-dynamics
solver of Eq. (1) (`population_dynamics`), and estimators to compare them
(`effective_n`, `tail_slope`, `small_f_exponent`).  The analytic forms are jittable
jax.numpy functions; the estimators run on the host with numpy/scipy.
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


def paper_claim_n(N):
    """The paper's claimed exponent for N contacts, n = 1/(N − 2) (exact only at N = 4)."""
    _check_contacts(N)
    return 1.0 / (jnp.asarray(N, dtype=float) - 2.0)


def exact_variance(N):
    """Exact variance of the mean-1 fixed point of Eq. (1): Var f = 4/(5N − 14).

    From E f² = c²[(N−1) E λ⁴ E f² + (N−1)(N−2) (E λ²)²] with c = 3/(N−1),
    E λ² = 1/3, E λ⁴ = 1/5.  N = 4 gives 2/3 (Gamma(3/2, 2/3)).
    """
    _check_contacts(N)
    return 4.0 / (5.0 * jnp.asarray(N, dtype=float) - 14.0)


def exact_moment_n(N):
    """n = k − 1 of the Gamma law with the fixed point's mean and variance: (5N − 18)/4."""
    return 1.0 / exact_variance(N) - 1.0


def exact_small_f_exponent(N):
    """Exact small-force exponent: P(f) ∝ f^{(N−3)/2} as f → 0 (0.5 at N = 4)."""
    _check_contacts(N)
    return (jnp.asarray(N, dtype=float) - 3.0) / 2.0


def exact_tail_stretch(N):
    """Exponent γ of the large-force tail ln P(f) ∝ −f^γ, γ = ln(N − 1)/ln 3, N ≥ 4.

    From the moment generating function: ln E e^{tf} ∝ t^β with (N−1) c^β = 1,
    c = 3/(N−1), and γ = β/(β − 1).  γ = 1 (exponential) only at N = 4.
    """
    if np.any(np.asarray(N) < 4):
        raise ValueError(f"N must be >= 4 for a stretched/compressed tail, got {N} (N = 3: power law)")
    return jnp.log(jnp.asarray(N, dtype=float) - 1.0) / math.log(3.0)


# ----------------------------------------------------------------------------- population dynamics


class PopulationResult(NamedTuple):
    """Output of `population_dynamics` (a pytree of arrays).

    population:  f64[M]  final population, normalised to mean 1.
    mean_factor: f64[S]  mean of each sweep's new population before renormalisation
                         (expected (N − 1)/3, the map's mean factor).
    samples:     f64[(S − burn_in) * record]  the first `record` members of every
                         post-burn-in sweep, pooled (nearly independent: a member's
                         parents are redrawn every sweep).
    """

    population: jax.Array
    mean_factor: jax.Array
    samples: jax.Array


@functools.partial(jax.jit, static_argnames=("n_contacts", "population", "sweeps", "burn_in", "record"))
def _population_dynamics(key, n_contacts, population, sweeps, burn_in, record):
    n_parents = n_contacts - 1

    def sweep(f, sweep_key):
        # One bits call for both draws: ~2x faster on CPU than randint + uniform.
        bits = jax.random.bits(sweep_key, (2, n_parents, population), dtype=jnp.uint32)
        # Multiply-shift maps 32 random bits to [0, M) (bias <= M / 2^32 per index).
        parents = ((bits[0].astype(jnp.uint64) * population) >> 32).astype(jnp.int32)
        lam = (bits[1].astype(f.dtype) + 0.5) * 2.0**-32  # U(0, 1), never exactly 0
        new = jnp.sum(lam**2 * f[parents], axis=0)
        mean = jnp.mean(new)
        return new / mean, (mean, new[:record] / mean)

    f0 = jnp.ones(population, dtype=jnp.float64)
    keys = jax.random.split(key, sweeps)
    f, (mean_factor, recorded) = jax.lax.scan(sweep, f0, keys)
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
) -> PopulationResult:
    """Solve Eq. (1) for N contacts by population dynamics with the mean renormalised.

    Each sweep, every one of the M members is replaced by f = Σ_{i<N} λ_i² f_{j_i}
    with N − 1 parents j_i drawn with replacement from the previous sweep and
    λ_i ~ U(0, 1); the new population is divided by its mean (the bare map
    multiplies the mean by (N − 1)/3, so it would blow up or vanish for N ≠ 4).
    Starts from f = 1; the second moment relaxes by 9/(5(N − 1)) per sweep.
    Runs in 64-bit mode (its arrays are float64) whatever the caller's precision.  Shapes
    and N are static (changing them recompiles).
    Cost ~ (N − 1) M sweeps: about 2.5 s for N = 4, M = 2e5, 200 sweeps on 2 CPU cores.

    Example:
        >>> res = population_dynamics(jax.random.key(0), 4, 10_000, 40, 20)
        >>> res.population.shape, res.mean_factor.shape, res.samples.shape
        ((10000,), (40,), (20000,))
    """
    _check_contacts(N)
    if population < 2:
        raise ValueError(f"population must be >= 2, got {population}")
    if not 0 <= burn_in < sweeps:
        raise ValueError(f"need 0 <= burn_in < sweeps, got burn_in={burn_in}, sweeps={sweeps}")
    if not 0 < record <= population:
        raise ValueError(f"record must be in [1, population={population}], got {record}")
    return _population_dynamics(
        key, n_contacts=int(N), population=int(population), sweeps=int(sweeps),
        burn_in=int(burn_in), record=int(record),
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
