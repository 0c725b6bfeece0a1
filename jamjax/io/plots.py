"""Plots of a packing: P(f) with the paper's fit, and the force network (the paper's Fig. 3).

Figures are sized for slides (readable at half a page width) and written atomically; with no
path they are returned (and show in a notebook).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import observables as obs
from ..results import Packing
from .files import atomic_write

__all__ = ["plot_force_distribution", "plot_pooled_force_distribution", "plot_forces",
           "plot_force_network", "plot_observed", "plot_slice"]

PAPER_N = 0.9  # the experiment's fit P(f) ∝ f^0.9 e^{−1.9 f/f̄} (Brujić et al. 2003)


def _pyplot():
    # The backend is left to the user (inline in notebooks); matplotlib falls back to Agg
    # without a display, and the CLI chooses Agg itself.
    import matplotlib.pyplot as plt

    return plt


def _gamma_pdf(x, n):
    k = n + 1.0   # a scalar: math.lgamma, not scipy.special (~0.15 s to import)
    return np.exp(k * np.log(k) + (k - 1) * np.log(np.maximum(x, 1e-300)) - k * x - math.lgamma(k))


def _title(p: Packing) -> str:
    u = p.units
    name = p.scene.name if p.scene is not None else "packing"
    if p.column is not None:
        from ..column import weight_above

        P = float(weight_above(p, np.array([-1.0]))[0]) * u.pressure_Pa
        g = f"{p.scene.state.body_force_g:g} g, " if p.scene is not None else ""
        return (f"{name}: column of N = {p.n}, {g}Π = 0–{P:.3g} Pa, φ = "
                f"{obs.volume_fraction(p):.3f}, Z = {obs.coordination(p):.2f}")
    P = obs.pressure(p) * u.pressure_Pa
    return (f"{name}: N = {p.n}, Π = {P:.3g} Pa, φ = {obs.volume_fraction(p):.3f}, "
            f"Z = {obs.coordination(p):.2f}")


def plot_force_distribution(p: Packing, path: str | Path | None = None, bins: int = 30):
    """P(f/⟨f⟩) on linear and log-linear axes, with the Gamma fit and the experiment's law."""
    return plot_forces(obs.normalized_forces(p), path, title=_title(p), bins=bins)


def plot_pooled_force_distribution(ensemble, path: str | Path | None = None, *, title: str = "",
                                   bins: int = 30):
    """P(f/⟨f⟩) pooled over the replicas of an ensemble (each normalised by its own mean)."""
    p = ensemble[0]
    head = f"{len(ensemble)} packings pooled; " + _title(p).split(": ", 1)[-1].split(", φ")[0]
    return plot_forces(ensemble.pooled_forces(), path, title=f"{title}\n{head}" if title else head,
                       bins=bins)


def _paper_law_and_labels(ax, x):
    """The experiment's f^0.9 e^{−1.9 f} on a P(f/⟨f⟩) axis, and the axis labels."""
    ax.plot(x, _gamma_pdf(x, PAPER_N), color="k", lw=1.5, ls="--",
            label="experiment: f$^{0.9}$e$^{-1.9f}$")
    ax.set_xlabel(r"$f/\langle f\rangle$")
    ax.set_ylabel(r"$P(f)$")


def plot_forces(f, path: str | Path | None = None, *, title: str = "", bins: int = 30):
    """P(f/⟨f⟩) of normalised forces ``f``: histogram, maximum-likelihood Gamma fit, and the
    experiment's f^0.9 e^{−1.9 f} (Brujić et al. 2003), on linear and log-linear axes."""
    plt = _pyplot()
    f = np.asarray(f)
    fit = obs.fit_gamma(f)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    x = np.linspace(1e-3, max(4.0, float(f.max()) if f.size else 4.0), 400)
    for ax, log in zip(axes, (False, True)):
        centres, density, edges = obs.force_histogram(f, bins=bins)
        ax.bar(centres, density, width=np.diff(edges), color="#9ecae1", edgecolor="#3182bd",
               label=f"jamjax ({f.size} forces)")
        ax.plot(x, _gamma_pdf(x, fit.n), color="#d62728", lw=2,
                label=f"fit n = {fit.n:.2f} ± {fit.n_err:.2f}")
        _paper_law_and_labels(ax, x)
        if log:
            ax.set_yscale("log")
            positive = density[density > 0]
            ax.set_ylim(max(positive.min() / 3, 1e-4) if positive.size else 1e-4, 2)
        ax.legend(frameon=False, fontsize=9)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, plt)


