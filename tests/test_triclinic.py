"""A box that relaxes its shape (``state.box = "triclinic"``): the box matrix's geometry, pairs
and virial in a tilted box, the stress isotropic at convergence, a packing unstable to shear in
an isotropic box made stable by letting its shape relax, and the files that carry the matrix."""

import json

import gsd.hoomd
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax import io
from jamjax import mechanics as M
from jamjax.neighbors.tilted import check_range, tilted_pairs
from jamjax.physics import box as boxes
from jamjax.physics.pairs import energy, forces_and_virial, pair_geometry

pytestmark = pytest.mark.usefixtures("x64")

H3 = np.array([[6.0, 1.3, -0.8], [0.0, 5.5, 0.9], [0.0, 0.0, 6.4]])


def brute_pairs(s, H, cutoff):
    """Every pair within ``cutoff`` over all 27 (9) images, by brute force."""
    n, d = s.shape
    shifts = np.array(np.meshgrid(*[[-1, 0, 1]] * d)).reshape(d, -1).T
    out = []
    for i in range(n):
        for j in range(i + 1, n):
            ds = s[j] - s[i]
            r = np.min(np.linalg.norm((ds[None] + shifts) @ H.T, axis=1))
            if r <= cutoff:
                out.append((i, j))
    return np.array(out).reshape(-1, 2)


def test_box_geometry_widths_tilts_and_flip():
    """Perpendicular widths V/|face| (2D by hand: Ly, and Lx Ly/|b|); HOOMD's tilt factors and
    back; a flip keeps the lattice (every point moves by a lattice vector) and brings the tilts
    within half a side."""
    H2 = np.array([[4.0, 1.5], [0.0, 3.0]])
    np.testing.assert_allclose(boxes.perpendicular_widths(H2), [12.0 / np.hypot(1.5, 3.0), 3.0])
    np.testing.assert_allclose(boxes.from_hoomd(boxes.hoomd_box(H3), 3), H3)
    assert boxes.volume(H3) == pytest.approx(np.linalg.det(H3))
    H = np.array([[5.0, 3.1, -4.2], [0.0, 4.0, 2.9], [0.0, 0.0, 6.0]])
    Hf, Mi = boxes.flip(H)
    assert np.all(np.abs(Hf[np.triu_indices(3, 1)]) <= 0.5 * np.diag(Hf)[np.triu_indices(3, 1)[0]])
    s = np.random.default_rng(0).random((40, 3))
    lattice = np.linalg.solve(H, ((np.mod(s @ np.linalg.inv(Mi).T, 1) @ Hf.T) - s @ H.T).T)
    np.testing.assert_allclose(lattice, np.round(lattice), atol=1e-12)
    assert np.min(boxes.perpendicular_widths(Hf)) > np.min(boxes.perpendicular_widths(H))
    with pytest.raises(ValueError, match="upper-triangular"):
        boxes.check_box(H3.T, 3)


@pytest.mark.parametrize("dim", [2, 3])
def test_tilted_pairs_are_every_pair_in_range(dim):
    """The fractional search finds exactly the pairs a brute-force search over images finds,
    in (i, j) order; too tilted a box for the range is refused in one line."""
    rng = np.random.default_rng(dim)
    H = H3[:dim, :dim] if dim == 3 else np.array([[7.0, 2.6], [0.0, 6.5]])
    s = rng.random((150, dim))
    got = tilted_pairs(s, H, 1.9)
    np.testing.assert_array_equal(got, brute_pairs(s, H, 1.9))
    assert got.shape[0] > 50
    with pytest.raises(ValueError, match="perpendicular width"):
        check_range(np.array([[4.0, 3.9], [0.0, 4.0]]), 1.5)


