"""Observables of a packing: pure functions of a :class:`jamjax.Packing` (reduced units).

Volume fraction, contact numbers and rattlers, coordination Z, the stress tensor
σ_ab = (1/V) Σ_contacts b_a f_b and its anisotropy, per-droplet net-force residuals, and the
force distribution P(f/⟨f⟩) with the paper's fit P(f) ∝ f^n e^{−(n+1) f/f̄} — a Gamma law of
shape k = n + 1 and mean f̄ — by maximum likelihood, and the exponential-tail slope.

Example::

    >>> import jamjax, jamjax.observables as obs
    >>> p = jamjax.jam(jamjax.Scene.preset("bidisperse").updated({"particles.n": 256}))
    >>> obs.coordination(p), obs.fit_force_distribution(p).n     # doctest: +SKIP
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .contacts import external_forces, wall_contacts
from .geometry import surface_height
from .physics import law
from .results import Packing

__all__ = [
    "volume_fraction",
    "contact_numbers",
    "rattlers",
    "coordination",
    "isostatic_coordination",
    "net_forces",
    "net_force_residual",
    "stress_tensor",
    "pressure",
    "stress_anisotropy",
    "force_bearing",
    "normalized_forces",
    "force_histogram",
    "GammaFit",
    "fit_gamma",
    "fit_force_distribution",
    "TailFit",
    "exponential_tail",
    "area_histogram",
]


def volume_fraction(p: Packing) -> float:
    """φ = Σ v_i / V (overlaps counted twice, as is usual for soft spheres). For a column, V is
    the volume below its free surface (``jamjax.column.surface_height``)."""
    volume = float(np.sum(law.sphere_volume(p.radii, p.dim)))
    if p.column is not None:
        return volume / float(np.prod(p.box[:-1]) * surface_height(p))
    return volume / p.volume


def contact_numbers(p: Packing, contact_mask: np.ndarray | None = None) -> np.ndarray:
    """Number of (selected) contacts of each droplet, (N,) int; in a column, contacts with
    the walls count too."""
    c = p.contacts
    m = np.ones(c.n, bool) if contact_mask is None else contact_mask
    z = np.bincount(c.i[m], minlength=p.n) + np.bincount(c.j[m], minlength=p.n)
    if p.column is not None:
        z = z + np.bincount(wall_contacts(p).i, minlength=p.n)
    return z


def rattlers(p: Packing, min_contacts: int | None = None) -> np.ndarray:
    """Droplets with fewer than d + 1 contacts, removed iteratively (their contacts do not
    count for their neighbours). (N,) bool."""
    k = p.dim + 1 if min_contacts is None else min_contacts
    c = p.contacts
    is_rattler = np.zeros(p.n, bool)
    while True:
        alive = ~(is_rattler[c.i] | is_rattler[c.j])
        z = contact_numbers(p, alive)
        new = (z < k) & ~is_rattler
        if not new.any():
            return is_rattler
        is_rattler |= new


def force_bearing(p: Packing) -> np.ndarray:
    """Contacts between two non-rattlers, (C,) bool."""
    r = rattlers(p)
    return ~(r[p.contacts.i] | r[p.contacts.j])


def coordination(p: Packing, exclude_rattlers: bool = True) -> float:
    """Mean contact number Z = 2 C / N (over non-rattlers by default; NaN if all rattle). In a
    column a wall contact counts once, for its droplet."""
    walls = wall_contacts(p)
    if not exclude_rattlers:
        return (2.0 * p.contacts.n + walls.n) / p.n
    r = rattlers(p)
    n_alive = int(np.sum(~r))
    if n_alive == 0:
        return float("nan")
    return (2.0 * int(np.sum(force_bearing(p))) + int(np.sum(~r[walls.i]))) / n_alive


def isostatic_coordination(n: int, dim: int) -> float:
    """Finite-N isostatic value 2d − 2d/N (N non-rattlers)."""
    return 2.0 * dim - 2.0 * dim / n


def net_forces(p: Packing) -> np.ndarray:
    """Net force on each droplet, (N, d) (σ⟨R⟩): contacts, and in a column also its buoyant
    weight and the walls."""
    c = p.contacts
    fvec = (c.force / np.where(c.distance > 0, c.distance, 1.0))[:, None] * c.branch
    out = external_forces(p)
    np.add.at(out, c.i, -fvec)
    np.add.at(out, c.j, fvec)
    return out


def net_force_residual(p: Packing) -> np.ndarray:
    """|Σ_j f_ij| / ⟨f⟩ per droplet, (N,): the paper's check that the forces balance."""
    mean_f = float(np.mean(p.contacts.force)) if p.contacts.n else 1.0
    return np.linalg.norm(net_forces(p), axis=-1) / mean_f


