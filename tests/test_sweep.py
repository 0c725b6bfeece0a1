"""Sweeps: grid × seeds, batched as ensembles, resumable after SIGKILL, failures recorded,
Dask."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from jamjax import SceneError
from jamjax.apps import cli
from jamjax.apps.sweep import load_sweep, plan, run_sweep

SWEEP = """
scene = "bidisperse"
seeds = 2
batch_size = 2
[grid]
"state.pressure_Pa" = [300.0, 1000.0, 3000.0]
[set]
"particles.n" = 32
"run.dimension" = 2
"output.plots" = false
"""


def rows_of(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.pop("wall_s")
    return rows


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    f = d / "sweep.toml"
    f.write_text(SWEEP)
    return f


@pytest.fixture(scope="module")
def reference(sweep_file, tmp_path_factory):
    """The uninterrupted run, in-process."""
    out = tmp_path_factory.mktemp("ref") / "out"
    rows = run_sweep(load_sweep(sweep_file), out, progress=False)
    return out, rows


def env():
    e = dict(os.environ)
    e["JAMJAX_CACHE_DIR"] = ""  # no persistent cache: each process compiles by itself
    return e


def test_grid_times_seeds_in_batches(reference, sweep_file):
    out, rows = reference
    spec = load_sweep(sweep_file)
    assert len(rows) == 6 and all(r["converged"] for r in rows)
    assert plan(spec) == [[0], [1], [2]]  # batch_size 2 = one point (2 seeds) per batch
    assert [r["seed"] for r in rows] == [0, 1, 0, 1, 0, 1]
    for r in rows:
        assert abs(r["pressure_Pa"] / r["state.pressure_Pa"] - 1) < 1e-6
    table = rows_of(out / "results.csv")
    assert len(table) == 6 and set(table[0]) >= {"point", "state.pressure_Pa", "seed", "phi",
                                                 "Z", "Z_no_rattlers", "pressure_Pa", "fit_n",
                                                 "converged", "steps"}
    point = sorted((out / "points").iterdir())[0]
    assert (point / "point.json").exists()
    assert {p.name for p in (point / "seed-0").iterdir()} >= {"summary.json", "contacts.npz",
                                                             "packing.gsd", "scene.toml"}


def test_sigkill_then_restart_equals_an_uninterrupted_run(tmp_path):
    # N = 32 points take milliseconds on a fast CPU: the sweep could finish (results.csv
    # written, the interpreter still exiting) between the poll and the kill. N = 400 makes
    # each point a few hundred ms, so the kill lands between points.
    sweep_file = tmp_path / "kill.toml"
    sweep_file.write_text(SWEEP.replace('"particles.n" = 32', '"particles.n" = 400'))
    ref_out = tmp_path / "ref"
    run_sweep(load_sweep(sweep_file), ref_out, progress=False)      # uninterrupted, in-process
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "jamjax", "sweep", str(sweep_file), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        done = [p for p in (out / "points").glob("p*")] if (out / "points").exists() else []
        if len(done) >= 1:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "results.csv").exists()
    finished = sorted(p.name for p in (out / "points").glob("p*"))
    assert 1 <= len(finished) < 3
    assert subprocess.run(cmd, env=env()).returncode == 0
    assert rows_of(out / "results.csv") == rows_of(ref_out / "results.csv")
    assert not list((out / "points").glob(".*"))  # no temporary leftovers


def test_failed_point_is_recorded_and_the_sweep_goes_on(sweep_file, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SWEEP.replace('"output.plots" = false', '"output.plots" = false\n"run.max_steps" = 400'))
    rows = run_sweep(load_sweep(f), tmp_path / "out", progress=False)
    assert len(rows) == 6
    failed = [r for r in rows if not r["converged"]]
    assert failed and all("step cap" in r["status"] for r in failed)
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "out"), "--quiet"]) == 1


@pytest.mark.parametrize("text, field", [
    ('scene = "bidisperse"\nseeds = 0\n', "sweep.seeds"),
    ('scene = "bidisperse"\ncolour = 1\n', "sweep.colour"),
    ('scene = "bidisperse"\n[grid]\n"state.pressure_Pa" = []\n', "sweep.grid.state.pressure_Pa"),
    ('scene = "bidisperse"\n[grid]\n"state.pressure_Pa" = [1.0, -2.0]\n', "state.pressure_Pa"),
    ('scene = "nosuch"\n', "nosuch"),
    ('this is not toml', "not a TOML sweep file"),
])
def test_bad_sweep_files_give_one_line_errors(tmp_path, capsys, text, field):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(SceneError) as err:
        load_sweep(f)
    assert field in str(err.value) and "\n" not in str(err.value)
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jamjax: error:")


def test_unwritable_output_gives_one_line_error(sweep_file, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert cli.main(["sweep", str(sweep_file), "--out", str(blocker / "out"), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jamjax: error:")


def test_dask_local_cluster_gives_the_same_rows(reference, sweep_file, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        run_sweep(load_sweep(sweep_file), tmp_path / "out", client=client, progress=False)
    assert rows_of(tmp_path / "out" / "results.csv") == rows_of(reference[0] / "results.csv")


def test_a_soft_sphere_sweep_with_mechanics_tabulates_the_moduli(tmp_path):
    """A sweep over the soft sphere's exponent with output.mechanics: results.csv gains
    bulk_modulus_Pa, shear_modulus_Pa and n_zero_modes, equal to each point's summary.json."""
    f = tmp_path / "s.toml"
    f.write_text('scene = "bidisperse"\nseeds = 1\n[grid]\n"material.exponent" = [2.0, 2.5]\n'
                 '[set]\n"particles.n" = 128\n"material.law" = "soft_sphere"\n'
                 '"state.pressure_Pa" = 9.8\n"output.plots" = false\n"output.mechanics" = true\n')
    rows = run_sweep(load_sweep(f), tmp_path / "out", progress=False)
    table = rows_of(tmp_path / "out" / "results.csv")
    assert len(rows) == 2 and all(r["converged"] for r in rows)
    for r in table:
        s = json.loads((tmp_path / "out" / "points" / r["point"] / "seed-0" / "summary.json")
                       .read_text())
        assert float(r["shear_modulus_Pa"]) == pytest.approx(s["shear_modulus_Pa"], rel=1e-12)
        assert float(r["bulk_modulus_Pa"]) > float(r["shear_modulus_Pa"]) > 0
        assert int(r["n_zero_modes"]) == 0