def plot_force_network(p: Packing, path: str | Path | None = None, threshold: float = 1.0):
    """Rods between the centres of droplets in contact with f > threshold·⟨f⟩, width and colour
    ∝ f (Brujić et al. 2003, Fig. 3). 3D packings are drawn in perspective, 2D ones flat."""
    plt = _pyplot()
    from matplotlib import cm, colors

    c = p.contacts
    f = c.force / np.mean(c.force) if c.n else c.force
    if p.column is not None and c.n:
        # relative to the mean force expected at each contact's depth (⟨f⟩ ∝ Π(z))
        from ..column import hydrostatic_pressure

        local = hydrostatic_pressure(p, p.positions[c.i, -1] + 0.5 * c.branch[:, -1])
        f = c.force * np.sum(local) / (np.sum(c.force) * np.maximum(local, 1e-300))
    keep = f > threshold
    ell = p.units.length_um
    start = p.positions[c.i[keep]] * ell
    end = start + c.branch[keep] * ell
    fk = f[keep]
    norm = colors.Normalize(vmin=threshold, vmax=max(float(fk.max()) if fk.size else 2.0, threshold + 1))
    cmap = plt.get_cmap("inferno_r")
    widths = 0.4 + 1.6 * (fk - threshold)
    segments = np.stack([start, end], axis=1)
    if p.dim == 3:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        fig = plt.figure(figsize=(7, 6.2), constrained_layout=True)
        ax = fig.add_subplot(projection="3d")
        if len(segments):    # an unjammed packing has none (mplot3d cannot add an empty one)
            ax.add_collection3d(Line3DCollection(segments, colors=cmap(norm(fk)),
                                                 linewidths=widths))
        lo, L = _box_extent(p, ell)
        if p.column is not None:   # up to the top wall, not the gap above it
            L = L.copy()
            L[-1] = p.column.height * ell
        ax.set_xlim(lo[0], L[0]), ax.set_ylim(lo[1], L[1]), ax.set_zlim(lo[2], L[2])
        ax.set_box_aspect(L - lo)
        ax.set_zlabel("z (µm)")
    else:
        from matplotlib.collections import LineCollection

        fig, ax = plt.subplots(figsize=(7, 6.2), constrained_layout=True)
        ax.add_collection(LineCollection(segments, colors=cmap(norm(fk)), linewidths=widths))
        lo, L = _box_extent(p, ell)
        ax.set_xlim(lo[0], L[0]), ax.set_ylim(lo[1], L[1])
        ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.7,
                 label=r"$f/\langle f\rangle$")
    ax.set_title(f"force network, f > {threshold:g}⟨f⟩ ({int(keep.sum())} of {c.n} contacts)\n"
                 + _title(p), fontsize=10)
    return _save(fig, path, plt)


def _box_extent(p: Packing, ell: float):
    """(lower, upper) corners of the box's bounding box in µm: (0, L), or a triclinic box's
    parallelepiped's."""
    if not p.triclinic:
        return np.zeros(p.dim), p.box * ell
    corners = np.array(np.meshgrid(*[[0.0, 1.0]] * p.dim)).reshape(p.dim, -1).T @ p.box.T * ell
    return corners.min(axis=0), corners.max(axis=0)


def _save(fig, path, plt):
    if path is None:
        return fig
    path = Path(path)
    with atomic_write(path) as fh:
        fig.savefig(fh, format=path.suffix.lstrip(".") or "png", dpi=150)
    plt.close(fig)
    return path


