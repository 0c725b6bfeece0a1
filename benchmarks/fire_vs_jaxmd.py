"""jax-md's ``minimize.fire_descent_box`` against jamjax's FIRE 2.0 at fixed pressure.

Both minimise the enthalpy H = U + p̂ V of the same system from the same random start:
N = 256 bidisperse spheres (radii 1.05 / 0.95, reduced by their mean 1.0), 3D periodic cube,
float64, harmonic Princen contacts U = π δ² / 2 per contact (α = 1; reduced units: lengths
⟨R⟩, energies σ⟨R⟩²), all pairs (no neighbour list), positions uniform at φ0 = 0.45.

* jamjax: ``jamjax.relax(scene, positions, box, radii)`` (one FIRE 2.0 stage at the target,
  dense pairs, dt_max = 0.45/√π).
* jax-md 0.2.29: ``energy.soft_sphere_pair(alpha=2, sigma_ij = R_i + R_j,
  epsilon_ij = π sigma_ij²)`` (ε/2 (1 − r/σ)² = π δ²/2), ``space.periodic_general(box,
  fractional_coordinates=True)``, ``minimize.fire_descent_box(scalar_pressure=p̂,
  hydrostatic_strain=True)``, stepped in a jitted ``lax.while_loop``; every ``--check-every``
  steps the two jamjax criteria are evaluated from (positions, box) by our own dense code:
  max_i |F_i| / ⟨f⟩ < tol (⟨f⟩ the mean force over touching pairs) and |P/p̂ − 1| < tol (P
  the virial pressure). Parameter sets: jax-md's defaults, and a tuned one.
* jax-md, eps = 0: the same source with the 1e-6 under FIRE's |F| norm removed (the
  function is re-built from jax-md's own source text with that one constant changed), to see
  whether the floor is what stops it.

Final φ, Z (rattlers removed) and residuals of every run are recomputed by
``jamjax.observables`` on a Packing built from the final positions, the same code for all
methods. Wall times exclude compilation (each runner is compiled before it is timed).

    python benchmarks/fire_vs_jaxmd.py [--pressures 1e-2 1e-3] [--seeds 0 1 2]
                                       [--max-steps 300000] [--time-cap 120]
                                       [--near-pressures 1e-4] [--near-seeds 0]

At p̂ = 1e-2 and 1e-3 every method runs from every seed (jax-md capped at 300k steps or
--time-cap seconds). Near jamming (--near-pressures, default 1e-4) a run costs minutes, so only
jamjax and jax-md's defaults run, from --near-seeds, and jax-md gets --near-cap-factor (1.25)
times the steps jamjax needed from the same start. Defaults take ~14 min on a loaded 2-core CPU.

Writes benchmarks/results/<machine>/fire_vs_jaxmd.json (``--out``) and docs/figures/fire_vs_jaxmd.png
(``--replot``: from the kept JSON).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np

import jamjax
import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)   # for jax-md (jamjax runs in x64 by itself)

from jamjax import observables as obs  # noqa: E402
from machine import FIGURES, cpu_model, kept_results, results_path  # noqa: E402

FIGURE = FIGURES / "fire_vs_jaxmd.png"

N = 256
DIM = 3
RADII = (1.05, 0.95)          # reduced by their number mean 1.0 (128 of each)
PHI0 = 0.45
TOL = 1e-8
SIGMA = 9.8e-3                # N/m
R_MEAN_UM = 1.0               # µm: reduced lengths = µm, Π = p̂ σ / ⟨R⟩

# jax-md FIRE parameter sets (fire_descent_box keyword arguments)
JAXMD_SETS = {
    # jax-md's defaults: dt_start 0.1, dt_max 0.4, n_min 5, f_inc 1.1, f_dec 0.5, alpha_start 0.1,
    # f_alpha 0.99, box_mass 1, box_factor N
    "jax-md default": {},
    "jax-md tuned": {"dt_start": 0.025, "dt_max": 0.25},
}


def machine() -> dict:
    return {"platform": platform.platform(),
            "processor": platform.processor() or platform.machine(), "cpu_model": cpu_model(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "jax": jax.__version__, "backend": jax.default_backend(),
            "jax_md": _version("jax-md"), "jamjax": jamjax.__version__}


def _version(dist):
    from importlib.metadata import version
    return version(dist)


def initial_state(seed: int):
    """Radii (N,), box side L0 and fractional positions (N, 3) of the random start."""
    radii = np.repeat(np.asarray(RADII, np.float64), N // 2)
    radii = radii / radii.mean()
    side = (np.sum(4.0 / 3.0 * np.pi * radii**3) / PHI0) ** (1.0 / DIM)
    s0 = np.random.default_rng(seed).uniform(size=(N, DIM))
    return radii, side, s0


def summarise(positions, radii, box, p_hat) -> dict:
    """φ, Z (no rattlers) and both residuals from jamjax.observables (same code for all)."""
    pk = jamjax.packing_from_positions(positions, radii, box, alpha=1.0)
    return {"phi": obs.volume_fraction(pk), "Z": obs.coordination(pk),
            "n_rattlers": int(np.sum(obs.rattlers(pk))),
            "force_residual": float(np.max(obs.net_force_residual(pk))),
            "pressure_residual": abs(obs.pressure(pk) / p_hat - 1.0)}


# ----------------------------------------------------------------------------- jamjax


def jamjax_scene(p_hat: float, max_steps: int) -> dict:
    return {"particles": {"n": N, "distribution": "bidisperse", "radii_um": list(RADII),
                          "fractions": [0.5, 0.5]},
            "material": {"interfacial_tension_N_per_m": SIGMA, "alpha": 1.0},
            "state": {"pressure_Pa": p_hat * SIGMA / (R_MEAN_UM * 1e-6)},
            "run": {"tolerance": TOL, "pairs": "dense", "max_steps": max_steps}}


def run_jamjax(p_hat: float, seed: int, max_steps: int) -> dict:
    radii, side, s0 = initial_state(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jamjax.JamWarning)
        pk = jamjax.relax(jamjax_scene(p_hat, max_steps), s0 * side * R_MEAN_UM,
                          side * R_MEAN_UM, radii * R_MEAN_UM, progress=False)
    row = {"method": "jamjax FIRE 2.0", "converged": bool(pk.converged), "steps": int(pk.steps),
           "wall_s": float(pk.wall_s), "status": pk.status,
           "own_force_residual": float(pk.force_residual),
           "own_pressure_residual": float(pk.pressure_residual)}
    row.update(summarise(pk.positions, pk.radii, pk.box, p_hat))
    return row


# ----------------------------------------------------------------------------- jax-md


def _fire_descent_box_eps(eps: float):
    """jax-md's fire_descent_box, rebuilt from its own source with the 1e-6 under the |F| norm
    replaced by ``eps`` (nothing else changed)."""
    from jax_md import minimize
    src = textwrap.dedent(inspect.getsource(minimize.fire_descent_box))
    old = "jnp.sqrt(jnp.sum(F**2) + jnp.sum(F_b**2) + 1e-6)"
    if src.count(old) != 1:
        raise RuntimeError("jax-md's fire_descent_box source changed; cannot patch the 1e-6")
    src = src.replace(old, f"jnp.sqrt(jnp.sum(F**2) + jnp.sum(F_b**2) + {eps!r})")
    namespace = dict(vars(minimize))
    exec(compile(src, minimize.__file__, "exec"), namespace)  # noqa: S102
    return namespace["fire_descent_box"]


class JaxMDRunner:
    """fire_descent_box for one (p̂, parameter set): compiled once, reused for every seed."""

    def __init__(self, p_hat: float, fire_kwargs: dict, radii, side, check_every: int,
                 eps: float | None = None):
        from jax_md import energy, minimize, space
        self.p_hat, self.check_every = p_hat, check_every
        R = jnp.asarray(radii, jnp.float64)
        box0 = jnp.eye(DIM, dtype=jnp.float64) * side
        displacement, shift = space.periodic_general(box0, fractional_coordinates=True)
        sig = R[:, None] + R[None, :]          # (N, N) pair parameters, float64 (SPEC §5)
        energy_fn = energy.soft_sphere_pair(displacement, sigma=sig, epsilon=jnp.pi * sig**2,
                                            alpha=jnp.asarray(2.0, jnp.float64))
        fire = minimize.fire_descent_box if eps is None else _fire_descent_box_eps(eps)
        init, apply = fire(energy_fn, shift, scalar_pressure=float(p_hat),
                           hydrostatic_strain=True, **fire_kwargs)
        self._init = jax.jit(init)
        eye = jnp.eye(N, dtype=bool)

        def residuals(s, box):
            """(max_i |F_i| / ⟨f⟩, |P/p̂ − 1|) with our own all-pairs Princen forces."""
            L = jnp.diag(box)
            ds = s[:, None, :] - s[None, :, :]
            dr = (ds - jnp.round(ds)) * L
            r = jnp.sqrt(jnp.where(eye, 1.0, jnp.sum(dr * dr, axis=-1)))
            delta = R[:, None] + R[None, :] - r
            touching = (delta > 0) & ~eye
            f = jnp.where(touching, jnp.pi * delta, 0.0)
            F = jnp.sum((f / r)[..., None] * dr, axis=1)
            mean_f = jnp.sum(f) / jnp.maximum(jnp.sum(touching), 1)
            P = 0.5 * jnp.sum(f * r) / (DIM * jnp.prod(L))
            res_f = jnp.max(jnp.linalg.norm(F, axis=-1)) / jnp.maximum(mean_f, 1e-300)
            return res_f, jnp.abs(P / p_hat - 1.0)

        def chunk(state, n_blocks):
            def cond(c):
                _, k, rf, rp = c
                return (k < n_blocks) & ~((rf < TOL) & (rp < TOL)) & jnp.isfinite(rf + rp)

            def body(c):
                st, k, _, _ = c
                st = jax.lax.fori_loop(0, check_every, lambda i, x: apply(x), st)
                rf, rp = residuals(st.position, st.box)
                return st, k + 1, rf, rp

            big = jnp.asarray(1e300, jnp.float64)
            return jax.lax.while_loop(cond, body, (state, jnp.int32(0), big, big))

        self._chunk = jax.jit(chunk)
        self._residuals = jax.jit(residuals)
        # compile now, so that runs are timed warm
        st = self._init(jnp.asarray(initial_state(0)[2]), box0)
        jax.block_until_ready(self._chunk(st, jnp.int32(0)))
        self.box0 = box0

    def run(self, s0, max_steps: int, chunk_steps: int, time_cap: float) -> dict:
        t0 = time.perf_counter()
        st = self._init(jnp.asarray(s0, jnp.float64), self.box0)
        steps, rf, rp = 0, np.inf, np.inf
        blocks = max(1, chunk_steps // self.check_every)
        history = []
        while True:
            todo = min(blocks, -(-(max_steps - steps) // self.check_every))
            st, k, rf_j, rp_j = self._chunk(st, jnp.int32(todo))
            k = int(k)
            steps += k * self.check_every
            if k:
                rf, rp = float(rf_j), float(rp_j)
            history.append((steps, rf, rp, float(st.dt)))
            converged = rf < TOL and rp < TOL
            wall = time.perf_counter() - t0
            if converged or not np.isfinite(rf + rp) or steps >= max_steps or wall > time_cap:
                break
        s = np.asarray(st.position, np.float64)
        box = np.diag(np.asarray(st.box, np.float64))
        if converged:
            status = "converged"
        elif not np.isfinite(rf + rp):
            status = f"diverged after {steps} steps"
        elif steps >= max_steps:
            status = f"step cap {max_steps}"
        else:
            status = f"time cap {time_cap:g} s after {steps} steps"
        return {"converged": bool(converged), "steps": steps, "wall_s": wall, "status": status,
                "own_force_residual": rf, "own_pressure_residual": rp,
                "final_dt": float(st.dt), "final_alpha": float(st.alpha),
                "final_force_norm": float(jnp.sqrt(jnp.sum(st.force**2)
                                                   + jnp.sum(st.box_force**2))),
                "history": history, "positions": s * box, "box": box}


# ----------------------------------------------------------------------------- driver


def fmt_row(r: dict) -> str:
    return (f"{r['p_hat']:8.0e} {r['seed']:4d}  {r['method']:<18s} {str(r['converged']):>5s} "
            f"{r['steps']:8d} {r['wall_s']:8.2f} {r['phi']:7.4f} {r['Z']:6.3f} "
            f"{r['force_residual']:9.2e} {r['pressure_residual']:9.2e}")


HEADER = (f"{'p_hat':>8s} {'seed':>4s}  {'method':<18s} {'conv':>5s} {'steps':>8s} "
          f"{'wall_s':>8s} {'phi':>7s} {'Z':>6s} {'res_f':>9s} {'res_p':>9s}")


def medians(rows: list[dict]) -> list[dict]:
    out = []
    keys = sorted({(r["p_hat"], r["method"]) for r in rows}, key=lambda k: (-k[0], k[1]))
    for p, m in keys:
        rs = [r for r in rows if r["p_hat"] == p and r["method"] == m]
        conv = [r for r in rs if r["converged"]]
        out.append({"p_hat": p, "method": m, "n_runs": len(rs), "n_converged": len(conv),
                    "median_steps": float(np.median([r["steps"] for r in rs])),
                    "median_wall_s": float(np.median([r["wall_s"] for r in rs])),
                    "median_us_per_step": float(np.median([1e6 * r["wall_s"] / max(r["steps"], 1)
                                                           for r in rs])),
                    "median_phi": float(np.median([r["phi"] for r in rs])),
                    "median_Z": float(np.median([r["Z"] for r in rs])),
                    "max_force_residual": float(np.max([r["force_residual"] for r in rs])),
                    "max_pressure_residual": float(np.max([r["pressure_residual"] for r in rs]))})
    return out


def plot(rows: list[dict], methods: list[str], path: Path, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    markers = {"jamjax FIRE 2.0": ("o", "C0"), "jax-md default": ("s", "C3"),
               "jax-md tuned": ("^", "C1"), "jax-md eps=0": ("v", "C2")}
    pressures = sorted({r["p_hat"] for r in rows})
    for k, m in enumerate(methods):
        marker, color = markers.get(m, ("x", f"C{k + 4}"))
        shift = 1.0 + 0.12 * (k - (len(methods) - 1) / 2)
        for ax, key in zip(axes, ("steps", "wall_s")):
            for conv in (True, False):
                rs = [r for r in rows if r["method"] == m and r["converged"] == conv]
                if not rs:
                    continue
                ax.scatter([r["p_hat"] * shift for r in rs], [r[key] for r in rs], marker=marker,
                           s=40, edgecolors=color, facecolors=color if conv else "none",
                           label=m if conv else f"{m} (not converged)")
            ps = [p for p in pressures if any(r["method"] == m and r["p_hat"] == p for r in rows)]
            med = [np.median([r[key] for r in rows if r["method"] == m and r["p_hat"] == p])
                   for p in ps]
            ax.plot(np.asarray(ps) * shift, med, color=color, lw=1, alpha=0.6)
    for ax, lab in zip(axes, ("FIRE steps to converge (or to the cap)",
                              "wall time, s (compile excluded)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("target pressure p̂ = Π⟨R⟩/σ")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _title(mach: dict) -> str:
    return (f"N={N} bidisperse 3D, float64, all pairs, tol={TOL:g}; {mach['processor']}, "
            f"{mach.get('cpu_model', '')}, {mach['cpu_count']} CPUs, {mach['platform']}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pressures", type=float, nargs="+", default=[1e-2, 1e-3])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--max-steps", type=int, default=300_000)
    ap.add_argument("--time-cap", type=float, default=120.0,
                    help="wall-time cap per jax-md run, s (jamjax runs are far below it)")
    ap.add_argument("--check-every", type=int, default=10,
                    help="jax-md: evaluate the convergence criteria every this many steps")
    ap.add_argument("--chunk", type=int, default=1000, help="jax-md steps per jitted call")
    ap.add_argument("--methods", nargs="+",
                    default=["jamjax FIRE 2.0", "jax-md default", "jax-md tuned", "jax-md eps=0"])
    ap.add_argument("--near-pressures", type=float, nargs="*", default=[1e-4],
                    help="near-jamming targets, run with fewer seeds and methods (slow)")
    ap.add_argument("--near-seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--near-methods", nargs="+", default=["jamjax FIRE 2.0", "jax-md default"])
    ap.add_argument("--near-cap-factor", type=float, default=1.25,
                    help="near jamming, jax-md gets this many times the steps jamjax needed "
                         "from the same start (0: --max-steps and --time-cap)")
    ap.add_argument("--out", type=Path, default=None,
                    help="the results JSON (default: benchmarks/results/<machine>/fire_vs_jaxmd.json; "
                         "--replot: the kept one)")
    ap.add_argument("--figure", type=Path, default=FIGURE)
    ap.add_argument("--replot", action="store_true",
                    help="only redraw the figure from the results JSON (--out)")
    args = ap.parse_args(argv)
    args.out = args.out or (kept_results if args.replot else results_path)("fire_vs_jaxmd.json")
    if args.replot:
        data = json.loads(args.out.read_text())
        mach, rows = data["machine"], data["runs"]
        plot(rows, list(dict.fromkeys(r["method"] for r in rows)), args.figure, _title(mach))
        return

    t_start = time.perf_counter()
    mach = machine()
    title = _title(mach)
    print(f"# machine: {mach['platform']}, {mach['processor']}, {mach['cpu_count']} CPUs, "
          f"jax {mach['jax']} ({mach['backend']}), jax-md {mach['jax_md']}")
    print(f"# N={N}, radii {RADII}, phi0={PHI0}, float64, tol={TOL:g}, step cap {args.max_steps}, "
          f"jax-md time cap {args.time_cap:g} s/run, jax-md checks every {args.check_every} steps")

    t = time.perf_counter()
    radii, side, s0 = initial_state(args.seeds[0])
    with warnings.catch_warnings():                       # compile jamjax's runner once
        warnings.simplefilter("ignore", jamjax.JamWarning)
        jamjax.relax(jamjax_scene(args.pressures[0], 1), s0 * side, side, radii, progress=False)
    compile_s = {"jamjax FIRE 2.0": time.perf_counter() - t}
    import jax_md  # noqa: F401  (the full package, as a user would import it)

    rows = []
    print(HEADER)
    plan = [(p, args.seeds, args.methods, False) for p in args.pressures]
    plan += [(p, args.near_seeds, args.near_methods, True) for p in args.near_pressures]
    for p, seeds, methods, near in plan:
        runners = {}
        for m in methods:
            if m == "jamjax FIRE 2.0":
                continue
            t = time.perf_counter()
            kwargs = {} if m == "jax-md eps=0" else JAXMD_SETS[m]
            runners[m] = JaxMDRunner(p, kwargs, radii, side, args.check_every,
                                     eps=0.0 if m == "jax-md eps=0" else None)
            compile_s[f"{m} p={p:g}"] = time.perf_counter() - t
        for seed in seeds:
            _, _, s0 = initial_state(seed)
            cap, time_cap = args.max_steps, args.time_cap
            for m in methods:
                if m == "jamjax FIRE 2.0":
                    row = run_jamjax(p, seed, args.max_steps)
                    if near and args.near_cap_factor > 0:
                        cap = int(np.ceil(args.near_cap_factor * row["steps"] / args.check_every)
                                  * args.check_every)
                        time_cap = np.inf
                else:
                    res = runners[m].run(s0, cap, args.chunk, time_cap)
                    row = {"method": m, **{k: v for k, v in res.items()
                                           if k not in ("positions", "box")}}
                    row.update(summarise(res["positions"], radii, res["box"], p))
                row = {"p_hat": p, "seed": seed, "near_jamming_run": near, **row}
                rows.append(row)
                print(fmt_row(row), flush=True)
    total = time.perf_counter() - t_start
    summary = medians(rows)
    print("\n# medians over seeds")
    print(f"{'p_hat':>8s}  {'method':<18s} {'conv':>5s} {'steps':>9s} {'wall_s':>8s} "
          f"{'us/step':>8s} {'phi':>7s} {'Z':>6s} {'max res_f':>9s} {'max res_p':>9s}")
    for s in summary:
        print(f"{s['p_hat']:8.0e}  {s['method']:<18s} {s['n_converged']:>2d}/{s['n_runs']:<2d} "
              f"{s['median_steps']:9.0f} {s['median_wall_s']:8.2f} {s['median_us_per_step']:8.0f} "
              f"{s['median_phi']:7.4f} {s['median_Z']:6.3f} {s['max_force_residual']:9.2e} "
              f"{s['max_pressure_residual']:9.2e}")
    ratios = []
    for p in args.pressures + args.near_pressures:
        ref = next((s for s in summary if s["p_hat"] == p and s["method"] == "jamjax FIRE 2.0"),
                   None)
        for s in summary:
            if ref and s["p_hat"] == p and s["method"] != ref["method"]:
                ratios.append({"p_hat": p, "method": s["method"],
                               "steps_ratio": s["median_steps"] / ref["median_steps"],
                               "wall_ratio": s["median_wall_s"] / ref["median_wall_s"]})
    print("\n# median ratios to jamjax (same run)")
    for r in ratios:
        print(f"{r['p_hat']:8.0e}  {r['method']:<18s} steps x{r['steps_ratio']:.1f}  "
              f"wall x{r['wall_ratio']:.1f}")
    print(f"\n# total benchmark time {total:.0f} s; compile {json.dumps(compile_s)}")
    out = {"machine": mach, "setup": {"n": N, "dim": DIM, "radii": RADII, "phi0": PHI0,
                                      "tolerance": TOL, "max_steps": args.max_steps,
                                      "jaxmd_time_cap_s": args.time_cap,
                                      "jaxmd_check_every": args.check_every,
                                      "near_pressures": args.near_pressures,
                                      "near_cap_factor": args.near_cap_factor,
                                      "jaxmd_sets": JAXMD_SETS, "pairs": "all (dense)",
                                      "precision": "float64"},
           "runs": rows, "medians": summary, "ratios": ratios, "compile_s": compile_s,
           "total_s": total}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(args.out)
    plot(rows, [m for m in args.methods if any(r["method"] == m for r in rows)], args.figure, title)
    print(f"# wrote {args.out} and {args.figure}")


if __name__ == "__main__":
    main()
