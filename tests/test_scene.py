"""Scenes: every bad value is refused at construction with one line naming the field and value;
presets hold the paper's numbers; TOML round-trips; overrides behave as ``--set`` promises.

Pure Python apart from drawing radii (one small ``jax.random`` call); no jamming here.
"""

import dataclasses
import math
import string

import jax
import numpy as np
import pytest
import scipy.stats
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jamjax
from jamjax import Scene, SceneError


def assert_one_line_error(err: SceneError, *needles: str) -> str:
    """The message is one non-empty line and contains every needle."""
    msg = str(err)
    assert msg and msg == msg.strip(), repr(msg)
    assert not any(c in msg for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"), repr(msg)
    assert len(msg.splitlines()) == 1, repr(msg)
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"
    return msg


@pytest.fixture(scope="module")
def bidisperse():
    return Scene.preset("bidisperse")


# --------------------------------------------------------------------------- bad values


# (preset, overrides, substrings the message must hold: field, value, what is allowed)
BI, POLY, MONO = "bidisperse", "polydisperse", "monodisperse"
BAD_UPDATES = [
    (BI, {"particles.radii_um": [-1.0, 0.95]}, ["particles.radii_um[0]", "-1.0", "(0, inf)"]),
    (BI, {"particles.radii_um": [1.05, 0]}, ["particles.radii_um[1]", "= 0", "(0, inf)"]),
    (MONO, {"particles.radii_um": -2.5}, ["particles.radii_um[0]", "-2.5", "> 0"]),
    (BI, {"particles.radii_um": [math.nan, 0.95]}, ["particles.radii_um[0]", "nan", "finite"]),
    (BI, {"particles.radii_um": [math.inf, 0.95]}, ["particles.radii_um[0]", "inf", "finite"]),
    (BI, {"particles.radii_um": [10**400, 0.95]}, ["particles.radii_um[0]", "1000000", "finite"]),
    (BI, {"particles.radii_um": "big"}, ["particles.radii_um", "'big'", "list of numbers"]),
    (BI, {"particles.radii_um": [1.0, 2.0, 3.0]}, ["particles.radii_um", "[1.0, 2.0, 3.0]", "2 value"]),
    (BI, {"particles.radii_um": [[1.0], [2.0]]}, ["particles.radii_um[0]", "[1.0]", "number"]),
    (BI, {"particles.n": 1}, ["particles.n", "= 1", "[2, "]),
    (BI, {"particles.n": 0}, ["particles.n", "= 0", "[2, "]),
    (BI, {"particles.n": -5}, ["particles.n", "-5", "[2, "]),
    (BI, {"particles.n": 2.5}, ["particles.n", "2.5", "integer"]),
    (BI, {"particles.n": "many"}, ["particles.n", "'many'", "integer"]),
    (BI, {"particles.n": True}, ["particles.n", "True", "integer"]),
    (BI, {"particles.n": math.nan}, ["particles.n", "nan", "integer"]),
    (BI, {"particles.fractions": [0.6, 0.6]}, ["particles.fractions", "[0.6, 0.6]", "sum to 1"]),
    (BI, {"particles.fractions": [1.5, -0.5]}, ["particles.fractions[0]", "1.5", "[0, 1]"]),
    (BI, {"particles.fractions": [0.5]}, ["particles.fractions", "[0.5]", "2 value"]),
    (BI, {"particles.mean_um": 3.0}, ["particles.mean_um", "3.0", "not used", "'gaussian'"]),
    (BI, {"particles.distribution": "lognormal"},
     ["particles.distribution", "'lognormal'", "one of", "'gaussian'"]),
    (BI, {"particles.distribution": ["gaussian"]}, ["particles.distribution", "['gaussian']", "one of"]),
    (BI, {"particles.distribution": "gaussian"}, ["particles.mean_um", "required", "'gaussian'"]),
    (POLY, {"particles.sd_um": -1.0}, ["particles.sd_um", "-1.0", ">= 0"]),
    (POLY, {"particles.mean_um": 0.0}, ["particles.mean_um", "0.0", "> 0"]),
    (POLY, {"particles.min_um": 4.0}, ["particles.min_um", "4", "bracket", "3.4"]),
    (POLY, {"particles.max_um": "six"}, ["particles.max_um", "'six'", "number"]),
    (BI, {"particles.distribution": "file", "particles.file": 3},
     ["particles.file", "3", "path"]),
    (BI, {"state.pressure_Pa": 0}, ["state.pressure_Pa", "= 0", "(0, inf)"]),
    (BI, {"state.pressure_Pa": -10.0}, ["state.pressure_Pa", "-10.0", "(0, inf)"]),
    (BI, {"state.pressure_Pa": math.nan}, ["state.pressure_Pa", "nan", "finite"]),
    (BI, {"state.pressure_Pa": math.inf}, ["state.pressure_Pa", "inf", "finite"]),
    (BI, {"state.pressure_Pa": "10"}, ["state.pressure_Pa", "'10'", "number", "str"]),
    (BI, {"state.pressure_Pa": 10.0, "state.volume_fraction": 0.6},
     ["state", "pressure_Pa = 10.0", "volume_fraction = 0.6", "exactly one", "both"]),
    (BI, {"state.volume_fraction": -0.1}, ["state.volume_fraction", "-0.1", "(0, 2)"]),
    (BI, {"state.volume_fraction": 0.7, "state.box": "orthorhombic"},
     ["state.box", "'orthorhombic'", "pressure_Pa"]),
    (BI, {"state.box": "weird"}, ["state.box", "'weird'", "'isotropic'"]),
    (BI, {"material.alpha": 0}, ["material.alpha", "= 0", "(0, 10)"]),
    (BI, {"material.alpha": -1}, ["material.alpha", "-1", "(0, 10)"]),
    (BI, {"material.alpha": math.nan}, ["material.alpha", "nan", "finite"]),
    (BI, {"material.alpha": "one"}, ["material.alpha", "'one'", "number"]),
    (BI, {"material.law": "hertz"}, ["material.law", "'hertz'", "'princen'", "'soft_sphere'"]),
    (BI, {"material.exponent": 2.5}, ["material.exponent", "2.5", "soft_sphere"]),
    (BI, {"material.energy_J": 1e-15}, ["material.energy_J", "soft_sphere"]),
    (BI, {"material.law": "soft_sphere", "material.exponent": 1.0},
     ["material.exponent", "1.0", "(1, 11)", "harmonic"]),
    (BI, {"material.law": "soft_sphere", "material.alpha": 1.5},
     ["material.alpha", "1.5", "material.exponent"]),
    (BI, {"material.law": "soft_sphere", "material.energy_J": -1.0},
     ["material.energy_J", "-1.0", "(0, inf)"]),
    (BI, {"material.law": "soft_sphere", "state.body_force_g": 1.0},
     ["material.law", "column", "Princen"]),
    (BI, {"material.interfacial_tension_N_per_m": -9.8e-3},
     ["material.interfacial_tension_N_per_m", "-0.0098", "(0, inf)"]),
    (BI, {"run.dimension": 4}, ["run.dimension", "4", "[2, 3]"]),
    (BI, {"run.precision": "float16"}, ["run.precision", "'float16'", "'float64'"]),
    (BI, {"run.tolerance": 0.0}, ["run.tolerance", "0.0", "(0, 1)"]),
    (BI, {"run.tolerance": 1e-20}, ["run.tolerance", "1e-20", "float64", ">= 1e-13"]),
    (BI, {"run.precision": "float32", "run.tolerance": 1e-8},
     ["run.tolerance", "1e-08", "float32", "float64"]),
    (BI, {"run.seed": -1}, ["run.seed", "-1", "[0, "]),
    (BI, {"run.max_steps": 1e300}, ["run.max_steps", "1e+300", "[1, "]),
    (BI, {"run.protocol": "langevin"}, ["run.protocol", "'langevin'", "'fire'", "'damped_md'"]),
    (BI, {"run.fire_alpha_start": 1.0}, ["run.fire_alpha_start", "1.0", "(0, 1)", "mixing"]),
    (BI, {"run.fire_alpha_start": 0}, ["run.fire_alpha_start", "= 0", "(0, 1)"]),
    (BI, {"material.viscosity_Pa_s": 0}, ["material.viscosity_Pa_s", "= 0", "(0, inf)"]),
    (BI, {"material.density_kg_per_m3": -1}, ["material.density_kg_per_m3", "-1", "(0, inf)"]),
    (BI, {"output.plots": "yes"}, ["output.plots", "'yes'", "true or false"]),
    (BI, {"output.gsd": "all"}, ["output.gsd", "'all'", "'final'"]),
    (BI, {"particles.foo": 1}, ["particles.foo", "unknown key", "radii_um"]),
    (BI, {"foo.bar": 1}, ["foo", "unknown section", "particles"]),
    (BI, {"particles": 3}, ["particles", "section.key"]),
    (BI, {"run.seed.x": 3}, ["run.seed.x", "section.key"]),
    (BI, {3: 3}, ["3", "section.key"]),
]


@pytest.mark.parametrize("preset, overrides, needles", BAD_UPDATES,
                         ids=[f"{i}-{p}-{'+'.join(map(str, o))}"
                              for i, (p, o, _) in enumerate(BAD_UPDATES)])
def test_updated_refuses_bad_values(preset, overrides, needles):
    scene = Scene.preset(preset)
    with pytest.raises(SceneError) as err:
        scene.updated(overrides)
    assert_one_line_error(err.value, *needles)


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


_STATE = {"pressure_Pa": 10.0}
BAD_DICTS = [
    (None, ["scene", "table of sections", "NoneType"]),
    ([1, 2], ["scene", "table of sections", "list"]),
    ({}, ["state", "missing", "pressure_Pa", "volume_fraction"]),
    ({"state": {}}, ["state", "none is set", "body_force_g", "pressure_Pa", "volume_fraction"]),
    ({"state": 3}, ["state = 3", "table"]),
    ({"state": _STATE, "particles": [1]}, ["particles = [1]", "table"]),
    ({"state": _STATE, "name": {}}, ["name", "unknown section", "particles, material"]),
    ({"state": _STATE, "Particles": {}}, ["Particles", "unknown section"]),
    ({"state": {**_STATE, "temperature_K": 300}}, ["state.temperature_K", "unknown key", "pressure_Pa"]),
    ({"state": _STATE, "particles": {"a\nb": 1}}, ["particles.'a\\nb'", "unknown key"]),
    ({"state": _STATE, "x\ny": {}}, ["'x\\ny'", "unknown section"]),
    ({"state": _STATE, "particles": {"distribution": "monodisperse"}}, ["particles.radii_um", "required"]),
    ({"state": _STATE, "particles": {"n": 10, "radii_um": [1.0, 1.0], "fractions": [1.0]}},
     ["particles.fractions", "[1.0]", "2 value"]),
]


@pytest.mark.parametrize("data, needles", BAD_DICTS, ids=[str(i) for i in range(len(BAD_DICTS))])
def test_from_dict_refuses_bad_structure(data, needles):
    with pytest.raises(SceneError) as err:
        Scene.from_dict(data)
    assert_one_line_error(err.value, *needles)


def test_sections_refuse_wrong_objects():
    with pytest.raises(SceneError) as err:
        Scene(particles={"n": 3})
    assert_one_line_error(err.value, "particles", "jamjax.Particles", "dict")
    with pytest.raises(SceneError) as err:
        jamjax.Particles(n=2000, distribution="monodisperse", radii_um=[0.0])
    assert_one_line_error(err.value, "particles.radii_um[0]", "(0, inf)")


_PRESET_TEXT = Scene.preset("bidisperse").to_toml()

# (file content, substrings the message must hold besides the file's path where marked)
BAD_FILES = [
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", ["not a scene file", "UTF-8"]),
    (bytes(range(256)), ["not a scene file", "UTF-8"]),
    (b"\xef\xbb\xbf[state]\npressure_Pa = 1\n", ["not a TOML scene file"]),  # BOM
    (b"[state]\npressure_Pa = 10\x00\n", ["not a TOML scene file"]),
    (b"[particles]\nn = ", ["not a TOML scene file"]),
    (_PRESET_TEXT[: _PRESET_TEXT.index("radii_um = [") + 14].encode(), ["not a TOML scene file"]),
    (_PRESET_TEXT[: _PRESET_TEXT.index("[run]") + 3].encode(), ["not a TOML scene file"]),
    (b"hello world\n", ["not a TOML scene file"]),
    (b'{"state": {"pressure_Pa": 10}}', ["not a TOML scene file"]),
    (b"[state]\npressure_Pa = 10\npressure_Pa = 20\n", ["not a TOML scene file"]),
    (b"v = " + b"[" * 5000 + b"]" * 5000, ["not a usable TOML scene file"]),
    (b"[particles]\nn = " + b"1" * 5000 + b"\n", ["not a usable TOML scene file"]),
    (b"", ["state", "missing"]),
    (b"# only a comment\n", ["state", "missing"]),
    (b"particles = 3\n[state]\npressure_Pa = 1\n", ["particles = 3", "table"]),
    (b"[state]\npressure_Pa = nan\n", ["state.pressure_Pa", "nan", "finite"]),
    (b"[state]\npressure_Pa = -inf\n", ["state.pressure_Pa", "-inf", "finite"]),
    (b"[state]\npressure_Pa = -5.0\n", ["state.pressure_Pa", "-5.0", "(0, inf)"]),
    (b"[state]\npressure_Pa = 10\nvolume_fraction = 0.6\n", ["state", "both"]),
    (b"[state]\npressure_Pa = 10\n[particles]\nn = 10\ndistribution = 'monodisperse'\n"
     b"radii_um = [-1.0]\n", ["particles.radii_um[0]", "-1.0", "(0, inf)"]),
    (b"[state]\npressure_Pa = 10\n[run]\nseed = 1979-05-27T07:32:00Z\n",
     ["run.seed", "datetime", "integer"]),
    (b"[state]\npressure_Pa = 10\n[material]\nalpha = 0.0\n", ["material.alpha", "0.0", "(0, 10)"]),
    (b"[state]\npressure_Pa = 10\n[outputs]\nplots = true\n", ["outputs", "unknown section"]),
    (b"[state]\npressure_Pa = 10\n[particles]\n\"a\\nb\" = 1\n", ["particles.'a\\nb'", "unknown key"]),
    (b"[state]\npressure_Pa = 10\n[[particles]]\nn = 3\n", ["particles = [{'n': 3}]", "table"]),
]


@pytest.mark.parametrize("content, needles", BAD_FILES, ids=[str(i) for i in range(len(BAD_FILES))])
def test_from_toml_refuses_bad_files(tmp_path, content, needles):
    path = tmp_path / "scene.toml"
    path.write_bytes(content)
    with pytest.raises(SceneError) as err:
        Scene.from_toml(path)
    msg = assert_one_line_error(err.value, *needles)
    if "UTF-8" in msg or "TOML" in msg:
        assert str(path) in msg


def test_from_toml_missing_file_and_directory(tmp_path):
    missing = tmp_path / "nowhere.toml"
    with pytest.raises(SceneError) as err:
        Scene.from_toml(missing)
    assert_one_line_error(err.value, str(missing), "no such scene file", "bidisperse")
    with pytest.raises(SceneError) as err:
        Scene.from_toml(tmp_path)
    assert_one_line_error(err.value, str(tmp_path), "directory")


def test_unknown_preset():
    with pytest.raises(SceneError) as err:
        Scene.preset("tridisperse")
    assert_one_line_error(err.value, "'tridisperse'", "unknown preset", "bidisperse, polydisperse")
    with pytest.raises(SceneError) as err:
        jamjax.load_scene("tridisperse")  # not a preset, so read as a path
    assert_one_line_error(err.value, "tridisperse", "no such scene file")


# --------------------------------------------------------------------------- presets


def test_bidisperse_preset():
    s = Scene.preset("bidisperse")
    assert s.name == "bidisperse"
    assert s.particles.n == 2000
    assert s.particles.distribution == "bidisperse"
    assert s.particles.radii_um == (1.05, 0.95)
    assert s.particles.fractions == (0.5, 0.5)
    assert s.state.pressure_Pa == 10.0 and s.state.volume_fraction is None and s.fixed_pressure
    assert s.material.alpha == 1.0
    assert s.material.interfacial_tension_N_per_m == 9.8e-3
    assert s.run.dimension == 3 and s.run.precision == "float64"
    assert s.particles.size_ratio == pytest.approx(1.05 / 0.95)


def test_polydisperse_and_experiment_presets():
    poly = Scene.preset("polydisperse")
    p = poly.particles
    assert (p.n, p.distribution) == (2000, "gaussian")
    assert (p.mean_um, p.sd_um, p.min_um, p.max_um) == (3.4, 1.44, 1.0, 6.6)
    assert p.radii_um is None and p.fractions is None
    assert poly.state.pressure_Pa == 10.0
    exp = Scene.preset("experiment")
    assert exp.state.pressure_Pa == 125.0 and exp.state.volume_fraction is None
    # experiment = polydisperse at 125 Pa, nothing else different
    assert dataclasses.replace(poly.updated({"state.pressure_Pa": 125.0}), name="experiment") == exp


def test_presets_listed():
    assert {"bidisperse", "polydisperse", "experiment"} <= set(jamjax.PRESETS)
    for name in jamjax.PRESETS:
        assert Scene.preset(name).name == name


def test_bidisperse_radii_are_exactly_half_and_half(bidisperse, key):
    radii = jamjax.sample_radii_um(bidisperse.particles, key)
    values, counts = np.unique(radii, return_counts=True)
    np.testing.assert_array_equal(values, [0.95, 1.05])
    np.testing.assert_array_equal(counts, [1000, 1000])
    # uneven counts: largest remainders, total exactly n
    odd = bidisperse.updated({"particles.n": 7, "particles.fractions": [0.3, 0.7]})
    values, counts = np.unique(jamjax.sample_radii_um(odd.particles, key), return_counts=True)
    np.testing.assert_array_equal(counts, [5, 2])  # 0.95 µm: 4.9 -> 5; 1.05 µm: 2.1 -> 2


def test_gaussian_radii_follow_the_truncated_normal(key):
    p = Scene.preset("polydisperse").particles
    radii = np.asarray(jamjax.sample_radii_um(p, key))
    assert radii.shape == (2000,)
    assert radii.min() >= 1.0 and radii.max() <= 6.6
    law = scipy.stats.truncnorm((1.0 - 3.4) / 1.44, (6.6 - 3.4) / 1.44, loc=3.4, scale=1.44)
    stderr = law.std() / np.sqrt(radii.size)
    assert abs(radii.mean() - law.mean()) < 4 * stderr, (radii.mean(), law.mean(), stderr)
    assert abs(radii.std() - law.std()) < 0.1 * law.std()
    assert scipy.stats.kstest(radii, law.cdf).pvalue > 1e-3
    # both ends of the truncated range are populated (not clipped to a narrower band)
    assert radii.min() < 1.2 and radii.max() > 6.2
    again = np.asarray(jamjax.sample_radii_um(p, key))
    np.testing.assert_array_equal(radii, again)
    other = np.asarray(jamjax.sample_radii_um(p, jax.random.PRNGKey(1)))
    assert not np.array_equal(radii, other)


# --------------------------------------------------------------------------- TOML round trip


def _round_trip(scene: Scene, tmp_path) -> Scene:
    path = tmp_path / f"{scene.name}.toml"
    path.write_text(scene.to_toml(), encoding="utf-8")
    return Scene.from_toml(path)


@pytest.mark.parametrize("name", jamjax.PRESETS)
def test_presets_round_trip_through_toml(tmp_path, name):
    scene = Scene.preset(name)
    assert _round_trip(scene, tmp_path) == scene


@pytest.mark.parametrize("overrides", [
    {"state.volume_fraction": 0.64},
    {"particles.distribution": "gaussian", "particles.mean_um": 2.0, "particles.sd_um": 0.3},
    {"particles.distribution": "file", "particles.file": 'd:\\radii "x"\n\ttab\x7fé😀.txt'},
    {"run.precision": "float32", "run.tolerance": 1e-4, "run.seed": 2**63 - 1, "run.dimension": 2},
    {"output.plots": False, "output.gsd": "none", "material.alpha": 0.5,
     "material.interfacial_tension_N_per_m": 0.1 + 0.2},
    {"state.box": "orthorhombic", "particles.radii_um": [1 / 3, 2.0]},
])
def test_variants_round_trip_through_toml(tmp_path, bidisperse, overrides):
    scene = bidisperse.updated(overrides)
    back = _round_trip(scene, tmp_path)
    assert back == scene
    for dotted, value in overrides.items():
        section, key = dotted.split(".")
        got = getattr(getattr(back, section), key)
        assert (tuple(value) if isinstance(value, list) else value) == got


def test_round_trip_keeps_values_not_defaults(tmp_path, bidisperse):
    """Guards the round-trip test: to_toml must write every value, not rely on defaults."""
    scene = bidisperse.updated({"particles.n": 37, "run.seed": 5, "run.max_steps": 123})
    text = scene.to_toml()
    assert "n = 37" in text and "seed = 5" in text and "max_steps = 123" in text
    assert _round_trip(scene, tmp_path) != bidisperse


# --------------------------------------------------------------------------- overrides


def test_parse_overrides_types():
    got = jamjax.parse_overrides([
        "particles.n=500", "state.pressure_Pa = 12.5", "material.alpha=1e-1",
        "particles.radii_um=[1.0, 2]", "output.plots=false", "particles.distribution=gaussian",
        'run.precision="float32"', "particles.file=radii file.txt", "run.seed=-3",
    ])
    assert got == {
        "particles.n": 500, "state.pressure_Pa": 12.5, "material.alpha": 0.1,
        "particles.radii_um": [1.0, 2], "output.plots": False, "particles.distribution": "gaussian",
        "run.precision": "float32", "particles.file": "radii file.txt", "run.seed": -3,
    }
    assert type(got["particles.n"]) is int and type(got["state.pressure_Pa"]) is float
    assert type(got["output.plots"]) is bool and type(got["particles.radii_um"][1]) is int
    # the last of repeated keys wins, as on a command line
    assert jamjax.parse_overrides(["particles.n=5", "particles.n=6"]) == {"particles.n": 6}


@pytest.mark.parametrize("item", ["particlesn=500", "particles.n", "=3", ".n=3", "particles.=3",
                                  "run.seed.x=1", "particles n=3", ""])
def test_parse_overrides_refuses_bad_syntax(item):
    with pytest.raises(SceneError) as err:
        jamjax.parse_overrides([item])
    assert_one_line_error(err.value, "--set", repr(item), "section.key=value")


def test_parse_overrides_unparsable_values_become_strings_then_fail_validation(bidisperse):
    got = jamjax.parse_overrides(["particles.n=" + "9" * 5000, "particles.radii_um=[1.0, 2"])
    assert got["particles.radii_um"] == "[1.0, 2"
    with pytest.raises(SceneError) as err:
        bidisperse.updated(got)
    assert_one_line_error(err.value, "particles.n", "integer")


def test_updated_changes_only_what_is_set(bidisperse):
    s = bidisperse.updated({"particles.n": 500, "material.alpha": 1.5})
    assert s.particles.n == 500 and s.material.alpha == 1.5
    assert s.particles.radii_um == bidisperse.particles.radii_um
    assert s.state == bidisperse.state and s.run == bidisperse.run
    assert s.name == bidisperse.name
    assert bidisperse.particles.n == 2000  # the original is untouched


def test_volume_fraction_replaces_pressure(bidisperse):
    s = bidisperse.updated({"state.volume_fraction": 0.64})
    assert s.state.pressure_Pa is None and s.state.volume_fraction == 0.64
    assert not s.fixed_pressure
    assert "pressure_Pa" not in s.to_toml()
    back = s.updated({"state.pressure_Pa": 50.0})
    assert back.state.volume_fraction is None and back.state.pressure_Pa == 50.0


def test_changing_distribution_drops_the_old_keys(bidisperse):
    g = bidisperse.updated({"particles.distribution": "gaussian", "particles.mean_um": 2.0,
                            "particles.sd_um": 0.5})
    assert g.particles.radii_um is None and g.particles.fractions is None
    assert (g.particles.mean_um, g.particles.sd_um) == (2.0, 0.5)
    assert g.particles.min_um is not None and g.particles.min_um < 2.0 < g.particles.max_um
    b = Scene.preset("polydisperse").updated({
        "particles.distribution": "bidisperse", "particles.radii_um": [1.2, 0.8],
        "particles.fractions": [0.25, 0.75]})
    p = b.particles
    assert (p.mean_um, p.sd_um, p.min_um, p.max_um) == (None, None, None, None)
    assert p.radii_um == (1.2, 0.8) and p.fractions == (0.25, 0.75)
    m = bidisperse.updated({"particles.distribution": "monodisperse", "particles.radii_um": [1.0]})
    assert m.particles.fractions is None and m.particles.size_ratio == 1.0


def test_load_scene_applies_overrides(tmp_path, bidisperse):
    path = tmp_path / "mine.toml"
    path.write_text(bidisperse.to_toml())
    s = jamjax.load_scene(str(path), {"particles.n": 64})
    assert s.name == "mine" and s.particles.n == 64
    assert jamjax.load_scene("bidisperse") == bidisperse
    assert jamjax.load_scene(bidisperse.to_dict()).particles == bidisperse.particles


# --------------------------------------------------------------------------- property tests

_KNOWN = {s: sorted(v) for s, v in Scene.preset("bidisperse").to_dict().items()}
_KNOWN["particles"] += ["mean_um", "sd_um", "min_um", "max_um", "file"]
_KNOWN["state"] += ["volume_fraction"]
# mostly real sections and keys, so that most edits reach the value checks
_SECTION = st.sampled_from([*_KNOWN] * 4 + ["Particles", "extra", "\x1c"]) | st.text(max_size=6)
_RAW_LITERALS = ["1979-05-27T07:32:00Z", "1979-05-27", "07:32:00", "0x1F", "0o17", "0b101",
                 "1_000", "+inf", "-nan", "nan", "'literal'", '"""multi\nline"""', "[]", "{}",
                 "[1, 'a']", "1e400", "-0.0", "9223372036854775808", '"gaussian"',
                 '"monodisperse"', '"file"', '"float32"', '"orthorhombic"', "[0.5, 0.5]"]


def _toml_string(s: str) -> str:
    out = []
    for c in s:
        if c in '"\\':
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


_scalar = (st.integers(-3, 3000) | st.integers() | st.floats(allow_nan=True, allow_infinity=True)
           | st.floats(-10, 10) | st.integers(-10**400, 10**400)
           | st.booleans() | st.text(max_size=8)
           | st.sampled_from(["gaussian", "bidisperse", "monodisperse", "file", "float32",
                              "isotropic", "orthorhombic", "none"]))
_value = st.recursive(_scalar, lambda inner: st.lists(inner, max_size=3)
                      | st.dictionaries(st.text(string.ascii_letters, min_size=1, max_size=4),
                                        inner, max_size=2), max_leaves=5)


def _render(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(map(_render, v)) + "]"
    return "{" + ", ".join(f"{_toml_string(k)} = {_render(x)}" for k, x in v.items()) + "}"


@st.composite
def toml_documents(draw) -> bytes:
    """A preset with random edits (keys set to random values or deleted, random sections),
    sometimes cut short or with random characters spliced in; or plain random bytes."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=200))
    doc = Scene.preset(draw(st.sampled_from(jamjax.PRESETS))).to_dict()
    for _ in range(draw(st.integers(0, 4))):
        section = draw(_SECTION)
        known = _KNOWN.get(section, ["n"])
        key = draw(st.sampled_from(known * 4 + ["a\nb"]) | st.text(max_size=5))
        action = draw(st.integers(0, 5))
        if action == 0:
            doc.get(section, {}).pop(key, None)
        elif action == 1:
            doc.pop(section, None)
        else:
            value = draw(st.floats(-10, 10) | st.integers(-3, 3) | _value
                         | st.sampled_from(_RAW_LITERALS).map(_RawLiteral))
            doc.setdefault(section, {})[key] = value
    lines = []
    for section, values in doc.items():
        lines.append(f"[{_toml_string(section)}]" if isinstance(values, dict) else
                     f"{_toml_string(section)} = {_render(values)}")
        for key, v in values.items():
            text = v.text if isinstance(v, _RawLiteral) else _render(v)
            lines.append(f"{_toml_string(key)} = {text}")
    text = "\n".join(lines) + "\n"
    mutation = draw(st.integers(0, 7))
    if mutation == 0:
        text = text[: draw(st.integers(0, len(text)))]
    elif mutation == 1:
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.text(max_size=5)) + text[at:]
    data = text.encode("utf-8", "surrogatepass")
    if mutation == 2:
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.binary(min_size=1, max_size=3)) + data[at:]
    return data


class _RawLiteral:
    def __init__(self, text: str):
        self.text = text


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # the file is rewritten
@given(content=toml_documents())
def test_any_file_gives_a_scene_or_a_one_line_scene_error(tmp_path, content):
    path = tmp_path / "random.toml"
    path.write_bytes(content)
    try:
        scene = Scene.from_toml(path)
    except SceneError as err:
        assert_one_line_error(err)
    else:
        assert isinstance(scene, Scene)
        assert _round_trip(scene, tmp_path) == scene  # valid scenes survive to_toml


@settings(max_examples=150, deadline=None)
@given(overrides=st.dictionaries(
    st.sampled_from([f"{s}.{k}" for s, keys in _KNOWN.items() for k in keys]
                    + ["particles.x", "foo.n", "particles", "a.b.c"]) | st.text(max_size=6),
    _value | st.none() | st.tuples(st.floats(), st.floats()), max_size=3))
def test_any_override_gives_a_scene_or_a_one_line_scene_error(overrides):
    try:
        scene = Scene.preset("bidisperse").updated(overrides)
    except SceneError as err:
        assert_one_line_error(err)
    else:
        assert Scene.from_dict(scene.to_dict(), name=scene.name) == scene


def test_soft_sphere_keys_units_and_switching_back(tmp_path):
    """material.law = "soft_sphere": exponent defaults to 2 (α = a − 1 for the engines), ε
    (energy_J) sets the reduced units (pressure unit ε/⟨R⟩³); switching the law back to
    Princen drops the soft sphere's keys; the scene round-trips through TOML."""
    s = jamjax.Scene.preset("bidisperse").updated({"material.law": "soft_sphere"})
    assert s.material.exponent == 2.0 and s.material.force_exponent == 1.0
    assert s.material.units(1.0) == jamjax.Units(1.0, 9.8e-3)       # default ε = σ⟨R⟩²
    h = s.updated({"material.exponent": 2.5, "material.energy_J": 2e-15})
    assert h.material.force_exponent == 1.5
    u = h.material.units(2.0)
    assert u.energy_J == pytest.approx(2e-15) and u.pressure_Pa == pytest.approx(2e-15 / 8e-18)
    path = tmp_path / "soft.toml"
    path.write_text(h.to_toml())
    again = jamjax.Scene.from_toml(path)
    assert again.material == h.material
    back = h.updated({"material.law": "princen"})
    assert back.material.exponent is None and back.material.energy_J is None
    assert back.material.force_exponent == 1.0
