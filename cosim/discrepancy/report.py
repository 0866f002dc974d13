"""Outputs of the workflow: verdict.json, report.md, CSV tables and PNG plots."""
import csv
import json
import math
from pathlib import Path

import numpy as np

from cosim.discrepancy.stats import THRESHOLDS


def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def candidate_scores(fits):
    out = {}
    for name, f in fits.items():
        out[name] = {k: f[k] for k in ("k", "n", "chi2", "bic", "delta_bic_vs_base", "lrt_stat",
                                       "lrt_p", "fitted_rms_z", "held_out_rms_z", "held_out_p",
                                       "passes", "strength_scale", "effects")}
    return out


def verdict_dict(res):
    v = res["verdict"]
    eff = v.get("effect")
    fits = res["fits"]
    d = dict(status=v["status"], effect=eff,
             parameters=(dict(fits[eff]["effects"][eff], strength_scale=fits[eff]["strength_scale"])
                         if eff else None),
             candidates=candidate_scores(fits),
             located=[r for r in res["loc"] if r["flagged"]],
             gap=res["gaps"], root_model_files={n: a["path"] for n, a in res["after"].items()},
             thresholds=THRESHOLDS, noise_model=res["pooled"],
             held_out_conditions=[" / ".join(map(str, k)) for k in res["held"]],
             model_seeds=dict(compression=res["seeds"], mill=res["mill_seeds"]),
             measured=res["measured_dir"], current_root_model=res["root"].source_path,
             dropped_observations=res["dropped"], wall_time_s=res["wall_s"])
    if v["status"] == "ambiguous":
        d["ambiguous_between"] = v["candidates"]
        d["separating_experiment"] = res["separating"]
    if v["status"] == "unexplained":
        d["unexplained_where"] = [f"{r['label']}: {r['feature']} (z = {r['z']:+.1f})"
                                  for r in res["loc"] if r["flagged"]]
    return _clean(d)


def write_outputs(res, out):
    out = Path(out)
    v = verdict_dict(res)
    (out / "verdict.json").write_text(json.dumps(v, indent=2) + "\n")
    with open(out / "comparisons.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["experiment", "condition", "feature", "measured", "model", "sigma", "z", "p",
                    "flagged", "held_out"] + [f"z_after_{n}" for n in res["after"]])
        held = {(o["label"], o["feature"]): h for o, h in zip(res["obs"], res["held_mask"])}
        zafter = {n: {(o["label"], o["feature"]): z for o, z in zip(res["obs"], a["z"])}
                  for n, a in res["after"].items()}
        for r in res["loc"]:
            key = (r["label"], r["feature"])
            w.writerow([r["experiment"], r["label"], r["feature"], f"{r['measured']:.6g}",
                        f"{r['model']:.6g}", f"{r['sigma']:.4g}", f"{r['z']:.3f}",
                        f"{r['p']:.3g}", int(r["flagged"]), int(held.get(key, False))]
                       + [f"{zafter[n][key]:.3f}" if key in zafter[n] else "" for n in res["after"]])
    with open(out / "candidates.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["candidate", "k", "chi2", "bic", "delta_bic_vs_base", "lrt_p",
                    "fitted_rms_z", "held_out_rms_z", "held_out_p", "passes", "strength_scale",
                    "parameters"])
        for n, f in sorted(res["fits"].items(), key=lambda kv: kv[1]["bic"]):
            w.writerow([n, f["k"], f"{f['chi2']:.3f}", f"{f['bic']:.3f}",
                        f"{f['delta_bic_vs_base']:.3f}", f"{f['lrt_p']:.3g}",
                        f"{f['fitted_rms_z']:.3f}", f"{f['held_out_rms_z']:.3f}",
                        f"{f['held_out_p']:.3g}", int(f["passes"]), f"{f['strength_scale']:.5f}",
                        json.dumps(_clean(f["effects"]))])
    plots = plot(res, out)
    (out / "report.md").write_text(report_md(res, v, plots))


def plot(res, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    obs = res["obs"]
    z0 = (res["mean"] - res["pred0"]) / res["sigma"]
    for exp in sorted({o["experiment"] for o in obs}):
        idx = [i for i, o in enumerate(obs) if o["experiment"] == exp]
        fig, ax = plt.subplots(figsize=(max(6, 0.28 * len(idx) + 2), 4.2))
        x = np.arange(len(idx))
        ax.axhspan(-3, 3, color="0.92")
        ax.plot(x, z0[idx], "o", label="current model")
        for n, a in res["after"].items():
            ax.plot(x, a["z"][idx], "s", mfc="none", label=f"with {n} (full runs)")
        held = res["held_mask"][idx]
        if held.any():
            ax.plot(x[held], np.full(held.sum(), ax.get_ylim()[0]), "k^", ms=5, label="held out")
        ax.set_xticks(x)
        ax.set_xticklabels([f"{obs[i]['label']}: {obs[i]['feature']}" for i in idx], rotation=90,
                           fontsize=6)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel("z = (measured - model) / sigma")
        ax.set_title(f"{exp}: residuals (band: |z| < 3)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        f = out / f"residuals_{exp}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f.name)
    return files


def _fmt(x, nd=3):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}g}"


