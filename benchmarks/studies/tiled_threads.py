"""One and two numba threads stepping a large jammed packing, in one process: the last stage's
step at N = 16 000 … 10⁶ without a jam of that size.

    python benchmarks/studies/tiled_threads.py [--k 2 3 4 8] [--blocks 20] [--seed 0]

A bidisperse N = 2 000 packing jammed at 10 Pa (the default protocol, ``--seed``) is tiled k³
times (its periodic box k times wider each way: a jammed packing of N = 2 000 k³), every centre
then moved by a Gaussian of 2e-3 ⟨R⟩ per axis, and relaxed at fixed volume by FIRE (numba
engine, α = 1, the time step of p̂ = 1e-3) with the lists and stepping of a jam's last stage:
contacts held, lists that last. Two engines in one process, on 1 and on 2 threads, start from
the same state and step it in blocks of ~40 000/k³ steps (at least 20), ``--blocks`` blocks
each, alternating, the order reversed every other block, so that the machine's state, which
moves within seconds on a shared VM, falls on both alike. Prints µs and ns per droplet-step
(medians over the blocks), the speed-up paired block by block (median and range), and whether
the two engines' positions agree to the bit, with the machine's ceiling for two threads
just before and after each N (``vcpu_pair.probe``, 10 rounds); writes benchmarks/results/<machine>/
tiled_threads.json (``--results``). A whole jam's speed-up (docs/performance.md §4, threads.py)
adds the quench, the list rebuilds and the machine's minutes-long slow windows.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
sys.path.insert(0, str(Path(__file__).resolve().parent))      # studies/
from machine import describe, results_file, results_option  # noqa: E402
from vcpu_pair import probe  # noqa: E402


def source(seed: int):
    """The jammed N = 2 000 packing that every k tiles."""
    import jamjax

    return jamjax.jam(jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": 2000, "state.pressure_Pa": 10.0, "run.seed": seed}), progress=False)


def tiled(p, seed: int, k: int):
    """Packing ``p`` tiled k³ times and perturbed (the noise drawn from ``seed``): fractional
    positions, radii, box."""
    import numpy as np

    s0 = np.mod(np.asarray(p.positions) / np.asarray(p.box), 1.0)
    cells = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
    s = ((s0[None] + cells[:, None]) / k).reshape(-1, 3)
    box = np.asarray(p.box) * k
    s = np.mod(s + np.random.default_rng(seed).normal(0.0, 2e-3 / box[0], s.shape), 1.0)
    return s, np.tile(np.asarray(p.radii), k**3), box


def measure(p, seed: int, k: int, blocks: int) -> dict:
    import numpy as np

    import jamjax
    import jamjax.backends.numba as nb
    from jamjax.minimize import Params
    from jamjax.protocols.schedule import dt_max
    from jamjax.protocols.setup import problem_of, setup

    s, radii, box = tiled(p, seed, k)
    n = s.shape[0]
    phi = float(np.sum(4 / 3 * np.pi * radii**3) / np.prod(box))
    scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": n,
                                                       "state.volume_fraction": phi})
    problem = problem_of(scene, setup(scene, 0))
    params = Params(np.zeros(1), np.ones(1), np.full(1, 1e-30), np.full(1, dt_max(1.0, 1e-3)),
                    np.full(1, 10**9), radii, np.zeros(1), np.ones(1))
    steps = max(20, 40000 // k**3)
    engines, states = {}, {}
    for t in (1, 2):
        engines[t] = nb.NumbaEngine(problem, threads=t)
        states[t] = engines[t].run(engines[t].start(s[None], box[None], radii, params), steps)
    us = {1: [], 2: []}
    for b in range(blocks):
        for t in ((1, 2) if b % 2 == 0 else (2, 1)):
            t0 = time.perf_counter()
            states[t] = engines[t].run(states[t], steps)
            us[t].append((time.perf_counter() - t0) / steps * 1e6)
    digest = {t: hashlib.sha1(np.ascontiguousarray(engines[t].positions(states[t])[0])
                              .tobytes()).hexdigest() for t in engines}
    ratio = np.array(us[1]) / np.array(us[2])
    return {"k": k, "n": n, "phi": phi, "steps_per_block": steps, "blocks": blocks,
            "us_per_step": {"1": us[1], "2": us[2]},
            "median_us": {"1": float(np.median(us[1])), "2": float(np.median(us[2]))},
            "ns_per_droplet_step": {"1": float(np.median(us[1])) / n * 1e3,
                                    "2": float(np.median(us[2])) / n * 1e3},
            "speedup_paired": {"median": float(np.median(ratio)), "min": float(ratio.min()),
                               "max": float(ratio.max())},
            "same_bits": digest[1] == digest[2]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 3, 4, 8])
    ap.add_argument("--blocks", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    results_option(ap, "tiled_threads.json")
    args = ap.parse_args(argv)
    args.results = results_file(args, "tiled_threads.json")
    rows = []
    print(f"# {describe('both cores')}; a jammed N = 2000 packing (10 Pa, seed {args.seed}) "
          "tiled k³, perturbed, FIRE at fixed volume; medians over blocks")
    print("| k | N | 1 thread, µs a step | ns per droplet-step | 2 threads | speed-up, paired "
          "[range] | same bits | the machine's ceiling, before / after |\n"
          "|---|---|---|---|---|---|---|---|")
    packing = source(args.seed)
    for k in args.k:
        before = probe(10)
        r = measure(packing, args.seed, k, args.blocks)
        after = probe(10)
        r["ceiling"] = [before["ceiling_median"], after["ceiling_median"]]
        r["probes"] = [before, after]
        rows.append(r)
        sp = r["speedup_paired"]
        print(f"| {k} | {r['n']} | {r['median_us']['1']:.0f} | {r['ns_per_droplet_step']['1']:.1f}"
              f" | {r['median_us']['2']:.0f} | {sp['median']:.2f} [{sp['min']:.2f}–{sp['max']:.2f}]"
              f" | {r['same_bits']} | {r['ceiling'][0]:.2f} / {r['ceiling'][1]:.2f} |", flush=True)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps({"machine": describe("both cores"), "seed": args.seed,
                                        "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
