"""A packing as a confocal microscope records it (Brujić et al. 2003, Sec. 2; SPEC §1).

The experiment did not see every contact of an infinite packing: it imaged a 76.3 × 76.3 ×
23.6 µm volume (256 × 256 × 64 voxels of 0.30 × 0.30 × 0.37 µm) 30 µm below the sample's upper
surface, located droplet centres and radii by Fourier filtering (sub-voxel accuracy), found the
contact facets by an intensity threshold, took forces from the Princen formula f = σ A / R̃ on
the measured areas and radii, and fitted a histogram. :func:`observe` does the same to a
simulated packing, so that the comparison with the paper's n = 0.9 is like for like:

* **the imaging volume** — a box of ``volume_um`` at ``origin_um`` (periodic packings; the
  position does not matter statistically) or with its top ``depth_um`` below the free surface
  (column scenes). Along an axis where the packing's box is not larger than the volume, the
  whole box is seen (periodic, nothing cut there).
* **droplets seen** — those whose centre lies in the volume (their centre and radius are
  measured; a droplet cut by an edge with its centre outside is not located).
* **facets seen** — contacts of two droplets seen, the facet disc (radius a = √(A/π), normal
  along the line of centres) measured by its part inside the volume (``cut_facets``), kept when
  it covers at least ``detection_limit_voxels`` voxels: a plane of normal n̂ and area A crosses
  N_vox = A Σ_k v_k |n̂_k| / (v_x v_y v_z) voxels of sides v.
* **errors** — on the area, the voxel grid's counting error sd = √(P h³ / 12) for a disc of
  perimeter P on a grid of spacing h = √(v_x v_y v_z / Σ_k v_k |n̂_k|) (the voxel's cross-section
  in the facet's plane, so a facet tilted towards the optical axis z is seen through the coarser
  axial voxel; each of the P/h boundary voxels adds an error uniform in ±h²/2), times
  ``area_error``, and a relative calibration error ``area_relative_error`` in quadrature; on
  each radius a normal error of ``radius_error_um``. The draws are fixed by ``seed`` (per
  contact pair and per droplet), so the same packing is always seen the same way.
* **forces** — ``princen``: f = σ A_m / R̃_m from the measured values (what the paper did; the
  apparent force whatever the packing's α); ``true``: the packing's law f = σ R̃ (A/R̃²)^α on
  them.
* **fits** — maximum likelihood (``jamjax.observables.fit_gamma``) and least squares on the
  histogram of f/⟨f⟩ as the paper fitted (``lsq_bins`` bins over [0, ``lsq_range_fbar``] f̄,
  density normalised by the number of forces, the normalised law P(f) = Γ(n + 1, f̄ = 1)
  fitted for n alone).
* **φ seen** — by image analysis on the voxel grid: the volume of the droplets inside the
  imaging volume over its volume, overlaps counted for both droplets (a real droplet deforms at
  constant volume, so this is the oil fraction its image shows), and the union of the spheres
  (``phi_seen_union``).

Presets: ``paper`` (the experiment's instrument) and ``ideal`` (the whole packing, every
force-bearing contact, exact true forces: it reproduces summary.json's fit). Any key can be
changed (``Microscope.updated``; ``--set microscope.key=value`` on the command line); a bad value
is refused in one line naming it.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import observables as obs
from .io.scene import SceneError, _boolean, _choice, _integer, _number, _number_list
from .results import Packing

__all__ = ["Microscope", "MICROSCOPES", "Observation", "Window", "load_microscope", "observe",
           "window", "measure", "draws", "seen_contacts", "lsq_fit"]

FORCE_MODELS = ("princen", "true")
INF = math.inf


@dataclasses.dataclass(frozen=True)
class Microscope:
    """What a microscope sees and how well (lengths in µm). See the module docstring.

    The ``paper`` preset (Brujić et al. 2003, Sec. 2), every default with its reason:

    * ``volume_um = (76.3, 76.3, 23.6)``: the imaged volume, 256 × 256 × 64 voxels;
    * ``voxel_um = (0.30, 0.30, 0.37)``: 76.3/256 and 23.6/64 µm; the last axis is the optical
      axis;
    * ``depth_um = 30``: "30 µm below the sample's upper surface" (the top of the volume; used
      for column scenes, which have a surface);
    * ``origin_um = (0, 0, 0)``: the volume's lower corner in a periodic box (any place is
      statistically the same);
    * ``detection_limit_voxels = 2``: a single bright voxel cannot be told from noise, and a
      facet of two voxels (≈ 0.07 µm², a disc ≈ 0.3 µm across) is at the lateral resolution of a
      confocal microscope, so smaller facets are not resolved. An assumption: the paper gives
      no limit, and n seen rises steeply with it (docs/paper.md shows the scan);
    * ``area_error = 1``: the voxel-counting error of the facet area, on;
    * ``area_relative_error = 0``: no calibration error (the paper quotes none);
    * ``radius_error_um = 0.03``: the centre-finding's "sub-voxel accuracy", a tenth of a
      lateral voxel (the paper gives no figure);
    * ``cut_facets = true``: a facet crossing the volume's edge is measured by its inside part;
    * ``forces = "princen"``: f = σ A / R̃ on the measured values, as the paper did;
    * ``force_bearing_only = false``: an image cannot tell a rattler's contact from a loaded
      one;
    * ``lsq_bins = 20``, ``lsq_range_fbar = 4``: bins of 0.2 f̄ over the range of the paper's
      Fig. 4 histogram;
    * ``seed = 0``: the measurement errors' draws.
    """

    name: str = "paper"
    volume_um: tuple[float, ...] = (76.3, 76.3, 23.6)
    voxel_um: tuple[float, ...] = (0.30, 0.30, 0.37)
    depth_um: float = 30.0
    origin_um: tuple[float, ...] = (0.0, 0.0, 0.0)
    detection_limit_voxels: float = 2.0
    area_error: float = 1.0
    area_relative_error: float = 0.0
    radius_error_um: float = 0.03
    cut_facets: bool = True
    forces: str = "princen"
    force_bearing_only: bool = False
    lsq_bins: int = 20
    lsq_range_fbar: float = 4.0
    seed: int = 0

    def __post_init__(self):
        f = "microscope."
        check = object.__setattr__
        check(self, "volume_um", _volume(self.volume_um))
        check(self, "voxel_um", _number_list(f + "voxel_um", list(self.voxel_um), length=None,
                                             lo=0.0, what=" (µm)"))
        check(self, "origin_um", _number_list(f + "origin_um", list(self.origin_um), length=None,
                                              lo=None, what=" (µm)"))
        for key, n in (("volume_um", self.volume_um), ("voxel_um", self.voxel_um),
                       ("origin_um", self.origin_um)):
            if len(n) not in (2, 3):
                raise SceneError(f"{f}{key} = {list(n)}: expected 2 or 3 values (one per axis)")
        check(self, "depth_um", _number(f + "depth_um", self.depth_um, lo=0.0, lo_open=False,
                                        what=" (µm below the free surface)"))
        check(self, "detection_limit_voxels",
              _number(f + "detection_limit_voxels", self.detection_limit_voxels, lo=0.0,
                      lo_open=False, what=" (voxels)"))
        check(self, "area_error", _number(f + "area_error", self.area_error, lo=0.0,
                                          lo_open=False, what=" (1: the voxel grid's error)"))
        check(self, "area_relative_error",
              _number(f + "area_relative_error", self.area_relative_error, lo=0.0,
                      lo_open=False, hi=1.0))
        check(self, "radius_error_um", _number(f + "radius_error_um", self.radius_error_um,
                                               lo=0.0, lo_open=False, what=" (µm)"))
        _boolean(f + "cut_facets", self.cut_facets)
        _boolean(f + "force_bearing_only", self.force_bearing_only)
        _choice(f + "forces", self.forces, FORCE_MODELS)
        check(self, "lsq_bins", _integer(f + "lsq_bins", self.lsq_bins, lo=3))
        check(self, "lsq_range_fbar", _number(f + "lsq_range_fbar", self.lsq_range_fbar, lo=0.0))
        check(self, "seed", _integer(f + "seed", self.seed, lo=0))
        if not isinstance(self.name, str):
            raise SceneError(f"{f}name = {self.name!r}: expected a string")

    @property
    def exact(self) -> bool:
        """No measurement error at all (areas and radii as they are)."""
        return self.area_error == 0 and self.area_relative_error == 0 and self.radius_error_um == 0

    def updated(self, overrides: Mapping[str, Any]) -> Microscope:
        """A copy with keys changed; keys may be given as ``key`` or ``microscope.key``."""
        fields = {f.name for f in dataclasses.fields(self)}
        changes = {}
        for dotted, value in overrides.items():
            key = dotted.split(".", 1)[1] if dotted.startswith("microscope.") else dotted
            if key not in fields:
                raise SceneError(f"microscope.{key}: unknown key; allowed: "
                                 f"{', '.join(sorted(fields - {'name'}))}")
            if isinstance(getattr(self, key), tuple) and not isinstance(value, (list, tuple)):
                raise SceneError(f"microscope.{key} = {value!r}: expected a list, e.g. "
                                 f"{list(getattr(self, key))}")
            changes[key] = tuple(value) if isinstance(value, list) else value
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


def _volume(values) -> tuple[float, ...]:
    """The imaging volume's sides: positive numbers, ``inf`` meaning the whole box."""
    field = "microscope.volume_um"
    if not isinstance(values, (list, tuple)):
        raise SceneError(f"{field} = {values!r}: expected a list of 2 or 3 sides (µm)")
    out = []
    for k, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or v <= 0:
            raise SceneError(f"{field}[{k}] = {v!r}: must be a positive number of µm "
                             "(inf: the whole box along that axis)")
        out.append(float(v))
    return tuple(out)


