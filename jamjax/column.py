"""A column under a body force: depth profiles, the hydrostatic check and slab force statistics.

A column scene (``[state] body_force_g = 6000``) is periodic in x (and y), with flat walls at
z = 0 and z = H; every droplet carries its buoyant weight w_i = Δρ v_i g towards z = 0, and
the droplets press on each other and on the bottom wall. (Creaming droplets rise against the
top of the tube; the picture here is the same one turned upside down: z = 0 is the wall the
droplets are pressed onto, the free surface faces the continuous phase.) Depth h is measured
down from the free surface z_s (``surface_height``), where the osmotic pressure vanishes.

Force balance of the droplets above a horizontal plane gives the hydrostatic law

    Π(z) = Δρ g ∫_z^∞ φ(z') dz',

which in a packing reads σ_zz(z) (the normal force per area carried across the plane by the
contacts that cross it — the "method of planes") = Δρ g × the droplet volume above the plane
(with the droplets the plane cuts split by it) per area. ``profile`` measures both, the volume
fraction φ(z) (exact sphere–slab intersections), the coordination Z(z), and the slab stress
tensor (Irving–Kirkwood: each contact's b ⊗ f shared among the slabs its branch crosses), whose
trace gives the local isotropic pressure and whose σ_xx/σ_zz the lateral stress ratio.

All functions take a :class:`jamjax.Packing` of a column and work in reduced units (lengths in
⟨R⟩, pressures in σ/⟨R⟩); ``Profile.to_physical`` converts.

Example::

    >>> import jamjax, jamjax.column as col
    >>> p = jamjax.jam("centrifuge")                            # doctest: +SKIP
    >>> prof = col.profile(p)                                   # doctest: +SKIP
    >>> col.hydrostatic_check(p).max_deviation < 0.05           # doctest: +SKIP
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import observables as obs
from .contacts import wall_contacts
from .geometry import surface_height, volume_above
from .physics import law
from .results import Packing

__all__ = [
    "surface_height",
    "volume_above",
    "hydrostatic_pressure",
    "plane_stress",
    "weight_above",
    "Profile",
    "profile",
    "HydrostaticCheck",
    "hydrostatic_check",
    "SlabForces",
    "slab_forces",
    "summary",
]


def _require_column(p: Packing) -> None:
    if p.column is None:
        raise ValueError("not a column packing (its scene has no state.body_force_g)")


def _area(p: Packing) -> float:
    return float(np.prod(p.box[:-1]))


def _z(p: Packing) -> np.ndarray:
    return p.positions[:, -1]


def hydrostatic_pressure(p: Packing, z) -> np.ndarray:
    """Π(z) = Δρ g ∫_z^∞ φ dz' (reduced), from ``volume_above``."""
    _require_column(p)
    return p.column.bond * volume_above(p, z) / _area(p)


def weight_above(p: Packing, z) -> np.ndarray:
    """Buoyant weight of the droplets whose centres lie above each height, per area (reduced).
    Equal to ``plane_stress`` by force balance, to the force residual."""
    _require_column(p)
    z = np.atleast_1d(np.asarray(z, np.float64))
    w = law.buoyant_weight(p.column.bond, law.sphere_volume(p.radii, p.dim))
    above = _z(p)[None, :] > z[:, None]
    return (above * w[None, :]).sum(axis=1) / _area(p)


def plane_stress(p: Packing, z) -> np.ndarray:
    """σ_zz at each height (method of planes): the normal force per area carried across the
    plane by the droplet–droplet contacts whose branch crosses it, and by the wall contacts
    whose droplet-to-wall segment crosses it (reduced, positive in compression)."""
    _require_column(p)
    z = np.atleast_1d(np.asarray(z, np.float64))
    c = p.contacts
    zc = _z(p)
    lo = np.minimum(zc[c.i], zc[c.j])
    hi = np.maximum(zc[c.i], zc[c.j])
    fz = c.force * np.abs(c.branch[:, -1]) / np.where(c.distance > 0, c.distance, 1.0)
    cross = (lo[None, :] < z[:, None]) & (z[:, None] < hi[None, :])
    out = (cross * fz[None, :]).sum(axis=1)
    w = wall_contacts(p)
    zi = zc[w.i]
    lo_w = np.where(w.side == 0, 0.0, zi)
    hi_w = np.where(w.side == 0, zi, p.column.height)
    cross_w = (lo_w[None, :] < z[:, None]) & (z[:, None] < hi_w[None, :])
    out = out + (cross_w * w.force[None, :]).sum(axis=1)
    return out / _area(p)


