"""docs/paper.md: every quantitative statement of Brujić et al. (2003) against jamjax's figure.

Reads the results of the scripts that produce them (each row names its command):
benchmarks/results/<machine>/{core_figures,sweep_figures,theory_population,inference_fits,
microscope_comparison,microscope_inference,damped_md,column}.json (the kept one of each:
machine.kept_results); the microscope section is written by paper_microscope.py.

    python benchmarks/paper_table.py                  # rewrites docs/paper.md and docs/results.md (no simulation)
    python benchmarks/paper_table.py --results-only   # docs/results.md alone
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from machine import kept_results
from paper_microscope import section, table_rows

ROOT = Path(__file__).resolve().parents[1]


def load(name):
    path = kept_results(name)
    return json.loads(path.read_text()) if path.exists() else None


def pm(x, digits=3):
    if x is None:
        return "—"
    m, s = x
    if s is None or (isinstance(s, float) and math.isnan(s)):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {s:.{digits}f}"


def main():
    core = load("core_figures.json")
    sweep = load("sweep_figures.json")
    theory = load("theory_population.json")
    fits = load("inference_fits.json")
    md = load("damped_md.json")
    column = load("column.json")
    comp = load("microscope_comparison.json")
    seen_fits = load("microscope_inference.json")
    rows = []

    def row(claim, paper, ours, command):
        rows.append(f"| {claim} | {paper} | {ours} | `{command}` |")

    # the force law
    sigma = 9.8e-3
    row("Princen force f = (σ/R̃)·A; small deformations A = π R̃ δ", "f = π σ δ",
        f"f = π σ δ to 1e-12 (δ = 0.05 µm: f = {math.pi * sigma * 0.05e-6:.3e} N); force = −∇U and "
        "P = −dU/dV by autodiff", "python -m pytest tests/test_physics.py")
    # the experiment
    if core:
        exp = [r for r in core["rows"] if r["case"].startswith("experiment")]
        if exp:
            ns = [r["fit_n"] for r in exp]
            n_mean = sum(ns) / len(ns)
            n_sd = (sum((x - n_mean) ** 2 for x in ns) / max(len(ns) - 1, 1)) ** 0.5
            row("Experiment: P(f) ∝ f^n e^{−(n+1) f/f̄}, 1234 forces of 450 droplets, Π ≈ 125 Pa",
                "n = 0.9, coefficient 1.9",
                f"`experiment` preset (N = 2000, Gaussian 3.4 ± 1.44 µm, 125 Pa, α = 1): n = "
                f"{n_mean:.2f} ± {n_sd:.2f} over {len(ns)} seeds (coefficient {n_mean + 1:.2f}); "
                f"φ = {exp[0]['phi']:.3f}, Z = {exp[0]['Z_no_rattlers']:.2f} — every contact of the "
                "whole packing; seen as the microscope saw it, next row",
                "python benchmarks/core_figures.py")
    for claim, paper, ours, command in table_rows(comp, seen_fits):
        row(claim, paper, ours, command)
    row("Simulation set-up: N = 2000 in a periodic cube; 1000 × 1.05 µm + 1000 × 0.95 µm; "
        "Gaussian ⟨R⟩ = 3.4 µm, sd 1.44 µm, truncated to [1, 6.6] µm", "as stated",
        "presets `bidisperse`, `polydisperse` (exact counts 1000/1000; truncated normal per seed)",
        "python -m pytest tests/test_scene.py")
    if sweep:
        for preset in ("bidisperse", "polydisperse"):
            pts = sweep["presets"][preset]["points"]
            lo, hi = pts[0], pts[-1]
            row(f"{preset}: Π from 1 Pa to 1 kPa", "Π = 1 Pa … 1 kPa",
                ", ".join(f"{p['pressure_Pa']:g} Pa: φ = {pm(p['phi'])}" for p in pts),
                "python benchmarks/sweep_figures.py")
            row(f"{preset}: near jamming φ ≈ 0.64 and ⟨N⟩ ≈ 6", "φ ≈ 0.64, Z ≈ 6",
                f"Π = {lo['pressure_Pa']:g} Pa: φ = {pm(lo['phi'])}, Z = {pm(lo['Z_no_rattlers'])} "
                f"(rattlers removed; {sweep['presets'][preset].get('seeds', sweep['seeds'])} seeds, N = {sweep['n']})",
                "python benchmarks/sweep_figures.py")
            row(f"{preset}: Z rises with Π", "Z > 6 at high Π",
                f"Π = {hi['pressure_Pa']:g} Pa: Z = {pm(hi['Z_no_rattlers'])}",
                "python benchmarks/sweep_figures.py")
            tail = ", ".join(f"{p['pressure_Pa']:g} Pa: n = {p['pooled_fit_n'][0]:.2f}, tail {p['tail_depletion']:.2f}"
                             for p in pts)
            claim = ("bidisperse: P(f) Gaussian-like at high Π" if preset == "bidisperse"
                     else "polydisperse: P(f) loses its exponential tail at high Π")
            row(claim, "qualitative", f"pooled fit n and tail depletion (observed / fitted-Gamma count "
                f"above 3⟨f⟩; 1 = exponential tail): {tail}", "python benchmarks/sweep_figures.py")
    if md:
        f, d = md["summary"]["fire"], md["summary"]["damped_md"]
        row("Simulation protocol: MD with viscous drag, compress/expand cycles, then the target stress",
            "as stated (φ, Z not tabulated per protocol)",
            f"`run.protocol = \"damped_md\"`, bidisperse N = {md['n']}, {md['pressure_Pa']:g} Pa, "
            f"{len(md['rows']) // 2} seeds: φ = {pm(d['phi'], 4)}, Z = {pm(d['Z_no_rattlers'])}, "
            f"n = {pm(d['n'], 2)}; FIRE from the same starts φ = {pm(f['phi'], 4)}, "
            f"Z = {pm(f['Z_no_rattlers'])}, n = {pm(f['n'], 2)} ({d['steps'][0] / f['steps'][0]:.0f}x the steps)",
            "python benchmarks/damped_md.py")
    if column and "aggregate" in column:
        a, cs = column["aggregate"], column["columns"]
        row("Experiment: the emulsion is compressed by creaming and centrifugation (6000 g, 8000 g), "
            "so the osmotic pressure grows with depth; Π ≈ 125 Pa where the forces were measured",
            "Π(h) = Δρ g ∫ φ dh (not tabulated)",
            f"`centrifuge` preset ({column['g']:g} g, N = {column['n']}, {len(cs)} seeds, walls along z): "
            f"σ_zz = Δρ g ∫φ dz within {a['hydrostatic_max_over_seeds']:.1%} (one-diameter windows); "
            f"bottom Π = {min(r['bottom_pressure_Pa'] for r in cs):.0f}–{max(r['bottom_pressure_Pa'] for r in cs):.0f} Pa; "
            f"slab at {column['slab_pressure_Pa']:g} Pa ({cs[0]['slab_depth_um']:.0f} µm deep): φ = "
            f"{pm(a['column_slab_phi'], 4)}, Z = {pm(a['column_slab_Z'])}, pooled n = "
            f"{a['pooled_column_n'][0]:.2f} ± {a['pooled_column_n'][1]:.2f}; periodic `experiment` at the same Π: "
            f"φ = {pm(a['periodic_phi'], 4)}, Z = {pm(a['periodic_Z'])}, n = {a['pooled_periodic_n'][0]:.2f} ± "
            f"{a['pooled_periodic_n'][1]:.2f}; KS p = {a['ks_pvalue']:.2g}",
            "python benchmarks/column.py")
    if core:
        aniso = [r["stress_anisotropy"] for r in core["rows"] if r.get("stress_anisotropy") is not None]
        if aniso:
            row("Average stress is isotropic", "isotropic",
                f"‖σ − P·1‖/P = {min(aniso):.3f} … {max(aniso):.3f} per packing (N = 2000)",
                "python benchmarks/core_figures.py")
        res = [r["max_force_residual"] for r in core["rows"]]
        row("Forces on every droplet balance (the paper's check of its model)", "balanced",
            f"max_i ‖Σ_j f_ij‖/⟨f⟩ ≤ {max(res):.1e} in every packing", "python benchmarks/core_figures.py")
    if theory:
        paper = {r["N"]: r for r in theory.get("paper_family", [])}
        variant = {r["N"]: r for r in theory.get("lambda2_variant", [])}
        M = theory.get("parameters", {}).get("population")
        if 4 in paper:
            r4 = paper[4]
            row("Theory, N = 4: P(f) = (2/√π) f^{1/2} p^{−3/2} e^{−f/p}", "exact",
                f"population dynamics of f = λ1² f1 + λ2² f2 + λ3² f3 (M = {M:,}): n = {r4['n']:.4f} ± "
                f"{r4['n_err']:.4f} (0.5 exact), KS distance {r4['ks_distance']:.4f} (noise floor "
                f"{r4['ks_noise_floor']:.4f}), mean factor {r4['mean_factor']:.5f} ± {r4['mean_factor_err']:.5f}",
                "python benchmarks/theory_population.py")
        if paper:
            measured = "; ".join(f"N = {N}: {paper[N]['n']:.3f} ± {paper[N]['n_err']:.3f} (exact {1 / (N - 2):.3f})"
                                 for N in sorted(paper))
            worst = max(paper[N]["ks_distance"] / paper[N]["ks_noise_floor"] for N in paper)
            n3 = f"; N = 3 gives n = {paper[3]['n']:.2f}, the paper's 2D model, vs the experiment's 0.9" if 3 in paper else ""
            row("Theory, general N: P(f) ∝ f^{1/(N−2)} e^{−f/p}", "n = 1/(N − 2)",
                "exact fixed point of f = Σ_{i<N} λ_i^{N−2} f_i (keeps the mean; N = 4 is the paper's λ² equation; "
                "proof in docs/theory.md); population dynamics, no renormalisation: " + measured +
                f"; KS distance ≤ {worst:.2f}× its noise floor" + n3, "python benchmarks/theory_population.py")
        if variant:
            fitted = ", ".join(f"{variant[N]['n']:.2f}" for N in sorted(variant) if N >= 5)
            row("(beyond the paper) λ² kept for every N, N − 1 forces, mean renormalised", "—",
                "a different map: Gamma only at N = 4; N = 5…8 fit n = " + fitted + " (variance 4/(5N − 14), "
                "small-f exponent (N − 3)/2, KS distance up to "
                f"{max(variant[N]['ks_distance'] / variant[N]['ks_noise_floor'] for N in variant if N >= 5):.0f}× "
                "its noise floor: not Gamma)", "python benchmarks/theory_population.py")
    if fits:
        areas = [r for r in fits["rows"] if r["observation"] == "areas"]
        if areas:
            row("Force law from the data (beyond the paper): α by gradients through jammed states",
                "Princen α = 1 assumed",
                "; ".join(f"α_true {r['alpha_true']:g} → {r['alpha']:.3f} ± {r['alpha_err']:.3f}" for r in areas)
                + " (areas)", "python benchmarks/inference_fits.py")
    text = ["# The paper against jamjax",
            "",
            "Brujić, Edwards, Hopkinson & Makse, *Measuring the distribution of interdroplet forces in "
            "a compressed emulsion system*, Physica A 327, 201 (2003). Each row: what the paper says, "
            "what jamjax measures, and the command that produced it (regenerate this page with "
            "`python benchmarks/paper_table.py`).",
            ""]
    machines = {d["machine"] for d in (core, sweep, fits, md, column, theory, comp, seen_fits)
                if d and "machine" in d}
    if machines:
        text += [f"Measured on: {'; '.join(sorted(machines))}.", ""]
    text += ["| statement | paper | jamjax | command |", "|---|---|---|---|", *rows, ""]
    text += section(comp, seen_fits)
    (ROOT / "docs" / "paper.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))


def results_page():
    """docs/results.md: the core presets (core_figures.json), one row per case, mean ± sd over
    seeds, and the per-seed table."""
    core = load("core_figures.json")
    if not core:
        return
    import numpy as np

    stat = lambda xs: (float(np.mean(xs)), float(np.std(xs, ddof=1)) if len(xs) > 1 else None)  # noqa: E731
    cases = {}
    for r in core["rows"]:
        cases.setdefault(r["case"], []).append(r)
    out = ["# The presets jammed with the default protocol",
           "",
           "`python benchmarks/core_figures.py` (each run a separate `jamjax jam` process, the default "
           f"engine (numba, one core), import and compilation included in the wall time; regenerate this page with "
           f"`python benchmarks/paper_table.py`). Measured on: {core['machine']}. float64, "
           "run.tolerance = 1e-8 (force residual relative to ⟨f⟩ and |P/Π − 1|).",
           "",
           "| case | seeds | converged | φ | Z (no rattlers) | rattlers | n (fit) | tail slope | stress anisotropy | steps (median) | wall s (median) |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for case, rs in cases.items():
        med = lambda k: sorted(r[k] for r in rs)[len(rs) // 2]  # noqa: E731
        out.append(f"| {case} | {len(rs)} | {sum(r['converged'] for r in rs)}/{len(rs)} | "
                   f"{pm(stat([r['phi'] for r in rs]), 4)} | {pm(stat([r['Z_no_rattlers'] for r in rs]))} | "
                   f"{pm(stat([r['rattler_fraction'] for r in rs]))} | {pm(stat([r['fit_n'] for r in rs]))} | "
                   f"{pm(stat([r['tail_slope'] for r in rs]), 2)} | "
                   f"{pm(stat([r['stress_anisotropy'] for r in rs]))} | {med('steps')} | {med('wall_s'):.0f} |")
    out += ["", "Per run:", "",
            "| command | steps | wall s | φ | Z (no rattlers) | \|P/Π − 1\| | max residual | n |",
            "|---|---|---|---|---|---|---|---|"]
    for r in core["rows"]:
        out.append(f"| `{r['command']}` | {r['steps']} | {r['wall_s']:.1f} | {r['phi']:.4f} | "
                   f"{r['Z_no_rattlers']:.3f} | {abs(r['pressure_Pa'] / r['pressure_target_Pa'] - 1):.1e} | "
                   f"{r['max_force_residual']:.1e} | {r['fit_n']:.3f} ± {r['fit_n_err']:.3f} |")
    figs = sorted({r["case"].split()[0] + ("_" + r["case"].split()[1] if len(r["case"].split()) > 1 else "")
                   for r in core["rows"]})
    out += ["", "P(f) and force networks of seed 0 (from the same runs):", ""]
    for f in figs:
        out += [f"![{f} P(f)](figures/{f}_pf.png)", f"![{f} network](figures/{f}_network.png)", ""]
    (ROOT / "docs" / "results.md").write_text("\n".join(out) + "\n")


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description="docs/paper.md and docs/results.md from the kept results "
                                 "(no simulation)")
    ap.add_argument("--results-only", action="store_true", help="docs/results.md alone")
    if not ap.parse_args().results_only:
        main()
    results_page()
