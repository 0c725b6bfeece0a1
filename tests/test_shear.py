"""Athermal quasistatic shear (``jamjax.shear``, ``jamjax shear``): a hexagonal crystal's analytic
shear modulus, the initial slope of a disordered packing against ``mechanics``, a small strain
reversed, gradients through a sheared state against finite differences, plastic events, the
files, and bad arguments in one line."""

import dataclasses
import json
import math

import gsd.hoomd
import jax
import numpy as np
import pytest

import jamjax
import jamjax.observables as obs
from jamjax import io
from jamjax import mechanics as M
from jamjax import aqs as S
from jamjax.apps.cli import main
from jamjax.physics import box as boxes

pytestmark = pytest.mark.usefixtures("x64")


def hexagonal(nx=6, ny=6, R=1.0, delta=0.02):
    """A compressed triangular lattice of equal discs, bonds of length a = 2R − δ."""
    a = 2 * R - delta
    pos = np.array([((i + 0.5 * (j % 2)) * a, j * a * math.sqrt(3) / 2)
                    for j in range(ny) for i in range(nx)])
    return pos, np.full(len(pos), R), np.array([nx * a, ny * a * math.sqrt(3) / 2]), a


@pytest.mark.parametrize("fixed", ["volume", "pressure"])
@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_hexagonal_crystal_has_its_analytic_shear_modulus(fixed, alpha):
    """A triangular lattice (every site a centre of inversion: no non-affine motion) with bond
    force f and stiffness k = α f/δ: simple shear gives d²U/dγ² = Σ_bonds (k r² c²s² − f r s⁴)
    = (3/8) k a² − (9/8) f a per site of area (√3/2) a², so G = (√3/4) k − (3√3/4) f/a
    (derived by hand; the pressure is √3 f/a). AQS's initial slope and the first steps equal it,
    at fixed volume and at fixed pressure (the lattice's isotropy: no coupling to the volume)."""
    pos, radii, box, a = hexagonal()
    p = jamjax.packing_from_positions(pos, radii, box, alpha=alpha)
    f = float(p.contacts.force[0])
    k = alpha * f / (2.0 - a)
    assert p.contacts.n == 3 * p.n and obs.pressure(p) == pytest.approx(math.sqrt(3) * f / a)
    G = math.sqrt(3) / 4 * k - 3 * math.sqrt(3) / 4 * f / a
    if fixed == "pressure":
        p = dataclasses.replace(p, pressure_target=obs.pressure(p))
    r = S.shear(p, [1e-5, 2e-5], fixed=fixed, progress=False)
    assert r.shear_modulus == pytest.approx(G, rel=1e-6)
    assert r.first_step_modulus == pytest.approx(G, rel=1e-4)
    assert r.shear_modulus_predicted == pytest.approx(G, rel=1e-12)
    assert r.events == () and np.all(r.converged[1:])
    assert r.boxes[-1][0, 1] == pytest.approx(2e-5 * r.boxes[-1][1, 1], rel=1e-9)


@pytest.fixture(scope="module")
def jammed64():
    """64 bidisperse droplets jammed at p̂ = 1e-3 (9.8 Pa), run.tolerance 1e-11."""
    with jax.enable_x64(True):
        scene = jamjax.Scene.preset("bidisperse").updated({
            "particles.n": 64, "state.pressure_Pa": 9.8, "run.tolerance": 1e-11})
        return jamjax.jam(scene, 4, progress=False)


def test_initial_slope_equals_the_mechanics_prediction(jammed64):
    """The initial slope of τ = −σ_xy at fixed volume equals C_xyxy − ¾σ_yy + ¼σ_xx from the
    elastic constants (the non-affine relaxation included) to 1e-4; the isotropic average G
    (orientation-averaged, a single packing's C is not isotropic) differs by tens of per cent."""
    r = S.shear(jammed64, [1e-6, 2e-6], progress=False)
    assert r.shear_modulus == pytest.approx(r.shear_modulus_predicted, rel=1e-5)
    assert r.first_step_modulus == pytest.approx(r.shear_modulus_predicted, rel=1e-3)
    G = M.isotropic_moduli(M.elastic_constants(jammed64)).shear
    assert abs(r.shear_modulus / G - 1) > 0.05
    assert r.shear_stress[0] == pytest.approx(-obs.stress_tensor(jammed64)[0, 1])