def plot_fit(fit, observed_values, simulated_values, scan=None, path_prefix=None):
    """Figures of an α fit: the loss and α per iteration, the loss against α for each
    observation model (identifiability), and the observed against the fitted distribution.
    Returns the three figures (or writes ``<prefix>loss_history.png``, ``loss_vs_alpha.png``,
    ``pf_fit.png``)."""
    plt = _pyplot()
    hist = fit.history
    fig1, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    it = [h["iteration"] for h in hist]
    ax.semilogy(it, [h["loss"] for h in hist], "o-", color="#d62728", label="loss")
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"loss (W$_2^2$, {fit.observation})")
    ax2 = ax.twinx()
    ax2.plot(it, [h["alpha"] for h in hist], "s--", color="#1f77b4", label="α")
    ax2.set_ylabel("α", color="#1f77b4")
    ax.set_title(f"fit: α = {fit.alpha:.3f} ± {fit.alpha_err:.3f}")
    if fit.pressure_Pa is not None:
        ax.set_title(f"fit: α = {fit.alpha:.3f} ± {fit.alpha_err:.3f}, Π = {fit.pressure_Pa:.3g} ± "
                     f"{fit.pressure_err_Pa:.2g} Pa ({fit.status})")
    fig2 = None
    if scan and fit.pressure_Pa is not None:
        # the joint objective's terms along α (at the fitted Π) and along Π (at the fitted α)
        fig2, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for ax, axis, suffix, at in ((axes[0], "alpha", "", fit.alpha),
                                     (axes[1], "pressure_Pa", " (pressure)", fit.pressure_Pa)):
            x = scan[axis]
            if not len(x):
                continue
            for key, label in (("total", "total"), ("distance", "distribution W/τ"),
                               ("force_balance", "force balance")):
                ax.plot(x, scan["loss"][key + suffix], "o-", label=label)
            ax.axvline(at, color="k", ls=":", label="fit")
            ax.set_yscale("log")
            ax.set_xlabel("α" if axis == "alpha" else "Π (Pa)")
            ax.set_ylabel("loss (each term in units of its noise)")
            ax.legend(frameon=False)
        axes[0].set_title(f"along α at Π = {fit.pressure_Pa:.3g} Pa")
        axes[1].set_title(f"along Π at α = {fit.alpha:.3f}")
    elif scan:
        fig2, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
        for model, losses in scan["loss"].items():
            ls = np.asarray(losses)
            ax.plot(scan["alpha"], ls / ls.max(), "o-", label=f"{model} (max {ls.max():.2g})")
        ax.axvline(fit.alpha, color="k", ls=":", label=f"fit ({fit.observation})")
        ax.set_xlabel("α")
        ax.set_ylabel("loss / its maximum over the scan")
        ax.legend(frameon=False)
        ax.set_title("identifiability: loss against α")
    fig3, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    scale = float(np.mean(observed_values))
    hi = float(np.quantile(np.concatenate([observed_values, simulated_values]) / scale, 0.995))
    bins = np.linspace(0, hi, 31)
    ax.hist(observed_values / scale, bins=bins, density=True, alpha=0.5, label="observed")
    ax.hist(simulated_values / scale, bins=bins, density=True, histtype="step", lw=2,
            label=f"simulated at α = {fit.alpha:.3f}")
    what = "σA/R̃" if fit.observation == "areas" else "f"
    ax.set_xlabel(f"{what} / ⟨{what}⟩$_{{obs}}$")
    ax.set_ylabel("P")
    ax.legend(frameon=False)
    figs = (fig1, fig2, fig3)
    if path_prefix is None:
        return figs
    names = ("loss_history.png", "loss_vs_alpha.png", "pf_fit.png")
    return [_save(f, f"{path_prefix}{n}", plt) for f, n in zip(figs, names) if f is not None]


