"""The files of a quasistatic shear run (``jamjax shear``): shear.json, shear.png, the whole
path as a GSD trajectory (shear.gsd: HOOMD tilt factors, OVITO and freud read it) and the
packings at the strains kept (``strain_<γ>/``, each a ``jamjax jam`` results directory)."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np

from ..physics import box as boxes
from .files import atomic_write, to_json

__all__ = ["write_shear", "write_shear_gsd", "plot_shear", "strain_directory"]


def strain_directory(strain: float) -> str:
    """The name of the directory holding the packing at ``strain``: strain_0.1000."""
    return f"strain_{strain:.4f}"


def write_shear(result, directory, *, flow_strain: float | None = None,
                extra: dict | None = None, plots: bool = True) -> dict:
    """Write ``result`` (``jamjax.aqs.ShearResult``) into ``directory``: shear.json (with
    ``extra``), shear.gsd, shear.png (unless ``plots`` is false) and a results directory per
    packing kept. Returns the JSON."""
    from . import write_results

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = result.to_json(flow_strain)
    kept = {}
    for strain, p in sorted(result.packings.items()):
        name = strain_directory(strain)
        write_results(p, directory / name, extra={"shear_strain": strain})
        kept[name] = strain
    data["packings"] = kept
    data.update(extra or {})
    write_shear_gsd(result, directory / "shear.gsd")
    if plots:
        plot_shear(result, directory / "shear.png", flow_strain=flow_strain)
    with atomic_write(directory / "shear.json", "w") as fh:
        json.dump(to_json(data), fh, indent=2)
        fh.write("\n")
    return data


def write_shear_gsd(result, path) -> None:
    """Every point of the path as a GSD frame, in µm: the box (HOOMD's [Lx, Ly, Lz, xy, xz, yz])
    and positions about its centre; per frame the strain and the shear stress (Pa) as log
    data."""
    import gsd.hoomd

    u = result.units
    ell = u.length_um
    dim = result.fractional.shape[2]
    n = result.fractional.shape[1]
    first = next(iter(result.packings.values()), None)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with gsd.hoomd.open(str(tmp), mode="w") as traj:
            for k in range(result.strain.size):
                H = result.boxes[k] * ell
                frame = gsd.hoomd.Frame()
                frame.configuration.step = k
                frame.configuration.box = boxes.hoomd_box(H)
                frame.configuration.dimensions = dim
                pos = np.zeros((n, 3), np.float32)
                pos[:, :dim] = boxes.cartesian(result.fractional[k] - 0.5, H)
                frame.particles.N = n
                frame.particles.position = pos
                if first is not None:
                    frame.particles.diameter = (2 * first.radii * ell).astype(np.float32)
                frame.particles.types = ["droplet"]
                frame.particles.typeid = np.zeros(n, np.uint32)
                frame.log["shear/strain"] = np.array([result.strain[k]])
                frame.log["shear/shear_stress_Pa"] = np.array([result.shear_stress[k]
                                                               * u.pressure_Pa])
                traj.append(frame)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def plot_shear(result, path=None, *, flow_strain: float | None = None):
    """shear.png: the stress–strain curve (τ = −σ_xy, Pa) with the plastic events, the first
    slope and the yield stress; the pressure (fixed volume) or φ (fixed pressure); the
    energy per droplet; Z."""
    from .plots import _pyplot, _save

    plt = _pyplot()
    u = result.units
    g = result.strain
    tau = result.shear_stress * u.pressure_Pa
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.2), constrained_layout=True, sharex=True)
    ax = axes[0, 0]
    ax.plot(g, tau, "-", color="#1f77b4", lw=1.2, label="τ = −σ$_{xy}$")
    if result.events:
        ev = np.array([e.step for e in result.events])
        ax.plot(g[ev], tau[ev], "v", color="#d62728", ms=4,
                label=f"{len(ev)} plastic events (drop > {result.event_threshold:g} P)")
    G = result.shear_modulus * u.pressure_Pa
    span = np.linspace(0.0, min(float(np.max(np.abs(g))), 3 * abs(tau).max() / max(abs(G), 1e-300)), 20)
    ax.plot(span, tau[0] + G * span, "--", color="0.4", lw=1,
            label=f"initial slope G = {G:.3g} Pa")
    tau_y, tau_err, n_flow = result.flow(flow_strain)
    if np.isfinite(tau_y):
        ax.axhline(tau_y * u.pressure_Pa, color="#2ca02c", lw=1, ls=":",
                   label=f"yield stress {tau_y * u.pressure_Pa:.3g} ± {tau_err * u.pressure_Pa:.2g} Pa")
    ax.set_ylabel("shear stress (Pa)")
    ax.legend(frameon=False, fontsize=8)
    ax = axes[0, 1]
    if result.fixed == "volume":
        ax.plot(g, result.pressure * u.pressure_Pa, color="#9467bd")
        ax.set_ylabel("pressure (Pa)")
    else:
        ax.plot(g, result.volume_fraction, color="#9467bd")
        ax.set_ylabel("φ")
    ax = axes[1, 0]
    n = result.fractional.shape[1]
    ax.plot(g, result.energy * u.energy_J / n, color="#ff7f0e")
    ax.set_ylabel("energy per droplet (J)")
    ax.set_xlabel("strain γ")
    ax = axes[1, 1]
    ax.plot(g, result.Z, color="#8c564b")
    ax.set_ylabel("Z (no rattlers)")
    ax.set_xlabel("strain γ")
    fig.suptitle(f"athermal quasistatic shear at fixed {result.fixed}, {n} droplets, "
                 f"P₀ = {result.pressure[0] * u.pressure_Pa:.3g} Pa", fontsize=11)
    return _save(fig, path, plt)
