"""The report of benchmarks/lammps_peer.py: ratios and medians from the results dict, the
printed table and the figure (pure functions of the JSON; ``lammps_peer.py --replot`` uses them).
"""

from __future__ import annotations

import math
import statistics
import sys
from pathlib import Path

import numpy as np

from lammps_driver import PHI_FIXED


def _median(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return statistics.median(xs) if xs else float("nan")


def _mean_sd(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    if not xs:
        return float("nan"), float("nan")
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def _get(rows, *keys):
    out = []
    for r in rows:
        v = r
        for k in keys:
            v = v.get(k) if isinstance(v, dict) else None
        out.append(v if isinstance(v, (int, float)) and not isinstance(v, bool) else None)
    return out


def _ratio(num, den):
    a, b = _median(num), _median(den)
    paired = [x / y for x, y in zip(num, den) if x is not None and y is not None and y > 0]
    return {"ratio_of_medians": a / b if b and math.isfinite(b) and b > 0 else float("nan"),
            "median_paired": _median(paired), "paired": paired, "num_median": a, "den_median": b}


def summarise(res: dict) -> dict:
    fv = res["fixed_volume"]
    s = {"ratios": {}, "distributions": {}}
    R = s["ratios"]
    R["fixed volume: time/iteration, jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "jamjax_fire", "per_iter_ms"), _get(fv, "lammps_fire", "per_iter_ms"))
    R["fixed volume: time/iteration near a minimum (marginal), jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "steady", "jamjax", "per_iter_ms"), _get(fv, "steady", "lammps_fire", "per_iter_ms"))
    R["fixed volume: time/iteration, jamjax FIRE / LAMMPS CG force evaluation"] = _ratio(
        _get(fv, "jamjax_fire", "per_iter_ms"), _get(fv, "lammps_cg", "per_eval_ms"))
    R["fixed volume: time to converge, jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "jamjax_fire", "time_s"), _get(fv, "lammps_fire", "time_s"))
    R["fixed volume: time to converge, jamjax FIRE / LAMMPS CG"] = _ratio(
        _get(fv, "jamjax_fire", "time_s"), _get(fv, "lammps_cg", "time_s"))
    R["fixed volume: iterations, jamjax FIRE / LAMMPS FIRE"] = _ratio(
        _get(fv, "jamjax_fire", "steps"), _get(fv, "lammps_fire", "iterations"))
    for key, rows in res["fixed_pressure"].items():
        ls = _get(rows, "lammps_secant", "time_s")
        R[f"P* = {key}: time, jamjax relax / LAMMPS secant-CG"] = _ratio(
            _get(rows, "jamjax_relax", "time_s"), ls)
        R[f"P* = {key}: time, jamjax jam / LAMMPS secant-CG"] = _ratio(
            _get(rows, "jamjax_jam", "time_s"), ls)
        R[f"P* = {key}: whole process, jamjax jam CLI (cold cache) / LAMMPS"] = _ratio(
            _get(rows, "cli_cold", "process_wall_s"), _get(rows, "lammps_secant", "process_wall_s"))
        R[f"P* = {key}: whole process, jamjax jam CLI (warm cache) / LAMMPS"] = _ratio(
            _get(rows, "cli_warm", "process_wall_s"), _get(rows, "lammps_secant", "process_wall_s"))
        R[f"P* = {key}: time/iteration, jamjax relax / LAMMPS CG force evaluation"] = _ratio(
            _get(rows, "jamjax_relax", "per_iter_ms"), _get(rows, "lammps_secant", "per_eval_ms"))
        for code in ("jamjax_relax", "jamjax_jam", "lammps_secant", "lammps_boxrelax", "cli_cold"):
            d = {}
            for q in ("phi", "Z", "max_F", "pressure_residual"):
                m, sd = _mean_sd(_get(rows, code, q))
                d[q] = {"mean": m, "sd": sd, "values": _get(rows, code, q)}
            s["distributions"][f"P* = {key}: {code}"] = d
    for code in ("jamjax_fire", "lammps_fire", "lammps_cg"):
        d = {}
        for q in ("phi", "Z", "P_star", "max_F"):
            m, sd = _mean_sd(_get(fv, code, q))
            d[q] = {"mean": m, "sd": sd, "values": _get(fv, code, q)}
        s["distributions"][f"fixed volume: {code}"] = d
    return s


# =============================================================================== printing


def _fmt(x, spec=".3g"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _line(name, r, iters_key="iterations"):
    if not r or r.get("ok") is False:
        return f"  {name:<22} FAILED: {r.get('error') if r else 'no result'}"
    it = r.get("steps", r.get(iters_key))
    ok = "yes" if r.get("criteria_met") else "NO"
    extra = f" evals {r['evaluations']}" if "evaluations" in r else ""
    comp = f" (compile {r['compile_s']:.2f} s subtracted)" if r.get("compile_s", 0) > 0.01 else ""
    if r.get("rerun"):
        comp += (f" (re-timed: 1st call {r['first_call']['wall_s']:.2f} s incl. "
                 f"{r['first_call']['compile_s']:.2f} s compile)")
    return (f"  {name:<22} iters {_fmt(it, 'd') if isinstance(it, int) else _fmt(it)}{extra} "
            f"time {_fmt(r.get('time_s'), '.3f')} s, {_fmt(r.get('per_iter_ms'), '.4f')} ms/iter; "
            f"phi {_fmt(r.get('phi'), '.5f')} Z {_fmt(r.get('Z'), '.3f')} "
            f"max|F| {_fmt(r.get('max_F'), '.1e')} "
            f"|P/Pt-1| {_fmt(r.get('pressure_residual'), '.1e')} criteria {ok}{comp}")


def _print_fv(row):
    print(f"seed {row['seed']}, fixed volume phi = {PHI_FIXED}:")
    for k in ("jamjax_fire", "lammps_fire", "lammps_cg"):
        print(_line(k, row.get(k)))
    st = row.get("steady")
    if st:
        lam = st["lammps_fire"]
        print(f"  near a minimum, marginal ms/iteration: jamjax {st['jamjax']['per_iter_ms']:.4f}, "
              f"LAMMPS FIRE {_fmt(lam.get('per_iter_ms'), '.4f')} (ratio {_fmt(st['ratio'])}); "
              f"iterations {[r['iterations'] for r in st['jamjax']['runs']]} / "
              f"{[r['iterations'] for r in lam.get('runs', [])]}")
    sys.stdout.flush()


def _print_fp(row):
    print(f"seed {row['seed']}, fixed pressure P* = {row['P_star']:g} (p_hat {row['p_hat']:.4g}):")
    for k in ("jamjax_relax", "jamjax_jam", "lammps_secant"):
        print(_line(k, row.get(k)))
    if "lammps_secant" in row and row["lammps_secant"].get("evals"):
        ev = row["lammps_secant"]["evals"]
        print(f"    secant: {len(ev)} CG minimisations, phi " +
              " -> ".join(f"{e['phi']:.6f}" for e in ev) +
              f"; whole LAMMPS process {row['lammps_secant'].get('process_wall_s', float('nan')):.2f} s")
    br = row.get("lammps_boxrelax")
    if br:
        if br.get("ok") is False or br.get("refused"):
            print(f"  lammps box/relax       FAILED: {br.get('error')}")
        else:
            print(f"  lammps box/relax (cg)  stop '{br.get('stop')}' after {br.get('iterations')} "
                  f"iters ({br.get('wall_s', float('nan')):.1f} s): P* {_fmt(br.get('P_star'))} "
                  f"|P/Pt-1| {_fmt(br.get('pressure_residual'), '.1e')} max|F| "
                  f"{_fmt(br.get('max_F'), '.1e')} phi {_fmt(br.get('phi'), '.4f')} "
                  f"Z {_fmt(br.get('Z'), '.2f')}")
    for k in ("cli_cold", "cli_warm"):
        c = row.get(k)
        if c:
            print(f"  jamjax CLI ({c.get('cache')} cache)  process {c['process_wall_s']:.2f} s "
                  f"(exit {c['returncode']}), steps {c.get('steps')}, max|F| "
                  f"{_fmt(c.get('max_F'), '.1e')} |P/Pt-1| {_fmt(c.get('pressure_residual'), '.1e')}"
                  + (f" ERROR {c['error']}" if c.get("error") else ""))
    sys.stdout.flush()


def _loads(x):
    return "/".join(f"{v:.1f}" for v in x) if x else "?"


def print_report(res: dict) -> None:
    m, cfg = res["machine"], res["config"]
    print()
    print("=" * 100)
    print(f"jamjax vs LAMMPS — {m['platform']}, {m['cpu']}, {m['cpu_count']} CPUs (both codes pinned "
          f"to core {cfg['core']}, serial), Python {m['python']}, jax {m['jax']}, jamjax "
          f"{m['jamjax']}, LAMMPS {m['lammps']} (PyPI lammps {m['lammps_dist']})")
    print(f"N = {cfg['n']} bidisperse 1.05/0.95, harmonic K = pi/2, ftol {cfg['ftol']:g} (max per-"
          f"particle |F|), |P/Pt-1| < {cfg['ptol']:g}; seeds {cfg['seeds']}; load average "
          f"{_loads(m.get('loadavg_start'))} -> {_loads(m.get('loadavg_end'))}; total "
          f"{res['total_wall_s']:.0f} s; peak RSS "
          + ", ".join(f"{k} {v:.0f} MiB" for k, v in (m.get("peak_rss_MiB") or {}).items()))
    print("-" * 100)
    print(f"{'ratio (jamjax / LAMMPS)':<78} {'of medians':>10} {'paired med':>10}  per seed")
    for name, r in res["summary"]["ratios"].items():
        if not r["paired"]:
            continue
        print(f"{name:<78} {_fmt(r['ratio_of_medians']):>10} {_fmt(r['median_paired']):>10}  "
              + " ".join(_fmt(x) for x in r["paired"]))
    print("-" * 100)
    print("medians over seeds: time s, iterations, ms/iteration")
    fv = res["fixed_volume"]
    for code in ("jamjax_fire", "lammps_fire", "lammps_cg"):
        it_key = "steps" if code.startswith("jamjax") else "iterations"
        print(f"  fixed volume {code:<16} time {_fmt(_median(_get(fv, code, 'time_s')))} s, "
              f"iters {_fmt(_median(_get(fv, code, it_key)), '.0f')}, "
              f"{_fmt(_median(_get(fv, code, 'per_iter_ms')), '.4f')} ms/iter, converged "
              f"{sum(bool(r.get(code, {}).get('criteria_met')) for r in fv)}/{len(fv)}")
    for key, rows in res["fixed_pressure"].items():
        for code in ("jamjax_relax", "jamjax_jam", "lammps_secant", "cli_cold", "cli_warm"):
            tkey = "process_wall_s" if code.startswith("cli") else "time_s"
            it_key = "iterations" if code.startswith("lammps") else "steps"
            vals = _get(rows, code, tkey)
            if all(v is None for v in vals):
                continue
            print(f"  P* = {key:<6} {code:<16} time {_fmt(_median(vals))} s, iters "
                  f"{_fmt(_median(_get(rows, code, it_key)), '.0f')}, converged "
                  f"{sum(bool(r.get(code, {}).get('criteria_met')) for r in rows)}/{len(rows)}"
                  + (f", whole process {_fmt(_median(_get(rows, code, 'process_wall_s')))} s"
                     if code == "lammps_secant" else ""))
    print("-" * 100)
    print("jammed states (mean ± sd over seeds; the packings differ, compare distributions)")
    for name, d in res["summary"]["distributions"].items():
        if all(v is None for v in d["phi"]["values"]):
            continue
        print(f"  {name:<34} phi {_fmt(d['phi']['mean'], '.5f')} ± {_fmt(d['phi']['sd'], '.5f')}   "
              f"Z {_fmt(d['Z']['mean'], '.3f')} ± {_fmt(d['Z']['sd'], '.3f')}   max|F| up to "
              f"{_fmt(max([v for v in d['max_F']['values'] if v is not None], default=None), '.1e')}")
    if res.get("boxrelax_fire"):
        b = res["boxrelax_fire"]
        print(f"LAMMPS fix box/relax with min_style fire: "
              f"{'refused: ' + str(b.get('error')) if b.get('refused') or b.get('ok') is False else 'ran, stop ' + str(b.get('stop'))}")
    print("=" * 100)


# =============================================================================== figure


def plot(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ratios = {k: v for k, v in res["summary"]["ratios"].items()
              if v["paired"] and "iterations," not in k}
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.5), gridspec_kw={"width_ratios": [2.2, 1, 1]})
    ax = axes[0]
    names = list(ratios)
    y = np.arange(len(names))
    vals = [ratios[k]["ratio_of_medians"] for k in names]
    ax.barh(y, vals, color=["C0" if v <= 1 else "C3" for v in vals])
    for yi, k in zip(y, names):
        ax.plot(ratios[k]["paired"], [yi] * len(ratios[k]["paired"]), "k.", ms=4)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.axvline(2.5, color="0.5", lw=0.8, ls="--")
    ax.text(2.5, len(names) - 0.4, " 2.5", color="0.4", fontsize=7, va="bottom")
    ax.set_xscale("log")
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter
    ax.xaxis.set_major_locator(FixedLocator([0.25, 0.5, 1, 2, 4]))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_yticks(y, [k.replace("jamjax ", "").replace("LAMMPS ", "L ") for k in names], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("time ratio jamjax / LAMMPS (bars: ratio of medians; dots: per seed)")
    cfg = res["config"]
    ax.set_title(f"jamjax beside LAMMPS, N = {cfg['n']}, {len(cfg.get('seeds', []))} seeds, one core "
                 f"each: {res['machine']['cpu_count']}-CPU {res['machine']['cpu'][:30]}", fontsize=9)
    for col, q in ((1, "phi"), (2, "Z")):
        ax = axes[col]
        xt, labels, i = [], [], 0
        for key, rows in res["fixed_pressure"].items():
            for code, c in (("jamjax_relax", "C0"), ("jamjax_jam", "C2"), ("lammps_secant", "C3")):
                v = [x for x in _get(rows, code, q) if x is not None]
                ax.plot([i] * len(v), v, "o", color=c, ms=5, alpha=0.8)
                xt.append(i)
                labels.append(f"{code.replace('jamjax_', 'jj ').replace('lammps_', 'L ')}\nP*={key}")
                i += 1
            i += 0.5
        for code, c in (("jamjax_fire", "C0"), ("lammps_fire", "C3"), ("lammps_cg", "C1")):
            v = [x for x in _get(res["fixed_volume"], code, q) if x is not None]
            if q == "Z":
                ax.plot([i] * len(v), v, "s", color=c, ms=5, alpha=0.8)
                xt.append(i)
                labels.append(f"{code.replace('jamjax_', 'jj ').replace('lammps_', 'L ')}\nphi=0.66")
                i += 1
        ax.set_xticks(xt, labels, fontsize=6, rotation=90)
        ax.set_ylabel({"phi": "φ", "Z": "Z (no rattlers)"}[q])
        ax.set_title(f"{'φ' if q == 'phi' else 'Z'} per seed", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# =============================================================================== main
