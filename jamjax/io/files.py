"""Writing files: contacts.npz and GSD frames in physical units, JSON, and every file atomic.

Every file is written to a temporary name in the same directory and renamed into place, and a
results directory is assembled under a temporary name and renamed as a whole, so an interrupted
run leaves either the complete result or nothing.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .. import observables as obs
from ..contacts import wall_contacts
from ..physics import box as boxes
from ..physics import law
from ..results import Packing

__all__ = ["write_contacts", "write_gsd", "atomic_write", "atomic_directory", "ResultsExist",
           "to_json"]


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


def write_contacts(p: Packing, path: str | Path) -> None:
    """contacts.npz: per contact i, j, force (N), area (µm²), branch (µm, from i to j),
    overlap, distance and reduced_radius (µm), force_bearing; per droplet positions, radii (µm),
    rattler; and box (µm: side lengths (d,), or the upper-triangular box matrix (d, d) of a
    triclinic box, its columns the box vectors), sigma (N/m; a soft sphere's ε/⟨R⟩²), alpha (f ∝ δ^α), law,
    pressure_Pa."""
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
            law=np.array(p.law),
            pressure_Pa=np.float64(_pressure_reduced(p) * u.pressure_Pa),
            units=np.array("force N, area um^2, lengths um"), **_wall_arrays(p))


def _pressure_reduced(p: Packing) -> float:
    """The virial pressure; for a column the pressure on its bottom wall."""
    if p.column is None:
        return obs.pressure(p)
    from ..column import weight_above

    return float(weight_above(p, np.array([-1.0]))[0])


def _wall_arrays(p: Packing) -> dict:
    """A column's extra arrays: wall contacts (droplet, side 0 bottom / 1 top, force N, area
    µm²), each droplet's buoyant weight (N) and the wall height (µm)."""
    if p.column is None:
        return {}
    u = p.units
    w = wall_contacts(p)
    return dict(wall_i=w.i, wall_side=w.side, wall_force=w.force * u.force_N,
                wall_area=w.area * u.length_um**2,
                weight=law.buoyant_weight(p.column.bond, law.sphere_volume(p.radii, p.dim)) * u.force_N,
                wall_height=np.float64(p.column.height * u.length_um))


def write_gsd(p: Packing, path: str | Path) -> None:
    """The packing as one GSD frame (HOOMD schema; OVITO and freud read it) in µm.

    Positions are centred in the box ([−L/2, L/2); a triclinic box: H (s − 1/2), with HOOMD's
    tilt factors xy = H_xy/Ly, xz = H_xz/Lz, yz = H_yz/Lz in the box); droplets are typed by size class; the
    contacts are bonds, with their force (N) and area (µm²) as per-bond log data and the net
    force on each droplet as per-particle log data; a column logs its walls' z
    (``column/wall_z_um``).
    """
    import gsd.hoomd

    ell = p.units.length_um
    frame = gsd.hoomd.Frame()
    box = p.box * ell
    if p.triclinic:    # HOOMD's tilt factors xy, xz, yz; positions about the box's centre
        frame.configuration.box = boxes.hoomd_box(box)
        frame.configuration.dimensions = p.dim
        centre = boxes.cartesian(np.full(p.dim, 0.5), box)
    elif p.dim == 2:
        frame.configuration.box = [box[0], box[1], 0, 0, 0, 0]
        frame.configuration.dimensions = 2
    else:
        frame.configuration.box = [box[0], box[1], box[2], 0, 0, 0]
        frame.configuration.dimensions = 3
    if not p.triclinic:
        centre = box / 2
    pos = np.zeros((p.n, 3), np.float32)
    pos[:, : p.dim] = p.positions * ell - centre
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
