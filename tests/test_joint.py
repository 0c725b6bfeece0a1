"""α and Π together: the droplets' force balance (exact on an exact packing, like for like
through the microscope), the joint objective's gradient against finite differences, the
observation formats (observed.npz, CSV datasets) and their one-line refusals, and the search
that returns its best point."""

import dataclasses
import json
import math
import zipfile

import numpy as np
import pytest

import jamjax
from jamjax import inference, io
from jamjax import microscope as mic
from jamjax.apps.cli import main
from jamjax.observations import Observed, load_observed, write_dataset
from jamjax.optimizers import minimise_few

# --------------------------------------------------------------------------- the search


def test_minimise_few_converges_on_a_quadratic():
    A = np.array([[4.0, 3.0], [3.0, 2.6]])           # a long, narrow valley
    x0 = np.array([0.3, -0.5])

    def f(x, _):
        d = x - x0
        return float(d @ A @ d), 2 * A @ d, None

    res = minimise_few(f, np.zeros(2), 2 * A, tol=1e-6)
    assert res.status == "converged"
    np.testing.assert_allclose(res.theta, x0, atol=1e-6)


def test_minimise_few_returns_its_best_point_and_says_it_stalled():
    """A value that jumps (what contacts opening and closing do to a loss): every step from
    the best point comes out worse; the search stops there and returns it, not the last."""
    calls = []

    def f(x, _):
        calls.append(x.copy())
        d = float(x[0] - 1.0)
        jitter = 0.0 if len(calls) == 2 else 0.5        # only the second point is smooth
        return d * d + jitter, np.array([2 * d]), len(calls)

    res = minimise_few(f, np.array([0.0]), np.array([[2.0]]), tol=1e-8, max_rejections=3)
    assert res.status == "stalled"
    assert res.info == 2                              # the second evaluation, the best one
    assert res.value == min(t.value for t in res.trials)
    assert len(res.trials) == 2 + 3                   # the best, then three failed steps


def test_minimise_few_holds_a_bound():
    held = []

    def f(x, _):
        return float((x[0] - 5.0) ** 2), np.array([2 * (x[0] - 5.0)]), None

    res = minimise_few(f, np.array([0.0]), np.array([[2.0]]), tol=1e-6, upper=np.array([1.0]),
                       radius=2.0, on_bound=lambda k, v: held.append((k, v)))
    assert res.status == "converged" and res.theta[0] == 1.0 and held[0] == (0, 1.0)


# --------------------------------------------------------------------------- force balance


@pytest.fixture(scope="module", params=[1.0, 1.5], ids=lambda a: f"alpha={a}")
def exact(request, tmp_path_factory):
    """A small packing converged tightly, written as a jam's contacts.npz."""
    alpha = request.param
    scene = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": 128, "state.pressure_Pa": 100.0, "material.alpha": alpha,
        "run.tolerance": 1e-12})
    p = jamjax.jam(scene, 3, progress=False)
    assert p.converged
    path = tmp_path_factory.mktemp("exact") / "contacts.npz"
    io.write_contacts(p, path)
    return alpha, p, path


def test_force_balance_of_an_exact_packing(exact):
    """Every droplet of the whole periodic packing with its exact facets: α' is the packing's
    α to 1e-6 (its forces balance to 1e-12 of the mean)."""
    alpha, p, path = exact
    observed = load_observed(path)
    assert observed.has_droplets and observed.balanced().all()
    a, err, n = observed.force_balance(n_boot=20)
    assert a == pytest.approx(alpha, abs=1e-6)
    assert n == p.n and err < 1e-5
    ell = p.units.length_um
    c = p.contacts
    fb = inference.fit_force_balance(p.positions * ell, p.radii * ell, p.box * ell, c.i, c.j,
                                     c.area * ell**2, n_boot=5)
    assert fb.alpha_naive == pytest.approx(alpha, abs=1e-6)


EXPERIMENT = jamjax.Scene.preset("experiment").updated({"particles.n": 300})


