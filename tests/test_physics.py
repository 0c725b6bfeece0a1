"""The contact law (``jamjax.physics``) against formulas and autodiff (reduced units unless
stated)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import jamjax
from jamjax.physics import law
from jamjax.physics.pairs import energy, forces_and_virial, pair_area, pair_energy, pair_force

pytestmark = pytest.mark.usefixtures("x64")

BOX = np.array([20.0, 20.0, 20.0])


def two_droplets(r, R1=1.2, R2=0.8, box=BOX):
    """Fractional positions of two droplets a distance r apart along x."""
    s = jnp.array([[0.3, 0.5, 0.5], [0.3, 0.5, 0.5]])
    s = s.at[1, 0].add(r / box[0])
    return s, jnp.array([R1, R2]), jnp.array([[0], [1]])


@pytest.mark.parametrize("alpha", [1.0, 1.25, 1.5])
@pytest.mark.parametrize("delta", [0.0, 0.01, 0.2, -0.1])
def test_two_droplets_force_and_energy_match_the_law(alpha, delta):
    R1, R2 = 1.2, 0.8
    rt = 2 * R1 * R2 / (R1 + R2)
    s, radii, pairs = two_droplets(R1 + R2 - delta, R1, R2)
    res = forces_and_virial(s, BOX, radii, alpha, pairs)
    f_expected = rt * (np.pi * delta / rt) ** alpha if delta > 0 else 0.0
    u_expected = rt**2 * np.pi**alpha * (delta / rt) ** (alpha + 1) / (alpha + 1) if delta > 0 else 0.0
    # force on droplet 0 points away from droplet 1 (repulsion along -x)
    np.testing.assert_allclose(res.force[0], [-f_expected, 0, 0], atol=1e-13)
    np.testing.assert_allclose(res.force[1], [f_expected, 0, 0], atol=1e-13)
    np.testing.assert_allclose(res.energy, u_expected, atol=1e-15)
    np.testing.assert_allclose(energy(s, BOX, radii, alpha, pairs), u_expected, atol=1e-15)
    assert int(res.n_contacts) == (1 if delta > 0 else 0)


def test_princen_is_a_harmonic_spring_in_physical_units():
    """alpha = 1: f = pi sigma delta, U = pi sigma delta^2 / 2, A = pi R~ delta."""
    units = jamjax.Units(length_um=1.0, sigma_N_per_m=9.8e-3)
    delta = 0.05
    rt = 0.96
    f_N = float(pair_force(delta, rt, 1.0)) * units.force_N
    assert f_N == pytest.approx(np.pi * 9.8e-3 * delta * 1e-6, rel=1e-12)
    U_J = float(pair_energy(delta, rt, 1.0)) * units.energy_J
    assert U_J == pytest.approx(np.pi * 9.8e-3 * (delta * 1e-6) ** 2 / 2, rel=1e-12)
    # Princen: f = (sigma / R~) A
    A = float(pair_area(delta, rt))
    assert float(pair_force(delta, rt, 1.0)) == pytest.approx(A / rt, rel=1e-12)
    # the generalised law f = sigma R~ (A / R~^2)^alpha
    for alpha in (1.25, 1.5):
        assert float(pair_force(delta, rt, alpha)) == pytest.approx(rt * (A / rt**2) ** alpha, rel=1e-12)


def random_overlapping(key, n=24, dim=3, phi=0.9):
    k1, k2 = jax.random.split(key)
    radii = jax.random.uniform(k1, (n,), minval=0.7, maxval=1.3)
    vol = jnp.sum(4 / 3 * jnp.pi * radii**3) if dim == 3 else jnp.sum(jnp.pi * radii**2)
    box = jnp.full(dim, (vol / phi) ** (1 / dim))
    s = jax.random.uniform(k2, (n, dim))
    i, j = np.triu_indices(n, 1)
    return s, box, radii, jnp.asarray(np.stack([i, j]))


@pytest.mark.parametrize("alpha", [1.0, 1.5])
@pytest.mark.parametrize("dim", [2, 3])
def test_force_is_minus_gradient_of_energy(key, alpha, dim):
    s, box, radii, pairs = random_overlapping(key, dim=dim)
    res = forces_and_virial(s, box, radii, alpha, pairs)
    assert int(res.n_contacts) > 5
    # d/ds_i = L * d/dr_i for a diagonal box
    grad_s = jax.grad(energy)(s, box, radii, alpha, pairs)
    np.testing.assert_allclose(res.force, -grad_s / box, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("alpha", [1.0, 1.25])
def test_virial_pressure_is_minus_dU_dV(key, alpha):
    s, box, radii, pairs = random_overlapping(key)
    res = forces_and_virial(s, box, radii, alpha, pairs)
    L0 = box[0]
    U_of_V = lambda V: energy(s, jnp.full(3, V ** (1 / 3)), radii, alpha, pairs)  # noqa: E731
    P_autodiff = -jax.grad(U_of_V)(L0**3)
    P_virial = jnp.sum(res.virial) / (3 * L0**3)
    assert float(P_virial) > 0
    np.testing.assert_allclose(P_virial, P_autodiff, rtol=1e-11)
    # per axis: W_aa = -dU/dln L_a (the orthorhombic box force)
    dU_dlnL = jax.grad(lambda lnL: energy(s, jnp.exp(lnL), radii, alpha, pairs))(jnp.log(box))
    np.testing.assert_allclose(res.virial, -dU_dlnL, rtol=1e-11)


def test_gradients_touching_and_separated_pairs():
    """check_grads in alpha and positions with one touching (delta = 0 exactly), one
    overlapping and one separated pair; all gradients finite."""
    box = BOX
    radii = jnp.array([1.0, 1.0, 1.0, 1.0])
    # 0-1 touch exactly, 1-2 overlap, 2-3 apart (in x-units of the box)
    x = jnp.array([2.0, 4.0, 5.9, 9.0]) / box[0]
    s = jnp.stack([x, jnp.full(4, 0.5), jnp.full(4, 0.5)], axis=1)
    i, j = np.triu_indices(4, 1)
    pairs = jnp.asarray(np.stack([i, j]))
    for alpha in (1.0, 1.25, 1.5):
        g_alpha = jax.grad(energy, argnums=3)(s, box, radii, alpha, pairs)
        g_pos = jax.grad(energy)(s, box, radii, alpha, pairs)
        assert np.isfinite(g_alpha) and np.all(np.isfinite(g_pos))
        # a first-order check is the right one at delta = 0 (the law has a kink in its
        # second derivative there for alpha = 1)
        check_grads(lambda a: energy(s, box, radii, a, pairs), (alpha,), order=1, modes=["fwd", "rev"])
        check_grads(lambda q: energy(q, box, radii, alpha, pairs), (s,), order=1, modes=["fwd", "rev"],
                    eps=1e-7)
    # smooth region (all pairs strictly overlapping or apart): second order too
    s2 = s.at[0, 0].add(0.1 / box[0])
    check_grads(lambda a, q: energy(q, box, radii, a, pairs), (1.3, s2), order=2, modes=["fwd", "rev"],
                eps=1e-6)
    # the force at exact touching is zero and its derivative in alpha is finite
    f = jax.grad(lambda a: pair_force(0.0, 1.0, a))(1.2)
    assert np.isfinite(f) and float(pair_force(0.0, 1.0, 1.2)) == 0.0


def test_coincident_centres_and_padding_are_finite():
    """Two droplets at the same point, and a padded list slot (index N), give finite values,
    forces and gradients."""
    s = jnp.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.1, 0.1, 0.1]])
    radii = jnp.array([1.0, 1.0, 1.0])
    pairs = jnp.array([[0, 0, 3], [1, 2, 3]])  # (0,1) coincide, (0,2) apart, a padded slot
    res = forces_and_virial(s, BOX, radii, 1.5, pairs)
    assert np.all(np.isfinite(res.force)) and np.isfinite(res.energy)
    assert float(res.energy) > 0
    g = jax.grad(energy, argnums=(0, 3))(s, BOX, radii, 1.5, pairs)
    assert all(np.all(np.isfinite(x)) for x in g)


def test_equal_radii_use_a_scalar_and_agree_with_per_droplet_radii(key):
    s, box, _, pairs = random_overlapping(key, n=16)
    e_scalar = energy(s, box, jnp.asarray(1.0), 1.25, pairs)
    e_array = energy(s, box, jnp.ones(16), 1.25, pairs)
    np.testing.assert_allclose(e_scalar, e_array, rtol=1e-14)
    jaxpr = str(jax.make_jaxpr(lambda s: energy(s, box, jnp.asarray(1.0), 1.25, pairs))(s))
    # no per-pair reduced radius 2 Ri Rj / (Ri + Rj) is formed for equal droplets
    assert jaxpr.count("gather") < str(jax.make_jaxpr(
        lambda s: energy(s, box, jnp.ones(16), 1.25, pairs))(s)).count("gather")


def test_the_law_is_one_function_for_numpy_and_jax():
    """``physics.law`` is plain arithmetic: the same numbers from NumPy floats and JAX arrays,
    and its special forms equal the general one (Princen's α = 1, the wall's half energy, the
    closed-form energy U = R̃² π^α (δ/R̃)^(α+1) / (α+1))."""
    delta = np.array([1e-6, 0.01, 0.2])
    rt = np.array([0.9, 1.0, 1.3])
    for alpha in (1.0, 1.25, 1.5):
        f_np = law.overlap_force(delta, rt, alpha)
        f_jax = np.asarray(law.overlap_force(jnp.asarray(delta), jnp.asarray(rt), alpha))
        np.testing.assert_allclose(f_jax, f_np, rtol=1e-15)
        u = law.overlap_energy(f_np, delta, alpha)
        np.testing.assert_allclose(u, rt**2 * np.pi**alpha * (delta / rt) ** (alpha + 1) / (alpha + 1),
                                   rtol=1e-13)
        np.testing.assert_allclose(law.wall_energy(f_np, delta, alpha), 0.5 * u, rtol=1e-15)
        # f = σ R̃ (A/R̃²)^α with A = π R̃ δ
        np.testing.assert_allclose(f_np, rt * (law.contact_area(delta, rt) / rt**2) ** alpha,
                                   rtol=1e-13)
    np.testing.assert_allclose(law.princen_force(delta), law.overlap_force(delta, rt, 1.0),
                               rtol=1e-15)
    assert law.sphere_volume(2.0, 3) == pytest.approx(4 / 3 * np.pi * 8)
    assert law.sphere_volume(2.0, 2) == pytest.approx(np.pi * 4)
    assert law.reduced_radius(1.0, 1.0) == 1.0 and law.reduced_radius(1.2, 0.8) == pytest.approx(0.96)
    # the box term of H = U + ΠV: −∂H/∂ln L = W − d Π V, zero exactly when P = Π
    W, V = 3.0, 10.0
    assert law.box_force(W, 3, law.virial_pressure(W, 3, V), V) == pytest.approx(0.0, abs=1e-15)


def test_the_law_compiles_in_numba_to_the_same_numbers():
    """The numba engine compiles ``physics.law``'s functions (``backends.kernels``): the same
    source, the same numbers."""
    from jamjax.backends import kernels as K

    for alpha in (1.0, 1.5):
        for delta, rt in ((1e-7, 0.95), (0.05, 1.0), (0.3, 1.2)):
            assert K._overlap_force(delta, rt, alpha) == law.overlap_force(delta, rt, alpha)
            assert K._wall_overlaps(0.3, 1.0, 9.5) == law.wall_overlaps(0.3, 1.0, 9.5)


# --------------------------------------------------------------------------- the soft sphere

SOFT = "soft_sphere"


@pytest.mark.parametrize("a", [2.0, 2.5, 3.2])
@pytest.mark.parametrize("delta", [0.0, 0.01, 0.3, -0.1])
def test_soft_sphere_two_droplets_match_the_formula(a, delta):
    """U = (ε/a)(1 − r/σ_ij)^a, f = −dU/dr = (ε/σ_ij)(1 − r/σ_ij)^(a−1), k = d²U/dr² =
    (a − 1)(ε/σ_ij²)(1 − r/σ_ij)^(a−2) for r < σ_ij = R_i + R_j (ε = 1), else 0; the engines'
    α is a − 1."""
    R1, R2 = 1.2, 0.8
    sig = R1 + R2
    r = sig - delta
    s, radii, pairs = two_droplets(r, R1, R2)
    res = forces_and_virial(s, BOX, radii, a - 1.0, pairs, law_name=SOFT)
    x = max(1.0 - r / sig, 0.0)
    u = x**a / a
    f = x ** (a - 1.0) / sig
    k = (a - 1.0) * x ** (a - 2.0) / sig**2 if delta > 0 else 0.0
    np.testing.assert_allclose(res.force[0], [-f, 0, 0], atol=1e-14)
    np.testing.assert_allclose(res.force[1], [f, 0, 0], atol=1e-14)
    np.testing.assert_allclose(res.energy, u, atol=1e-16)
    np.testing.assert_allclose(energy(s, BOX, radii, a - 1.0, pairs, SOFT), u, atol=1e-16)
    # the virial of one pair along x: W_xx = f r
    np.testing.assert_allclose(res.virial, [f * r, 0, 0], atol=1e-14)
    from jamjax.physics.pairs import pair_stiffness

    np.testing.assert_allclose(pair_stiffness(delta, sig, a - 1.0, SOFT), k, rtol=1e-12, atol=1e-16)
    if delta > 0:   # and against autodiff: k = −df/dr = d²U/dr²
        d2u = jax.grad(jax.grad(lambda rr: pair_energy(sig - rr, sig, a - 1.0, SOFT)))(r)
        np.testing.assert_allclose(d2u, k, rtol=1e-10)
    # in physical units: ε in joules, the force in ε/⟨R⟩, the pressure in ε/⟨R⟩³
    units = jamjax.Units.from_energy(2.0, 1e-15)
    assert units.energy_J == pytest.approx(1e-15, rel=1e-14)
    assert units.pressure_Pa == pytest.approx(1e-15 / (2e-6) ** 3, rel=1e-12)


@pytest.mark.parametrize("a", [2.0, 2.5])
def test_soft_sphere_force_virial_and_exponent_gradient_by_autodiff(key, a):
    """The soft sphere on a dense random state: F = −∇U, P_virial = −dU/dV, and dU/da finite
    and right (check_grads) — the exponent is differentiable like α."""
    s, box, radii, pairs = random_overlapping(key)
    alpha = a - 1.0
    res = forces_and_virial(s, box, radii, alpha, pairs, law_name=SOFT)
    assert int(res.n_contacts) > 5
    grad_s = jax.grad(energy)(s, box, radii, alpha, pairs, SOFT)
    np.testing.assert_allclose(res.force, -grad_s / box, rtol=1e-10, atol=1e-12)
    L0 = box[0]
    P_autodiff = -jax.grad(lambda V: energy(s, jnp.full(3, V ** (1 / 3)), radii, alpha, pairs,
                                            SOFT))(L0**3)
    np.testing.assert_allclose(jnp.sum(res.virial) / (3 * L0**3), P_autodiff, rtol=1e-11)
    check_grads(lambda q: energy(s, box, radii, q, pairs, SOFT), (alpha,), order=2,
                modes=["fwd", "rev"], eps=1e-6)


def test_soft_sphere_packing_from_positions_and_its_keywords():
    """``packing_from_positions(..., law="soft_sphere", exponent, epsilon)``: energy and forces
    scale with ε, the stress tensor is positive (compressive) and equals Σ r f / V; bad
    keywords are refused in one line."""
    pos = np.array([[5.0, 5.0, 5.0], [6.8, 5.0, 5.0], [5.0, 6.9, 5.0]])
    radii = np.array([1.0, 1.0, 1.0])
    p1 = jamjax.packing_from_positions(pos, radii, 20.0, law="soft_sphere", exponent=2.5)
    p3 = jamjax.packing_from_positions(pos, radii, 20.0, law="soft_sphere", exponent=2.5,
                                       epsilon=3.0)
    assert p1.law == SOFT and p1.alpha == 1.5 and p1.exponent == 2.5 and p1.contacts.n == 2
    expected = (0.2 / 2) ** 2.5 / 2.5 + (0.1 / 2) ** 2.5 / 2.5
    assert p1.energy == pytest.approx(expected, rel=1e-12)
    assert p3.energy == pytest.approx(3 * expected, rel=1e-12)
    np.testing.assert_allclose(p3.contacts.force, 3 * p1.contacts.force, rtol=1e-14)
    stress = jamjax.observables.stress_tensor(p3)
    assert stress[0, 0] == pytest.approx(3 * (0.2 / 2) ** 1.5 / 2 * 1.8 / 20**3, rel=1e-12)
    assert stress[1, 1] > 0 and abs(stress[0, 1]) < 1e-15
    for kw, word in (({"law": "hertz"}, "law"), ({"alpha": 1.5, "law": SOFT}, "alpha"),
                     ({"exponent": 1.0, "law": SOFT}, "exponent"), ({"exponent": 2.0}, "exponent"),
                     ({"epsilon": 2.0}, "epsilon")):
        with pytest.raises(ValueError, match=word):
            jamjax.packing_from_positions(pos, radii, 20.0, **kw)
