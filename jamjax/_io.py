"""Writing results: summary.json, contacts.npz, GSD frames; all in physical units, all atomic.

Every file is written to a temporary name in the same directory and renamed into place, and a
results directory is assembled under a temporary name and renamed as a whole, so an interrupted
run leaves either the complete result or nothing.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from . import observables as obs
from ._packing import Packing

__all__ = ["summary", "write_summary", "write_contacts", "write_gsd", "atomic_write",
           "atomic_directory", "ResultsExist", "to_json"]


class ResultsExist(FileExistsError):
    """The output directory already holds a different run (use --force to replace it)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def to_json(obj: Any) -> Any:
    """JSON-safe copy: numpy scalars/arrays to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_json(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite_or_none(obj)
    return obj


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
        "n_particles": p.n,
        "dimension": p.dim,
        "seed": p.seed,
        "mean_radius_um": u.length_um,
        "interfacial_tension_N_per_m": u.sigma_N_per_m,
        "box_um": p.box * u.length_um,
        "protocol": p.protocol,
        "stages": list(p.history),
        "precision": scene.run.precision if scene is not None else None,
        "tolerance": scene.run.tolerance if scene is not None else None,
        "scene_spec": scene.to_dict() if scene is not None else None,
        "versions": _versions(),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.system()}",
    }
    if p.column is not None:
        _column_entries(p, out)
    return to_json(out)


def _column_entries(p: Packing, out: dict) -> None:
    """A column: its own figures under ``column``; ``pressure_Pa`` is the pressure on the bottom
    wall, ``fit_n`` that of the slab at output.slab_pressure_Pa (P(f) pooled over the whole
    column mixes pressures); the box-averaged stress means nothing there and is left out."""
    from . import column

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
    import jax
    from . import __version__
    return {"jamjax": __version__, "jax": jax.__version__, "numpy": np.__version__}


# --------------------------------------------------------------------------- atomic writes


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "wb") -> Iterator[Any]:
    """Open a temporary file beside ``path``; rename it to ``path`` only if the block succeeds."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give what open() would
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _same_run(directory: Path, marker: dict | None) -> bool:
    try:
        old = json.loads((directory / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return marker is not None and all(old.get(k) == v for k, v in marker.items())


def _remove_stale(path: Path) -> None:
    """Remove temporary directories of ``path`` left by killed processes (their pid is gone)."""
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            pid = int(tmp.name[len(path.name) + 2:].split(".")[0])
        except ValueError:
            continue
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(tmp, ignore_errors=True)
        except PermissionError:
            pass


@contextlib.contextmanager
def atomic_directory(path: str | Path, *, force: bool = False,
                     same_run: dict | None = None) -> Iterator[Path]:
    """Build a results directory under a temporary name and move it to ``path`` at the end.

    An existing non-empty ``path`` is replaced only with ``force`` or when its summary.json
    matches ``same_run`` (the same scene and seed); otherwise :class:`ResultsExist` is raised
    before anything is computed.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ResultsExist(f"{path}: exists and is not a directory")
    if path.is_dir() and any(path.iterdir()) and not force and not _same_run(path, same_run):
        raise ResultsExist(f"{path}: already holds a different run; use --force to replace it")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # some part of the parent path is a file (mkdir says "File exists")
        raise NotADirectoryError(f"{path}: cannot create it; a part of {path.parent} "
                                 "is a file, not a directory") from None
    _remove_stale(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp",
                                dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        if path.exists():
            old = path.with_name(f".{path.name}.{os.getpid()}.old.tmp")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


# --------------------------------------------------------------------------- files


def write_summary(p: Packing, path: str | Path, extra: dict | None = None) -> dict:
    data = summary(p)
    if extra:
        data.update(to_json(extra))
    with atomic_write(path, "w") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")
    return data


def write_contacts(p: Packing, path: str | Path) -> None:
    """contacts.npz: per contact i, j, force (N), area (µm²), branch (µm, from i to j),
    overlap, distance and reduced_radius (µm), force_bearing; per droplet positions, radii (µm),
    rattler; and box (µm), sigma (N/m), alpha, pressure_Pa."""
    u = p.units
    c = p.contacts
    ell = u.length_um
    with atomic_write(path) as fh:
        np.savez_compressed(
            fh, i=c.i, j=c.j, force=c.force * u.force_N, area=c.area * ell**2,
            branch=c.branch * ell, overlap=c.overlap * ell, distance=c.distance * ell,
            reduced_radius=c.reduced_radius * ell, force_bearing=obs.force_bearing(p),
            positions=p.positions * ell, radii=p.radii * ell, rattler=obs.rattlers(p),
            box=p.box * ell, sigma=np.float64(u.sigma_N_per_m), alpha=np.float64(p.alpha),
            pressure_Pa=np.float64(_pressure_reduced(p) * u.pressure_Pa),
            units=np.array("force N, area um^2, lengths um"), **_wall_arrays(p))


def _pressure_reduced(p: Packing) -> float:
    """The virial pressure; for a column the pressure on its bottom wall."""
    if p.column is None:
        return obs.pressure(p)
    from .column import weight_above

    return float(weight_above(p, np.array([-1.0]))[0])


def _wall_arrays(p: Packing) -> dict:
    """A column's extra arrays: wall contacts (droplet, side 0 bottom / 1 top, force N, area
    µm²), each droplet's buoyant weight (N) and the wall height (µm)."""
    if p.column is None:
        return {}
    from ._packing import wall_contacts

    u = p.units
    w = wall_contacts(p)
    v = 4.0 / 3.0 * np.pi * p.radii**3 if p.dim == 3 else np.pi * p.radii**2
    return dict(wall_i=w.i, wall_side=w.side, wall_force=w.force * u.force_N,
                wall_area=w.area * u.length_um**2, weight=p.column.bond * v * u.force_N,
                wall_height=np.float64(p.column.height * u.length_um))


def write_gsd(p: Packing, path: str | Path) -> None:
    """The packing as one GSD frame (HOOMD schema; OVITO and freud read it) in µm.

    Positions are centred in the box ([−L/2, L/2)); droplets are typed by size class; the
    contacts are bonds, with their force (N) and area (µm²) as per-bond log data and the net
    force on each droplet as per-particle log data; a column logs its walls' z
    (``column/wall_z_um``).
    """
    import gsd.hoomd

    ell = p.units.length_um
    frame = gsd.hoomd.Frame()
    box = p.box * ell
    if p.dim == 2:
        frame.configuration.box = [box[0], box[1], 0, 0, 0, 0]
        frame.configuration.dimensions = 2
    else:
        frame.configuration.box = [box[0], box[1], box[2], 0, 0, 0]
        frame.configuration.dimensions = 3
    pos = np.zeros((p.n, 3), np.float32)
    pos[:, : p.dim] = p.positions * ell - box / 2
    frame.particles.N = p.n
    frame.particles.position = pos
    frame.particles.diameter = (2 * p.radii * ell).astype(np.float32)
    sizes, typeid = np.unique(np.round(p.radii * ell, 4), return_inverse=True)
    if sizes.size > 8:  # continuous distribution: one type
        frame.particles.types = ["droplet"]
        frame.particles.typeid = np.zeros(p.n, np.uint32)
    else:
        frame.particles.types = [f"R{r:g}um" for r in sizes]
        frame.particles.typeid = typeid.astype(np.uint32)
    c = p.contacts
    frame.bonds.N = c.n
    frame.bonds.types = ["contact"]
    frame.bonds.typeid = np.zeros(c.n, np.uint32)
    frame.bonds.group = np.stack([c.i, c.j], axis=1).astype(np.uint32)
    u = p.units
    frame.log["bonds/force_N"] = (c.force * u.force_N).astype(np.float64)
    frame.log["bonds/area_um2"] = (c.area * ell**2).astype(np.float64)
    frame.log["particles/net_force_N"] = np.zeros((p.n, 3)) if p.n == 0 else _pad3(obs.net_forces(p) * u.force_N)
    frame.log["particles/rattler"] = obs.rattlers(p).astype(np.uint8)
    if p.column is not None:   # the walls' z in the frame's centred coordinates (µm)
        frame.log["column/wall_z_um"] = np.array([0.0, p.column.height * ell]) - box[-1] / 2
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with gsd.hoomd.open(str(tmp), mode="w") as traj:
            traj.append(frame)
        os.chmod(tmp, 0o666 & ~_umask())  # gsd creates 0640; give what open() would
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _pad3(a: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0], 3))
    out[:, : a.shape[1]] = a
    return out