@pytest.fixture(scope="module")
def seen():
    """Data at α = 1.25 (seeds 100, 101; N = 300: the paper's volume cuts z only) through
    'paper', and two replicas at the same α and Π (seeds 0, 1)."""
    truth = EXPERIMENT.updated({"material.alpha": 1.25})
    data = [mic.observe(p, "paper") for p in jamjax.ensemble(truth, [100, 101], progress=False)]
    reps = jamjax.ensemble(truth, [0, 1], progress=False)
    return Observed.from_observation(data, 9.8e-3), data, reps


def test_observation_holds_the_droplets_seen(seen):
    observed, data, _ = seen
    o = data[0]
    arrays = o.arrays()
    for key in ("positions", "radii", "i", "j", "volume_um", "origin_um", "area",
                "reduced_radius", "force"):
        assert key in arrays
    m = o.positions_um.shape[0]
    assert m == o.n_droplets_seen and o.facet_i.max() < m and o.facet_j.max() < m
    u = o.positions_um - o.window.origin
    assert np.all(u >= 0) and np.all(u <= o.window.width)
    # the facets' R̃ from the measured radii
    r = o.radii_um
    np.testing.assert_allclose(o.reduced_radius_um, 2 * r[o.facet_i] * r[o.facet_j]
                               / (r[o.facet_i] + r[o.facet_j]), rtol=1e-12)
    # the located centres carry the paper's error (0.03, 0.03, 0.037 µm per axis)
    p = jamjax.ensemble(EXPERIMENT.updated({"material.alpha": 1.25}), [100], progress=False)[0]
    win = mic.window(p, mic.MICROSCOPES["paper"])
    u_true = win.coordinates(p.positions * p.units.length_um, p.box * p.units.length_um)
    u_m, _ = mic.located(p, mic.MICROSCOPES["paper"], win)
    err = u_m - u_true
    err = err - u_true.max(axis=0) * np.round(err / u_true.max(axis=0))   # periodic x, y
    inner = (u_true[:, 2] > 0.5) & (u_true[:, 2] < o.window.width[2] - 0.5)  # not clipped
    assert np.std(err[inner], axis=0) == pytest.approx([0.03, 0.03, 0.037], rel=0.15)
    # wholly inside: the sphere within the volume along z (the axis it cuts)
    b = o.balanced
    assert 0 < b.sum() < m
    assert np.all(u[b, 2] - r[b] >= 0) and np.all(u[b, 2] + r[b] <= o.window.width[2])
    assert observed.n_packings == 2 and observed.balanced().sum() == sum(
        d.n_droplets_balanced for d in data)


def test_force_balance_through_the_microscope_is_like_for_like(seen):
    """Seen the same way, the data's α' and the simulated replicas' α' (the same α and Π)
    agree within their bootstrap errors: the microscope's bias is the same on both sides."""
    observed, _, reps = seen
    sim = Observed.from_observation([mic.observe(p, "paper") for p in reps], 9.8e-3)
    a_obs, e_obs, n_obs = observed.force_balance(n_boot=100)
    a_sim, e_sim, n_sim = sim.force_balance(n_boot=100)
    assert n_obs > 100 and n_sim > 100
    assert abs(a_obs - a_sim) < 2.5 * math.hypot(e_obs, e_sim)
    # the fit's own simulated side (fixed shapes, jax) measures the same α' as observe()
    prob = inference._make_problem(sim, "areas", 9.8e-3, mic.MICROSCOPES["paper"],
                                   balance=True)
    import jax

    with jax.enable_x64(True):
        state = inference._State(reps.packings, prob, 9.8e-3)
    assert state.a_star == pytest.approx(a_sim, abs=1e-6)
    assert state.n_balanced == n_sim


