"""The microscope section of docs/paper.md (called by paper_table.py): the experiment against
jamjax's packings seen the way it saw them, from benchmarks/results/<machine>/microscope_comparison.json
and microscope_inference.json."""

from __future__ import annotations

COMPARE = "python benchmarks/microscope_comparison.py"
INFER = "python benchmarks/microscope_inference.py"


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
                text += (f" Fitting Π too (`--fit-pressure`, from 2 Π): α = {r['alpha']:.3f} ± "
                         f"{r['alpha_err']:.3f}, Π = {r['fitted_pressure_Pa']:.0f} ± "
                         f"{r['fitted_pressure_err_Pa']:.0f} Pa (correlation "
                         f"{r['alpha_pressure_correlation']:.2f}).")
            else:
                text += (" Fitting Π too (`--fit-pressure`, from α = 1.25 and 2 Π) did not "
                         "find the truth from areas alone: it moved along the trade-off the "
                         "fixed-Π fits show (a factor 2 in Π moves α by ≈ 0.5) to large α and "
                         f"small Π, and stopped with an error — {r['error']}. The areas "
                         "constrain α and Π mostly together; a second observable (φ seen, or the "
                         "facets per droplet) would be needed to fix both. The gradient in Π "
                         "itself is checked against finite differences "
                         "(tests/test_observe.py).")
        lines += ["", text, ""]
    return lines
