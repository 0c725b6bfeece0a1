"""α and Π together from what a confocal volume gives: the joint fit (force balance + areas)
through the paper's microscope, its error bars, and what the paper's own data could say.

Parts (each fit runs in a child process, one at a time, for its own wall time and peak RSS):

* ``balance``: the force-balance α' of packings seen through ``paper`` (experiment preset,
  N = 2000, one seed each), on the droplets wholly inside the volume, with the mean facet
  area, facets per droplet and φ seen; and ``fit_force_balance``'s debiased estimate on the
  same droplets. The geometric observables move with the overlaps alone; α' does not.
* ``table``: α_true ∈ {1, 1.25, 1.5} × Π_true ∈ {62.5, 125, 250} Pa; data: 2 packings
  (seeds 100, 101, and again with 102, 103; N = 1000) seen through ``paper``; the joint fit
  (``fit_alpha(...,
  fit_pressure=True)``, 4 replicas, seeds 0–3) from α = 1, Π = 125 Pa. Per row the fit, its
  errors, the bias in units of the error, and the curvature of the objective at the truth
  (replicas jammed there) with and without the force-balance term.
* ``scaling``: one, two, four paper-sized volumes (N = 2000 packings: the volume is cut on
  every axis, as the paper's was) at α_true = 1 and 1.5, Π = 125 Pa: the error on α and Π
  against the droplets seen whole; one volume is the paper's count (450 droplets, 1234 facets).
* ``timing``: ``jamjax fit-alpha`` as a new user runs it (two N = 1000 packings seen through
  ``paper``, 4 replicas, ``--scan 9``), at a known Π and with ``--fit-pressure``, pinned to one
  core: wall time and peak RSS.

    python benchmarks/joint_fit.py table        # ~20 min on this machine
    python benchmarks/joint_fit.py balance scaling timing
    python benchmarks/joint_fit.py --table      # print the stored tables

Writes benchmarks/results/<machine>/joint_fit.json (rows merged by part and case).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import describe, results_file, results_option

ROOT = Path(__file__).resolve().parents[1]
NAME = "joint_fit.json"
ALPHAS = (1.0, 1.25, 1.5)
PRESSURES = (62.5, 125.0, 250.0)
DATA_SEEDS = (100, 101, 102, 103)
START = (1.0, 125.0)
JAMJAX = [sys.executable, "-m", "jamjax"]


def _observed(n, alpha, pressure, seeds):
    """Data packings at (α, Π) seen through 'paper', as an Observed, and the records."""
    import jamjax
    from jamjax import microscope as mic
    from jamjax.observations import Observed

    scene = jamjax.Scene.preset("experiment").updated(
        {"particles.n": n, "material.alpha": alpha, "state.pressure_Pa": pressure})
    data = jamjax.ensemble(scene, list(seeds), progress=False)
    seen = [mic.observe(p, "paper") for p in data]
    return Observed.from_observation(seen, scene.material.interfacial_tension_N_per_m), seen, data


def child_fit(case: dict) -> dict:
    """One joint fit (and the curvature at the truth): the row of the table."""
    import jamjax
    from jamjax import inference

    t = time.perf_counter()
    observed, seen, _ = _observed(case["n"], case["alpha"], case["pressure_Pa"],
                                  case["data_seeds"])
    data_s = time.perf_counter() - t
    scene = jamjax.Scene.preset("experiment").updated({"particles.n": case["n"]})
    start = scene.updated({"material.alpha": START[0], "state.pressure_Pa": START[1]})
    t = time.perf_counter()
    fit = inference.fit_alpha(observed, start, microscope="paper", fit_pressure=True,
                              replicas=case["replicas"])
    fit_s = time.perf_counter() - t
    rss_fit = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    row = dict(case, alpha_fit=fit.alpha, alpha_err=fit.alpha_err, pressure_fit_Pa=fit.pressure_Pa,
               pressure_err_Pa=fit.pressure_err_Pa, correlation=fit.correlation,
               status=fit.status, evaluations=fit.iterations, loss=fit.loss,
               alpha_force_balance=fit.alpha_force_balance,
               alpha_force_balance_err=fit.alpha_force_balance_err,
               alpha_force_balance_simulated=fit.alpha_force_balance_simulated,
               n_droplets_balanced=fit.n_droplets_balanced,
               n_droplets_seen=int(sum(o.n_droplets_seen for o in seen)),
               n_facets_seen=int(sum(o.n_forces_seen for o in seen)),
               alpha_err_data=fit.alpha_err_data, pressure_err_data_Pa=fit.pressure_err_data_Pa,
               fit_wall_s=fit_s, data_wall_s=data_s, timing=fit.timing, peak_rss_fit_MiB=rss_fit,
               identifiability_at_fit=fit.to_json().get("identifiability"))
    if case.get("curvature_at_truth", True):
        truth = scene.updated({"material.alpha": case["alpha"], "state.pressure_Pa": case["pressure_Pa"]})
        t = time.perf_counter()
        reps = jamjax.ensemble(truth, list(range(case["replicas"])), progress=False)
        k = inference.joint_curvature(reps.packings, observed, truth, "paper")
        row.update(curvature_at_truth=k["with_force_balance"].tolist(),
                   curvature_at_truth_without_force_balance=k["without_force_balance"].tolist(),
                   identifiability_at_truth=k["conditioning"],
                   curvature_wall_s=time.perf_counter() - t)
    row["peak_rss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def child_balance(case: dict) -> dict:
    """Force-balance α' and the geometric observables of one packing seen through 'paper'."""
    observed, seen, data = _observed(case["n"], case["alpha"], case["pressure_Pa"], [case["seed"]])
    o = seen[0]
    a, err, nb = observed.force_balance()
    rows = np.flatnonzero(observed.balanced())
    bal = observed.balance()
    from jamjax.force_balance import _debiased

    debiased, _ = _debiased(bal, a, rows)
    return dict(case, alpha_force_balance=a, alpha_force_balance_err=err, n_droplets_balanced=nb,
                alpha_debiased=debiased, mean_area_um2=float(np.mean(o.area_um2)),
                facets_per_droplet=o.forces_per_droplet, phi_seen=o.phi_seen,
                n_droplets_seen=o.n_droplets_seen, n_facets_seen=o.n_forces_seen,
                missing_facet_fraction=_missing(data[0], o))


