"""The force-law exponent from one static configuration: the α that best balances the forces
on every droplet (positions, radii and contact areas, as an experiment measures them; no
simulation). Re-exported by ``jamjax.inference``."""

from __future__ import annotations

import dataclasses

import numpy as np

from .physics import law

__all__ = ["ForceBalanceFit", "fit_force_balance"]


@dataclasses.dataclass(frozen=True)
class ForceBalanceFit:
    """α (and the prefactor c in f = c σ R̃ (A/R̃²)^α) that best balance a static configuration.

    ``residual(α)`` = Σ_i |Σ_j f_ij n̂_ij|² / Σ_i Σ_j f_ij² (0: perfect balance).
    ``alpha_naive`` minimises it; noise in the areas biases that low (a relative area error ε
    adds ≈ α² ε² to the residual, which favours small α), so ``alpha`` is the debiased
    estimate (see :func:`fit_force_balance`) and ``area_noise`` the relative area noise it
    implies. ``alpha_err``: bootstrap over droplets. ``prefactor``: from the pressure if given."""

    alpha: float
    alpha_err: float
    alpha_naive: float
    area_noise: float
    prefactor: float
    residual: float
    residual_princen: float


class _Balance:
    """The relative net-force residual of a static configuration as a function of α."""

    def __init__(self, positions_um, radii_um, box_um, i, j, area_um2):
        pos = np.asarray(positions_um, float)
        radii = np.asarray(radii_um, float)
        self.box = np.broadcast_to(np.asarray(box_um, float), pos.shape[1:])
        self.i, self.j = np.asarray(i), np.asarray(j)
        b = pos[self.j] - pos[self.i]
        b -= self.box * np.round(b / self.box)
        self.dist = np.linalg.norm(b, axis=1)
        self.n_hat = b / self.dist[:, None]
        self.rt = law.reduced_radius(radii[self.i], radii[self.j])
        area = np.asarray(area_um2, float)
        self.keep = area > 0
        self.delta = np.where(self.keep, area, 1.0) / (law.PI * self.rt)   # A = π R̃ δ
        self.n, self.d = pos.shape

    def forces(self, alpha):
        """σ-free forces R̃ (A/R̃²)^α (µm units: multiply by σ·1e-6 for newtons)."""
        return np.where(self.keep, law.overlap_force(self.delta, self.rt, alpha), 0.0)

    def residual(self, alpha, rows=None):
        f = self.forces(alpha)
        fvec = f[:, None] * self.n_hat
        net = np.zeros((self.n, self.d))
        np.add.at(net, self.i, -fvec)
        np.add.at(net, self.j, fvec)
        num = np.sum(net**2, axis=1)
        den = np.bincount(self.i, f**2, self.n) + np.bincount(self.j, f**2, self.n)
        if rows is not None:
            num, den = num[rows], den[rows]
        return float(np.sum(num) / np.sum(den))


def _debiased(balance: _Balance, start: float, rows=None, width: float = 0.02):
    """Iterate a local quadratic fit r(α) ≈ a2 α² + a1 α + a0 around the estimate. With
    multiplicative area noise r(α) ≈ c (α − α_t)² + ε² α², so α_t = −2 a0 / a1 whatever ε is,
    and ε² = a2 − a0/α_t²."""
    a = start
    for _ in range(50):
        grid = np.linspace(a - width, a + width, 11)
        a2, a1, a0 = np.polyfit(grid, [balance.residual(g, rows) for g in grid], 2)
        new = float(np.clip(-2 * a0 / a1, a - 0.2, a + 0.2)) if a1 < 0 else a
        if abs(new - a) < 1e-7:
            a = new
            break
        a = new
    return a, float(np.sqrt(max(a2 - a0 / a**2, 0.0)))


def fit_force_balance(positions_um, radii_um, box_um, i, j, area_um2, *,
                      sigma: float = 9.8e-3, pressure_Pa: float | None = None,
                      bounds: tuple[float, float] = (0.3, 3.0), n_boot: int = 50) -> ForceBalanceFit:
    """Find α from one static configuration: positions (N, d), radii (N,), box (d,) in µm, and
    the contacts (i, j, area A in µm²). The law f = c σ R̃ (A/R̃²)^α is evaluated on the given
    areas; c cancels in the relative residual and follows from the virial pressure when
    ``pressure_Pa`` is given. No simulation is needed."""
    from scipy import optimize

    balance = _Balance(positions_um, radii_um, box_um, i, j, area_um2)
    naive = optimize.minimize_scalar(balance.residual, bounds=bounds, method="bounded",
                                     options={"xatol": 1e-8})
    alpha, noise = _debiased(balance, float(naive.x))
    rng = np.random.default_rng(0)
    alive = np.flatnonzero(np.bincount(balance.i, minlength=balance.n)
                           + np.bincount(balance.j, minlength=balance.n))
    boots = [_debiased(balance, alpha, rng.choice(alive, alive.size))[0] for _ in range(n_boot)]
    prefactor = 1.0
    if pressure_Pa is not None:
        f = balance.forces(alpha) * sigma * 1e-6   # σ R̃ (A/R̃²)^α in N, R̃ in µm
        volume = float(np.prod(balance.box)) * 1e-18
        P = float(np.sum(f * balance.dist * 1e-6) / (balance.d * volume))
        prefactor = pressure_Pa / P
    return ForceBalanceFit(alpha, float(np.std(boots, ddof=1)), float(naive.x), noise, prefactor,
                           balance.residual(alpha), balance.residual(1.0))


