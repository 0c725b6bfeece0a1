"""Time, peak memory and FIRE steps to jam a whole packing against N, stage by stage.

Issue 18, item 2. ``bidisperse`` packings (radii 1.05 / 0.95 µm) jammed by the default protocol
(pressure continuation from p̂ = 1e-2) on the numba engine, one core, each N in its own
subprocess (its peak resident memory, ``ru_maxrss``, is the whole process's: Python, JAX,
numba and the packing). Per N: wall time of ``jamjax.jam`` (compilation excluded by a warm-up
jam at N = 64 in the same process), steps per continuation stage, ns per droplet-step, and with
``--restarts`` a second, instrumented run that steps the engine one step per call and counts
FIRE's restarts (steps with F·v ≤ 0, after which the velocities are zeroed) per stage: does
the restart rate grow with N?

    python benchmarks/jam_scaling.py --n 2000 4000 8000 16000 --pressure-pa 10 --restarts
    python benchmarks/jam_scaling.py --replot

Writes benchmarks/results/jam_scaling.json (merged by (N, Π, seed) with earlier runs) and
docs/figures/jam_scaling.png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from machine import describe, save_figure

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "jam_scaling.json"
FIGURE = ROOT / "docs" / "figures" / "jam_scaling.png"


def _scene(n, pressure_pa, seed):
    from jamjax.io.scene import load_scene
    return load_scene("bidisperse", overrides={"particles.n": n, "state.pressure_Pa": pressure_pa,
                                               "run.seed": seed, "run.backend": "numba",
                                               "run.max_steps": 5_000_000})


def _restarts(n, pressure_pa, seed):
    """Steps and FIRE restarts per stage, the engine stepped one step per call."""
    from jamjax.backends import kernels as K
    from jamjax.protocols import schedule as sch
    from jamjax.protocols.driver import _stage_params
    from jamjax.protocols.jam import batch_radii
    from jamjax.protocols.setup import engine_of, problem_of, setup
    scene = _scene(n, pressure_pa, seed)
    st = setup(scene)
    engine = engine_of(scene, problem_of(scene, st), "numba")
    schedule = sch.schedule_of(scene, st.units.reduced_pressure(pressure_pa))
    radii = batch_radii([st])
    s, box, state, out = st.s0[None], st.box0[None], None, []
    for k in range(len(schedule.stages)):
        params = _stage_params([schedule], k, np.array([schedule.max_steps]), radii)
        state = (engine.start(s, box, radii, params) if state is None
                 else engine.restage(state, params))
        restarts = 0
        while True:
            state = engine.run(state, 1)
            rep = state[0]
            restarts += int(rep.st[K.S_NPOS] == 0)
            if rep.st[K.S_STATUS] != 0:
                break
        out.append(dict(pressure_reduced=schedule.stages[k][0], steps=int(rep.st[K.S_STEP]),
                        restarts=restarts))
        s, box = engine.positions(state)
    return out


def child(n, pressure_pa, seed, restarts):
    import resource

    import jamjax
    jamjax.jam(_scene(64, pressure_pa, seed), progress=False)      # compile
    t0 = time.perf_counter()
    p = jamjax.jam(_scene(n, pressure_pa, seed), progress=False)
    wall = time.perf_counter() - t0
    row = dict(n=n, pressure_Pa=pressure_pa, p_hat=p.pressure_target, seed=seed,
               steps=p.steps, wall_s=wall, converged=p.converged,
               stages=[dict(pressure_reduced=h["pressure_reduced"], steps=h["steps"])
                       for h in p.history],
               ns_per_droplet_step=1e9 * wall / (p.steps * n),
               peak_rss_MiB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    if restarts:
        row["restart_stages"] = _restarts(n, pressure_pa, seed)
    print(json.dumps(row))


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for p_pa in sorted({r["pressure_Pa"] for r in rows}):
        sub = sorted((r for r in rows if r["pressure_Pa"] == p_pa), key=lambda r: r["n"])
        n = np.array([r["n"] for r in sub])
        lab = f"p̂ = {sub[0]['p_hat']:.1e}"
        axes[0].loglog(n, [r["wall_s"] for r in sub], "o-", label=lab)
        axes[1].loglog(n, [r["steps"] for r in sub], "o-", label=f"{lab}: all stages")
        first = [r["stages"][0]["steps"] for r in sub]
        axes[1].loglog(n, first, "s--", label=f"{lab}: first stage (p̂ = 1e-2)")
        if all("restart_stages" in r for r in sub):
            rate = [sum(s["restarts"] for s in r["restart_stages"])
                    / sum(s["steps"] for s in r["restart_stages"]) for r in sub]
            axes[2].semilogx(n, rate, "o-", label=lab)
        if len(n) > 1:
            slope = np.polyfit(np.log(n), np.log([r["wall_s"] for r in sub]), 1)[0]
            axes[0].text(n[0], sub[0]["wall_s"] * 3, f"~N^{slope:.2f}")
    axes[0].set(xlabel="N", ylabel="time to jam (s)", title="time to the jammed state")
    axes[1].set(xlabel="N", ylabel="FIRE steps", title="steps per jam")
    axes[2].set(xlabel="N", ylabel="FIRE restarts per step", title="restart rate", ylim=(0, None))
    for ax in axes:
        ax.legend(fontsize=8)
    save_figure(fig, FIGURE, rows[0]["machine"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2000, 4000, 8000, 16000])
    ap.add_argument("--pressure-pa", type=float, nargs="+", default=[10.0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--restarts", action="store_true")
    ap.add_argument("--core", type=int, default=0, help="the core the subprocesses run on")
    ap.add_argument("--replot", action="store_true")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(int(args.child[0]), float(args.child[1]), args.seed, args.restarts)
    rows = json.loads(RESULTS.read_text())["runs"] if RESULTS.exists() else []
    if not args.replot:
        for p_pa in args.pressure_pa:
            for n in args.n:
                cmd = [sys.executable, __file__, "--child", str(n), str(p_pa), "--seed",
                       str(args.seed)] + (["--restarts"] if args.restarts else [])
                if sys.platform.startswith("linux"):
                    cmd = ["taskset", "-c", str(args.core)] + cmd
                out = subprocess.run(cmd, capture_output=True, text=True, check=True)
                row = json.loads(out.stdout.strip().splitlines()[-1])
                row["machine"] = describe("one core")
                rows = [r for r in rows if (r["n"], r["pressure_Pa"], r["seed"])
                        != (n, p_pa, args.seed)] + [row]
                print(f"N = {n:7d}  p̂ = {row['p_hat']:.2e}: {row['steps']:8d} steps "
                      f"{[s['steps'] for s in row['stages']]}  {row['wall_s']:8.1f} s  "
                      f"{row['ns_per_droplet_step']:5.1f} ns/droplet-step  "
                      f"{row['peak_rss_MiB']:6.0f} MiB", flush=True)
                if "restart_stages" in row:
                    print("          restarts per stage:",
                          [(s["steps"], s["restarts"]) for s in row["restart_stages"]])
                RESULTS.write_text(json.dumps(dict(runs=rows), indent=1))
    plot(rows)


if __name__ == "__main__":
    main()
