"""Mechanics (``jamjax.mechanics``): the Hessian, modes, elastic constants and moduli against
analytic values (a compressed FCC crystal), finite strains of a relaxed disordered packing,
jax-md's ``elasticity.athermal_moduli``, and finite differences in the law's exponent."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax import mechanics as M
from jamjax.physics import law
from jamjax.physics.pairs import pair_energy

pytestmark = pytest.mark.usefixtures("x64")

LAWS = [("soft_sphere", {"law": "soft_sphere", "exponent": 2.0}),
        ("hertz", {"law": "soft_sphere", "exponent": 2.5}),
        ("princen", {"alpha": 1.0}),
        ("princen_1.5", {"alpha": 1.5})]


def fcc(m, a):
    basis = np.array([[0, 0, 0], [0, 0.5, 0.5], [0.5, 0, 0.5], [0.5, 0.5, 0]])
    cells = np.array([[i, j, k] for i in range(m) for j in range(m) for k in range(m)])
    return (cells[:, None, :] + basis[None]).reshape(-1, 3) * a


@pytest.mark.parametrize("name,kw", LAWS, ids=[n for n, _ in LAWS])
@pytest.mark.parametrize("method", ["dense", "sparse"])
def test_fcc_moduli_match_the_analytic_values(name, kw, method):
    """A compressed FCC crystal (every site a centre of inversion: no non-affine relaxation):
    with 12 bonds of length r = a/√2, force f and stiffness k per site of volume a³/4,
    C_xxxx = (2/a)(k − f/r), C_xxyy = (1/a)(k + f/r), C_xyxy = (1/a)(k − f/r), B = 4k/(3a),
    and the isotropic average G = (C_xxxx − C_xxyy + 3 C_xyxy)/5; cubic symmetry zeros the rest.
    Derived by hand from C = (1/V) Σ [(k − f/r) r² nnnn + f r n_j n_l δ_ik ...]: not from the
    code's formula. The Hessian has exactly the 3 translations as zero modes."""
    m, a, R = 3, 2.0 * np.sqrt(2.0) * 0.98, 1.0
    p = jamjax.packing_from_positions(fcc(m, a), R, m * a, **kw)
    r = a / np.sqrt(2.0)
    assert p.contacts.n == 6 * p.n and np.allclose(p.contacts.distance, r)
    f = p.contacts.force[0]
    k = law.overlap_stiffness(f, 2 * R - r, p.alpha)
    C = M.elastic_constants(p, method=method)
    expected = {(0, 0, 0, 0): 2 / a * (k - f / r), (0, 0, 1, 1): (k + f / r) / a,
                (0, 1, 0, 1): (k - f / r) / a}
    for (i, j, kk, l), v in expected.items():
        np.testing.assert_allclose(C[i, j, kk, l], v, rtol=1e-12)
    np.testing.assert_allclose([C[1, 1, 1, 1], C[2, 2, 2, 2]], expected[(0, 0, 0, 0)], rtol=1e-12)
    np.testing.assert_allclose([C[1, 1, 2, 2], C[0, 0, 2, 2]], expected[(0, 0, 1, 1)], rtol=1e-12)
    np.testing.assert_allclose([C[1, 2, 1, 2], C[0, 2, 0, 2]], expected[(0, 1, 0, 1)], rtol=1e-12)
    assert abs(C[0, 0, 0, 1]) < 1e-12 * abs(C[0, 0, 0, 0])
    iso = M.isotropic_moduli(C)
    np.testing.assert_allclose(iso.bulk, 4 * k / (3 * a), rtol=1e-12)
    cxxxx, cxxyy, cxyxy = expected.values()
    np.testing.assert_allclose(iso.shear, (cxxxx - cxxyy + 3 * cxyxy) / 5, rtol=1e-12)
    md = M.modes(p, method=method, k=20 if method == "sparse" else None)
    assert md.n_zero_modes == 0 and md.n_rattlers == 0
    assert np.all(np.abs(md.eigenvalues[:3]) < 1e-10) and md.eigenvalues[3] > 1e-3


def test_hessian_blocks_are_the_law_stiffness():
    """Two droplets: the pair block is K = k n nᵀ − (f/r)(I − n nᵀ) with k = df/dδ, and the
    dense and sparse Hessians are the same matrix."""
    p = jamjax.packing_from_positions([[5.0, 5.0, 5.0], [6.6, 6.2, 5.0]], [1.0, 1.3], 20.0,
                                      law="soft_sphere", exponent=2.5)
    b = p.contacts.branch[0]
    r = np.linalg.norm(b)
    n = b / r
    f = p.contacts.force[0]
    k = law.overlap_stiffness(f, p.contacts.overlap[0], p.alpha)
    K = k * np.outer(n, n) - f / r * (np.eye(3) - np.outer(n, n))
    H = M.hessian(p, sparse=False)
    np.testing.assert_allclose(H[3:, 3:], K, rtol=1e-12)
    np.testing.assert_allclose(H[:3, 3:], -K, rtol=1e-12)
    np.testing.assert_allclose(M.hessian(p, sparse=True).toarray(), H, rtol=0, atol=0)


