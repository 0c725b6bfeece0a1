"""Observables on hand-made packings and synthetic force samples."""

import math

import numpy as np
import pytest
from scipy import stats

import jamjax
import jamjax.observables as obs


def hexagon_with_a_dangling_pair():
    """2D: a centre droplet with six neighbours at 1.9 (a rigid patch: the centre has 6
    contacts, each outer droplet 3), droplet 7 resting on outer droplets 1 and 2, droplet 8
    touching only 7."""
    c = np.array([10.0, 10.0])
    ang = np.deg2rad(np.arange(0, 360, 60))
    ring = c + 1.9 * np.stack([np.cos(ang), np.sin(ang)], 1)
    top = c + [0.0, 1.9 * np.sqrt(3)]
    pos = np.vstack([c, ring, top, top + [0.0, 1.9]])
    return jamjax.packing_from_positions(pos, 1.0, 30.0)


def test_rattlers_are_removed_iteratively():
    p = hexagon_with_a_dangling_pair()
    z = obs.contact_numbers(p)
    np.testing.assert_array_equal(z, [6, 3, 4, 4, 3, 3, 3, 3, 1])
    # 8 has one contact; once it is gone 7 has two (< d + 1 = 3): both rattle, not the patch
    np.testing.assert_array_equal(np.flatnonzero(obs.rattlers(p)), [7, 8])
    assert obs.coordination(p) == pytest.approx(24 / 7)
    assert obs.coordination(p, exclude_rattlers=False) == pytest.approx(2 * 15 / 9)
    assert obs.isostatic_coordination(7, 2) == pytest.approx(4 - 4 / 7)


@pytest.mark.parametrize("n_true", [0.5, 0.9, 2.0])
def test_gamma_fit_recovers_the_shape_with_honest_errors(n_true):
    rng = np.random.default_rng(0)
    fits = [obs.fit_gamma(stats.gamma(n_true + 1, scale=1.3).rvs(2000, random_state=rng))
            for _ in range(40)]
    ns = np.array([f.n for f in fits])
    errs = np.array([f.n_err for f in fits])
    assert abs(ns.mean() - n_true) < 4 * errs.mean() / np.sqrt(len(ns)) + 0.01
    # the Fisher error matches the scatter over independent samples within 25 %
    assert ns.std(ddof=1) == pytest.approx(errs.mean(), rel=0.25)
    assert fits[0].fbar == pytest.approx(1.3 * (n_true + 1), rel=0.05)


def test_exponential_tail_slope():
    rng = np.random.default_rng(1)
    f = rng.exponential(1.0, 20000)  # P(f) = e^{-f}, mean 1: slope 1 above the mean
    tail = obs.exponential_tail(f)
    assert tail.slope == pytest.approx(1.0, abs=4 * tail.slope_err)


def test_histograms_are_normalised():
    rng = np.random.default_rng(2)
    f = rng.gamma(1.9, size=5000)
    f /= f.mean()
    for log in (False, True):
        _, density, edges = obs.force_histogram(f, bins=40, log=log)
        inside = np.sum((f >= edges[0]) & (f <= edges[-1])) / f.size
        assert np.sum(density * np.diff(edges)) == pytest.approx(inside, rel=1e-12)


def test_stress_of_a_simple_cubic_crystal_is_isotropic_and_equals_minus_dU_dV():
    a = 1.9
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3) * a
    p = jamjax.packing_from_positions(g, 1.0, 4 * a)
    assert np.all(obs.contact_numbers(p) == 6)
    sigma = obs.stress_tensor(p)
    np.testing.assert_allclose(sigma, np.eye(3) * sigma[0, 0], atol=1e-14)
    assert obs.stress_anisotropy(p) < 1e-12
    # P = -dU/dV with U = N * 3 * π δ² / 2 and δ = 2 − a, V = (4a)³
    n = len(g)
    dU_da = n * 3 * np.pi * (2 - a) * (-1)
    dV_da = 3 * (4 * a) ** 2 * 4
    assert obs.pressure(p) == pytest.approx(-dU_da / dV_da, rel=1e-12)
    assert obs.volume_fraction(p) == pytest.approx(n * 4 / 3 * np.pi / (4 * a) ** 3)
    assert np.max(obs.net_force_residual(p)) < 1e-12


def test_digamma_and_trigamma_match_scipy():
    """fit_gamma's own ψ and ψ' (it no longer imports scipy.special) agree with scipy's to a
    few ulp over 1e-3 … 1e4, the recurrence's hand-over at 10 included; the fit is scipy's MLE."""
    from scipy import optimize, special

    xs = np.concatenate([np.geomspace(1e-3, 1e4, 500), [0.5, 1.0, 9.999999, 10.0, 10.000001]])
    for x in xs:
        assert obs._digamma(x) == pytest.approx(special.digamma(x), rel=4e-15, abs=4e-15)
        assert obs._trigamma(x) == pytest.approx(special.polygamma(1, x), rel=4e-15)
    f = stats.gamma(2.3, scale=0.7).rvs(500, random_state=np.random.default_rng(3))
    s = math.log(f.mean()) - np.mean(np.log(f))
    k = optimize.brentq(lambda k: math.log(k) - special.digamma(k) - s, 1e-3, 1e3, xtol=1e-15)
    assert obs.fit_gamma(f).n + 1.0 == pytest.approx(k, rel=1e-13)
