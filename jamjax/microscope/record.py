"""A packing recorded by a microscope: the imaging volume in the packing's frame, the facets
seen and measured, the fits of P(f), and φ on the voxel grid."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import observables as obs
from ..physics import box as boxes
from ..scene import SceneError
from ..results import Packing
from .model import centre_draws, draws, measure
from .settings import Microscope, load_microscope

__all__ = ["Window", "window", "Observation", "facets", "candidates", "seen_contacts",
           "observe", "lsq_fit", "located", "wholly_inside"]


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
        """Window coordinates of points (…, d) in µm: periodic axes wrapped into [0, L); in a
        triclinic box (``box_um`` a matrix), each point's image nearest the volume's centre."""
        u = x_um - self.origin
        if np.ndim(box_um) == 2:
            half = 0.5 * self.width
            return boxes.minimum_image(boxes.fractional(u - half, box_um), box_um) + half
        return np.where(np.array(self.periodic), np.mod(u, box_um), u)

    def contains(self, u: np.ndarray) -> np.ndarray:
        inside = np.ones(u.shape[:-1], bool)
        for k, cut in enumerate(self.cut):
            if cut:
                inside &= (u[..., k] >= 0) & (u[..., k] < self.width[k])
        return inside

    @property
    def wraps(self) -> tuple[bool, ...]:
        """The axes along which the volume is the whole periodic box (minimum images apply)."""
        return tuple(p and not c for p, c in zip(self.periodic, self.cut))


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
    if p.triclinic:
        return _tilted_window(p, m, box, vol, origin)
    periodic = [True] * d
    cut = [bool(vol[k] < box[k]) for k in range(d)]
    width = np.where(cut, vol, box)
    if p.column is not None:
        from ..geometry import surface_height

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


def _tilted_window(p: Packing, m: Microscope, box, vol, origin) -> Window:
    """The volume in a triclinic (sheared) box: it must lie, with a droplet's diameter around
    it, inside one periodic cell about its centre (each droplet then has one image in it; the
    whole of a tilted cell is not a rectangular volume)."""
    margin = 4.0 * float(np.max(p.radii)) * p.units.length_um
    corners = np.array(np.meshgrid(*[[-0.5, 0.5]] * p.dim)).reshape(p.dim, -1).T
    reach = corners * (vol + margin)
    if not np.all(np.isfinite(vol)) or np.any(np.abs(boxes.fractional(reach, box)) >= 0.5):
        raise SceneError(f"microscope.volume_um = {vol.tolist()}: a triclinic (sheared) box is "
                         "imaged through a volume inside one periodic cell, a droplet diameter "
                         f"from its faces (the box's perpendicular widths are "
                         f"{np.round(boxes.perpendicular_widths(box), 2).tolist()} µm); set a "
                         "smaller microscope.volume_um")
    return Window(origin, vol.copy(), (True,) * p.dim, (False,) * p.dim)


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
    positions_um: np.ndarray      # (M, d) located centres of the droplets seen (volume frame)
    radii_um: np.ndarray          # (M,) their measured radii
    facet_i: np.ndarray           # (F,) the facets' droplets, indices into the M seen
    facet_j: np.ndarray
    balanced: np.ndarray          # (M,) droplet wholly inside the volume (measured values)

    @property
    def n_droplets_seen(self) -> int:
        return int(np.sum(self.droplets))

    @property
    def n_forces_seen(self) -> int:
        return int(self.contacts.size)

    @property
    def n_droplets_balanced(self) -> int:
        """Droplets wholly inside the volume, by their measured centre and radius: those whose
        facets the force balance can sum (``jamjax.force_balance``)."""
        return int(np.sum(self.balanced))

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
            "n_droplets_balanced": self.n_droplets_balanced,
            "mean_force_N": float(np.mean(self.force_N)) if self.force_N.size else None,
            "volume_seen_um": self.window.width, "volume_origin_um": self.window.origin,
            "volume_cut_axes": list(self.window.cut),
            "all_contacts": {"n_forces": all_fit.n_samples, "fit_n": all_fit.n,
                             "fit_n_err": all_fit.n_err},
            "microscope": self.microscope.to_dict(),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """observed.npz (SPEC §3, "Observations"): per facet seen area µm², reduced_radius µm,
        force N and the droplets ``i``, ``j`` (indices into the droplets seen); per droplet seen
        ``positions`` µm (located centres, in the volume's frame: inside ``origin_um`` +
        [0, ``volume_um``)) and ``radii`` µm (measured); the volume, ``periodic`` (the axes
        along which it is a periodic packing's whole box); and the facets' contact indices,
        true values and voxels."""
        return {"area": self.area_um2, "reduced_radius": self.reduced_radius_um,
                "force": self.force_N, "i": self.facet_i, "j": self.facet_j,
                "positions": self.positions_um, "radii": self.radii_um,
                "volume_um": np.asarray(self.window.width, float),
                "origin_um": np.asarray(self.window.origin, float),
                "periodic": np.asarray(self.window.wraps, bool),
                "contact": self.contacts, "true_area": self.true_area_um2,
                "true_force": self.true_force_N, "voxels": self.voxels,
                "units": np.array("force N, area um^2, lengths um")}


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


def located(p: Packing, m: Microscope, win: Window | None = None):
    """The droplets as the locator reports them: (centres in window coordinates (N, d) µm,
    radii (N,) µm). The true centre plus ``centre_error_um``, wrapped along the axes the volume
    wraps and kept inside it along the cut ones (a locator reports centres in the volume it
    searched); the radius plus ``radius_error_um``."""
    win = win or window(p, m)
    ell = p.units.length_um
    box = p.box * ell
    u = win.coordinates(p.positions * ell, box) + centre_draws(m, p.n, p.dim)
    for k in range(p.dim):
        if win.wraps[k]:
            u[:, k] = np.mod(u[:, k], box[k])
        elif win.cut[k]:
            u[:, k] = np.clip(u[:, k], 0.0, np.nextafter(win.width[k], 0.0))
    _, z_radius = draws(m, np.zeros(0, int), np.zeros(0, int), p.n)
    return u, p.radii * ell + m.radius_error_um * z_radius


def wholly_inside(u, radii, win: Window) -> np.ndarray:
    """Droplets (centres u (N, d) in window coordinates, radii (N,)) whose sphere lies inside
    the volume along every axis it cuts."""
    inside = np.ones(len(radii), bool)
    for k, cut in enumerate(win.cut):
        if cut:
            inside &= (u[:, k] - radii >= 0) & (u[:, k] + radii <= win.width[k])
    return inside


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
    if p.law != "princen":
        raise SceneError(f"observe: the microscope infers forces from facet areas by Princen's "
                         f"law; this packing follows the {p.law} law")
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
    u, r = located(p, m, win)
    order = np.flatnonzero(seen)
    rank = np.full(p.n, -1)
    rank[order] = np.arange(order.size)
    return Observation(m, win, seen, sel, area[detected], rt[detected], force,
                       c.area[sel] * ell**2, c.force[sel] * p.units.force_N, voxels[detected],
                       int(idx.size), fit, lsq, phi, phi_union, obs.normalized_forces(p),
                       win.origin + u[order], r[order], rank[c.i[sel]], rank[c.j[sel]],
                       wholly_inside(u[order], r[order], win))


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

