"""Where a jam's force evaluations go, and whether a minimiser that uses curvature saves them.

Candidates: a stage after FIRE that uses curvature near the minimum (L-BFGS, or Newton with
Hessian-vector products), a better continuation schedule, or FIRE's constants. The system is the LAMMPS comparison's: N = 2000 bidisperse
(``bidisperse`` preset), P* = 1e-4 (``state.pressure_Pa = 0.7697``, p̂ = 7.85e-5),
``run.tolerance = 5e-7``, numba engine, one core.

Part A, schedules and constants: the default protocol (pressure continuation from p̂ = 1e-2, a
factor ≤ 10 per stage, intermediate stages to 1e-3) against variants, each from the same random
starts (seeds 0–7): stage factor 100 or 3, intermediate tolerance 1e-2 or 3e-4, FIRE's
n_delay 5 (Bitzek's), the box mass ×10 or ×0.1, dt_max ×1.5. Built with the driver's public
pieces (``Schedule``, ``Problem``, ``minimise``), not by patching the package. Steps are
deterministic for a seed (the machine's load changes only the wall times).

Part B, curvature after FIRE: FIRE's default protocol run to 1e-3 at the target pressure (its
contact network found); from that state, (i) FIRE on to 5e-7 with its residual every 100 steps,
(ii) L-BFGS on the enthalpy H = U + Π V in FIRE's own mass-weighted coordinates (positions and
M ln L; scipy's L-BFGS-B, memory 10, the numba engine's forces; one evaluation = one force
pass), (iii) trust-region Newton–CG (scipy ``trust-ncg``) with exact Hessian-vector products
(``jax.jvp`` of ∇H, ``jamjax.physics.pairs.energy``; each costs about two force passes). The
pair list is fixed (cutoff R_i + R_j + 0.4), which the small motions of this stage allow.

    python benchmarks/studies/minimiser_stages.py               # ~15 min on one core
    python benchmarks/studies/minimiser_stages.py --seeds 0 1   # fewer seeds
    python benchmarks/studies/minimiser_stages.py --replot

Writes benchmarks/results/<machine>/minimiser_stages.json (``--results``) and
docs/figures/minimiser_stages.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import (FIGURES, describe, pin_to_core, results_file, results_option,  # noqa: E402
                     save_figure)

FIGURE = FIGURES / "minimiser_stages.png"
PRESSURE_PA = 0.7697
TOL = 5e-7
CAP = 300_000

# label, stage factor, intermediate tolerance, FIRE constants, box-mass factor, dt factor, seeds
VARIANTS = [
    ("default (factor 10, stages to 1e-3)", 10.0, 1e-3, {}, 1.0, 1.0, None),
    ("stage factor 100", 100.0, 1e-3, {}, 1.0, 1.0, None),
    ("stage factor 3", 3.0, 1e-3, {}, 1.0, 1.0, None),
    ("stages to 1e-2", 10.0, 1e-2, {}, 1.0, 1.0, None),
    ("stages to 3e-4", 10.0, 3e-4, {}, 1.0, 1.0, None),
    ("FIRE n_delay 5", 10.0, 1e-3, {"n_delay": 5}, 1.0, 1.0, None),
    ("box mass x10", 10.0, 1e-3, {}, 10.0, 1.0, None),
    ("box mass x0.1", 10.0, 1e-3, {}, 0.1, 1.0, 2),
    ("dt_max x1.5", 10.0, 1e-3, {}, 1.0, 1.5, 2),
]


def _scene(seed, n=2000, pressure_pa=PRESSURE_PA, tol=TOL):
    from jamjax.scene import load_scene
    return load_scene("bidisperse", overrides={"state.pressure_Pa": pressure_pa,
                                               "run.tolerance": tol, "run.seed": seed,
                                               "particles.n": n, "run.backend": "numba"})


def _stages(p_hat, factor, stage_tol, tol):
    k = math.ceil(math.log(1e-2 / p_hat) / math.log(factor) - 1e-9)
    ps = np.geomspace(1e-2, p_hat, k + 1)
    return tuple((float(p), stage_tol) for p in ps[:-1]) + ((p_hat, tol),)


def _jam(seed, factor, stage_tol, fire, box_factor, dt_factor, tol=TOL, cap=CAP, *, n=2000,
         pressure_pa=PRESSURE_PA):
    """One packing with the given schedule and constants; (BatchResult, wall s, setup)."""
    from jamjax.protocols import schedule as sch
    from jamjax.protocols.driver import Schedule, minimise
    from jamjax.protocols.jam import batch_radii
    from jamjax.protocols.setup import dtype_of, engine_of, problem_of, setup
    scene = _scene(seed, n, pressure_pa, tol)
    st = setup(scene)
    problem = problem_of(scene, st)
    problem = dataclasses.replace(problem, fire=problem.fire._replace(**fire),
                                  box_mass=problem.box_mass * box_factor)
    p_hat = st.units.reduced_pressure(pressure_pa)
    stages = _stages(p_hat, factor, stage_tol, tol)
    dt = tuple(dt_factor * sch.dt_max(1.0, p) for p, _ in stages)
    schedule = Schedule(stages, 1.0, cap, dt)
    engine = engine_of(scene, problem, "numba")
    t0 = time.perf_counter()
    r = minimise(engine, [schedule], st.s0[None], st.box0[None], batch_radii([st]),
                 dtype_of(scene), label="bench", progress=False)
    return r, time.perf_counter() - t0, st


def part_a(seeds):
    out = []
    for label, factor, stol, fire, bm, dtf, n_seeds in VARIANTS:
        rows = []
        for seed in seeds[:n_seeds] if n_seeds else seeds:
            r, wall, _ = _jam(seed, factor, stol, fire, bm, dtf)
            rows.append(dict(seed=seed, steps=int(r.steps[0]), wall_s=wall,
                             status=r.history[0][-1]["status"],
                             stages=[h["steps"] for h in r.history[0]]))
            print(f"{label:38s} seed {seed}: {rows[-1]['steps']:8d} steps "
                  f"{rows[-1]['stages']} {wall:6.1f} s {rows[-1]['status']}", flush=True)
        steps = [x["steps"] for x in rows]
        out.append(dict(label=label, runs=rows, median_steps=float(np.median(steps)),
                        spread=max(steps) / min(steps)))
    return out


def _enthalpy_problem(s, box, radii, p_hat):
    """H and its pieces in FIRE's coordinates z = (x = s L_ref, M ln(L/L_ref))."""
    from jamjax.minimize.problem import box_mass
    from jamjax.neighbors.cells import periodic_pairs
    n = s.shape[0]
    mass = float(box_mass(0.35, np.prod(box)))
    pairs = np.ascontiguousarray(periodic_pairs(s * box, box, 2.1 + 0.4).T).astype(np.int32)
    z0 = np.concatenate([(s * box).ravel(), [0.0]])
    return n, mass, pairs, z0


