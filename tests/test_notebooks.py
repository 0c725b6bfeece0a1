"""The notebooks run top to bottom (at small size), and are stored without outputs.

Each notebook reads its size from JAMJAX_NB_* environment variables; the kernel is started by
nbclient as a child of this process, so it inherits them. The kernel is ``python3``, which
jupyter_client starts with this interpreter (``sys.executable``), so it sees the same jamjax.
"""

import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"

# Small sizes: each notebook finishes in ~10-30 s on a 2-core CPU.
SMALL = {
    "01_quickstart.ipynb": {"JAMJAX_NB_N": "64"},
    "02_pressure_sweep.ipynb": {"JAMJAX_NB_N": "64", "JAMJAX_NB_SEEDS": "2",
                                "JAMJAX_NB_PRESSURES": "30,1000"},
    "03_force_law_inference.ipynb": {"JAMJAX_NB_N": "64", "JAMJAX_NB_REPLICAS": "2",
                                     "JAMJAX_NB_SCAN": "3"},
    "04_accuracy_vs_time.ipynb": {"JAMJAX_NB_N": "64"},
    "05_theory.ipynb": {"JAMJAX_NB_N": "64", "JAMJAX_NB_POPULATION": "5000",
                        "JAMJAX_NB_SWEEPS": "40"},
    "06_microscope.ipynb": {"JAMJAX_NB_N": "300"},
    "07_mechanics.ipynb": {"JAMJAX_NB_N": "128", "JAMJAX_NB_PRESSURES": "1e-3,1e-2",
                           "JAMJAX_NB_N_GRAD": "64"},
}
CELL_TIMEOUT_S = 300


def _execute(nb, cwd: Path):
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=CELL_TIMEOUT_S,
                                     resources={"metadata": {"path": str(cwd)}})
    client.execute()
    return nb


def _text(nb) -> str:
    parts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.output_type == "stream":
                parts.append(out.text)
            elif "data" in out:
                parts.append(out.data.get("text/plain", ""))
    return "".join(parts)


def test_every_notebook_has_small_settings():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(SMALL)


def test_kernel_runs_this_interpreter(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(
        "import sys, jamjax\nprint(sys.executable)")])
    out = _text(_execute(nb, tmp_path)).strip()
    assert os.path.realpath(out) == os.path.realpath(sys.executable)


@pytest.mark.parametrize("name", sorted(SMALL))
def test_notebook_runs(name, tmp_path, monkeypatch):
    for key, value in SMALL[name].items():
        monkeypatch.setenv(key, value)
    monkeypatch.delenv("MPLBACKEND", raising=False)  # ipykernel then picks its inline backend
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    _execute(nb, tmp_path)  # raises CellExecutionError on the first failing cell
    text = _text(nb)
    assert "Traceback" not in text
    assert not list(tmp_path.iterdir()), "the notebook wrote files outside a temporary directory"
    images = sum("image/png" in out.get("data", {}) for cell in nb.cells
                 for out in cell.get("outputs", []))
    assert images >= 2, "figures were not displayed"
    if name == "01_quickstart.ipynb":
        assert "Princen f = σA/R̃ holds: True" in text
        assert "summary.json" in text and "contacts.npz" in text and "packing.gsd" in text
    if name == "02_pressure_sweep.ipynb":
        assert "all 8 packings converged" in text
        assert text.count("PASS") + text.count("CHECK") >= 10
    if name == "04_accuracy_vs_time.ipynb":
        assert "float32 refused" in text and "below what float32" in text
    if name == "06_microscope.ipynb":
        assert "ideal :" in text and "paper :" in text and "limit 6 voxels" in text
    if name == "07_mechanics.ipynb":
        assert "0 zero modes beyond the translations" in text
        assert "dG/da matches finite differences: True" in text
    if name == "05_theory.ipynb":
        assert "PASS   N = 4: the claim holds" in text
        assert "PASS   N = 4: population dynamics gives n = 1/2" in text


@pytest.mark.parametrize("name", sorted(SMALL))
def test_notebook_is_stored_stripped(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{name}: a code cell has stored outputs"
            assert cell.execution_count is None, f"{name}: a code cell has an execution count"
    first_code = next(c for c in nb.cells if c.cell_type == "code")
    assert "os.environ.get(" in first_code.source, f"{name}: the first code cell must read the parameters"