def test_pairs_virial_and_forces_in_a_box_matrix():
    """JAX's pair geometry in a box matrix is the NumPy minimum image; the forces are −∂U/∂r;
    the virial tensor W is −∂U/∂T Tᵀ of a deformation H = T H_ref (so its trace is the
    orthogonal virial's, and the box force of ``minimize.problem`` is right)."""
    rng = np.random.default_rng(3)
    n = 60
    H = H3 * 0.62
    s = rng.random((n, 3))
    radii = 0.9 + 0.2 * rng.random(n)
    pairs = jnp.asarray(tilted_pairs(s, H, 2.2).T)
    g = pair_geometry(jnp.asarray(s), jnp.asarray(H), jnp.asarray(radii), pairs)
    ds = s[np.asarray(pairs[0])] - s[np.asarray(pairs[1])]
    np.testing.assert_allclose(np.asarray(g.dr), boxes.minimum_image(ds, H), atol=1e-13)
    res = forces_and_virial(jnp.asarray(s), jnp.asarray(H), jnp.asarray(radii), 1.5, pairs)
    assert res.virial.shape == (3, 3) and float(jnp.sum(g.delta > 0)) > 20

    def u_of_r(r):
        return energy(r @ jnp.linalg.inv(jnp.asarray(H)).T, jnp.asarray(H), jnp.asarray(radii),
                      1.5, pairs)
    np.testing.assert_allclose(res.force, -jax.grad(u_of_r)(jnp.asarray(s @ H.T)), atol=1e-12)

    def u_of_t(T):
        return energy(jnp.asarray(s), T @ jnp.asarray(H), jnp.asarray(radii), 1.5, pairs)
    dU_dT = jax.grad(u_of_t)(jnp.eye(3))
    np.testing.assert_allclose(res.virial, -dU_dT, atol=1e-12)
    np.testing.assert_allclose(res.virial, res.virial.T, atol=1e-12)


@pytest.fixture(scope="module")
def triclinic_jam():
    """64 bidisperse droplets jammed at 98 Pa (p̂ = 1e-2) with the box's shape relaxing."""
    with jax.enable_x64(True):
        scene = jamjax.Scene.preset("bidisperse").updated({
            "particles.n": 64, "state.pressure_Pa": 98.0, "state.box": "triclinic",
            "run.tolerance": 1e-10, "run.backend": "jax"})
        return jamjax.jam(scene, 1, progress=False)


def test_triclinic_stress_is_isotropic_at_convergence(triclinic_jam):
    """The shape relaxes: the box is tilted, the stress isotropic (every σ_ab/P − δ_ab below the
    tolerance, as the pressure residual says) and the forces balanced; the isotropic box's
    packing of the same seed keeps a deviatoric stress of a few per cent."""
    p = triclinic_jam
    assert p.converged and p.triclinic and p.box.shape == (3, 3)
    assert np.abs(p.box[np.triu_indices(3, 1)]).max() > 1e-3
    sigma = obs.stress_tensor(p)
    P = np.trace(sigma) / 3
    assert np.abs(sigma / P - np.eye(3)).max() < 1e-10
    assert P == pytest.approx(p.pressure_target, rel=1e-10)
    assert np.max(obs.net_force_residual(p)) < 1e-9
    iso = jamjax.jam(p.scene.updated({"state.box": "isotropic"}), 1, progress=False)
    assert obs.stress_anisotropy(iso) > 1e-3


def test_both_engines_jam_to_the_same_isotropic_stress(triclinic_jam):
    """The numba engine's jam of the same scene and seed: converged within a few steps of the
    JAX engine's, the same packing to 1e-9 (positions and box), its stress isotropic to the
    tolerance."""
    p = triclinic_jam
    q = jamjax.jam(p.scene.updated({"run.backend": "numba"}), 1, progress=False)
    assert q.backend == "numba" and q.converged and abs(q.steps - p.steps) < 20
    d = np.mod(q.fractional - p.fractional + 0.5, 1.0) - 0.5
    assert np.abs(d @ p.box.T).max() < 1e-9 and np.abs(q.box - p.box).max() < 1e-9
    sigma = obs.stress_tensor(q)
    assert np.abs(sigma / (np.trace(sigma) / 3) - np.eye(3)).max() < 1e-10


ENGINE_CASES = {   # overrides, a shear strain of the start's box (0: none), positions' tolerance
    "triclinic": ({"state.box": "triclinic"}, 0.0, 1e-9),
    "triclinic 2D": ({"state.box": "triclinic", "run.dimension": 2}, 0.0, 1e-9),
    # α ≠ 1: XLA's pow and libm's round differently, and FIRE amplifies it
    "triclinic alpha 1.5": ({"state.box": "triclinic", "material.alpha": 1.5}, 0.0, 1e-8),
    "sheared, fixed pressure": ({}, 0.15, 1e-9),
    "sheared, fixed volume": ({"state.pressure_Pa": None}, 0.15, 1e-9),
}


