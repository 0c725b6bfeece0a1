"""A prototype: step off the saddles of FIRE's last continuation stage.

saddles.py found FIRE's turning points in the last stage near saddles (negative
Hessian eigenvalues ~ −5e-5 of the mean contact stiffness k̄). FIRE leaves a saddle of
curvature −λ only as e^{√λ t}; this prototype, outside the engine, watches the last stage in
chunks of 200 steps and, when the residual has not halved for ``--patience`` steps, computes the
lowest eigenpair of the network's position Hessian (``jamjax.mechanics``, shift-invert
Lanczos). If it is negative, every droplet is moved along the mode (its sign downhill, the
largest displacement ``--kick`` times the mean overlap) and FIRE restarted from there. Steps
are counted with each eigen-solve charged at ``--solve-cost`` FIRE steps (its wall time here
over one FIRE step's: 0.35 s / 0.14 ms ≈ 2 500 at N = 2000).

    python benchmarks/studies/saddle_escape.py --seeds 0 1 2 3

Writes benchmarks/results/<machine>/saddle_escape.json (``--results``).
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


def _lowest_mode(s, box, radii):
    """(λ/k̄, mode (N, d) over all droplets, zero on rattlers, mean overlap) at (s, box)."""
    import scipy.sparse.linalg as sla

    import jamjax
    from jamjax import mechanics as M

    p = jamjax.packing_from_positions(s * box, radii, box)
    net = M.network(p)
    H = M.hessian(p, sparse=True, rattlers=False)
    kbar = float(np.mean(np.trace(net.stiffness, axis1=1, axis2=2)))
    lam, vec = sla.eigsh(H.tocsc(), k=4, sigma=-1e-2 * kbar, which="LM")
    k = int(np.argmin(lam))
    mode = np.zeros_like(s)
    mode[net.keep] = vec[:, k].reshape(-1, s.shape[1])
    return float(lam[k] / kbar), mode, float(np.mean(p.contacts.overlap))


def run(seed, escape, patience, kick, solve_cost):
    import jamjax.backends.numba as nb
    from jamjax.neighbors.cells import periodic_pairs
    from saddles import to_last_stage

    engine, state, st, params, radii, before = to_last_stage(seed)
    steps, solves, kicks = 0, 0, 0
    best, best_at, last_try = np.inf, 0, -10**9
    t0 = time.perf_counter()
    offset = 0
    while True:
        state = engine.run(state, 200)
        rep = engine.report(state)
        steps = offset + int(rep.steps[0])
        res = float(max(rep.res_f[0], rep.res_p[0]))
        if rep.status[0] != 0:
            break
        if res < 0.5 * best:
            best, best_at = res, steps
        if escape and steps - best_at > patience and steps - last_try > patience:
            last_try = steps
            s, box = engine.positions(state)
            s, box = np.mod(s[0], 1.0), box[0]
            lam, mode, overlap = _lowest_mode(s, box, st.radii)
            solves += 1
            if lam < -1e-7:
                # downhill sign: along the net forces
                pairs = np.ascontiguousarray(periodic_pairs(s * box, box, 2.2).T).astype(np.int32)
                force = nb.forces_and_virial(s, box, st.radii, 1.0, pairs).force
                sign = 1.0 if float(np.sum(force * mode)) >= 0 else -1.0
                step = sign * mode * kick * overlap / float(np.max(np.linalg.norm(mode, axis=1)))
                s_new = np.mod(s + step / box, 1.0)
                offset = steps
                state = engine.start(s_new[None], box[None], radii, params)
                best, best_at = np.inf, steps
                kicks += 1
    return {"seed": seed, "escape": escape, "steps_before_last_stage": before,
            "last_stage_steps": steps, "solves": solves, "kicks": kicks,
            "charged_steps": steps + solves * solve_cost, "status": int(rep.status[0]),
            "wall_s": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--patience", type=int, default=1000)
    ap.add_argument("--kick", type=float, default=1.0)
    ap.add_argument("--solve-cost", type=int, default=2500)
    results_option(ap, "saddle_escape.json")
    args = ap.parse_args()
    results = results_file(args, "saddle_escape.json")
    runs = []
    for seed in args.seeds:
        for escape in (False, True):
            r = run(seed, escape, args.patience, args.kick, args.solve_cost)
            runs.append(r)
            print(f"seed {seed} {'escape ' if escape else 'default'}: last stage {r['last_stage_steps']} "
                  f"steps, {r['solves']} solves, {r['kicks']} kicks, charged {r['charged_steps']}, "
                  f"status {r['status']}, {r['wall_s']:.1f} s", flush=True)
    # merged with earlier runs by (seed, escape, patience, kick)
    old = json.loads(results.read_text())["runs"] if results.exists() else []
    for r in runs:
        r.update(patience=args.patience, kick=args.kick, solve_cost=args.solve_cost)
    key = lambda r: (r["seed"], r["escape"], r.get("patience"), r.get("kick"))  # noqa: E731
    merged = {key(r): r for r in old + runs}
    out = {"machine": describe("one process"), "runs": sorted(merged.values(), key=key)}
    results.parent.mkdir(parents=True, exist_ok=True)
    results.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
