"""Ensembles: packings per second for an ensemble (``jamjax.ensemble``: one batch; on CPU the
numba backend, its replicas one after another; the jax backend stepping them one after another
inside its compiled loop, ``batching = "map"``, or vmapped) against a Python loop over the same
seeds, and two cores — two processes, one core each (half the seeds each, and a pool taking
chunks of seeds as processes free up, as ``jamjax sweep --workers 2`` does), and one process
with two numba threads (``ensemble(..., devices=2)``) — against one.

Cases: bidisperse N = 256 × 64 replicas and N = 2000 × 8, at Π = 100 Pa (p̂ ≈ 0.01: one FIRE
stage, so replicas differ only by their seeds). Compilation is excluded: every timed call is
preceded by an identical untimed one.

    python benchmarks/ensembles.py            # ~20 min on the 2-core CI machine
    python benchmarks/ensembles.py --quick    # N = 256 x 16, N = 2000 x 2

Writes benchmarks/results/<machine>/ensembles.json.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import time
from pathlib import Path

from machine import describe, pin_to_core, results_file, results_option

ROOT = Path(__file__).resolve().parents[1]
PRESSURE = 100.0


def _pin(core):
    pin_to_core(core)


def _scene(n):
    import jamjax

    return jamjax.Scene.preset("bidisperse").updated({"particles.n": n, "state.pressure_Pa": PRESSURE})


def _ensemble_seconds(n, seeds, core=0, queue=None, pin=True, **options):
    if pin:
        _pin(core)
    import jamjax

    scene = _scene(n)
    jamjax.ensemble(scene, seeds, progress=False, **options)
    t0 = time.perf_counter()
    ens = jamjax.ensemble(scene, seeds, progress=False, **options)
    t = time.perf_counter() - t0
    if queue is not None:
        queue.put((t, int(ens.converged.sum())))
    return t, int(ens.converged.sum())


def _loop_seconds(n, seeds, core=0, queue=None):
    _pin(core)
    import jamjax

    scene = _scene(n)
    jamjax.jam(scene, seeds[0], progress=False)
    t0 = time.perf_counter()
    ok = sum(jamjax.jam(scene, s, progress=False).converged for s in seeds)
    t = time.perf_counter() - t0
    if queue is not None:
        queue.put((t, ok))
    return t, ok


def _devices_seconds(n, seeds, devices):
    """One process on all cores with ``devices`` XLA host devices, the jax backend's replica
    axis split over them (jamjax.ensemble(..., devices=k)); a warm-up call first."""
    code = (f"import time, jamjax\n"
            f"sc = jamjax.Scene.preset('bidisperse').updated({{'particles.n': {n}, "
            f"'state.pressure_Pa': {PRESSURE}, 'run.backend': 'jax'}})\n"
            f"jamjax.ensemble(sc, {list(seeds)}, progress=False, devices={devices})\n"
            f"t = time.perf_counter(); e = jamjax.ensemble(sc, {list(seeds)}, progress=False, "
            f"devices={devices})\n"
            f"print(time.perf_counter() - t, int(e.converged.sum()))\n")
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    t, ok = out.stdout.split()[-2:]
    return float(t), int(ok)


def _pool_worker(n, core, warm, tasks, results, barrier):
    """One worker of ``_pool_seconds``: compile on ``warm`` seeds, wait for the others, then take
    chunks of seeds from ``tasks`` until a None."""
    _pin(core)
    import jamjax

    scene = _scene(n)
    jamjax.ensemble(scene, warm, progress=False)
    barrier.wait()
    t0, ok = time.perf_counter(), 0
    while (chunk := tasks.get()) is not None:
        ok += int(jamjax.ensemble(scene, chunk, progress=False).converged.sum())
    results.put((t0, time.perf_counter(), ok))


def _pool_seconds(n, seeds, cores, chunk):
    """The seeds in chunks of ``chunk`` handed to ``cores`` processes (one core each) as they
    become free — what ``jamjax sweep --workers`` does with its batches (a process pool); wall
    time from the common start to the last finish (CLOCK_MONOTONIC is system-wide)."""
    ctx = mp.get_context("spawn")
    tasks, results, barrier = ctx.Queue(), ctx.Queue(), ctx.Barrier(cores)
    for k in range(0, len(seeds), chunk):
        tasks.put(seeds[k:k + chunk])
    for _ in range(cores):
        tasks.put(None)
    procs = [ctx.Process(target=_pool_worker, args=(n, c, seeds[:chunk], tasks, results, barrier))
             for c in range(cores)]
    for p in procs:
        p.start()
    out = [results.get() for _ in procs]
    for p in procs:
        p.join()
    return max(o[1] for o in out) - min(o[0] for o in out), sum(o[2] for o in out)


def _in_processes(fn, n, seeds, cores, **kw):
    """Split the seeds over processes pinned to different cores; wall time of the whole."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    parts = [seeds[k::cores] for k in range(cores)]
    procs = [ctx.Process(target=fn, args=(n, part, k, q), kwargs=kw) for k, part in enumerate(parts)]
    t0 = time.perf_counter()
    for p in procs:
        p.start()
    results = [q.get() for _ in procs]
    for p in procs:
        p.join()
    # each process times itself after its own warm-up; the slower one sets the pace
    return (max(r[0] for r in results), sum(r[1] for r in results), time.perf_counter() - t0,
            sorted(r[0] for r in results))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--devices-only", action="store_true",
                    help="measure only the two-host-device split, merged into the existing JSON")
    ap.add_argument("--only", type=int, default=None,
                    help="re-measure only the case with this N, merged into the existing JSON")
    results_option(ap, "ensembles.json")
    args = ap.parse_args()
    cases = [(256, 16), (2000, 2)] if args.quick else [(256, 64), (2000, 8)]
    if args.only is not None:
        cases = [c for c in cases if c[0] == args.only]
    machine = describe()
    print(f"# machine: {machine}; bidisperse at {PRESSURE:g} Pa; compile excluded")
    path = results_file(args, "ensembles_quick.json" if args.quick else "ensembles.json")
    if args.devices_only:
        data = json.loads(path.read_text())
        for row in data["rows"]:
            t_dev, ok_d = _devices_seconds(row["n"], list(range(row["replicas"])), 2)
            row.update(two_devices_s=t_dev, two_devices_over_one=row["ensemble_s"] / t_dev,
                       two_devices_converged=ok_d)
            print(f"N = {row['n']:>5} x {row['replicas']:>3}: two XLA host devices (one process, "
                  f"replica axis split) {row['replicas'] / t_dev:.3f} packings/s "
                  f"({row['two_devices_over_one']:.2f} x the one-core ensemble); converged {ok_d}",
                  flush=True)
        path.write_text(json.dumps(data, indent=1) + "\n")
        return
    rows = []
    for n, b in cases:
        seeds = list(range(b))
        t_ens, ok_e = _in_processes(_ensemble_seconds, n, seeds, 1)[:2]
        t_map, ok_m = _in_processes(_ensemble_seconds, n, seeds, 1, backend="jax")[:2]
        t_vmap, ok_v = _in_processes(_ensemble_seconds, n, seeds, 1, backend="jax",
                                     batching="vmap")[:2]
        t_loop, ok_l = _in_processes(_loop_seconds, n, seeds, 1)[:2]
        t_two, ok_2, _, t_each = _in_processes(_ensemble_seconds, n, seeds, 2)
        t_thr, ok_t = _in_processes(_ensemble_seconds, n, seeds, 1, pin=False, devices=2)[:2]
        chunk = max(1, b // 8)
        t_pool, ok_p = _pool_seconds(n, seeds, 2, chunk)
        row = {"n": n, "replicas": b, "ensemble_s": t_ens, "jax_map_s": t_map,
               "jax_vmap_s": t_vmap, "loop_s": t_loop, "two_cores_s": t_two,
               "two_cores_each_s": t_each, "two_threads_s": t_thr,
               "ensemble_over_loop": t_loop / t_ens, "two_over_one": t_ens / t_two,
               "two_threads_over_one": t_ens / t_thr, "two_pool_s": t_pool, "pool_chunk": chunk,
               "two_pool_over_one": t_ens / t_pool,
               "converged": [ok_e, ok_m, ok_v, ok_l, ok_2, ok_t, ok_p]}
        rows.append(row)
        print(f"N = {n:>5} x {b:>3}: ensemble {b / t_ens:.3f} packings/s (numba), jax backend "
              f"map {b / t_map:.3f}/s, vmap {b / t_vmap:.3f}/s, loop of jams {b / t_loop:.3f}/s "
              f"(ensemble/loop = {row['ensemble_over_loop']:.2f}); two cores: two processes, "
              f"half the replicas each, {b / t_two:.3f}/s ({row['two_over_one']:.2f} x one core; "
              f"the processes took {t_each[0]:.2f} and {t_each[1]:.2f} s), one process with two "
              f"numba threads {b / t_thr:.3f}/s ({row['two_threads_over_one']:.2f} x), two "
              f"processes taking chunks of {chunk} seeds as they free up (jamjax sweep "
              f"--workers 2) {b / t_pool:.3f}/s ({row['two_pool_over_one']:.2f} x); "
              f"converged {ok_e}/{ok_m}/{ok_v}/{ok_l}/{ok_2}/{ok_t}/{ok_p} of {b}", flush=True)
    if args.only is not None and path.exists():
        old = json.loads(path.read_text())
        rows = [r for r in old["rows"] if r["n"] != args.only] + rows
        rows.sort(key=lambda r: r["n"])
    path.write_text(json.dumps({"machine": machine, "pressure_Pa": PRESSURE, "rows": rows},
                               indent=1) + "\n")


if __name__ == "__main__":
    main()