@pytest.mark.parametrize("case", list(ENGINE_CASES))
def test_the_same_600_step_trajectory_in_a_box_matrix(case):
    """600 FIRE steps of N = 128 from the dilute random start, compressing at p̂ = 1e-2 (or at
    fixed volume): the JAX engine and the numba engine's box-matrix kernels agree to 1e-9 on
    positions and box, with the shape relaxing (triclinic) or a sheared box held in shape."""
    from jamjax.backends.jax import JaxEngine
    from jamjax.backends.numba_tilted import TiltedNumbaEngine
    from jamjax.minimize.problem import Params
    from jamjax.protocols.schedule import dt_max
    from jamjax.protocols.setup import problem_of, setup

    over, gamma, tol = ENGINE_CASES[case]
    base = jamjax.Scene.preset("bidisperse")
    if over.get("state.pressure_Pa", 1) is None:
        base = jamjax.Scene.from_dict({**base.to_dict(), "state": {"volume_fraction": 0.75}})
        over = {}
    scene = base.updated({"particles.n": 128, "run.pairs": "cell_list", **over,
                          **({} if not base.state.fixed_pressure else
                             {"state.pressure_Pa": 100.0})})
    st = setup(scene, 0)
    box0 = boxes.with_shear(st.box0, gamma) if gamma else np.diag(st.box0)
    st = st._replace(box0=box0)
    problem = problem_of(scene, st)
    assert problem.tilted
    alpha = scene.material.force_exponent
    params = Params(np.full(1, 1e-2), np.full(1, alpha), np.full(1, 1e-30),
                    np.full(1, dt_max(alpha, 1e-2)), np.full(1, 10**8), st.radii, np.zeros(1),
                    np.ones(1))
    out = []
    for engine in (JaxEngine(problem), TiltedNumbaEngine(problem)):
        state = engine.run(engine.start(st.s0[None], box0[None], params.radii, params), 600)
        assert list(engine.report(state).steps) == [600]
        out.append(engine.positions(state))
    (s_j, b_j), (s_n, b_n) = out
    d = np.mod(s_n - s_j + 0.5, 1.0) - 0.5
    np.testing.assert_allclose(d[0] @ b_j[0].T, 0.0, atol=tol)
    np.testing.assert_allclose(b_n, b_j, atol=tol)
    moved = np.abs(np.mod(s_j[0] - st.s0 + 0.5, 1.0) - 0.5).max()
    assert moved > 1e-3
    if problem.box_dof == "triclinic":
        assert np.abs(b_j[0][np.triu_indices(scene.run.dimension, 1)]).max() > 1e-3
    elif problem.box_dof == "isotropic":    # the shape, and the strain, kept
        assert boxes.shear_strain(b_j[0]) == pytest.approx(gamma, rel=1e-12)
    else:
        np.testing.assert_array_equal(b_j[0], box0)


def test_unstable_packing_is_stable_after_the_triclinic_relaxation():
    """32 droplets jammed at p̂ = 1e-3 in an isotropic box: the Wallace tensor (C corrected for
    the stress) and C have a negative Mandel eigenvalue (a shear that unjams it: Dagois-Bohy et
    al., PRL 109, 095703, 2012). Relaxed from there with the box's shape free, none of either's
    eigenvalues is negative."""
    scene = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": 32, "state.pressure_Pa": 9.8, "run.tolerance": 1e-10, "run.backend": "jax"})
    p = jamjax.jam(scene, 0, progress=False)
    with pytest.warns(RuntimeWarning, match="negative eigenvalue"):
        C = M.elastic_constants(p)
    assert np.linalg.eigvalsh(M.mandel(C))[0] < -1e-3
    assert np.linalg.eigvalsh(M.mandel(M.wallace(C, obs.stress_tensor(p))))[0] < -1e-3
    ell = p.units.length_um
    q = jamjax.relax(scene.updated({"state.box": "triclinic"}), p.positions * ell, p.box * ell,
                     p.radii * ell, progress=False)
    assert q.converged and q.triclinic
    Cq = M.elastic_constants(q)
    assert np.linalg.eigvalsh(M.mandel(Cq))[0] > 1e-3
    assert np.linalg.eigvalsh(M.mandel(M.wallace(Cq, obs.stress_tensor(q))))[0] > 1e-3


