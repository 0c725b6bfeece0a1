"""The microscope section of docs/paper.md (called by paper_table.py): the experiment against
jamjax's packings seen the way it saw them, from benchmarks/results/<machine>/microscope_comparison.json,
microscope_inference.json and joint_fit.json."""

from __future__ import annotations

import json
import math

import numpy as np
from joint_fit import row_summary
from machine import kept_results

COMPARE = "python benchmarks/microscope_comparison.py"
INFER = "python benchmarks/microscope_inference.py"
JOINT = "python benchmarks/joint_fit.py"


def _joint():
    path = kept_results("joint_fit.json")
    if not path.exists():
        return None
    rows = [r for r in json.loads(path.read_text())["rows"] if "error" not in r]
    return {"machine": json.loads(path.read_text())["machine"], "rows": rows}


def _pm(x, d=2):
    if x is None or x[0] is None:
        return "—"
    return f"{x[0]:.{d}f}" if x[1] is None else f"{x[0]:.{d}f} ± {x[1]:.{d}f}"


def table_rows(comp, inf):
    """Rows (claim, paper, jamjax, command) for the main table."""
    out = []
    if comp:
        r = next(r for r in comp["rows"]["pressure"] if r["pressure_Pa"] == 125.0)
        out.append((
            "Experiment, seen as its microscope saw it (76.3 × 76.3 × 23.6 µm, facets ≥ 2 voxels, "
            "area and radius errors, Princen forces, both fits)",
            "n = 0.9; 1234 forces of 450 droplets (5.5 per droplet)",
            f"`experiment` preset at 125 Pa through microscope `paper` ({len(comp['seeds'])} seeds, "
            f"N = 2000): n = {_pm(r['fit_n'])} (max. likelihood), {_pm(r['fit_n_lsq'])} (least squares "
            f"on the histogram); {_pm(r['n_forces_seen'], 0)} forces of {_pm(r['n_droplets_seen'], 0)} "
            f"droplets ({_pm(r['forces_per_droplet'])} per droplet); every contact: n = "
            f"{_pm(r['all_fit_n'])}, Z = {_pm(r['all_Z'])}. The detection limit is an assumption "
            "(see the microscope section below)", COMPARE))
        out.append(("Experiment: φ = 0.90 at Π ≈ 125 Pa", "φ = 0.90",
                    f"φ seen = {_pm(r['phi_seen'], 3)} at 125 Pa; 0.90 is reached only between 500 "
                    "and 1000 Pa (below) — still disagrees", COMPARE))
    jf = _joint()
    table = [r for r in (jf or {"rows": []})["rows"] if r["part"] == "table"]
    if table:
        cover = _coverage(table)
        out.append(("(beyond the paper) α and Π together from one confocal volume: the droplets' "
                    "force balance (no Π in it) and the areas, through the microscope",
                    "Princen α = 1 assumed; Π ≈ 125 Pa from creaming",
                    f"α_true ∈ {{1, 1.25, 1.5}} × Π_true ∈ {{62.5, 125, 250}} Pa, N = "
                    f"{table[0]['n']}, 2 volumes of data, 4 replicas, started at α = 1, 125 Pa: the "
                    f"truth within 2σ in {cover['alpha']}/{cover['n']} rows for α and "
                    f"{cover['pressure']}/{cover['n']} for Π; α ± {_median(table, 'alpha_err'):.3f}, "
                    f"Π ± {_median(table, 'pressure_rel'):.0%} (medians)", JOINT))
    if inf:
        rows = inf["rows"]
        through = [x for x in rows if x["fit"] == "through paper"]
        if through:
            out.append(("(beyond the paper) α from areas seen through the microscope",
                        "Princen α = 1 assumed",
                        "; ".join(f"α_true {x['alpha_true']:g} → {x['alpha']:.3f} ± {x['alpha_err']:.3f}"
                                  for x in through) + f" (N = {inf['n']}, 4 + 4 replicas)", INFER))
    return out