def test_joint_gradient_matches_finite_differences(seen):
    """dL/dα and dL/d ln Π of the joint objective (W/τ + the force-balance term) through the
    minima, against relaxations at α ± h and Π e^{±h}, with the facets and the droplets
    balanced held fixed (the selection is a stop-gradient)."""
    observed, _, reps = seen
    m = mic.MICROSCOPES["paper"]
    prob = inference._make_problem(observed, "areas", 9.8e-3, m, balance=True)
    prob = prob.with_weights(1e-3, 1e-3)            # both terms of the same order
    sels = [inference._select(p, prob) for p in reps]
    value, d_alpha, d_lnp, residual = inference.loss_and_grads(reps.packings, prob,
                                                               selections=sels)
    assert residual < 1e-8
    assert value == pytest.approx(inference.alpha_loss(reps.packings, prob, sels), rel=1e-10)
    scene = EXPERIMENT.updated({"material.alpha": 1.25, "run.tolerance": 1e-10})
    h = 1e-4

    def at(**kw):
        ens = jamjax.relax_ensemble(scene.updated(kw), reps.packings)
        return inference.alpha_loss(ens.packings, prob, sels)

    fd_a = (at(**{"material.alpha": 1.25 + h}) - at(**{"material.alpha": 1.25 - h})) / (2 * h)
    P = scene.state.pressure_Pa
    fd_p = (at(**{"state.pressure_Pa": P * math.exp(h)})
            - at(**{"state.pressure_Pa": P * math.exp(-h)})) / (2 * h)
    assert d_alpha == pytest.approx(fd_a, rel=5e-3)
    assert d_lnp == pytest.approx(fd_p, rel=5e-3)
    # the force-balance term alone carries a gradient in α (it sees α, not Π)
    fb_only = dataclasses.replace(prob, tau=1e30)
    _, da_fb, dp_fb, _ = inference.loss_and_grads(reps.packings, fb_only, selections=sels)
    assert abs(da_fb) > 0


# --------------------------------------------------------------------------- the formats


def test_a_csv_dataset_round_trips_to_the_same_fit(seen, tmp_path):
    observed, data, _ = seen
    npz = tmp_path / "observed.npz"
    np.savez(npz, sigma=9.8e-3, **data[0].arrays())
    from_npz = load_observed(npz)
    write_dataset(tmp_path / "dataset", from_npz)
    from_csv = load_observed(tmp_path / "dataset")
    for key in ("positions_um", "radii_um", "i", "j", "area_um2", "reduced_radius_um"):
        np.testing.assert_array_equal(getattr(from_csv, key), getattr(from_npz, key))
    assert from_csv.volumes == from_npz.volumes
    fits = [inference.fit_alpha(o, EXPERIMENT, microscope="paper", fit_pressure=True,
                                replicas=2, max_iterations=2) for o in (from_npz, from_csv)]
    assert fits[0].alpha == fits[1].alpha and fits[0].pressure_Pa == fits[1].pressure_Pa
    assert fits[0].alpha_force_balance == fits[1].alpha_force_balance
    # cut short, a fit says so and returns its best point, not its last
    fit = fits[0]
    assert fit.loss == min(h["loss"] for h in fit.history)
    assert fit.status in ("converged", "max_iterations") and fit.converged == (
        fit.status == "converged")
    best = min(fit.history, key=lambda h: h["loss"])
    assert (fit.alpha, fit.pressure_Pa) == (best["alpha"], best["pressure_Pa"])


def _dataset(tmp_path, droplets=None, facets=None, volume=None):
    """A valid little dataset (12 droplets in a row, 11 facets), with a file replaced."""
    d = tmp_path / "ds"
    d.mkdir(exist_ok=True)
    rows = ["x_um,y_um,z_um,radius_um"] + [f"{2.0 + 1.9 * k},5.0,5.0,1.0" for k in range(12)]
    fac = ["i,j,area_um2"] + [f"{k},{k + 1},0.3" for k in range(11)]
    (d / "droplets.csv").write_text("\n".join(droplets or rows) + "\n")
    (d / "facets.csv").write_text("\n".join(facets or fac) + "\n")
    (d / "volume.toml").write_text(volume or "size_um = [30.0, 10.0, 10.0]\n")
    return d


