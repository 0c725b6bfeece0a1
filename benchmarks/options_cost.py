"""Only what is called for: a fixed-pressure FIRE scene is not slowed by the
existence of drag, body-force and wall options.

    python benchmarks/options_cost.py [--n 1000] [--repeats 4] [--baseline 5408be3]

Runs the same FIRE scene (bidisperse, N droplets, Π = 10 Pa, seed 0) with
  * ``baseline``: the package as it was before damped dynamics and columns existed (commit
    ``--baseline``, extracted with ``git archive`` into a temporary folder; ``--baseline none``
    leaves it out) — the old, JAX-only engine, so its ratio is the engines' as well;
  * ``HEAD <backend>``: the current package on each engine (``numba``, the default, and ``jax``),
  * ``HEAD <backend>, options set``: the same with Δρ, η and ρ changed (used only by columns
    and damped_md, so they must change nothing: the same steps and the same time per step),
each in its own process, interleaved, ``--repeats`` times; each process jams once to compile and
then times a second jam (compile excluded). For scale, one process each of the scenes that do pay:
a column (``centrifuge``) and ``damped_md`` (capped at 20 000 steps), time per step only.
Prints the table (median time per step, the ratio to the same engine without the options, and
to the baseline), writes benchmarks/results/<machine>/options_cost.json and docs/figures/options_cost.png.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
from machine import results_file, results_option, results_path  # noqa: E402

RESULTS = results_path("options_cost.json")     # main() sets it from --results
FIGURE = ROOT / "docs" / "figures" / "options_cost.png"

WORKER = r"""
import json, sys, time, warnings
import jamjax
scene = jamjax.Scene.preset(sys.argv[1]).updated(json.loads(sys.argv[2]))
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    jamjax.jam(scene, progress=False)             # compile
    t0 = time.perf_counter()
    p = jamjax.jam(scene, progress=False)
    wall = time.perf_counter() - t0
print(json.dumps({"file": jamjax.__file__, "steps": p.steps, "wall_s": wall,
                  "phi": jamjax.observables.volume_fraction(p), "converged": p.converged}))