def stress_tensor(p: Packing) -> np.ndarray:
    """σ_ab = (1/V) Σ_contacts b_a f_b with b the branch vector and f the force on j
    (positive in compression), (d, d) in σ/⟨R⟩."""
    c = p.contacts
    fvec = (c.force / np.where(c.distance > 0, c.distance, 1.0))[:, None] * c.branch
    return np.einsum("ca,cb->ab", c.branch, fvec) / p.volume


def pressure(p: Packing) -> float:
    """Virial pressure P = tr σ / d (σ/⟨R⟩); equals −∂U/∂V."""
    return float(np.trace(stress_tensor(p)) / p.dim)


def stress_anisotropy(p: Packing) -> float:
    """|σ − P 1|_F / P: 0 for an isotropic stress."""
    s = stress_tensor(p)
    P = np.trace(s) / p.dim
    return float(np.linalg.norm(s - P * np.eye(p.dim)) / P) if P > 0 else float("nan")


def normalized_forces(p: Packing, force_bearing_only: bool = True) -> np.ndarray:
    """f / ⟨f⟩ of the (force-bearing) contacts."""
    f = p.contacts.force[force_bearing(p)] if force_bearing_only else p.contacts.force
    return f / np.mean(f) if f.size else f


def force_histogram(p_or_forces, bins: int = 30, log: bool = False, f_max: float | None = None):
    """Density of f/⟨f⟩: (bin centres, density, bin edges). ``log`` uses log-spaced bins."""
    f = normalized_forces(p_or_forces) if isinstance(p_or_forces, Packing) else np.asarray(p_or_forces)
    f = f[f > 0]
    hi = f_max or (float(f.max()) if f.size else 1.0)
    if log:
        edges = np.geomspace(max(float(f.min()) if f.size else 1e-3, 1e-4), hi, bins + 1)
        centres = np.sqrt(edges[1:] * edges[:-1])
    else:
        edges = np.linspace(0.0, hi, bins + 1)
        centres = 0.5 * (edges[1:] + edges[:-1])
    density, _ = np.histogram(f, bins=edges, density=False)
    density = density / (max(f.size, 1) * np.diff(edges))
    return centres, density, edges


class GammaFit(NamedTuple):
    """Maximum-likelihood fit of P(f) = ((n+1)/f̄)^{n+1} f^n e^{−(n+1) f/f̄} / Γ(n+1).

    ``n_err`` is the Fisher-information standard error 1/√(M (ψ'(k) − 1/k)), k = n + 1; it
    assumes independent forces and so underestimates the scatter between packings."""

    n: float
    n_err: float
    fbar: float
    fbar_err: float
    n_samples: int
    log_likelihood: float

    @property
    def coefficient(self) -> float:
        """The paper's exponent coefficient n + 1 in e^{−(n+1) f/f̄}."""
        return self.n + 1.0


# ψ and ψ' for x > 0 by the recurrences ψ(x) = ψ(x + 1) − 1/x, ψ'(x) = ψ'(x + 1) + 1/x² up to
# x ≥ 10, then their asymptotic series (Abramowitz & Stegun 6.3.18, 6.4.12; the Bernoulli terms
# to x^-16): within ~1e-15 of scipy.special (tests/test_observables.py), without importing
# scipy.special (~0.15 s of every CLI process).
_PSI_SERIES = (1 / 12, -1 / 120, 1 / 252, -1 / 240, 1 / 132, -691 / 32760, 1 / 12, -3617 / 8160)
_TRIGAMMA_SERIES = (1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510)


