"""The periodic box, written once: side lengths (d,) for an orthogonal box, or an
upper-triangular matrix H (d, d) for a triclinic one.

The matrix follows LAMMPS' and HOOMD-blue's convention: its columns are the box vectors,
a = (Lx, 0, 0), b = (xy, Ly, 0), c = (xz, yz, Lz), and a point of fractional coordinates
s ∈ [0, 1)^d is at r = H s (``cartesian``; row vectors: r = s Hᵀ). ``xy``, ``xz``, ``yz`` are
LAMMPS' tilts (lengths); HOOMD's tilt factors are xy/Ly, xz/Lz, yz/Lz (``hoomd_box``). A
minimum image is taken in fractional coordinates, ds − round(ds), then mapped by H: it is
the nearest image of every pair closer than half the box's smallest perpendicular width
(``perpendicular_widths``), which every pair that can touch must be.

Plain arithmetic on NumPy arrays (the analysis of a Packing) or JAX arrays (``xp``), with a
box's kind told by its shape: ``box.ndim == 1`` (or a matrix's ``is_triclinic``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["is_matrix", "box_matrix", "volume", "cartesian", "fractional", "minimum_image",
           "perpendicular_widths", "smallest_stretch", "hoomd_box", "from_hoomd", "shear_strain",
           "with_shear", "flip", "flip_batch", "check_box", "upper_indices"]


def is_matrix(box) -> bool:
    """Whether ``box`` is a (d, d) matrix (triclinic), not (d,) side lengths."""
    return np.ndim(box) == 2


def box_matrix(box, xp=np):
    """The (d, d) matrix of ``box``: itself, or diag(L) for side lengths."""
    return box if np.ndim(box) == 2 else xp.diag(box)


def volume(box, xp=np):
    """V = Π L_a, or det H = Π H_aa for an upper-triangular matrix."""
    if np.ndim(box) == 2:
        return xp.prod(xp.diagonal(box))
    return xp.prod(box)


def cartesian(s, box, xp=np):
    """r = H s of fractional positions ``s`` (..., d) (side lengths: s · L)."""
    if np.ndim(box) == 2:
        return s @ box.T
    return s * box


def fractional(r, box, xp=np):
    """s = H⁻¹ r (..., d), not wrapped (side lengths: r / L)."""
    if np.ndim(box) == 2:
        return r @ xp.linalg.inv(box).T
    return r / box


def minimum_image(ds, box, xp=np):
    """The Cartesian minimum image of fractional differences ``ds`` (..., d)."""
    return cartesian(ds - xp.round(ds), box, xp)


def perpendicular_widths(box) -> np.ndarray:
    """The distance between each pair of opposite faces, (d,) (NumPy): V / |face area|, the
    side lengths for an orthogonal box. A pair closer than half the smallest is its own
    minimum image."""
    box = np.asarray(box, np.float64)
    if box.ndim == 1:
        return box.copy()
    # the face opposite vector k spans the others: its normal is row k of H⁻¹ (|row| = 1/width)
    return 1.0 / np.linalg.norm(np.linalg.inv(box), axis=1)


def smallest_stretch(box, ref, xp=np):
    """A lower bound on the factor by which the deformation from box ``ref`` to box ``box``
    shrinks any distance: min L/L_ref for side lengths; for matrices 1 − ‖H H_ref⁻¹ − I‖_F
    (≤ the smallest singular value of H H_ref⁻¹, Weyl's inequality; no SVD in a loop)."""
    if np.ndim(box) == 2:
        F = box @ xp.linalg.inv(ref)
        return 1.0 - xp.sqrt(xp.sum((F - xp.eye(F.shape[0], dtype=F.dtype)) ** 2))
    return xp.min(box / ref)


def hoomd_box(box) -> list[float]:
    """HOOMD-blue's box [Lx, Ly, Lz, xy, xz, yz] (tilt factors; 2D: Lz = 0, xz = yz = 0)."""
    H = np.asarray(box_matrix(np.asarray(box, np.float64)))
    if H.shape[0] == 2:
        return [H[0, 0], H[1, 1], 0.0, H[0, 1] / H[1, 1], 0.0, 0.0]
    return [H[0, 0], H[1, 1], H[2, 2], H[0, 1] / H[1, 1], H[0, 2] / H[2, 2], H[1, 2] / H[2, 2]]


def from_hoomd(values, dim: int) -> np.ndarray:
    """The box matrix of HOOMD-blue's [Lx, Ly, Lz, xy, xz, yz]."""
    Lx, Ly, Lz, xy, xz, yz = (float(v) for v in values)
    if dim == 2:
        return np.array([[Lx, xy * Ly], [0.0, Ly]])
    return np.array([[Lx, xy * Ly, xz * Lz], [0.0, Ly, yz * Lz], [0.0, 0.0, Lz]])


def shear_strain(box) -> float:
    """The xy simple-shear strain of a box, γ = xy / Ly (0 for side lengths)."""
    return float(box[0, 1] / box[1, 1]) if np.ndim(box) == 2 else 0.0


def with_shear(box, d_gamma: float) -> np.ndarray:
    """The box sheared by Δγ in xy, H ← (I + Δγ e_x e_yᵀ) H: x displaced by Δγ y. For a box
    without a yz tilt this is LAMMPS' ``xy`` tilt grown by Δγ Ly (``fix deform``); with one,
    the xz tilt grows by Δγ yz as well, so that every point moves by Δγ y."""
    H = np.array(box_matrix(np.asarray(box, np.float64)))
    H[0, :] += d_gamma * H[1, :]
    return H


def flip(box) -> tuple[np.ndarray, np.ndarray]:
    """The same lattice with its xy (and xz, yz) tilts brought into [−L/2, L/2] (LAMMPS' box
    flip: b ← b − m a), and the integer matrix M with H_new = H M, so fractional positions map
    as s_new = M⁻¹ s. Returns (H_new, M)."""
    H = np.array(np.asarray(box, np.float64))
    d = H.shape[0]
    M = np.eye(d)
    for col in range(1, d):
        for row in range(col - 1, -1, -1):     # yz before xz: c − m b changes xz
            m = np.round(H[row, col] / H[row, row])
            if m != 0:
                H[:, col] -= m * H[:, row]
                M[:, col] -= m * M[:, row]
    return H, M


def flip_batch(s, box):
    """``flip`` of a batch of box matrices (B, d, d), the fractional positions (B, N, d) mapped
    and wrapped into [0, 1); unchanged (the same arrays) where no tilt exceeds half a side."""
    s, box = np.asarray(s, np.float64), np.asarray(box, np.float64)
    out_s, out_box = s.copy(), box.copy()
    for b in range(box.shape[0]):
        H, M = flip(box[b])
        if np.any(M != np.eye(M.shape[0])):
            u = np.mod(s[b] @ np.linalg.inv(M).T, 1.0)
            out_s[b], out_box[b] = np.where(u >= 1.0, 0.0, u), H
    return out_s, out_box


def check_box(box, dim: int, what: str = "box") -> np.ndarray:
    """``box`` as float64 side lengths (d,) or an upper-triangular matrix (d, d) with a
    positive diagonal; ValueError (one line) otherwise."""
    b = np.asarray(box, np.float64)
    if b.ndim == 0:
        b = np.full(dim, float(b))
    if b.shape == (dim,):
        if not (np.all(np.isfinite(b)) and np.all(b > 0)):
            raise ValueError(f"{what}: side lengths must be positive and finite, got {b.tolist()}")
        return b
    if b.shape != (dim, dim):
        raise ValueError(f"{what}: shape {b.shape}; expected ({dim},) side lengths or a "
                         f"({dim}, {dim}) box matrix")
    if not np.all(np.isfinite(b)) or np.any(np.tril(b, -1) != 0) or np.any(np.diag(b) <= 0):
        raise ValueError(f"{what}: a box matrix must be upper-triangular with a positive "
                         "diagonal (columns are the box vectors, LAMMPS/HOOMD convention)")
    return b


def upper_indices(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the d(d+1)/2 upper-triangular entries: the diagonal first, then
    xy (, xz, yz) — the order of a triclinic box's degrees of freedom."""
    rows = list(range(dim)) + [a for a in range(dim) for b in range(a + 1, dim)]
    cols = list(range(dim)) + [b for a in range(dim) for b in range(a + 1, dim)]
    return np.array(rows), np.array(cols)
