"""Markdown report of a calibration campaign (``OUT/report.md`` + ``OUT/figures/*.png``).

The body depends only on the stored run results (through the campaign's decisions), so an
interrupted and resumed campaign writes the same body byte for byte. Everything that
depends on the session (date, git commit, wall times, executor, runs reused) is in the
provenance block at the end, between ``PROVENANCE_BEGIN`` and ``PROVENANCE_END``;
:func:`report_body` strips it for comparisons.
"""

from __future__ import annotations

import math
from itertools import combinations
from pathlib import Path

import numpy as np
import pandas as pd

PROVENANCE_BEGIN = "<!-- provenance: begin (session-dependent, not part of the reproducible report) -->"
PROVENANCE_END = "<!-- provenance: end -->"
NAMES = {"A": "S_n, normal stiffness per area", "B": "S_s, shear stiffness per area",
         "C": "sigma_c, critical normal stress", "D": "tau_c, critical shear stress", "E": "R_B, bond radius"}


def report_body(text: str) -> str:
    """The report without its provenance block."""
    if PROVENANCE_BEGIN in text:
        head, rest = text.split(PROVENANCE_BEGIN, 1)
        tail = rest.split(PROVENANCE_END, 1)[1] if PROVENANCE_END in rest else ""
        return head + tail
    return text


def _f(x, fmt=".5g"):
    if x is None:
        return ""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(x):
        return "-"
    if fmt == "d":
        return str(int(round(x)))
    return format(x, fmt)


def md_table(df: pd.DataFrame, formats: dict | None = None, default=".5g") -> str:
    formats = formats or {}
    cols = list(df.columns)
    lines = ["| " + " | ".join(str(c) for c in cols) + " |",
             "|" + "|".join("---:" for _ in cols) + "|"]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(_f(row[c], formats.get(c, default)) if not isinstance(row[c], str)
                                        else row[c] for c in cols) + " |")
    return "\n".join(lines)


def _code(text: str) -> str:
    return "```\n" + text.rstrip() + "\n```"


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


