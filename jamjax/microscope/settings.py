"""What a microscope sees and how well: the ``Microscope`` settings, the ``paper`` and ``ideal``
presets, and loading them from a name, a TOML file or a mapping."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..scene.fields import SceneError, boolean, choice, integer, number, number_list

__all__ = ["Microscope", "MICROSCOPES", "FORCE_MODELS", "load_microscope"]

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
    * ``centre_error_um = (0.03, 0.03, 0.037)``: the located centres' error per axis, a tenth of
      a voxel, the same sub-voxel accuracy (an assumption: the paper gives no figure); only the
      force balance (``jamjax.force_balance``) uses centres, through the facets' directions;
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
    centre_error_um: tuple[float, ...] = (0.03, 0.03, 0.037)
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
        check(self, "voxel_um", number_list(f + "voxel_um", list(self.voxel_um), length=None,
                                             lo=0.0, what=" (µm)"))
        check(self, "origin_um", number_list(f + "origin_um", list(self.origin_um), length=None,
                                              lo=None, what=" (µm)"))
        check(self, "centre_error_um", number_list(f + "centre_error_um",
                                                    list(self.centre_error_um), length=None,
                                                    lo=0.0, lo_open=False, what=" (µm)"))
        for key, n in (("volume_um", self.volume_um), ("voxel_um", self.voxel_um),
                       ("origin_um", self.origin_um), ("centre_error_um", self.centre_error_um)):
            if len(n) not in (2, 3):
                raise SceneError(f"{f}{key} = {list(n)}: expected 2 or 3 values (one per axis)")
        check(self, "depth_um", number(f + "depth_um", self.depth_um, lo=0.0, lo_open=False,
                                        what=" (µm below the free surface)"))
        check(self, "detection_limit_voxels",
              number(f + "detection_limit_voxels", self.detection_limit_voxels, lo=0.0,
                      lo_open=False, what=" (voxels)"))
        check(self, "area_error", number(f + "area_error", self.area_error, lo=0.0,
                                          lo_open=False, what=" (1: the voxel grid's error)"))
        check(self, "area_relative_error",
              number(f + "area_relative_error", self.area_relative_error, lo=0.0,
                      lo_open=False, hi=1.0))
        check(self, "radius_error_um", number(f + "radius_error_um", self.radius_error_um,
                                               lo=0.0, lo_open=False, what=" (µm)"))
        boolean(f + "cut_facets", self.cut_facets)
        boolean(f + "force_bearing_only", self.force_bearing_only)
        choice(f + "forces", self.forces, FORCE_MODELS)
        check(self, "lsq_bins", integer(f + "lsq_bins", self.lsq_bins, lo=3))
        check(self, "lsq_range_fbar", number(f + "lsq_range_fbar", self.lsq_range_fbar, lo=0.0))
        check(self, "seed", integer(f + "seed", self.seed, lo=0))
        if not isinstance(self.name, str):
            raise SceneError(f"{f}name = {self.name!r}: expected a string")

    @property
    def exact(self) -> bool:
        """No measurement error at all (areas and radii as they are)."""
        return (self.area_error == 0 and self.area_relative_error == 0
                and self.radius_error_um == 0 and not any(self.centre_error_um))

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
                        centre_error_um=(0.0, 0.0, 0.0), cut_facets=False, forces="true",
                        force_bearing_only=True),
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