def _digamma(x: float) -> float:
    shift = 0.0
    while x < 10.0:
        shift -= 1.0 / x
        x += 1.0
    inv2 = 1.0 / (x * x)
    series, power = 0.0, inv2
    for c in _PSI_SERIES:
        series += c * power
        power *= inv2
    return shift + math.log(x) - 0.5 / x - series


def _trigamma(x: float) -> float:
    shift = 0.0
    while x < 10.0:
        shift += 1.0 / (x * x)
        x += 1.0
    inv2 = 1.0 / (x * x)
    series, power = 0.0, inv2 / x
    for c in _TRIGAMMA_SERIES:
        series += c * power
        power *= inv2
    return shift + 1.0 / x + 0.5 * inv2 + series


def fit_gamma(forces) -> GammaFit:
    """MLE Gamma fit of positive samples (any units). Shape and mean are Fisher-orthogonal,
    so the errors are independent."""
    f = np.asarray(forces, np.float64)
    f = f[f > 0]
    m = f.size
    if m < 2:
        return GammaFit(float("nan"), float("nan"), float("nan"), float("nan"), m, float("nan"))
    mean = float(np.mean(f))
    s = math.log(mean) - float(np.mean(np.log(f)))
    if s <= 0:  # all equal
        return GammaFit(float("inf"), float("nan"), mean, 0.0, m, float("nan"))
    g = lambda k: math.log(k) - _digamma(k) - s  # noqa: E731  (decreasing in k)
    k0 = (3 - s + math.sqrt((s - 3) ** 2 + 24 * s)) / (12 * s)  # Minka's approximation
    lo, hi = k0 / 4, k0 * 4
    while g(lo) < 0:
        lo /= 4
    while g(hi) > 0:
        hi *= 4
    # Newton on g (g' = 1/k − ψ'(k) < 0), kept inside the bracket by bisection: the same root
    # as scipy.optimize.brentq to 1e-14, without importing scipy.optimize (~0.3 s at start-up)
    k = min(max(k0, lo), hi)
    for _ in range(200):
        gk = g(k)
        if gk == 0:
            break
        lo, hi = (k, hi) if gk > 0 else (lo, k)
        new = k - gk / (1.0 / k - _trigamma(k))
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        done = abs(new - k) <= 1e-14 * k
        k = new
        if done:
            break
    info = _trigamma(k) - 1.0 / k
    theta = mean / k
    loglik = float(np.sum((k - 1) * np.log(f) - f / theta) - m * (math.lgamma(k) + k * math.log(theta)))
    return GammaFit(k - 1.0, 1.0 / math.sqrt(m * info), mean, mean / math.sqrt(m * k), m, loglik)


def fit_force_distribution(p: Packing) -> GammaFit:
    """The paper's fit of P(f/⟨f⟩) over the force-bearing contacts of a packing."""
    return fit_gamma(normalized_forces(p))


class TailFit(NamedTuple):
    """P(f) ∝ e^{−β f/f̄} above f̄: β by maximum likelihood, β_err = β/√M."""

    slope: float
    slope_err: float
    n_tail: int


def exponential_tail(forces, threshold: float = 1.0) -> TailFit:
    """Exponential-tail slope of f/⟨f⟩ above ``threshold`` (in units of ⟨f⟩)."""
    f = np.asarray(forces, np.float64)
    f = f / np.mean(f) if f.size else f
    excess = f[f > threshold] - threshold
    if excess.size < 2:
        return TailFit(float("nan"), float("nan"), int(excess.size))
    beta = 1.0 / float(np.mean(excess))
    return TailFit(beta, beta / math.sqrt(excess.size), int(excess.size))


def area_histogram(p: Packing, bins: int = 30):
    """Density of contact areas A/⟨A⟩ over force-bearing contacts: (centres, density, edges)."""
    a = p.contacts.area[force_bearing(p)]
    return force_histogram(a / np.mean(a) if a.size else a, bins=bins)