def test_small_strain_forward_and_back_is_reversible(jammed64):
    """Sheared to γ = 2e-4 and back in 10 steps each, at fixed volume and at fixed pressure:
    no plastic event, and the stress on the way back retraces the way out to 1e-7 P."""
    out = np.linspace(0, 2e-4, 11)[1:]
    path = np.concatenate([out, out[::-1][1:], [0.0]])
    for fixed in ("volume", "pressure"):
        r = S.shear(jammed64, path, fixed=fixed, progress=False, predict=False)
        assert r.events == () and np.all(r.converged[1:])
        fwd, back = r.shear_stress[:11], r.shear_stress[10:][::-1]
        P = r.pressure[0]
        assert np.abs(fwd - back).max() < 1e-7 * P
        assert fwd[-1] - fwd[0] > 1e-4 * r.shear_modulus * 2e-4 * 1e3   # the stress did move


def test_plastic_events_and_flow():
    """The event rule on a made-up path: drops against the direction of shear beyond the
    threshold are events, their energy below the elastic extrapolation; the flow stress is the
    mean over the second half."""
    g = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.3])
    tau = np.array([0.0, 1.0, 0.5, 0.8, 0.9, 0.2])
    P = np.ones(6)
    V = np.full(6, 2.0)
    U = np.array([0.0, 0.1, 0.05, 0.12, 0.2, 0.1])
    ev = S._events(g, tau, P, U, V, 0.0, 1e-4)
    assert [e.step for e in ev] == [2]          # the last step goes back: τ falling is elastic
    assert ev[0].stress_drop == pytest.approx(0.5)
    assert ev[0].energy_drop == pytest.approx(0.1 + 2.0 * 1.0 * 0.1 - 0.05)


@pytest.mark.filterwarnings("ignore:elastic_constants:RuntimeWarning")
def test_gradients_through_a_sheared_state_match_finite_differences():
    """dτ/dα and dG_xy/dα of a packing sheared to γ = 0.005 (α = 1.5, 2D, 40 droplets), by
    implicit differentiation at fixed strain, against re-minimising the sheared state at
    α ± 1e-4 (central differences) at fixed box: rtol 1e-4. (This small sheared packing has
    a negative Wallace eigenvalue in another strain: the fixed box holds it.)"""
    scene = jamjax.Scene.preset("bidisperse").updated({
        "particles.n": 40, "run.dimension": 2, "particles.radii_um": [0.8333, 1.1667],
        "state.pressure_Pa": 98.0, "material.alpha": 1.5, "run.tolerance": 1e-12})
    p = jamjax.jam(scene, 2, progress=False)
    r = S.shear(p, [0.0025, 0.005], keep=[0.005], tolerance=1e-12, progress=False, predict=False)
    q = r.packings[0.005]
    g = S.shear_gradients(q)
    assert g.residual < 1e-8
    ell = q.units.length_um

    def at(alpha):
        sc = dataclasses.replace(q.scene, material=dataclasses.replace(q.scene.material,
                                                                       alpha=alpha))
        pk = jamjax.relax(sc.updated({"run.tolerance": 1e-12}), q.positions * ell, q.box * ell,
                          q.radii * ell, progress=False)
        sigma = obs.stress_tensor(pk)
        return -sigma[0, 1], M.simple_shear_modulus(M.elastic_constants(pk), sigma)

    h = 1e-4
    (t1, g1), (t0, g0) = at(1.5 + h), at(1.5 - h)
    assert g.shear_stress == pytest.approx(-obs.stress_tensor(q)[0, 1], rel=1e-12)
    assert g.dstress_dalpha == pytest.approx((t1 - t0) / (2 * h), rel=1e-4)
    assert g.dmodulus_dalpha == pytest.approx((g1 - g0) / (2 * h), rel=1e-4)


