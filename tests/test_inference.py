"""Inference: implicit gradients against finite differences, the force-balance fit, and fits
of α from synthetic observations (the full set is slow and runs in the second CI step)."""

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax import inference, io
from jamjax.apps import cli
from jamjax.grad import adjoint_term, implicit_grad, stationary_point
from jamjax.physics import law, pair_force, pair_geometry

ALPHA = 1.25


@pytest.fixture(scope="module")
def packing():
    """A small packing near jamming (p̂ ≈ 3e-3) with rattlers, converged tightly."""
    scene = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": 128, "state.pressure_Pa": 30.0, "material.alpha": ALPHA,
        "run.tolerance": 1e-12})
    for seed in range(4, 20):  # the first seed whose packing has rattlers (most do)
        p = jamjax.jam(scene, seed, progress=False)
        if obs.rattlers(p).any():
            break
    assert p.converged and obs.rattlers(p).any()
    return scene, p


def mean_force(st, y, a):
    s, box = st.unpack(y)
    g = pair_geometry(s, box, st.radii, st.pairs)
    return jnp.mean(pair_force(g.delta, g.rt, a))


def volume_fraction(st, y, a):
    s, box = st.unpack(y)
    return jnp.sum(law.sphere_volume(st.radii, 3)) / jnp.prod(box)


def second_moment(st, y, a):
    s, box = st.unpack(y)
    g = pair_geometry(s, box, st.radii, st.pairs)
    f = pair_force(g.delta, g.rt, a)
    return jnp.mean(f**2) / jnp.mean(f) ** 2


def mean_apparent_force(st, y, a):
    s, box = st.unpack(y)
    return jnp.mean(jnp.pi * pair_geometry(s, box, st.radii, st.pairs).delta)


@pytest.mark.parametrize("observable", [mean_force, volume_fraction, second_moment,
                                        mean_apparent_force], ids=lambda f: f.__name__)
def test_implicit_gradient_matches_central_differences(packing, observable, x64):
    """dO/dα through the minimum (positions and box) against relaxing at α ± h from the same
    packing, evaluated on the same contact network; within 2 % (it is ~1e-6 in practice)."""
    scene, p = packing
    st = stationary_point(p)
    value, grad, info = implicit_grad(st, observable)
    assert np.isfinite(float(grad)) and info["residual"] < 1e-8
    h = 1e-4
    vals = []
    for a in (ALPHA + h, ALPHA - h):
        q = jamjax.relax(scene.updated({"material.alpha": a}), p.positions * p.units.length_um,
                         p.box * p.units.length_um, p.radii * p.units.length_um)
        assert q.converged
        assert np.array_equal(q.contacts.i, p.contacts.i) and np.array_equal(q.contacts.j, p.contacts.j)
        stq = stationary_point(q).replace(pairs=st.pairs)
        vals.append(float(observable(stq, stq.y, a)))
    fd = (vals[0] - vals[1]) / (2 * h)
    assert float(grad) == pytest.approx(fd, rel=0.02, abs=1e-6 * abs(float(value)))


def test_singular_hessian_gives_finite_gradients_with_rattlers(packing, x64):
    """Translations and rattlers make H singular; the projected, shifted solve stays finite,
    also for a right-hand side that has components along those modes."""
    _, p = packing
    assert obs.rattlers(p).any()
    st = stationary_point(p)
    rhs = jnp.ones_like(st.y)  # pure translation plus rattler components plus the box
    term, residual = adjoint_term(st, rhs)
    assert np.isfinite(float(term)) and residual < 1e-6


@pytest.mark.parametrize("alpha", [1.0, 1.25, 1.5])
def test_force_balance_fit_clean_and_noisy(alpha):
    scene = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": 256, "state.pressure_Pa": 100.0, "material.alpha": alpha,
        "run.tolerance": 1e-10})
    p = jamjax.jam(scene, 3, progress=False)
    c, ell = p.contacts, p.units.length_um
    args = (p.positions * ell, p.radii * ell, p.box * ell, c.i, c.j)
    clean = inference.fit_force_balance(*args, c.area * ell**2, pressure_Pa=100.0)
    assert abs(clean.alpha - alpha) < 0.01
    assert clean.prefactor == pytest.approx(1.0, abs=0.01)
    rng = np.random.default_rng(1)
    noisy = inference.fit_force_balance(*args, c.area * ell**2 * (1 + 0.05 * rng.standard_normal(c.n)))
    assert abs(noisy.alpha - alpha) < 0.05
    assert noisy.area_noise == pytest.approx(0.05, abs=0.01)