def section(comp, inf):
    """The microscope section: markdown lines."""
    if not comp:
        return []
    e = comp["experiment"]
    lines = ["## The experiment as its microscope saw it",
             "",
             f"`{COMPARE}` (N = 2000, seeds {comp['seeds']}, mean ± standard error over seeds; "
             f"{comp['machine']}, {comp['wall_s']:.0f} s). Each packing is recorded by "
             "`jamjax.observe(packing, \"paper\")`: the paper's 76.3 × 76.3 × 23.6 µm volume, droplets "
             "located by their centres, facets of two located droplets cut by the volume's edges, "
             "a detection limit of 2 voxels (0.30 × 0.30 × 0.37 µm), the voxel grid's error on the "
             "areas and a 0.03 µm error on the radii, Princen forces on the measured values, and "
             "both fits: maximum likelihood (ML) and least squares on the histogram of f/⟨f⟩ "
             "(LSQ; 20 bins of 0.2 f̄ over [0, 4 f̄]). \"every contact\": all force-bearing "
             "contacts of the whole packing, exactly. `jamjax observe DIR --out OBS` does the same "
             "to a `jamjax jam` result.",
             "",
             "| case | droplets seen | forces seen | forces per droplet | n seen (ML) | n seen (LSQ) | "
             "φ seen | n, every contact | Z, every contact |",
             "|---|---|---|---|---|---|---|---|---|",
             f"| **the experiment** (Π ≈ 125 Pa) | {e['n_droplets_seen']} | {e['n_forces_seen']} | "
             f"{e['forces_per_droplet']:.2f} | {e['fit_n']} (fit method not stated) | | "
             f"{e['phi_seen']:.2f} | | |"]

    def line(label, r):
        lines.append(f"| {label} | {_pm(r['n_droplets_seen'], 0)} | {_pm(r['n_forces_seen'], 0)} | "
                     f"{_pm(r['forces_per_droplet'])} | {_pm(r['fit_n'])} | {_pm(r['fit_n_lsq'])} | "
                     f"{_pm(r['phi_seen'], 3)} | {_pm(r['all_fit_n'])} | {_pm(r['all_Z'])} |")

    rows = comp["rows"]
    for r in rows["pressure"]:
        line(f"`experiment` preset, {r['pressure_Pa']:g} Pa", r)
    for r in rows["limit"]:
        line(f"125 Pa, detection limit {r['detection_limit_voxels']:g} voxels", r)
    for r in rows.get("effects", []):
        line(f"125 Pa, {r['change']}", r)
    for r in rows["size_range"]:
        line(f"125 Pa, radii truncated at {r['max_um']:g} µm", r)
    for r in rows["bidisperse"]:
        line(f"`bidisperse` at the experiment's p̂ = {comp['experiment_reduced_pressure']:.4f} "
             f"({r['pressure_Pa']:.0f} Pa), microscope {r['microscope']}", r)
    for r in rows["polydispersity"]:
        line(f"`{r['preset']}` near jamming (p̂ = 1e-3, {r['pressure_Pa']:.3g} Pa), microscope "
             f"{r['microscope']}", r)
    lines += ["", "![n, φ and forces per droplet seen](figures/microscope_comparison.png)",
              "![a slice of the imaged volume](figures/microscope_slice.png)",
              "![P(f) seen](figures/microscope_pf.png)", ""]

    p125 = next(r for r in rows["pressure"] if r["pressure_Pa"] == 125.0)
    lim = {r["detection_limit_voxels"]: r for r in rows["limit"]}
    sizes = {r["max_um"]: r for r in rows["size_range"]}
    poly = {(r["preset"], r["microscope"]): r for r in rows["polydispersity"]}
    bid = rows["bidisperse"]
    lines += [
        "What this says:",
        "",
        f"* **n agrees once the packing is seen the same way.** Every contact gives n = "
        f"{_pm(p125['all_fit_n'])}; the microscope gives {_pm(p125['fit_n'])} (ML) and "
        f"{_pm(p125['fit_n_lsq'])} (LSQ) against the paper's 0.9. Almost all of the change is the "
        f"detection limit: with none, n seen is {_pm(lim[0.0]['fit_n'])}; 1, 2, 3, 4 voxels give "
        + ", ".join(_pm(lim[v]["fit_n"]) for v in (1.0, 2.0, 3.0, 4.0) if v in lim) +
        ". The paper gives no limit, so the agreement at 2 voxels (≈ the confocal's lateral "
        "resolution) is consistent, not a measurement of the limit: the experiment's n is as "
        "much a property of its threshold as of the packing. "
        + ("Without the edge cuts, the area errors or the radius errors n seen is "
           + ", ".join(f"{_pm(r['fit_n'])} ({r['change']})" for r in rows["effects"]) + "."
           if rows.get("effects") else ""),
        f"* **Forces per droplet**: {_pm(p125['forces_per_droplet'])} seen at 125 Pa against the "
        f"paper's {e['forces_per_droplet']:.2f}, from Z = {_pm(p125['all_Z'])} in the packing: the "
        "volume's edges cut a droplet's contacts with droplets whose centres lie outside, and the "
        "limit removes the smallest facets. Without a limit: "
        f"{_pm(lim[0.0]['forces_per_droplet'])}. Close, not equal: a 1-voxel limit would match "
        f"better ({_pm(lim[1.0]['forces_per_droplet'])}) but gives n = {_pm(lim[1.0]['fit_n'])}.",
        f"* **φ still disagrees.** φ seen is {_pm(p125['phi_seen'], 3)} at 125 Pa (the voxel grid "
        "counts a droplet's overlap for both droplets, as a deformed droplet keeps its volume; the "
        "union of the spheres is a little lower). The paper's 0.90 is reached only between 500 Pa "
        "(" + _pm(next(r for r in rows['pressure'] if r['pressure_Pa'] == 500.0)['phi_seen'], 3) +
        ") and 1000 Pa (" + _pm(next(r for r in rows['pressure'] if r['pressure_Pa'] == 1000.0)['phi_seen'], 3) +
        "). Either the experiment's Π was several times 125 Pa (its Π comes from the creaming "
        "height and centrifugation, not a measurement at the imaged spot), or its image analysis "
        "overestimates φ (a threshold on blurred, dyed droplets assigns boundary voxels to the oil), "
        "or the droplets are not the frictionless, volume-conserving spheres jamjax simulates. "
        "At 500–1000 Pa, n seen is " + ", ".join(
            _pm(next(r for r in rows['pressure'] if r['pressure_Pa'] == P)['fit_n']) for P in (500.0, 1000.0))
        + " and forces per droplet " + ", ".join(
            _pm(next(r for r in rows['pressure'] if r['pressure_Pa'] == P)['forces_per_droplet']) for P in (500.0, 1000.0))
        + ": there the facets per droplet exceed the paper's 5.5 and n falls below its 0.9, so "
        "no single Π matches φ, n and the facet count together with this microscope.",
        f"* **The size range** (Gaussian truncated at 6.6 µm, the simulations', against 10 µm, the "
        f"experiment's range): n seen {_pm(sizes[6.6]['fit_n'])} against {_pm(sizes[10.0]['fit_n'])}, "
        f"every contact {_pm(sizes[6.6]['all_fit_n'])} against {_pm(sizes[10.0]['all_fit_n'])}: no "
        "difference within the errors.",
        f"* **The bidisperse emulsion at the experiment's reduced pressure** (the paper's closing "
        f"remark): every contact gives n = {_pm(bid[2]['all_fit_n'])} (Z = {_pm(bid[2]['all_Z'])}). "
        f"Its droplets are 3.4 times smaller than the experiment's, so the paper's voxels see only "
        f"its largest facets (n = {_pm(bid[0]['fit_n'])}: meaningless); the same instrument scaled "
        f"to the droplet size sees n = {_pm(bid[1]['fit_n'])} with "
        f"{_pm(bid[1]['forces_per_droplet'])} forces per droplet.",
        "* **Polydispersity, stated plainly.** The paper says P(f) is not sensitive to "
        "polydispersity. Near jamming (p̂ = 1e-3, N = 2000, "
        f"{len(comp['seeds'])} seeds, every contact) jamjax finds n = "
        f"{_pm(poly[('bidisperse', 'ideal')]['fit_n'])} for the bidisperse emulsion and "
        f"{_pm(poly[('polydisperse', 'ideal')]['fit_n'])} for the polydisperse one (standard "
        "errors over seeds; the Fisher error of one packing is "
        f"{poly[('bidisperse', 'ideal')]['fit_n_err_fisher']:.3f} and "
        f"{poly[('polydisperse', 'ideal')]['fit_n_err_fisher']:.3f}), and at the "
        f"experiment's p̂ {_pm(bid[2]['all_fit_n'])} against {_pm(p125['all_fit_n'])}: the "
        "shape of P(f) does depend on polydispersity in jamjax, at both pressures. Seen through "
        "the microscope (scaled to the droplet size for the bidisperse one) at the experiment's p̂ "
        f"they still differ: {_pm(bid[1]['fit_n'])} against {_pm(p125['fit_n'])}. The paper's "
        "statement rests on simulations it does not tabulate; jamjax contradicts it.",
        ""]
    if inf:
        lines += ["### α through the microscope",
                  "",
                  f"`{INFER}` ({inf['machine']}): data = 4 packings of the `experiment` preset "
                  f"(N = {inf['n']}, 125 Pa; seeds 100–103) at α_true, seen through `paper`; fits "
                  "with 4 other replicas from α = 1.25 (`fit_alpha(..., microscope=\"paper\")`, "
                  "i.e. `jamjax fit-alpha --microscope paper`).",
                  "",
                  "| α_true | fit | α | bias | iterations | fitted Π (Pa) |",
                  "|---|---|---|---|---|---|"]
        for r in inf["rows"]:
            P = ("" if r.get("fitted_pressure_Pa") is None else
                 f"{r['fitted_pressure_Pa']:.0f} ± {r['fitted_pressure_err_Pa']:.0f} (correlation "
                 f"with α {r['alpha_pressure_correlation']:.2f})")
            if r.get("alpha") is None:
                lines.append(f"| {r['alpha_true']:g} | {r['fit']} | failed (see below) | | | |")
                continue
            lines.append(f"| {r['alpha_true']:g} | {r['fit']} | {r['alpha']:.3f} ± {r['alpha_err']:.3f} | "
                         f"{r['bias']:+.3f} | {r['iterations']} | {P} |")
        def bias(label):
            return "; ".join(f"α_true {r['alpha_true']:g}: {r['bias']:+.3f} ± {r['alpha_err']:.3f}"
                             for r in inf["rows"] if r["fit"] == label and r.get("alpha") is not None)

        wrong = [r for r in inf["rows"] if r["fit"].startswith("through paper, Pi x")]
        joint = [r for r in inf["rows"] if "fitted" in r["fit"]]
        text = ("Through the microscope α comes back within its error (" + bias("through paper")
                + "). Ignoring the microscope — the seen areas compared with every simulated "
                "contact — costs little here (" + bias("ignoring the microscope") + "): the "
                "areas fix α through their scale against σ and Π (δ/R̃ ∝ p̂^{1/α}), which the "
                "detection limit shifts by a few per cent only.")
        if wrong:
            text += (" A wrong Π costs much more: " + "; ".join(
                f"Π × {r['pressure_Pa'] / 125.0:g} gives α = {r['alpha']:.3f} ({r['bias']:+.3f})"
                for r in wrong) + " — the experiment's uncertain Π, not its microscope, limits "
                "what its areas say about α.")
        for r in joint:
            if r.get("alpha") is not None:
                text += (f" Fitting Π too (`--fit-pressure`, from α = 1.25 and 2 Π = 250 Pa): α = "
                         f"{r['alpha']:.3f} ± {r['alpha_err']:.3f}, Π = "
                         f"{r['fitted_pressure_Pa']:.0f} ± {r['fitted_pressure_err_Pa']:.0f} Pa "
                         f"(correlation {r['alpha_pressure_correlation']:.2f}): the droplets' force "
                         "balance fixes α (next section).")
        lines += ["", text, ""]
    return lines + joint_section(_joint())