def plot_column_profile(p: Packing, path: str | Path | None = None, slab_pressure_Pa: float = 125.0):
    """A column's depth profiles: φ, Z, and the normal stress σ_zz (method of planes) with the
    hydrostatic Δρ g ∫ φ dz and the local isotropic pressure, against depth below the free
    surface; the slab whose P(f) is reported is shaded."""
    from .. import column

    plt = _pyplot()
    u = p.units
    prof = column.profile(p)
    d = prof.depth * u.length_um
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.4), sharey=True, constrained_layout=True)
    axes[0].plot(prof.phi, d, "o-", color="#3182bd")
    axes[0].set_xlabel("volume fraction φ")
    axes[1].plot(prof.Z, d, "o-", color="#31a354")
    axes[1].set_xlabel("Z (non-rattlers, walls included)")
    ax = axes[2]
    z = np.linspace(0.0, prof.surface, 400)
    ax.plot(column.hydrostatic_pressure(p, z) * u.pressure_Pa, (prof.surface - z) * u.length_um,
            color="k", lw=1.5, label=r"$\Delta\rho\, g \int \varphi\, dz$")
    ax.plot(prof.sigma_zz * u.pressure_Pa, d, "o", color="#d62728", label=r"$\sigma_{zz}$ (planes)")
    ax.plot(prof.pressure * u.pressure_Pa, d, "s", mfc="none", color="#756bb1",
            label=r"local $\mathrm{tr}\,\sigma/3$")
    ax.set_xlabel("osmotic pressure (Pa)")
    ax.legend(frameon=False, fontsize=9)
    try:
        s = column.slab_forces(p, u.reduced_pressure(slab_pressure_Pa))
        for a in axes:
            a.axhspan((prof.surface - s.z_high) * u.length_um, (prof.surface - s.z_low) * u.length_um,
                      color="0.9", zorder=0)
    except ValueError:
        pass
    axes[0].set_ylabel("depth below the free surface (µm)")
    axes[0].invert_yaxis()
    fig.suptitle(_title(p), fontsize=11)
    return _save(fig, path, plt)


def plot_slab_force_distribution(p: Packing, path: str | Path | None = None,
                                 slab_pressure_Pa: float = 125.0, bins: int = 30):
    """P(f/⟨f⟩) in the column slab where Π = ``slab_pressure_Pa`` (forces relative to the mean
    expected at their depth)."""
    from .. import column

    u = p.units
    s = column.slab_forces(p, u.reduced_pressure(slab_pressure_Pa))
    title = (f"{_title(p)}\nslab at {s.depth * u.length_um:.0f} µm depth (Π = {slab_pressure_Pa:g} Pa): "
             f"φ = {s.phi:.3f}, Z = {s.Z:.2f}")
    return plot_forces(s.corrected, path, title=title, bins=bins)