def test_bad_arguments_are_refused_in_one_line(jammed64):
    col = dataclasses.replace(jammed64, column=object())
    for call, needle in ((lambda: S.shear(jammed64, []), "strains"),
                         (lambda: S.shear(jammed64, [0.1, np.nan]), "strains"),
                         (lambda: S.shear(jammed64, [0.1, 0.1]), "equal strains"),
                         (lambda: S.shear(jammed64, [0.1], fixed="stress"), "fixed"),
                         (lambda: S.shear(col, [0.1]), "column"),
                         (lambda: S.strain_path(0.0, 10), "--strain"),
                         (lambda: S.strain_path(0.1, 0), "--steps"),
                         (lambda: S.shear(jammed64, [0.1], event_threshold=-1), "event")):
        with pytest.raises(ValueError, match=needle) as err:
            call()
        assert "\n" not in str(err.value)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory, jammed64):
    """``jamjax shear`` of the 64-droplet packing to γ = 0.02 in 10 steps and back."""
    root = tmp_path_factory.mktemp("shear")
    io.write_results(jammed64, root / "jam")
    rc = main(["shear", str(root / "jam"), "--strain", "0.02", "--steps", "10", "--back",
               "--keep", "0.01,0.02", "--out", str(root / "out"), "--quiet"])
    return rc, root


def test_cli_writes_the_stress_strain_curve_and_packings(cli_run, jammed64):
    rc, root = cli_run
    assert rc == 0
    out = root / "out"
    data = json.loads((out / "shear.json").read_text())
    for key in ("strain", "shear_stress_Pa", "pressure_Pa", "energy_J", "Z", "events",
                "shear_modulus_Pa", "yield_stress_Pa"):
        assert key in data
    assert len(data["strain"]) == 21 and data["strain"][10] == pytest.approx(0.02)
    assert data["shear_modulus_Pa"] == pytest.approx(data["shear_modulus_predicted_Pa"], rel=1e-3)
    assert (out / "shear.png").read_bytes()[:4] == b"\x89PNG"
    with gsd.hoomd.open(str(out / "shear.gsd")) as traj:
        assert len(traj) == 21
        assert traj[10].configuration.box[3] == pytest.approx(0.02, rel=1e-6)   # xy tilt factor
    q = io.read_results(out / "strain_0.0200")
    assert q.triclinic and boxes.shear_strain(q.box) == pytest.approx(0.02, rel=1e-9)
    assert -obs.stress_tensor(q)[0, 1] * q.units.pressure_Pa == pytest.approx(
        data["shear_stress_Pa"][10], rel=1e-9)


@pytest.mark.parametrize("args,needle", [
    (["--strain", "0.1", "--steps", "0"], "--steps"),
    (["--strain", "nan", "--steps", "5"], "--strain"),
    (["--strain", "0.1", "--steps", "5", "--keep", "a"], "--keep"),
    (["--strain", "0.1", "--steps", "5", "--tolerance", "-1"], "--tolerance"),
])
def test_cli_bad_arguments_are_one_line(cli_run, capsys, args, needle):
    _, root = cli_run
    rc = main(["shear", str(root / "jam"), *args, "--out", str(root / "bad")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("jamjax: error: ") and needle in err
    assert not (root / "bad").exists()


def test_cli_refuses_what_is_not_a_results_directory(tmp_path, capsys):
    rc = main(["shear", str(tmp_path), "--strain", "0.1", "--steps", "5", "--out",
               str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "not a jamjax results directory" in err


def test_a_long_shear_flips_the_box_and_counts_the_strain_on():
    """Sheared past γ = 0.5 the xy tilt is flipped (b ← b − a, LAMMPS' box flip): the same
    lattice, so the stress goes on smoothly through the flip, the tilt stays within half a side
    and the strain goes on counting. A hexagonal crystal sheared along its rows stays affine
    (no FIRE step is needed) and its stress is periodic in γ with period 1/√3."""
    pos, radii, box, a = hexagonal(6, 6)
    p = jamjax.packing_from_positions(pos, radii, box)
    r = S.shear(p, np.linspace(0.0, 0.7, 71)[1:], progress=False, predict=False)
    tilt = np.array([b[0, 1] / b[0, 0] for b in r.boxes])
    assert np.all(np.abs(tilt) <= 0.5 + 1e-12) and np.any(tilt < 0)
    k = int(np.argmax(np.diff(tilt) < 0)) + 1            # the step that flipped
    d = np.diff(r.shear_stress)[k - 3:k + 2]
    assert np.abs(d - d.mean()).max() < 0.1 * np.abs(d).mean()
    assert r.strain[-1] == pytest.approx(0.7) and np.all(r.steps == 0)
    period = int(round(100 / math.sqrt(3)))            # γ = 0.58 ≈ 1/√3 in steps of 0.01
    assert abs(r.shear_stress[period]) < 0.02 * np.abs(r.shear_stress).max()