"""


def _worker(tree: Path, preset: str, overrides: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = env.get("XLA_FLAGS", "")
    out = subprocess.run([sys.executable, "-c", WORKER, preset, json.dumps(overrides)], env=env,
                         capture_output=True, text=True, check=True, cwd=tempfile.gettempdir())
    data = json.loads(out.stdout.strip().splitlines()[-1])
    if not data["file"].startswith(str(tree)):
        raise RuntimeError(f"worker imported {data['file']}, not the tree {tree}")
    return data


def _machine() -> str:
    from machine import describe

    return describe("one process at a time")


def _baseline_tree(rev: str) -> Path | None:
    if rev == "none":
        return None
    import io

    tree = Path(tempfile.mkdtemp(prefix="jamjax-baseline-"))
    archive = subprocess.run(["git", "archive", rev, "jamjax"], cwd=ROOT,
                             capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(tree, filter="data")
    return tree


def run(args) -> dict:
    base_tree = _baseline_tree(args.baseline)
    scene = {"particles.n": args.n, "state.pressure_Pa": 10.0, "run.seed": 0}
    options = {**scene, "material.density_difference_kg_per_m3": 999.0,
               "material.viscosity_Pa_s": 0.5, "material.density_kg_per_m3": 1200.0}
    variants = [("baseline", base_tree, "bidisperse", scene)] if base_tree else []
    for backend in ("numba", "jax"):
        variants += [(f"HEAD {backend}", ROOT, "bidisperse", {**scene, "run.backend": backend}),
                     (f"HEAD {backend}, options set", ROOT, "bidisperse",
                      {**options, "run.backend": backend})]
    rows = {name: [] for name, *_ in variants}
    for rep in range(args.repeats):
        for name, tree, preset, over in variants:
            r = _worker(tree, preset, over)
            rows[name].append(r)
            print(f"repeat {rep}: {name:18s} {r['steps']} steps, {r['wall_s']:.2f} s, "
                  f"{1e3 * r['wall_s'] / r['steps']:.3f} ms/step", flush=True)
    paying = {"column (centrifuge)": ("centrifuge", {"particles.n": args.n}),
              "damped_md": ("bidisperse", {**scene, "run.protocol": "damped_md",
                                           "run.max_steps": 20000})}
    for name, (preset, over) in paying.items():
        r = _worker(ROOT, preset, over)
        rows[name] = [r]
        print(f"{name:18s} {r['steps']} steps, {r['wall_s']:.2f} s, "
              f"{1e3 * r['wall_s'] / r['steps']:.3f} ms/step", flush=True)
    return {"machine": _machine(), "n": args.n, "baseline": args.baseline, "rows": rows}


def _per_step(rs) -> float:
    return statistics.median(1e3 * r["wall_s"] / r["steps"] for r in rs)


def report(data: dict) -> None:
    rows = data["rows"]
    base = _per_step(rows["baseline"]) if "baseline" in rows else None
    print(f"\nN = {data['n']}, bidisperse at 10 Pa; machine: {data['machine']}")
    print(f"{'variant':28s} {'runs':>4} {'steps':>8} {'ms/step (median)':>17} {'range':>15} "
          f"{'/ same engine':>13} {'/ baseline':>10}")
    summary = {}
    for name, rs in rows.items():
        per = [1e3 * r["wall_s"] / r["steps"] for r in rs]
        med = statistics.median(per)
        plain = name.split(",")[0]
        own = med / _per_step(rows[plain]) if plain in rows and plain.startswith("HEAD") else None
        summary[name] = {"ms_per_step": med, "min": min(per), "max": max(per),
                         "ratio": med / base if base else None, "ratio_same_engine": own,
                         "steps": sorted({r["steps"] for r in rs}),
                         "phi": sorted({round(r["phi"], 12) for r in rs})}
        print(f"{name:28s} {len(rs):>4} {'/'.join(map(str, summary[name]['steps'])):>8} "
              f"{med:>17.3f} {min(per):>7.3f}–{max(per):<7.3f} "
              f"{own if own is not None else float('nan'):>13.3f} "
              f"{med / base if base else float('nan'):>10.3f}")
    for backend in ("numba", "jax"):
        a, b = summary.get(f"HEAD {backend}"), summary.get(f"HEAD {backend}, options set")
        if a and b:
            paired = [(y["wall_s"] / y["steps"]) / (x["wall_s"] / x["steps"]) for x, y in
                      zip(rows[f"HEAD {backend}"], rows[f"HEAD {backend}, options set"])]
            b["paired_ratio"] = statistics.median(paired)
            print(f"{backend}: same trajectory (steps, φ) with and without the options: "
                  f"{a['steps'] == b['steps'] and a['phi'] == b['phi']}; options set / without, "
                  f"per repeat {', '.join(f'{r:.3f}' for r in paired)}: median {b['paired_ratio']:.3f}")
    data["summary"] = summary


def plot(data: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = data["summary"]
    names = list(s)
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    colours = ["#9ecae1", "#3182bd", "#08519c", "#74c476", "#238b45", "#fdae6b", "#e6550d"]
    for k, name in enumerate(names):
        per = [1e3 * r["wall_s"] / r["steps"] for r in data["rows"][name]]
        ax.bar(k, s[name]["ms_per_step"], color=colours[k % len(colours)])
        ax.plot([k] * len(per), per, "k.", ms=4)
        r = s[name].get("paired_ratio", s[name].get("ratio_same_engine"))
        if r is not None and name.endswith("options set"):
            ax.text(k, s[name]["ms_per_step"], f"{r:.2f}×", ha="center", va="bottom")
    ax.set_xticks(range(len(names)), names, rotation=15, fontsize=8)
    ax.set_ylabel("time per step (ms), compile excluded")
    ax.set_title(f"bidisperse N = {data['n']}, 10 Pa, FIRE: the options cost nothing until a scene "
                 "asks for them\n(dots: single runs; ×: options set / the same engine without, paired "
                 f"per repeat; baseline: the package before the options, {data['baseline']})\n"
                 f"{data['machine']}", fontsize=8)
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=130)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--baseline", default="5408be3")
    ap.add_argument("--replot", action="store_true")
    results_option(ap, "options_cost.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "options_cost.json", read=args.replot)
    data = json.loads(RESULTS.read_text()) if args.replot else run(args)
    report(data)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(data, indent=1))
    plot(data)
    print(f"wrote {RESULTS}, {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