MICROSCOPES: dict[str, Microscope] = {
    "paper": Microscope(),
    "ideal": Microscope(name="ideal", volume_um=(INF, INF, INF), depth_um=0.0,
                        detection_limit_voxels=0.0, area_error=0.0, radius_error_um=0.0,
                        cut_facets=False, forces="true", force_bearing_only=True),
}


def load_microscope(spec: str | Path | Mapping | Microscope = "paper",
                    overrides: Mapping[str, Any] | None = None) -> Microscope:
    """A microscope from a preset name (``paper``, ``ideal``), a TOML file (a ``[microscope]``
    table, or bare keys; ``preset = "ideal"`` starts from another preset), a mapping or a
    Microscope, with ``overrides`` applied."""
    if isinstance(spec, Microscope):
        m = spec
    elif isinstance(spec, str) and spec in MICROSCOPES:
        m = MICROSCOPES[spec]
    elif isinstance(spec, Mapping):
        data = dict(spec.get("microscope", spec))
        base = data.pop("preset", "paper")
        if base not in MICROSCOPES:
            raise SceneError(f"microscope.preset = {base!r}: must be one of "
                             f"{', '.join(map(repr, MICROSCOPES))}")
        m = MICROSCOPES[base].updated(data)
    elif isinstance(spec, (str, Path)):
        path = Path(spec)
        if not path.is_file():
            raise SceneError(f"--microscope {spec}: not a preset ({', '.join(MICROSCOPES)}) "
                             "nor a TOML file")
        try:
            data = tomllib.loads(path.read_text())
        except (ValueError, UnicodeDecodeError) as err:
            raise SceneError(f"{path}: not a microscope TOML file ({err})") from None
        m = load_microscope(data)
        m = dataclasses.replace(m, name=path.stem)
    else:
        raise SceneError(f"microscope: expected a preset name, a path or a mapping, got "
                         f"{type(spec).__name__}")
    return m.updated(overrides) if overrides else m