def _residuals(force, force_sum, n_contacts, virial, volume, p_hat):
    mf = force_sum / max(n_contacts, 1.0)
    return (float(np.sqrt(np.max(np.sum(force**2, 1))) / mf),
            float(abs(np.sum(virial) / (3 * volume) / p_hat - 1)))


def part_b(seed):
    from scipy.optimize import minimize

    from jamjax.backends.numba import forces_and_virial
    r, wall, st = _jam(seed, 10.0, 1e-3, {}, 1.0, 1.0, tol=1e-3)
    s, box = np.mod(r.s[0], 1.0), r.box[0]
    radii = st.radii
    p_hat = st.units.reduced_pressure(PRESSURE_PA)
    out = dict(seed=seed, fire_to_1e3_steps=int(r.steps[0]))

    # (i) FIRE on from there, its residual every 100 steps
    from jamjax.protocols import schedule as sch
    from jamjax.protocols.driver import Schedule, _stage_params
    from jamjax.protocols.setup import engine_of, problem_of
    scene = _scene(seed)
    engine = engine_of(scene, problem_of(scene, st), "numba")
    sc = Schedule(((p_hat, TOL),), 1.0, 2_000_000, (sch.dt_max(1.0, p_hat),))
    state = engine.start(s[None], box[None], radii, _stage_params([sc], 0, [2_000_000], radii))
    trace = []
    while True:
        state = engine.run(state, 100)
        rep = engine.report(state)
        trace.append((int(rep.steps[0]), float(rep.res_f[0]), float(rep.res_p[0])))
        if rep.status[0] != 0:
            break
    out["fire"] = dict(evaluations=trace[-1][0], converged=bool(rep.status[0] == 1),
                       trace=trace)
    print(f"FIRE from 1e-3: {trace[-1][0]} steps", flush=True)

    n, mass, pairs, z0 = _enthalpy_problem(s, box, radii, p_hat)
    count = {"f": 0, "h": 0}
    hist = []

    class Done(Exception):
        pass

    def unpack(z):
        lam = math.exp(z[-1] / mass)
        return z[:-1].reshape(n, 3) / box, box * lam, lam

    def fg(z):
        count["f"] += 1
        sz, bz, lam = unpack(z)
        f = forces_and_virial(sz, bz, radii, 1.0, pairs)
        vol = float(np.prod(bz))
        grad = np.concatenate([(-f.force * lam).ravel(),
                               [-(np.sum(f.virial) - 3 * p_hat * vol) / mass]])
        fg.last = _residuals(f.force, f.force_sum, f.n_contacts, f.virial, vol, p_hat)
        return float(f.energy + p_hat * vol), grad

    def callback(z, *args):
        hist.append((count["f"], count["h"], *fg.last))
        if fg.last[0] < TOL and fg.last[1] < TOL:
            raise Done

    # (ii) L-BFGS
    t0 = time.perf_counter()
    try:
        res = minimize(fg, z0, jac=True, method="L-BFGS-B", callback=callback,
                       options=dict(maxiter=100_000, maxfun=60_000, maxcor=10, ftol=0, gtol=0))
        stop = str(res.message)
    except Done:
        stop = "converged"
    out["lbfgs"] = dict(evaluations=count["f"], stop=stop, wall_s=time.perf_counter() - t0,
                        final=hist[-1][2:] if hist else None, trace=hist[::10] + hist[-1:])
    print(f"L-BFGS: {count['f']} evaluations, {stop}, final {out['lbfgs']['final']}", flush=True)

    # (iii) trust-region Newton-CG with exact Hessian-vector products (jax)
    import jax
    import jax.numpy as jnp

    from jamjax.physics.pairs import energy
    with jax.enable_x64(True):
        rj, bj, pj = jnp.asarray(radii), jnp.asarray(box), jnp.asarray(pairs)

        def H(z):
            lam = jnp.exp(z[-1] / mass)
            return energy(z[:-1].reshape(n, 3) / bj, bj * lam, rj, 1.0, pj) + p_hat * jnp.prod(
                bj * lam)
        hvp = jax.jit(lambda z, v: jax.jvp(jax.grad(H), (z,), (v,))[1])

        def hessp(z, v):
            count["h"] += 1
            return np.asarray(hvp(jnp.asarray(z), jnp.asarray(v)))
        count.update(f=0, h=0)
        hist.clear()
        t0 = time.perf_counter()
        try:
            res = minimize(fg, z0, jac=True, hessp=hessp, method="trust-ncg", callback=callback,
                           options=dict(maxiter=3000, gtol=1e-300))
            stop = str(res.message)
        except Done:
            stop = "converged"
    out["trust_ncg"] = dict(gradients=count["f"], hvps=count["h"],
                            evaluations=count["f"] + 2 * count["h"], stop=stop,
                            wall_s=time.perf_counter() - t0,
                            final=hist[-1][2:] if hist else None, trace=hist[::10] + hist[-1:])
    print(f"trust-ncg: {count['f']} gradients + {count['h']} Hessian-vector products, {stop}, "
          f"final {out['trust_ncg']['final']}", flush=True)
    return out