@pytest.fixture(scope="module")
def disordered():
    """A small jammed harmonic soft-sphere packing (N = 64, 3D, p̂ = 1e-2) to 1e-12."""
    with jax.enable_x64(True):
        scene = jamjax.load_scene("bidisperse", {
            "particles.n": 64, "material.law": "soft_sphere", "state.pressure_Pa": 98.0,
            "run.tolerance": 1e-12})
        p = jamjax.jam(scene)
    assert p.converged
    return p


def _network_energy(p):
    """U(u, F) of the network with displacements u (n, d) and deformation F: r_c = F(b_c +
    u_j − u_i), from ``physics.pairs.pair_energy`` directly (not ``mechanics``)."""
    net = M.network(p)
    c = p.contacts
    keep = ~obs.rattlers(p)
    sel = keep[c.i] & keep[c.j]
    b = jnp.asarray(c.branch[sel])
    contact = jnp.asarray(p.radii[c.i[sel]] + p.radii[c.j[sel]])
    i, j = net.i, net.j

    def U(u, F):
        r = (b + u[j] - u[i]) @ F.T
        dist = jnp.sqrt(jnp.sum(r * r, axis=1))
        return jnp.sum(pair_energy(contact - dist, contact, p.alpha, p.law))
    return U, net.n


def test_C_equals_finite_strain_stress_differences(disordered):
    """Strain the relaxed packing by ±h ε for six symmetric ε, re-relax it exactly (Newton on the
    autodiff Hessian of U), and differentiate the stress (1/V₀) ∂U/∂γ by central differences:
    equal to C_ijkl ε_ij ε_kl to rtol 1e-5."""
    p = disordered
    C = M.elastic_constants(p)
    U, n = _network_energy(p)
    d = p.dim
    grad_u = jax.jit(jax.grad(U, argnums=0))
    hess_u = jax.jit(jax.hessian(U, argnums=0))
    T = np.tile(np.eye(d), (n, 1)) / np.sqrt(n)

    def relaxed(F):
        u = jnp.zeros((n, d))
        for _ in range(30):
            g = np.asarray(grad_u(u, F)).ravel()
            if np.max(np.abs(g)) < 1e-15:
                break
            H = np.asarray(hess_u(u, F)).reshape(n * d, n * d) + T @ T.T
            u = u - jnp.asarray(np.linalg.solve(H, g).reshape(n, d))
        assert np.max(np.abs(np.asarray(grad_u(u, F)))) < 1e-13
        return u

    rng = np.random.default_rng(0)
    strains = [np.diag([1.0, 0, 0]), np.eye(3) / 3, np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]]) / 2]
    for _ in range(3):
        e = rng.normal(size=(3, 3))
        strains.append((e + e.T) / 2)
    h = 1e-6
    V0 = p.volume
    for e in strains:
        e = jnp.asarray(e)

        def stress(gamma):
            F = jnp.eye(d) + gamma * e
            u = relaxed(F)
            return float(jax.grad(lambda g: U(u, jnp.eye(d) + g * e))(gamma)) / V0

        fd = (stress(h) - stress(-h)) / (2 * h)
        np.testing.assert_allclose(fd, np.einsum("ijkl,ij,kl->", C, e, e), rtol=1e-5)


def test_C_has_major_and_minor_symmetries_and_matches_jax_md(disordered):
    """C_ijkl = C_jikl = C_ijlk = C_klij to rounding, and equal to jax-md's
    ``elasticity.athermal_moduli`` (autodiff of an energy of fractional positions and a box
    perturbation, CG on the tethered Hessian) on the rattler-free packing to rtol 1e-6."""
    from jax_md import elasticity

    p = disordered
    C = M.elastic_constants(p)
    scale = np.abs(C).max()
    assert np.abs(C - C.transpose(1, 0, 2, 3)).max() < 1e-13 * scale
    assert np.abs(C - C.transpose(0, 1, 3, 2)).max() < 1e-13 * scale
    assert np.abs(C - C.transpose(2, 3, 0, 1)).max() < 1e-12 * scale
    keep = ~obs.rattlers(p)
    c = p.contacts
    sel = keep[c.i] & keep[c.j]
    index = np.cumsum(keep) - 1
    i, j = index[c.i[sel]], index[c.j[sel]]
    s0 = jnp.asarray(p.positions[keep] / p.box)
    box = jnp.asarray(p.box)
    contact = jnp.asarray(p.radii[c.i[sel]] + p.radii[c.j[sel]])

    def energy_fn(s, perturbation=None):
        ds = s[i] - s[j]
        dr = (ds - jnp.round(ds)) * box
        if perturbation is not None:
            dr = dr @ perturbation.T
        dist = jnp.sqrt(jnp.sum(dr * dr, axis=1))
        return jnp.sum(pair_energy(contact - dist, contact, p.alpha, p.law))

    C_md = elasticity.athermal_moduli(energy_fn, cg_tol=1e-10)(s0, jnp.diag(box))
    np.testing.assert_allclose(C, np.asarray(C_md), rtol=1e-6, atol=1e-9 * scale)
    iso = elasticity.extract_isotropic_moduli(C_md)
    mine = M.isotropic_moduli(C)
    np.testing.assert_allclose([mine.bulk, mine.shear], [float(iso["B"]), float(iso["G"])],
                               rtol=1e-6)


