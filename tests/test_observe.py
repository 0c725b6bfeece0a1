"""The microscope (``jamjax.observe``, ``jamjax observe``): the ideal instrument sees the packing's
own contacts exactly; the paper's sees a sub-volume, cuts droplets and facets at its edges,
misses facets below its detection limit — and that limit raises the fitted n."""

import json
import math

import numpy as np
import pytest

import jamjax
from jamjax import microscope as mic
from jamjax import observables as obs
from jamjax.apps.cli import main
from jamjax.physics.units import Units

# The experiment's size distribution at 125 Pa, N = 300: a box of ≈ 47 µm, so the paper's
# 76.3 × 76.3 × 23.6 µm volume is the whole box along x and y and a slab along z.
SCENE = ["experiment", "--set", "particles.n=300"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("observe") / "exp"
    assert main(["jam", *SCENE, "--out", str(out), "--quiet"]) == 0
    return out, jamjax.io.read_results(out)


@pytest.fixture(scope="module")
def packing(run):
    return run[1]


def exact(**more):
    """The paper's microscope with its errors off."""
    return {"area_error": 0.0, "radius_error_um": 0.0, **more}


def test_read_results_gives_back_the_packing(run):
    out, p = run
    summary = json.loads((out / "summary.json").read_text())
    assert p.n == 300 and p.converged
    assert p.contacts.n == summary["n_contacts"]
    assert obs.volume_fraction(p) == pytest.approx(summary["phi"], rel=1e-12)
    assert obs.pressure(p) == pytest.approx(summary["pressure_reduced"], rel=1e-9)


def test_ideal_sees_the_packings_own_contacts_exactly(packing):
    p = packing
    o = jamjax.observe(p, "ideal")
    fb = np.flatnonzero(obs.force_bearing(p))
    np.testing.assert_array_equal(o.contacts, fb)
    np.testing.assert_allclose(o.force_N, p.contacts.force[fb] * p.units.force_N, rtol=1e-12)
    np.testing.assert_allclose(o.area_um2, p.contacts.area[fb] * p.units.length_um**2, rtol=1e-12)
    fit = obs.fit_force_distribution(p)
    assert o.fit.n == pytest.approx(fit.n, rel=1e-10)
    assert o.fit.n_samples == fit.n_samples
    assert o.n_droplets_seen == p.n
    assert o.phi_seen == pytest.approx(obs.volume_fraction(p), rel=1e-12)
    # the union of the spheres on the voxel grid: a little below Σv/V (overlaps counted once)
    assert 0.97 * o.phi_seen < o.phi_seen_union < o.phi_seen


def test_a_volume_larger_than_the_box_is_the_whole_box_along_that_axis(packing):
    p = packing
    ell = p.units.length_um
    o = mic.observe(p, "paper", exact(detection_limit_voxels=0.0))
    assert o.window.cut == (False, False, True)          # 76.3 µm > box ≈ 47 µm along x, y
    np.testing.assert_allclose(o.window.width[:2], p.box[:2] * ell)
    z = np.mod(p.positions[:, 2] * ell, p.box[2] * ell)
    np.testing.assert_array_equal(o.droplets, z < 23.6)
    # larger than the box on every axis: every droplet and every contact, as ideal sees them
    # (forces by Princen's formula = the true ones at α = 1)
    big = mic.observe(p, "paper", exact(detection_limit_voxels=0.0, volume_um=[1e4, 1e4, 1e4],
                                        force_bearing_only=True))
    ideal = mic.observe(p, "ideal")
    assert big.window.cut == (False, False, False)
    np.testing.assert_array_equal(big.contacts, ideal.contacts)
    np.testing.assert_allclose(big.force_N, ideal.force_N, rtol=1e-12)


def test_detection_limit_zero_is_ideal(packing):
    p = packing
    ideal = mic.observe(p, "ideal")
    zero = mic.observe(p, "paper", exact(detection_limit_voxels=0.0, volume_um=[math.inf] * 3,
                                         cut_facets=False, forces="true", force_bearing_only=True))
    np.testing.assert_array_equal(zero.contacts, ideal.contacts)
    np.testing.assert_allclose(zero.force_N, ideal.force_N, rtol=1e-12)
    assert zero.fit.n == pytest.approx(ideal.fit.n, rel=1e-12)
    # with the paper's errors on, a zero limit keeps every facet in the volume but those whose
    # noisy area came out <= 0 (the smallest: rattlers' contacts)
    noisy = mic.observe(p, "paper", {"detection_limit_voxels": 0.0})
    assert 0.97 * noisy.n_candidates <= noisy.n_forces_seen < noisy.n_candidates


def test_seen_contacts_is_observes_selection(packing):
    for m in ("paper", "ideal"):
        np.testing.assert_array_equal(mic.seen_contacts(packing, m),
                                      mic.observe(packing, m).contacts)


def test_n_rises_with_the_detection_limit(packing):
    limits = [0.0, 1.0, 2.0, 4.0, 8.0]
    seen = [mic.observe(packing, "paper", {"detection_limit_voxels": v}) for v in limits]
    n = [o.fit.n for o in seen]
    counts = [o.n_forces_seen for o in seen]
    assert all(b > a for a, b in zip(n, n[1:])), n
    assert all(b < a for a, b in zip(counts, counts[1:])), counts
    # the rise is large: dropping the smallest facets is what the experiment's n = 0.9 may owe
    assert n[-1] - n[0] > 5 * seen[0].fit.n_err


def _three_droplets(**micro):
    """A (1 µm units) and B touch inside a 20 µm cube volume at the box's corner; C touches B
    from outside the volume (its centre at x = 20.5 µm)."""
    pos = np.array([[10.0, 10.0, 10.0], [13.9, 10.0, 10.0], [20.5, 10.0, 10.0]])
    radii = np.array([2.0, 2.0, 5.0])
    p = jamjax.packing_from_positions(pos, radii, 60.0, units=Units(1.0, 9.8e-3))
    m = {"volume_um": [20.0, 20.0, 20.0], "detection_limit_voxels": 0.0, **exact(), **micro}
    return p, mic.observe(p, "paper", m)


def test_a_droplet_cut_by_the_edge_and_its_facet_are_not_seen():
    p, o = _three_droplets()
    assert p.contacts.n == 2
    np.testing.assert_array_equal(o.droplets, [True, True, False])
    assert o.n_droplets_seen == 2 and o.n_forces_seen == 1
    ab = int(np.flatnonzero((p.contacts.i == 0) & (p.contacts.j == 1))[0])
    assert o.contacts.tolist() == [ab]
    # Princen on exact values: f = σ A / R̃ = π σ δ
    assert o.force_N[0] == pytest.approx(math.pi * 9.8e-3 * 0.1e-6, rel=1e-12)
    assert o.forces_per_droplet == pytest.approx(1.0)


def test_a_facet_crossing_the_edge_is_measured_by_its_inside_part():
    # the A–B facet lies at x = 11.95, its disc (normal along x) spans y, z = 10 ± a; a volume
    # whose top face is at z = 10 + t·a sees the part of the disc below it
    p, whole = _three_droplets()
    a = math.sqrt(whole.true_area_um2[0] / math.pi)
    for t in (-0.5, 0.0, 0.4):
        # move the volume up so that the droplets' centres stay inside and the face cuts the disc
        _, o = _three_droplets(volume_um=[20.0, 20.0, 10.0 + 1e-9 + t * a],
                                origin_um=[0.0, 0.0, 0.0])
        if t < 0:                           # the centres are outside: nothing is seen
            assert o.n_forces_seen == 0
            continue
        expected = 1.0 - (math.acos(t) - t * math.sqrt(1 - t * t)) / math.pi
        assert o.area_um2[0] / whole.true_area_um2[0] == pytest.approx(expected, rel=1e-6)


def test_the_visible_fraction_of_a_disc_by_quadrature():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (400_000, 2))
    disc = pts[np.hypot(*pts.T) < 1]
    for t in (-0.7, -0.2, 0.0, 0.3, 0.9):
        # fraction of the unit disc with y < t, i.e. inside a face at distance t above its centre
        assert float(mic._inside_fraction(np, np.array([t]))[0]) == pytest.approx(
            np.mean(disc[:, 1] < t), abs=3e-3)