# --------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------
def ascent_error_plot(asc: dict, targets: dict, path) -> Path:
    plt = _plt()
    t = asc["table"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ax1.plot(t["step"], 100 * t["error"], "o-", color="k")
    ax1.plot([asc["best"]], [100 * t["error"].iloc[asc["best"]]], "r*", ms=14, label=f"best step {asc['best']}")
    ax1.set_xlabel("steepest-ascent step")
    ax1.set_ylabel("combined error sqrt(e_F^2 + e_L^2) (%)")
    ax1.set_title("Steepest ascent: error along the path")
    ax1.legend()
    ax1.grid(alpha=0.3)
    for resp, c in (("F_R", "tab:blue"), ("L", "tab:orange")):
        ax2.plot(t["step"], t[resp] / targets[resp], "o-", color=c, label=f"{resp} simulated / target")
        ax2.plot(t["step"], t[f"{resp}_linear"] / targets[resp], "--", color=c, lw=1,
                 label=f"{resp} PB linear model / target")
    ax2.axhline(1.0, color="k", lw=0.8)
    ax2.set_xlabel("steepest-ascent step")
    ax2.set_ylabel("response / target")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def verification_plot(res: dict, store, path) -> Path:
    plt = _plt()
    ver = res["verification"]
    T = res["targets"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for key, seed in zip(ver["keys"], ver["seeds"]):
        c = store.load_curve(key)
        if c:
            ax.plot(c["displacement_mm"], c["force_upper_N"], lw=1.2, label=f"seed {seed}")
    tab = ver["table"]
    ax.plot(tab["L"], tab["F_R"], "ko", ms=4, label="simulated peaks")
    s = ver["stats"]
    ax.errorbar([s["L"]["mean"]], [s["F_R"]["mean"]],
                xerr=[[s["L"]["mean"] - s["L"]["ci_low"]], [s["L"]["ci_high"] - s["L"]["mean"]]],
                yerr=[[s["F_R"]["mean"] - s["F_R"]["ci_low"]], [s["F_R"]["ci_high"] - s["F_R"]["mean"]]],
                fmt="s", color="tab:green", capsize=4,
                label=f"mean, {100 * s['F_R']['ci_level']:g} % confidence interval")
    scaled = T != res["config"].targets
    ax.plot([T["L"]], [T["F_R"]], "*", ms=14, color="tab:red",
            label=f"measured{' (scaled to this specimen)' if scaled else ''}: {T['F_R']:.5g} N at {T['L']:.4g} mm")
    ax.set_xlabel("platen displacement from first contact (mm)")
    ax.set_ylabel("force (N)")
    ax.set_title(f"Verification on {len(ver['seeds'])} unseen packings")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def make_figures(res: dict, out: Path, store) -> dict:
    from cosim.calibration.plots import contour_plot, pareto_chart, surface_plot
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs = {}
    for r, pb in res["pb"]["analyses"].items():
        figs[f"pareto_{r}"] = pareto_chart(pb, fig_dir / f"pareto_{r}.png",
                                           title=f"Pareto chart of the screening, {r} (orange +, blue -)")
    figs["ascent"] = ascent_error_plot(res["ascent"], res["targets"], fig_dir / "ascent_error.png")
    srf = res["surface"]
    hold = res["verification"]["natural"]
    for r, fit in srf["fits"].items():
        for x, y in combinations(srf["chosen"], 2):
            figs[f"contour_{r}_{x}{y}"] = contour_plot(fit, x, y, fig_dir / f"contour_{r}_{x}{y}.png", hold=hold)
        lin = fit.linear_coefficients()
        x, y = sorted(sorted(lin, key=lambda k: -abs(lin[k]))[:2])
        figs[f"surface_{r}"] = surface_plot(fit, x, y, fig_dir / f"surface_{r}_{x}{y}.png", hold=hold)
    figs["verification"] = verification_plot(res, store, fig_dir / "verification.png")
    return figs


def figure_names(res: dict) -> dict:
    """Figure file names (relative to OUT), whether or not they were drawn."""
    names = {f"pareto_{r}": f"figures/pareto_{r}.png" for r in res["pb"]["analyses"]}
    names["ascent"] = "figures/ascent_error.png"
    srf = res["surface"]
    for r, fit in srf["fits"].items():
        for x, y in combinations(srf["chosen"], 2):
            names[f"contour_{r}_{x}{y}"] = f"figures/contour_{r}_{x}{y}.png"
        lin = fit.linear_coefficients()
        x, y = sorted(sorted(lin, key=lambda k: -abs(lin[k]))[:2])
        names[f"surface_{r}"] = f"figures/surface_{r}_{x}{y}.png"
    names["verification"] = "figures/verification.png"
    return names


# --------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------
def _design_cols(df, factors, extra=()):
    cols = [c for c in df.columns if c in ("run", "step")] + \
        [c for c in df.columns if c.endswith("_coded")] + list(factors) + ["seed", "F_R", "L", "error"] + list(extra)
    return df[[c for c in cols if c in df.columns]]


FMT = {"A": ".4g", "B": ".4g", "C": ".4g", "D": ".4g", "E": ".4g", "F_R": ".2f", "L": ".3f",
       "error": ".4f", "seed": "d", "run": "d", "step": "d", "broken_fraction": ".3f",
       "F_R_linear": ".1f", "L_linear": ".3f", "quasi_static_warnings": "d"}


VER_FMT = {"target": ".5g", "mean": ".5g", "sd": ".3g", "ci low": ".5g", "ci high": ".5g",
           "error of mean %": "+.3f", "goal %": "g"}


def _seed_text(seeds) -> str:
    seeds = list(seeds)
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(str(x) for x in seeds)


def verification_table(res: dict) -> pd.DataFrame:
    from cosim.calibration.campaign import RESPONSES, UNITS
    ver, cfg, T = res["verification"], res["config"], res["targets"]
    rows = []
    for r in RESPONSES:
        s, h = ver["stats"][r], ver["holds"][r]
        rows.append({"response": f"{r} ({UNITS[r]})", "target": T[r], "mean": s["mean"], "sd": s["sd"],
                     "ci low": s["ci_low"], "ci high": s["ci_high"], "error of mean %": s["error_percent"],
                     "goal %": cfg.goal_percent[r], "CI contains target": "yes" if h["ci_contains_target"] else "NO",
                     "holds": "yes" if h["holds"] else "NO"})
    return pd.DataFrame(rows)


def build_report(res: dict) -> str:
    from cosim.calibration.campaign import FACTORS, RESPONSES, UNITS
    cfg = res["config"]
    lv = res["levels"]
    T = res["targets"]
    pb, asc, srf, cor, ver = res["pb"], res["ascent"], res["surface"], res["correction"], res["verification"]
    fin = cor["final"]
    figs = figure_names(res)
    L = []
    add = L.append
    add("# Calibration of the root's bond model with our engine")
    add("")
    add("The study's procedure (Plackett-Burman screening -> steepest ascent -> Box-Behnken response "
        "surface -> desirability optimum -> bias correction -> verification on unseen packings), run by `cosim.calibration.campaign` with "
        f"runner `{cfg.runner}` (code `{res['code_tag']}`).")
    add("")
    add("## Summary")
    add("")
    spec = (f"{cfg.diameter_m * 1e3:g} x {cfg.length_m * 1e3:g} mm cylinder, particle radius "
            f"{cfg.particle_radius_m * 1e3:g} mm, axial loading at {cfg.speed_m_s:g} m/s")
    add(f"- Specimen: {spec}; base model `{cfg.base_model}` (materials and contacts kept).")
    add(f"- Targets (measured on the 14 x 37.5 mm segment): F_R = {cfg.targets['F_R']:g} N, "
        f"L = {cfg.targets['L']:g} mm" + ("" if T == cfg.targets else
                                           f"; scaled to this specimen (equal stress and strain): "
                                           f"F_R = {T['F_R']:.5g} N, L = {T['L']:.5g} mm") + ".")
    add(f"- Runs: {res['n_runs']} distinct simulations (" + ", ".join(
        f"{k} {len(v)}" for k, v in res["used"].items()) + ").")
    add("- Calibrated bond parameters (" + (f"round {fin['round']} of the bias correction" if fin["kind"] == "round"
        else f"the optimum at the pooled bias of the {len(cor['rounds'])} correction rounds") + "):")
    add("")
    rows = []
    for f in FACTORS:
        fl = lv["factors"][f]
        rows.append({"factor": f, "parameter": fl["key"], "value": float(fin["natural"][f]) * fl["to_si"],
                     "unit": "m" if fl["unit"] == "mm" else fl["unit"],
                     "status": "Box-Behnken/optimised" if f in srf["chosen"] else "fixed after screening (centre)"})
    add(md_table(pd.DataFrame(rows), {"value": ".6g"}))
    add("")
    ss = res["seed_sets"]
    add("- Packing seeds, three sets kept apart: design (screening, ascent, Box-Behnken) "
        f"{_seed_text(ss['design'])}; correction (bias-correction rounds) {_seed_text(ss['correction'])}; "
        f"verification (used for nothing else, run once at the end) {_seed_text(ss['verification'])}.")
    add(f"- **Verification** over {len(ver['seeds'])} unseen packings, mean and "
        f"{100 * cfg.ci_level:g} % confidence interval (t); the calibration holds when the interval "
        "contains the target and the mean is within " + ", ".join(
            f"{r} {cfg.goal_percent[r]:g} %" for r in RESPONSES) + " of it:")
    add("")
    add(md_table(verification_table(res), VER_FMT))
    add("")
    add("  Overall: " + ("**the calibration holds.**" if ver["accepted"] else "**the calibration does not hold** "
                         "(see the table; more correction seeds or another campaign seed)."))
    if res.get("params_path"):
        add(f"- Calibrated root model: `{_rel(res['params_path'], cfg.out)}`.")
    add("")

    # ---------------------------------------------------------------- levels
    add("## 1. Screening levels from the physics of dried root tissue")
    add("")
    add(lv["description"])
    add("")
    for k, v in lv["derived"].items():
        add(f"- {k}: {v}")
    add("")
    rows = [{"factor": f, "parameter": NAMES[f], "unit": lv["factors"][f]["unit"],
             "low (-1)": lv["factors"][f]["low"], "high (+1)": lv["factors"][f]["high"]} for f in FACTORS]
    add(md_table(pd.DataFrame(rows), {"low (-1)": ".3g", "high (+1)": ".3g"}))
    add("")
    for f in FACTORS:
        add(f"- **{f}** ({NAMES[f]}): {lv['factors'][f]['derivation']}")
    add("")

    # ---------------------------------------------------------------- PB
    add("## 2. Plackett-Burman screening")
    add("")
    add(f"{len(pb['table'])}-run design (pyDOE3, 6 dummy columns for the error), all on packing seed "
        f"{cfg.seed}; combined error e = sqrt(((F_R - F*)/F*)^2 + ((L - L*)/L*)^2).")
    add("")
    add(md_table(_design_cols(pb["table"], FACTORS, ("broken_fraction", "quasi_static_warnings")), FMT))
    add("")
    c = pb["centre"]
    add(f"Centre point (seed(s) {', '.join(map(str, c['seeds']))}; the origin of the ascent): " + ", ".join(
        f"{r} = {c['values'][r]:.5g} (centre - mean of the corners: {c['curvature'][r]:+.4g})" for r in RESPONSES)
        + f", error {c['error']:.4f}.")
    add("")
    for r in RESPONSES:
        add(f"### Screening of {r}")
        add("")
        add(_code(pb["analyses"][r].summary_text()))
        add("")
        add(f"![Pareto chart {r}]({figs['pareto_' + r]})")
        add("")
    ptab = pb["p"].rename_axis("factor").reset_index().rename(columns={"F_R": "p (F_R)", "L": "p (L)", "min_p": "min p"})
    ptab["decision"] = ["goes on" if f in pb["chosen"] else f"fixed at {pb['fixed'][f]:.4g}" for f in ptab["factor"]]
    ptab["significant"] = ["yes" if f in pb["significant"] else "no" for f in ptab["factor"]]
    add(f"Significance at alpha = {cfg.alpha:g} (a factor is significant when p <= alpha for F_R or L):")
    add("")
    add(md_table(ptab, {"p (F_R)": ".4g", "p (L)": ".4g", "min p": ".4g"}))
    add("")
    for n in pb["notes"]:
        add(f"- note: {n}")
    add("")

    # ---------------------------------------------------------------- ascent
    add("## 3. Steepest ascent towards both targets")
    add("")
    dtxt = ", ".join(f"{f} {v:+.4f}" for f, v in asc["direction"].items())
    add("Direction: the Gauss-Newton step of the two first-order screening models, the smallest coded "
        "move dx with J dx = r, J_ij = b_ij / T_i (coded coefficients over the targets), "
        "r_i = (T_i - y0_i) / T_i with y0 the simulated centre point: dx = pinv(J) r = (" + dtxt + "). "
        f"Step = dx / {cfg.steps_to_target} (the linear models reach both targets at step "
        f"{cfg.steps_to_target}), coded {asc['step_coded']:.4g} of base factor {asc['base']}; natural step: "
        + ", ".join(f"{f} {v:+.4g}" for f, v in asc["step_natural"].items())
        + ". Fixed: " + (", ".join(f"{f} = {v:.4g}" for f, v in asc["fixed"].items()) or "none") + ".")
    add("")
    add(md_table(_design_cols(asc["table"], FACTORS, ("F_R_linear", "L_linear")), FMT))
    add("")
    add(f"Stop: {asc['stop_reason']}. Best step: **{asc['best']}** (error {asc['table']['error'].iloc[asc['best']]:.4f}).")
    add("")
    add(f"![steepest-ascent error]({figs['ascent']})")
    add("")

    # ---------------------------------------------------------------- BBD
    add("## 4. Box-Behnken design around the best step")
    add("")
    rows = [{"factor": f.name, "-1": f.low, "0": f.centre, "+1": f.high} for f in srf["factors"]]
    add(md_table(pd.DataFrame(rows), {"-1": ".5g", "0": ".5g", "+1": ".5g"}))
    add("")
    add(f"Half-range: one ascent step, at least {cfg.bbd_min_half_range:g} x the screening half-range. "
        f"{int(srf['is_centre'].sum())} centre replicates on packing seeds "
        f"{sorted(set(srf['table'].loc[srf['is_centre'], 'seed']))} (their pure error is the specimen-to-specimen "
        f"scatter); " + ("edge runs cycle through the same seeds (the residual holds the same scatter, so the "
                         "lack-of-fit test is valid, and the centre seeds are not mistaken for curvature)"
                         if cfg.bbd_seeds == "cycle" else f"edge runs all on seed {cfg.seed}") + ". Fixed: "
        + (", ".join(f"{f} = {v:.4g}" for f, v in srf["fixed"].items()) or "none") + ".")
    for n in srf["notes"]:
        add(f"- note: {n}")
    add("")
    add(md_table(_design_cols(srf["table"], srf["chosen"], ("broken_fraction",)), FMT))
    add("")
    if srf["scatter"]:
        add("Centre replicates (seed-to-seed scatter): " + "; ".join(
            f"{r} mean {s['mean']:.5g}, sd {s['sd']:.3g} ({s['cv_percent']:.2f} %)" for r, s in srf["scatter"].items()) + ".")
        add("")
    for r in RESPONSES:
        add(f"### Quadratic model of {r}")
        add("")
        add(_code(srf["fits"][r].summary_text()))
        add("")
        imgs = [figs[k] for k in figs if k.startswith(f"contour_{r}_")] + [figs[f"surface_{r}"]]
        add(" ".join(f"![{Path(p).stem}]({p})" for p in imgs))
        add("")
    add("Surfaces drawn with the other factors at the calibrated values.")
    add("")

    # ---------------------------------------------------------------- optimum + verification
    add("## 5. Desirability optimum and bias correction (correction seeds)")
    add("")
    rule = cor["rule"]
    add("Target goals for F_R and L (limits symmetric around each target, wide enough for every "
        "design response), inside the Box-Behnken box; of the solutions with the best desirability "
        f"the one nearest the design centre is taken. It is run on the correction seeds {cor['seeds']} "
        "(not used in the design). If a mean misses its target by more than "
        + ", ".join(f"{r} {cfg.tol_percent[r]:g} %" for r in RESPONSES)
        + f", the next round (at most {cfg.refine} more) aims the surfaces at target - the mean bias "
        "(correction mean - prediction) of all rounds so far; after the last round the calibration is the "
        "optimum at that pooled aim (each round's bias is a noisy estimate of the same surface bias: a brittle "
        "specimen's response jitters with the parameters as well as with the packing).")
    add("")
    add(f"Number of correction seeds: {rule['n']}, {rule['how']}. Rule: the verified mean's error is "
        "the pooled bias's error (sd cv/sqrt(n_c R), R rounds) plus the verification's own noise "
        "(cv/sqrt(n_v)), cv the centre points' seed-to-seed scatter; n_c is the smallest number with "
        f"{rule['z']:g} x cv x sqrt(1/(n_c R) + 1/n_v) <= goal, R = {rule['rounds']}, n_v = {rule['n_verify']}, "
        f"within [{cfg.min_correction_seeds}, {cfg.max_correction_seeds}]; where no n_c can reach it, n_c = n_v.")
    add("")
    add(md_table(pd.DataFrame([{"response": r, "centre cv %": p["cv_percent"], "goal %": p["goal_percent"],
                                "n_c needed": p["needed"],
                                "sd of verified error % (chosen n_c)": p["sd_of_verified_error_percent"],
                                "P(within goal)": p["probability_within_goal"]}
                               for r, p in rule["per_response"].items()]),
                 {"centre cv %": ".2f", "goal %": "g", "sd of verified error % (chosen n_c)": ".2f",
                  "P(within goal)": ".2f"}))
    add("")
    for rd in cor["rounds"]:
        opt = rd["optimum"]
        add(f"### Round {rd['round']}" + (" (the calibration)" if rd is fin else ""))
        add("")
        add("Aim: " + ", ".join(f"{r} = {rd['aim'][r]:.6g}" for r in RESPONSES)
            + f"; solutions with the best desirability: {opt['n_equal']}, coded distance of the chosen "
            f"one from the centre {opt['coded_distance']:.3f}."
            + (f" The surfaces cannot reach the aim inside the design box, so the optimum was searched in "
               f"the box widened to +-{opt['extrapolated']:g} coded units (extrapolation)."
               if opt.get("extrapolated") else ""))
        add("")
        add(_code(opt["result"].summary_text(max_solutions=3)))
        add("")
        add(md_table(_design_cols(rd["table"], [], ("broken_fraction", "quasi_static_warnings")), FMT))
        add("")
        add(" | ".join(f"{r}: mean {rd['stats'][r]['mean']:.5g} (predicted {rd['stats'][r]['predicted']:.5g}), "
                       f"sd {rd['stats'][r]['sd']:.3g}, error {rd['stats'][r]['error_percent']:+.3f} %"
                       for r in RESPONSES) + f"; combined error {rd['error']:.5f}.")
        for n in rd["notes"]:
            add(f"- note: {n}")
        add("")
    if fin["kind"] == "pooled":
        add("### The calibration: the optimum at the pooled bias")
        add("")
        add("Mean bias of the rounds: " + ", ".join(f"{r} {cor['pooled_bias'][r]:+.5g} {UNITS[r]}" for r in RESPONSES)
            + "; aim: " + ", ".join(f"{r} = {fin['aim'][r]:.6g}" for r in RESPONSES) + "; optimum: "
            + ", ".join(f"{f} = {fin['natural'][f]:.6g}" for f in FACTORS) + " (predicted "
            + ", ".join(f"{r} {fin['optimum']['solution'].predicted[r]:.5g}" for r in RESPONSES) + ").")
        add("")
    add("## 6. Verification on unseen packings (verification seeds)")
    add("")
    add(f"The calibrated parameters on the verification seeds {ver['seeds']}, run once after the "
        "calibration was fixed; nothing above depends on these runs.")
    add("")
    add(md_table(_design_cols(ver["table"], [], ("broken_fraction", "quasi_static_warnings")), FMT))
    add("")
    add(md_table(verification_table(res), VER_FMT))
    add("")
    add(f"![verification]({figs['verification']})")
    add("")
    add("## 7. Runs")
    add("")
    add("Every run is stored in `runs/<sha256 of its inputs>.json` (+ `.curve.npz`) of the output "
        "folder; the inputs hold the full root model, the compression settings, the packing seed and "
        "the code tag. Runs per stage: " + ", ".join(f"{k} {len(v)}" for k, v in res["used"].items())
        + f"; distinct runs {res['n_runs']}.")
    add("")
    text = "\n".join(L).rstrip() + "\n"
    return text


def _rel(p, out) -> str:
    """A path for the report: relative to the output folder when inside it (so the body does not
    depend on where the campaign ran), else relative to the repository, else absolute."""
    from cosim.calibration.campaign import REPO
    p = Path(p).resolve()
    for base, prefix in ((Path(out).resolve(), "OUT/"), (REPO, "")):
        try:
            return prefix + str(p.relative_to(base))
        except ValueError:
            pass
    return str(p)


def provenance_block(res: dict) -> str:
    p = res.get("provenance", {})
    g = p.get("git", {})
    lines = [PROVENANCE_BEGIN, "## Provenance", "",
             f"- command: `{p.get('command')}`",
             f"- git commit: {g.get('commit')}{' (with uncommitted changes)' if g.get('dirty') else ''}",
             f"- started (UTC): {p.get('date_utc')}",
             f"- campaign wall time: {p.get('campaign_wall_time_s')} s; executor: {p.get('executor')}",
             f"- runs executed in this session: {p.get('runs_executed_now')} "
             f"(their run time {p.get('run_time_executed_s')} s), reused from the store: {p.get('runs_reused')}; "
             f"store: {p.get('store_runs_before')} runs before, {p.get('store_runs_after')} after "
             "(more than the campaign's runs when ascent steps were computed in parallel past the stop)",
             PROVENANCE_END, ""]
    return "\n".join(lines)


def write_report(res: dict, out, figures: bool = True) -> Path:
    from cosim.calibration.executor import RunStore
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if figures:
        make_figures(res, out, RunStore(out))
    _write_tables(res, out)
    text = build_report(res) + "\n" + provenance_block(res)
    path = out / "report.md"
    tmp = out / ".report.md.tmp"
    tmp.write_text(text)
    tmp.replace(path)
    return path


def _write_tables(res, out):
    d = out / "tables"
    d.mkdir(exist_ok=True)
    res["pb"]["table"].to_csv(d / "screening.csv", index=False, float_format="%.10g")
    res["ascent"]["table"].to_csv(d / "ascent.csv", index=False, float_format="%.10g")
    res["surface"]["table"].to_csv(d / "box_behnken.csv", index=False, float_format="%.10g")
    pd.concat([r["table"].assign(round=r["round"]) for r in res["correction"]["rounds"]]).to_csv(
        d / "correction.csv", index=False, float_format="%.10g")
    res["verification"]["table"].to_csv(d / "verification.csv", index=False, float_format="%.10g")
