"""Observations: what a confocal volume gives, read and checked (SPEC §3, "Observations").

An observation is the droplets seen — located centres and measured radii (µm) — and the facets
between them — which two droplets, the measured area (µm²) — in an imaging volume. Two forms:

* ``observed.npz`` (``jamjax observe`` writes it): per facet ``area``, ``reduced_radius``,
  ``force`` and ``i``, ``j`` (indices into the droplets); per droplet ``positions`` (M, d) and
  ``radii``; ``volume_um``, ``origin_um`` and, for a simulated periodic packing, ``periodic``
  (the axes along which the volume is the whole box). A table of areas alone (``area``,
  ``reduced_radius`` or ``radii``/``i``/``j``; or ``force``) still fits α at a known Π; a
  ``jamjax jam`` contacts.npz is the whole periodic packing.
* a directory (an experiment's own analysis) holding::

      droplets.csv    x_um,y_um,z_um,radius_um      (2D: no z_um; one row per droplet)
      facets.csv      i,j,area_um2                  (i, j: 0-based rows of droplets.csv)
      volume.toml     size_um = [76.3, 76.3, 23.6]  (optional: origin_um = [0, 0, 0])

  Other columns are ignored. A bad value is refused in one line naming the file, the line
  (and the droplet or facet, 0-based) and the column.

:func:`load_observed` reads either, or a list of them (pooled: each keeps its own volume), into
an :class:`Observed`. ``Observed.force_balance`` is the α' of its droplets wholly inside their
volume (``jamjax.force_balance``).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import tomllib
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .force_balance import _Balance, branches
from .physics import law
from .scene import SceneError

__all__ = ["Volume", "Observed", "load_observed", "read_dataset", "write_dataset",
           "DROPLET_COLUMNS", "FACET_COLUMNS"]

DROPLET_COLUMNS = ("x_um", "y_um", "z_um", "radius_um")
FACET_COLUMNS = ("i", "j", "area_um2")
N_BOOT = 200


@dataclasses.dataclass(frozen=True)
class Volume:
    """An imaging volume: ``origin_um`` + [0, ``size_um``) per axis; ``periodic`` the axes along
    which it is a periodic packing's whole box (simulations only; none for an experiment)."""

    size_um: tuple[float, ...]
    origin_um: tuple[float, ...]
    periodic: tuple[bool, ...]

    @property
    def dim(self) -> int:
        return len(self.size_um)

    def to_dict(self) -> dict:
        return {"size_um": list(self.size_um), "origin_um": list(self.origin_um),
                "periodic": list(self.periodic)}


