"""The jax engine's force pass on XLA:CPU: where its time goes, and a layout that halves the scatter.

    python benchmarks/studies/jax_scatter.py [--n 2000] [--core 0] [--rounds 7]

A random bidisperse configuration (radii 1.05 / 0.95, φ = 0.66, seed 0) and its pairs closer than
2.15 (scipy's cKDTree; i < j, sorted by i, padded to 1.25x with the empty-slot index N, as the
engine's inner list is), compiled as the jax engine compiles its loop (XLA's YNNPACK fusions off),
one core. Times, per call (median of ``--rounds`` rounds of 200 calls):

* ``physics.pairs.forces_and_virial`` as the package has it (two ``segment_sum`` over (M, d) rows);
* the pair work alone (geometry, law, force vectors, no scatter: their sum);
* the two scatters alone, over (M, d) rows as now, and per component over (d, M) — the same
  sums in the same order (checked: equal to the bit), as scalars;
* forces_and_virial with the per-component scatter (equal forces to the bit, checked).

Prints the table and writes benchmarks/results/<machine>/jax_scatter.json (``--results``). It
measures a lead, not the package: the engine keeps its (M, d) scatter (benchmarks/studies/README.md
says why).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, pin_to_core, results_file, results_option  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=7)
    results_option(ap, "jax_scatter.json")
    args = ap.parse_args()

    pin_to_core(args.core)
    import jax
    import jax.numpy as jnp
    from scipy.spatial import cKDTree

    from jamjax.backends.jax import _CPU_OPTIONS
    from jamjax.physics import pairs as PP

    n, d = args.n, 3
    rng = np.random.default_rng(0)
    radii = np.where(rng.random(n) < 0.5, 1.05, 0.95)
    side = (np.sum(4 / 3 * np.pi * radii**3) / 0.66) ** (1 / 3)
    s = rng.random((n, d))
    pr = np.asarray(sorted(cKDTree(s * side, boxsize=side).query_pairs(2.15))).T
    cap = int(1.25 * pr.shape[1])
    pairs = np.full((2, cap), n, np.int32)
    pairs[:, :pr.shape[1]] = pr

    with jax.enable_x64(True):
        s, box, radii, pairs = (jnp.asarray(s), jnp.full(d, side), jnp.asarray(radii),
                                jnp.asarray(pairs))
        alpha = jnp.float64(1.0)

        def pair_vectors(s):
            g = PP.pair_geometry(s, box, radii, pairs)
            f = PP.pair_force(g.delta, g.scale(), alpha)
            inv_r = jnp.where(g.r > 0, 1.0 / jnp.where(g.r > 0, g.r, 1.0), 0.0)
            return f[:, None] * (g.dr * inv_r[:, None]), g     # the package's products

        def rows(fv, i, j):
            return (jax.ops.segment_sum(fv, i, num_segments=n + 1)
                    - jax.ops.segment_sum(fv, j, num_segments=n + 1))[:n]

        def per_component(fv, i, j):
            seg = jax.vmap(lambda x, idx: jax.ops.segment_sum(x, idx, num_segments=n + 1),
                           in_axes=(0, None))
            return (seg(fv.T, i) - seg(fv.T, j))[:, :n].T

        def package(s):
            return PP.forces_and_virial(s, box, radii, alpha, pairs).force

        def pair_work(s):
            return jnp.sum(pair_vectors(s)[0], axis=0)

        def with_per_component(s):
            fv, g = pair_vectors(s)
            return per_component(fv, jnp.where(g.valid, pairs[0], n),
                                 jnp.where(g.valid, pairs[1], n))

        fv = jnp.asarray(rng.standard_normal((cap, d)))
        i, j = pairs[0], pairs[1]
        cases = {
            "forces_and_virial (package)": (package, s),
            "pair work alone, no scatter": (pair_work, s),
            "scatter over (M, d) rows (package)": (lambda v: rows(v, i, j), fv),
            "scatter per component, (d, M)": (lambda v: per_component(v, i, j), fv),
            "forces_and_virial, per-component scatter": (with_per_component, s),
        }
        out, times = {}, {}
        for name, (fn, x) in cases.items():
            f = jax.jit(fn, compiler_options=_CPU_OPTIONS)
            out[name] = np.asarray(f(x))
            t = []
            for _ in range(args.rounds):
                t0 = time.perf_counter()
                for _ in range(200):
                    y = f(x)
                y.block_until_ready()
                t.append((time.perf_counter() - t0) / 200 * 1e6)
            times[name] = statistics.median(t)
    same_scatter = bool(np.array_equal(out["scatter over (M, d) rows (package)"],
                                       out["scatter per component, (d, M)"]))
    same_forces = bool(np.array_equal(out["forces_and_virial (package)"],
                                      out["forces_and_virial, per-component scatter"]))
    data = {"machine": describe("one core"), "device": str(jax.devices()[0]), "n": n,
            "pairs": int(pr.shape[1]), "capacity": cap, "us_per_call": times,
            "scatters_equal_to_the_bit": same_scatter, "forces_equal_to_the_bit": same_forces}
    print(f"# {data['machine']}; N = {n}, {data['pairs']} pairs in {cap} slots; "
          "XLA:CPU, YNNPACK fusions off (as the jax engine)")
    print("| case | µs per call |\n|---|---|")
    for name, us in times.items():
        print(f"| {name} | {us:.1f} |")
    print(f"per-component scatter equal to the bit: {same_scatter}; forces: {same_forces}")
    path = results_file(args, "jax_scatter.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    main()