def synthetic(alpha_true, tmp_path, n=64, seeds=range(100, 104)):
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": n, "state.pressure_Pa": 100.0})
    ens = jamjax.ensemble(scene.updated({"material.alpha": alpha_true}), list(seeds))
    paths = []
    for k, q in enumerate(ens):
        paths.append(tmp_path / f"contacts{k}.npz")
        io.write_contacts(q, paths[-1])
    return scene, paths


def test_fit_alpha_from_areas_quick(tmp_path):
    """Synthetic observations at α = 1.25 (seeds 100–103), fitted with other seeds (0–2)
    starting 0.25 away."""
    scene, paths = synthetic(1.25, tmp_path)
    fit = inference.fit_alpha(inference.load_observed(paths), scene.updated({"material.alpha": 1.5}),
                              observation="areas", replicas=3)
    assert fit.converged and abs(fit.alpha - 1.25) < 0.05
    assert 0 < fit.alpha_err < 0.05
    assert fit.history[0]["loss"] > 10 * fit.loss


@pytest.mark.slow
@pytest.mark.parametrize("alpha_true, start", [(1.0, 1.25), (1.25, 1.0), (1.5, 1.25)])
def test_fit_alpha_from_areas(tmp_path, alpha_true, start):
    scene, paths = synthetic(alpha_true, tmp_path, n=128)
    fit = inference.fit_alpha(inference.load_observed(paths), scene.updated({"material.alpha": start}),
                              observation="areas", replicas=4)
    assert abs(fit.alpha - alpha_true) < 0.05


@pytest.mark.slow
def test_fit_alpha_from_forces_is_weakly_identifiable_and_says_so(tmp_path):
    """From true forces at fixed Π, α is poorly constrained (the mean force is set by Π, only the
    shape of P(f) carries α): the fit's own error bar is several times that of the areas model.

    The forces fit itself scatters more than its bootstrap bar says: the same test gave
    1.300 ± 0.10 on the development machine and 1.149 ± 0.025 on CI (different CPU, so different
    packings from the same seeds; four replicas make the bootstrap over replicas coarse). So the
    bound on the value is the measured spread of these fits, 0.15, not a multiple of the bar.
    """
    scene, paths = synthetic(1.25, tmp_path, n=128)
    observed = inference.load_observed(paths)
    start = scene.updated({"material.alpha": 1.0})
    forces = inference.fit_alpha(observed, start, observation="forces", replicas=4)
    areas = inference.fit_alpha(observed, start, observation="areas", replicas=4)
    assert abs(forces.alpha - 1.25) < 0.15
    assert abs(areas.alpha - 1.25) < 0.05
    assert forces.alpha_err > 2 * areas.alpha_err


@pytest.mark.slow
def test_fit_alpha_cli(tmp_path):
    scene, paths = synthetic(1.25, tmp_path)
    out = tmp_path / "fit"
    code = cli.main(["fit-alpha", *map(str, paths), "--scene", "bidisperse", "--set",
                     "particles.n=64", "--set", "state.pressure_Pa=100", "--set", "material.alpha=1.0",
                     "--replicas", "2", "--scan", "3", "--out", str(out), "--quiet"])
    assert code == 0
    data = json.loads((out / "fit.json").read_text())
    assert {"alpha", "alpha_err", "observation", "loss", "iterations"} <= set(data)
    assert data["observation"] == "areas" and abs(data["alpha"] - 1.25) < 0.1
    assert len(data["scan"]["alpha"]) == 3 and set(data["scan"]["loss"]) == {"areas", "forces"}
    for name in ("loss_history.png", "loss_vs_alpha.png", "pf_fit.png"):
        assert (out / name).stat().st_size > 1000
    assert sorted(os.listdir(out)) == sorted(["fit.json", "loss_history.png",
                                              "loss_vs_alpha.png", "pf_fit.png"])