def plot_observed(o, path: str | Path | None = None, *, title: str = ""):
    """P(f/⟨f⟩) as the microscope saw it (``jamjax.microscope.Observation``) against every
    force-bearing contact of the packing and the experiment's f^0.9 e^{−1.9 f}: both fits of the
    seen forces (maximum likelihood, least squares on the histogram), linear and log axes."""
    plt = _pyplot()
    seen, every = o.normalized_forces(), np.asarray(o.all_forces)
    all_fit = obs.fit_gamma(every)
    m = o.microscope
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    x = np.linspace(1e-3, 4.5, 400)
    edges = np.linspace(0.0, m.lsq_range_fbar, m.lsq_bins + 1)
    for ax, log in zip(axes, (False, True)):
        for f, style, label in ((every, dict(color="#bdbdbd", edgecolor="#636363"),
                                 f"all contacts ({every.size}), n = {all_fit.n:.2f}"),
                                (seen, dict(color="#9ecae1", edgecolor="#3182bd", alpha=0.75),
                                 f"seen ({seen.size} facets)")):
            counts, _ = np.histogram(f, edges)
            ax.bar(0.5 * (edges[1:] + edges[:-1]), counts / (max(f.size, 1) * np.diff(edges)),
                   width=np.diff(edges), label=label, **style)
        ax.plot(x, _gamma_pdf(x, o.fit.n), color="#d62728", lw=2,
                label=f"seen, max. likelihood n = {o.fit.n:.2f} ± {o.fit.n_err:.2f}")
        if np.isfinite(o.fit_lsq[0]):
            ax.plot(x, _gamma_pdf(x, o.fit_lsq[0]), color="#ff7f0e", lw=1.5, ls="-.",
                    label=f"seen, least squares n = {o.fit_lsq[0]:.2f} ± {o.fit_lsq[1]:.2f}")
        _paper_law_and_labels(ax, x)
        if log:
            ax.set_yscale("log")
            ax.set_ylim(1e-3, 3)
        ax.legend(frameon=False, fontsize=8)
    w = o.window.width
    head = (f"microscope '{m.name}': {o.n_droplets_seen} droplets, {o.n_forces_seen} forces "
            f"({o.forces_per_droplet:.2f} per droplet), φ seen {o.phi_seen:.3f}; volume "
            + " × ".join(f"{v:.1f}" for v in w) + " µm, detection limit "
            f"{m.detection_limit_voxels:g} voxels")
    fig.suptitle(f"{title}\n{head}" if title else head, fontsize=10)
    return _save(fig, path, plt)


def plot_slice(o, p: Packing, path: str | Path | None = None, *, height_um: float | None = None):
    """A slice of the imaged volume at ``height_um`` (window coordinates along the optical axis;
    default its middle), as in the paper's Fig. 2: droplet outlines where the plane cuts them,
    and the facets it cuts, coloured by the measured force (f/⟨f⟩ of the facets seen); facets
    below the detection limit dashed grey. A 2D packing is drawn whole."""
    plt = _pyplot()
    from matplotlib import cm, colors
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    from .. import microscope as mic

    win = o.window
    ell = p.units.length_um
    d = p.dim
    u = win.coordinates(p.positions * ell, p.box * ell)
    radii = p.radii * ell
    z0 = 0.5 * win.width[-1] if height_um is None else float(height_um)
    fig, ax = plt.subplots(figsize=(7.2, 6.4), constrained_layout=True)
    lo, hi = np.zeros(2), win.width[:2]
    # droplet outlines (and their periodic images that reach into the picture)
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            shift = p.box_matrix[:2, :2] @ np.array([sx, sy]) * ell
            if (sx or sy) and not all(win.periodic[:2]):
                continue
            centre = u[:, :2] + shift
            dz = u[:, -1] - z0 if d == 3 else np.zeros(p.n)
            r2 = radii**2 - dz**2
            near = (r2 > 0) & np.all((centre + radii[:, None] > lo) & (centre - radii[:, None] < hi), 1)
            for n in np.flatnonzero(near):
                ax.add_patch(Circle(centre[n], math.sqrt(r2[n]), fill=False, lw=0.6,
                                    color="#3182bd" if o.droplets[n] else "#bdbdbd"))
    c = p.contacts
    normal, centre = mic.facets(p, win)
    a = np.sqrt(c.area * ell**2 / math.pi)
    if d == 3:
        s = z0 - centre[:, -1]
        nz = normal[:, -1]
        horiz = np.sqrt(np.maximum(1.0 - nz**2, 1e-12))
        along = s / horiz                 # in-plane distance to the chord, along the steepest line
        half = np.sqrt(np.maximum(a**2 - along**2, 0.0))
        cut = (np.abs(along) < a)
        u1 = (np.eye(3)[2][None, :] - nz[:, None] * normal) / horiz[:, None]
        u2 = np.cross(normal, u1)
        mid = centre + along[:, None] * u1
        ends = np.stack([mid - half[:, None] * u2, mid + half[:, None] * u2], axis=1)[:, :, :2]
    else:
        cut = np.ones(c.n, bool)
        t = np.stack([-normal[:, 1], normal[:, 0]], axis=1)
        ends = np.stack([centre - a[:, None] * t, centre + a[:, None] * t], axis=1)
    seen = np.zeros(c.n, bool)
    seen[o.contacts] = True
    f = np.zeros(c.n)
    f[o.contacts] = o.normalized_forces()
    inside = np.all((ends.mean(axis=1) >= lo) & (ends.mean(axis=1) < hi), axis=1)
    _, cand = mic.candidates(p, o.microscope, win)
    missed = np.zeros(c.n, bool)
    missed[cand] = True
    missed &= ~seen & cut & inside
    shown = seen & cut & inside
    norm = colors.Normalize(vmin=0.0, vmax=max(2.5, float(np.quantile(f[shown], 0.98)) if shown.any() else 2.5))
    cmap = plt.get_cmap("inferno_r")
    ax.add_collection(LineCollection(ends[missed], colors="#969696", linewidths=1.0, linestyles="--"))
    ax.add_collection(LineCollection(ends[shown], colors=cmap(norm(f[shown])), linewidths=2.6))
    ax.add_patch(Rectangle(lo, *(hi - lo), fill=False, lw=1.2, color="k"))
    ax.set_xlim(-3, hi[0] + 3)
    ax.set_ylim(-3, hi[1] + 3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.75,
                 label=r"measured force $f/\langle f\rangle$")
    where = f"slice z = {z0:.1f} µm of {win.width[-1]:.1f} µm; " if d == 3 else ""
    ax.set_title(f"{where}{int(shown.sum())} facets seen in the plane (solid), "
                 f"{int(missed.sum())} below the detection limit (dashed)\n"
                 f"droplets located (blue) and not (grey) — microscope '{o.microscope.name}'",
                 fontsize=9)
    return _save(fig, path, plt)


