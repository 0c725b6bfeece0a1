"""jamjax: differentiable simulator of jammed emulsions and soft-sphere packings in JAX.

Droplets with (generalised) Princen contact forces f = σ R̃ (A/R̃²)^α are compressed at a fixed
osmotic pressure (or volume fraction) in a periodic box until they jam; the packing, its
contact forces and their distribution P(f) are the result (Brujić, Edwards, Hopkinson & Makse,
Physica A 327, 201 (2003)).

Importing jamjax turns on JAX's 64-bit mode (``jax_enable_x64``): near jamming the pressure is
~1e-4 σ/⟨R⟩ and float32 cannot resolve it. A scene can still ask for ``precision = "float32"``;
its arrays are then float32.
"""

import os as _os

# XLA:CPU offloads some elementwise fusions to YNNPACK, which made a FIRE step with the JAX pair
# kernel ~1.5x slower, and its newer (MLIR) fusion emitters ~1.15-1.2x (benchmarks/step_profile.py
# in stop 12, variants 'HEAD, YNNPACK on' / 'HEAD, fusion emitters on', since dropped). The
# flags only take effect if jamjax is imported before JAX runs its first computation; set
# JAMJAX_KEEP_XLA_FLAGS=1 to leave XLA_FLAGS alone. A flag already in XLA_FLAGS is kept.
if not _os.environ.get("JAMJAX_KEEP_XLA_FLAGS"):
    for _name, _value in (("xla_cpu_experimental_ynn_fusion_type", ""),
                          ("xla_cpu_use_fusion_emitters", "false")):
        _flags = _os.environ.get("XLA_FLAGS", "")
        if _name not in _flags:
            _os.environ["XLA_FLAGS"] = (_flags + f" --{_name}={_value}").strip()

# JAMJAX_CPU_DEVICES=k exposes k XLA host devices (jamjax.ensemble(..., devices=k) shards the
# replica axis over them); it must be set before JAX initialises its backend.
_cpu_devices = _os.environ.get("JAMJAX_CPU_DEVICES")
if _cpu_devices and "xla_force_host_platform_device_count" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "")
                                + f" --xla_force_host_platform_device_count={int(_cpu_devices)}").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from . import column, observables  # noqa: E402
from ._ensemble import Ensemble, ensemble  # noqa: E402
from ._jam import JamWarning, jam, relax, sample_radii_um  # noqa: E402
from ._packing import Contacts, Packing, find_contacts, packing_from_positions  # noqa: E402
from ._scene import (  # noqa: E402
    PRESETS,
    Material,
    Output,
    Particles,
    Run,
    Scene,
    SceneError,
    State,
    load_scene,
    parse_overrides,
)
from ._units import Units  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "jam",
    "relax",
    "ensemble",
    "Ensemble",
    "Scene",
    "Particles",
    "Material",
    "State",
    "Run",
    "Output",
    "SceneError",
    "load_scene",
    "parse_overrides",
    "PRESETS",
    "Packing",
    "Contacts",
    "find_contacts",
    "packing_from_positions",
    "Units",
    "JamWarning",
    "sample_radii_um",
    "observables",
    "column",
]