# --------------------------------------------------------------------------- measurement model
# Written once for NumPy (observe) and jax.numpy (inference through the microscope): ``xp`` is
# the array module. Every function is finite with finite gradients for contacts (δ > 0).


def _inside_fraction(xp, t):
    """Area fraction of a unit disc on the positive side of a chord at signed distance t."""
    inner = xp.abs(t) < 1.0
    ts = xp.where(inner, t, 0.0)
    part = 1.0 - (xp.arccos(ts) - ts * xp.sqrt(1.0 - ts * ts)) / math.pi
    return xp.where(inner, part, xp.where(t >= 1.0, 1.0, 0.0))


def visible_fraction(xp, centre, normal, radius, width, cut_axes):
    """Fraction of each facet disc (centre (C, d) in window coordinates, unit normal (C, d),
    radius (C,)) inside [0, width_k) along the ``cut_axes`` (a bool per axis); the faces are
    treated one at a time (exact unless a disc crosses two faces)."""
    frac = xp.ones(centre.shape[:1], dtype=centre.dtype)
    for k, cut in enumerate(cut_axes):
        if not cut:
            continue
        extent = radius * xp.sqrt(xp.maximum(1.0 - normal[:, k] ** 2, 1e-12))
        frac = frac * _inside_fraction(xp, centre[:, k] / extent)
        frac = frac * _inside_fraction(xp, (width[k] - centre[:, k]) / extent)
    return frac


