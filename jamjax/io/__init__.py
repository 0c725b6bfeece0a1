"""Output: files (``files``: contacts.npz, GSD, atomic writes), summary.json (``summary``),
figures (``plots``), ``write_results`` (the results directory of ``jamjax jam``) and
``read_results``. Scenes are ``jamjax.scene``, a lower layer."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

from ..results import Packing
from .files import ResultsExist, atomic_directory, atomic_write, to_json, write_contacts, write_gsd
from .summary import summary, write_summary

__all__ = ["write_results", "read_results", "summary", "write_summary", "write_contacts", "write_gsd",
           "atomic_write", "atomic_directory", "ResultsExist", "to_json"]


def write_results(p: Packing, directory: str | Path,
                  extra: Mapping | Callable[[], Mapping] | None = None) -> dict:
    """Write the results of packing ``p`` into ``directory`` (made if missing), as ``jamjax jam``
    does: contacts.npz, packing.gsd (unless the scene's output.gsd = "none"), the plots (unless
    output.plots = false: pf.png and network.png; a column's profile.png and its slab's pf.png;
    with output.mechanics = true the moduli and modes of ``jamjax.mechanics.summary`` and
    modes.png), scene.toml and, last, summary.json with ``extra`` (a mapping, or a function returning one
    when the summary is written). Returns the summary. A column's slab that the column does
    not reach gives no pf.png and a warning."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    scene = p.scene
    write_contacts(p, directory / "contacts.npz")
    if scene is None or scene.output.gsd != "none":
        write_gsd(p, directory / "packing.gsd")
    if scene is None or scene.output.plots:
        from . import plots   # matplotlib only when there are plots (~0.25 s to import)

        if p.column is not None:
            slab = scene.output.slab_pressure_Pa or 125.0 if scene is not None else 125.0
            plots.plot_column_profile(p, directory / "profile.png", slab)
            try:
                plots.plot_slab_force_distribution(p, directory / "pf.png", slab)
            except ValueError as err:   # the column does not reach that pressure
                warnings.warn(f"no pf.png: {err}", UserWarning, stacklevel=2)
        else:
            plots.plot_force_distribution(p, directory / "pf.png")
        plots.plot_force_network(p, directory / "network.png")
    mech = {}
    if scene is not None and scene.output.mechanics and p.column is None:
        from .. import mechanics

        mech, modes = mechanics.summary(p)
        if scene.output.plots:
            from . import plots

            plots.plot_density_of_states(p, modes, mech, directory / "modes.png")
    if scene is not None:
        (directory / "scene.toml").write_text(scene.to_toml())
    more = extra() if callable(extra) else extra
    return write_summary(p, directory / "summary.json", extra={**mech, **(more or {})})


def read_results(directory: str | Path) -> Packing:
    """The packing of a results directory written by ``jamjax jam`` (``write_results``):
    positions, radii, box, σ and α from contacts.npz, the units, target and provenance from
    summary.json, the scene from it; the contacts are found again from the positions (they
    agree with the stored ones to rounding). A column's walls and body force are restored."""
    import json
    import zipfile
    import zlib

    import numpy as np

    from ..contacts import packing_from_positions
    from ..physics.units import Units
    from ..scene import Scene, SceneError

    directory = Path(directory)
    try:
        meta = json.loads((directory / "summary.json").read_text())
        data = np.load(directory / "contacts.npz", allow_pickle=False)
        ell = float(meta["mean_radius_um"])
        positions, radii, box = (np.asarray(data[k], float) / ell for k in ("positions", "radii", "box"))
        sigma, alpha = float(data["sigma"]), float(data["alpha"])
        law = str(data["law"]) if "law" in data.files else "princen"
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise SceneError(f"{directory}: not a jamjax results directory (summary.json and "
                         f"contacts.npz from 'jamjax jam'): {err}") from None
    scene = None
    if meta.get("scene_spec"):
        scene = Scene.from_dict(meta["scene_spec"], name=meta.get("scene") or "scene")
    units = Units(ell, sigma)
    column = None
    if "wall_height" in data.files and scene is not None:
        from ..physics.walls import ColumnTerms
        from ..protocols.setup import bond_number

        column = ColumnTerms(float(data["wall_height"]) / ell, float(bond_number(scene, units)))
    target = meta.get("pressure_target_reduced")
    return packing_from_positions(
        positions, radii, box, units=units, pressure_target=target,
        **({"alpha": alpha} if law == "princen" else {"law": law, "exponent": alpha + 1.0}),
        volume_fraction_target=meta.get("volume_fraction_target"), steps=int(meta.get("steps", 0)),
        converged=bool(meta.get("converged")), status=meta.get("status", ""),
        wall_s=float(meta.get("wall_s") or 0.0), seed=meta.get("seed"), scene=scene,
        protocol=meta.get("protocol", ""), column=column, backend=meta.get("backend", ""))
