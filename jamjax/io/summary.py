"""summary.json: the figures of a packing in physical units (SPEC §3 names; ``*_reduced`` in
σ/⟨R⟩), with its provenance: scene, seed, engine, versions and machine."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

from .. import observables as obs
from ..physics import box as boxes
from ..results import Packing
from .files import atomic_write, to_json

__all__ = ["summary", "write_summary"]


def summary(p: Packing) -> dict[str, Any]:
    """The summary of a packing (SPEC §3 names, physical units; ``*_reduced`` in σ/⟨R⟩)."""
    u = p.units
    c = p.contacts
    rattler = obs.rattlers(p)
    n_alive = int(np.sum(~rattler))
    fit = obs.fit_force_distribution(p)
    tail = obs.exponential_tail(obs.normalized_forces(p))
    stress = obs.stress_tensor(p)
    pressure = float(np.trace(stress) / p.dim)
    residual = obs.net_force_residual(p)
    scene = p.scene
    out = {
        "scene": scene.name if scene is not None else None,
        "converged": bool(p.converged),
        "status": p.status,
        "phi": obs.volume_fraction(p),
        "Z": obs.coordination(p, exclude_rattlers=False),
        "Z_no_rattlers": obs.coordination(p),
        "Z_isostatic": obs.isostatic_coordination(max(n_alive, 1), p.dim),
        "n_rattlers": int(np.sum(rattler)),
        "rattler_fraction": float(np.mean(rattler)),
        "n_contacts": c.n,
        "pressure_Pa": pressure * u.pressure_Pa,
        "pressure_reduced": pressure,
        "pressure_target_Pa": None if p.pressure_target is None else p.pressure_target * u.pressure_Pa,
        "pressure_target_reduced": p.pressure_target,
        "volume_fraction_target": p.volume_fraction_target,
        "max_force_residual": float(np.max(residual)) if residual.size else 0.0,
        "max_force_residual_no_rattlers": float(np.max(residual[~rattler])) if n_alive else 0.0,
        "pressure_residual": p.pressure_residual,
        "stress_anisotropy": obs.stress_anisotropy(p),
        "stress_tensor_Pa": stress * u.pressure_Pa,
        "mean_force_N": float(np.mean(c.force)) * u.force_N if c.n else 0.0,
        "fit_n": fit.n,
        "fit_n_err": fit.n_err,
        "fit_coefficient": fit.coefficient,
        "fit_n_forces": fit.n_samples,
        "tail_slope": tail.slope,
        "tail_slope_err": tail.slope_err,
        "energy_J": p.energy * u.energy_J,
        "steps": p.steps,
        "wall_s": p.wall_s,
        "alpha": p.alpha,
        "law": p.law,
        "n_particles": p.n,
        "dimension": p.dim,
        "seed": p.seed,
        "mean_radius_um": u.length_um,
        "interfacial_tension_N_per_m": u.sigma_N_per_m if p.law == "princen" else None,
        "box_um": p.box * u.length_um,
        "protocol": p.protocol,
        "backend": p.backend,
        "stages": list(p.history),
        "precision": scene.run.precision if scene is not None else None,
        "tolerance": scene.run.tolerance if scene is not None else None,
        "scene_spec": scene.to_dict() if scene is not None else None,
        "versions": _versions(),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.system()}",
    }
    if p.triclinic:    # box_um is the box matrix; HOOMD's [Lx, Ly, Lz, xy, xz, yz] beside it
        out["box_hoomd"] = boxes.hoomd_box(p.box * u.length_um)
    if p.law == "soft_sphere":
        out["exponent"] = p.exponent                      # a of U = (ε/a)(1 − r/σ_ij)^a
        out["epsilon_J"] = p.epsilon * u.energy_J         # ε
    if p.column is not None:
        _column_entries(p, out)
    return to_json(out)


def _column_entries(p: Packing, out: dict) -> None:
    """A column: its own figures under ``column``; ``pressure_Pa`` is the pressure on the bottom
    wall, ``fit_n`` that of the slab at output.slab_pressure_Pa (P(f) pooled over the whole
    column mixes pressures); the box-averaged stress means nothing there and is left out."""
    from .. import column

    target = p.scene.output.slab_pressure_Pa if p.scene is not None else None
    col = column.summary(p, 125.0 if target is None else target)
    out["column"] = col
    u = p.units
    out["pressure_Pa"] = col["bottom_pressure_Pa"]
    out["pressure_reduced"] = col["bottom_pressure_Pa"] / u.pressure_Pa
    out["stress_tensor_Pa"] = None
    out["stress_anisotropy"] = None
    slab = col["slab"]
    out["fit_n"] = slab.get("fit_n")
    out["fit_n_err"] = slab.get("fit_n_err")
    out["fit_n_forces"] = slab.get("n_forces", 0)
    out["fit_coefficient"] = None if slab.get("fit_n") is None else slab["fit_n"] + 1.0


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("jamjax", "jax", "jaxlib", "numpy", "numba", "jax-md"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def write_summary(p: Packing, path: str | Path, extra: dict | None = None) -> dict:
    data = summary(p)
    if extra:
        data.update(to_json(extra))
    with atomic_write(path, "w") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")
    return data


