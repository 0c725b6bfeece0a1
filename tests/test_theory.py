"""Theory (paper Section 3): analytic laws, and population dynamics against them."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy import integrate, special, stats  # noqa: E402

from jamjax import theory  # noqa: E402

# Population sizes: M = 1e5 members gives a Fisher error of ~0.005-0.008 on n.  Over 100
# seeds (M = 1e4, 50 sweeps) the seed-to-seed spread of n was 1.02x the Fisher error at
# N = 4, 1.21x at N = 6 and 1.24x at N = 3 (1.48x over 30 seeds at M = 2e4): successive
# sweeps are correlated, slowest at N = 3 (the second moment relaxes by 2/3 per sweep),
# so 4 Fisher errors is at least ~2.7 true standard deviations.  Seeds are fixed.
M = 100_000
SWEEPS, BURN_IN = 60, 30  # the second moment relaxes by <= 2/3 per sweep: 0.67^30 ~ 5e-6
PAPER_N = (3, 4, 5, 6, 7, 8)
# KS bound: for M iid samples of a known law sqrt(M) D is Kolmogorov distributed, mean
# 0.87 (the "noise floor" 0.87/sqrt(M)), exceeded with probability 1 % at 1.63.  With the
# Gamma shape and scale fitted to the same samples D is stochastically smaller
# (Lilliefors): over 30 seeds at N = 3 and 8 (M = 2e4) sqrt(M) D had mean 0.67, max 1.03,
# the same as iid Gamma samples.  1.63/sqrt(M) is thus a conservative bound ~1.9x the
# floor; the λ² variant at N = 6 sits at ~7x the floor.
KS_BOUND = 1.63 / np.sqrt(M)


@pytest.fixture(scope="module")
def run_n4():
    return theory.population_dynamics(jax.random.key(0), 4, M, SWEEPS, BURN_IN, weight_exponent=2)


@pytest.fixture(scope="module")
def run_n6():
    return theory.population_dynamics(jax.random.key(1), 6, M, SWEEPS, BURN_IN, weight_exponent=2)


@pytest.fixture(scope="module")
def paper_runs():
    """The paper's family f = Σ λ^{N−2} f_i (no renormalisation), N = 3..8."""
    return {N: theory.population_dynamics(jax.random.key(N), N, M, SWEEPS, BURN_IN) for N in PAPER_N}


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
    Ns = np.arange(3, 9)
    # The paper's family (default): the fixed point is Gamma of shape (N−1)/(N−2).
    np.testing.assert_allclose(theory.exact_variance(Ns), (Ns - 2) / (Ns - 1), rtol=1e-14)
    np.testing.assert_allclose(theory.exact_moment_n(Ns), 1 / (Ns - 2), rtol=1e-14)
    np.testing.assert_allclose(theory.exact_small_f_exponent(Ns), 1 / (Ns - 2), rtol=1e-14)
    np.testing.assert_allclose(theory.exact_tail_stretch(Ns), 1.0, rtol=1e-14)
    # The λ² variant: the formulas jamjax had for it.
    N = np.arange(4, 9)
    np.testing.assert_allclose(theory.exact_variance(N, weight_exponent=2), 4 / (5 * N - 14), rtol=1e-14)
    np.testing.assert_allclose(theory.exact_moment_n(N, weight_exponent=2), (5 * N - 18) / 4, rtol=1e-13)
    np.testing.assert_allclose(theory.exact_small_f_exponent(N, weight_exponent=2), (N - 3) / 2, rtol=1e-14)
    np.testing.assert_allclose(theory.exact_tail_stretch(N, weight_exponent=2), np.log(N - 1) / np.log(3))
    # Both families are Eq. (1) at N = 4.
    for w in (None, 2):
        assert theory.exact_variance(4, weight_exponent=w) == pytest.approx(2 / 3)
        assert theory.exact_moment_n(4, weight_exponent=w) == pytest.approx(0.5)
        assert theory.exact_small_f_exponent(4, weight_exponent=w) == pytest.approx(0.5)
        assert theory.exact_tail_stretch(4, weight_exponent=w) == pytest.approx(1.0)
    # N = 3 with λ²: finite variance 4, power-law tail; N = 3 with λ³: infinite variance.
    assert theory.exact_variance(3, weight_exponent=2) == pytest.approx(4.0)
    assert theory.exact_variance(3, weight_exponent=3) == np.inf
    assert np.isnan(theory.exact_moment_n(3, weight_exponent=3))
    with pytest.raises(ValueError, match="power-law"):
        theory.exact_tail_stretch(3, weight_exponent=2)
    with pytest.raises(ValueError, match="N"):
        theory.paper_claim_n(2)
    for bad in (0, -1.0, np.inf, np.nan, "two", True):
        with pytest.raises(ValueError, match="weight_exponent"):
            theory.exact_variance(5, weight_exponent=bad)