def test_a_valid_dataset_is_read(tmp_path):
    o = load_observed(_dataset(tmp_path))
    assert o.positions_um.shape == (12, 3) and o.i.size == 11 and o.has_droplets
    assert o.volumes[0].size_um == (30.0, 10.0, 10.0) and not any(o.volumes[0].periodic)


GOOD_D = ["x_um,y_um,z_um,radius_um"] + [f"{2.0 + 1.9 * k},5.0,5.0,1.0" for k in range(12)]
GOOD_F = ["i,j,area_um2"] + [f"{k},{k + 1},0.3" for k in range(11)]


@pytest.mark.parametrize("which, lines, needle", [
    ("droplets", ["x_um,y_um,radius_um"] + GOOD_D[1:], "droplets.csv line 1: missing column z_um"),
    ("droplets", GOOD_D[:3] + ["nan,5.0,5.0,1.0"] + GOOD_D[4:],
     "droplets.csv line 4 (droplet 2), column x_um: nan is not a finite number"),
    ("droplets", GOOD_D[:2] + ["2.0,5.0,5.0,-1.0"] + GOOD_D[3:],
     "droplets.csv line 3 (droplet 1), column radius_um = -1.0"),
    ("droplets", GOOD_D[:5] + ["7.7,5.0,12.5,1.0"] + GOOD_D[6:],
     "droplets.csv line 6 (droplet 4), column z_um = 12.5: the droplet's centre lies outside"),
    ("droplets", GOOD_D[:2] + ["2.0,five,5.0,1.0"] + GOOD_D[3:],
     "droplets.csv line 3 (droplet 1), column y_um: 'five' is not a number"),
    ("facets", ["i,area_um2"] + [f"{k},0.3" for k in range(11)],
     "facets.csv line 1: missing column j"),
    ("facets", GOOD_F[:4] + ["3,4,0.0"] + GOOD_F[5:],
     "facets.csv line 5 (facet 3), column area_um2 = 0.0: a facet area must be a positive"),
    ("facets", GOOD_F[:4] + ["3,4,-0.2"] + GOOD_F[5:], "(facet 3), column area_um2 = -0.2"),
    ("facets", GOOD_F[:4] + ["3,4,nan"] + GOOD_F[5:], "(facet 3), column area_um2: nan is not"),
    ("facets", GOOD_F[:7] + ["5,12,0.3"] + GOOD_F[8:],
     "facets.csv line 8 (facet 6), column j = 12: no such droplet (there are 12"),
    ("facets", GOOD_F + ["4,3,0.3"],
     "facets.csv line 13 (facet 11), column i: the facet between droplets 3 and 4 is listed twice"),
    ("facets", GOOD_F[:3] + ["1,1.5,0.3"] + GOOD_F[4:], "column j: '1.5' is not an integer"),
    ("volume", "size_um = [30.0, 10.0, 10.0, 5.0]\n", "expected a list of 2 or 3 numbers"),
    ("volume", "size_um = [30.0, -10.0, 10.0]\n", "volume.toml: size_um[1] = -10.0"),
    ("volume", "width_um = [30.0, 10.0, 10.0]\n", "volume.toml: unknown key 'width_um'"),
])
def test_a_bad_dataset_is_refused_in_one_line(tmp_path, which, lines, needle):
    kw = {which: lines}
    d = _dataset(tmp_path, **kw)
    with pytest.raises(jamjax.SceneError) as err:
        load_observed(d)
    msg = str(err.value)
    assert needle in msg and "\n" not in msg, msg


