"""Outputs of a problem: JSON, evaluations CSV, plots (PNG) and the report's section."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cosim.studies.optimise.features import LABELS, _fmt_point, _jsonable


# --------------------------------------------------------------------------- outputs
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _write_outputs(study, spec, result, surs, optimum, out_dir) -> list:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = spec.problem
    files = [out / f"{name}.json", out / f"{name}_evaluations.csv", out / f"{name}.png",
             out / "report.md"]
    study.frame().to_csv(files[1], index=False)
    if len(study.factors) == 1:
        _plot_speed(study, spec, surs, optimum, files[2])
    else:
        _plot_design(study, spec, surs, optimum, files[2])
    _write_report_section(out, name, _problem_markdown(spec, result))
    result = dict(result, files=[str(f) for f in files])
    files[0].write_text(json.dumps(_jsonable(result), indent=2))
    return [str(f) for f in files]


def _plot_speed(study, spec, surs, optimum, path):
    """The surrogates against speed with the runs (seed mean +- sd), the verification runs,
    the constraint limits and the optimum."""
    plt = _plt()
    feats = [spec.objective] + [c[0] for c in spec.constraints]
    lo, hi = study.bounds["rotor_speed_rpm"]
    grid = np.linspace(lo, hi, 200)
    df = study.frame()
    fig, axs = plt.subplots(1, len(feats), figsize=(4.6 * len(feats), 4.0))
    for ax, f in zip(axs, feats):
        for role, colour, mk in (("fit", "tab:blue", "o"), ("verify", "tab:red", "s")):
            d = df[df["role"] == role].groupby("rotor_speed_rpm")[f].agg(["mean", "std"]).reset_index()
            if len(d):
                ax.errorbar(d["rotor_speed_rpm"], d["mean"], yerr=d["std"].fillna(0), fmt=mk,
                            color=colour, ms=4, capsize=3, label=f"runs ({role}), mean +- sd")
        if f in surs:
            ax.plot(grid, surs[f].predict(grid[:, None]), color="k", lw=1.2,
                    label=f"surrogate ({surs[f].model})")
        for cf, op, lim in spec.constraints:
            if cf == f:
                ax.axhline(lim, color="tab:orange", ls="--", lw=1, label=f"limit {op} {lim:g}")
        if f == "time_to_reach_s" and np.isfinite(study.horizon_s):
            ax.axhline(study.horizon_s, color="gray", ls=":", lw=1,
                       label=f"horizon {study.horizon_s:g} s (no runs beyond)")
        if optimum is not None:
            ax.axvline(optimum["rotor_speed_rpm"], color="tab:green", lw=1,
                       label=f"optimum {optimum['rotor_speed_rpm']:.0f} r/min")
        ax.set_xlabel("rotor speed (r/min)")
        ax.set_ylabel(LABELS[f])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle(f"{spec.problem}: surrogates and runs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_design(study, spec, surs, optimum, path):
    """Objective surrogate against speed for each hammer count at the optimum's other
    factors (the clearance), solid where the surrogate constraints hold."""
    plt = _plt()
    lo, hi = study.bounds["rotor_speed_rpm"]
    grid = np.linspace(lo, hi, 200)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    base = optimum if optimum is not None else {f: sum(b) / 2 for f, b in study.bounds.items()}
    if "hammer_count" in study.bounds:
        hlo, hhi = study.bounds["hammer_count"]
        counts = list(range(int(hlo), int(hhi) + 1))
    else:
        counts = [None]
    cmap = plt.get_cmap("viridis")
    for k, h in enumerate(counts):
        X = np.array([[g if f == "rotor_speed_rpm" else (h if f == "hammer_count" and h is not None
                                                         else base[f]) for f in study.factors]
                      for g in grid])
        y = surs[spec.objective].predict(X)
        ok = np.ones(len(grid), bool)
        for f, op, lim in spec.constraints:
            v = surs[f].predict(X)
            ok &= v >= lim if op == ">=" else v <= lim
        colour = cmap(k / max(len(counts) - 1, 1))
        ax.plot(grid, y, ls=":", color=colour, lw=1)
        ax.plot(grid, np.where(ok, y, np.nan), color=colour, lw=1.8,
                label=f"{h} hammers" if h is not None else "surrogate")
    if optimum is not None:
        ax.plot([optimum["rotor_speed_rpm"]], [surs[spec.objective].predict([optimum])[0]], "*",
                color="tab:red", ms=14, label=f"optimum: {_fmt_point(optimum)}")
    extra = ", ".join(f"{f} = {base[f]:g}" for f in study.factors
                      if f not in ("rotor_speed_rpm", "hammer_count"))
    ax.set_xlabel("rotor speed (r/min)")
    ax.set_ylabel(LABELS[spec.objective])
    ax.set_title(f"{spec.problem}: surrogate at {extra} (solid: constraints hold)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_pareto(df, study, surs, power_limit_W, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ok = df[df["status"] == "optimal"]
    ax.plot(ok["pred_eta"], ok["pred_specific_energy_kWh_t"], "o-", color="k", ms=4,
            label="surrogate front")
    v = ok[ok["verified"]]
    if len(v):
        ax.errorbar(v["sim_eta_mean"], v["sim_specific_energy_kWh_t_mean"],
                    xerr=v["sim_eta_sd"].fillna(0), yerr=v["sim_specific_energy_kWh_t_sd"].fillna(0),
                    fmt="s", color="tab:red", capsize=3, label="verified in the simulation (mean +- sd)")
    for _, r in v.iterrows():
        ax.plot([r["pred_eta"], r["sim_eta_mean"]],
                [r["pred_specific_energy_kWh_t"], r["sim_specific_energy_kWh_t_mean"]],
                color="tab:red", lw=0.6, alpha=0.6)
    for _, r in ok.iterrows():
        ax.annotate(f"{r['rotor_speed_rpm']:.0f}", (r["pred_eta"], r["pred_specific_energy_kWh_t"]),
                    fontsize=6, xytext=(3, -8), textcoords="offset points")
    ax.set_xlabel(f"breakage rate eta at {study.at_time_s:g} s")
    ax.set_ylabel(LABELS["specific_energy_kWh_t"])
    ax.set_title(f"Pareto front under {power_limit_W:g} W (labels: r/min)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_report_section(out, name, text):
    """Replace (or append) the problem's section of out/report.md."""
    path = Path(out) / "report.md"
    start, end = f"<!-- section: {name} -->", f"<!-- end: {name} -->"
    old = path.read_text() if path.exists() else "# Mill optimisation\n\n"
    block = f"{start}\n{text.rstrip()}\n{end}\n"
    if start in old and end in old:
        a, b = old.index(start), old.index(end) + len(end)
        new = old[:a] + block.rstrip("\n") + old[b:]
    else:
        new = old.rstrip("\n") + "\n\n" + block
    path.write_text(new)