def _missing(p, o) -> float:
    """The fraction of the droplets wholly inside that miss a facet of the packing: a
    force-bearing contact with a partner not located, or below the detection limit."""
    from jamjax import observables

    ids = np.flatnonzero(o.droplets)[o.balanced]
    c = p.contacts
    fb = observables.force_bearing(p)
    every = np.bincount(c.i[fb], minlength=p.n) + np.bincount(c.j[fb], minlength=p.n)
    sel = o.contacts[fb[o.contacts]]
    seen = np.bincount(c.i[sel], minlength=p.n) + np.bincount(c.j[sel], minlength=p.n)
    return float(np.mean(seen[ids] < every[ids]))


def run_child(kind: str, case: dict, pin: bool = False) -> dict:
    """Run ``kind`` for ``case`` in a child process (niced, optionally on one core)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "row.json"
        cmd = [sys.executable, __file__, "--child", kind, json.dumps(case), str(out)]
        pre = (lambda: os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})) if pin \
            else None
        t = time.perf_counter()
        proc = subprocess.run(cmd, preexec_fn=pre, cwd=ROOT)
        if proc.returncode:
            return dict(case, error=f"child exited {proc.returncode}",
                        wall_s=time.perf_counter() - t)
        row = json.loads(out.read_text())
    row["process_wall_s"] = time.perf_counter() - t
    return row


def timing(pin=True) -> list[dict]:
    """``jamjax fit-alpha`` of two N = 1000 packings through 'paper' (4 replicas, --scan 9),
    at a known Π and with --fit-pressure: wall time and peak RSS (GNU time), one core."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        obs = []
        for seed in (100, 101):
            subprocess.run([*JAMJAX, "jam", "experiment", "--set", "particles.n=1000", "--set",
                            "material.alpha=1.25", "--set", f"run.seed={seed}", "--out",
                            str(tmp / f"d{seed}"), "--quiet"], check=True)
            subprocess.run([*JAMJAX, "observe", str(tmp / f"d{seed}"), "--out",
                            str(tmp / f"o{seed}")], check=True, stdout=subprocess.DEVNULL)
            obs.append(str(tmp / f"o{seed}" / "observed.npz"))
        for label, extra in (("known pressure", []), ("--fit-pressure", ["--fit-pressure"])):
            cmd = [*JAMJAX, "fit-alpha", *obs, "--scene", "experiment", "--set",
                   "particles.n=1000", "--microscope", "paper", *extra, "--replicas", "4",
                   "--scan", "9", "--out", str(tmp / label.strip("-").replace(" ", "_")),
                   "--quiet"]
            full = (["taskset", "-c", str(sorted(os.sched_getaffinity(0))[0])] if pin else []) \
                + ["/usr/bin/time", "-f", "%e %M"] + cmd
            proc = subprocess.run(full, capture_output=True, text=True)
            wall, kib = proc.stderr.strip().splitlines()[-1].split()
            fit = json.loads((Path(cmd[cmd.index("--out") + 1]) / "fit.json").read_text())
            shown = ["jamjax", "fit-alpha", "O1/observed.npz", "O2/observed.npz"] + cmd[6:-3]
            rows.append(dict(part="timing", case=label, command=" ".join(shown),
                             wall_s=float(wall), peak_rss_MiB=int(kib) / 1024, one_core=pin,
                             alpha_fit=fit["alpha"], alpha_err=fit["alpha_err"],
                             pressure_fit_Pa=fit.get("pressure_Pa"), status=fit["status"],
                             evaluations=fit["iterations"], timing=fit["timing"],
                             scan_points=len(fit["scan"]["alpha"]) + len(fit["scan"].get(
                                 "pressure_Pa", []))))
            print(rows[-1], flush=True)
    return rows