def test_modes_dense_and_krylov_agree_and_the_network_is_rigid(disordered):
    """All modes (dense) and the lowest 12 by shift-invert Lanczos: the same eigenvalues; a
    jammed packing has no zero mode beyond the 3 translations; ω* lies inside the spectrum."""
    p = disordered
    full = M.modes(p, method="dense")
    low = M.modes(p, method="sparse", k=12)
    assert full.complete and not low.complete
    assert full.n_zero_modes == 0 and low.n_zero_modes == 0
    assert full.eigenvalues.size == full.n_dof == 3 * (p.n - full.n_rattlers)
    np.testing.assert_allclose(low.eigenvalues[3:], full.eigenvalues[3:12], rtol=1e-8)
    w = full.frequencies
    w_star = M.onset_frequency(w)
    assert w.min() < w_star < w.max()
    centres, D = M.density_of_states(w)
    assert np.trapezoid(D, centres) == pytest.approx(1.0, rel=0.2)


def test_dG_dalpha_and_dB_dalpha_match_finite_differences(disordered):
    """dB/da and dG/da of the soft sphere by implicit differentiation through the jammed state
    (the box responds at fixed pressure) against central differences of packings re-relaxed at
    a ± 1e-4 (rtol 2e-3: the re-relaxations' tolerance and O(h²))."""
    p = disordered
    g = M.moduli_and_gradients(p)
    base = M.isotropic_moduli(M.elastic_constants(p))
    assert g.bulk == pytest.approx(base.bulk, rel=1e-10)
    assert g.shear == pytest.approx(base.shear, rel=1e-10)
    h = 1e-4
    values = []
    for sign in (1, -1):
        scene = p.scene.updated({"material.exponent": p.exponent + sign * h})
        ell = p.units.length_um
        q = jamjax.relax(scene, p.positions * ell, p.box * ell, p.radii * ell)
        assert q.converged and q.contacts.n == p.contacts.n
        values.append(M.isotropic_moduli(M.elastic_constants(q)))
    dB = (values[0].bulk - values[1].bulk) / (2 * h)
    dG = (values[0].shear - values[1].shear) / (2 * h)
    assert g.dbulk_dalpha == pytest.approx(dB, rel=2e-3)
    assert g.dshear_dalpha == pytest.approx(dG, rel=2e-3)


def test_princen_only_tools_refuse_a_soft_sphere_packing(disordered):
    """The microscope (forces from facet areas by Princen's law) and fit-alpha refuse the soft
    sphere in one line naming the law."""
    with pytest.raises(jamjax.SceneError, match="soft_sphere"):
        jamjax.observe(disordered)
    from jamjax.inference import fit_alpha

    with pytest.raises(jamjax.SceneError, match="material.law"):
        fit_alpha(None, disordered.scene)


def test_an_unstable_lattice_is_flagged():
    """A compressed 6 × 6 square lattice of discs (harmonic) is not a minimum: its rows slide.
    ``modes`` counts 10 zero-or-negative modes beyond the 2 translations, and
    ``elastic_constants`` warns that C has a negative eigenvalue: C_xyxy = −f/(2a), the
    compressed bonds' (f/r)(I − n nᵀ) term alone, no bond resisting shear (by hand, as for FCC)."""
    m, a = 6, 1.96
    pos = np.array([[i, j] for i in range(m) for j in range(m)], float) * a
    p = jamjax.packing_from_positions(pos, 1.0, m * a, law="soft_sphere")
    md = M.modes(p)
    assert md.n_zero_modes == 10 and md.eigenvalues[0] < 0
    with pytest.warns(RuntimeWarning, match="negative eigenvalue"):
        C = M.elastic_constants(p)
    f = p.contacts.force[0]
    np.testing.assert_allclose(C[0, 1, 0, 1], -f / (2 * a), rtol=1e-12)