@dataclasses.dataclass(frozen=True)
class Observed:
    """Observed facets, pooled over packings or volumes (SI units: N, µm², µm).

    Per facet: ``force_N``, ``area_um2``, ``reduced_radius_um`` (any may be None), and ``i``,
    ``j`` into the droplets ``positions_um`` (M, d) / ``radii_um`` (M,) when the input has them
    (else None); ``droplet_set`` (M,) says which volume of ``volumes`` a droplet was seen in.
    ``force_bearing`` (per facet, or None: all): the facets the distribution of values uses (a
    jam's contacts.npz marks those between non-rattlers)."""

    force_N: np.ndarray | None
    area_um2: np.ndarray | None
    reduced_radius_um: np.ndarray | None
    n_packings: int
    sigma: float | None = None
    positions_um: np.ndarray | None = None
    radii_um: np.ndarray | None = None
    i: np.ndarray | None = None
    j: np.ndarray | None = None
    droplet_set: np.ndarray | None = None
    volumes: tuple[Volume, ...] = ()
    force_bearing: np.ndarray | None = None
    sources: tuple[str, ...] = ()

    @classmethod
    def from_observation(cls, observations, sigma: float | None = None) -> "Observed":
        """From ``jamjax.observe`` records (one or a list), as ``observed.npz`` would hold
        them."""
        if not isinstance(observations, (list, tuple)):
            observations = [observations]
        parts = [_from_arrays(o.arrays(), f"observation {k}") for k, o in enumerate(observations)]
        return _pool(parts, sigma)

    @property
    def has_droplets(self) -> bool:
        return self.positions_um is not None and self.i is not None

    @property
    def n_facets(self) -> int:
        for a in (self.area_um2, self.force_N):
            if a is not None:
                return int(a.size)
        return 0

    def values(self, observation: str, sigma: float) -> np.ndarray:
        """The observed quantity in newtons: σ A/R̃ (areas) or the force (forces), of the
        force-bearing facets."""
        keep = (lambda a: a) if self.force_bearing is None else (lambda a: a[self.force_bearing])  # noqa: E731
        if observation == "areas":
            if self.area_um2 is None or self.reduced_radius_um is None:
                raise SceneError("observed: the 'areas' model needs fields area and "
                                 "reduced_radius (or radii, i, j) in the contacts file")
            return keep(sigma * (self.area_um2 * 1e-12) / (self.reduced_radius_um * 1e-6))
        if self.force_N is None:
            raise SceneError("observed: the 'forces' model needs a field force (N)")
        return keep(self.force_N)

    def balanced(self) -> np.ndarray:
        """(M,) droplets wholly inside their volume (measured centre and radius) along every
        axis that is not periodic: the droplets whose every facet could be seen."""
        if not self.has_droplets:
            raise SceneError("observed: the force balance needs the droplets seen (positions, "
                             "radii, and the facets' i, j): a table of areas alone has none")
        inside = np.ones(self.radii_um.size, bool)
        for s, vol in enumerate(self.volumes):
            mine = self.droplet_set == s
            u = self.positions_um[mine] - np.asarray(vol.origin_um)
            r = self.radii_um[mine]
            ok = np.ones(r.size, bool)
            for k in range(vol.dim):
                if not vol.periodic[k]:
                    ok &= (u[:, k] - r >= 0) & (u[:, k] + r <= vol.size_um[k])
            inside[mine] = ok
        return inside

    def balance(self) -> _Balance:
        """The force-balance residual of these droplets and facets (``jamjax.force_balance``):
        directions between located centres, minimum images along periodic axes; only the
        force-bearing facets where the input marks them (as the simulated side uses)."""
        if not self.has_droplets:
            self.balanced()                     # the one-line refusal
        keep = (np.ones(self.i.size, bool) if self.force_bearing is None
                else np.asarray(self.force_bearing, bool))
        i, j = self.i[keep], self.j[keep]
        b = np.zeros((i.size, self.positions_um.shape[1]))
        facet_set = self.droplet_set[i]
        for s, vol in enumerate(self.volumes):
            mine = facet_set == s
            b[mine] = branches(self.positions_um, i[mine], j[mine], np.asarray(vol.size_um),
                               np.asarray(vol.periodic))
        rt = law.reduced_radius(self.radii_um[i], self.radii_um[j])
        return _Balance.from_branches(b, rt, i, j, self.area_um2[keep], self.radii_um.size)

    def force_balance(self, n_boot: int = N_BOOT, bounds=(0.3, 3.0)):
        """(α', its bootstrap standard error over the droplets used, the number used): α'
        minimises the force-balance residual over the droplets wholly inside their volume."""
        rows = np.flatnonzero(self.balanced())
        if rows.size < 10:
            raise SceneError(f"observed: only {rows.size} droplets lie wholly inside the imaging "
                             "volume; the force balance needs at least 10")
        bal = self.balance()
        alpha = bal.minimiser(rows, bounds)
        rng = np.random.default_rng(0)
        boots = [bal.minimiser(rng.choice(rows, rows.size), bounds) for _ in range(n_boot)]
        return alpha, float(np.std(boots, ddof=1)), int(rows.size)


# --------------------------------------------------------------------------- reading


def _positive(name: str, values: np.ndarray, where: str, what: str = "") -> None:
    """One line naming the first value of ``values`` that is not a positive finite number."""
    bad = ~(np.isfinite(values) & (values > 0))
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise SceneError(f"{where}: {name}[{k}] = {float(values[k])!r}: must be a positive finite "
                         f"number{what}")


