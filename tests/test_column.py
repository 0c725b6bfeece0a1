"""The centrifuged column: wall and body-force law, what a scene builds, hydrostatics, outputs."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jamjax
import jamjax.column as col
import jamjax.observables as obs
from jamjax.apps import cli
from jamjax.backends import jax as jax_engine
from jamjax.contacts import wall_contacts
from jamjax.minimize import Params
from jamjax.neighbors import device
from jamjax.physics import ColumnTerms, column_forces
from jamjax.protocols.setup import problem_of, setup

N_COLUMN = 200


def _column_scene(**over):
    return jamjax.Scene.preset("centrifuge").updated({"particles.n": N_COLUMN, **over})


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """`jamjax jam centrifuge` at N = 200, in process; returns its output directory."""
    out = tmp_path_factory.mktemp("column") / "run"
    rc = cli.main(["jam", "centrifuge", "--out", str(out), "--quiet",
                   "--set", f"particles.n={N_COLUMN}"])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def packing(cli_run):
    """The same column as a Packing (the compiled runner is reused from the CLI run)."""
    return jamjax.jam(_column_scene(), progress=False)


# ------------------------------------------------------------------ scene


@pytest.mark.parametrize("over, field", [
    ({"state.pressure_Pa": 10.0, "state.body_force_g": 6000.0}, "state: set exactly one"),
    ({"state.body_force_g": -1.0}, "state.body_force_g"),
    ({"state.body_force_g": float("nan")}, "state.body_force_g"),
    ({"material.density_difference_kg_per_m3": 0.0}, "material.density_difference_kg_per_m3"),
    ({"run.protocol": "damped_md"}, "run.protocol"),
    ({"state.box": "orthorhombic"}, "state.box"),
    ({"state.column_width_um": 0.0}, "state.column_width_um"),
])
def test_bad_column_values_give_one_line_naming_the_field(over, field):
    with pytest.raises(jamjax.SceneError) as err:
        jamjax.Scene.preset("centrifuge").updated(over)
    msg = str(err.value)
    assert "\n" not in msg and field in msg


def test_column_only_keys_are_refused_elsewhere_and_dropped_with_the_column():
    bi = jamjax.Scene.preset("bidisperse")
    for key, value in (("state.column_width_um", 50.0), ("output.slab_pressure_Pa", 125.0)):
        with pytest.raises(jamjax.SceneError, match=key.split(".")[1]):
            bi.updated({key: value})
    periodic = jamjax.Scene.preset("centrifuge").updated({"state.pressure_Pa": 125.0})
    assert not periodic.column and periodic.output.slab_pressure_Pa is None
    assert periodic.state.body_force_g is None


def test_too_narrow_a_column_is_refused():
    with pytest.raises(jamjax.SceneError, match="column_width_um"):
        setup(_column_scene(**{"state.column_width_um": 10.0}), 0)


# ------------------------------------------------------------------ the law


@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_wall_force_is_the_mirror_contact_and_minus_the_energy_gradient(alpha, x64):
    """A droplet of radius R at height z over the bottom wall: f = σ R (2π (R − z)/R)^α
    (its contact with its mirror image, A = 2π R (R − z)); the weight w = Bo 4/3 π R³ pulls
    it down; the force is −∂U/∂z of the column energy, at and away from touching."""
    R = jnp.array([1.3, 0.8, 1.0])
    box = jnp.array([10.0, 10.0, 30.0])
    z = jnp.array([1.2, 0.8, 5.0])            # touching, just touching (δ = 0), free
    s = jnp.stack([jnp.full(3, 0.5), jnp.full(3, 0.5), z / box[2]], axis=1)
    terms = ColumnTerms(height=20.0, bond=0.01)
    force, u, f_sum, n_wall = column_forces(s, box, R, alpha, terms)
    w = 0.01 * 4.0 / 3.0 * np.pi * np.asarray(R) ** 3
    Rn, gap = np.asarray(R), np.maximum(np.asarray(R - z), 0.0)
    f_wall = np.where(gap > 0, Rn * (2 * np.pi * gap / Rn) ** alpha, 0.0)
    np.testing.assert_allclose(force[:, 2], f_wall - w, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(force[:, :2], 0.0)
    assert int(n_wall) == 1 and float(f_sum) == pytest.approx(f_wall.sum())

    def energy(zz):
        ss = s.at[:, 2].set(zz / box[2])
        return column_forces(ss, box, R, alpha, terms)[1]

    np.testing.assert_allclose(-jax.grad(energy)(z), force[:, 2], rtol=1e-10, atol=1e-14)
    assert np.all(np.isfinite(np.asarray(jax.grad(energy)(z))))
    # the top wall pushes down on a droplet above H − R
    s_top = s.at[0, 2].set((20.0 - 1.0) / box[2])
    f_top = column_forces(s_top, box, R, alpha, terms)[0][0, 2]
    assert float(f_top) == pytest.approx(-(1.3 * (2 * np.pi * 0.3 / 1.3) ** alpha) - w[0])


# ------------------------------------------------------------------ only what is called for


def test_body_force_and_walls_are_built_only_for_a_column(x64):
    """The problem lists its terms; a periodic FIRE scene has no body force, walls, drag or mass,
    its compiled force function (jaxpr) is the same whatever Δρ, η, ρ say, and a column's has
    more operations."""
    base = jamjax.Scene.preset("bidisperse").updated({"particles.n": 128})
    st = setup(base, 0)
    problem = problem_of(base, st)
    assert problem.terms == ("contacts", "box (isotropic)")
    other = base.updated({"material.density_difference_kg_per_m3": 999.0,
                          "material.viscosity_Pa_s": 2.0, "material.density_kg_per_m3": 10.0})
    assert problem_of(other, st) == problem
    fixed_v = problem_of(base.updated({"state.volume_fraction": 0.6}), st)
    assert fixed_v.terms == ("contacts",)

    c_scene = _column_scene()
    c_setup = setup(c_scene, 0)
    c_problem = problem_of(c_scene, c_setup)
    assert c_problem.terms == ("contacts", "body force", "walls")

    def jaxpr(prob, st):
        s0, box0, radii = jnp.asarray(st.s0), jnp.asarray(st.box0), jnp.asarray(st.radii)
        pl = device.allocate(prob.pairs, s0[None], box0[None], radii)
        params = Params(*(jnp.asarray(v) for v in (1e-3, 1.0, 1e-8, 0.5, 100)), radii,
                        jnp.asarray(0.0), jnp.asarray(1e-8))
        x = {"pos": s0 * box0, "box": jnp.zeros(prob.n_box)}
        return jax.make_jaxpr(jax_engine.force_fn(prob, params, box0, pl.inner[0]))(x)

    plain, again = jaxpr(problem, st), jaxpr(problem_of(other, st), st)
    assert str(plain) == str(again)
    no_column = jaxpr(dataclasses.replace(c_problem, column=None), c_setup)
    with_column = jaxpr(c_problem, c_setup)
    assert len(with_column.eqns) > len(no_column.eqns)


# ------------------------------------------------------------------ a column


def test_column_settles_into_force_balance(packing):
    """Every droplet balances contacts, walls and its weight to the tolerance; the bottom wall
    carries the whole buoyant weight; nothing touches the top wall (free surface)."""
    assert packing.converged, packing.status
    assert float(np.max(obs.net_force_residual(packing))) < 1e-7
    walls = wall_contacts(packing)
    assert walls.n > 0 and np.all(walls.side == 0)
    weight = packing.column.bond * np.sum(4 / 3 * np.pi * packing.radii**3)
    assert np.sum(walls.force) == pytest.approx(weight, rel=1e-7)
    assert col.surface_height(packing) < packing.column.height


def test_hydrostatic_law_holds_within_5_percent(packing):
    """σ_zz (method of planes) = Δρ g ∫ φ dz, coarse-grained over one mean diameter, from two
    diameters below the free surface to the wall: within 5 % (measured 0.6–1.2 % at N = 300;
    the single-plane deviation, from the layering of the droplets a plane cuts, is ~6 %); the
    plane stress equals the weight above to the force residual."""
    hc = col.hydrostatic_check(packing)
    assert hc.max_deviation < 0.05
    assert hc.force_balance < 1e-7
    assert hc.plane_max_deviation > hc.max_deviation   # coarse-graining is what makes it hold


def test_volume_fraction_and_pressure_rise_with_depth(packing):
    """Below the loose top layer, φ and Z of the deeper half exceed the shallower half's, and the
    hydrostatic pressure grows monotonically with depth."""
    prof = col.profile(packing)
    inner = prof.depth > 2.0
    inner &= prof.z > 2.0                      # the layer on the wall is looser (wall layering)
    d, phi, Z = prof.depth[inner], prof.phi[inner], prof.Z[inner]
    deep = d > np.median(d)
    assert phi[deep].mean() > phi[~deep].mean() + 0.01
    assert Z[deep].mean() > Z[~deep].mean()
    assert np.all(np.diff(prof.hydrostatic) < 0)   # z increasing: Π decreasing
    top = prof.phi[np.argmin(np.abs(prof.depth - 1.0))]
    assert top < phi.max()


def test_cli_writes_the_column_outputs(cli_run, packing):
    """summary.json has the column block (profile, hydrostatic check, slab at 125 Pa) in physical
    units; contacts.npz has the wall contacts and weights; profile.png and pf.png exist."""
    data = json.loads((cli_run / "summary.json").read_text())
    c = data["column"]
    assert c["body_force_g"] == 6000.0 and c["density_difference_kg_per_m3"] == 160.0
    assert c["hydrostatic"]["max_deviation"] < 0.05
    assert c["slab"]["pressure_Pa"] == 125.0 and c["slab"]["n_forces"] > 50
    assert data["fit_n"] == c["slab"]["fit_n"]
    assert data["pressure_Pa"] == pytest.approx(c["bottom_pressure_Pa"])
    prof = c["profile"]
    assert len(prof["phi"]) == len(prof["depth_um"]) == len(prof["sigma_zz_Pa"]) > 3
    assert data["phi"] == pytest.approx(obs.volume_fraction(packing))
    npz = np.load(cli_run / "contacts.npz")
    u = packing.units
    assert npz["wall_force"].sum() == pytest.approx(npz["weight"].sum(), rel=1e-7)
    assert float(npz["pressure_Pa"]) == pytest.approx(npz["weight"].sum() / (packing.box[0] * u.length_m) ** 2, rel=1e-7)
    for name in ("profile.png", "pf.png", "network.png", "packing.gsd"):
        assert (cli_run / name).stat().st_size > 0


def test_slab_forces_come_from_the_slab_at_the_asked_pressure(packing):
    u = packing.units
    target = u.reduced_pressure(125.0)
    s = col.slab_forces(packing, target)
    centre = 0.5 * (s.z_low + s.z_high)
    assert col.hydrostatic_pressure(packing, centre)[0] == pytest.approx(target, rel=1e-3)
    assert np.mean(s.forces) == pytest.approx(1.0) and np.mean(s.corrected) == pytest.approx(1.0)
    assert 0.6 < s.phi < 0.8 and 6.0 < s.Z < 9.5
    with pytest.raises(ValueError, match="not reached"):
        col.slab_forces(packing, 10.0)


def test_columns_refuse_what_they_do_not_support():
    with pytest.raises(jamjax.SceneError, match="one replica"):
        jamjax.ensemble(_column_scene(), [0, 1])
    with pytest.raises(jamjax.SceneError, match="relax"):
        jamjax.relax(_column_scene(), np.zeros((N_COLUMN, 3)), 50.0, np.ones(N_COLUMN))


def test_a_sweep_of_columns_is_refused_at_load(tmp_path):
    from jamjax.apps.sweep import load_sweep

    f = tmp_path / "s.toml"
    f.write_text('scene = "centrifuge"\nseeds = 2\n[grid]\n"state.body_force_g" = [1000.0, 6000.0]\n')
    with pytest.raises(jamjax.SceneError, match="column"):
        load_sweep(f)


def test_a_column_is_imaged_below_its_free_surface(cli_run):
    """The microscope's volume hangs depth_um below the free surface (the paper: 30 µm); a
    column shallower than that is refused in one line; read_results restores the walls."""
    from jamjax import microscope as mic
    from jamjax.geometry import surface_height

    p = jamjax.io.read_results(cli_run)
    assert p.column is not None
    ell = p.units.length_um
    surface = surface_height(p) * ell
    depth = min(30.0, 0.3 * surface)
    o = mic.observe(p, "paper", {"depth_um": depth, "detection_limit_voxels": 0.0})
    top = o.window.origin[-1] + o.window.width[-1]
    assert top == pytest.approx(surface - depth)
    assert o.window.width[-1] == pytest.approx(min(23.6, surface - depth))
    z = p.positions[:, -1] * ell
    np.testing.assert_array_equal(o.droplets, (z >= o.window.origin[-1]) & (z < top))
    assert o.n_forces_seen > 0
    with pytest.raises(jamjax.SceneError, match="microscope.depth_um") as err:
        mic.observe(p, "paper", {"depth_um": surface + 1.0})
    assert "\n" not in str(err.value)
