"""The centrifuged column: depth profiles, the hydrostatic check, and the slab at the
experiment's osmotic pressure against the periodic `experiment` preset at the same Π.

    python benchmarks/column.py [--n 2000] [--seeds 0 1 2] [--g 6000] [--slab-pressure 125]
    python benchmarks/column.py --replot

For each seed: `jamjax.jam("centrifuge")` (polydisperse droplets, ⟨R⟩ = 3.4 µm, walls along z,
6000 g, Δρ = 160 kg/m³) and `jamjax.jam("experiment")` (periodic, Π = 125 Pa, same droplets).
Prints a table, writes benchmarks/results/<machine>/column.json (``--results``), docs/column.md,
docs/figures/column_profile.png (φ, Z and
σ_zz against Δρ g ∫ φ dz with depth) and docs/figures/column_slab_pf.png (P(f) of the 125 Pa slab,
pooled over seeds, against the periodic packings', with a two-sample KS test).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from machine import results_file, results_option, results_path  # noqa: E402

RESULTS = results_path("column.json")     # main() sets it from --results
FIGURES = ROOT / "docs" / "figures"


def run(args) -> dict:
    import jamjax
    import jamjax.column as col
    import jamjax.observables as obs

    rows, periodic = [], []
    for seed in args.seeds:
        scene = jamjax.Scene.preset("centrifuge").updated({
            "particles.n": args.n, "state.body_force_g": args.g, "run.seed": seed})
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", jamjax.JamWarning)
            p = jamjax.jam(scene, progress=False)
        wall = time.perf_counter() - t0
        u = p.units
        prof = col.profile(p)
        hc = col.hydrostatic_check(p)
        slab = col.slab_forces(p, u.reduced_pressure(args.slab_pressure))
        rows.append({
            "seed": seed, "converged": p.converged, "steps": p.steps, "wall_s": wall,
            "max_force_residual": float(np.max(obs.net_force_residual(p))),
            "surface_um": prof.surface * u.length_um,
            "bottom_pressure_Pa": float(col.weight_above(p, np.array([-1.0]))[0] * u.pressure_Pa),
            "hydrostatic_max": hc.max_deviation, "hydrostatic_median": hc.median_deviation,
            "hydrostatic_plane_max": hc.plane_max_deviation, "force_balance": hc.force_balance,
            "slab_depth_um": slab.depth * u.length_um, "slab_phi": slab.phi, "slab_Z": slab.Z,
            "slab_n": slab.fit.n, "slab_n_err": slab.fit.n_err, "slab_forces": slab.forces.size,
            "slab_lateral_ratio": float(np.nanmean(prof.lateral_ratio[
                (prof.z > slab.z_low) & (prof.z < slab.z_high)])),
            "profile": prof.to_physical(u),
            "hydrostatic_curve": {"depth_um": (hc.depth * u.length_um).tolist(),
                                  "sigma_zz_Pa": (hc.sigma_zz * u.pressure_Pa).tolist(),
                                  "hydrostatic_Pa": (hc.hydrostatic * u.pressure_Pa).tolist()},
            "slab_corrected_forces": slab.corrected.tolist(),
        })
        print(f"column seed {seed}: {rows[-1]['steps']} steps, {wall:.0f} s, hydrostatic "
              f"{hc.max_deviation:.2%}, slab n = {slab.fit.n:.3f} ± {slab.fit.n_err:.3f}", flush=True)
        ref = jamjax.Scene.preset("experiment").updated({
            "particles.n": args.n, "state.pressure_Pa": args.slab_pressure, "run.seed": seed})
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", jamjax.JamWarning)
            q = jamjax.jam(ref, progress=False)
        fit = obs.fit_force_distribution(q)
        periodic.append({"seed": seed, "converged": q.converged, "steps": q.steps,
                         "wall_s": time.perf_counter() - t0, "phi": obs.volume_fraction(q),
                         "Z": obs.coordination(q), "n": fit.n, "n_err": fit.n_err,
                         "forces": obs.normalized_forces(q).tolist()})
        print(f"experiment seed {seed}: phi {periodic[-1]['phi']:.4f}, n = {fit.n:.3f}", flush=True)
    return {"machine": _machine(),
            "n": args.n, "g": args.g, "slab_pressure_Pa": args.slab_pressure,
            "columns": rows, "periodic": periodic}


def _machine() -> str:
    from machine import describe

    return describe("(one process)").replace(", (", " (")


def report(data: dict) -> None:
    from scipy import stats

    import jamjax.observables as obs

    cols, per = data["columns"], data["periodic"]
    print(f"\nColumn at {data['g']:g} g, N = {data['n']}, slab at Π = {data['slab_pressure_Pa']:g} Pa "
          f"(machine: {data['machine']})")
    print(f"{'seed':>4} {'steps':>7} {'wall s':>7} {'surface µm':>10} {'P_bottom Pa':>11} "
          f"{'hydro max':>9} {'median':>7} {'plane':>7} {'slab depth':>10} {'φ':>7} {'Z':>6} "
          f"{'n':>13}")
    for r in cols:
        print(f"{r['seed']:>4} {r['steps']:>7} {r['wall_s']:>7.0f} {r['surface_um']:>10.1f} "
              f"{r['bottom_pressure_Pa']:>11.1f} {r['hydrostatic_max']:>9.2%} "
              f"{r['hydrostatic_median']:>7.2%} {r['hydrostatic_plane_max']:>7.2%} "
              f"{r['slab_depth_um']:>10.1f} {r['slab_phi']:>7.4f} {r['slab_Z']:>6.3f} "
              f"{r['slab_n']:>6.3f} ± {r['slab_n_err']:.3f}")
    print("periodic `experiment` preset at the same Π:")
    for r in per:
        print(f"{r['seed']:>4} {r['steps']:>7} {r['wall_s']:>7.0f} {'':>10} {'':>11} {'':>9} "
              f"{'':>7} {'':>7} {'':>10} {r['phi']:>7.4f} {r['Z']:>6.3f} {r['n']:>6.3f} ± "
              f"{r['n_err']:.3f}")
    fc = np.concatenate([r["slab_corrected_forces"] for r in cols])
    fp = np.concatenate([r["forces"] for r in per])
    ks = stats.ks_2samp(fc, fp)
    fit_c, fit_p = obs.fit_gamma(fc), obs.fit_gamma(fp)
    agg = {
        "column_slab_phi": [float(np.mean([r["slab_phi"] for r in cols])),
                            float(np.std([r["slab_phi"] for r in cols], ddof=1)) if len(cols) > 1 else 0.0],
        "column_slab_Z": [float(np.mean([r["slab_Z"] for r in cols])),
                          float(np.std([r["slab_Z"] for r in cols], ddof=1)) if len(cols) > 1 else 0.0],
        "periodic_phi": [float(np.mean([r["phi"] for r in per])),
                         float(np.std([r["phi"] for r in per], ddof=1)) if len(per) > 1 else 0.0],
        "periodic_Z": [float(np.mean([r["Z"] for r in per])),
                       float(np.std([r["Z"] for r in per], ddof=1)) if len(per) > 1 else 0.0],
        "pooled_column_n": [fit_c.n, fit_c.n_err, int(fc.size)],
        "pooled_periodic_n": [fit_p.n, fit_p.n_err, int(fp.size)],
        "ks_statistic": float(ks.statistic), "ks_pvalue": float(ks.pvalue),
        "hydrostatic_max_over_seeds": float(max(r["hydrostatic_max"] for r in cols)),
    }
    data["aggregate"] = agg
    print(f"slab φ {agg['column_slab_phi'][0]:.4f} ± {agg['column_slab_phi'][1]:.4f} vs periodic "
          f"{agg['periodic_phi'][0]:.4f} ± {agg['periodic_phi'][1]:.4f}; Z {agg['column_slab_Z'][0]:.3f} "
          f"± {agg['column_slab_Z'][1]:.3f} vs {agg['periodic_Z'][0]:.3f} ± {agg['periodic_Z'][1]:.3f}")
    print(f"pooled P(f): slab n = {fit_c.n:.3f} ± {fit_c.n_err:.3f} ({fc.size} forces), periodic "
          f"n = {fit_p.n:.3f} ± {fit_p.n_err:.3f} ({fp.size}); KS D = {ks.statistic:.3f}, "
          f"p = {ks.pvalue:.2g}; hydrostatic check worst {agg['hydrostatic_max_over_seeds']:.2%}")


def plot(data: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jamjax.observables as obs
    from jamjax.theory import gamma_law

    def _gamma_pdf(x, n):
        return np.asarray(gamma_law(x, n))

    cols = data["columns"]
    fig, axes = plt.subplots(1, 3, figsize=(12.5, 4.6), sharey=True, constrained_layout=True)
    colours = plt.get_cmap("tab10")
    for k, r in enumerate(cols):
        pr = r["profile"]
        d = np.asarray(pr["depth_um"])
        c = colours(k)
        axes[0].plot(pr["phi"], d, "o-", ms=3, color=c, label=f"seed {r['seed']}")
        axes[1].plot(pr["Z"], d, "o-", ms=3, color=c)
        h = r["hydrostatic_curve"]
        axes[2].plot(h["hydrostatic_Pa"], h["depth_um"], "-", color=c, lw=1.2)
        axes[2].plot(h["sigma_zz_Pa"], h["depth_um"], "o", ms=3, mfc="none", color=c)
    per = data["periodic"]
    phi_p, Z_p = np.mean([r["phi"] for r in per]), np.mean([r["Z"] for r in per])
    r0 = cols[0]
    axes[0].plot([phi_p], [r0["slab_depth_um"]], "k*", ms=12, label=f"periodic, {data['slab_pressure_Pa']:g} Pa")
    axes[1].plot([Z_p], [r0["slab_depth_um"]], "k*", ms=12)
    axes[2].axvline(data["slab_pressure_Pa"], color="0.6", ls=":")
    axes[0].set_xlabel("volume fraction φ")
    axes[1].set_xlabel("Z (non-rattlers, walls included)")
    axes[2].set_xlabel("Π (Pa): lines Δρ g ∫φ dz, circles σ_zz (planes)")
    axes[0].set_ylabel("depth below the free surface (µm)")
    axes[0].invert_yaxis()
    axes[0].legend(frameon=False, fontsize=8)
    agg = data["aggregate"]
    fig.suptitle(f"column at {data['g']:g} g, N = {data['n']} (experiment's droplets, Δρ = 160 kg/m³): "
                 f"hydrostatic check within {agg['hydrostatic_max_over_seeds']:.1%} "
                 f"(one-diameter windows)", fontsize=11)
    FIGURES.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURES / "column_profile.png", dpi=130)
    plt.close(fig)

    fc = np.concatenate([r["slab_corrected_forces"] for r in cols])
    fp = np.concatenate([r["forces"] for r in per])
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.3), constrained_layout=True)
    x = np.linspace(1e-3, 5, 300)
    edges = np.linspace(0, 5, 31)
    for ax, log in zip(axes, (False, True)):
        for f, c, lab, fit in ((fc, "#d62728", f"column slab at {data['slab_pressure_Pa']:g} Pa",
                                agg["pooled_column_n"]),
                               (fp, "#3182bd", f"periodic `experiment`, {data['slab_pressure_Pa']:g} Pa",
                                agg["pooled_periodic_n"])):
            h, _ = np.histogram(f, bins=edges, density=True)
            ax.step(0.5 * (edges[1:] + edges[:-1]), h, where="mid", color=c,
                    label=f"{lab} ({f.size}): n = {fit[0]:.2f} ± {fit[1]:.2f}")
            ax.plot(x, _gamma_pdf(x, fit[0]), color=c, lw=1, alpha=0.7)
        ax.plot(x, _gamma_pdf(x, 0.9), "k--", lw=1.2, label="experiment (paper): n = 0.9")
        ax.set_xlabel(r"$f/\langle f\rangle$")
        ax.set_ylabel("P(f)")
        if log:
            ax.set_yscale("log")
            ax.set_ylim(1e-3, 2)
        else:
            ax.legend(frameon=False, fontsize=8)
    fig.suptitle(f"P(f) pooled over {len(cols)} seeds: KS D = {agg['ks_statistic']:.3f}, "
                 f"p = {agg['ks_pvalue']:.2g}", fontsize=11)
    fig.savefig(FIGURES / "column_slab_pf.png", dpi=130)
    plt.close(fig)
    _ = obs


def _shown(path: Path) -> str:
    """``path`` relative to the repository where it lies in it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def write_doc(data: dict) -> None:
    """docs/column.md from the results (no simulation)."""
    a, cs, per = data["aggregate"], data["columns"], data["periodic"]
    lines = [
        "# The centrifuged column",
        "",
        "The paper's emulsion was compressed by creaming and centrifugation, so its osmotic pressure",
        "grows with depth; the forces were measured where Π ≈ 125 Pa. A column scene",
        "(`[state] body_force_g = 6000`, preset `centrifuge`) reproduces that: periodic in x and y,",
        "flat walls at the bottom and top of z, a buoyant weight Δρ v_i g on every droplet, and",
        "droplet–wall Princen contacts. Regenerate this page, its table and figures with",
        f"`python benchmarks/column.py` (`--replot` redraws from {_shown(RESULTS)}).",
        f"Measured on: {data['machine']}.",
        "",
        "## Model",
        "",
        "* **Body force.** w_i = Δρ v_i g towards the bottom wall, g = `body_force_g` × 9.80665 m/s².",
        "  Reduced, w_i = Bo · v̂_i with the Bond number Bo = Δρ g ⟨R⟩²/σ (0.0139 for the",
        "  experiment's droplets at 6000 g). Δρ = `material.density_difference_kg_per_m3`, default",
        "  160 kg/m³ — silicone oil (0.97 g/cm³) in an index-matched water–glycerol phase",
        "  (~1.13 g/cm³); an assumption, the paper does not give it. Creaming droplets rise against the",
        "  top of the tube; the column is drawn the other way up (the wall they press on is z = 0).",
        "* **Walls.** A droplet at distance h < R from a wall touches it like its mirror image: overlap",
        "  δ = 2(R − h), R̃ = R, A = π R δ = 2π R (R − h), f = σ R̃ (A/R̃²)^α. The facet on a flat",
        "  wall carries the same Laplace pressure as a facet between two equal droplets (the",
        "  R_j → ∞ limit of R̃ = 2R_iR_j/(R_i+R_j) would instead halve it). Energy f δ/(2(α+1)),",
        "  so the force is −∂U/∂z (tests/test_column.py checks it by autodiff at α = 1 and 1.5).",
        "* **Geometry.** Cross-section W × W (`state.column_width_um`; default the side of a cube",
        "  holding the droplets at φ = 0.64), wall height H holding them at",
        "  `run.initial_volume_fraction`; the periodic box along z is H plus a gap wider than any",
        "  pair cutoff, so nothing interacts through it. The random start fills the column between",
        "  the walls and FIRE settles it at fixed box until every droplet balances contacts, walls",
        "  and weight (max_i |F_i|/⟨f⟩ < run.tolerance).",
        "* **Only what is called for.** Without `body_force_g` none of this is built: the",
        "  problem's term list is `contacts, box` and the compiled force function is the same",
        "  whatever Δρ says (tests/test_column.py compares jaxprs); the timing is",
        "  `python benchmarks/options_cost.py` (docs/performance.md).",
        "",
        "## Observables (`jamjax.column`)",
        "",
        "* `profile(p)`: per slab of one mean diameter, φ (exact sphere–slab volumes), Z (non-rattlers,",
        "  wall contacts included), σ_zz by the method of planes (normal force per area carried across",
        "  the plane by the contacts that cross it), the slab stress (Irving–Kirkwood: each contact's",
        "  b ⊗ f shared among the slabs its branch crosses), its trace/3 (local isotropic pressure)",
        "  and σ_xx/σ_zz, the mean contact force. Depth is measured from the free surface (the top",
        "  where φ last exceeds half its lower-column median).",
        "* `hydrostatic_check(p)`: σ_zz against Π(z) = Δρ g ∫_z φ dz' (the droplet volume above the",
        "  plane, cut droplets split, per area), both averaged over one-diameter windows, from two",
        "  diameters below the free surface to the wall. The continuum law is coarse-grained: on a",
        "  single plane the two differ by the layering of the droplets the plane cuts",
        "  (`plane_max_deviation`, reported beside it). σ_zz itself equals the weight of the droplets",
        "  above the plane to the force residual (`force_balance`).",
        "* `slab_forces(p, Π)`: the contacts whose midpoints lie in a 2-diameter slab centred where",
        "  Δρ g ∫ φ dz = Π; forces normalised by the mean expected at each contact's own depth",
        "  (⟨f⟩ ∝ Π(z): Π changes by ~±40 % across such a slab at 6000 g), and the paper's Gamma fit.",
        "* `jamjax jam centrifuge` writes a `column` block in summary.json (geometry, profile,",
        "  hydrostatic check, the slab at `output.slab_pressure_Pa`, default 125 Pa; `pressure_Pa`",
        "  is the pressure on the bottom wall and `fit_n` the slab's), wall contacts and weights in",
        "  contacts.npz, `profile.png`, the slab's `pf.png` and the force network.",
        "",
        f"## Results: {data['g']:g} g, N = {data['n']}, {len(cs)} seeds",
        "",
        "| seed | steps | wall s | surface µm | Π bottom Pa | hydrostatic max | median | single plane | slab depth µm | slab φ | slab Z | slab n |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in cs:
        lines.append(f"| {r['seed']} | {r['steps']} | {r['wall_s']:.0f} | {r['surface_um']:.1f} | "
                     f"{r['bottom_pressure_Pa']:.0f} | {r['hydrostatic_max']:.2%} | "
                     f"{r['hydrostatic_median']:.2%} | {r['hydrostatic_plane_max']:.1%} | "
                     f"{r['slab_depth_um']:.1f} | {r['slab_phi']:.4f} | {r['slab_Z']:.3f} | "
                     f"{r['slab_n']:.3f} ± {r['slab_n_err']:.3f} |")
    lines += [
        "",
        f"Periodic `experiment` preset at the same Π = {data['slab_pressure_Pa']:g} Pa, same seeds: "
        + ", ".join(f"φ = {r['phi']:.4f}, Z = {r['Z']:.3f}, n = {r['n']:.3f} ± {r['n_err']:.3f}" for r in per)
        + ".",
        "",
        "| | column slab at 125 Pa | periodic `experiment`, 125 Pa |",
        "|---|---|---|",
        f"| φ (mean ± sd over seeds) | {a['column_slab_phi'][0]:.4f} ± {a['column_slab_phi'][1]:.4f} | "
        f"{a['periodic_phi'][0]:.4f} ± {a['periodic_phi'][1]:.4f} |",
        f"| Z (non-rattlers) | {a['column_slab_Z'][0]:.3f} ± {a['column_slab_Z'][1]:.3f} | "
        f"{a['periodic_Z'][0]:.3f} ± {a['periodic_Z'][1]:.3f} |",
        f"| pooled P(f) fit n | {a['pooled_column_n'][0]:.3f} ± {a['pooled_column_n'][1]:.3f} "
        f"({a['pooled_column_n'][2]} forces) | {a['pooled_periodic_n'][0]:.3f} ± "
        f"{a['pooled_periodic_n'][1]:.3f} ({a['pooled_periodic_n'][2]} forces) |",
        "",
        f"Two-sample KS test of the pooled normalised forces: D = {a['ks_statistic']:.3f}, "
        f"p = {a['ks_pvalue']:.2g}. The slab's n scatters between seeds by "
        f"{np.std([r['slab_n'] for r in cs], ddof=1):.2f} (its ~1 300 forces are few, and "
        "correlated); the paper's experiment: n = 0.9 (docs/paper.md).",
        "",
        "![column profiles](figures/column_profile.png)",
        "",
        "![slab P(f)](figures/column_slab_pf.png)",
        "",
        "## Limits",
        "",
        "* A column is jammed one replica at a time (`jamjax.jam`); `ensemble` and `sweep` refuse it",
        "  (its wall height and Bond number are compile-time constants of the problem).",
        "* FIRE only: `damped_md` with a body force is refused (the strain cycles of that protocol",
        "  have no meaning at fixed walls).",
        "* The settling is a quench from a random start, not creaming dynamics: no size segregation",
        "  by creaming speed is modelled.",
        "* The slab at 125 Pa lies only a few droplet diameters below the free surface at 6000 g",
        "  with Δρ = 160 kg/m³; a smaller Δρ or g puts it deeper (Π grows as Δρ g φ h).",
    ]
    (ROOT / "docs" / "column.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--g", type=float, default=6000.0)
    ap.add_argument("--slab-pressure", type=float, default=125.0)
    ap.add_argument("--replot", action="store_true", help="table and figures from the saved JSON")
    results_option(ap, "column.json")
    args = ap.parse_args()
    global RESULTS
    RESULTS = results_file(args, "column.json", read=args.replot)
    if args.replot:
        data = json.loads(RESULTS.read_text())
    else:
        data = run(args)
    report(data)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(data))
    plot(data)
    write_doc(data)
    print(f"wrote {RESULTS}, docs/column.md, docs/figures/column_profile.png, "
          "column_slab_pf.png")


if __name__ == "__main__":
    main()