def _voxel_width(xp, normal, voxel):
    """Σ_k v_k |n̂_k|: the voxel's width along the facet normal."""
    return sum(voxel[k] * xp.sqrt(normal[:, k] ** 2 + 1e-300) for k in range(len(voxel)))


def voxel_count(xp, area, normal, voxel):
    """Voxels a plane facet of ``area`` (µm²) and unit normal crosses."""
    return area * _voxel_width(xp, normal, voxel) / float(np.prod(voxel))


def area_sd(xp, area, full_area, normal, voxel, m: Microscope):
    """Standard deviation of a measured facet area (µm²): the voxel grid's counting error of
    the visible part of a disc, and the relative calibration error, in quadrature."""
    h3 = (float(np.prod(voxel)) / _voxel_width(xp, normal, voxel)) ** 1.5
    perimeter = 2.0 * math.sqrt(math.pi) * xp.sqrt(full_area) * area / xp.maximum(full_area, 1e-300)
    var = (m.area_error ** 2) * perimeter * h3 / 12.0 + (m.area_relative_error * area) ** 2
    return xp.sqrt(var + 1e-300)


def measure(xp, *, area, normal, facet_centre, width, cut_axes, radius_i, radius_j, alpha,
            z_area, z_i, z_j, m: Microscope, voxel):
    """The microscope's measurement of the given facets (µm, µm²): returns (measured area,
    measured R̃, voxels covered, visible fraction, apparent reduced force σ-free in µm:
    f/σ = A/R̃ for ``princen``, R̃ (A/R̃²)^α for ``true``)."""
    full = area
    if m.cut_facets and any(cut_axes):
        vis = visible_fraction(xp, facet_centre, normal, xp.sqrt(full / math.pi), width, cut_axes)
    else:
        vis = xp.ones_like(full)
    seen_area = full * vis
    if m.area_error or m.area_relative_error:
        seen_area = seen_area + area_sd(xp, seen_area, full, normal, voxel, m) * z_area
    seen_area = xp.maximum(seen_area, 0.0)
    ri = radius_i + m.radius_error_um * z_i
    rj = radius_j + m.radius_error_um * z_j
    rt = 2.0 * ri * rj / (ri + rj)
    voxels = voxel_count(xp, seen_area, normal, voxel)
    if m.forces == "princen":
        force = seen_area / rt
    else:
        safe = xp.where(seen_area > 0, seen_area, 1.0)
        force = xp.where(seen_area > 0, rt * (safe / rt**2) ** alpha, 0.0)
    return seen_area, rt, voxels, vis, force


# --------------------------------------------------------------------------- the window


@dataclasses.dataclass(frozen=True)
class Window:
    """The imaging volume in the packing's own frame (µm): ``origin`` its lower corner,
    ``width`` its sides (the box's where it is the whole box), ``cut`` the axes it cuts, and
    ``periodic`` the axes that wrap (all but a column's vertical)."""

    origin: np.ndarray
    width: np.ndarray
    cut: tuple[bool, ...]
    periodic: tuple[bool, ...]

    def coordinates(self, x_um: np.ndarray, box_um: np.ndarray) -> np.ndarray:
        """Window coordinates of points (…, d) in µm: periodic axes wrapped into [0, L)."""
        u = x_um - self.origin
        return np.where(np.array(self.periodic), np.mod(u, box_um), u)

    def contains(self, u: np.ndarray) -> np.ndarray:
        inside = np.ones(u.shape[:-1], bool)
        for k, cut in enumerate(self.cut):
            if cut:
                inside &= (u[..., k] >= 0) & (u[..., k] < self.width[k])
        return inside


def _axes(values, d: int, key: str) -> np.ndarray:
    v = np.asarray(values, float)
    if v.size < d:
        raise SceneError(f"microscope.{key} = {list(values)}: needs {d} values for a {d}D packing")
    return v[:d]


