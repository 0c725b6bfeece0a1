"""The force-law exponent from one static configuration: the α that best balances the forces
on every droplet (positions, radii and contact areas, as an experiment measures them; no
simulation). Re-exported by ``jamjax.inference``.

The statistic: with f_ij = R̃ (A_ij/R̃²)^α on the measured facet areas and radii and n̂_ij the
unit vector between the located centres,

    r(α) = Σ_{i ∈ B} |Σ_j f_ij n̂_ij|² / Σ_{i ∈ B} Σ_j f_ij²,

over a set B of droplets whose every facet was measured (in a confocal volume: those wholly
inside it). It involves no pressure: Π scales every force alike and cancels. Its minimiser
α' is biased wherever a droplet of B misses a facet (a partner not located, a facet below the
detection limit) or the areas and directions carry errors; measured the same way on simulated
packings seen through the same microscope (``jamjax.inference``'s joint fit) the bias cancels.
``balance_sums`` is written once for NumPy and jax.numpy (``xp``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .physics import law

__all__ = ["ForceBalanceFit", "fit_force_balance", "balance_sums", "branches", "balance_forces"]


@dataclasses.dataclass(frozen=True)
class ForceBalanceFit:
    """α (and the prefactor c in f = c σ R̃ (A/R̃²)^α) that best balance a static configuration.

    ``residual(α)`` = Σ_i |Σ_j f_ij n̂_ij|² / Σ_i Σ_j f_ij² (0: perfect balance).
    ``alpha_naive`` minimises it; ``alpha`` is the estimate debiased for independent noise on
    the areas (see :func:`fit_force_balance` for what that does and does not remove) and
    ``area_noise`` the relative area noise it implies. ``alpha_err``: bootstrap over droplets.
    ``prefactor``: from the pressure if given."""

    alpha: float
    alpha_err: float
    alpha_naive: float
    area_noise: float
    prefactor: float
    residual: float
    residual_princen: float


def _scatter(xp, n: int, idx, values):
    """Σ of ``values`` (C, …) into n bins by ``idx`` (C,)."""
    if xp is np:
        out = np.zeros((n,) + values.shape[1:], values.dtype)
        np.add.at(out, idx, values)
        return out
    return xp.zeros((n,) + values.shape[1:], values.dtype).at[idx].add(values)


def balance_sums(xp, force, n_hat, i, j, n: int, weight):
    """(Σ_i w_i |Σ_j f_ij n̂_ij|², Σ_i w_i Σ_j f_ij²) for facet forces (C,), unit vectors from
    i to j (C, d), droplet indices i, j (C,) of n droplets and droplet weights w (n,): the two
    sums of r(α) (module docstring). A facet of zero force adds nothing."""
    fvec = force[:, None] * n_hat
    net = _scatter(xp, n, j, fvec) - _scatter(xp, n, i, fvec)
    num = xp.sum(net * net, axis=1)
    f2 = force * force
    den = _scatter(xp, n, i, f2) + _scatter(xp, n, j, f2)
    return xp.sum(weight * num), xp.sum(weight * den)


def balance_forces(xp, area, rt, alpha):
    """σ-free facet forces R̃ (A/R̃²)^α (µm; × σ·1e-6 for newtons) of measured areas (µm²) and
    reduced radii (µm); 0 for A ≤ 0, finite with finite gradients everywhere."""
    ok = area > 0
    safe = xp.where(ok, area, rt * rt)
    return xp.where(ok, law.overlap_force(safe / (law.PI * rt), rt, alpha), 0.0)


def branches(positions, i, j, box=None, wraps=None):
    """Vectors from droplet i to j (C, d) between ``positions`` (N, d): the minimum image
    along the axes ``wraps`` (a bool per axis; default every axis when ``box`` is given) of a
    periodic ``box`` (d,), the plain difference along the others."""
    pos = np.asarray(positions, float)
    b = pos[np.asarray(j)] - pos[np.asarray(i)]
    if box is not None:
        L = np.broadcast_to(np.asarray(box, float), pos.shape[1:])
        w = np.ones(L.shape, bool) if wraps is None else np.asarray(wraps, bool)
        safe = np.where(w & np.isfinite(L) & (L > 0), L, 1.0)
        b = np.where(w, b - safe * np.round(b / safe), b)
    return b


class _Balance:
    """The relative net-force residual r(α) of a static configuration (module docstring)."""

    def __init__(self, positions_um, radii_um, box_um, i, j, area_um2, wraps=None):
        pos = np.asarray(positions_um, float)
        radii = np.asarray(radii_um, float)
        i, j = np.asarray(i), np.asarray(j)
        self._setup(branches(pos, i, j, box_um, wraps), law.reduced_radius(radii[i], radii[j]),
                    i, j, area_um2, pos.shape[0])
        self.box = (None if box_um is None
                    else np.broadcast_to(np.asarray(box_um, float), pos.shape[1:]))

    @classmethod
    def from_branches(cls, branch_um, rt_um, i, j, area_um2, n: int) -> "_Balance":
        """From the facets' branch vectors (C, d), reduced radii (C,), droplets i, j of n."""
        self = cls.__new__(cls)
        self._setup(np.asarray(branch_um, float), np.asarray(rt_um, float), np.asarray(i),
                    np.asarray(j), area_um2, n)
        self.box = None
        return self

    def _setup(self, b, rt, i, j, area, n):
        self.i, self.j = i, j
        self.dist = np.linalg.norm(b, axis=1)
        self.n_hat = b / np.where(self.dist > 0, self.dist, 1.0)[:, None]
        self.rt = rt
        self.area = np.asarray(area, float)
        self.keep = self.area > 0
        self.delta = np.where(self.keep, self.area, 1.0) / (law.PI * self.rt)   # A = π R̃ δ
        self.n, self.d = n, b.shape[1]

    def forces(self, alpha):
        """σ-free forces R̃ (A/R̃²)^α (µm units: multiply by σ·1e-6 for newtons)."""
        return balance_forces(np, self.area, self.rt, alpha)

    def weights(self, rows=None) -> np.ndarray:
        """Droplet weights of ``rows`` (indices, repeats counted, or a bool mask; None: all)."""
        if rows is None:
            return np.ones(self.n)
        rows = np.asarray(rows)
        if rows.dtype == bool:
            return rows.astype(float)
        return np.bincount(rows, minlength=self.n).astype(float)

    def residual(self, alpha, rows=None):
        num, den = balance_sums(np, self.forces(alpha), self.n_hat, self.i, self.j, self.n,
                                self.weights(rows))
        return float(num / den) if den > 0 else float("nan")

    def minimiser(self, rows=None, bounds=(0.3, 3.0)) -> float:
        """α' = argmin r(α) over ``rows`` (bounded scalar minimisation)."""
        from scipy import optimize

        w = self.weights(rows)
        res = optimize.minimize_scalar(
            lambda a: float(np.divide(*balance_sums(np, self.forces(a), self.n_hat, self.i,
                                                    self.j, self.n, w))),
            bounds=bounds, method="bounded", options={"xatol": 1e-9})
        return float(res.x)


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
    ``pressure_Pa`` is given. No simulation is needed.

    What the debiasing removes, and what it does not: it models the residual of the true α as
    independent multiplicative noise ε on each area, r(α) ≈ c (α − α_t)² + ε² α², and solves
    for α_t. That is right for a configuration whose every droplet has all its contacts, with
    noisy areas (a whole periodic packing, or a simulation). It does not remove — and can make
    worse — the bias of missing facets: a droplet with a partner outside an imaging volume, or
    a facet below a detection limit, is out of balance by that facet's whole force, a residual
    that grows with α quite unlike area noise (through the paper's microscope, on the droplets
    wholly inside the volume, this estimate gives 2.0–3.5 for packings at α = 1 and 1.5:
    ``python benchmarks/joint_fit.py balance``). Nor does it remove errors in the directions
    (located centres) or the radii. For observed data use ``alpha_naive`` measured like for like
    on simulated packings seen through the same microscope (``jamjax.inference.fit_alpha(...,
    fit_pressure=True)``), where every one of these biases cancels."""
    balance = _Balance(positions_um, radii_um, box_um, i, j, area_um2)
    naive = balance.minimiser(bounds=bounds)
    alpha, noise = _debiased(balance, naive)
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
    return ForceBalanceFit(alpha, float(np.std(boots, ddof=1)), naive, noise, prefactor,
                           balance.residual(alpha), balance.residual(1.0))
