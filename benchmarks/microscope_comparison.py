"""The paper's experiment against jamjax, like for like: packings seen through the microscope.

Brujić et al. (2003) measured 1234 forces of 450 droplets (≈ 5.5 per droplet seen), fitted
P(f) ∝ f^0.9 e^{−1.9 f/f̄} and found φ = 0.90 at Π ≈ 125 Pa. Here jammed packings (N = 2000,
``--seeds`` seeds) are observed through ``jamjax.microscope`` (preset ``paper`` unless said) and
the same numbers are taken:

1. the ``experiment`` preset over a pressure scan (the experiment's Π is uncertain): 50, 125,
   250, 500, 1000 Pa;
2. the detection limit at 125 Pa: 0 … 6 voxels (the paper gives none); and the other parts of
   the microscope switched off one at a time (edge cuts, area errors, radius errors);
3. the size range: the Gaussian truncated at 6.6 µm (the simulations') against 10 µm (the
   experiment's range 1–10 µm), at 125 Pa;
4. the bidisperse preset at the experiment's reduced pressure p̂ = Π⟨R⟩/σ (the paper's closing
   remark), seen through the paper's instrument and through it scaled to the droplet size
   (volume and voxels × ⟨R⟩_bidisperse/⟨R⟩_experiment);
5. polydispersity near jamming (p̂ = 1e-3): bidisperse against polydisperse, every contact
   (``ideal``) and ``paper``.

Each row: droplets and forces seen, forces per droplet, n seen by maximum likelihood and by
least squares on the histogram (20 bins of 0.2 f̄), φ seen, and n and Z of every contact; mean
± standard error over seeds. Writes benchmarks/results/<machine>/microscope_comparison.json,
docs/figures/microscope_comparison.png, and the picture of one packing seen (125 Pa, seed 0):
docs/figures/microscope_slice.png and docs/figures/microscope_pf.png.

    python benchmarks/microscope_comparison.py [--seeds 3]     # ~5 min on 2 cores
    python benchmarks/microscope_comparison.py --replot   # table and microscope_comparison.png from the kept JSON
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from machine import describe, results_file, results_option, results_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_path("microscope_comparison.json")     # main() sets it from --results
FIGURES = ROOT / "docs" / "figures"
PRESSURES = (50.0, 125.0, 250.0, 500.0, 1000.0)
LIMITS = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)
EXPERIMENT = {"n_droplets_seen": 450, "n_forces_seen": 1234, "forces_per_droplet": 2 * 1234 / 450,
              "fit_n": 0.9, "phi_seen": 0.90, "pressure_Pa": 125.0}


def stats(values):
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if v.size == 0:
        return [None, None]
    return [float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else None]


def seen_row(packings, microscope, overrides=None):
    import jamjax.observables as obs
    from jamjax import microscope as mic

    seen = [mic.observe(p, microscope, overrides).to_json() for p in packings]
    row = {k: stats([s[k] for s in seen]) for k in
           ("n_droplets_seen", "n_forces_seen", "forces_per_droplet", "fit_n", "fit_n_lsq",
            "phi_seen", "phi_seen_union")}
    row["fit_n_err_fisher"] = stats([s["fit_n_err"] for s in seen])[0]
    row["all_fit_n"] = stats([obs.fit_force_distribution(p).n for p in packings])
    row["all_Z"] = stats([obs.coordination(p) for p in packings])
    row["phi"] = stats([obs.volume_fraction(p) for p in packings])
    row["pressure_reduced"] = stats([obs.pressure(p) for p in packings])
    row["converged"] = all(p.converged for p in packings)
    return row


def jam_all(scene, seeds):
    import jamjax

    return [jamjax.jam(scene, seed, progress=False) for seed in seeds]


def fmt(x, d=2):
    return "—" if x is None or x[0] is None else (
        f"{x[0]:.{d}f}" if x[1] is None else f"{x[0]:.{d}f} ± {x[1]:.{d}f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--replot", action="store_true",
                    help="the table and microscope_comparison.png from the kept JSON (the slice and P(f) "
                         "of one packing need the run)")
    results_option(ap, "microscope_comparison.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "microscope_comparison.json", read=args.replot)
    if args.replot:
        data = json.loads(RESULTS.read_text())
        plot(data)
        return report(data)
    import jamjax
    from jamjax import microscope as mic
    from jamjax.io import plots

    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    exp = jamjax.Scene.preset("experiment")
    rows = {"pressure": [], "limit": [], "effects": [], "size_range": [], "bidisperse": [],
            "polydispersity": []}

    by_pressure = {}
    for P in PRESSURES:
        packs = jam_all(exp.updated({"state.pressure_Pa": P}), seeds)
        by_pressure[P] = packs
        rows["pressure"].append({"pressure_Pa": P, **seen_row(packs, "paper")})
    at125 = by_pressure[125.0]
    for limit in LIMITS:
        rows["limit"].append({"detection_limit_voxels": limit,
                              **seen_row(at125, "paper", {"detection_limit_voxels": limit})})
    for label, over in (("facets not cut at the edges", {"cut_facets": False}),
                        ("no area error", {"area_error": 0.0}),
                        ("no radius error", {"radius_error_um": 0.0}),
                        ("none of the three", {"cut_facets": False, "area_error": 0.0,
                                               "radius_error_um": 0.0})):
        rows["effects"].append({"change": label, **seen_row(at125, "paper", over)})
    wide = jam_all(exp.updated({"particles.max_um": 10.0}), seeds)
    rows["size_range"] = [{"max_um": 6.6, **seen_row(at125, "paper")},
                          {"max_um": 10.0, **seen_row(wide, "paper")}]

    ell_exp = at125[0].units.length_um
    p_hat = 125.0 / at125[0].units.pressure_Pa
    bid = jamjax.Scene.preset("bidisperse")
    ell_bid = 1.0
    P_bid = p_hat * bid.material.interfacial_tension_N_per_m / (ell_bid * 1e-6)
    bpacks = jam_all(bid.updated({"state.pressure_Pa": P_bid}), seeds)
    ratio = bpacks[0].units.length_um / ell_exp
    paper = mic.MICROSCOPES["paper"]
    scaled = {"volume_um": [v * ratio for v in paper.volume_um],
              "voxel_um": [v * ratio for v in paper.voxel_um]}
    rows["bidisperse"] = [
        {"microscope": "paper", "pressure_Pa": P_bid, **seen_row(bpacks, "paper")},
        {"microscope": f"paper scaled x{ratio:.3f}", "pressure_Pa": P_bid,
         **seen_row(bpacks, "paper", scaled)},
        {"microscope": "ideal", "pressure_Pa": P_bid, **seen_row(bpacks, "ideal")}]

    for name in ("bidisperse", "polydisperse"):
        sc = jamjax.Scene.preset(name)
        ell = 1.0 if name == "bidisperse" else ell_exp
        P = 1e-3 * sc.material.interfacial_tension_N_per_m / (ell * 1e-6)
        packs = jam_all(sc.updated({"state.pressure_Pa": P}), seeds)
        for micro in ("ideal", "paper"):
            rows["polydispersity"].append({"preset": name, "pressure_Pa": P, "microscope": micro,
                                           "n_particles": packs[0].n,
                                           **seen_row(packs, micro)})

    # the picture: 125 Pa, seed 0
    o = mic.observe(at125[0], "paper")
    plots.plot_slice(o, at125[0], FIGURES / "microscope_slice.png")
    plots.plot_observed(o, FIGURES / "microscope_pf.png",
                        title="experiment preset, 125 Pa, seed 0, seen through the paper's microscope")
    data = {"machine": describe(), "seeds": seeds, "n_particles": 2000, "experiment": EXPERIMENT,
            "experiment_reduced_pressure": p_hat, "wall_s": time.perf_counter() - t0, "rows": rows}
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")
    plot(data)
    report(data)


def report(data):
    print(f"# machine: {data['machine']}; N = 2000, seeds {data['seeds']}, "
          f"{data['wall_s']:.0f} s")
    head = (f"{'':28} {'drops':>9} {'forces':>11} {'per drop':>11} {'n ML':>11} {'n LSQ':>11} "
            f"{'phi seen':>13} {'n all':>11} {'Z all':>11}")
    print(head)
    for group, rs in data["rows"].items():
        for r in rs:
            label = {"pressure": lambda r: f"experiment {r['pressure_Pa']:g} Pa",
                     "limit": lambda r: f"125 Pa, limit {r['detection_limit_voxels']:g} vox",
                     "effects": lambda r: f"125 Pa, {r['change'][:18]}",
                     "size_range": lambda r: f"125 Pa, max {r['max_um']:g} um",
                     "bidisperse": lambda r: f"bidisperse {r['pressure_Pa']:.0f} Pa {r['microscope'][:12]}",
                     "polydispersity": lambda r: f"{r['preset'][:5]} p=1e-3 {r['microscope']}"}[group](r)
            print(f"{label:28} {fmt(r['n_droplets_seen'], 0):>9} {fmt(r['n_forces_seen'], 0):>11} "
                  f"{fmt(r['forces_per_droplet']):>11} {fmt(r['fit_n']):>11} {fmt(r['fit_n_lsq']):>11} "
                  f"{fmt(r['phi_seen'], 3):>13} {fmt(r['all_fit_n']):>11} {fmt(r['all_Z']):>11}")
    e = data["experiment"]
    print(f"{'experiment (paper)':28} {e['n_droplets_seen']:>9} {e['n_forces_seen']:>11} "
          f"{e['forces_per_droplet']:>11.2f} {e['fit_n']:>11.2f} {'':>11} {e['phi_seen']:>13.3f}")


def plot(data):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4), constrained_layout=True)
    rs = data["rows"]["pressure"]
    P = [r["pressure_Pa"] for r in rs]
    for key, label, mk in (("fit_n", "seen, max. likelihood", "o"), ("fit_n_lsq", "seen, least squares", "s"),
                           ("all_fit_n", "every contact", "^")):
        axes[0].errorbar(P, [r[key][0] for r in rs], yerr=[r[key][1] or 0 for r in rs], fmt=mk + "-",
                         label=label, capsize=3)
    axes[0].axhline(0.9, color="k", ls="--", label="experiment n = 0.9")
    axes[0].axvline(125, color="grey", ls=":")
    axes[0].set_xscale("log")
    axes[0].set_xlabel("Π (Pa)")
    axes[0].set_ylabel("n")
    axes[0].set_title("n against pressure (experiment preset)")
    axes[0].legend(frameon=False, fontsize=8)
    ax = axes[1]
    ax.errorbar(P, [r["phi_seen"][0] for r in rs], yerr=[r["phi_seen"][1] or 0 for r in rs], fmt="o-",
                label="φ seen")
    ax.axhline(0.90, color="k", ls="--", label="experiment φ = 0.90")
    ax2 = ax.twinx()
    ax2.errorbar(P, [r["forces_per_droplet"][0] for r in rs], fmt="s-", color="C1",
                 label="forces per droplet seen")
    ax2.axhline(data["experiment"]["forces_per_droplet"], color="C1", ls=":", label="experiment 5.5")
    ax2.set_ylabel("forces per droplet seen", color="C1")
    ax.set_xscale("log")
    ax.set_xlabel("Π (Pa)")
    ax.set_ylabel("φ seen")
    ax.set_title("φ and forces per droplet seen")
    ax.legend(loc="upper left", frameon=False, fontsize=8)
    ax2.legend(loc="lower right", frameon=False, fontsize=8)
    rl = data["rows"]["limit"]
    L = [r["detection_limit_voxels"] for r in rl]
    axes[2].errorbar(L, [r["fit_n"][0] for r in rl], yerr=[r["fit_n"][1] or 0 for r in rl], fmt="o-",
                     label="n seen (max. likelihood)")
    axes[2].errorbar(L, [r["fit_n_lsq"][0] for r in rl], yerr=[r["fit_n_lsq"][1] or 0 for r in rl],
                     fmt="s-", label="n seen (least squares)")
    axes[2].axhline(0.9, color="k", ls="--", label="experiment")
    axes[2].set_xlabel("detection limit (voxels)")
    axes[2].set_ylabel("n")
    axes[2].set_title("125 Pa: n against the detection limit")
    axes[2].legend(frameon=False, fontsize=8)
    fig.suptitle(f"experiment preset (N = 2000, {len(data['seeds'])} seeds) seen through the "
                 f"paper's microscope — {data['machine']}", fontsize=10)
    fig.savefig(FIGURES / "microscope_comparison.png", dpi=130)


if __name__ == "__main__":
    main()