def _f(x, fmt=".4g"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _problem_markdown(spec, result) -> str:
    lines = [f"## {spec.problem}", ""]
    if result.get("status") == "infeasible":
        lines += [f"**Infeasible**: {result['message']}", "",
                  f"Simulation runs spent: {result['n_evaluations']}."]
        return "\n".join(lines)
    feats = [spec.objective] + [c[0] for c in spec.constraints]
    cons = ", ".join(f"{f} {op} {lim:g}" for f, op, lim in spec.constraints)
    lines += [f"Minimise {spec.objective} subject to {cons} (at {spec.at_time_s:g} s). "
              f"Status: **{result['status']}**; {result['n_evaluations']} simulation runs.", "",
              "| round | optimum | " + " | ".join(f"{f} pred / sim mean +- sd" for f in feats)
              + " | agree | constraints in sim (mean / -2 se) |",
              "|" + "---|" * (4 + len(feats))]
    for rd in result["rounds"]:
        if "prediction" not in rd:
            lines.append(f"| {rd['round']} | {_fmt_point(rd['optimum'])} | "
                         + " | ".join("-" for _ in feats) + f" | - | {rd['status']} |")
            continue
        cells = []
        for f in feats:
            v = rd["verification"].get(f)
            if v is None:  # a round that probed feasibility verifies only the constraints
                cells.append("- (not verified)")
                continue
            cells.append(f"{_f(rd['prediction'][f])} / {_f(v['mean'])} +- {_f(v['sd'], '.2g')}")
        lines.append(f"| {rd['round']} | {_fmt_point(rd['optimum'])} | " + " | ".join(cells)
                     + f" | {'yes' if rd['agreed'] else 'no'} | "
                     f"{'yes' if rd['constraints_hold'] else 'no'} / "
                     f"{'yes' if rd['constraints_hold_conservative'] else 'no'} |")
    if result.get("notes"):
        lines += ["", "Notes (last round): " + "; ".join(dict.fromkeys(result["notes"]))]
    return "\n".join(lines)


def _pareto_markdown(df, result) -> str:
    lines = ["## pareto_front", "",
             f"Epsilon-constraint sweep of eta_required; {result['n_evaluations']} simulation runs.", "",
             "| eta required | status | speed (r/min) | SE pred (kWh/t) | eta pred | power pred (W) "
             "| verified: SE / eta / power (mean) | agree |", "|---|---|---|---|---|---|---|---|"]
    for _, r in df.iterrows():
        ver = (f"{_f(r['sim_specific_energy_kWh_t_mean'])} / {_f(r['sim_eta_mean'])} / "
               f"{_f(r['sim_mean_power_W_mean'])}" if r["verified"] else "-")
        lines.append(f"| {r['eta_required']:.3f} | {r['status']} | {_f(r['rotor_speed_rpm'], '.0f')} | "
                     f"{_f(r['pred_specific_energy_kWh_t'])} | {_f(r['pred_eta'])} | "
                     f"{_f(r['pred_mean_power_W'], '.0f')} | {ver} | "
                     f"{'-' if r['agree'] is None else ('yes' if r['agree'] else 'no')} |")
    return "\n".join(lines)
