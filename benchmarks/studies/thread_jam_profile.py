"""Where a whole jam's time goes on 1 and on K numba threads: FIRE's compiled steps, the list
upkeep between them, and the rest.

    python benchmarks/studies/thread_jam_profile.py [--n 32000] [--seed 1] [--threads 2]

Bidisperse N at 10 Pa, the default protocol to LAMMPS' criteria (``jamjax.jam(...,
force_tolerance=1e-10, pressure_tolerance=1e-5)``, benchmarks/jam_scaling.py's ``lammps``
criterion), on the numba engine, once on 1 thread and once on K, each in its own process pinned
to its cores (0, or 0 … K − 1) and profiled with cProfile (its cost: one Python call per
compiled call, ~2 500 at N = 32 000), compile excluded (a 10-step jam first). The compiled
calls are grouped: FIRE's steps (``fire_run``, ``fire_run_threaded``), the re-pruned lists
(``prune``, ``_prune_marks``, ``_prune_fill``, ``_pad``, ``threaded_work``'s ``_chunking`` and
``_crossing_by_j``, the margin's ``max_displacement``, the list copies), the outer cell list
(``cell_pairs``, ``cell_pairs_threaded``), the forces after a re-prune (``refresh``,
``refresh_threaded``) and the rest. Prints each group's seconds and
share and FIRE's time per step, and writes benchmarks/results/<machine>/thread_jam_profile.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, results_file, results_option  # noqa: E402

GROUPS = {"FIRE's steps": ("fire_run", "fire_run_threaded"),
          "re-pruned lists": ("prune", "_prune_marks", "_prune_fill", "_pad", "_chunking",
                              "_crossing_by_j", "max_displacement", "ascontiguousarray"),
          "outer cell list": ("cell_pairs", "cell_pairs_threaded"),
          "forces after a re-prune": ("refresh", "refresh_threaded")}


def child(n: int, seed: int, threads: int) -> None:
    import cProfile
    import os
    import pstats
    import time
    import warnings

    import jamjax

    os.sched_setaffinity(0, set(range(threads)))
    with warnings.catch_warnings():         # the 10-step jam that compiles: not converged
        warnings.simplefilter("ignore")
        jamjax.jam(jamjax.Scene.preset("bidisperse").updated(
            {"particles.n": 8000, "run.max_steps": 10, "run.threads": threads}), progress=False)
    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": n, "state.pressure_Pa": 10.0, "run.seed": seed, "run.threads": threads})
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    packing = jamjax.jam(scene, progress=False, force_tolerance=1e-10, pressure_tolerance=1e-5)
    prof.disable()
    wall = time.perf_counter() - t0
    groups = dict.fromkeys(GROUPS, 0.0)
    for (_, _, name), (_, _, tottime, _, _) in pstats.Stats(prof).stats.items():
        for group, names in GROUPS.items():    # a builtin: "<built-in method numpy.NAME>"
            if name in names or any(name == f"<built-in method numpy.{m}>" for m in names):
                groups[group] += tottime
    groups["the rest"] = wall - sum(groups.values())
    print(json.dumps(dict(threads=threads, wall_s=wall, steps=int(packing.steps),
                          converged=bool(packing.converged), groups_s=groups)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=32000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--child", type=int, metavar="THREADS")
    results_option(ap, "thread_jam_profile.json")
    args = ap.parse_args(argv)
    if args.child:
        child(args.n, args.seed, args.child)
        return 0
    args.results = results_file(args, "thread_jam_profile.json")
    runs = []
    for k in (1, args.threads):
        out = subprocess.run([sys.executable, __file__, "--child", str(k), "--n", str(args.n),
                              "--seed", str(args.seed)], stdout=subprocess.PIPE, text=True,
                             check=True)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"# {describe(f'{args.threads} cores')}; N = {args.n}, seed {args.seed}, 10 Pa, "
          f"LAMMPS' criteria; {runs[0]['steps']} steps")
    print("| part | " + " | ".join(f"{r['threads']} thread(s): s (share)" for r in runs)
          + " | 1 / K |\n|---|---|---|---|")
    for group in [*GROUPS, "the rest"]:
        cells = [f"{r['groups_s'][group]:.1f} ({r['groups_s'][group] / r['wall_s']:.1%})"
                 for r in runs]
        ratio = runs[0]["groups_s"][group] / max(runs[1]["groups_s"][group], 1e-9)
        print(f"| {group} | " + " | ".join(cells) + f" | {ratio:.2f} |")
    print(f"| whole jam | {runs[0]['wall_s']:.1f} | {runs[1]['wall_s']:.1f} | "
          f"{runs[0]['wall_s'] / runs[1]['wall_s']:.2f} |")
    for r in runs:
        print(f"FIRE on {r['threads']} thread(s): "
              f"{r['groups_s'][next(iter(GROUPS))] / r['steps'] * 1e6:.0f} us a step")
    args.results.write_text(json.dumps(dict(machine=describe(f"{args.threads} cores"), n=args.n,
                                            seed=args.seed, runs=runs), indent=1) + "\n")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