@pytest.mark.parametrize("a", [1, 2, 3, 4, 5, 6])
def test_laplace_identity_by_quadrature(a):
    # ∫_0^1 (1 + bλ^a)^{−(1+1/a)} dλ = (1 + b)^{−1/a}: the step of the derivation.
    for b in (1e-3, 0.3, 1.0, 7.0, 100.0):
        value = integrate.quad(lambda lam: (1 + b * lam**a) ** (-(1 + 1 / a)), 0, 1, epsabs=0, epsrel=1e-13)[0]
        assert value == pytest.approx((1 + b) ** (-1 / a), rel=1e-12, abs=0)


def _laplace_rhs(phi, N, a, c, s):
    """[∫_0^1 φ(c λ^a s) dλ]^{N−1} by quadrature."""
    return integrate.quad(lambda lam: phi(c * lam**a * s), 0, 1, epsabs=0, epsrel=1e-13)[0] ** (N - 1)


@pytest.mark.parametrize("N", PAPER_N)
def test_paper_law_solves_the_laplace_fixed_point(N):
    # φ(s) = (1 + θs)^{−(N−1)/(N−2)} solves φ(s) = [∫ φ(λ^{N−2} s) dλ]^{N−1} for every θ.
    a, k = N - 2, (N - 1) / (N - 2)
    for theta in (0.3, 1.0, 5.0):
        phi = lambda s: (1 + theta * s) ** -k  # noqa: E731
        for s in (0.01, 0.5, 2.0, 40.0):
            assert _laplace_rhs(phi, N, a, 1.0, s) == pytest.approx(phi(s), rel=1e-12, abs=0)


def test_lambda2_variant_has_no_gamma_fixed_point():
    # The check above can fail: the λ² map at N = 6 (mean renormalised) against the Gamma law
    # with its exact mean and variance, and against the paper's n = 1/4.
    N, a, c = 6, 2, 3 / 5
    for k in (1 / float(theory.exact_variance(N, weight_exponent=2)), 1 + float(theory.paper_claim_n(N))):
        phi = lambda s: (1 + s / k) ** -k  # noqa: E731  (mean 1)
        worst = max(abs(_laplace_rhs(phi, N, a, c, s) / phi(s) - 1) for s in (0.5, 2.0, 10.0, 40.0))
        assert worst > 1e-3


def _fixed_point_moments(N, a, Q):
    """E f^q, q = 0..Q, of the mean-1 fixed point of f = c Σ_{i<N} λ_i^a f_i, c = (a+1)/(N−1).

    Independent of the closed forms: expand E (Σ_i c λ_i^a f_i)^q multinomially.  With
    g_j = c^j E λ^{aj} E f^j / j!, E f^q / q! is the x^q coefficient of (Σ_j g_j x^j)^{N−1};
    the one term holding E f^q itself is (N − 1) g_q, so solve for it.  (The paper's family
    is a = N − 2, c = 1.)  Returns m_q / q! (they stay in float range).
    """
    c = (a + 1) / (N - 1)
    mu = np.zeros(Q + 1)
    mu[0] = mu[1] = 1.0
    for q in range(2, Q + 1):
        g = np.array([c**j * mu[j] / (a * j + 1) for j in range(q)] + [0.0])
        poly = np.array([1.0])
        for _ in range(N - 1):
            poly = np.convolve(poly, g)[: q + 1]
        lin = (N - 1) * c**q / (a * q + 1)
        assert lin < 1, "moment q diverges"
        mu[q] = poly[q] / (1 - lin)
    return mu


