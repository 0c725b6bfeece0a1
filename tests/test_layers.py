"""The package's layers: every import of one jamjax unit by another points down the stack.

A unit is a top-level module or subpackage of jamjax (``physics``, ``scene``, ``io``, ...). Each
has a rank; a module may import (at the top or inside a function) only units of a lower rank.
The scene sits just above ``physics`` so that protocols, the microscope and inference read it
without reaching up into ``io``, which writes files and plots.
"""

import ast
from pathlib import Path

import pytest

import jamjax

RANK = {
    "_lazy": -1,
    "physics": 0, "_x64": 0,
    "scene": 1, "neighbors": 1, "results": 1,
    "minimize": 2, "geometry": 2,
    "backends": 3, "contacts": 3,
    "observables": 4,
    "protocols": 5, "grad": 5, "force_balance": 5, "theory": 5, "optimizers": 5,
    "mechanics": 6, "column": 6, "microscope": 6, "observations": 6,
    "inference": 7, "aqs": 7,
    "io": 8,
    "apps": 9,
    "__init__": 10, "__main__": 11,
}
ROOT = Path(jamjax.__file__).parent


def _unit(path: Path) -> str:
    rel = path.relative_to(ROOT)
    return rel.parts[0].removesuffix(".py") if len(rel.parts) > 1 or rel.name != "__init__.py" \
        else "__init__"


def _imports(path: Path):
    """(line, imported unit) for every import of a jamjax unit in ``path``."""
    package = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    package = package[:-1]          # the package the module lives in (``__init__``: itself)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = base + (node.module.split(".") if node.module else [])
            else:
                target = (node.module or "").split(".")
            if target[0] != "jamjax":
                continue
            if len(target) > 1:
                yield node.lineno, target[1]
            else:                   # from jamjax import io, microscope
                for alias in node.names:
                    yield node.lineno, alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "jamjax" and len(parts) > 1:
                    yield node.lineno, parts[1]


MODULES = sorted(ROOT.rglob("*.py"))


def test_every_unit_has_a_rank():
    units = {_unit(p) for p in MODULES}
    assert units <= set(RANK), f"units without a rank: {sorted(units - set(RANK))}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_down(path):
    me = _unit(path)
    climbing = [(line, unit) for line, unit in _imports(path)
                if unit in RANK and unit != me and RANK[unit] >= RANK[me]]
    assert not climbing, (f"{path.relative_to(ROOT)} (rank {RANK[me]}) imports "
                          + ", ".join(f"{u} (rank {RANK[u]}) at line {n}" for n, u in climbing))


def test_the_scenes_former_module_is_an_alias_that_warns():
    """Code written against ``jamjax.io.scene`` keeps working: the same objects, with a
    DeprecationWarning naming ``jamjax.scene``."""
    import importlib
    import sys

    import jamjax.scene

    sys.modules.pop("jamjax.io.scene", None)
    with pytest.warns(DeprecationWarning, match="jamjax.scene"):
        old = importlib.import_module("jamjax.io.scene")
    assert old.Scene is jamjax.scene.Scene and old.load_scene is jamjax.scene.load_scene
    assert set(old.__all__) == set(jamjax.scene.__all__)
    sys.modules.pop("jamjax.io.fields", None)
    with pytest.warns(DeprecationWarning, match="jamjax.scene.fields"):
        old_fields = importlib.import_module("jamjax.io.fields")
    assert old_fields.SceneError is jamjax.scene.SceneError
