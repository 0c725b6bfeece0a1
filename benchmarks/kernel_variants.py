"""Variants of the numba pair loop on a relaxed packing: does its form limit a FIRE step?

Relaxes the bidisperse preset (N = 2000) at fixed φ = 0.66 from seed 0 (jamjax.jam), builds the
pair list of every pair closer than contact + skin (as the minimiser's inner list holds), and times
four forms of the α = 1 force loop, each compiled by numba, pinned to core 0, 200 calls per
timing, the variants taking turns for ``--rounds`` rounds, the median of each:

* ``branch``: the shipped loop (``_pairkernel_numba.kernel``): skip a slot that does not touch;
* ``select``: no branch on touching — every slot computes a force, masked to zero;
* ``two``: a first pass computes the geometry and compacts the touching slots (branch-free
  store), a second scatters their forces;
* ``iacc``: the i-side forces summed in registers while i stays the same (the list is sorted by
  i), which removes the store-to-load chain on force[i];
* ``iacc_select``: both.

Prints a table per skin (the fraction of touching slots changes with it) and writes
benchmarks/results/kernel_variants.json. No figure: four numbers per skin.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numba
import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def _packing():
    import jamjax

    scene = jamjax.load_scene("bidisperse", jamjax.parse_overrides(["state.volume_fraction=0.66"]))
    p = jamjax.jam(scene, 0, progress=False)
    return np.asarray(p.positions), np.asarray(p.radii), np.asarray(p.box)


def _pairs(x, r, box, skin):
    s = (x / box) % 1.0
    i, j = np.triu_indices(len(x), 1)
    d = s[i] - s[j]
    d -= np.rint(d)
    gap = np.linalg.norm(d * box, axis=1) - (r[i] + r[j])
    keep = gap < skin
    return s, np.stack([i[keep], j[keep]]).astype(np.int32), int((gap < 0).sum())


@numba.njit(error_model="numpy")
def k_branch(s, box, radii, pairs, force, n, m):
    force[:, :] = 0.0
    nc = 0
    for k in range(m):
        i = pairs[0, k]
        j = pairs[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        x0 = s[i, 0] - s[j, 0]
        x0 = (x0 - np.rint(x0)) * box[0]
        x1 = s[i, 1] - s[j, 1]
        x1 = (x1 - np.rint(x1)) * box[1]
        x2 = s[i, 2] - s[j, 2]
        x2 = (x2 - np.rint(x2)) * box[2]
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        contact = radii[i] + radii[j]
        if not r2 < contact * contact:
            continue
        rr = math.sqrt(r2)
        f = math.pi * (contact - rr)
        if not f > 0.0:
            continue
        nc += 1
        if rr > 0.0:
            g = f / rr
            force[i, 0] += g * x0
            force[j, 0] -= g * x0
            force[i, 1] += g * x1
            force[j, 1] -= g * x1
            force[i, 2] += g * x2
            force[j, 2] -= g * x2
    return nc


@numba.njit(error_model="numpy")
def k_select(s, box, radii, pairs, force, n, m):
    force[:, :] = 0.0
    nc = 0
    for k in range(m):
        i = pairs[0, k]
        j = pairs[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        x0 = s[i, 0] - s[j, 0]
        x0 = (x0 - np.rint(x0)) * box[0]
        x1 = s[i, 1] - s[j, 1]
        x1 = (x1 - np.rint(x1)) * box[1]
        x2 = s[i, 2] - s[j, 2]
        x2 = (x2 - np.rint(x2)) * box[2]
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        contact = radii[i] + radii[j]
        rr = math.sqrt(r2)
        f = math.pi * (contact - rr) if r2 < contact * contact else 0.0
        g = f / rr if rr > 0.0 else 0.0
        nc += 1 if f > 0.0 else 0
        force[i, 0] += g * x0
        force[j, 0] -= g * x0
        force[i, 1] += g * x1
        force[j, 1] -= g * x1
        force[i, 2] += g * x2
        force[j, 2] -= g * x2
    return nc


@numba.njit(error_model="numpy")
def k_two(s, box, radii, pairs, force, n, m, buf, idx):
    force[:, :] = 0.0
    c = 0
    for k in range(m):
        i = pairs[0, k]
        j = pairs[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        x0 = s[i, 0] - s[j, 0]
        x0 = (x0 - np.rint(x0)) * box[0]
        x1 = s[i, 1] - s[j, 1]
        x1 = (x1 - np.rint(x1)) * box[1]
        x2 = s[i, 2] - s[j, 2]
        x2 = (x2 - np.rint(x2)) * box[2]
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        contact = radii[i] + radii[j]
        buf[c, 0] = x0
        buf[c, 1] = x1
        buf[c, 2] = x2
        buf[c, 3] = r2
        buf[c, 4] = contact
        idx[c] = k
        c += 1 if r2 < contact * contact else 0
    for q in range(c):
        k = idx[q]
        i = pairs[0, k]
        j = pairs[1, k]
        rr = math.sqrt(buf[q, 3])
        f = math.pi * (buf[q, 4] - rr)
        g = f / rr if rr > 0.0 else 0.0
        for d in range(3):
            force[i, d] += g * buf[q, d]
            force[j, d] -= g * buf[q, d]
    return c


@numba.njit(error_model="numpy")
def k_iacc(s, box, radii, pairs, force, n, m):
    force[:, :] = 0.0
    nc = 0
    cur = -1
    a0 = a1 = a2 = 0.0
    si0 = si1 = si2 = ri = 0.0
    for k in range(m):
        i = pairs[0, k]
        j = pairs[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        if i != cur:
            if cur >= 0:
                force[cur, 0] += a0
                force[cur, 1] += a1
                force[cur, 2] += a2
            cur = i
            a0 = a1 = a2 = 0.0
            si0, si1, si2, ri = s[i, 0], s[i, 1], s[i, 2], radii[i]
        x0 = si0 - s[j, 0]
        x0 = (x0 - np.rint(x0)) * box[0]
        x1 = si1 - s[j, 1]
        x1 = (x1 - np.rint(x1)) * box[1]
        x2 = si2 - s[j, 2]
        x2 = (x2 - np.rint(x2)) * box[2]
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        contact = ri + radii[j]
        if not r2 < contact * contact:
            continue
        rr = math.sqrt(r2)
        f = math.pi * (contact - rr)
        if not f > 0.0 or not rr > 0.0:
            continue
        nc += 1
        g = f / rr
        a0 += g * x0
        a1 += g * x1
        a2 += g * x2
        force[j, 0] -= g * x0
        force[j, 1] -= g * x1
        force[j, 2] -= g * x2
    if cur >= 0:
        force[cur, 0] += a0
        force[cur, 1] += a1
        force[cur, 2] += a2
    return nc


@numba.njit(error_model="numpy")
def k_iacc_select(s, box, radii, pairs, force, n, m):
    force[:, :] = 0.0
    nc = 0
    cur = -1
    a0 = a1 = a2 = 0.0
    si0 = si1 = si2 = ri = 0.0
    for k in range(m):
        i = pairs[0, k]
        j = pairs[1, k]
        if i >= n or j >= n or i == j or i < 0 or j < 0:
            continue
        if i != cur:
            if cur >= 0:
                force[cur, 0] += a0
                force[cur, 1] += a1
                force[cur, 2] += a2
            cur = i
            a0 = a1 = a2 = 0.0
            si0, si1, si2, ri = s[i, 0], s[i, 1], s[i, 2], radii[i]
        x0 = si0 - s[j, 0]
        x0 = (x0 - np.rint(x0)) * box[0]
        x1 = si1 - s[j, 1]
        x1 = (x1 - np.rint(x1)) * box[1]
        x2 = si2 - s[j, 2]
        x2 = (x2 - np.rint(x2)) * box[2]
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        contact = ri + radii[j]
        rr = math.sqrt(r2)
        f = math.pi * (contact - rr) if r2 < contact * contact else 0.0
        g = f / rr if rr > 0.0 else 0.0
        nc += 1 if f > 0.0 else 0
        a0 += g * x0
        a1 += g * x1
        a2 += g * x2
        force[j, 0] -= g * x0
        force[j, 1] -= g * x1
        force[j, 2] -= g * x2
    if cur >= 0:
        force[cur, 0] += a0
        force[cur, 1] += a1
        force[cur, 2] += a2
    return nc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--skins", type=float, nargs="+", default=[0.1, 0.35])
    ap.add_argument("--rounds", type=int, default=31)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    x, r, box = _packing()
    n = len(x)
    rows = []
    for skin in args.skins:
        s, pairs, touching = _pairs(x, r, box, skin)
        m = pairs.shape[1]
        cap = int(1.3 * m)                   # padded like the minimiser's list
        P = np.full((2, cap), n, np.int32)
        P[:, :m] = pairs
        force = np.zeros((n, 3))
        buf, idx = np.empty((cap, 5)), np.empty(cap, np.int64)
        ref = None
        row = {"skin": skin, "slots": m, "padded": cap, "touching": touching}
        variants = [("branch", k_branch, ()), ("select", k_select, ()),
                    ("two", k_two, (buf, idx)), ("iacc", k_iacc, ()),
                    ("iacc_select", k_iacc_select, ())]
        for name, fn, extra in variants:
            fn(s, box, r, P, force, n, cap, *extra)
            if ref is None:
                ref = force.copy()
            row[f"{name}_max_dF"] = float(np.abs(force - ref).max())
        times = {name: [] for name, _, _ in variants}
        for _ in range(args.rounds):           # the variants take turns: drifts hit all alike
            for name, fn, extra in variants:
                t = time.perf_counter()
                for _ in range(200):
                    fn(s, box, r, P, force, n, cap, *extra)
                times[name].append((time.perf_counter() - t) / 200 * 1e3)
        for name in times:
            row[f"{name}_ms"] = float(np.median(times[name]))
            row[f"{name}_ms_range"] = [float(np.min(times[name])), float(np.max(times[name]))]
        rows.append(row)
        print(f"skin {skin}: {m} listed pairs ({touching / m:.0%} touching), {cap} slots | " +
              " | ".join(f"{k} {row[f'{k}_ms']:.4f} ms" for k in times))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "kernel_variants.json").write_text(json.dumps(
        {"machine": f"{os.uname().machine}, {os.cpu_count()} CPUs", "n": n, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
