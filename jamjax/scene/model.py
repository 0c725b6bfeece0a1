"""Scenes: the declarative description of what to simulate.

A scene is a TOML file (or the same thing built in Python) with the sections ``[particles]``,
``[material]``, ``[state]``, ``[run]`` and ``[output]``. Every value is checked when the scene is
built; a bad value raises :class:`SceneError` with one line naming the field, the value and what
is allowed. Physical units throughout: radii in µm, σ in N/m, Π in Pa.

Example::

    >>> import jamjax
    >>> scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": 500})
    >>> scene.particles.n
    500
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from ..physics.law import LAWS
from ..physics.units import Units
from .fields import (SceneError, boolean, choice, display_name, integer, is_number, number,
                     number_list, toml_value)

__all__ = [
    "SceneError",
    "Particles",
    "Material",
    "State",
    "Run",
    "Output",
    "Scene",
    "load_scene",
    "parse_overrides",
    "PRESETS",
]

DISTRIBUTIONS = ("monodisperse", "bidisperse", "gaussian", "file")
# Which [particles] keys each distribution uses; the others must be absent.
_DISTRIBUTION_KEYS = {
    "monodisperse": ("radii_um",),
    "bidisperse": ("radii_um", "fractions"),
    "gaussian": ("mean_um", "sd_um", "min_um", "max_um"),
    "file": ("file",),
}
_ALL_DISTRIBUTION_KEYS = ("radii_um", "fractions", "mean_um", "sd_um", "min_um", "max_um", "file")
PRECISIONS = ("float64", "float32")
# Smallest relative force residual each precision reaches reliably: float32 stalls at
# max|F|/<f> ~ 1e-6..1e-5, float64 at ~1e-14 (docs/performance.md §2).
PRECISION_FLOOR = {"float64": 1e-13, "float32": 1e-5}
BACKENDS = ("auto", "jax", "numba")
PROTOCOLS = ("fire", "damped_md")
PAIR_METHODS = ("auto", "cell_list", "dense")
BOXES = ("isotropic", "orthorhombic", "triclinic")
GSD_MODES = ("final", "none")
PRESETS = ("bidisperse", "polydisperse", "experiment", "monodisperse", "centrifuge")


# --------------------------------------------------------------------------- sections


@dataclasses.dataclass(frozen=True)
class Particles:
    """Droplet count and size distribution (radii in µm).

    ``distribution`` is one of ``monodisperse`` (``radii_um = [R]``), ``bidisperse``
    (``radii_um = [R1, R2]``, ``fractions = [x1, x2]``), ``gaussian`` (``mean_um``, ``sd_um``,
    truncated to ``[min_um, max_um]``) or ``file`` (``file``: a text or .npy file of radii in µm;
    used as is when it holds exactly ``n`` radii, otherwise resampled with replacement).
    """

    n: int = 2000
    distribution: str = "bidisperse"
    radii_um: tuple[float, ...] | None = None
    fractions: tuple[float, ...] | None = None
    mean_um: float | None = None
    sd_um: float | None = None
    min_um: float | None = None
    max_um: float | None = None
    file: str | None = None

    def __post_init__(self):
        s = "particles"
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("n", integer(f"{s}.n", self.n, lo=2, hi=10_000_000, what=" (number of droplets)"))
        d = choice(f"{s}.distribution", self.distribution, DISTRIBUTIONS)
        for key in _ALL_DISTRIBUTION_KEYS:
            if key not in _DISTRIBUTION_KEYS[d] and getattr(self, key) is not None:
                users = [k for k, keys in _DISTRIBUTION_KEYS.items() if key in keys]
                raise SceneError(f"{s}.{key} = {getattr(self, key)!r}: not used by distribution "
                                 f"{d!r} (only by "
                                 f"{', '.join(map(repr, users))}); remove it")
        pos = " (radius in µm, > 0)"
        if d == "monodisperse":
            self._require("radii_um")
            set_("radii_um", number_list(f"{s}.radii_um", self.radii_um, length=1, lo=0, what=pos))
        elif d == "bidisperse":
            self._require("radii_um")
            self._require("fractions")
            set_("radii_um", number_list(f"{s}.radii_um", self.radii_um, length=2, lo=0, what=pos))
            fr = number_list(f"{s}.fractions", self.fractions, length=2, lo=0, lo_open=False, hi=1,
                              what=" (number fractions in [0, 1])")
            if abs(sum(fr) - 1.0) > 1e-9:
                raise SceneError(f"{s}.fractions = {list(fr)!r}: must sum to 1 (sum is {sum(fr):g})")
            set_("fractions", fr)
        elif d == "gaussian":
            self._require("mean_um")
            self._require("sd_um")
            mean = number(f"{s}.mean_um", self.mean_um, lo=0, what=pos)
            sd = number(f"{s}.sd_um", self.sd_um, lo=0, lo_open=False, what=" (µm, >= 0)")
            lo = self.min_um if self.min_um is not None else max(mean - 3 * sd, 0.1 * mean)
            hi = self.max_um if self.max_um is not None else mean + 3 * sd
            lo = number(f"{s}.min_um", lo, lo=0, what=pos)
            hi = number(f"{s}.max_um", hi, lo=0, what=pos)
            if not lo < mean < hi and not (sd == 0 and lo <= mean <= hi):
                raise SceneError(f"{s}.min_um/max_um = [{lo:g}, {hi:g}]: must bracket "
                                 f"mean_um = {mean:g} with min_um < mean_um < max_um")
            for k, v in (("mean_um", mean), ("sd_um", sd), ("min_um", lo), ("max_um", hi)):
                set_(k, v)
        else:  # file
            self._require("file")
            if not isinstance(self.file, str) or not self.file:
                raise SceneError(f"{s}.file = {self.file!r}: expected a path to a file of radii in µm")

    def _require(self, key: str) -> None:
        if getattr(self, key) is None:
            raise SceneError(f"particles.{key}: required for distribution {self.distribution!r}")

    @property
    def size_ratio(self) -> float:
        """Largest over smallest possible radius (1 for monodisperse; file: from the file)."""
        if self.distribution == "monodisperse":
            return 1.0
        if self.distribution == "bidisperse":
            active = [r for r, x in zip(self.radii_um, self.fractions) if x > 0]
            return max(active) / min(active)
        if self.distribution == "gaussian":
            return self.max_um / self.min_um if self.sd_um > 0 else 1.0
        return float("nan")


@dataclasses.dataclass(frozen=True)
class Material:
    """Interfacial tension σ (N/m) and force-law exponent α (f = σ R̃ (A/R̃²)^α; Princen α = 1).
    The continuous phase's viscosity η (Pa s) and the droplets' density ρ (kg/m³) enter only the
    ``damped_md`` protocol (Stokes drag 6πηR, mass ρ 4/3 π R³); the density difference Δρ
    between the two phases (kg/m³) only a column (``state.body_force_g``: buoyant weight
    Δρ V g). Its default, 160 kg/m³, is silicone oil (0.97 g/cm³) in a refractive-index-matched
    water–glycerol phase (~1.13 g/cm³), an assumption for the paper's emulsion.

    ``law = "soft_sphere"`` replaces Princen's law by U = (ε/a)(1 − r/σ_ij)^a for
    r < σ_ij = R_i + R_j (O'Hern et al. 2003): ``exponent`` is a (> 1; default 2, harmonic;
    2.5 Hertz) and ``energy_J`` is ε (default σ⟨R⟩², the Princen scene's energy unit). Its force
    exponent is α = a − 1 (``force_exponent``); ``alpha`` is Princen's and stays 1."""

    interfacial_tension_N_per_m: float = 9.8e-3
    alpha: float = 1.0
    viscosity_Pa_s: float = 1.0e-3
    density_kg_per_m3: float = 1.0e3
    density_difference_kg_per_m3: float = 160.0
    law: str = "princen"
    exponent: float | None = None
    energy_J: float | None = None

    def __post_init__(self):
        choice("material.law", self.law, LAWS)
        if self.law == "princen":
            for key in ("exponent", "energy_J"):
                if getattr(self, key) is not None:
                    raise SceneError(f"material.{key} = {getattr(self, key)!r}: only used by "
                                     "material.law = 'soft_sphere'; remove it or set the law")
        else:
            if is_number(self.alpha) and float(self.alpha) != 1.0:
                raise SceneError(f"material.alpha = {self.alpha!r}: Princen's exponent; the "
                                 "soft_sphere law's is material.exponent (a in (1 − r/σ)^a)")
            object.__setattr__(self, "exponent", number(
                "material.exponent", 2.0 if self.exponent is None else self.exponent, lo=1,
                hi=11, what=" (a in U = (ε/a)(1 − r/σ_ij)^a; 2 harmonic, 2.5 Hertz)"))
            if self.energy_J is not None:
                object.__setattr__(self, "energy_J", number(
                    "material.energy_J", self.energy_J, lo=0, what=" (ε of the soft-sphere law, J, > 0)"))
        object.__setattr__(self, "interfacial_tension_N_per_m", number(
            "material.interfacial_tension_N_per_m", self.interfacial_tension_N_per_m, lo=0,
            what=" (N/m, > 0)"))
        object.__setattr__(self, "alpha", number("material.alpha", self.alpha, lo=0, hi=10,
                                                  what=" (force-law exponent; Princen = 1)"))
        object.__setattr__(self, "viscosity_Pa_s", number(
            "material.viscosity_Pa_s", self.viscosity_Pa_s, lo=0, what=" (continuous phase, Pa s, > 0)"))
        object.__setattr__(self, "density_kg_per_m3", number(
            "material.density_kg_per_m3", self.density_kg_per_m3, lo=0, what=" (droplets, kg/m³, > 0)"))
        object.__setattr__(self, "density_difference_kg_per_m3", number(
            "material.density_difference_kg_per_m3", self.density_difference_kg_per_m3, lo=0,
            what=" (|ρ_continuous − ρ_droplet|, kg/m³, > 0)"))

    @property
    def force_exponent(self) -> float:
        """α of f ∝ δ^α: ``alpha`` (Princen) or ``exponent`` − 1 (soft sphere)."""
        return self.alpha if self.law == "princen" else self.exponent - 1.0

    def law_keywords(self) -> dict:
        """The law's keywords of ``jamjax.packing_from_positions``."""
        if self.law == "princen":
            return {"alpha": self.alpha}
        return {"law": self.law, "exponent": self.exponent}

    def units(self, mean_um: float) -> Units:
        """The reduced units of a packing of number-mean radius ``mean_um``: force σ⟨R⟩ (Princen),
        or energy ε for the soft sphere (``Units.from_energy``)."""
        if self.law == "soft_sphere" and self.energy_J is not None:
            return Units.from_energy(mean_um, self.energy_J)
        return Units(mean_um, self.interfacial_tension_N_per_m)


@dataclasses.dataclass(frozen=True)
class State:
    """The state: fixed osmotic pressure ``pressure_Pa`` (Pa), fixed ``volume_fraction``, or a
    column under a body force ``body_force_g`` (in g = 9.80665 m/s²: 1 for creaming, 6000 for a
    centrifuge) — exactly one of the three. ``box`` (fixed pressure only) = ``isotropic`` (the
    volume relaxes), ``orthorhombic`` (the three side lengths) or ``triclinic`` (the whole box
    matrix, its shape too: the stress converges to isotropic, deviatoric stress below
    run.tolerance × Π; the packing's box is then an upper-triangular matrix).

    A column is periodic in x (and y) with side ``column_width_um`` (default: a cube's side at
    φ = 0.64 for the droplets' volume) and has flat walls at the bottom and top of z; the body
    force pushes the droplets onto the bottom wall, so the osmotic pressure grows with depth
    below the free surface (``jamjax.column``)."""

    pressure_Pa: float | None = None
    volume_fraction: float | None = None
    box: str = "isotropic"
    body_force_g: float | None = None
    column_width_um: float | None = None

    def __post_init__(self):
        given = [k for k in ("pressure_Pa", "volume_fraction", "body_force_g")
                 if getattr(self, k) is not None]
        if len(given) != 1:
            values = " and ".join(f"{k} = {getattr(self, k)!r}" for k in given)
            both = ("none is set" if not given else
                    f"both are set ({values})" if len(given) == 2 else f"all three are set ({values})")
            raise SceneError(f"state: set exactly one of pressure_Pa (fixed pressure), "
                             f"volume_fraction (fixed volume) or body_force_g (a column); {both}")
        key = given[0]
        if key == "pressure_Pa":
            hi, what, box_text = None, " (osmotic pressure in Pa, > 0)", None
        elif key == "volume_fraction":
            hi, what = 2.0, " (sum of droplet volumes over box volume)"
            box_text = "a fixed-volume box is cubic; 'orthorhombic' needs pressure_Pa"
        else:
            hi, what = 1e7, " (acceleration in units of g = 9.80665 m/s², > 0)"
            box_text = ("a column has a fixed box (square cross-section, walls along z); "
                        "remove state.box")
        object.__setattr__(self, key, number(f"state.{key}", getattr(self, key), lo=0, hi=hi,
                                              what=what))
        if box_text is not None and self.box != "isotropic":
            raise SceneError(f"state.box = {self.box!r}: {box_text}")
        if self.column_width_um is not None:
            if self.body_force_g is None:
                raise SceneError(f"state.column_width_um = {self.column_width_um!r}: only used by a "
                                 "column (state.body_force_g); remove it")
            object.__setattr__(self, "column_width_um", number(
                "state.column_width_um", self.column_width_um, lo=0,
                what=" (periodic side of the column's cross-section, µm, > 0)"))
        choice("state.box", self.box, BOXES)

    @property
    def fixed_pressure(self) -> bool:
        return self.pressure_Pa is not None

    @property
    def column(self) -> bool:
        return self.body_force_g is not None


@dataclasses.dataclass(frozen=True)
class Run:
    """How to run: dimension, precision, convergence tolerance, seed, step cap, protocol, pair
    search, the random start's volume fraction, the engine (``backend``: ``jax``, the
    reference, any device; ``numba``, the fast CPU engine, float64, FIRE; ``auto``, numba on
    CPU where the scene allows it, else jax) and FIRE's mixing after a restart
    (``fire_alpha_start``: HOOMD's and jax-md's ``alpha_start``, LAMMPS' ``alpha0``; the
    default 0.25 is FIRE 2.0's; Bitzek's 0.1 takes 0.74-0.91x the steps at N = 8 000-16 000
    and p̂ = 1e-3, 0.88-1.24x at p̂ = 1e-5: docs/performance.md §7). ``threads``: the numba
    engine's threads stepping one packing (at most numba's pool, NUMBA_NUM_THREADS; serial
    below ``jamjax.backends.numba.THREADS_MIN_N`` droplets); a seed gives the same packing, to
    the bit, on any number. Sweeps and ensembles spread over cores by processes instead."""

    dimension: int = 3
    precision: str = "float64"
    tolerance: float = 1e-8
    seed: int = 0
    max_steps: int = 2_000_000
    protocol: str = "fire"
    pairs: str = "auto"
    initial_volume_fraction: float = 0.45
    backend: str = "auto"
    fire_alpha_start: float = 0.25
    threads: int = 1

    def __post_init__(self):
        r = "run"
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("dimension", integer(f"{r}.dimension", self.dimension, lo=2, hi=3, what=" (2 or 3)"))
        choice(f"{r}.precision", self.precision, PRECISIONS)
        tol = number(f"{r}.tolerance", self.tolerance, lo=0, hi=1,
                      what=" (relative force and pressure residual)")
        floor = PRECISION_FLOOR[self.precision]
        if tol < floor:
            raise SceneError(f"{r}.tolerance = {tol:g}: below what {self.precision} can reach "
                             f"(about {floor:g}); use a tolerance >= {floor:g}"
                             + (" or precision = 'float64'" if self.precision == "float32" else ""))
        set_("tolerance", tol)
        set_("seed", integer(f"{r}.seed", self.seed, lo=0, hi=2**63 - 1))
        set_("max_steps", integer(f"{r}.max_steps", self.max_steps, lo=1, hi=10**9))
        choice(f"{r}.protocol", self.protocol, PROTOCOLS)
        choice(f"{r}.pairs", self.pairs, PAIR_METHODS)
        set_("initial_volume_fraction", number(
            f"{r}.initial_volume_fraction", self.initial_volume_fraction, lo=0, hi=2.0,
            what=" (volume fraction of the random start)"))
        choice(f"{r}.backend", self.backend, BACKENDS)
        a0 = number(f"{r}.fire_alpha_start", self.fire_alpha_start, lo=0, hi=1,
                    what=" (FIRE's mixing v <- (1 - a) v + a |v| F/|F| after a restart)")
        set_("fire_alpha_start", a0)
        set_("threads", integer(f"{r}.threads", self.threads, lo=1, hi=4096,
                                what=" (the numba engine's threads on one packing)"))


@dataclasses.dataclass(frozen=True)
class Output:
    """Which outputs ``jamjax jam`` writes besides summary.json and contacts.npz."""

    plots: bool = True
    gsd: str = "final"
    slab_pressure_Pa: float | None = None   # a column: P(f) of the slab at this Π (default 125)
    mechanics: bool = False                 # moduli and modes (jamjax.mechanics), modes.png

    def __post_init__(self):
        boolean("output.plots", self.plots)
        boolean("output.mechanics", self.mechanics)
        choice("output.gsd", self.gsd, GSD_MODES)
        if self.slab_pressure_Pa is not None:
            object.__setattr__(self, "slab_pressure_Pa", number(
                "output.slab_pressure_Pa", self.slab_pressure_Pa, lo=0,
                what=" (osmotic pressure of the column slab whose P(f) is reported, Pa)"))


_SECTIONS: dict[str, type] = {
    "particles": Particles, "material": Material, "state": State, "run": Run, "output": Output,
}


@dataclasses.dataclass(frozen=True)
class Scene:
    """A validated scene. Build it from sections, :meth:`from_dict`, :meth:`from_toml` or
    :meth:`preset`; derive variants with :meth:`updated`."""

    particles: Particles = dataclasses.field(default_factory=Particles)
    material: Material = dataclasses.field(default_factory=Material)
    state: State = dataclasses.field(default_factory=lambda: State(pressure_Pa=10.0))
    run: Run = dataclasses.field(default_factory=Run)
    output: Output = dataclasses.field(default_factory=Output)
    name: str = "scene"

    def __post_init__(self):
        for key, cls in _SECTIONS.items():
            if not isinstance(getattr(self, key), cls):
                raise SceneError(f"{key}: expected a jamjax.{cls.__name__}, "
                                 f"got {type(getattr(self, key)).__name__}")
        if self.state.column and self.run.protocol != "fire":
            raise SceneError(f"run.protocol = {self.run.protocol!r}: a column "
                             "(state.body_force_g) is settled with 'fire' only")
        if self.state.column and self.material.law != "princen":
            raise SceneError(f"material.law = {self.material.law!r}: a column's walls follow "
                             "Princen's law; the soft_sphere law is for periodic boxes")
        if self.state.column and self.output.mechanics:
            raise SceneError("output.mechanics = true: a column's walls are not in the Hessian; "
                             "the mechanics are for periodic boxes")
        if self.output.slab_pressure_Pa is not None and not self.state.column:
            raise SceneError(f"output.slab_pressure_Pa = {self.output.slab_pressure_Pa!r}: only used "
                             "by a column (state.body_force_g); remove it")

    # ---- construction
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, name: str = "scene") -> Scene:
        """Build from a nested mapping ``{section: {key: value}}``, refusing unknown keys."""
        if not isinstance(data, Mapping):
            raise SceneError(f"scene: expected a table of sections, got {type(data).__name__}")
        kwargs = {}
        for section, values in data.items():
            if section not in _SECTIONS:
                raise SceneError(f"{display_name(section)}: unknown section; allowed: "
                                 f"{', '.join(_SECTIONS)}")
            if not isinstance(values, Mapping):
                raise SceneError(f"{section} = {values!r}: expected a table [{section}]")
            fields = {f.name for f in dataclasses.fields(_SECTIONS[section])}
            for key in values:
                if key not in fields:
                    raise SceneError(f"{section}.{display_name(key)}: unknown key; allowed: "
                                     f"{', '.join(sorted(fields))}")
            kwargs[section] = _SECTIONS[section](**values)
        if "state" not in kwargs:
            raise SceneError("state: missing; set [state] pressure_Pa or volume_fraction")
        return cls(**kwargs, name=name)

    @classmethod
    def from_toml(cls, path: str | Path) -> Scene:
        """Read a scene file. Errors name the file and the field."""
        path = Path(path)
        try:
            text = path.read_bytes().decode("utf-8")
        except FileNotFoundError:
            raise SceneError(f"{path}: no such scene file (presets: {', '.join(PRESETS)})") from None
        except IsADirectoryError:
            raise SceneError(f"{path}: is a directory, not a scene file") from None
        except UnicodeDecodeError:
            raise SceneError(f"{path}: not a scene file (not UTF-8 text)") from None
        except OSError as err:
            raise SceneError(f"{path}: cannot read ({err.strerror})") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise SceneError(f"{path}: not a TOML scene file ({err})") from None
        except (ValueError, RecursionError) as err:  # int beyond 4300 digits, nesting too deep
            raise SceneError(f"{path}: not a usable TOML scene file "
                             f"({type(err).__name__})") from None
        return cls.from_dict(data, name=path.stem)

    @classmethod
    def preset(cls, name: str) -> Scene:
        """One of the shipped scenes: ``bidisperse``, ``polydisperse``, ``experiment``,
        ``monodisperse``, ``centrifuge`` (the experiment's droplets in a column at 6000 g)."""
        if name not in PRESETS:
            raise SceneError(f"{name!r}: unknown preset; presets: {', '.join(PRESETS)}")
        text = resources.files("jamjax").joinpath("presets", f"{name}.toml").read_text()
        return cls.from_dict(tomllib.loads(text), name=name)

    def updated(self, overrides: Mapping[str, Any]) -> Scene:
        """A copy with ``{"section.key": value}`` overrides applied (as ``--set`` does).

        Setting one of ``state.pressure_Pa``/``state.volume_fraction``/``state.body_force_g``
        drops the others, and
        changing ``particles.distribution`` drops the keys only the old distribution used.
        """
        return Scene.from_dict(apply_overrides(self.to_dict(), overrides), name=self.name)

    # ---- export
    def to_dict(self) -> dict[str, dict[str, Any]]:
        out = {}
        for key in _SECTIONS:
            sec = dataclasses.asdict(getattr(self, key))
            out[key] = {k: list(v) if isinstance(v, tuple) else v
                        for k, v in sec.items() if v is not None}
        return out

    def to_toml(self) -> str:
        lines = [f"# jamjax scene {self.name!r}"]
        for section, values in self.to_dict().items():
            lines.append(f"\n[{section}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in values.items()]
        return "\n".join(lines) + "\n"

    # ---- derived
    @property
    def fixed_pressure(self) -> bool:
        return self.state.fixed_pressure

    @property
    def column(self) -> bool:
        """A column under a body force (state.body_force_g), with walls along z."""
        return self.state.column


# --------------------------------------------------------------------------- overrides

_STATE_KINDS = (("state", "pressure_Pa"), ("state", "volume_fraction"), ("state", "body_force_g"))
_COLUMN_ONLY = (("state", "column_width_um"), ("output", "slab_pressure_Pa"))


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """Parse ``["section.key=value", ...]``; values are TOML literals, bare words are strings."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or key.count(".") != 1 or not all(key.split(".")):
            raise SceneError(f"--set {item!r}: expected section.key=value, e.g. particles.n=500")
        raw = raw.strip()
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except (ValueError, RecursionError):  # TOMLDecodeError is a ValueError
            value = raw  # a bare word such as gaussian
        out[key] = value
    return out


def apply_overrides(data: Mapping[str, Mapping[str, Any]], overrides: Mapping[str, Any]) -> dict:
    """Return ``data`` with dotted-key overrides applied (see :meth:`Scene.updated`)."""
    out = {sec: dict(vals) for sec, vals in data.items()}
    pairs = []
    for dotted, value in overrides.items():
        if not isinstance(dotted, str):
            raise SceneError(f"{dotted!r}: expected a 'section.key' string")
        section, _, key = dotted.partition(".")
        if not key or "." in key:
            raise SceneError(f"{display_name(dotted)}: expected section.key")
        if section not in _SECTIONS:
            raise SceneError(f"{display_name(section)}: unknown section; allowed: {', '.join(_SECTIONS)}")
        pairs.append((section, key))
    for (section, key), value in zip(pairs, overrides.values()):
        if (section, key) in _STATE_KINDS:
            # one kind of state replaces another (and a column's own keys go with it)
            drop = [o for o in _STATE_KINDS if o != (section, key)]
            if (section, key) != ("state", "body_force_g"):
                drop += list(_COLUMN_ONLY)
            for other in drop:
                if other not in pairs:
                    out.get(other[0], {}).pop(other[1], None)
        if (section, key) == ("material", "law") and value == "princen":
            for k in ("exponent", "energy_J"):      # the soft sphere's own keys go with it
                if ("material", k) not in pairs:
                    out.get("material", {}).pop(k, None)
        if (section, key) == ("particles", "distribution") and isinstance(value, str) \
                and value in _DISTRIBUTION_KEYS:
            for k in _ALL_DISTRIBUTION_KEYS:
                if k not in _DISTRIBUTION_KEYS[value] and ("particles", k) not in pairs:
                    out.get("particles", {}).pop(k, None)
        out.setdefault(section, {})[key] = value
    return out


def load_scene(spec: str | Path | Mapping | Scene, overrides: Mapping[str, Any] | None = None) -> Scene:
    """A scene from a preset name, a TOML path, a mapping or a Scene, with overrides applied."""
    if isinstance(spec, Scene):
        scene = spec
    elif isinstance(spec, Mapping):
        scene = Scene.from_dict(spec)
    elif isinstance(spec, str) and spec in PRESETS:
        scene = Scene.preset(spec)
    elif isinstance(spec, (str, Path)):
        scene = Scene.from_toml(spec)
    else:
        raise SceneError(f"scene: expected a preset name, a path or a mapping, got {type(spec).__name__}")
    return scene.updated(overrides) if overrides else scene