def _check_droplets(where: str, positions, radii, vol: Volume, label=None) -> None:
    """Radii > 0, centres finite and inside the volume; ``label(k, column)`` names a row."""
    label = label or (lambda k, col: f"{where}: {col}[{k}]")
    names = DROPLET_COLUMNS[: vol.dim]
    for k in range(radii.size):
        for a in range(vol.dim):
            x = float(positions[k, a])
            lo, hi = vol.origin_um[a], vol.origin_um[a] + vol.size_um[a]
            if not math.isfinite(x):
                raise SceneError(f"{label(k, names[a])} = {x!r}: not a finite number (µm)")
            if not lo <= x <= hi:
                raise SceneError(f"{label(k, names[a])} = {x:g}: the droplet's centre lies "
                                 f"outside the imaging volume [{lo:g}, {hi:g}] µm along that "
                                 "axis (volume_um, origin_um)")
        r = float(radii[k])
        if not (math.isfinite(r) and r > 0):
            raise SceneError(f"{label(k, 'radius_um')} = {r!r}: must be a positive finite "
                             "number (µm)")


def _check_facets(where: str, i, j, area, m: int, label=None) -> None:
    """Indices in range, no droplet with itself, no pair twice, areas > 0."""
    label = label or (lambda k, col: f"{where}: {col}[{k}]")
    seen: dict[tuple[int, int], int] = {}
    for k in range(i.size):
        a, b = int(i[k]), int(j[k])
        for col, v in (("i", a), ("j", b)):
            if not 0 <= v < m:
                raise SceneError(f"{label(k, col)} = {v}: no such droplet (there are {m}, "
                                 f"numbered 0 to {m - 1})")
        if a == b:
            raise SceneError(f"{label(k, 'j')} = {b}: a facet between droplet {a} and itself")
        key = (min(a, b), max(a, b))
        if key in seen:
            raise SceneError(f"{label(k, 'i')}: the facet between droplets {key[0]} and "
                             f"{key[1]} is listed twice (first as facet {seen[key]})")
        seen[key] = k
        if area is not None:
            x = float(area[k])
            if not (math.isfinite(x) and x > 0):
                raise SceneError(f"{label(k, 'area_um2')} = {x!r}: a facet area must be a "
                                 "positive finite number (µm²)")


def _open_npz(path: Path):
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as err:
        raise SceneError(f"{path}: {err.strerror or err}") from None
    if magic[:2] != b"PK":
        raise SceneError(f"{path}: not an .npz archive (a text file? an experiment's own data is "
                         "a directory holding droplets.csv, facets.csv and volume.toml)")
    try:
        data = np.load(path, allow_pickle=False)
        return {k: np.asarray(data[k]) for k in data.files}
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as err:
        raise SceneError(f"{path}: a damaged or truncated .npz archive ({err})") from None


def _array(data, key, where, *, dtype=float, ndim=1):
    a = np.asarray(data[key])
    if a.ndim != ndim:
        raise SceneError(f"{where}: {key} has shape {a.shape}; expected {ndim} dimension(s)")
    if dtype is int:
        if not np.issubdtype(a.dtype, np.integer):
            raise SceneError(f"{where}: {key} must hold integers (droplet indices), got "
                             f"{a.dtype}")
        return a.astype(np.int64)
    try:
        return a.astype(float)
    except (TypeError, ValueError):
        raise SceneError(f"{where}: {key} must hold numbers, got {a.dtype}") from None


def _read_npz(path: Path) -> dict:
    """One npz file as a part: arrays named as in ``Observed``."""
    return _parse(_open_npz(path), str(path))


