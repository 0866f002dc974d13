"""Hammer mill: does the result depend on the element size (coarse graining)?

    python -m cosim.studies.mill_resolution --out runs/mill_resolution
        [--radii 0.0015,0.00125,0.001] [--rpm 2840] [--duration 0.2] [--seeds 0,1]
        [--screen-model fines] [--param NAME=V] [--workers 2] [--fmu FILE]
    python -m cosim.studies.mill_resolution --compare DIR1,DIR2[,...] --out DIR


The study's batch (5 segments, down the feed chute, the rotor started at speed) at each
element radius and packing seed, as a sweep over the FMU parameter ``element_radius_m``
(``cosim.studies.mill_sweep``: the same runs, store and resumption; ``--fmu`` runs them
through the FMU in fmpy, the default through the mill's own API, the FMU's code path). Each
radius uses the root model coarse-grained to it by the scaling rule with its stored
compression-checked correction (``model.scenarios.mill.coarse_graining``) and, with the
fines screen model (the default here: eta = mass through the 0.5 mm screen / mass fed), the
fines law of that element size (``model/parameters/fines_law.json``: the fit at that size,
or at 1.5 mm the 1.0 mm fit carried with its element-scale breakage kept; README,
"resolution with the sub-grid fines").

Writes ``DIR/runs.csv`` and ``DIR/sweep.csv`` (the sweep's), ``DIR/resolution.csv`` (per
radius: the means and sds over the seeds of eta, mean shaft power, the fragment measure and
the intact bonds, each mean relative to the finest radius), ``DIR/resolution.json`` (the
same, with the spread of the means and whether it is within ``--goal``) and
``DIR/resolution.png`` (eta and power against time, mean of the seeds with their range, and
the final values against the radius). ``--param`` takes one value per name: a table over
radii at several values of a parameter is one study per value, put side by side by
``--compare`` (their folders; it writes ``DIR/compare.csv``, ``compare.json``: the spreads of
each study, and ``compare.png``: eta and power against the radius, one line per study).
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from cosim.studies.mill_sweep import _param_arg, _plt, sweep

#: the outputs compared across resolutions (sweep feature names)
COMPARED = ("breakage_rate", "mean_power_W", "breakage_rate_fragments", "intact_bond_fraction")
#: the direct runs' kinetics over the batch window (``mill_sweep.direct_kinetics``): why eta
#: differs (impact spectrum, hold-up, screen passage, material below the mass floor)
DIAGNOSTIC = ("impacts_per_kg_s", "impact_power_W_kg", "specific_power_W_kg", "selection_coarsest_per_s",
              "realised_selection_coarsest_per_s", "screen_rate_per_s", "retained_fraction")


def resolution_table(runs, goal=0.15):
    """Per radius (rows of a sweep's runs): means and sample sds over the seeds of the
    compared outputs, each mean relative to the finest radius's; and the summary: the
    spread (max - min) / mean of the radius means per output, and whether it is within
    ``goal``."""
    radii = sorted({float(r["element_radius_m"]) for r in runs}, reverse=True)
    rows = []
    for r in radii:
        rs = [x for x in runs if abs(float(x["element_radius_m"]) - r) < 1e-12]
        row = dict(element_radius_m=r, n_seeds=len(rs))
        for k in COMPARED + DIAGNOSTIC + ("wall_s",):
            if k in DIAGNOSTIC and not any(k in x for x in rs):
                continue
            v = np.array([float(x.get(k, math.nan)) for x in rs])
            row[k] = float(np.mean(v))
            if k != "wall_s":
                row[f"{k}_sd"] = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
        rows.append(row)
    fine = rows[-1]
    for row in rows:
        for k in COMPARED + DIAGNOSTIC:
            if k not in row or k not in fine:
                continue
            row[f"{k}_vs_finest"] = (row[k] / fine[k] - 1.0) if fine[k] else math.nan
    summary = {}
    for k in COMPARED:
        m = np.array([row[k] for row in rows])
        spread = float(np.ptp(m) / np.mean(m)) if np.mean(m) else math.nan
        summary[k] = dict(spread_of_means=spread, within_goal=bool(spread <= goal))
    return rows, dict(goal=goal, radii_m=radii, outputs=summary)


def plot_resolution(out_dir, runs, rows, store_dir=None):
    """eta(t) and power(t) per radius (mean of the seeds, band: their range) and the final
    eta and mean power against the radius (error bars: seed sd)."""
    from cosim.calibration.executor import RunStore
    out = Path(out_dir)
    store = RunStore(Path(store_dir or out))
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2))
    for row in rows:
        r = row["element_radius_m"]
        curves = [store.load_curve(x["key_full"]) for x in runs
                  if abs(float(x["element_radius_m"]) - r) < 1e-12 and x.get("key_full")]
        curves = [c for c in curves if c is not None]
        if not curves:
            continue
        t = curves[0]["time_s"]
        lab = f"r' = {r * 1e3:g} mm ({len(curves)} seeds)"
        eta = np.array([np.interp(t, c["time_s"], c["breakage_rate"]) for c in curves])
        line, = axs[0].plot(t, 100 * eta.mean(axis=0), label=lab)
        axs[0].fill_between(t, 100 * eta.min(axis=0), 100 * eta.max(axis=0),
                            color=line.get_color(), alpha=0.15)
        pw = np.array([np.interp(t, c["time_s"], c["shaft_power_W"]) for c in curves]).mean(axis=0)
        k = max(1, int(round(0.005 / max(t[1] - t[0], 1e-12))))  # 5 ms running mean
        axs[1].plot(t, np.convolve(pw, np.ones(k) / k, mode="same"), color=line.get_color(),
                    lw=1.0, label=lab)
    x = [1e3 * row["element_radius_m"] for row in rows]
    a3 = axs[2]
    a3.errorbar(x, [100 * row["breakage_rate"] for row in rows],
                yerr=[100 * row["breakage_rate_sd"] for row in rows], fmt="o-", capsize=3,
                color="tab:blue", label="eta at the end (%)")
    a3.set_ylabel("breakage rate at the end (%)", color="tab:blue")
    a4 = a3.twinx()
    a4.errorbar(x, [row["mean_power_W"] for row in rows],
                yerr=[row["mean_power_W_sd"] for row in rows], fmt="s--", capsize=3,
                color="tab:red", label="mean shaft power (W)")
    a4.set_ylabel("mean shaft power (W)", color="tab:red")
    a3.set_xlabel("element radius r' (mm)")
    axs[0].set_ylabel("breakage rate eta (%)")
    axs[1].set_ylabel("shaft power (W, 5 ms running mean)")
    for a in axs[:2]:
        a.set_xlabel("time (s)")
        a.legend(fontsize=7)
    for a in axs:
        a.grid(alpha=0.3)
    fig.suptitle("hammer mill: element size (coarse graining) and the outputs", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "resolution.png", dpi=120)
    plt.close(fig)
    return out / "resolution.png"


def resolution_study(out_dir, radii_m=(1.5e-3, 1.25e-3, 1.0e-3), rpm=2840.0, duration_s=0.2,
                     seeds=(0, 1), screen_model="fines", params=None, goal=0.15, workers=None,
                     fmu=None, progress=True):
    """The runs (resumable), the table and the plot; returns (rows, summary)."""
    p = {k: list(v) for k, v in (params or {}).items()}
    for k, v in p.items():
        if len(v) != 1:
            raise ValueError(f"--param {k}: one value per resolution study (got {len(v)}): "
                             f"the table is over the radii; run one study per value and put "
                             f"them side by side with --compare")
    p["element_radius_m"] = [float(r) for r in radii_m]
    p["screen_model"] = [screen_model]
    runs, _ = sweep(out_dir, [rpm], horizons=(duration_s,), seeds=seeds, params=p, fmu=fmu,
                    direct=fmu is None, workers=workers, progress=progress)
    from cosim.calibration.executor import RunStore
    store = RunStore(Path(out_dir))
    for x in runs:  # the short key of runs.csv back to the store's full key
        x["key_full"] = next((k for k in store.keys() if k.startswith(x["key"])), None)
    rows, summary = resolution_table(runs, goal)
    summary.update(rotor_speed_rpm=rpm, horizon_s=duration_s, seeds=list(seeds),
                   screen_model=screen_model, params={k: v for k, v in p.items()
                                                      if k not in ("element_radius_m",)})
    out = Path(out_dir)
    _write_csv(out / "resolution.csv", rows)
    (out / "resolution.json").write_text(json.dumps(dict(summary, rows=rows), indent=2) + "\n")
    plot_resolution(out, runs, rows)
    return rows, summary


def _write_csv(path, rows):
    """Rows (dicts) as CSV: the union of their keys in order of appearance, numbers to 6
    significant digits, text as it is, a key a row lacks as nan."""
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w") as fh:
        fh.write(",".join(keys) + "\n")
        for r in rows:
            fh.write(",".join(r[k] if isinstance(r.get(k), str) else f"{r.get(k, math.nan):.6g}"
                              for k in keys) + "\n")


def _study_label(summary):
    """What distinguishes a study: its parameters other than the screen model."""
    p = {k: v for k, v in summary.get("params", {}).items() if k != "screen_model"}
    return ", ".join(f"{k} = {v[0] if isinstance(v, list) and len(v) == 1 else v}"
                     for k, v in sorted(p.items())) or "defaults"


def compare_studies(study_dirs, out_dir, labels=None):
    """Finished resolution studies side by side (e.g. one per tip clearance): one table of
    every (study, radius) row and a plot of eta and mean power against the radius; a study
    is labelled by its parameters unless ``labels`` names it. Returns (rows, summary)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    studies = []
    for d in study_dirs:
        f = Path(d) / "resolution.json"
        if not f.exists():
            raise FileNotFoundError(f"--compare {d}: no resolution.json (run the study first)")
        studies.append(json.loads(f.read_text()))
    if labels is not None and len(labels) != len(studies):
        raise ValueError(f"--labels: {len(labels)} labels for {len(studies)} studies")
    rows, summary = [], dict(studies=[])
    for i, (d, st) in enumerate(zip(study_dirs, studies)):
        lab = labels[i] if labels else _study_label(st)
        for r in st["rows"]:
            rows.append(dict(study=lab, **{k: r[k] for k in ("element_radius_m", "n_seeds")},
                             **{k: r[k] for k in r if k.startswith(("breakage_rate", "mean_power_W",
                                                                     "specific_power_W_kg"))}))
        summary["studies"].append(dict(dir=str(d), label=lab, goal=st["goal"],
                                       outputs=st["outputs"], rotor_speed_rpm=st["rotor_speed_rpm"],
                                       horizon_s=st["horizon_s"], seeds=st["seeds"]))
    _write_csv(out / "compare.csv", rows)
    (out / "compare.json").write_text(json.dumps(dict(summary, rows=rows), indent=2) + "\n")
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for st in summary["studies"]:
        rs = [r for r in rows if r["study"] == st["label"]]
        x = [1e3 * r["element_radius_m"] for r in rs]
        for a, k, sc in ((axs[0], "breakage_rate", 100.0), (axs[1], "mean_power_W", 1.0)):
            a.errorbar(x, [sc * r[k] for r in rs], yerr=[sc * r[f"{k}_sd"] for r in rs],
                       fmt="o-", capsize=3, label=f"{st['label']} (spread "
                       f"{st['outputs'][k]['spread_of_means']:.1%})")
    axs[0].set_ylabel("breakage rate at the end (%)")
    axs[1].set_ylabel("mean shaft power (W)")
    for a in axs:
        a.set_xlabel("element radius r' (mm)")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    st0 = summary["studies"][0]
    fig.suptitle(f"hammer mill resolution studies side by side ({st0['rotor_speed_rpm']:g} r/min, "
                 f"{st0['horizon_s']:g} s; error bars: seed sd)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "compare.png", dpi=120)
    plt.close(fig)
    return rows, summary


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.mill_resolution")
    ap.add_argument("--out", required=True)
    ap.add_argument("--compare", default=None,
                    help="DIR1,DIR2,...: finished studies side by side (no runs)")
    ap.add_argument("--labels", default=None, help="LABEL1,LABEL2,...: names of the compared "
                    "studies (default: their parameters)")
    ap.add_argument("--radii", default="0.0015,0.00125,0.001", help="element radii, m (comma list)")
    ap.add_argument("--rpm", type=float, default=2840.0)
    ap.add_argument("--duration", type=float, default=0.2, help="simulated seconds per run")
    ap.add_argument("--seeds", default="0,1", help="packing seeds (comma list)")
    ap.add_argument("--screen-model", default="fines", choices=("fines", "fragments"))
    ap.add_argument("--param", action="append", default=[],
                    help="NAME=V another FMU parameter, the same at every radius")
    ap.add_argument("--goal", type=float, default=0.15,
                    help="allowed spread (max - min) / mean of the radius means")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--fmu", default=None, help="run through this FMU in fmpy (default: direct)")
    a = ap.parse_args(argv)
    if a.compare:
        try:
            rows, summary = compare_studies([d for d in a.compare.split(",") if d.strip()], a.out,
                                            a.labels.split(",") if a.labels else None)
        except (FileNotFoundError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for st in summary["studies"]:
            o = st["outputs"]
            print(f"{st['label']}: spread of the means eta {o['breakage_rate']['spread_of_means']:.1%}, "
                  f"power {o['mean_power_W']['spread_of_means']:.1%}")
        print(f"table {a.out}/compare.csv, plot {a.out}/compare.png")
        return 0
    radii = [float(x) for x in a.radii.split(",")]
    seeds = [int(x) for x in a.seeds.split(",")]
    try:
        rows, summary = resolution_study(a.out, radii, a.rpm, a.duration, seeds, a.screen_model,
                                         _param_arg(a.param), a.goal, a.workers, a.fmu)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for row in rows:
        print(f"r' = {row['element_radius_m'] * 1e3:g} mm: eta {row['breakage_rate']:.4f} "
              f"(sd {row['breakage_rate_sd']:.4f}, {row['breakage_rate_vs_finest']:+.1%} vs the "
              f"finest), power {row['mean_power_W']:.0f} W (sd {row['mean_power_W_sd']:.0f}, "
              f"{row['mean_power_W_vs_finest']:+.1%})")
    for k, v in summary["outputs"].items():
        print(f"{k}: spread of the means {v['spread_of_means']:.1%} "
              f"({'within' if v['within_goal'] else 'NOT within'} {a.goal:.0%})")
    print(f"table {a.out}/resolution.csv, plot {a.out}/resolution.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
