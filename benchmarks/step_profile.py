"""Time per FIRE step of the two engines, steady state: the jax backend against the numba one.

    python benchmarks/step_profile.py [--n 2000] [--rounds 5] [--steps 2000] [--core 0]

The bidisperse preset at fixed volume φ = 0.66 is relaxed for 6 000 FIRE steps from its seed-0
random start (numba engine); from that state each variant runs ``--steps`` more steps
(``Engine.run``: the whole compiled loop, lists re-pruned where the margin says so, which is
rare this close to a minimum), ``--rounds`` times interleaved, compile excluded (every variant
runs once before it is timed), median over rounds. Variants: each engine with α = 1 (Princen,
the fast path without the power) and α = 1.5; the jax engine with XLA's default compiler
options (YNNPACK's fusions on: jamjax turns them off for its loop); batches of 4 copies of the replica (time per
replica-step): numba (one after another), jax ``map`` (the CPU default) and ``vmap`` (what an
accelerator runs). One process, pinned to one core (``--core``; both engines single-threaded
then); JAX's default device. Prints a table (ms per step, and each over numba α = 1) and
writes benchmarks/results/<machine>/step_profile.json and docs/figures/step_profile.png.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from machine import results_file, results_option, results_path  # noqa: E402

RESULTS = results_path("step_profile.json")     # main() sets it from --results
FIGURE = ROOT / "docs" / "figures" / "step_profile.png"


def machine_text() -> str:
    from machine import describe

    return f"{describe()}, {platform.system()}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--replot", action="store_true")
    results_option(ap, "step_profile.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "step_profile.json", read=args.replot)
    if args.replot:
        plot(json.loads(RESULTS.read_text()))
        return
    from machine import pin_to_core

    pin_to_core(args.core)                 # before JAX starts: one core, one thread
    import jax

    import jamjax
    from jamjax.backends.jax import JaxEngine
    from jamjax.backends.numba import NumbaEngine
    from jamjax.minimize import Params
    from jamjax.protocols.schedule import dt_max
    from jamjax.protocols.setup import problem_of, setup

    scene = jamjax.Scene.preset("bidisperse").updated(
        {"particles.n": args.n, "state.volume_fraction": 0.66})
    st = setup(scene, 0)
    problem = problem_of(scene, st)

    def params(B, alpha):
        return Params(np.zeros(B), np.full(B, alpha), np.full(B, 1e-30),
                      np.full(B, dt_max(alpha, 1e-2)), np.full(B, 10**9), st.radii,
                      np.zeros(B), np.ones(B))

    warm = NumbaEngine(problem)
    state = warm.run(warm.start(st.s0[None], st.box0[None], st.radii, params(1, 1.0)), 6000)
    s0, box0 = warm.positions(state)
    variants = {
        "numba α=1": (NumbaEngine(problem), 1, 1.0),
        "numba α=1.5": (NumbaEngine(problem), 1, 1.5),
        "jax α=1": (JaxEngine(problem), 1, 1.0),
        "jax α=1.5": (JaxEngine(problem), 1, 1.5),
        "jax α=1, XLA defaults": (JaxEngine(problem, compiler_options=()), 1, 1.0),
        "numba B=4": (NumbaEngine(problem), 4, 1.0),
        "jax B=4 map": (JaxEngine(problem, batching="map"), 4, 1.0),
        "jax B=4 vmap": (JaxEngine(problem, batching="vmap"), 4, 1.0),
    }
    starts = {}
    for name, (engine, B, alpha) in variants.items():
        p = params(B, alpha)
        state = engine.start(np.repeat(s0, B, 0), np.repeat(box0, B, 0), st.radii, p)
        engine.run(state, args.steps)               # compile (jax) / load (numba)
        starts[name] = (engine, p, B)
    times = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, (engine, p, B) in starts.items():
            state = engine.start(np.repeat(s0, B, 0), np.repeat(box0, B, 0), st.radii, p)
            t0 = time.perf_counter()
            state = engine.run(state, args.steps)
            engine.report(state)                    # waits for the device
            times[name].append((time.perf_counter() - t0) / (args.steps * B) * 1e3)
    ref = statistics.median(times["numba α=1"])
    rows = [{"variant": name, "ms_per_step": statistics.median(t), "all": t,
             "over_numba": statistics.median(t) / ref} for name, t in times.items()]
    data = {"machine": machine_text(), "device": str(jax.devices()[0]), "n": args.n,
            "steps": args.steps, "rounds": args.rounds, "phi": 0.66, "rows": rows,
            "versions": {"jax": jax.__version__, "jamjax": jamjax.__version__}}
    print(f"# {data['machine']}, {data['device']}, one core; N = {args.n}, φ = 0.66, "
          f"{args.steps} steps x {args.rounds} rounds (median)")
    print("| variant | ms per (replica-)step | / numba α=1 |\n|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['ms_per_step']:.4f} | {r['over_numba']:.2f} |")
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")
    plot(data)


def plot(data):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = data["rows"]
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    names = [r["variant"] for r in rows]
    colours = ["#3182bd" if n.startswith("numba") else "#e6550d" for n in names]
    ax.barh(names, [r["ms_per_step"] for r in rows], color=colours)
    for k, r in enumerate(rows):
        ax.text(r["ms_per_step"], k, f" {r['ms_per_step']:.3f} ({r['over_numba']:.2f}x)",
                va="center", fontsize=9)
    ax.invert_yaxis()
    ax.set_xlabel("ms per FIRE step (per replica-step for batches)")
    ax.set_title(f"N = {data['n']}, φ = {data['phi']}, steady state; {data['machine']}",
                 fontsize=9)
    ax.set_xlim(0, 1.3 * max(r["ms_per_step"] for r in rows))
    fig.savefig(FIGURE, dpi=130)


if __name__ == "__main__":
    main()