def _parse(data: dict, where: str) -> dict:
    """observed.npz's (or a contacts table's) arrays as a part, checked."""
    part = {"source": where}
    keep = np.asarray(data["force_bearing"], bool) if "force_bearing" in data else None
    for key, name in (("force", "force_N"), ("area", "area_um2"),
                      ("reduced_radius", "reduced_radius_um")):
        part[name] = _array(data, key, where) if key in data else None
    has_droplets = {"positions", "radii", "i", "j"} <= set(data)
    if has_droplets:
        pos = _array(data, "positions", where, ndim=2)
        radii = _array(data, "radii", where)
        i, j = _array(data, "i", where, dtype=int), _array(data, "j", where, dtype=int)
        if pos.shape[0] != radii.size or pos.shape[1] not in (2, 3):
            raise SceneError(f"{where}: positions has shape {pos.shape}; expected ({radii.size}, "
                             "2 or 3), one row per radius")
        d = pos.shape[1]
        if "volume_um" in data:
            size = tuple(float(x) for x in _array(data, "volume_um", where))
            origin = (tuple(float(x) for x in _array(data, "origin_um", where))
                      if "origin_um" in data else (0.0,) * d)
            periodic = (tuple(bool(x) for x in np.asarray(data["periodic"]).reshape(-1))
                        if "periodic" in data else (False,) * d)
        elif "box" in data:                     # a jam's contacts.npz: the whole periodic box
            size = tuple(float(x) for x in np.broadcast_to(np.asarray(data["box"], float), (d,)))
            origin, periodic = (0.0,) * d, (True,) * d
            pos = np.mod(pos, np.asarray(size))
        else:
            raise SceneError(f"{where}: droplets without their imaging volume: add volume_um "
                             "(and origin_um)")
        for key, v in (("volume_um", size), ("origin_um", origin), ("periodic", periodic)):
            if len(v) != d:
                raise SceneError(f"{where}: {key} has {len(v)} values; positions are {d}D")
        _positive("volume_um", np.asarray(size), where, " (µm)")
        vol = Volume(size, origin, periodic)
        axis = {c: k for k, c in enumerate(DROPLET_COLUMNS[:d])}
        _check_droplets(where, pos, radii, vol, label=lambda k, col: (
            f"{where}: radii[{k}]" if col == "radius_um" else f"{where}: positions[{k}, {axis[col]}]"))
        area = part["area_um2"]
        if area is not None and area.size != i.size:
            raise SceneError(f"{where}: area has {area.size} values for {i.size} facets (i, j)")
        _check_facets(where, i, j, area, radii.size, label=lambda k, col: (
            f"{where}: {'area' if col == 'area_um2' else col}[{k}]"))
        if part["reduced_radius_um"] is None:
            part["reduced_radius_um"] = law.reduced_radius(radii[i], radii[j])
        part.update(positions_um=pos, radii_um=radii, i=i, j=j, volume=vol)
    elif "radii" in data and {"i", "j"} <= set(data):
        r = _array(data, "radii", where)
        i, j = _array(data, "i", where, dtype=int), _array(data, "j", where, dtype=int)
        _check_facets(where, i, j, None, r.size)
        part["reduced_radius_um"] = law.reduced_radius(r[i], r[j])
    for name in ("force_N", "area_um2", "reduced_radius_um"):
        if part[name] is not None:
            _positive(name.split("_")[0] if name != "reduced_radius_um" else "reduced_radius",
                      part[name], where)
    if part["area_um2"] is None and part["force_N"] is None:
        raise SceneError(f"{where}: no facet areas (area) nor forces (force) in the file")
    part["force_bearing"] = keep
    part["sigma"] = float(data["sigma"]) if "sigma" in data else None
    return part


