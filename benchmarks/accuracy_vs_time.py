"""What each digit of accuracy costs: tolerance × precision × pair method, against time.

Bidisperse preset, seed 0, the default protocol. For each Π and tolerance one run; its φ, Z
(no rattlers), P and fitted n are compared with the reference run (the tightest tolerance the
precision resolves there, ≥ 1e-12). Compile time is measured separately: every configuration
is run twice in this process at its first tolerance and compile = first − second wall time
(the tolerance is traced, so its other tolerances reuse the compiled code). float32 runs below its
resolution are refused by jamjax at set-up; the refusal message is recorded. All pairs
("dense") costs O(N²) per step, so it is measured at N = 500 only.

    python benchmarks/accuracy_vs_time.py            # N = 2000; ~4 min on one core
    python benchmarks/accuracy_vs_time.py --quick    # N = 500, Π = 10 Pa only
    python benchmarks/accuracy_vs_time.py --replot   # the figure from the kept JSON

Writes benchmarks/results/<machine>/accuracy_vs_time.json (``--results``; ``--quick``:
accuracy_vs_time_quick.json) and docs/figures/accuracy_vs_time.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from machine import FIGURES, describe, pin_to_core, results_file, results_option

TOLERANCES = [1e-2, 1e-4, 1e-6, 1e-8, 1e-10, 1e-12]


def measure(scene, tol, precision, pairs, twice):
    """One run; with ``twice`` a second identical one, and compile = first − second. The
    tolerance is a traced parameter, so the other tolerances of a configuration reuse the
    compiled code (their compile_s is None)."""
    import jamjax
    import jamjax.observables as obs

    try:
        s = scene.updated({"run.tolerance": tol, "run.precision": precision, "run.pairs": pairs})
        t0 = time.perf_counter()
        p = jamjax.jam(s, progress=False)
        first = run = time.perf_counter() - t0
        if twice:
            t0 = time.perf_counter()
            p = jamjax.jam(s, progress=False)
            run = time.perf_counter() - t0
    except jamjax.SceneError as err:
        return {"tolerance": tol, "precision": precision, "pairs": pairs, "refused": str(err)}
    fit = obs.fit_force_distribution(p)
    return {"tolerance": tol, "precision": precision, "pairs": pairs, "converged": p.converged,
            "status": p.status, "steps": p.steps, "run_s": run,
            "compile_s": max(first - run, 0.0) if twice else None,
            "phi": obs.volume_fraction(p), "Z": obs.coordination(p),
            "P_Pa": obs.pressure(p) * p.units.pressure_Pa, "n": fit.n}


def _opt(x):
    return "shared" if x is None else f"{x:.1f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--replot", action="store_true", help="redraw the figure from the JSON")
    ap.add_argument("--core", type=int, default=0, help="the core it runs on")
    results_option(ap, "accuracy_vs_time.json")
    args = ap.parse_args()
    results = results_file(args, "accuracy_vs_time_quick.json" if args.quick else "accuracy_vs_time.json",
                           read=args.replot)
    if args.replot:
        out = json.loads(results.read_text())
        plot(out, sorted({r["pressure_Pa"] for r in out["runs"]}), out["n"], out["machine"])
        return
    pin_to_core(args.core)
    import jamjax

    n = 500 if args.quick else 2000
    pressures = [10.0] if args.quick else [1.0, 10.0, 1000.0]
    machine = describe("one core")
    print(f"# machine: {machine}; bidisperse N = {n}, seed 0")
    out = {"machine": machine, "n": n, "runs": []}
    configs = [("float64", "cell_list"), ("float32", "cell_list")]
    for P in pressures:
        scene = jamjax.Scene.preset("bidisperse").updated({"particles.n": n, "state.pressure_Pa": P})
        rows = []
        for precision, pairs in configs:
            for k, tol in enumerate(TOLERANCES):
                r = measure(scene, tol, precision, pairs, twice=k == 0)
                r["pressure_Pa"] = P
                rows.append(r)
        if not args.quick and P == 10.0:  # all pairs, at N = 500
            small = scene.updated({"particles.n": 500})
            for pairs in ("dense", "cell_list"):
                for k, tol in enumerate(TOLERANCES[:4]):
                    r = measure(small, tol, "float64", pairs, twice=k == 0)
                    r.update(pressure_Pa=P, n_particles=500)
                    rows.append(r)
        ok = [r for r in rows if "refused" not in r and r["converged"] and r.get("n_particles") is None
              and r["precision"] == "float64"]
        ref = min(ok, key=lambda r: r["tolerance"])
        # the N = 500 rows (all pairs against the list) have their own reference: the list at 1e-8
        small_ref = [r for r in rows if r.get("n_particles") == 500 and r["pairs"] == "cell_list"
                     and r["tolerance"] == TOLERANCES[3] and "refused" not in r]
        print(f"\nΠ = {P:g} Pa; reference: float64 tol {ref['tolerance']:g}")
        print(f"{'prec':>8} {'pairs':>9} {'N':>5} {'tol':>7} {'steps':>7} {'run s':>7} {'compile s':>9} "
              f"{'|dphi|':>8} {'|dZ|':>7} {'|dP/P|':>8} {'|dn|':>7}  status")
        for r in rows:
            if "refused" in r:
                print(f"{r['precision']:>8} {r['pairs']:>9} {r.get('n_particles', n):>5} {r['tolerance']:>7.0e}  "
                      f"refused: {r['refused']}")
                continue
            base = small_ref[0] if r.get("n_particles") == 500 and small_ref else ref
            for k in ("phi", "Z", "n"):
                r[f"err_{k}"] = abs(r[k] - base[k])
            r["err_P"] = abs(r["P_Pa"] / base["P_Pa"] - 1)
            print(f"{r['precision']:>8} {r['pairs']:>9} {r.get('n_particles', n):>5} {r['tolerance']:>7.0e} "
                  f"{r['steps']:>7} {r['run_s']:>7.1f} {_opt(r['compile_s']):>9} {r['err_phi']:>8.1e} "
                  f"{r['err_Z']:>7.1e} {r['err_P']:>8.1e} {r['err_n']:>7.1e}  {r['status'][:40]}", flush=True)
        out["runs"] += rows
    results.parent.mkdir(parents=True, exist_ok=True)
    results.write_text(json.dumps(out, indent=1) + "\n")
    plot(out, pressures, n, machine)


def plot(out, pressures, n, machine):
    """Error of φ, Z, P and n against run time, one curve per Π and precision, each point
    labelled with its tolerance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import LogLocator, NullFormatter

    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2), constrained_layout=True)
    for ax, key in zip(axes, ("err_phi", "err_Z", "err_P", "err_n")):
        for P in pressures:
            for precision in ("float64", "float32"):
                rs = [r for r in out["runs"] if r["pressure_Pa"] == P and r["precision"] == precision
                      and key in r and r.get("n_particles") is None and r[key] > 0]
                if rs:
                    ax.loglog([r["run_s"] for r in rs], [r[key] for r in rs],
                              "o-" if precision == "float64" else "s--",
                              label=f"{P:g} Pa, {precision}")
                    for r in rs:
                        ax.annotate(f"{r['tolerance']:.0e}", (r["run_s"], r[key]), fontsize=6,
                                    xytext=(3, 2), textcoords="offset points")
        ax.xaxis.set_major_locator(LogLocator(base=10))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("run time (s, compile excluded)")
        ax.set_ylabel(key.replace("err_", "error of "))
    axes[0].legend(frameon=False, fontsize=8)
    fig.suptitle(f"bidisperse N = {n}: error against the tightest converged run vs time; points "
                 f"labelled by tolerance ({machine})", fontsize=9)
    fig.savefig(FIGURES / "accuracy_vs_time.png", dpi=150)
    print(f"wrote {FIGURES / 'accuracy_vs_time.png'}")


if __name__ == "__main__":
    main()