@pytest.mark.parametrize("N, a", [(3, 1), (4, 2), (5, 2), (6, 2), (8, 2), (3, 2), (5, 3), (6, 1), (7, 5), (8, 6)])
def test_exact_variance_and_moment_n_against_moment_recursion(N, a):
    mu = _fixed_point_moments(N, a, 2)
    variance = 2 * mu[2] - 1
    assert theory.exact_variance(N, weight_exponent=a) == pytest.approx(variance, rel=1e-12)
    assert theory.exact_moment_n(N, weight_exponent=a) == pytest.approx(1 / variance - 1, rel=1e-11)
    if a == N - 2:
        assert theory.exact_variance(N) == pytest.approx(variance, rel=1e-12)


@pytest.mark.parametrize("N", PAPER_N)
def test_paper_family_moments_are_the_gamma_laws(N):
    # All moments up to 25 of the paper family's fixed point equal those of Gamma(k, 1/k).
    k = (N - 1) / (N - 2)
    q = np.arange(26)
    gamma_mu = np.exp(special.gammaln(k + q) - special.gammaln(k) - q * np.log(k) - special.gammaln(q + 1))
    np.testing.assert_allclose(_fixed_point_moments(N, N - 2, 25), gamma_mu, rtol=1e-11)


@pytest.mark.parametrize("N, a", [(5, 2), (6, 2), (8, 2), (8, 1), (8, 3), (7, 4), (4, 1)])
def test_tail_stretch_against_moment_growth(N, a):
    # ln P ∝ −f^γ gives ln(m_{q+1}/m_q) ≈ (1/γ) ln q + A + B/q.  Fitted over 20 < q < 200
    # (the ratios also carry small log-periodic wiggles, period ln(1/c) in ln q, which the
    # fit averages): within 0.5 % of ln(N−1)/ln(a+1) for these cases.
    Q = 200
    log_m = np.log(_fixed_point_moments(N, a, Q)) + special.gammaln(np.arange(Q + 1) + 1)
    q = np.arange(Q) + 0.5
    ratio = np.diff(log_m)  # ln(m_{q+1}/m_q), placed at q + 1/2
    keep = q > 20
    design = np.stack([np.log(q[keep]), np.ones(keep.sum()), 1 / q[keep]], axis=1)
    inverse_gamma = np.linalg.lstsq(design, ratio[keep], rcond=None)[0][0]
    assert theory.exact_tail_stretch(N, weight_exponent=a) == pytest.approx(1 / inverse_gamma, rel=0.01)


def _laplace_fixed_point(N, a, c, h=0.1, x_lo=-16.0, x_hi=24.0, t_max=24.0, iterations=30):
    """ln φ on a grid of x = ln s, by iterating φ(s) = [∫_0^1 φ(c λ^a s) dλ]^{N−1} from φ = e^{−s}.

    λ = e^{−t}: ∫_0^∞ φ(c s e^{−at}) e^{−t} dt by the trapezoid rule, ln φ interpolated
    linearly in x (mean 1 below the grid, the last slope above it).
    """
    x = np.arange(x_lo, x_hi + h / 2, h)
    t = np.arange(0.0, t_max, h / (2 * a))
    w = np.exp(-t)
    w[0] *= 0.5
    w /= w.sum()
    arg = x[:, None] + np.log(c) - a * t[None, :]
    low, high = arg < x[0], arg > x[-1]
    log_phi = -np.exp(x)
    for _ in range(iterations):
        slope = (log_phi[-1] - log_phi[-2]) / h
        inner = np.interp(arg, x, log_phi)
        inner[low] = -np.exp(arg[low])
        inner[high] = (log_phi[-1] + slope * (arg - x[-1]))[high]
        log_phi = (N - 1) * np.log(np.exp(inner) @ w)
    return x, log_phi


