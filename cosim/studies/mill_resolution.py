"""Hammer mill: does the result depend on the element size (coarse graining)?

    python -m cosim.studies.mill_resolution --out runs/mill_resolution
        [--radii 0.0015,0.00125,0.001] [--rpm 2840] [--duration 0.2] [--seeds 0,1]
        [--screen-model fines] [--param NAME=V] [--workers 2] [--fmu FILE]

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
the final values against the radius).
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
    keys = list(rows[0])
    with open(out / "resolution.csv", "w") as fh:
        fh.write(",".join(keys) + "\n")
        for row in rows:
            fh.write(",".join(f"{row[k]:.6g}" for k in keys) + "\n")
    (out / "resolution.json").write_text(json.dumps(dict(summary, rows=rows), indent=2) + "\n")
    plot_resolution(out, runs, rows)
    return rows, summary


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.mill_resolution")
    ap.add_argument("--out", required=True)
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
    radii = [float(x) for x in a.radii.split(",")]
    seeds = [int(x) for x in a.seeds.split(",")]
    rows, summary = resolution_study(a.out, radii, a.rpm, a.duration, seeds, a.screen_model,
                                     _param_arg(a.param), a.goal, a.workers, a.fmu)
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
