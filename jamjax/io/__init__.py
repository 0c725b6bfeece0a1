"""Input and output: scenes and presets (``scene``), files (``files``: contacts.npz, GSD,
atomic writes), summary.json (``summary``), figures (``plots``), and ``write_results``, the
results directory of ``jamjax jam``."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

from ..results import Packing
from .files import ResultsExist, atomic_directory, atomic_write, to_json, write_contacts, write_gsd
from .summary import summary, write_summary

__all__ = ["write_results", "summary", "write_summary", "write_contacts", "write_gsd",
           "atomic_write", "atomic_directory", "ResultsExist", "to_json"]


def write_results(p: Packing, directory: str | Path,
                  extra: Mapping | Callable[[], Mapping] | None = None) -> dict:
    """Write the results of packing ``p`` into ``directory`` (made if missing), as ``jamjax jam``
    does: contacts.npz, packing.gsd (unless the scene's output.gsd = "none"), the plots (unless
    output.plots = false: pf.png and network.png; a column's profile.png and its slab's pf.png),
    scene.toml and, last, summary.json with ``extra`` (a mapping, or a function returning one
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
    if scene is not None:
        (directory / "scene.toml").write_text(scene.to_toml())
    more = extra() if callable(extra) else extra
    return write_summary(p, directory / "summary.json", extra=more)