@pytest.mark.parametrize("N, weight", [(3, None), (6, None), (4, 2), (6, 2), (3, 2), (5, 1), (8, 3)])
def test_small_f_exponent_against_laplace_transform(N, weight):
    # P ∝ f^{n0} at small f  <=>  φ(s) ∝ s^{−(n0+1)} at large s.
    a = N - 2 if weight is None else weight
    c = 1.0 if weight is None else (a + 1) / (N - 1)
    x, log_phi = _laplace_fixed_point(N, a, c)
    i = np.searchsorted(x, 18.0)
    slope = -(log_phi[i + 1] - log_phi[i - 1]) / (x[i + 1] - x[i - 1])
    assert theory.exact_small_f_exponent(N, weight_exponent=weight) == pytest.approx(slope - 1, abs=0.01)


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
    assert np.var(pop) == pytest.approx(float(theory.exact_variance(4, weight_exponent=2)), rel=0.03)


def test_n4_pooled_samples_follow_pf_n4(run_n4):
    samples = np.asarray(run_n4.samples)
    assert samples.shape == ((SWEEPS - BURN_IN) * 1000,)
    # CDF of pf_n4 with p = 2/3 from its density (checks the two routes agree).
    grid = np.array([0.2, 0.5, 1.0, 2.0, 4.0])
    cdf = [integrate.quad(lambda x: float(theory.pf_n4(x, 2 / 3)), 0, g)[0] for g in grid]
    emp = [(samples <= g).mean() for g in grid]
    np.testing.assert_allclose(emp, cdf, atol=5 / np.sqrt(samples.size))


def test_lambda2_variant_n6_is_not_the_paper_law_nor_gamma(run_n6):
    # The λ² variant is a different map from the paper's family: its fixed point is not
    # the paper's law (that is the paper family's, tested below).
    pop = np.asarray(run_n6.population)
    fit = theory.effective_n(pop)
    # The paper's n = 1/4; a solver stuck on the N = 4 law would give 0.5.
    assert abs(fit.n - 0.5) > 50 * fit.n_err
    assert abs(fit.n - float(theory.paper_claim_n(6))) > 50 * fit.n_err
    assert 1.5 < fit.n < 3.0  # between the exact small-f exponent and the moment-matched n
    # Not a Gamma law: KS distance ~7x its noise floor 0.87/sqrt(M).
    assert fit.ks_distance > 5 * 0.87 / np.sqrt(pop.size)
    assert np.var(pop) == pytest.approx(float(theory.exact_variance(6, weight_exponent=2)), rel=0.03)


@pytest.mark.parametrize("which", ["run_n4", "run_n6"])
def test_lambda2_mean_factor_is_n_minus_1_over_3(which, request):
    run = request.getfixturevalue(which)
    N = 4 if which == "run_n4" else 6
    factors = np.asarray(run.mean_factor)[BURN_IN:]
    # Given a mean-1 population, the sweep mean has variance (N-1)(E λ^4 E f^2 - 1/9)/M
    # with E f^2 = 1 + 4/(5N - 14); sweeps use fresh draws, so they are independent.
    second_moment = 1.0 + float(theory.exact_variance(N, weight_exponent=2))
    sd = np.sqrt((N - 1) * (second_moment / 5 - 1 / 9) / M)
    assert abs(factors.mean() - (N - 1) / 3) < 5 * sd / np.sqrt(factors.size)
    assert factors.std(ddof=1) == pytest.approx(sd, rel=0.35)


