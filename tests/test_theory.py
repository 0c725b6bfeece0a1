"""Theory (paper Section 3): analytic laws, and population dynamics against them."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy import integrate, stats  # noqa: E402

from jamjax import theory  # noqa: E402

# Population sizes: M = 1e5 members gives a Fisher error of ~0.006 on n at N = 4;
# over 40 seeds (M = 5e4) the seed-to-seed spread of n was 0.9x the Fisher error, so
# the weak correlations between members do not inflate it and 4 errors is a fair bound.
M = 100_000
SWEEPS, BURN_IN = 60, 30  # the second moment relaxes by 0.6 per sweep at N = 4


@pytest.fixture(scope="module")
def run_n4():
    return theory.population_dynamics(jax.random.key(0), 4, M, SWEEPS, BURN_IN)


@pytest.fixture(scope="module")
def run_n6():
    return theory.population_dynamics(jax.random.key(1), 6, M, SWEEPS, BURN_IN)


# ----------------------------------------------------------------------------- analytic forms


def _quad(fn):
    return integrate.quad(lambda x: float(fn(x)), 0.0, np.inf, limit=200)[0]


@pytest.mark.parametrize("p", [0.5, 2 / 3, 1.0, 3.0])
def test_pf_n4_normalised_with_mean_1p5_p(p):
    assert _quad(lambda f: theory.pf_n4(f, p)) == pytest.approx(1.0, abs=1e-9)
    assert _quad(lambda f: f * theory.pf_n4(f, p)) == pytest.approx(1.5 * p, rel=1e-9)


@pytest.mark.parametrize("n, fbar", [(0.0, 1.0), (0.5, 1.0), (0.9, 2.0), (3.0, 0.7), (-0.5, 1.0)])
def test_gamma_law_normalised_with_mean_fbar(n, fbar):
    # n = -0.5 has an integrable f^-1/2 singularity; quad handles it.
    assert _quad(lambda f: theory.gamma_law(f, n, fbar)) == pytest.approx(1.0, abs=1e-8)
    assert _quad(lambda f: f * theory.gamma_law(f, n, fbar)) == pytest.approx(fbar, rel=1e-8)


def test_gamma_law_matches_scipy_gamma():
    f = np.linspace(0.01, 8.0, 50)
    expected = stats.gamma.pdf(f, a=1.9, scale=1.0 / 1.9)  # the experiment's n = 0.9
    np.testing.assert_allclose(theory.gamma_law(f, 0.9), expected, rtol=1e-12)


@pytest.mark.parametrize("p", [2 / 3, 1.0, 2.5])
def test_gamma_law_n_half_is_pf_n4(p):
    f = jnp.linspace(0.0, 20.0, 401)
    np.testing.assert_allclose(theory.gamma_law(f, 0.5, 1.5 * p), theory.pf_n4(f, p), rtol=1e-12, atol=0)


def test_finite_and_nan_free_at_zero():
    f = np.array([-1.0, 0.0, 1e-300, 1.0])  # numpy input accepted
    for values in (theory.pf_n4(f), theory.gamma_law(f, 0.5), theory.gamma_law(f, 2.0)):
        assert np.all(np.isfinite(values))
        assert values[0] == 0.0 and values[1] == 0.0
    assert theory.gamma_law(0.0, 0.0, 2.0) == pytest.approx(0.5)  # exponential: 1/fbar
    grads = jax.grad(lambda f, n: theory.gamma_law(f, n), argnums=(0, 1))(0.0, 0.5)
    assert all(np.isfinite(g) for g in grads)
    assert np.isfinite(jax.grad(theory.pf_n4)(0.0))


def test_paper_claim_and_exact_predictions():
    np.testing.assert_allclose(theory.paper_claim_n(np.array([3, 4, 6])), [1.0, 0.5, 0.25])
    # All exact general-N results reduce to the Gamma(3/2) law at N = 4.
    assert theory.exact_variance(4) == pytest.approx(2 / 3)
    assert theory.exact_moment_n(4) == pytest.approx(0.5)
    assert theory.exact_small_f_exponent(4) == pytest.approx(0.5)
    assert theory.exact_tail_stretch(4) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="N"):
        theory.paper_claim_n(2)


# ----------------------------------------------------------------------------- population dynamics


def test_n4_fixed_point_is_gamma_three_halves(run_n4):
    pop = np.asarray(run_n4.population)
    assert pop.mean() == pytest.approx(1.0, rel=1e-12)
    # Known law (no fitted parameters), so the KS p-value is valid; 5000 members
    # of one sweep are effectively independent (shared parents: ~3 per member in 1e5).
    ks = stats.kstest(pop[:5000], "gamma", args=(1.5, 0.0, 2 / 3))
    assert ks.pvalue > 1e-3
    fit = theory.effective_n(pop)
    assert abs(fit.n - 0.5) < 4 * fit.n_err, fit
    assert fit.n_err < 0.01
    assert fit.scale == pytest.approx(2 / 3, rel=0.02)
    assert np.var(pop) == pytest.approx(float(theory.exact_variance(4)), rel=0.03)


def test_n4_pooled_samples_follow_pf_n4(run_n4):
    samples = np.asarray(run_n4.samples)
    assert samples.shape == ((SWEEPS - BURN_IN) * 1000,)
    # CDF of pf_n4 with p = 2/3 from its density (checks the two routes agree).
    grid = np.array([0.2, 0.5, 1.0, 2.0, 4.0])
    cdf = [integrate.quad(lambda x: float(theory.pf_n4(x, 2 / 3)), 0, g)[0] for g in grid]
    emp = [(samples <= g).mean() for g in grid]
    np.testing.assert_allclose(emp, cdf, atol=5 / np.sqrt(samples.size))


def test_n6_is_not_the_paper_law_nor_gamma(run_n6):
    pop = np.asarray(run_n6.population)
    fit = theory.effective_n(pop)
    # The paper claims n = 1/4; a solver stuck on the N = 4 law would give 0.5.
    assert abs(fit.n - 0.5) > 50 * fit.n_err
    assert abs(fit.n - float(theory.paper_claim_n(6))) > 50 * fit.n_err
    assert 1.5 < fit.n < 3.0  # between the exact small-f exponent and the moment-matched n
    # Not a Gamma law: KS distance ~7x its noise floor 0.87/sqrt(M).
    assert fit.ks_distance > 5 * 0.87 / np.sqrt(pop.size)
    assert np.var(pop) == pytest.approx(float(theory.exact_variance(6)), rel=0.03)


@pytest.mark.parametrize("which", ["run_n4", "run_n6"])
def test_mean_factor_is_n_minus_1_over_3(which, request):
    run = request.getfixturevalue(which)
    N = 4 if which == "run_n4" else 6
    factors = np.asarray(run.mean_factor)[BURN_IN:]
    # Given a mean-1 population, the sweep mean has variance (N-1)(E λ^4 E f^2 - 1/9)/M
    # with E f^2 = 1 + 4/(5N - 14); sweeps use fresh draws, so they are independent.
    second_moment = 1.0 + float(theory.exact_variance(N))
    sd = np.sqrt((N - 1) * (second_moment / 5 - 1 / 9) / M)
    assert abs(factors.mean() - (N - 1) / 3) < 5 * sd / np.sqrt(factors.size)
    assert factors.std(ddof=1) == pytest.approx(sd, rel=0.35)


def test_tail_and_small_f_estimators_on_exact_gamma():
    x = stats.gamma.rvs(1.5, scale=2 / 3, size=400_000, random_state=np.random.default_rng(3))
    # Tail above the mean of Gamma(3/2, 2/3): rate 1/p = 1.5 far out, a bit less near f̄.
    tail = theory.tail_slope(x)
    assert 1.2 < tail.slope < 1.5
    n0, err = theory.small_f_exponent(x, 2000)
    assert abs(n0 - 0.5) < 4 * err + 0.02


def test_input_validation():
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="N"):
        theory.population_dynamics(key, 2)
    with pytest.raises(ValueError, match="burn_in"):
        theory.population_dynamics(key, 4, 100, sweeps=10, burn_in=10)
    with pytest.raises(ValueError, match="positive"):
        theory.effective_n([1.0, 0.0, 2.0])
