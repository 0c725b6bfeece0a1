"""The ``jamjax jam`` command: bad input is one ``jamjax: error:`` line and exit status 2 before
anything is computed; a real (tiny) run writes the SPEC §3 results, and output directories are
protected against being overwritten by a different run."""

import json
import os
import shutil
import subprocess
import sys

import gsd.hoomd
import numpy as np
import pytest

import jamjax
from jamjax.apps.cli import main

# 64 equal discs in 2D at 100 Pa: jams in ~1600 FIRE steps, a few seconds on a 2-core CPU.
TINY = ["--set", "particles.n=64", "--set", "run.dimension=2", "--set", "state.pressure_Pa=100"]
SUMMARY_KEYS = {"phi", "Z", "Z_no_rattlers", "n_rattlers", "pressure_Pa", "pressure_reduced",
                "max_force_residual", "steps", "converged", "wall_s", "alpha", "n_particles", "seed",
                "fit_n", "fit_n_err"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def one_error_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("jamjax: error: "), err
    assert "Traceback" not in err
    return lines[0]


def run_cli(capsys, *args):
    rc = main(["jam", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


# --------------------------------------------------------------------------- bad input


@pytest.fixture
def bad_files(tmp_path):
    (tmp_path / "text.toml").write_text("this is [not toml\n")
    (tmp_path / "binary.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    (tmp_path / "negative.toml").write_text("[state]\npressure_Pa = -4.0\n")
    return tmp_path


@pytest.mark.parametrize("args, needles", [
    (["tridisperse"], ["tridisperse", "no such scene file", "bidisperse"]),
    (["{dir}/missing.toml"], ["missing.toml", "no such scene file"]),
    (["{dir}/text.toml"], ["text.toml", "not a TOML scene file"]),
    (["{dir}/binary.toml"], ["binary.toml", "not a scene file"]),
    (["{dir}/negative.toml"], ["state.pressure_Pa = -4.0", "(0, inf)"]),
    (["{dir}"], ["is a directory"]),
    (["monodisperse", "--set", "particlesn=64"], ["--set 'particlesn=64'", "section.key=value"]),
    (["monodisperse", "--set", "particles.n"], ["--set 'particles.n'", "section.key=value"]),
    (["monodisperse", "--set", "material.alpha=-1"], ["material.alpha = -1", "(0, 10)"]),
    (["monodisperse", "--set", "particles.n=1"], ["particles.n = 1", "[2, "]),
    (["monodisperse", "--set", "state.pressure_Pa=nan"], ["state.pressure_Pa = nan", "finite"]),
    (["monodisperse", "--set", "particles.radii_um=[0]"], ["particles.radii_um[0] = 0", "(0, inf)"]),
    (["monodisperse", "--set", "particles.colour=red"], ["particles.colour", "unknown key"]),
    (["monodisperse", "--set", "physics.g=9.8"], ["physics", "unknown section"]),
    (["monodisperse", "--set", "run.precision=float16"], ["run.precision = 'float16'", "'float64'"]),
    (["monodisperse", "--set", "state.volume_fraction=0.9", "--set", "state.pressure_Pa=10"],
     ["state", "exactly one", "both"]),
])
def test_bad_input_is_one_line_and_exit_2(capsys, bad_files, args, needles):
    out_dir = bad_files / "out"
    rc, out, err = run_cli(capsys, *[a.format(dir=bad_files) for a in args], "--out", out_dir,
                           "--quiet")
    line = one_error_line(err)
    for needle in needles:
        assert needle in line, line
    assert rc == 2
    assert out == ""
    assert not out_dir.exists()  # refused before anything was computed or written


def test_subprocess_bad_scene_exit_2_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "jamjax", "jam", "monodisperse", "--set",
         "particles.radii_um=[-1.0]", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    line = one_error_line(proc.stderr)
    assert "particles.radii_um[0] = -1.0" in line
    assert proc.stdout == ""
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- a real run


@pytest.fixture(scope="module")
def jammed(tmp_path_factory):
    out = tmp_path_factory.mktemp("jam") / "out"
    args = ["jam", "monodisperse", *TINY, "--out", str(out), "--quiet"]
    rc = main(args)
    return {"rc": rc, "out": out, "args": args,
            "summary": json.loads((out / "summary.json").read_text()) if rc == 0 else None}


def test_run_succeeds_and_writes_all_outputs(jammed):
    assert jammed["rc"] == 0
    out = jammed["out"]
    names = {p.name for p in out.iterdir()}
    assert {"summary.json", "contacts.npz", "packing.gsd", "pf.png", "network.png"} <= names
    # assembled under a temporary name and renamed: nothing half-written is left beside it
    assert [p.name for p in out.parent.iterdir()] == ["out"]
    for png in ("pf.png", "network.png"):
        data = (out / png).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000
    modes = {name: (out / name).stat().st_mode & 0o777 for name in names}
    assert len(set(modes.values())) == 1, modes  # all results readable alike (gsd makes 0640)


def test_summary_holds_the_spec_keys_and_the_target_pressure(jammed):
    s = jammed["summary"]
    assert SUMMARY_KEYS <= set(s)
    assert s["converged"] is True
    assert s["pressure_Pa"] == pytest.approx(100.0, rel=1e-6)
    assert s["n_particles"] == 64 and s["seed"] == 0 and s["alpha"] == 1.0
    assert isinstance(s["steps"], int) and s["steps"] > 0 and s["wall_s"] > 0
    assert s["max_force_residual"] <= 1e-8  # the scene's relative tolerance
    assert 0 <= s["n_rattlers"] < 64
    # compressed discs: near-monodisperse discs jam at φ ≈ 0.82–0.84 (higher where they order),
    # and are isostatic or more (4 - O(1/N))
    assert 0.80 < s["phi"] < 1.0
    assert s["Z_no_rattlers"] >= 4 - 2 / 64 and s["Z_no_rattlers"] >= s["Z"] - 1e-12
    assert s["pressure_reduced"] == pytest.approx(100.0 * 1e-6 / 9.8e-3, rel=1e-6)  # Π⟨R⟩/σ
    assert np.isfinite(s["fit_n"]) and s["fit_n_err"] > 0


def test_contacts_balance_and_give_the_pressure(jammed):
    s = jammed["summary"]
    with np.load(jammed["out"] / "contacts.npz") as z:
        i, j, force, area, branch, box = (z[k] for k in ("i", "j", "force", "area", "branch", "box"))
    nc = i.size
    assert j.shape == force.shape == area.shape == (nc,) and branch.shape == (nc, 2)
    assert 2 * nc / 64 == pytest.approx(s["Z"])
    assert np.all(i != j) and i.min() >= 0 and max(i.max(), j.max()) < 64
    assert np.all(force > 0) and np.all(area > 0)
    dist = np.linalg.norm(branch, axis=1)
    assert np.all((dist > 1.5) & (dist < 2.0))  # 1 µm droplets, overlapping (µm)
    # virial from the file, in SI: Π = Σ f |b| / (d A ⟨R⟩) for discs of radius ⟨R⟩ = 1 µm
    pressure = np.sum(force * dist * 1e-6) / (2 * np.prod(box * 1e-6) * 1e-6)
    assert pressure == pytest.approx(100.0, rel=1e-6)
    # force balance on every droplet: Σ_j f_ij b̂_ij = 0 relative to the mean force
    net = np.zeros((64, 2))
    fvec = (force / dist)[:, None] * branch
    np.add.at(net, i, -fvec)
    np.add.at(net, j, fvec)
    assert np.max(np.linalg.norm(net, axis=1)) / force.mean() < 1e-7


def test_gsd_frame_is_readable_in_micrometres(jammed):
    with np.load(jammed["out"] / "contacts.npz") as z:
        box, nc = z["box"], z["i"].size
    with gsd.hoomd.open(str(jammed["out"] / "packing.gsd"), "r") as traj:
        assert len(traj) == 1
        frame = traj[0]
    assert frame.particles.N == 64
    assert frame.configuration.dimensions == 2
    np.testing.assert_allclose(frame.configuration.box[:2], box, rtol=1e-6)
    np.testing.assert_allclose(frame.particles.diameter, 2.0, rtol=1e-6)
    pos = frame.particles.position
    assert np.all(np.abs(pos[:, :2]) <= box / 2 * (1 + 1e-6)) and np.all(pos[:, 2] == 0)
    assert frame.bonds.N == nc


def test_same_command_again_reruns_the_same_run(jammed, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(jammed["out"], out)
    rc, stdout, err = run_cli(capsys, "monodisperse", *TINY, "--out", out, "--quiet")
    assert rc == 0, err
    assert str(out) in stdout and "converged" in stdout
    again = json.loads((out / "summary.json").read_text())
    for k in ("phi", "Z", "steps", "pressure_Pa", "seed"):
        assert again[k] == jammed["summary"][k], k  # seeded: the same packing


def test_different_run_into_the_same_directory_needs_force(jammed, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(jammed["out"], out)
    before = (out / "summary.json").read_bytes()
    rc, stdout, err = run_cli(capsys, "monodisperse", *TINY, "--set", "run.seed=3", "--out", out,
                              "--quiet")
    line = one_error_line(err)
    assert rc == 2 and stdout == ""
    assert str(out) in line and "--force" in line
    assert (out / "summary.json").read_bytes() == before  # untouched
    rc, stdout, err = run_cli(capsys, "monodisperse", *TINY, "--set", "run.seed=3", "--out", out,
                              "--quiet", "--force")
    assert rc == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["seed"] == 3 and s["converged"]
    assert s["phi"] != jammed["summary"]["phi"]  # a different packing
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # the old one is gone, no leftovers


@pytest.mark.parametrize("where", ["file/sub", "file/sub/deeper", "file"])
def test_unwritable_output_location_is_one_line(tmp_path, capsys, where):
    (tmp_path / "file").write_text("a regular file\n")
    out = tmp_path / where
    rc, stdout, err = run_cli(capsys, "monodisperse", *TINY, "--out", out, "--quiet")
    line = one_error_line(err)
    assert rc == 2 and stdout == ""
    assert str(tmp_path / "file") in line
    assert "exists" not in line or where == "file"  # not mkdir's misleading "File exists"
    assert (tmp_path / "file").read_text() == "a regular file\n"


def test_version_and_affinity(tmp_path):
    """``jamjax --version`` names the package's version; a run leaves the process free to use
    every core it was given (no affinity of its own)."""
    proc = subprocess.run([sys.executable, "-m", "jamjax", "--version"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"jamjax {jamjax.__version__}"
    if hasattr(os, "sched_getaffinity"):
        before = os.sched_getaffinity(0)
        assert main(["jam", "monodisperse", *TINY, "--out", str(tmp_path / "o"), "--quiet"]) == 0
        assert os.sched_getaffinity(0) == before


def test_a_whole_jam_on_the_jax_backend(tmp_path):
    """`jamjax jam --set run.backend=jax` (128 discs: jax-md's cell list on the device): the
    reference engine runs the whole protocol to the same criteria; summary.json says which
    engine ran (numba for ``auto`` on CPU), and the two reach the same packing."""
    out = {}
    for backend in ("jax", "auto"):
        d = tmp_path / backend
        assert main(["jam", "monodisperse", *TINY, "--set", "particles.n=128", "--set",
                     f"run.backend={backend}", "--out", str(d), "--quiet"]) == 0
        out[backend] = json.loads((d / "summary.json").read_text())
    s = out["jax"]
    assert s["backend"] == "jax" and out["auto"]["backend"] == "numba"
    assert s["converged"] and s["max_force_residual"] <= 1e-8
    assert s["pressure_Pa"] == pytest.approx(100.0, rel=1e-6)
    assert s["phi"] == pytest.approx(out["auto"]["phi"], abs=2e-3)
    assert s["Z_no_rattlers"] == pytest.approx(out["auto"]["Z_no_rattlers"], abs=0.05)


def test_scene_values_reach_the_run(jammed):
    """The overrides given with --set are the scene that ran (not the preset's 256 droplets)."""
    spec = jammed["summary"]["scene_spec"]
    assert spec["particles"]["n"] == 64 and spec["run"]["dimension"] == 2
    assert spec["state"] == {"pressure_Pa": 100.0, "box": "isotropic"}
    scene = jamjax.Scene.from_toml(jammed["out"] / "scene.toml")
    assert scene.to_dict() == spec


def test_output_mechanics_adds_the_moduli_and_modes_png(tmp_path):
    """`--set output.mechanics=true` on a 3D harmonic soft-sphere jam: summary.json gains
    bulk_modulus_Pa, shear_modulus_Pa, n_zero_modes (0: rigid), the law's keys and the units
    (ε/⟨R⟩³ at the default ε = σ⟨R⟩², i.e. 9800 Pa); modes.png is written; the moduli are
    jamjax.mechanics' on the packing read back from the directory."""
    from jamjax import mechanics

    out = tmp_path / "m"
    assert main(["jam", "bidisperse", "--set", "particles.n=128", "--set",
                 "material.law=soft_sphere", "--set", "output.mechanics=true", "--out", str(out),
                 "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["law"] == "soft_sphere" and s["exponent"] == 2.0 and s["alpha"] == 1.0
    assert s["n_zero_modes"] == 0 and s["converged"]
    assert s["bulk_modulus_Pa"] > s["shear_modulus_Pa"] > 0
    p = jamjax.io.read_results(out)
    assert p.law == "soft_sphere" and p.exponent == 2.0
    m = mechanics.moduli(p)
    assert s["bulk_modulus_Pa"] == pytest.approx(m.bulk * 9800.0, rel=1e-6)
    assert s["shear_modulus_Pa"] == pytest.approx(m.shear_Pa, rel=1e-6)
    data = (out / "modes.png").read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 5000