def _coverage(rows) -> dict:
    """How many rows hold the truth within 2σ, for α and for Π."""
    za = [abs(row_summary(r)[0]) for r in rows]
    zp = [abs(row_summary(r)[1]) for r in rows]
    return {"n": len(rows), "alpha": sum(z <= 2 for z in za), "pressure": sum(z <= 2 for z in zp),
            "both": sum(a <= 2 and p <= 2 for a, p in zip(za, zp))}


def _median(rows, key) -> float:
    if key == "pressure_rel":
        return float(np.median([r["pressure_err_Pa"] / r["pressure_fit_Pa"] for r in rows]))
    return float(np.median([r[key] for r in rows]))


def joint_section(jf) -> list[str]:
    """α and Π together (benchmarks/joint_fit.py): the force balance against the geometric
    observables, the joint fit over a grid of (α, Π), its identifiability, the error against
    the droplets seen whole, what the paper's own counts could say, and the fit's cost."""
    if not jf:
        return []
    rows = jf["rows"]
    bal = [r for r in rows if r["part"] == "balance"]
    table = [r for r in rows if r["part"] == "table"]
    scaling = [r for r in rows if r["part"] == "scaling"]
    timing = {r["case"]: r for r in rows if r["part"] == "timing"}
    lines = ["### α and Π together: the droplets' force balance", "",
             f"`{JOINT}` ({jf['machine']}). The experiment's Π ≈ 125 Pa comes from creaming and "
             "centrifugation, not from a measurement where it imaged, and a factor 2 in Π moves α "
             "fitted from the areas by ±0.5 (above): the areas' scale fixes one combination of α "
             "and Π. The paper checked its Princen model by summing the forces on each droplet; "
             "that check does not involve Π. On the droplets wholly inside the volume (by their "
             "located centre and measured radius), α' minimises Σ_i |Σ_j f_ij(α') n̂_ij|² / Σ f² "
             "over the measured facets (`Observed.force_balance`, `jamjax.force_balance`)."]
    if bal:
        lines += ["", "The force balance against what else the microscope sees (`experiment` "
                  "preset, N = 2000, one seed each, through `paper`):", "",
                  "| α_true | Π (Pa) | force-balance α' | `fit_force_balance` (debiased) | mean "
                  "facet area seen (µm²) | facets per droplet seen | φ seen | droplets wholly "
                  "inside | of them missing a facet |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in bal:
            lines.append(f"| {r['alpha']:g} | {r['pressure_Pa']:g} | {r['alpha_force_balance']:.3f} "
                         f"± {r['alpha_force_balance_err']:.3f} | {r['alpha_debiased']:.2f} | "
                         f"{r['mean_area_um2']:.2f} | {r['facets_per_droplet']:.2f} | "
                         f"{r['phi_seen']:.3f} | {r['n_droplets_balanced']} | "
                         f"{r['missing_facet_fraction']:.0%} |")
        pair = _degenerate_pair(bal)
        text = ("Every geometric observable moves with the overlaps alone, so φ seen and the facets "
                "per droplet do not separate α from Π")
        if pair:
            a, b = pair
            text += (f": α = {a['alpha']:g} at {a['pressure_Pa']:g} Pa and α = {b['alpha']:g} at "
                     f"{b['pressure_Pa']:g} Pa show mean areas {a['mean_area_um2']:.2f} and "
                     f"{b['mean_area_um2']:.2f} µm², {a['facets_per_droplet']:.2f} and "
                     f"{b['facets_per_droplet']:.2f} facets per droplet, φ seen {a['phi_seen']:.3f} "
                     f"and {b['phi_seen']:.3f} — and force-balance α' {a['alpha_force_balance']:.2f} "
                     f"and {b['alpha_force_balance']:.2f}")
        lo = min(r["missing_facet_fraction"] for r in bal)
        hi = max(r["missing_facet_fraction"] for r in bal)
        dlo = min(r["alpha_debiased"] for r in bal)
        dhi = max(r["alpha_debiased"] for r in bal)
        text += (f". α' is biased and noisy: {lo:.0%}–{hi:.0%} of the droplets wholly inside "
                 "miss a facet (a partner whose centre lies outside the volume, or a facet below "
                 "the detection limit), and `fit_force_balance`'s debiasing, whose model is area "
                 f"noise, makes it worse ({dlo:.1f}–{dhi:.1f}). Measured like for like — the same "
                 "statistic on the simulated packings seen through the same microscope — the bias "
                 "cancels.")
        lines += ["", text]
    if table:
        cover = _coverage(table)
        lines += ["", "**The joint fit** (`fit_alpha(..., fit_pressure=True)`, `jamjax fit-alpha "
                  "--fit-pressure`) minimises L = W/τ + (α'_sim − α'_obs)²/s², the areas' "
                  "2-Wasserstein distance W and the force balance, each in units of its own "
                  "noise, in (ln α, ln Π), through the microscope; errors K⁻¹CK⁻¹ from its "
                  "curvature K and the sampling covariance C of its gradient (docstring of "
                  "`jamjax.inference`). Data: 2 packings of N = "
                  f"{table[0]['n']} seen through `paper` (≈ {_median(table, 'n_droplets_balanced'):.0f} "
                  "droplets wholly inside); 4 replicas (seeds 0–3); every fit started at α = 1, "
                  "Π = 125 Pa. Bias: fit − truth (Π's relative); z: bias/error. Condition numbers "
                  "of K at the truth (replicas jammed there), with and without the force-balance "
                  "term. Wall: the fit; peak RSS: the whole process (data, fit, curvature at the "
                  "truth).", "",
                  "| data seeds | α_true | Π_true (Pa) | α | bias | z | Π (Pa) | bias | z | α–Π "
                  "correlation | evaluations | status | cond. K | cond. K without force balance | "
                  "wall (s) | peak RSS (MiB) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in table:
            za, zp, c1, c2 = row_summary(r)
            lines.append(f"| {', '.join(map(str, r.get('data_seeds', [])))} | {r['alpha']:g} | "
                         f"{r['pressure_Pa']:g} | {r['alpha_fit']:.3f} ± {r['alpha_err']:.3f} | "
                         f"{r['alpha_fit'] - r['alpha']:+.3f} | {za:+.1f} | "
                         f"{r['pressure_fit_Pa']:.1f} ± {r['pressure_err_Pa']:.1f} | "
                         f"{r['pressure_fit_Pa'] / r['pressure_Pa'] - 1:+.0%} | "
                         f"{zp:+.1f} | {r['correlation']:.2f} | {r['evaluations']} | {r['status']} | "
                         f"{c1:.0f} | {c2:.0f} | {r['fit_wall_s']:.0f} | {r['peak_rss_MiB']:.0f} |")
        conds = [(r["identifiability_at_truth"]["with_force_balance"],
                  r["identifiability_at_truth"]["without_force_balance"])
                 for r in table if r.get("identifiability_at_truth")]
        text = (f"The truth lies within 2σ in {cover['alpha']} of {cover['n']} rows for α, "
                f"{cover['pressure']} of {cover['n']} for Π ({cover['both']} for both). ")
        if conds:
            text += ("The force-balance term is what makes the pair identifiable: at the truth the "
                     "curvature's condition number is "
                     f"{np.median([c[0]['condition_number'] for c in conds]):.0f} (median; α–Π "
                     f"correlation {np.median([c[0]['correlation'] for c in conds]):.2f}) with it and "
                     f"{np.median([c[1]['condition_number'] for c in conds]):.0f} "
                     f"({np.median([c[1]['correlation'] for c in conds]):.2f}) without: the areas "
                     "alone leave a valley along which α and Π trade off. ")
        text += ("α's error comes mostly from the force balance (its bootstrap error over the "
                 "droplets), Π's from the areas given α; their estimates stay correlated.")
        lines += ["", text]
    if scaling:
        lines += ["", "**Error against the droplets seen whole** (N = 2000: the paper's volume cut "
                  "on every axis, as the experiment's was; Π = 125 Pa; 1, 2, 4 volumes of data; "
                  "4 replicas). The fit's error counts the replicas' sampling too; \"from the "
                  "data\" is the part the data's own sampling gives, the limit of many replicas "
                  "(what the data can say):", "",
                  "| α_true | volumes | droplets seen | facets seen | droplets wholly inside | α | "
                  "error on α from the data | Π (Pa) | error on Π from the data | status |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(scaling, key=lambda r: (r["alpha"], r["volumes"])):
            lines.append(f"| {r['alpha']:g} | {r['volumes']} | {r['n_droplets_seen']} | "
                         f"{r['n_facets_seen']} | {r['n_droplets_balanced']} | {r['alpha_fit']:.3f} ± "
                         f"{r['alpha_err']:.3f} | {r['alpha_err_data']:.3f} | "
                         f"{r['pressure_fit_Pa']:.0f} ± {r['pressure_err_Pa']:.0f} | "
                         f"{r['pressure_err_data_Pa']:.0f} | {r['status']} |")
        lines += ["", _paper_counts(scaling)]
    if timing:
        t = [timing[k] for k in ("known pressure", "--fit-pressure") if k in timing]
        lines += ["", "**Cost.** `" + t[0]["command"] + " [--fit-pressure]` (two N = 1000 "
                  "packings seen through `paper`, 4 replicas, the default `--scan 9`; "
                  "`/usr/bin/time`, one core): " + "; ".join(
                      f"{r['case']}: {r['wall_s']:.0f} s, peak RSS {r['peak_rss_MiB']:.0f} MiB "
                      f"({r['evaluations']} evaluations, {r['scan_points']} scan points)"
                      for r in t) + ". Every compiled function has fixed shapes (the facets seen "
                  "padded to a capacity kept through the fit), so memory does not grow with the "
                  "iterations. The fit and the scan keep α in [0.85, 2] "
                  "(`jamjax.inference.ALPHA_RANGE`): below 0.85 the contact stiffness α f/δ "
                  "diverges at small overlaps and relaxations take 10–100x the steps.", ""]
    return lines


def _degenerate_pair(bal):
    """The two rows of different α closest in mean area, facets per droplet and φ seen."""
    best, pair = math.inf, None
    for a in bal:
        for b in bal:
            if a["alpha"] >= b["alpha"]:
                continue
            d = (abs(a["mean_area_um2"] / b["mean_area_um2"] - 1)
                 + abs(a["facets_per_droplet"] / b["facets_per_droplet"] - 1)
                 + abs(a["phi_seen"] / b["phi_seen"] - 1))
            if d < best:
                best, pair = d, (a, b)
    return pair


def _paper_counts(scaling) -> str:
    """What one paper-sized volume says, and how many droplets would tell α = 1 from 1.5."""
    one = {r["alpha"]: r for r in scaling if r["volumes"] == 1}
    if 1.0 not in one or 1.5 not in one or "alpha_err_data" not in one[1.0]:
        return ""
    fb = {}
    fit = {}
    for r in scaling:
        fb.setdefault(r["alpha"], []).append((r["n_droplets_balanced"], r["alpha_force_balance_err"]))
        fit.setdefault(r["alpha"], []).append((r["n_droplets_balanced"], r["alpha_err_data"]))

    def slope(v):
        return np.polyfit(np.log([n for n, _ in v]), np.log([e for _, e in v]), 1)[0]

    a, b = one[1.0], one[1.5]
    text = (f"One paper-sized volume ({a['n_droplets_seen']} and {b['n_droplets_seen']} droplets "
            f"seen, {a['n_facets_seen']} and {b['n_facets_seen']} facets, against the paper's 450 "
            f"and 1234; {a['n_droplets_balanced']} and {b['n_droplets_balanced']} wholly inside) "
            f"gives α = 1 ± {a['alpha_err']:.2f} and 1.5 ± {b['alpha_err']:.2f} with 4 replicas, "
            f"± {a['alpha_err_data']:.2f} and ± {b['alpha_err_data']:.2f} from the data alone; Π ± "
            f"{a['pressure_err_Pa'] / a['pressure_fit_Pa']:.0%} and "
            f"{b['pressure_err_Pa'] / b['pressure_fit_Pa']:.0%} (from the data "
            f"{a['pressure_err_data_Pa'] / a['pressure_fit_Pa']:.0%} and "
            f"{b['pressure_err_data_Pa'] / b['pressure_fit_Pa']:.0%}).")
    if all(len(v) > 1 for v in fb.values()):
        z1, z15 = 0.5 / a["alpha_err_data"], 0.5 / b["alpha_err_data"]
        worst = max(a["alpha_err_data"], b["alpha_err_data"])
        n1 = max(a["n_droplets_balanced"], b["n_droplets_balanced"])
        # the error as n^(-1/2): telling 1 from 1.5 at s σ needs n = n₁ (s err₁ / 0.5)²
        need = {s: n1 * (s * worst / 0.5) ** 2 for s in (3, 5)}
        text += (" Over 1, 2 and 4 volumes the force balance's error on the data falls as "
                 + " and ".join(f"n^{slope(fb[k]):.2f}" for k in sorted(fb)) + " with the droplets "
                 "n wholly inside (the fit's error from the data, noisier: "
                 + " and ".join(f"n^{slope(fit[k]):.2f}" for k in sorted(fit)) + "), about "
                 f"n^-1/2. So the paper's one volume could tell Princen's α = 1 from α = 1.5 at "
                 f"{min(z1, z15):.0f}–{max(z1, z15):.0f}σ, given replicas enough that their own "
                 f"noise is small (with 4 replicas: {0.5 / max(a['alpha_err'], b['alpha_err']):.0f}σ); "
                 f"by n^-1/2 (an extrapolation below one volume), 3σ would need ≈ "
                 f"{need[3]:.0f} droplets wholly inside and 5σ ≈ {need[5]:.0f}.")
    return text

