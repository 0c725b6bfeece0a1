"""One packing on several cores: jamjax's run.threads against one thread, LAMMPS' MPI ranks
against one, on the same packings.

Bidisperse packings at ``--pressure-pa`` (default 10 Pa, p̂ = 1.02e-3) by the default protocol
on the numba engine; per N and seed, in one run, jamjax on 1 and on K threads (``run.threads``;
benchmarks/jam_scaling.py's child subprocess, compile excluded, pinned to cores --core … --core
+ K − 1) in an order that alternates from seed to seed, and the two packings checked to be the
same to the bit (steps and the SHA-1 of the final positions); with ``--lammps``, LAMMPS'
fixed-pressure reference (the secant loop on φ around fixed-volume CG, jam_scaling.py's LAMMPS
leg) from the same random start on 1 rank and on K (``mpirun -np K``, the ``lammps[mpi]``
wheel's MPICH), alternated the same way. ``--criterion lammps`` holds jamjax to LAMMPS' criteria
(jam_scaling.py's module docstring states both in one unit). Thread speed-ups need the K cores
idle: on a shared machine, quote medians over seeds of runs made while nothing else ran.

    python benchmarks/threads.py --n 8000 32000 --seeds 0 1 --threads 2 --lammps
    python benchmarks/threads.py --n 100000 --seeds 0 --threads 2 --progress
    python benchmarks/threads.py --table          # or --replot

Writes benchmarks/results/<machine>/threads.json (merged by (N, Π, seed, K, criterion)) and
docs/figures/threads.png: time to jam against N (jamjax on 1 and K threads, LAMMPS on 1 and K
ranks) and the speed-ups.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import jam_scaling as js  # noqa: E402
from machine import (FIGURES, describe, merge_row, n_ticks, results_file,  # noqa: E402
                     results_option, save_figure)

FIGURE = FIGURES / "threads.png"


def _key(r):
    return (r["n"], r["pressure_Pa"], r["seed"], r["threads"], r["criterion"])


def case(args, n, seed):
    """jamjax on 1 and K threads (and LAMMPS on 1 and K ranks), alternating with the seed."""
    run = argparse.Namespace(seed=seed, core=args.core, progress=args.progress)
    order = (1, args.threads) if seed % 2 == 0 else (args.threads, 1)
    jams, lammps = {}, {}
    for k in order:
        jams[k] = js._run_child(run, n, args.pressure_pa, [], threads=k, criterion=args.criterion)
        print(f"N = {n:7d} seed {seed}: jamjax on {k} thread(s) {jams[k]['steps']} steps, "
              f"{jams[k]['wall_s']:.1f} s", flush=True)
    if args.lammps:
        for k in order:
            lammps[k] = js.lammps_leg(n, args.pressure_pa, seed, args.core, args.lammps_time_cap,
                                      ranks=k)
            print(f"N = {n:7d} seed {seed}: LAMMPS on {k} rank(s) {lammps[k].get('evaluations')} "
                  f"evaluations, {lammps[k].get('wall_s') or float('nan'):.1f} s, criteria met "
                  f"{lammps[k].get('criteria_met')}" + (f" ({lammps[k]['error']})"
                                                         if lammps[k].get("error") else ""),
                  flush=True)
    one, many = jams[1], jams[args.threads]
    row = dict(n=n, pressure_Pa=args.pressure_pa, p_hat=one["p_hat"], seed=seed,
               threads=args.threads, criterion=args.criterion, order=list(order),
               machine=describe(f"{args.threads} cores from core {args.core}"),
               jamjax={str(k): v for k, v in jams.items()},
               same_packing=bool(one["steps"] == many["steps"]
                                 and one["positions_sha1"] == many["positions_sha1"]),
               speedup=one["wall_s"] / many["wall_s"])
    if lammps:
        row["lammps"] = {str(k): v for k, v in lammps.items()}
        ok = all(v.get("criteria_met") for v in lammps.values())
        if ok:
            row["lammps_speedup"] = lammps[1]["wall_s"] / lammps[args.threads]["wall_s"]
            row["jamjax_over_lammps"] = many["wall_s"] / lammps[args.threads]["wall_s"]
            row["jamjax_over_lammps_serial"] = one["wall_s"] / lammps[1]["wall_s"]
    print(f"N = {n:7d} seed {seed}: {args.threads} threads / 1: {row['speedup']:.2f}x, the same "
          f"packing: {row['same_packing']}" + (f"; LAMMPS {args.threads} ranks / 1: "
                                               f"{row['lammps_speedup']:.2f}x; jamjax / LAMMPS on "
                                               f"{args.threads}: {row['jamjax_over_lammps']:.2f}"
                                               if "lammps_speedup" in row else ""), flush=True)
    return row


def table(rows) -> None:
    print("\n| N | Π (Pa) | criterion | K | seeds | jamjax 1 thread s | K threads s | speed-up "
          "(paired median) | same packing | LAMMPS 1 rank s | K ranks s | LAMMPS speed-up | "
          "jamjax K / LAMMPS K |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    groups = sorted({(r["n"], r["pressure_Pa"], r["criterion"], r["threads"]) for r in rows})
    for g in groups:
        rs = [r for r in rows if (r["n"], r["pressure_Pa"], r["criterion"], r["threads"]) == g]
        k = str(g[3])
        med = lambda xs: f"{np.median(xs):.1f}" if xs else "—"  # noqa: E731
        ratio = lambda xs: f"{np.median(xs):.2f}" if xs else "—"  # noqa: E731
        lam = [r for r in rs if "lammps_speedup" in r]
        print(f"| {g[0]:,} | {g[1]:g} | {g[2]} | {g[3]} | {len(rs)} | "
              f"{med([r['jamjax']['1']['wall_s'] for r in rs])} | "
              f"{med([r['jamjax'][k]['wall_s'] for r in rs])} | "
              f"{ratio([r['speedup'] for r in rs])} | "
              f"{sum(r['same_packing'] for r in rs)}/{len(rs)} | "
              f"{med([r['lammps']['1']['wall_s'] for r in lam])} | "
              f"{med([r['lammps'][k]['wall_s'] for r in lam])} | "
              f"{ratio([r['lammps_speedup'] for r in lam])} | "
              f"{ratio([r['jamjax_over_lammps'] for r in lam])} |")


def plot(rows, figure) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.4))
    for (p_pa, crit, k) in sorted({(r["pressure_Pa"], r["criterion"], r["threads"]) for r in rows}):
        rs = [r for r in rows if (r["pressure_Pa"], r["criterion"], r["threads"]) == (p_pa, crit, k)]
        ns = sorted({r["n"] for r in rs})
        tag = f"p̂ = {rs[0]['p_hat']:.0e}" + ("" if crit == "jamjax" else ", LAMMPS' criterion")
        med = lambda f, sub: [np.median([f(r) for r in sub if r["n"] == n]) for n in ns]  # noqa: E731
        lam = [r for r in rs if "lammps_speedup" in r]
        for label, style, f, sub in (
                (f"jamjax, 1 thread", "o-", lambda r: r["jamjax"]["1"]["wall_s"], rs),
                (f"jamjax, {k} threads", "o--", lambda r: r["jamjax"][str(k)]["wall_s"], rs),
                (f"LAMMPS, 1 rank", "s-", lambda r: r["lammps"]["1"]["wall_s"], lam),
                (f"LAMMPS, {k} ranks", "s--", lambda r: r["lammps"][str(k)]["wall_s"], lam)):
            if sub:
                m = sorted({r["n"] for r in sub})
                ax0.plot(m, [np.median([f(r) for r in sub if r["n"] == n]) for n in m], style,
                         label=f"{label}, {tag}")
        ax1.plot(ns, med(lambda r: r["speedup"], rs), "o-", label=f"jamjax {k} threads / 1, {tag}")
        if lam:
            m = sorted({r["n"] for r in lam})
            ax1.plot(m, [np.median([r["lammps_speedup"] for r in lam if r["n"] == n]) for n in m],
                     "s--", label=f"LAMMPS {k} ranks / 1, {tag}")
            ax1.plot(m, [np.median([1.0 / r["jamjax_over_lammps"] for r in lam if r["n"] == n])
                         for n in m], "d:", label=f"LAMMPS {k} ranks / jamjax {k} threads (time)")
    ax0.set(xscale="log", yscale="log", xlabel="N", ylabel="time to jam (s)",
            title="time to jam (medians over seeds)")
    ax1.set(xscale="log", xlabel="N", ylabel="speed-up (time ratio)", ylim=(0, None),
            title="speed-ups (medians over seeds)")
    ax1.axhline(1.0, color="0.6", lw=0.8)
    n_ticks([ax0, ax1], [r["n"] for r in rows], 7)
    for ax in (ax0, ax1):
        ax.legend(fontsize=7)
    save_figure(fig, figure, "; ".join(sorted({r["machine"] for r in rows})))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[8000, 32000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--pressure-pa", type=float, default=10.0)
    ap.add_argument("--threads", type=int, default=2, help="K: jamjax's threads, LAMMPS' ranks")
    ap.add_argument("--criterion", choices=js.CRITERIA, default="jamjax")
    ap.add_argument("--core", type=int, default=0, help="the first of the K cores")
    ap.add_argument("--lammps", action="store_true", help="also LAMMPS on 1 and K ranks")
    ap.add_argument("--lammps-time-cap", type=float, default=3600.0)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--table", action="store_true", help="print the JSON's table and exit")
    ap.add_argument("--replot", action="store_true", help="redraw the figure from the JSON")
    results_option(ap, "threads.json")
    args = ap.parse_args()
    results = results_file(args, "threads.json", read=args.table or args.replot)
    if not (args.table or args.replot):
        for n in args.n:
            for seed in args.seeds:
                merge_row(results, case(args, n, seed), _key)
    rows = json.loads(results.read_text())["runs"]
    table(rows)
    if not args.table:
        plot(rows, FIGURE if args.results is None else args.results.with_suffix(".png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