class Profile(NamedTuple):
    """Depth profile of a column in slabs (reduced units; ``to_physical`` for µm and Pa).

    ``z`` slab centres (height above the bottom wall), ``depth`` = z_s − z below the free surface,
    ``phi`` volume fraction, ``Z`` mean contacts of the non-rattlers centred in the slab (walls
    included), ``n_droplets`` droplets centred in the slab, ``sigma_zz`` the method-of-planes
    normal stress at the slab centre, ``hydrostatic`` Δρ g ∫ φ dz there, ``pressure`` the local
    isotropic pressure tr σ / d of the slab stress, ``lateral_ratio`` σ_xx / σ_zz of the slab
    (mean over the lateral axes), ``mean_force`` the mean contact force of the contacts whose
    midpoints lie in the slab."""

    z: np.ndarray
    depth: np.ndarray
    phi: np.ndarray
    Z: np.ndarray
    n_droplets: np.ndarray
    sigma_zz: np.ndarray
    hydrostatic: np.ndarray
    pressure: np.ndarray
    lateral_ratio: np.ndarray
    mean_force: np.ndarray
    slab: float
    surface: float

    def to_physical(self, units) -> dict:
        """The profile in µm and Pa (a dict of lists, JSON-ready)."""
        um, pa, fN = units.length_um, units.pressure_Pa, units.force_N
        return {
            "z_um": (self.z * um).tolist(), "depth_um": (self.depth * um).tolist(),
            "phi": self.phi.tolist(), "Z": self.Z.tolist(), "n_droplets": self.n_droplets.tolist(),
            "sigma_zz_Pa": (self.sigma_zz * pa).tolist(),
            "hydrostatic_Pa": (self.hydrostatic * pa).tolist(),
            "pressure_Pa": (self.pressure * pa).tolist(),
            "lateral_ratio": self.lateral_ratio.tolist(),
            "mean_force_N": (self.mean_force * fN).tolist(),
            "slab_um": self.slab * um, "surface_um": self.surface * um,
        }


def _slab_stress(p: Packing, edges: np.ndarray) -> np.ndarray:
    """Irving–Kirkwood stress of each slab, (S, d, d): Σ b ⊗ f × (share of the branch's z-extent
    in the slab) / slab volume; a branch with no z-extent goes to the slab of its midpoint."""
    c = p.contacts
    zc = _z(p)
    fvec = (c.force / np.where(c.distance > 0, c.distance, 1.0))[:, None] * c.branch
    bf = np.einsum("ca,cb->cab", c.branch, fvec)
    z1, z2 = zc[c.i], zc[c.i] + c.branch[:, -1]
    w = wall_contacts(p)
    if w.n:
        zi = zc[w.i]
        hw = np.where(w.side == 0, zi, p.column.height - zi)       # centre to wall
        bw = np.zeros((w.n, p.dim, p.dim))
        bw[:, -1, -1] = hw * w.force
        bf = np.concatenate([bf, bw])
        z1 = np.concatenate([z1, zi])
        z2 = np.concatenate([z2, np.where(w.side == 0, 0.0, p.column.height)])
    lo, hi = np.minimum(z1, z2), np.maximum(z1, z2)
    a, b = edges[:-1, None], edges[1:, None]
    ext = hi - lo
    overlap = np.clip(np.minimum(hi[None], b) - np.maximum(lo[None], a), 0.0, None)
    mid = 0.5 * (lo + hi)
    share = np.where(ext[None] > 1e-12, overlap / np.where(ext > 1e-12, ext, 1.0)[None],
                     ((mid[None] >= a) & (mid[None] < b)).astype(float))
    vol = _area(p) * (edges[1:] - edges[:-1])
    return np.einsum("sc,cab->sab", share, bf) / vol[:, None, None]