@pytest.mark.parametrize("N", PAPER_N)
def test_paper_family_fixed_point_is_the_papers_law(N, paper_runs):
    pop = np.asarray(paper_runs[N].population)
    fit = theory.effective_n(pop)
    claim = float(theory.paper_claim_n(N))  # 1/(N − 2): 1 at N = 3 ... 1/6 at N = 8
    assert abs(fit.n - claim) < 4 * fit.n_err, fit
    assert fit.n_err < 0.01
    assert fit.ks_distance < KS_BOUND, (fit.ks_distance, KS_BOUND)
    # Shape and scale: Gamma(k, θ) with k = (N−1)/(N−2) and mean kθ = the population's mean.
    assert fit.scale * fit.shape == pytest.approx(pop.mean(), rel=1e-12)  # MLE property
    assert np.var(pop) / pop.mean() ** 2 == pytest.approx(float(theory.exact_variance(N)), rel=0.03)
    # Pooled samples (units of their sweep's mean) against the exact law, no fitted parameter.
    samples = np.asarray(paper_runs[N].samples)
    k = (N - 1) / (N - 2)
    assert stats.kstest(samples, "gamma", args=(k, 0.0, 1 / k)).statistic < 1.63 / np.sqrt(samples.size)


@pytest.mark.parametrize("N", PAPER_N)
def test_paper_family_keeps_the_mean(N, paper_runs):
    run = paper_runs[N]
    factors = np.asarray(run.mean_factor)
    # Nothing is renormalised: the population's mean is the product of the sweep factors.
    assert np.asarray(run.population).mean() == pytest.approx(np.prod(factors), rel=1e-10)
    # Given the old population, the new mean averages M iid members with mean factor 1 and
    # variance Var f/f̄² = (N−2)/(N−1) (a new member is a draw from the fixed point), so each
    # factor is 1 ± sd, independently across sweeps (fresh draws).
    sd = np.sqrt((N - 2) / (N - 1) / M)
    post = factors[BURN_IN:]
    assert abs(post.mean() - 1.0) < 4 * sd / np.sqrt(post.size)
    assert post.std(ddof=1) == pytest.approx(sd, rel=0.4)  # 30 factors: sample sd within ~13 %
    # The renormalised λ² variant's factor is (N − 1)/3: at N ≠ 4 it is many sd from 1.
    assert abs((N - 1) / 3 - 1) > 100 * sd or N == 4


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
    for bad in (0, 0.0, -2.0, np.inf, np.nan, "two", True, [1.0, 2.0]):
        with pytest.raises(ValueError, match="weight_exponent"):
            theory.population_dynamics(key, 4, 100, 10, 5, weight_exponent=bad)
    with pytest.raises(ValueError, match="integer"):
        theory.population_dynamics(key, 4.5)


def test_population_dynamics_both_families_at_n3():
    # N = 3 is allowed: the paper's family (weight λ) and the λ² variant (mean renormalised,
    # power-law tail); a non-integer weight runs too.
    key = jax.random.key(5)
    paper = theory.population_dynamics(key, 3, 2_000, 6, 2, record=10)
    variant = theory.population_dynamics(key, 3, 2_000, 6, 2, record=10, weight_exponent=2)
    odd = theory.population_dynamics(key, 3, 2_000, 6, 2, record=10, weight_exponent=1.5)
    assert paper.population.dtype == jnp.float64 and paper.samples.shape == (40,)
    assert np.asarray(variant.population).mean() == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(np.asarray(variant.mean_factor)[2:].mean(), 2 / 3, rtol=0.05)  # (N − 1)/(a + 1)
    np.testing.assert_allclose(np.asarray(odd.mean_factor)[2:].mean(), 2 / 2.5, rtol=0.05)
    np.testing.assert_allclose(np.asarray(paper.mean_factor).mean(), 1.0, rtol=0.05)