def plot(data):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.5))
    b = data["part_b"]
    t = np.array(b["fire"]["trace"])
    ax.semilogy(t[:, 0], np.maximum(t[:, 1], t[:, 2]), label="FIRE (steps)")
    for key, label in (("lbfgs", "L-BFGS (force evaluations)"),
                       ("trust_ncg", "trust-region Newton-CG (gradients + 2 x Hv)")):
        h = np.array(b[key]["trace"])
        if len(h):
            ev = h[:, 0] + (2 * h[:, 1] if key == "trust_ncg" else 0)
            ax.semilogy(ev, np.maximum(h[:, 2], h[:, 3]), label=label)
    ax.axhline(TOL, color="k", lw=0.8, ls=":")
    ax.set_xlabel("force evaluations from FIRE's state at 1e-3")
    ax.set_ylabel("max(force residual, pressure residual)")
    ax.set_title(f"after FIRE: N = 2000, P* = 1e-4 (seed {b['seed']})")
    ax.legend(fontsize=8)
    for k, v in enumerate(data["part_a"]):
        steps = [r["steps"] for r in v["runs"]]
        bx.scatter(steps, [k] * len(steps), s=14, color="C0")
        bx.scatter([v["median_steps"]], [k], marker="|", s=300, color="C3")
    bx.set_yticks(range(len(data["part_a"])), [v["label"] for v in data["part_a"]], fontsize=8)
    bx.set_xscale("log")
    bx.set_xlabel("FIRE steps per jam (dots: seeds; bar: median)")
    bx.invert_yaxis()
    bx.set_title("schedules and FIRE constants")
    save_figure(fig, FIGURE, data["machine"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--replot", action="store_true")
    results_option(ap, "minimiser_stages.json")
    args = ap.parse_args()
    results = results_file(args, "minimiser_stages.json", read=args.replot)
    if args.replot:
        plot(json.loads(results.read_text()))
        return
    pin_to_core()
    t0 = time.perf_counter()
    data = dict(machine=describe("one core"), part_b=part_b(args.seeds[0]), part_a=part_a(args.seeds))
    data["total_wall_s"] = time.perf_counter() - t0
    results.parent.mkdir(parents=True, exist_ok=True)
    results.write_text(json.dumps(data, indent=1))
    print(f"\n{'variant':38s} {'median steps':>12s} {'spread':>7s}")
    for v in data["part_a"]:
        print(f"{v['label']:38s} {v['median_steps']:12.0f} {v['spread']:7.2f}")
    plot(data)


if __name__ == "__main__":
    main()