def window(p: Packing, m: Microscope) -> Window:
    """Where the microscope looks in packing ``p`` (µm)."""
    ell = p.units.length_um
    d = p.dim
    box = p.box * ell
    vol = _axes(m.volume_um, d, "volume_um")
    origin = _axes(m.origin_um, d, "origin_um").copy()
    periodic = [True] * d
    cut = [bool(vol[k] < box[k]) for k in range(d)]
    width = np.where(cut, vol, box)
    if p.column is not None:
        from .geometry import surface_height

        periodic[-1] = False
        surface = surface_height(p) * ell
        top = surface - m.depth_um
        if top <= 0:
            raise SceneError(f"microscope.depth_um = {m.depth_um:g}: the column's free surface is "
                             f"only {surface:.1f} µm high")
        bottom = max(0.0, top - vol[-1])
        origin[-1] = bottom
        width[-1] = top - bottom
        cut[-1] = True
    return Window(origin, width, tuple(cut), tuple(periodic))


# --------------------------------------------------------------------------- observe


@dataclasses.dataclass(frozen=True, eq=False)
class Observation:
    """A packing as the microscope saw it (µm, µm², N). Arrays are per facet seen, in the order
    of ``contacts`` (indices into ``packing.contacts``), unless said otherwise."""

    microscope: Microscope
    window: Window
    droplets: np.ndarray          # (N,) bool: droplet seen
    contacts: np.ndarray          # (F,) facets seen
    area_um2: np.ndarray          # measured facet area
    reduced_radius_um: np.ndarray  # measured R̃
    force_N: np.ndarray           # measured force (Princen or the true law on measured values)
    true_area_um2: np.ndarray     # the packing's area of those contacts
    true_force_N: np.ndarray      # the packing's force of those contacts
    voxels: np.ndarray            # voxels the measured facet covers
    n_candidates: int             # facets of two droplets seen, inside the volume
    fit: obs.GammaFit             # maximum likelihood on f / ⟨f⟩
    fit_lsq: tuple[float, float]  # least squares on the histogram (n, error)
    phi_seen: float
    phi_seen_union: float
    all_forces: np.ndarray        # f/⟨f⟩ of every force-bearing contact of the packing

    @property
    def n_droplets_seen(self) -> int:
        return int(np.sum(self.droplets))

    @property
    def n_forces_seen(self) -> int:
        return int(self.contacts.size)

    @property
    def forces_per_droplet(self) -> float:
        """2 F / droplets seen: the mean number of facets measured per droplet (the paper's
        1234 forces of 450 droplets give 5.5)."""
        return 2.0 * self.n_forces_seen / max(self.n_droplets_seen, 1)

    def normalized_forces(self) -> np.ndarray:
        return self.force_N / np.mean(self.force_N) if self.force_N.size else self.force_N

    def to_json(self) -> dict[str, Any]:
        """observed.json (SPEC §3 names)."""
        all_fit = obs.fit_gamma(self.all_forces)
        return {
            "n_droplets_seen": self.n_droplets_seen,
            "n_forces_seen": self.n_forces_seen,
            "forces_per_droplet": self.forces_per_droplet,
            "n_facets_in_volume": self.n_candidates,
            "n_below_detection_limit": self.n_candidates - self.n_forces_seen,
            "fit_n": self.fit.n, "fit_n_err": self.fit.n_err,
            "fit_coefficient": self.fit.coefficient,
            "fit_n_lsq": self.fit_lsq[0], "fit_n_lsq_err": self.fit_lsq[1],
            "lsq_bins": self.microscope.lsq_bins,
            "lsq_range_fbar": [0.0, self.microscope.lsq_range_fbar],
            "phi_seen": self.phi_seen, "phi_seen_union": self.phi_seen_union,
            "mean_force_N": float(np.mean(self.force_N)) if self.force_N.size else None,
            "volume_seen_um": self.window.width, "volume_origin_um": self.window.origin,
            "volume_cut_axes": list(self.window.cut),
            "all_contacts": {"n_forces": all_fit.n_samples, "fit_n": all_fit.n,
                             "fit_n_err": all_fit.n_err},
            "microscope": self.microscope.to_dict(),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """observed.npz: the table ``jamjax fit-alpha`` reads (area µm², reduced_radius µm,
        force N), and the facets' contact indices, true values and voxels."""
        return {"area": self.area_um2, "reduced_radius": self.reduced_radius_um,
                "force": self.force_N, "contact": self.contacts, "true_area": self.true_area_um2,
                "true_force": self.true_force_N, "voxels": self.voxels,
                "units": np.array("force N, area um^2, lengths um")}


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser (Steele, Lea & Flood 2014) on uint64 arrays (wrapping)."""
    x = np.asarray(x, np.uint64)
    with np.errstate(over="ignore"):
        x = x + np.uint64(0x9E3779B97F4A7C15)
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _normals(seed: int, stream: int, a, b) -> np.ndarray:
    """Standard normals keyed by (seed, stream, a, b): the same key gives the same draw whatever
    else is drawn (Box–Muller on two hashed uniforms)."""
    a = np.asarray(a, np.uint64)
    b = np.asarray(b, np.uint64)
    with np.errstate(over="ignore"):
        key = _splitmix64(np.uint64(seed) * np.uint64(0x100000001B3) + np.uint64(stream))
        h1 = _splitmix64(key ^ _splitmix64(a * np.uint64(0xD6E8FEB86659FD93) + b))
    h2 = _splitmix64(h1)
    u1 = ((h1 >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
    u2 = ((h2 >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * math.pi * u2)


def draws(m: Microscope, i, j, n: int):
    """The measurement errors' standard normals: one per contact, keyed by its pair (i, j), and
    one per droplet (N = n): a contact keeps its error when others open or close, and the same
    packing is always seen the same way."""
    return _normals(m.seed, 1, i, j), _normals(m.seed, 2, np.arange(n), 0)


def facets(p: Packing, win: Window):
    """Per contact of ``p``: unit normal (C, d), the facet centre in window coordinates (µm)."""
    ell = p.units.length_um
    c = p.contacts
    normal = c.branch / np.where(c.distance > 0, c.distance, 1.0)[:, None]
    ri, rj = p.radii[c.i], p.radii[c.j]
    x_i = (c.distance**2 + ri**2 - rj**2) / (2.0 * np.where(c.distance > 0, c.distance, 1.0))
    u_i = win.coordinates(p.positions[c.i] * ell, p.box * ell)
    return normal, u_i + (x_i * ell)[:, None] * normal


def candidates(p: Packing, m: Microscope, win: Window | None = None):
    """(droplets seen (N,), candidate contacts (indices): both droplets seen, facet centre in the
    volume, and force-bearing if the microscope asks)."""
    win = win or window(p, m)
    ell = p.units.length_um
    u = win.coordinates(p.positions * ell, p.box * ell)
    seen = win.contains(u)
    c = p.contacts
    keep = seen[c.i] & seen[c.j]
    if m.force_bearing_only:
        keep &= obs.force_bearing(p)
    _, centre = facets(p, win)
    keep &= win.contains(centre)
    return seen, np.flatnonzero(keep)


def _measured(p: Packing, m: Microscope, win: Window):
    """The measurement of every candidate facet: (droplets seen, candidate indices, measured
    area, measured R̃, voxels, σ-free force (µm), detected mask)."""
    ell = p.units.length_um
    voxel = _axes(m.voxel_um, p.dim, "voxel_um")
    seen, idx = candidates(p, m, win)
    c = p.contacts
    normal, centre = facets(p, win)
    z_area, z_radius = draws(m, c.i, c.j, p.n)
    area, rt, voxels, _, fred = measure(
        np, area=c.area[idx] * ell**2, normal=normal[idx], facet_centre=centre[idx],
        width=win.width, cut_axes=win.cut, radius_i=p.radii[c.i[idx]] * ell,
        radius_j=p.radii[c.j[idx]] * ell, alpha=p.alpha, z_area=z_area[idx],
        z_i=z_radius[c.i[idx]], z_j=z_radius[c.j[idx]], m=m, voxel=voxel)
    detected = (area > 0) & (voxels >= m.detection_limit_voxels)
    return seen, idx, area, rt, voxels, fred, detected


def seen_contacts(p: Packing, microscope: str | Path | Mapping | Microscope = "paper") -> np.ndarray:
    """Indices into ``p.contacts`` of the facets the microscope measures (what :func:`observe`
    selects, without its fits and φ)."""
    m = load_microscope(microscope)
    _, idx, *_, detected = _measured(p, m, window(p, m))
    return idx[detected]


def observe(p: Packing, microscope: str | Path | Mapping | Microscope = "paper",
            overrides: Mapping[str, Any] | None = None) -> Observation:
    """Packing ``p`` as ``microscope`` records it (see the module docstring)."""
    m = load_microscope(microscope, overrides)
    win = window(p, m)
    ell = p.units.length_um
    sigma = p.units.sigma_N_per_m
    seen, idx, area, rt, voxels, fred, detected = _measured(p, m, win)
    c = p.contacts
    sel = idx[detected]
    force = fred[detected] * sigma * 1e-6          # σ [N/m] · µm
    fit = obs.fit_gamma(force)
    lsq = lsq_fit(force, m.lsq_bins, m.lsq_range_fbar, start=fit.n)
    phi, phi_union = _phi_seen(p, win, _axes(m.voxel_um, p.dim, "voxel_um"))
    return Observation(m, win, seen, sel, area[detected], rt[detected], force,
                       c.area[sel] * ell**2, c.force[sel] * p.units.force_N, voxels[detected],
                       int(idx.size), fit, lsq, phi, phi_union, obs.normalized_forces(p))


def lsq_fit(forces, bins: int = 20, range_fbar: float = 4.0, start: float = 0.5):
    """Least-squares fit of P(f) = Γ-law(n, f̄ = 1) to the histogram of f/⟨f⟩ (``bins`` equal
    bins over [0, range_fbar], density = count / (M · width)), as the paper fitted its Fig. 4.
    Returns (n, standard error from the fit's covariance); NaN for fewer than 10 forces."""
    f = np.asarray(forces, float)
    f = f[f > 0]
    if f.size < 10:
        return float("nan"), float("nan")
    x = f / f.mean()
    edges = np.linspace(0.0, range_fbar, bins + 1)
    counts, _ = np.histogram(x, edges)
    density = counts / (x.size * np.diff(edges))
    centres = 0.5 * (edges[1:] + edges[:-1])
    from scipy.optimize import curve_fit

    def law_(xv, n):
        k = n + 1.0
        return np.exp(k * np.log(k) + n * np.log(xv) - k * xv - math.lgamma(k))

    try:
        (n,), cov = curve_fit(law_, centres, density, p0=[min(max(start, -0.5), 10.0)],
                              bounds=(-0.95, 50.0))
    except (RuntimeError, ValueError):
        return float("nan"), float("nan")
    return float(n), float(math.sqrt(cov[0, 0])) if np.isfinite(cov[0, 0]) else float("nan")


def _phi_seen(p: Packing, win: Window, voxel: np.ndarray) -> tuple[float, float]:
    """φ inside the imaging volume on the voxel grid: (sphere volumes inside, overlaps counted
    for both droplets; the union of the spheres). The whole periodic box gives Σv/V exactly."""
    ell = p.units.length_um
    box = p.box * ell
    d = p.dim
    if not any(win.cut) and all(win.periodic):
        phi = obs.volume_fraction(p)
        return phi, float("nan") if p.n > 20_000 else _grid_phi(p, win, voxel, box, d)[1]
    return _grid_phi(p, win, voxel, box, d)


def _grid_phi(p, win, voxel, box, d):
    # voxel centres: n_k = round(width / v) cells per axis (the box tiled exactly where whole)
    counts = [max(1, int(round(win.width[k] / voxel[k]))) for k in range(d)]
    step = win.width / np.array(counts)
    wrap = [not win.cut[k] and win.periodic[k] for k in range(d)]
    ell = p.units.length_um
    u = win.coordinates(p.positions * ell, box)
    radii = p.radii * ell
    total = np.zeros(counts, np.int32)
    # every droplet and its periodic images that reach into the volume
    shifts = [(-box[k], 0.0) if (win.periodic[k] and win.cut[k]) else (0.0,)
              for k in range(d)]
    import itertools

    for shift in itertools.product(*shifts):
        centre = u + np.array(shift)
        for n in np.flatnonzero(np.all([(centre[:, k] + radii > 0) & (centre[:, k] - radii < win.width[k])
                                        if win.cut[k] else np.ones(p.n, bool)
                                        for k in range(d)], axis=0)):
            idx, coord = [], []
            for k in range(d):
                lo = int(math.floor((centre[n, k] - radii[n]) / step[k] - 0.5))
                hi = int(math.ceil((centre[n, k] + radii[n]) / step[k] - 0.5))
                cells = np.arange(lo, hi + 1)
                x = (cells + 0.5) * step[k]
                if wrap[k]:
                    cells = np.mod(cells, counts[k])
                else:
                    ok = (cells >= 0) & (cells < counts[k])
                    cells, x = cells[ok], x[ok]
                idx.append(cells)
                coord.append(x - centre[n, k])
            r2 = sum(np.meshgrid(*[c**2 for c in coord], indexing="ij", sparse=True))
            inside = r2 < radii[n] ** 2
            total[np.ix_(*idx)] += inside
    n_cells = total.size
    return float(total.sum() / n_cells), float(np.count_nonzero(total) / n_cells)

