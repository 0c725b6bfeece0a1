"""The measurement model of a facet, written once for NumPy (``observe``) and jax.numpy (inference
through the microscope): ``xp`` is the array module. Every function is finite with finite
gradients for contacts (δ > 0). And the standard normals of the measurement errors."""

from __future__ import annotations

import math

import numpy as np

from .settings import Microscope

__all__ = ["visible_fraction", "voxel_count", "area_sd", "measure", "draws", "centre_draws"]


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


def centre_draws(m: Microscope, n: int, d: int) -> np.ndarray:
    """The located centres' errors (n, d) in µm: ``centre_error_um`` per axis times a standard
    normal keyed by (droplet, axis)."""
    sd = np.asarray(m.centre_error_um, float)[:d]
    if not np.any(sd):
        return np.zeros((n, d))
    z = _normals(m.seed, 3, np.repeat(np.arange(n), d), np.tile(np.arange(d), n))
    return z.reshape(n, d) * sd