def plot_density_of_states(p: Packing, modes, entries: dict | None = None,
                           path: str | Path | None = None, bins: int = 50):
    """modes.png: the density of vibrational states D(ω) of the packing's network (unit masses,
    ω in reduced units √(stiffness)), linear and log-log, with ω* marked; for a spectrum that
    holds only the lowest modes (Krylov), their cumulative count instead of a normalised D."""
    from ..mechanics import density_of_states

    plt = _pyplot()
    w = modes.frequencies
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    if modes.complete and w.size:
        counts, edges = np.histogram(w, bins)
        axes[0].stairs(counts / (w.size * np.diff(edges)), edges, fill=True, color="#9ecae1",
                       edgecolor="#3182bd")
        axes[0].set_ylabel("D(ω)")
        centres, D = density_of_states(w, bins)
        axes[1].loglog(centres[D > 0], D[D > 0], "o-", ms=3, color="#3182bd")
        axes[1].set_ylabel("D(ω)")
        star = (entries or {}).get("omega_star_reduced")
        if star:
            for ax in axes:
                ax.axvline(star, color="k", ls=":", label=f"ω* = {star:.3g}")
            axes[0].legend(frameon=False)
    elif w.size:
        axes[0].step(w, np.arange(1, w.size + 1), where="post", color="#3182bd")
        axes[0].set_ylabel("modes below ω")
        axes[1].loglog(w, np.arange(1, w.size + 1), color="#3182bd")
        axes[1].set_ylabel("modes below ω")
    for ax in axes:
        ax.set_xlabel("ω (reduced)")
    what = (f"all {modes.eigenvalues.size} modes" if modes.complete
            else f"lowest {modes.eigenvalues.size} of {modes.n_dof} modes")
    moduli = ""
    if entries:
        moduli = (f", B = {entries['bulk_modulus_Pa']:.3g} Pa, G = {entries['shear_modulus_Pa']:.3g}"
                  f" Pa, {entries['n_zero_modes']} zero modes")
    fig.suptitle(f"vibrational modes ({what}, {modes.n_rattlers} rattlers removed{moduli})\n"
                 + _title(p), fontsize=10)
    fig.tight_layout()
    return _save(fig, path, plt)