def test_bad_npz_observations_are_refused_in_one_line(seen, tmp_path, capsys):
    _, data, _ = seen
    text = tmp_path / "areas.npz"
    text.write_text("area,reduced_radius\n1.0,2.0\n")
    arrays = data[0].arrays()
    bad = dict(arrays, area=np.where(np.arange(arrays["area"].size) == 7, -0.5, arrays["area"]))
    np.savez(tmp_path / "negative.npz", **bad)
    twice = dict(arrays, i=np.r_[arrays["i"], arrays["i"][:1]], j=np.r_[arrays["j"], arrays["j"][:1]],
                 area=np.r_[arrays["area"], 1.0], reduced_radius=np.r_[arrays["reduced_radius"], 1.0],
                 force=np.r_[arrays["force"], 1.0])
    np.savez(tmp_path / "twice.npz", **twice)
    moved = dict(arrays, positions=arrays["positions"] + np.array([0.0, 0.0, 50.0]))
    np.savez(tmp_path / "outside.npz", **moved)
    for name, needle in (("areas.npz", "not an .npz archive (a text file?"),
                         ("negative.npz", "area[7] = -0.5"),
                         ("twice.npz", "is listed twice"),
                         ("outside.npz", "the droplet's centre lies outside the imaging volume")):
        with pytest.raises(jamjax.SceneError) as err:
            load_observed(tmp_path / name)
        assert needle in str(err.value) and "\n" not in str(err.value), str(err.value)
    # the command line: exit 2, one line
    capsys.readouterr()
    assert main(["fit-alpha", str(text), "--scene", "experiment", "--out",
                 str(tmp_path / "fit"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an .npz archive" in err


def test_fit_pressure_needs_the_droplets(tmp_path, capsys):
    areas = tmp_path / "areas.npz"
    np.savez(areas, area=np.linspace(0.1, 3.0, 50), reduced_radius=np.full(50, 2.0))
    capsys.readouterr()
    assert main(["fit-alpha", str(areas), "--scene", "experiment", "--fit-pressure", "--out",
                 str(tmp_path / "fit"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--fit-pressure needs the droplets seen" in err


def test_observe_refuses_a_truncated_contacts_file_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["jam", "bidisperse", "--set", "particles.n=64", "--out", str(out), "--quiet"]) == 0
    blob = (out / "contacts.npz").read_bytes()
    (out / "contacts.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(zipfile.BadZipFile):
        zipfile.ZipFile(out / "contacts.npz")
    capsys.readouterr()
    assert main(["observe", str(out), "--out", str(tmp_path / "seen")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "jamjax: error:" in err and "contacts.npz" in err


@pytest.mark.slow
def test_fit_alpha_fit_pressure_cli(tmp_path, capsys):
    """jam (α = 1.25, 125 Pa) → observe → fit-alpha DATASET --fit-pressure from α = 1: α and Π
    come back within 3 error bars; fit.json has SPEC's keys."""
    for seed in (100, 101):
        assert main(["jam", "experiment", "--set", "particles.n=300", "--set",
                     "material.alpha=1.25", "--set", f"run.seed={seed}", "--out",
                     str(tmp_path / f"d{seed}"), "--quiet"]) == 0
        assert main(["observe", str(tmp_path / f"d{seed}"), "--out", str(tmp_path / f"o{seed}")]) == 0
    rc = main(["fit-alpha", str(tmp_path / "o100" / "dataset"), str(tmp_path / "o101" / "dataset"),
               "--scene", "experiment", "--set", "particles.n=300", "--microscope", "paper",
               "--fit-pressure", "--replicas", "3", "--scan", "3", "--out", str(tmp_path / "fit"),
               "--quiet"])
    fit = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert rc == (0 if fit["converged"] else 1)
    for key in ("alpha", "alpha_err", "pressure_Pa", "pressure_err_Pa",
                "alpha_pressure_correlation", "alpha_force_balance", "alpha_force_balance_err",
                "n_droplets_balanced"):
        assert isinstance(fit[key], (int, float)) and math.isfinite(fit[key]), key
    assert abs(fit["alpha"] - 1.25) < 3 * fit["alpha_err"]
    assert abs(fit["pressure_Pa"] - 125.0) < 3 * fit["pressure_err_Pa"]
    assert len(fit["scan"]["alpha"]) == 3 and len(fit["scan"]["pressure_Pa"]) == 3
    assert {"total", "distance", "force_balance"} <= set(fit["scan"]["loss"])
    assert "Pi = " in capsys.readouterr().out