def profile(p: Packing, slab: float = 2.0) -> Profile:
    """Depth profile in slabs of ``slab`` (reduced length; default one mean diameter) from the
    bottom wall to the free surface."""
    _require_column(p)
    surface = surface_height(p)
    n_slabs = max(int(np.ceil(surface / slab)), 1)
    edges = np.arange(n_slabs + 1) * slab
    mid = 0.5 * (edges[:-1] + edges[1:])
    area = _area(p)
    va = volume_above(p, edges)
    phi = (va[:-1] - va[1:]) / (area * slab)
    zc = _z(p)
    which = np.clip(np.floor(zc / slab).astype(int), 0, n_slabs - 1)
    rattler = obs.rattlers(p)
    zn = obs.contact_numbers(p, obs.force_bearing(p))
    alive = ~rattler
    counts = np.bincount(which, minlength=n_slabs)
    n_alive = np.bincount(which[alive], minlength=n_slabs)
    z_sum = np.bincount(which[alive], weights=zn[alive], minlength=n_slabs)
    Z = np.where(n_alive > 0, z_sum / np.maximum(n_alive, 1), np.nan)
    stress = _slab_stress(p, edges)
    d = p.dim
    pressure = np.trace(stress, axis1=1, axis2=2) / d
    lateral = np.mean(np.stack([stress[:, a, a] for a in range(d - 1)]), axis=0)
    ratio = np.where(stress[:, -1, -1] > 0, lateral / np.where(stress[:, -1, -1] > 0,
                                                                stress[:, -1, -1], 1.0), np.nan)
    c = p.contacts
    zmid = zc[c.i] + 0.5 * c.branch[:, -1]
    k = np.clip(np.floor(zmid / slab).astype(int), 0, n_slabs - 1)
    nf = np.bincount(k, minlength=n_slabs)
    mean_f = np.where(nf > 0, np.bincount(k, weights=c.force, minlength=n_slabs)
                      / np.maximum(nf, 1), np.nan)
    return Profile(mid, surface - mid, phi, Z, counts, plane_stress(p, mid),
                   hydrostatic_pressure(p, mid), pressure, ratio, mean_f, float(slab), surface)


class HydrostaticCheck(NamedTuple):
    """σ_zz (method of planes) against Δρ g ∫ φ dz, both averaged over windows of ``window``
    (the continuum Π(z) is a coarse-grained quantity: on a single plane the two differ by the
    layering of the droplets the plane cuts, by up to ~1/(2 × layers above)), from
    ``min_depth`` below the free surface down to the bottom wall (reduced lengths)."""

    max_deviation: float        # max over windows of |⟨σ_zz⟩ / ⟨Π_hydrostatic⟩ − 1|
    median_deviation: float
    plane_max_deviation: float  # the same on single planes (not coarse-grained)
    force_balance: float        # max |σ_zz − weight above| / Π_bottom (force residual level)
    depth: np.ndarray           # window centres below the free surface
    sigma_zz: np.ndarray        # window means
    hydrostatic: np.ndarray
    min_depth: float
    window: float


def hydrostatic_check(p: Packing, min_depth: float = 4.0, window: float = 2.0,
                      spacing: float = 0.05) -> HydrostaticCheck:
    """Compare σ_zz(z) with Δρ g ∫_z φ dz' on planes every ``spacing``, averaged over windows of
    ``window`` (default one mean diameter), from the bottom wall up to ``min_depth`` (default
    two mean diameters) below the free surface, where Π is still carried by more than a layer
    of droplets."""
    _require_column(p)
    surface = surface_height(p)
    n_win = int(np.floor((surface - min_depth) / window))
    if n_win < 1:
        raise ValueError(f"column too shallow for the check: surface at {surface:.3g} ⟨R⟩")
    per = max(int(round(window / spacing)), 1)
    z = (np.arange(n_win * per) + 0.5) * (window / per)
    s = plane_stress(p, z)
    h = hydrostatic_pressure(p, z)
    w = weight_above(p, z)
    s_win = s.reshape(n_win, per).mean(axis=1)
    h_win = h.reshape(n_win, per).mean(axis=1)
    dev = np.abs(s_win / h_win - 1.0)
    bottom = float(weight_above(p, np.array([-1.0]))[0])
    centres = (np.arange(n_win) + 0.5) * window
    return HydrostaticCheck(float(dev.max()), float(np.median(dev)),
                            float(np.max(np.abs(s / h - 1.0))),
                            float(np.max(np.abs(s - w)) / bottom), surface - centres, s_win, h_win,
                            float(min_depth), float(window))


