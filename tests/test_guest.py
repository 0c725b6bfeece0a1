"""jamjax is a guest in its user's process: importing or running it changes no global state, and
it reaches its dependencies through their public interfaces only."""

import json
import re
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jamjax"


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1]


def test_import_sets_no_flag_and_no_global_x64():
    assert _python("import os, jax.numpy as jnp, jamjax; "
                   "print(os.environ.get('XLA_FLAGS'), jnp.ones(1).dtype)") == "None float32"


def test_a_user_s_float32_code_stays_float32_around_a_jam():
    """jamjax computes in float64 inside ``jax.enable_x64`` (both backends, and the gradients),
    while the caller's JAX code, before and after, stays in its own default precision."""
    code = (
        "import os, jax, jax.numpy as jnp, numpy as np, jamjax\n"
        "from jamjax.grad import implicit_grad, stationary_point\n"
        "f = jax.jit(lambda x: jnp.sin(x) * 2)\n"
        "before = f(jnp.ones(3)).dtype\n"
        "sc = jamjax.Scene.preset('bidisperse').updated({'particles.n': 64, 'run.dimension': 2,\n"
        "                                                'state.pressure_Pa': 100.0})\n"
        "p = jamjax.jam(sc, progress=False)\n"
        "q = jamjax.jam(sc.updated({'run.backend': 'jax'}), progress=False)\n"
        "st = stationary_point(p)\n"
        "_, g, _ = implicit_grad(st, lambda st, y, a: jnp.sum(y ** 2) * a)\n"
        "after = f(jnp.ones(3)).dtype\n"
        "print(before, after, jax.config.jax_enable_x64, p.positions.dtype, q.positions.dtype,\n"
        "      np.asarray(g).dtype, p.converged and q.converged, os.environ.get('XLA_FLAGS'))\n")
    assert _python(code).split() == ["float32", "float32", "False", "float64", "float64",
                                     "float64", "True", "None"]


def test_no_private_interfaces_and_no_process_state():
    """No hand-read XLA structs, patched numba internals, ``jax._src``, CPU affinity or
    ``os._exit`` anywhere in the package; the environment is read by the CLI and sweeps only."""
    forbidden = re.compile(r"CallFrame|PyCapsule|_load_overload|rtsys|jax\._src|"
                           r"sched_setaffinity|os\._exit|jax_enable_x64\", True")
    env = re.compile(r"os\.environ|getenv")
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        assert not forbidden.search(text), path
        if path.parent.name != "apps":
            assert not env.search(text), path


JAX_MODULES = "{m.split('.')[0] for m in sys.modules} & {'jax', 'jaxlib', 'jax_md'}"


def test_import_and_the_public_names_leave_jax_out():
    """``import jamjax`` and its non-differentiable API load no JAX; ``jamjax.mechanics`` (JAX's
    autodiff) loads it when first used."""
    assert _python(
        "import sys, jamjax\n"
        "names = [jamjax.Scene, jamjax.observables.coordination, jamjax.io.write_results,\n"
        "         jamjax.physics.law, jamjax.physics.ColumnTerms, jamjax.jam, jamjax.ensemble]\n"
        f"before = sorted({JAX_MODULES})\n"
        "jamjax.mechanics.summary\n"
        f"print(before, sorted({JAX_MODULES}))") == "[] ['jax', 'jaxlib']"


def test_a_numba_jam_from_the_command_line_never_imports_jax(tmp_path):
    """``jamjax jam`` on the numba engine: the random start, the jam, the analysis and every
    file (summary.json, contacts.npz, GSD, plots) with no JAX, jaxlib or jax-md in the process;
    and, the process being the command's, no pass of the cyclic garbage collector from the
    command's start to its exit (``apps.cli.run``)."""
    out = tmp_path / "out"
    code = (
        "import gc, os, runpy, sys\n"
        "import jamjax.apps.cli\n"
        f"os.environ['JAMJAX_CACHE_DIR'] = {str(tmp_path / 'cache')!r}\n"
        "sys.argv = ['jamjax', 'jam', 'bidisperse', '--set', 'particles.n=128', '--out',\n"
        f"            {str(out)!r}, '--quiet']\n"
        "passes = []\n"
        "gc.callbacks.append(lambda phase, info: passes.append(info['generation']))\n"
        "try:\n"
        "    runpy.run_module('jamjax', run_name='__main__')\n"
        "except SystemExit as exit:\n"
        "    rc = exit.code\n"
        f"print(rc, os.environ['JAX_COMPILATION_CACHE_DIR'] != '', sorted({JAX_MODULES}),\n"
        "      len(passes))")
    assert _python(code) == "0 True [] 0"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "numba" and summary["converged"]
    assert {"contacts.npz", "packing.gsd", "pf.png", "network.png"} <= {p.name for p in out.iterdir()}
