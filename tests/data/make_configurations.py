"""Regenerate configurations.npz: the stored configurations of tests/test_backends.py.

    python tests/data/make_configurations.py

Dense random configurations (φ ≈ 0.9: many overlaps) of N = 96 droplets in 2D and 3D, in an
orthorhombic box, bidisperse radii 1.05 / 0.95, each with its all-pairs list plus the awkward
slots: padding (index N), a self pair, a pair across the periodic boundary and two droplets at
the same point; and a 3D column of 64 droplets between walls (some touching the bottom, one
pressed against the top, one just touching). NumPy's seeded generator only, so the file is the
same on every machine.
"""

from pathlib import Path

import numpy as np


def periodic(dim, n=96, seed=0):
    rng = np.random.default_rng(seed)
    radii = np.where(rng.random(n) < 0.5, 1.05, 0.95)
    vol = np.sum(4 / 3 * np.pi * radii**3) if dim == 3 else np.sum(np.pi * radii**2)
    box = (vol / 0.9) ** (1 / dim) * np.linspace(0.9, 1.1, dim)
    s = rng.random((n, dim))
    s[1] = s[0]                                   # coincident centres
    s[2], s[3] = 0.001, 0.999                     # a contact through the boundary
    i, j = np.triu_indices(n, 1)
    pairs = np.concatenate([np.stack([i, j]), [[5, n, n], [5, 7, n]]], axis=1)  # self, padding
    return s, box, radii, pairs.astype(np.int32)


def column(n=64, seed=3):
    rng = np.random.default_rng(seed)
    radii = np.where(rng.random(n) < 0.5, 1.05, 0.95)
    height = 9.0
    box = np.array([6.0, 6.0, height + 10.0])
    z = rng.uniform(0.6, height - 0.6, n)
    z[0], z[1], z[2] = 0.5, radii[2], height - 0.8   # pressed on the bottom, touching, the top
    s = np.stack([rng.random(n), rng.random(n), z / box[2]], axis=1)
    i, j = np.triu_indices(n, 1)
    return s, box, radii, np.stack([i, j]).astype(np.int32), np.array([height, 0.02])


if __name__ == "__main__":
    out = {}
    for dim in (2, 3):
        s, box, radii, pairs = periodic(dim)
        out.update({f"s{dim}": s, f"box{dim}": box, f"radii{dim}": radii, f"pairs{dim}": pairs})
    s, box, radii, pairs, col = column()
    out.update(s_col=s, box_col=box, radii_col=radii, pairs_col=pairs, column=col)
    np.savez_compressed(Path(__file__).with_name("configurations.npz"), **out)