def test_wallace_tensor_of_a_pressurised_fluid_has_no_shear_stiffness():
    """A fluid's energy depends on its volume only: E:C:E = K (tr E)² − p((tr E)² − tr E²), so
    C_xyxy = p/2 (jax-md's convention carries the pre-stress), while the Wallace tensor has
    W_xyxy = 0 and simple shear no slope."""
    p, K = 0.3, 2.0
    d = np.eye(3)
    C = ((K - p) * np.einsum("ij,kl->ijkl", d, d)
         + 0.5 * p * (np.einsum("ik,jl->ijkl", d, d) + np.einsum("il,jk->ijkl", d, d)))
    W = M.wallace(C, p * d)
    assert C[0, 1, 0, 1] == pytest.approx(p / 2)
    assert abs(W[0, 1, 0, 1]) < 1e-15 and M.simple_shear_modulus(C, p * d) == pytest.approx(0)
    np.testing.assert_allclose(W, K * np.einsum("ij,kl->ijkl", d, d), atol=1e-15)


def test_triclinic_files_carry_the_box_matrix(triclinic_jam, tmp_path):
    """contacts.npz holds the box matrix (µm), summary.json box_um as a matrix and HOOMD's box,
    the GSD frame HOOMD's tilt factors with positions about the box's centre, and read_results
    gives back the same packing."""
    p = triclinic_jam
    io.write_results(p, tmp_path)
    ell = p.units.length_um
    data = np.load(tmp_path / "contacts.npz")
    np.testing.assert_allclose(data["box"], p.box * ell)
    summary = json.loads((tmp_path / "summary.json").read_text())
    np.testing.assert_allclose(summary["box_um"], p.box * ell)
    np.testing.assert_allclose(summary["box_hoomd"], boxes.hoomd_box(p.box * ell))
    with gsd.hoomd.open(str(tmp_path / "packing.gsd")) as traj:
        frame = traj[0]
    np.testing.assert_allclose(boxes.from_hoomd(frame.configuration.box, 3), p.box * ell,
                               rtol=1e-6)
    s = boxes.fractional(frame.particles.position.astype(np.float64), p.box * ell) + 0.5
    assert np.all((s > -1e-6) & (s < 1 + 1e-6))
    np.testing.assert_allclose(np.mod(s, 1.0), p.fractional, atol=1e-5)
    q = io.read_results(tmp_path)
    assert q.triclinic and q.contacts.n == p.contacts.n
    np.testing.assert_allclose(q.box, p.box, rtol=1e-14)
    np.testing.assert_allclose(obs.stress_tensor(q), obs.stress_tensor(p), rtol=0,
                               atol=1e-10 * obs.pressure(p))


def test_microscope_sees_a_box_matrix_as_it_sees_the_same_orthogonal_box(triclinic_jam):
    """A packing given its box as a diagonal matrix is observed exactly as with side lengths
    through a volume inside the box (droplets, facets, forces, φ seen); the sheared packing is
    observed too; a volume that does not fit one periodic cell of a tilted box is refused in
    one line."""
    from jamjax import microscope

    p = jamjax.jam(triclinic_jam.scene.updated({"state.box": "isotropic", "particles.n": 300}),
                   2, progress=False)
    q = jamjax.packing_from_positions(p.positions, p.radii, np.diag(p.box), units=p.units)
    over = {"microscope.volume_um": [5.0, 6.0, 4.0], "microscope.origin_um": [3.0, 7.5, 1.0],
            "microscope.voxel_um": [0.05, 0.05, 0.05]}
    a, b = microscope.observe(p, "paper", over), microscope.observe(q, "paper", over)
    assert a.n_droplets_seen == b.n_droplets_seen > 10 and a.n_forces_seen == b.n_forces_seen > 5
    np.testing.assert_allclose(np.sort(a.force_N), np.sort(b.force_N), rtol=1e-12)
    assert a.phi_seen == pytest.approx(b.phi_seen, rel=1e-12)
    sheared = jamjax.aqs.shear(p, [0.1], keep=[0.1], predict=False, progress=False).packings[0.1]
    o = microscope.observe(sheared, "paper", over)
    assert o.n_droplets_seen > 10 and o.n_forces_seen > 5
    with pytest.raises(jamjax.SceneError, match="one periodic cell") as err:
        microscope.observe(triclinic_jam, "ideal")
    assert "\n" not in str(err.value)