def row_summary(r) -> tuple[float, float, float, float]:
    """A fit's (z of α, z of Π: (fit − truth)/error; the condition numbers of the curvature
    at the truth with and without the force-balance term, nan where not measured)."""
    za = (r["alpha_fit"] - r["alpha"]) / r["alpha_err"]
    zp = (r["pressure_fit_Pa"] - r["pressure_Pa"]) / r["pressure_err_Pa"]
    it = r.get("identifiability_at_truth") or {}
    c1 = it.get("with_force_balance", {}).get("condition_number", float("nan"))
    c2 = it.get("without_force_balance", {}).get("condition_number", float("nan"))
    return za, zp, c1, c2


def key(row) -> tuple:
    return (row["part"], row.get("alpha"), row.get("pressure_Pa"), row.get("volumes"),
            row.get("seed"), row.get("case"), tuple(row.get("data_seeds", ())))


def save(path: Path, rows: list[dict]) -> None:
    data = json.loads(path.read_text()) if path.exists() else {"rows": []}
    keys = {key(r) for r in rows}
    data["rows"] = [r for r in data["rows"] if key(r) not in keys] + rows
    data["machine"] = describe("one fit at a time")
    path.write_text(json.dumps(data, indent=1) + "\n")


def print_tables(data: dict) -> None:
    rows = data["rows"]
    rows = [r for r in rows if "error" not in r]
    bal = [r for r in rows if r["part"] == "balance"]
    if bal:
        print("\nforce balance through 'paper' (N = 2000, one seed each)")
        print(f"{'alpha':>6} {'Pi':>6} {'alpha_fb':>9} {'err':>6} {'debiased':>9} {'area':>7} "
              f"{'facets/dr':>9} {'phi':>6} {'n_bal':>6}")
        for r in bal:
            print(f"{r['alpha']:>6.2f} {r['pressure_Pa']:>6.1f} {r['alpha_force_balance']:>9.3f} "
                  f"{r['alpha_force_balance_err']:>6.3f} {r['alpha_debiased']:>9.3f} "
                  f"{r['mean_area_um2']:>7.3f} {r['facets_per_droplet']:>9.2f} "
                  f"{r['phi_seen']:>6.3f} {r['n_droplets_balanced']:>6}")
    for part in ("table", "scaling"):
        sel = [r for r in rows if r["part"] == part and "alpha_fit" in r]
        if not sel:
            continue
        print(f"\n{part}")
        print(f"{'seeds':>8} {'alpha':>6} {'Pi':>6} {'vol':>3} {'alpha_fit':>9} {'err':>6} {'z':>5} "
              f"{'Pi_fit':>7} {'err':>6} {'z':>5} {'corr':>6} {'status':>10} {'ev':>3} "
              f"{'wall':>5} {'MiB':>5} {'cond':>6} {'cond_w':>7}")
        for r in sel:
            za, zp, c1, c2 = row_summary(r)
            seeds = ",".join(map(str, r.get("data_seeds", [])))
            print(f"{seeds:>8} {r['alpha']:>6.2f} {r['pressure_Pa']:>6.1f} {r['volumes']:>3} "
                  f"{r['alpha_fit']:>9.3f} {r['alpha_err']:>6.3f} {za:>+5.1f} "
                  f"{r['pressure_fit_Pa']:>7.1f} {r['pressure_err_Pa']:>6.1f} {zp:>+5.1f} "
                  f"{r['correlation']:>6.2f} {r['status']:>10} {r['evaluations']:>3} "
                  f"{r['fit_wall_s']:>5.0f} {r['peak_rss_MiB']:>5.0f} {c1:>6.1f} {c2:>7.1f}")
    for r in (r for r in rows if r["part"] == "timing"):
        print(f"\ntiming, {r['case']}: {r['wall_s']:.0f} s, {r['peak_rss_MiB']:.0f} MiB "
              f"({r['evaluations']} evaluations, {r['scan_points']} scan points; {r['command']})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", nargs="*", metavar="PART",
                    help="balance, table, scaling, timing (none: print the stored tables)")
    ap.add_argument("--child", nargs=3, metavar=("KIND", "CASE", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=1000, help="N of the table's packings")
    ap.add_argument("--data-seeds", type=lambda t: [int(x) for x in t.split(",")], nargs="+",
                    default=[[100, 101], [102, 103]], metavar="S1,S2",
                    help="the table's data packings: one set of seeds per copy of the table "
                         "(default: 100,101 and 102,103)")
    ap.add_argument("--table", action="store_true", help="print the stored tables")
    ap.add_argument("--one-core", action="store_true", help="pin each fit to one core")
    results_option(ap, NAME)
    args = ap.parse_args()
    if args.child:
        kind, case, out = args.child
        row = (child_fit if kind == "fit" else child_balance)(json.loads(case))
        Path(out).write_text(json.dumps(row, default=float))
        return
    bad = [p for p in args.parts if p not in ("balance", "table", "scaling", "timing")]
    if bad:
        ap.error(f"unknown part {bad[0]!r}: choose from balance, table, scaling, timing")
    path = results_file(args, NAME, read=args.table or not args.parts)
    if args.table or not args.parts:
        print_tables(json.loads(path.read_text()))
        return
    for part in args.parts:
        if part == "timing":
            save(path, timing())
            continue
        if part == "balance":
            cases = [dict(part="balance", n=2000, alpha=a, pressure_Pa=P, seed=0)
                     for a in (1.0, 1.5) for P in PRESSURES]
            kind = "balance"
        elif part == "table":
            cases = [dict(part="table", n=args.n, alpha=a, pressure_Pa=P, volumes=2, replicas=4,
                          data_seeds=list(seeds))
                     for seeds in args.data_seeds for a in ALPHAS for P in PRESSURES]
            kind = "fit"
        else:
            cases = [dict(part="scaling", n=2000, alpha=a, pressure_Pa=125.0, volumes=v,
                          replicas=4, curvature_at_truth=False, data_seeds=list(DATA_SEEDS[:v]))
                     for a in (1.0, 1.5) for v in (1, 2, 4)]
            kind = "fit"
        for case in cases:
            row = run_child(kind, case, pin=args.one_core)
            save(path, [row])
            print(json.dumps({k: v for k, v in row.items() if not isinstance(v, (dict, list))}),
                  flush=True)
    print_tables(json.loads(path.read_text()))


if __name__ == "__main__":
    main()