def _csv_rows(path: Path, required: Sequence[str]):
    """(column index per required name, [(line number, fields)]) of a CSV file with a header."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SceneError(f"{path}: missing (a dataset directory holds droplets.csv, facets.csv "
                         "and volume.toml)") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"{path}: cannot be read as text ({err})") from None
    reader = csv.reader(text.splitlines())
    header = None
    rows = []
    for number, fields in enumerate(reader, 1):
        if not fields or all(not f.strip() for f in fields) or fields[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = [f.strip() for f in fields]
            missing = [c for c in required if c not in header]
            if missing:
                raise SceneError(f"{path} line {number}: missing column {missing[0]} (the header "
                                 f"must name {', '.join(required)}; it names {', '.join(header)})")
            continue
        if len(fields) != len(header):
            raise SceneError(f"{path} line {number}: {len(fields)} fields, the header has "
                             f"{len(header)}")
        rows.append((number, [f.strip() for f in fields]))
    if header is None:
        raise SceneError(f"{path}: empty (expected a header naming {', '.join(required)})")
    return {c: header.index(c) for c in required}, rows


def _cell(path, number, what, column, text, kind=float):
    try:
        v = kind(text)
    except ValueError:
        raise SceneError(f"{path} line {number} ({what}), column {column}: {text!r} is not "
                         f"{'an integer' if kind is int else 'a number'}") from None
    if kind is float and not math.isfinite(v):
        raise SceneError(f"{path} line {number} ({what}), column {column}: {text} is not a "
                         "finite number")
    return v


def _read_volume(path: Path) -> Volume:
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SceneError(f"{path}: missing (size_um = [76.3, 76.3, 23.6], the imaging volume in "
                         "µm; optional origin_um)") from None
    except (ValueError, UnicodeDecodeError, OSError) as err:
        raise SceneError(f"{path}: not a TOML file ({err})") from None
    known = {"size_um", "origin_um", "periodic"}
    for key in data:
        if key not in known:
            raise SceneError(f"{path}: unknown key {key!r}; allowed: size_um, origin_um, periodic")
    if "size_um" not in data:
        raise SceneError(f"{path}: missing size_um (the imaging volume's sides in µm, e.g. "
                         "[76.3, 76.3, 23.6])")

    def numbers(key, positive):
        v = data[key]
        if not isinstance(v, list) or len(v) not in (2, 3):
            raise SceneError(f"{path}: {key} = {v!r}: expected a list of 2 or 3 numbers (µm)")
        for k, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) \
                    or (positive and x <= 0):
                raise SceneError(f"{path}: {key}[{k}] = {x!r}: must be a "
                                 f"{'positive ' if positive else ''}finite number (µm)")
        return tuple(float(x) for x in v)

    size = numbers("size_um", True)
    origin = numbers("origin_um", False) if "origin_um" in data else (0.0,) * len(size)
    periodic = data.get("periodic", [False] * len(size))
    if not isinstance(periodic, list) or not all(isinstance(x, bool) for x in periodic):
        raise SceneError(f"{path}: periodic = {periodic!r}: expected a list of true/false")
    for key, v in (("origin_um", origin), ("periodic", periodic)):
        if len(v) != len(size):
            raise SceneError(f"{path}: {key} has {len(v)} values, size_um {len(size)}")
    return Volume(size, origin, tuple(periodic))


def read_dataset(directory: str | Path) -> dict:
    """A dataset directory (droplets.csv, facets.csv, volume.toml) as a part of an
    :class:`Observed` (see the module docstring); a bad value is refused in one line."""
    directory = Path(directory)
    vol = _read_volume(directory / "volume.toml")
    d = vol.dim
    dpath, fpath = directory / "droplets.csv", directory / "facets.csv"
    names = DROPLET_COLUMNS[:d] + ("radius_um",) if d == 2 else DROPLET_COLUMNS
    cols, rows = _csv_rows(dpath, names)
    pos = np.zeros((len(rows), d))
    radii = np.zeros(len(rows))
    for k, (number, f) in enumerate(rows):
        what = f"droplet {k}"
        for a in range(d):
            pos[k, a] = _cell(dpath, number, what, names[a], f[cols[names[a]]])
        radii[k] = _cell(dpath, number, what, "radius_um", f[cols["radius_um"]])
    lines = [n for n, _ in rows]
    _check_droplets(str(dpath), pos, radii, vol,
                    label=lambda k, col: f"{dpath} line {lines[k]} (droplet {k}), column {col}")
    cols, frows = _csv_rows(fpath, FACET_COLUMNS)
    i = np.zeros(len(frows), np.int64)
    j = np.zeros(len(frows), np.int64)
    area = np.zeros(len(frows))
    for k, (number, f) in enumerate(frows):
        what = f"facet {k}"
        i[k] = _cell(fpath, number, what, "i", f[cols["i"]], int)
        j[k] = _cell(fpath, number, what, "j", f[cols["j"]], int)
        area[k] = _cell(fpath, number, what, "area_um2", f[cols["area_um2"]])
    flines = [n for n, _ in frows]
    _check_facets(str(fpath), i, j, area, radii.size,
                  label=lambda k, col: f"{fpath} line {flines[k]} (facet {k}), column {col}")
    if i.size < 10:
        raise SceneError(f"{fpath}: {i.size} facets; at least 10 are needed")
    return {"source": str(directory), "force_N": None, "area_um2": area,
            "reduced_radius_um": law.reduced_radius(radii[i], radii[j]), "positions_um": pos,
            "radii_um": radii, "i": i, "j": j, "volume": vol, "force_bearing": None,
            "sigma": None}


def write_dataset(directory: str | Path, observed: "Observed") -> Path:
    """Write ``observed`` (one volume) as a dataset directory: droplets.csv, facets.csv,
    volume.toml, every number to full precision (reading it back gives the same values)."""
    if not observed.has_droplets or len(observed.volumes) != 1:
        raise SceneError("write_dataset: needs the droplets and facets of one imaging volume")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    vol = observed.volumes[0]
    d = vol.dim
    names = DROPLET_COLUMNS[:d] + ("radius_um",) if d == 2 else DROPLET_COLUMNS
    with open(directory / "droplets.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        for x, r in zip(observed.positions_um, observed.radii_um):
            w.writerow([repr(float(v)) for v in x] + [repr(float(r))])
    with open(directory / "facets.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(FACET_COLUMNS)
        for a, b, s in zip(observed.i, observed.j, observed.area_um2):
            w.writerow([int(a), int(b), repr(float(s))])
    fmt = lambda v: "[" + ", ".join(repr(float(x)) for x in v) + "]"  # noqa: E731
    text = f"size_um = {fmt(vol.size_um)}\norigin_um = {fmt(vol.origin_um)}\n"
    if any(vol.periodic):
        text += ("# a simulated periodic packing: the volume is its whole box along these axes\n"
                 "periodic = [" + ", ".join("true" if p else "false" for p in vol.periodic)
                 + "]\n")
    (directory / "volume.toml").write_text(text)
    return directory


def _from_arrays(arrays: dict, where: str) -> dict:
    """A part from observed.npz's arrays held in memory (``Observation.arrays()``)."""
    return _parse({k: np.asarray(v) for k, v in arrays.items()}, where)