class SlabForces(NamedTuple):
    """The contact forces of one slab: ``forces`` normalised by the slab's mean; ``corrected``
    normalised instead by the mean expected at each contact's own depth (⟨f⟩ ∝ Π(z) across the
    slab), which removes the pressure gradient inside it; ``fit``: the paper's Gamma fit of
    ``corrected``."""

    z_low: float
    z_high: float
    depth: float                 # of the slab centre
    pressure: float              # Π at the slab centre (reduced)
    forces: np.ndarray
    corrected: np.ndarray
    fit: obs.GammaFit
    phi: float
    Z: float


def slab_forces(p: Packing, pressure: float, thickness: float = 4.0) -> SlabForces:
    """Contacts (between non-rattlers) whose midpoints lie in the slab of ``thickness`` centred
    on the height where Δρ g ∫ φ dz = ``pressure`` (reduced)."""
    _require_column(p)
    surface = surface_height(p)
    grid = np.linspace(0.0, surface, 2001)
    pi = hydrostatic_pressure(p, grid)
    if not pi[-1] <= pressure <= pi[0]:
        raise ValueError(f"pressure {pressure:.3g} σ/⟨R⟩ is not reached in the column "
                         f"(0 to {pi[0]:.3g})")
    zc_slab = float(np.interp(pressure, pi[::-1], grid[::-1]))
    lo, hi = zc_slab - thickness / 2, zc_slab + thickness / 2
    c = p.contacts
    zc = _z(p)
    zmid = zc[c.i] + 0.5 * c.branch[:, -1]
    keep = obs.force_bearing(p) & (zmid >= lo) & (zmid < hi)
    f = c.force[keep]
    local = hydrostatic_pressure(p, zmid[keep])
    forces = f / np.mean(f)
    corrected = (f / local) / np.mean(f / local)
    va = volume_above(p, np.array([max(lo, 0.0), hi]))
    phi = float((va[0] - va[1]) / (_area(p) * (hi - max(lo, 0.0))))
    inside = (zc >= lo) & (zc < hi) & ~obs.rattlers(p)
    zn = obs.contact_numbers(p, obs.force_bearing(p))
    Z = float(np.mean(zn[inside])) if inside.any() else float("nan")
    return SlabForces(lo, hi, surface - zc_slab, float(pressure), forces, corrected,
                      obs.fit_gamma(corrected), phi, Z)


def summary(p: Packing, slab_pressure_Pa: float = 125.0) -> dict:
    """A column's figures in physical units (µm, Pa, N): geometry, the depth profile, the
    hydrostatic check and the slab at ``slab_pressure_Pa`` (None where the column does not reach
    it). ``jamjax jam`` writes it as the ``column`` entry of summary.json."""
    _require_column(p)
    u = p.units
    prof = profile(p)
    out = {
        "body_force_g": None, "density_difference_kg_per_m3": None,
        "bond_number": p.column.bond,
        "width_um": float(p.box[0] * u.length_um),
        "wall_height_um": p.column.height * u.length_um,
        "surface_height_um": prof.surface * u.length_um,
        "bottom_pressure_Pa": float(weight_above(p, np.array([-1.0]))[0] * u.pressure_Pa),
        "n_wall_contacts": wall_contacts(p).n,
        "profile": prof.to_physical(u),
    }
    if p.scene is not None:
        out["body_force_g"] = p.scene.state.body_force_g
        out["density_difference_kg_per_m3"] = p.scene.material.density_difference_kg_per_m3
    try:
        hc = hydrostatic_check(p)
        out["hydrostatic"] = {"max_deviation": hc.max_deviation,
                              "median_deviation": hc.median_deviation,
                              "plane_max_deviation": hc.plane_max_deviation,
                              "force_balance": hc.force_balance,
                              "window_um": hc.window * u.length_um,
                              "min_depth_um": hc.min_depth * u.length_um}
    except ValueError as err:
        out["hydrostatic"] = {"error": str(err)}
    try:
        s = slab_forces(p, u.reduced_pressure(slab_pressure_Pa))
        out["slab"] = {"pressure_Pa": slab_pressure_Pa, "depth_um": s.depth * u.length_um,
                       "z_low_um": s.z_low * u.length_um, "z_high_um": s.z_high * u.length_um,
                       "phi": s.phi, "Z": s.Z, "fit_n": s.fit.n, "fit_n_err": s.fit.n_err,
                       "n_forces": int(s.forces.size)}
    except ValueError as err:
        out["slab"] = {"pressure_Pa": slab_pressure_Pa, "error": str(err)}
    return out