def report_md(res, v, plots):
    L = [f"# Discrepancy report", "",
         f"Measured data: `{res['measured_dir']}`; current model: `{res['root'].source_path}`; "
         f"{len(res['obs'])} observations; model seeds {res['seeds']} (compression), "
         f"{res['mill_seeds']} (mill); {res['wall_s'] / 60:.1f} min.", "",
         f"## Verdict: **{v['status']}**" + (f": `{v['effect']}`" if v["effect"] else ""), ""]
    if v["effect"]:
        f = v["root_model_files"].get(v["effect"])
        L.append(f"Fitted parameters: {json.dumps(v['parameters'])}; "
                 + (f"new root model file: `{f}`." if f else "not confirmed by full runs "
                    "(run without confirmation)."))
    if v["status"] == "ambiguous":
        s = v["separating_experiment"]
        L.append(f"Ambiguous between `{v['ambiguous_between'][0]}` and `{v['ambiguous_between'][1]}`."
                 + (f" Separating experiment: {s['condition']}, {s['feature']} "
                    f"(predictions {s['predictions']}, {s['separation_sigma']:.1f} sigma apart)."
                    if s else ""))
    if v["status"] == "unexplained":
        L.append("Flagged, explained by no candidate: " + "; ".join(v["unexplained_where"]))
    L += ["", "## Located disagreements (current model, |z| > 3 after Holm)", ""]
    fl = [r for r in res["loc"] if r["flagged"]]
    if not fl:
        L.append("None.")
    else:
        L += ["| experiment | condition | feature | measured | model | z |", "|---|---|---|---|---|---|"]
        for r in fl:
            L.append(f"| {r['experiment']} | {r['label']} | {r['feature']} | {_fmt(r['measured'], 4)} "
                     f"| {_fmt(r['model'], 4)} | {r['z']:+.1f} |")
    L += ["", "## Candidates (fitted on the fitted conditions; BIC and LRT against the base re-fit)", "",
          "| candidate | k | chi2 | dBIC vs base | LRT p | RMS z fitted | RMS z held out (noise p) | passes | parameters |",
          "|---|---|---|---|---|---|---|---|---|"]
    for n, f in sorted(res["fits"].items(), key=lambda kv: kv[1]["bic"]):
        p = dict(f["effects"].get(n, {}), strength_scale=round(f["strength_scale"], 4))
        L.append(f"| {n} | {f['k']} | {f['chi2']:.1f} | {f['delta_bic_vs_base']:.1f} | "
                 f"{_fmt(f['lrt_p'])} | {f['fitted_rms_z']:.2f} | {_fmt(f['held_out_rms_z'])} "
                 f"({_fmt(f['held_out_p'])}) | "
                 f"{'yes' if f['passes'] else 'no'} | {json.dumps(_clean(p))} |")
    L += ["", "Thresholds: " + ", ".join(f"{k} {v_}" for k, v_ in THRESHOLDS.items()), ""]
    if res["gaps"]:
        L += ["## Gap before and after (RMS z, full runs)", "",
              "| effect | experiment | conditions | n | before | after |", "|---|---|---|---|---|---|"]
        for n, g in res["gaps"].items():
            for exp, parts in g.items():
                for part, r in parts.items():
                    L.append(f"| {n} | {exp} | {part} | {r['n']} | {r['rms_z_before']:.2f} | "
                             f"{r['rms_z_after']:.2f} |")
        L.append("")
    L += ["## Noise model", ""]
    for f, P in res["pooled"].items():
        kind = "CV" if P["relative"] else "SD"
        L.append(f"- {f}: measured {kind} {_fmt(P['measured'])} ({P['measured_source']}, "
                 f"df {P['measured_df']}); model {kind} {_fmt(P['model'])} ({P['model_source']}, "
                 f"df {P['model_df']})")
    L += ["", "Held-out conditions: " + ("; ".join(v["held_out_conditions"]) or "none"), ""]
    if res["dropped"]:
        L += ["Observations the model cannot produce (dropped): " + "; ".join(res["dropped"]), ""]
    L += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(L)