def _pool(parts: list[dict], sigma: float | None = None) -> Observed:
    def cat(name):
        arrays = [p[name] for p in parts]
        return None if any(a is None for a in arrays) else np.concatenate(arrays)

    has = all(p.get("positions_um") is not None for p in parts)
    kw = {}
    if has:
        offsets = np.cumsum([0] + [p["radii_um"].size for p in parts])
        dims = {p["positions_um"].shape[1] for p in parts}
        if len(dims) > 1:
            raise SceneError("observed: the files mix 2D and 3D droplets")
        kw = dict(positions_um=cat("positions_um"), radii_um=cat("radii_um"),
                  i=np.concatenate([p["i"] + o for p, o in zip(parts, offsets)]),
                  j=np.concatenate([p["j"] + o for p, o in zip(parts, offsets)]),
                  droplet_set=np.concatenate([np.full(p["radii_um"].size, s)
                                              for s, p in enumerate(parts)]),
                  volumes=tuple(p["volume"] for p in parts))
    fb = [p["force_bearing"] for p in parts]
    if all(f is None for f in fb):
        force_bearing = None
    else:
        n = [p["area_um2"].size if p["area_um2"] is not None else p["force_N"].size for p in parts]
        force_bearing = np.concatenate([np.ones(k, bool) if f is None else f
                                        for f, k in zip(fb, n)])
    sigmas = [p["sigma"] for p in parts]
    if sigma is None and sigmas[0] is not None and len(set(sigmas)) == 1:
        sigma = sigmas[0]
    obs = Observed(cat("force_N"), cat("area_um2"), cat("reduced_radius_um"), len(parts), sigma,
                   force_bearing=force_bearing, sources=tuple(p["source"] for p in parts), **kw)
    for name, arr in (("force", obs.force_N), ("area", obs.area_um2)):
        if arr is not None and arr.size < 10:
            raise SceneError(f"observed {name}: {arr.size} values; at least 10 are needed")
    return obs


def load_observed(paths: str | Path | Sequence[str | Path]) -> Observed:
    """Read observations: ``observed.npz`` files, dataset directories (droplets.csv,
    facets.csv, volume.toml), a jam's contacts.npz, or tables of areas — one or a list, pooled
    (module docstring). A ``force_bearing`` field, if present, selects the facets whose
    values are compared (a jam's contacts between non-rattlers)."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if not paths:
        raise SceneError("observed: no files given")
    parts = []
    for path in map(Path, paths):
        if path.is_dir():
            parts.append(read_dataset(path))
        elif not path.exists():
            raise SceneError(f"{path}: no such file or directory")
        else:
            parts.append(_read_npz(path))
    return _pool(parts)