def test_phi_seen_of_one_sphere_inside_the_volume():
    p = jamjax.packing_from_positions([[10.0, 10.0, 10.0]], [3.0], 40.0, units=Units(1.0, 9.8e-3))
    o = mic.observe(p, "paper", {"volume_um": [20.0, 20.0, 20.0]})
    assert o.phi_seen == pytest.approx(4 / 3 * math.pi * 27 / 8000, rel=0.01)   # the voxel grid
    assert o.phi_seen_union == o.phi_seen


def test_least_squares_fit_recovers_a_gamma_law():
    x = np.random.default_rng(2).gamma(1.9, 1 / 1.9, 20_000)     # n = 0.9
    n, err = mic.lsq_fit(x, 20, 4.0)
    assert abs(n - 0.9) < max(4 * err, 0.03), (n, err)
    assert 0 < err < 0.1


def test_measurement_errors_are_reproducible_and_of_the_stated_size(packing):
    a = mic.observe(packing, "paper", {"detection_limit_voxels": 0.0, "radius_error_um": 0.0})
    b = mic.observe(packing, "paper", {"detection_limit_voxels": 0.0, "radius_error_um": 0.0})
    np.testing.assert_array_equal(a.area_um2, b.area_um2)
    # the voxel grid's error, from the model's own sd: standardised residuals are N(0, 1)
    e = mic.observe(packing, "paper", exact(detection_limit_voxels=0.0))
    both, ia, ie = np.intersect1d(a.contacts, e.contacts, return_indices=True)
    assert both.size > 0.95 * e.contacts.size     # only facets measured below 0 area are lost
    ell = packing.units.length_um
    c = packing.contacts
    normal = c.branch[both] / c.distance[both, None]
    voxel = np.array(mic.MICROSCOPES["paper"].voxel_um)
    sd = mic.area_sd(np, e.area_um2[ie], c.area[both] * ell**2, normal, voxel,
                     mic.MICROSCOPES["paper"])
    z = (a.area_um2[ia] - e.area_um2[ie]) / sd
    z = z[e.area_um2[ie] > 3 * sd]                 # away from the clip at zero area
    assert abs(np.mean(z)) < 4 / math.sqrt(z.size)
    assert np.std(z) == pytest.approx(1.0, abs=0.1)


