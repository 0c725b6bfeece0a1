"""Are FIRE's stalls in the last continuation stage saddles?

minimiser_stages.py found that the last stage of a jam at P* = 1e-4 (N = 2000 bidisperse,
tol 5e-7) spends most of its steps in rearrangements: the force residual falls to ~1e-5, then
climbs back to ~1e-1 and falls again. If the states where it turns are saddles of the energy (a
negative Hessian eigenvalue), an escape along that mode (eigenvector following) could replace
the slow drift away; if they are minima of the current contact network, the climb comes from
contacts that open and close, and curvature will not help.

For each seed: the default protocol up to the last stage, then FIRE in chunks of 100 steps;
at every turning point (the residual rises 10x above its lowest value since the last turn) the
state at that lowest value is kept and the lowest eigenvalues of the network's position Hessian
there (``jamjax.mechanics.hessian``, shift-invert Lanczos) are computed, relative to
the mean contact stiffness; and again at the converged packing.

    python benchmarks/studies/saddles.py --seeds 0 1 2 3

Writes benchmarks/results/<machine>/saddles.json (``--results``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/
from machine import describe, results_file, results_option  # noqa: E402

PRESSURE_PA, TOL = 0.7697, 5e-7


def _lowest(s, box, radii, k=6):
    """The k lowest eigenvalues of the network's position Hessian at (s, box), over the mean
    contact stiffness, and the number of contacts."""
    import scipy.sparse.linalg as sla

    import jamjax
    from jamjax import mechanics as M

    p = jamjax.packing_from_positions(s * box, radii, box)
    H = M.hessian(p, sparse=True, rattlers=False)
    net = M.network(p)
    kbar = float(np.mean(np.trace(net.stiffness, axis1=1, axis2=2)))
    # shift-invert about a shift below the lowest positive modes (SuperLU with pivoting: the
    # shifted matrix is indefinite where H has a negative eigenvalue)
    lam = np.sort(sla.eigsh(H.tocsc(), k=k, sigma=-1e-2 * kbar, which="LM",
                            return_eigenvectors=False))
    return (lam / kbar).tolist(), int(p.contacts.n)


def to_last_stage(seed):
    """The default protocol's jam of ``seed`` run up to the start of its last stage, on the
    numba engine: (engine, state, setup, last stage's Params, batch radii, steps so far)."""
    from jamjax.scene import load_scene
    from jamjax.protocols import schedule as sch
    from jamjax.protocols.driver import _stage_params
    from jamjax.protocols.jam import batch_radii
    from jamjax.protocols.setup import engine_of, problem_of, setup

    scene = load_scene("bidisperse", {"state.pressure_Pa": PRESSURE_PA, "run.tolerance": TOL,
                                      "run.seed": seed, "run.backend": "numba"})
    st = setup(scene)
    engine = engine_of(scene, problem_of(scene, st), "numba")
    schedule = sch.schedule_of(scene, st.units.reduced_pressure(PRESSURE_PA))
    radii = batch_radii([st])
    last = len(schedule.stages) - 1
    state, before = None, 0
    for k in range(last + 1):
        params = _stage_params([schedule], k, np.array([schedule.max_steps]), radii)
        state = (engine.start(st.s0[None], st.box0[None], radii, params) if state is None
                 else engine.restage(state, params))
        if k < last:
            while engine.report(state).status[0] == 0:
                state = engine.run(state, 2000)
            before += int(engine.report(state).steps[0])
    return engine, state, st, params, radii, before


def run(seed):
    t0 = time.perf_counter()
    engine, state, st, _, _, _ = to_last_stage(seed)
    start_steps = int(engine.report(state).steps[0])
    best, best_state, events, trace = np.inf, None, [], []
    while True:
        state = engine.run(state, 100)
        rep = engine.report(state)
        res = float(max(rep.res_f[0], rep.res_p[0]))
        trace.append((int(rep.steps[0]) - start_steps, res))
        if res < best:
            s, box = engine.positions(state)
            best, best_state, best_step = res, (np.mod(s[0], 1.0), box[0].copy()), trace[-1][0]
        elif res > 10 * best and best_state is not None:
            lam, nc = _lowest(*best_state, st.radii)
            events.append({"step": best_step, "residual": best, "climbed_to": res,
                           "lowest_over_kbar": lam, "contacts": nc})
            print(f"seed {seed}: turn at step {best_step} residual {best:.2e} -> {res:.2e}: "
                  f"lowest λ/k̄ {lam[:3]}", flush=True)
            best, best_state = res, None
        if rep.status[0] != 0:
            break
    s, box = engine.positions(state)
    lam, nc = _lowest(np.mod(s[0], 1.0), box[0], st.radii)
    print(f"seed {seed}: converged after {trace[-1][0]} last-stage steps; lowest λ/k̄ {lam[:3]}",
          flush=True)
    return {"seed": seed, "last_stage_steps": trace[-1][0], "status": int(rep.status[0]), "turns": events,
            "final_lowest_over_kbar": lam, "trace": trace[::5],
            "wall_s": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    results_option(ap, "saddles.json")
    args = ap.parse_args()
    results = results_file(args, "saddles.json")
    out = {"machine": describe("one process"), "pressure_Pa": PRESSURE_PA, "tolerance": TOL,
           "runs": [run(seed) for seed in args.seeds]}
    results.parent.mkdir(parents=True, exist_ok=True)
    results.write_text(json.dumps(out, indent=1) + "\n")
    turns = [t for r in out["runs"] for t in r["turns"]]
    neg = sum(t["lowest_over_kbar"][0] < -1e-9 for t in turns)
    print(f"{len(turns)} turning points over {len(out['runs'])} seeds; {neg} with a negative "
          f"eigenvalue; final packings: "
          f"{[round(r['final_lowest_over_kbar'][0], 12) for r in out['runs']]}")


if __name__ == "__main__":
    main()
