"""Where the soft sphere's pressure continuation starts, and what it does to G.

Harmonic soft spheres (bidisperse, N = 1024, p̂ = 1e-5, seeds 0-5, numba) jammed by the
continuation from p̂ = 1e-2 (Princen's start, φ ≈ 0.77 for the 4π-softer soft sphere) and from
p̂ = 1e-2 / (4π) = 8.0e-4 (the same overlap as Princen's start: ``schedule.continuation_start``),
each stage factor 10, stage tolerance 1e-3, last stage 1e-8; φ, Z, B and G of each (printed).

    python benchmarks/studies/soft_start.py [--n 1024] [--seeds 0 1 2 3 4 5]
"""
import argparse
import math
import warnings

import numpy as np

import jamjax
import jamjax.observables as obs
from jamjax import mechanics as M
from jamjax.protocols import schedule as sch
from jamjax.protocols.driver import Schedule, minimise
from jamjax.protocols.jam import batch_radii, to_packing
from jamjax.protocols.setup import dtype_of, engine_of, problem_of, setup

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--n", type=int, default=1024)
ap.add_argument("--seeds", type=int, nargs="+", default=list(range(6)))
args = ap.parse_args()
warnings.simplefilter("ignore")
p_hat = 1e-5
sc = jamjax.load_scene("bidisperse", {"particles.n": args.n, "state.pressure_Pa": p_hat * 9800,
                                      "material.law": "soft_sphere", "run.backend": "numba",
                                      "run.max_steps": 3000000})
for seed in args.seeds:
    out = []
    for start in (1e-2, 1e-2 * 0.25 / math.pi):
        s = sc.updated({"run.seed": seed})
        st = setup(s)
        k = math.ceil(math.log(start / p_hat) / math.log(10) - 1e-9)
        ps = np.geomspace(start, p_hat, k + 1)
        stages = [(float(p), 1e-3) for p in ps[:-1]] + [(p_hat, 1e-8)]
        dt = tuple(sch.dt_max(1.0, p, "soft_sphere") for p, _ in stages)
        schedule = Schedule(tuple(stages), 1.0, 3000000, dt)
        eng = engine_of(s, problem_of(s, st))
        r = minimise(eng, [schedule], st.s0[None], st.box0[None], batch_radii([st]), dtype_of(s),
                     label="x", progress=False)
        p = to_packing(s, st, r, 0, 0.0, p_hat)
        iso = M.isotropic_moduli(M.elastic_constants(p))
        out.append((start, p.converged, int(p.steps), obs.volume_fraction(p), obs.coordination(p),
                    iso.shear, iso.bulk))
    print(seed, " | ".join(f"start {a:.1e}: conv {b} steps {c} phi {d:.4f} Z {e:.3f} G {f:.3e} B {g:.4f}"
                           for a, b, c, d, e, f, g in out), flush=True)