@pytest.mark.parametrize("overrides, needle", [
    ({"voxel_um": [0.3, -0.3, 0.37]}, "microscope.voxel_um[1] = -0.3"),
    ({"volume_um": [76.3, 0.0, 23.6]}, "microscope.volume_um[1] = 0.0"),
    ({"volume_um": [1.0]}, "microscope.volume_um"),
    ({"detection_limit_voxels": float("nan")}, "microscope.detection_limit_voxels"),
    ({"forces": "apparent"}, "microscope.forces = 'apparent'"),
    ({"lsq_bins": 1}, "microscope.lsq_bins = 1"),
    ({"lens": "oil"}, "microscope.lens: unknown key"),
    ({"area_relative_error": 2.0}, "microscope.area_relative_error = 2.0"),
    ({"cut_facets": "yes"}, "microscope.cut_facets = 'yes'"),
])
def test_bad_microscope_settings_are_refused_in_one_line(overrides, needle):
    with pytest.raises(jamjax.SceneError) as err:
        mic.load_microscope("paper", overrides)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_observe_command_writes_its_files_and_ideal_matches_the_summary(run, tmp_path, capsys):
    out, _ = run
    assert main(["observe", str(out), "--out", str(tmp_path / "obs")]) == 0
    names = {q.name for q in (tmp_path / "obs").iterdir()}
    assert {"observed.json", "observed.npz", "pf_observed.png", "slice.png"} <= names
    seen = json.loads((tmp_path / "obs" / "observed.json").read_text())
    for key in ("n_droplets_seen", "n_forces_seen", "forces_per_droplet", "fit_n", "fit_n_err",
                "fit_n_lsq", "fit_n_lsq_err", "phi_seen", "microscope"):
        assert key in seen
    table = np.load(tmp_path / "obs" / "observed.npz")
    assert table["force"].size == seen["n_forces_seen"]
    np.testing.assert_allclose(table["force"], 9.8e-3 * table["area"] / table["reduced_radius"]
                               * 1e-6, rtol=1e-12)
    assert main(["observe", str(out), "--out", str(tmp_path / "ideal"), "--microscope",
                 "ideal"]) == 0
    ideal = json.loads((tmp_path / "ideal" / "observed.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert ideal["fit_n"] == pytest.approx(summary["fit_n"], rel=1e-9)
    assert ideal["n_forces_seen"] == summary["fit_n_forces"]
    capsys.readouterr()
    assert main(["observe", str(out), "--out", str(tmp_path / "bad"), "--set",
                 "microscope.voxel_um=[0.3, 0.3]", "--set", "state.pressure_Pa=1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "jamjax: error:" in err


# --------------------------------------------------------------------------- inference through it


@pytest.fixture(scope="module")
def through(tmp_path_factory):
    """Two replicas of the experiment's emulsion (N = 200, box ≈ 40 µm) seen through a slab
    15 µm thick (cut along z), and 'observed' data at α = 1.1 from two other seeds."""
    from jamjax import inference

    m = mic.load_microscope("paper", {"volume_um": [math.inf, math.inf, 15.0]})
    scene = jamjax.Scene.preset("experiment").updated({"particles.n": 200, "run.tolerance": 1e-10})
    data = [mic.observe(p, m) for p in jamjax.ensemble(scene.updated({"material.alpha": 1.1}),
                                                         [50, 51])]
    observed = inference.Observed(*(np.concatenate([getattr(o, k) for o in data])
                                    for k in ("force_N", "area_um2", "reduced_radius_um")), 2)
    return m, scene, observed, jamjax.ensemble(scene, [0, 1])


@pytest.mark.parametrize("alpha", [1.0, 1.3])
def test_loss_gradient_through_the_microscope_matches_finite_differences(through, alpha):
    from jamjax import inference

    m, scene, observed, ens = through
    scene = scene.updated({"material.alpha": alpha})
    if alpha != 1.0:
        ens = jamjax.relax_ensemble(scene, ens.packings)
    prob = inference._make_problem(observed, "areas", 9.8e-3, m)
    assert prob.microscope is m
    # the facets seen at α are held fixed for the differences (the selection is a stop-gradient)
    picks = []
    for p in ens:
        o = mic.observe(p, m)
        assert 0 < o.n_forces_seen < obs.force_bearing(p).sum()     # the slab cuts
        picks.append(np.stack([p.contacts.i[o.contacts], p.contacts.j[o.contacts]]))
    value, grad, residual = inference.loss_and_grad(ens.packings, prob, selections=picks)
    assert residual < 1e-8
    h = 1e-4
    losses = [inference.alpha_loss(jamjax.relax_ensemble(scene.updated({"material.alpha": a}),
                                                         ens.packings).packings, prob, picks)
              for a in (alpha + h, alpha - h)]
    fd = (losses[0] - losses[1]) / (2 * h)
    assert grad == pytest.approx(fd, rel=5e-3)
    assert value == pytest.approx(inference.alpha_loss(ens.packings, prob, picks), rel=1e-12)


def test_pressure_gradient_through_the_microscope_matches_finite_differences(through):
    """dL/d ln Π from the same implicit solve (∂_Π ∇H = ∇V), against relaxations at Π e^{±h}."""
    from jamjax import inference

    m, scene, observed, ens = through
    prob = inference._make_problem(observed, "areas", 9.8e-3, m)
    picks = []
    for p in ens:
        o = mic.observe(p, m)
        picks.append(np.stack([p.contacts.i[o.contacts], p.contacts.j[o.contacts]]))
    value, d_alpha, d_lnp, residual = inference.loss_and_grads(ens.packings, prob, selections=picks)
    assert residual < 1e-8
    assert d_alpha == pytest.approx(inference.loss_and_grad(ens.packings, prob, selections=picks)[1],
                                    rel=1e-9)
    h = 1e-4
    P = scene.state.pressure_Pa
    losses = [inference.alpha_loss(jamjax.relax_ensemble(scene.updated({"state.pressure_Pa": P * f}),
                                                         ens.packings).packings, prob, picks)
              for f in (math.exp(h), math.exp(-h))]
    assert d_lnp == pytest.approx((losses[0] - losses[1]) / (2 * h), rel=5e-3)


def test_fit_alpha_refuses_an_orthorhombic_box_in_one_line(through):
    from jamjax import inference

    m, scene, observed, _ = through
    with pytest.raises(jamjax.SceneError, match="isotropic") as err:
        inference.fit_alpha(observed, scene.updated({"state.box": "orthorhombic"}), microscope=m)
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_fit_alpha_cli_through_the_microscope(tmp_path, capsys):
    """jam (α = 1.25) → observe through 'paper' → fit-alpha --microscope paper: α comes back."""
    data = tmp_path / "data"
    assert main(["jam", "experiment", "--set", "particles.n=160", "--set", "material.alpha=1.25",
                 "--set", "run.seed=100", "--out", str(data), "--quiet"]) == 0
    assert main(["observe", str(data), "--out", str(tmp_path / "seen")]) == 0
    rc = main(["fit-alpha", str(tmp_path / "seen" / "observed.npz"), "--scene", "experiment",
               "--set", "particles.n=160", "--microscope", "paper", "--replicas", "3",
               "--scan", "0", "--out", str(tmp_path / "fit"), "--quiet"])
    assert rc == 0
    fit = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert fit["microscope"]["name"] == "paper" and fit["observation"] == "areas"
    assert abs(fit["alpha"] - 1.25) < max(3 * fit["alpha_err"], 0.1), fit["alpha"]
    assert "through microscope 'paper'" in capsys.readouterr().out
