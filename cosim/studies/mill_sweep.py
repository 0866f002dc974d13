"""Hammer mill: plots of one run, and a rotor-speed sweep.

    python -m cosim.studies.mill_sweep --out runs/mill_sweep [--rpms 1500,2000,2500,2840,3500]
                                       [--duration 0.2] [--seeds 0,1] [--element-radius 0.0015]

Each run is one batch (``model.scenarios.hammer_mill.run_mill``) at a constant rotor speed,
started at speed; the seed picks the segments' packings and orientations, and the feed's
timing (a segment is released when the last has been drawn in) follows from the breakage,
so single runs scatter: give several seeds and each speed's row is their mean. Outputs:
``DIR/rpm_<speed>_seed_<seed>/`` per run, ``DIR/runs.csv`` (one row per run: rpm, seed, tip
speed, final eta, mean shaft power and torque over the run, energy, specific energy, final
intact-bond fraction, segments fed and the time the last one was released),
``DIR/sweep.csv`` (per speed: the means, the standard deviations of eta and power, the
number of seeds) and ``DIR/sweep.png``. A sweep run again into the same folder reuses the
runs it finished. ``plot_run(DIR)`` turns one run's ``mill_timeseries.csv`` into
``DIR/mill_timeseries.png`` (eta with the stages, power and torque, masses, bonds).

``run(root, out_dir)`` is the short batch run of ``make run`` (cosim.studies.main_job).
"""
import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

STAGE_COLOURS = {1: "tab:green", 2: "tab:orange", 3: "tab:red"}
STAGE_NAMES = {1: "I intact cluster", 2: "II dispersion, bond breakage", 3: "III fine fragments"}


def read_series(path):
    with open(path) as f:
        r = csv.reader(f)
        head = next(r)
        rows = [[float(x) for x in line] for line in r if line]
    a = np.array(rows) if rows else np.zeros((0, len(head)))
    return {h: a[:, k] for k, h in enumerate(head)}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _stage_spans(ax, t, stage):
    for st in (1, 2, 3):
        sel = np.flatnonzero(stage == st)
        if sel.size:
            ax.axvspan(t[sel[0]], t[min(sel[-1] + 1, len(t) - 1)], color=STAGE_COLOURS[st],
                       alpha=0.08, label=STAGE_NAMES[st])


def plot_run(out_dir, title=None):
    """PNG of one run's time series (reads DIR/mill_timeseries.csv)."""
    out = Path(out_dir)
    s = read_series(out / "mill_timeseries.csv")
    plt = _plt()
    t = s["time_s"]
    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    ax = axs[0, 0]
    _stage_spans(ax, t, s["stage"])
    ax.plot(t, 100 * s["eta"], lw=1.6, label="eta = powder / m0")
    ax.plot(t, 100 * s["eta_discharged"], lw=1.0, ls="--", label="discharged powder / m0")
    ax.set_ylabel("breakage rate (%)")
    ax.legend(fontsize=7, loc="upper left")
    ax = axs[0, 1]
    ax.plot(t, s["power_W"], lw=1.2, label="shaft power (W)")
    ax.set_ylabel("power (W)")
    ax2 = ax.twinx()
    ax2.plot(t, s["torque_Nm"], lw=0.8, color="gray", alpha=0.7)
    ax2.set_ylabel("torque (N m)", color="gray")
    ax = axs[1, 0]
    ax.plot(t, 1e3 * s["fed_mass_kg"], label="fed")
    ax.plot(t, 1e3 * s["chamber_mass_kg"], label="in chamber")
    ax.plot(t, 1e3 * s["discharged_mass_kg"], label="discharged")
    ax.plot(t, 1e3 * s["powder_mass_kg"], ls=":", label="powder")
    ax.set_ylabel("mass (g)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    ax = axs[1, 1]
    ax.plot(t, s["intact_bond_fraction"], label="intact-bond fraction")
    ax.plot(t, s["intact_segment_mass_fraction"], label="mass in fragments > 1/2 segment")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    for a in axs.flat:
        a.grid(alpha=0.3)
    summ = out / "summary.json"
    if title is None and summ.exists():
        d = json.loads(summ.read_text())
        title = (f"hammer mill {d['settings']['rotor_speed_rpm']:.0f} r/min, r' = "
                 f"{d['element_radius_m'] * 1e3:g} mm, {d['elements_per_segment']} elements/segment")
    fig.suptitle(title or "hammer mill")
    fig.tight_layout()
    fig.savefig(out / "mill_timeseries.png", dpi=110)
    plt.close(fig)
    return out / "mill_timeseries.png"


def mean_power_W(res):
    """Mean shaft power of a run (W): its energy over the time since the first feed."""
    ser, f = res.series, res.summary["final"]
    fed = ser["fed_mass_kg"] > 0
    t0 = float(ser["time_s"][fed][0]) if fed.any() else 0.0
    span = f["time_s"] - t0
    return f["energy_J"] / span if span > 0 else math.nan


def _run_row(res, rpm, seed, duration_s, wall_s):
    f = res.summary["final"]
    power = mean_power_W(res)
    return dict(rotor_speed_rpm=float(rpm), seed=int(seed),
                tip_speed_m_s=res.summary["tip_speed_m_s"],
                eta=f["eta"], eta_discharged=f["eta_discharged"], mean_power_W=power,
                mean_torque_Nm=power / (rpm * 2 * math.pi / 60) if rpm > 0 else math.nan,
                energy_J=f["energy_J"], specific_energy_kWh_t=f["specific_energy_kWh_t"],
                intact_bond_fraction=f["intact_bond_fraction"], stage=f["stage"],
                n_segments_fed=res.summary["n_segments_fed"],
                last_feed_s=max(res.summary["feed_times_s"], default=math.nan),
                duration_s=duration_s, real_time_factor=res.summary["real_time_factor"],
                wall_s=round(wall_s, 1))


def _read_rows(path):
    if not Path(path).exists():
        return []
    with open(path) as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def mean_rows(runs):
    """One row per rotor speed: the means over its seeds, with the standard deviations of
    eta and power (0 for a single seed) and the number of seeds."""
    out = []
    for rpm in sorted({r["rotor_speed_rpm"] for r in runs}):
        rs = [r for r in runs if r["rotor_speed_rpm"] == rpm]
        row = {k: float(np.mean([r[k] for r in rs])) for k in rs[0] if k != "seed"}
        for k in ("eta", "mean_power_W"):
            row[f"{k}_sd"] = float(np.std([r[k] for r in rs], ddof=1)) if len(rs) > 1 else 0.0
        row["n_seeds"] = len(rs)
        out.append(row)
    return out


def sweep(rpms, duration_s, out_dir, element_radius_m=None, n_segments=5, seeds=(0,), root=None,
          progress=True, **settings):
    """Batch runs at each rotor speed and seed (the seed picks the segments' packings and
    orientations); returns the rows of sweep.csv (means over the seeds). Every run's row is
    in runs.csv; a sweep run again into the same folder reuses the finished runs (same speed,
    seed, duration, element size and batch)."""
    from model.parameters import load_root_model
    from model.scenarios.hammer_mill import MillSettings, run_mill, DEFAULT_ELEMENT_RADIUS_M
    root = root or load_root_model()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r_el = element_radius_m or DEFAULT_ELEMENT_RADIUS_M
    done = [r for r in _read_rows(out / "runs.csv")
            if r["duration_s"] == duration_s and r.get("element_radius_m") == r_el
            and r.get("n_segments") == n_segments]
    runs = []
    for rpm in rpms:
        for seed in seeds:
            old = [r for r in done if r["rotor_speed_rpm"] == float(rpm) and r["seed"] == seed]
            if old:
                runs.append(old[0])
                continue
            s = MillSettings(rotor_speed_rpm=float(rpm), duration_s=duration_s,
                             n_segments=n_segments, element_radius_m=r_el, seed=int(seed),
                             progress=progress, snapshot_times_s=[], **settings)
            t = time.time()
            res = run_mill(root, s, out / f"rpm_{rpm:g}_seed_{int(seed)}")
            row = _run_row(res, rpm, seed, duration_s, time.time() - t)
            row.update(element_radius_m=r_el, n_segments=n_segments)
            runs.append(row)
            print(json.dumps(row), flush=True)
            write_sweep(runs + [r for r in done if r not in runs], out, "runs.csv")
    rows = mean_rows(runs)
    write_sweep(rows, out)
    plot_sweep(rows, out / "sweep.png")
    return rows


def write_sweep(rows, out, name="sweep.csv"):
    keys = list(rows[0].keys())
    with open(Path(out) / name, "w") as f:
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(f"{r[k]:.6g}" for k in keys) + "\n")


def plot_sweep(rows, path):
    plt = _plt()
    rpm = np.array([r["rotor_speed_rpm"] for r in rows])
    eta = np.array([r["eta"] for r in rows])
    p = np.array([r["mean_power_W"] for r in rows])
    eta_sd = np.array([r.get("eta_sd", 0.0) for r in rows])
    p_sd = np.array([r.get("mean_power_W_sd", 0.0) for r in rows])
    n = int(min(r.get("n_seeds", 1) for r in rows))
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.errorbar(rpm, 100 * eta, yerr=100 * eta_sd, fmt="o-", capsize=3,
                label="breakage rate eta (left)")
    ax.set_xlabel("rotor speed (r/min)")
    ax.set_ylabel("breakage rate at the end of the run (%)")
    ax2 = ax.twinx()
    ax2.errorbar(rpm, p, yerr=p_sd, fmt="s--", color="tab:red", capsize=3,
                 label="mean shaft power (right)")
    ax2.set_ylabel("mean shaft power (W)", color="tab:red")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    seeds = f", mean and sd of {n} seeds" if n > 1 else ""
    ax.set_title(f"hammer mill speed sweep ({rows[0]['duration_s']:g} s per run{seeds})",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run(root, out_dir, duration_s=0.06):
    """Short batch run at 2840 r/min for ``make run``; returns its summary's final row."""
    from model.scenarios.hammer_mill import MillSettings, run_mill
    res = run_mill(root, MillSettings(duration_s=duration_s, progress=True), out_dir, log=print)
    plot_run(out_dir)
    f = res.summary["final"]
    return dict(final=f, real_time_factor=res.summary["real_time_factor"],
                element_radius_m=res.summary["element_radius_m"], stages=res.summary["stages"])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.mill_sweep")
    ap.add_argument("--out", required=True)
    ap.add_argument("--rpms", default="1500,2000,2500,2840,3500")
    ap.add_argument("--duration", type=float, default=0.06)
    ap.add_argument("--element-radius", type=float, default=None)
    ap.add_argument("--segments", type=int, default=5)
    ap.add_argument("--seeds", default="0", help="comma list: runs per speed, averaged")
    ap.add_argument("--plot-only", action="store_true", help="re-plot DIR/sweep.csv")
    a = ap.parse_args(argv)
    if a.plot_only:
        with open(Path(a.out) / "sweep.csv") as f:
            rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
        plot_sweep(rows, Path(a.out) / "sweep.png")
        return 0
    rpms = [float(x) for x in a.rpms.split(",")]
    sweep(rpms, a.duration, a.out, a.element_radius, a.segments,
          [int(x) for x in a.seeds.split(",")])
    print(f"sweep in {a.out}/sweep.csv, plot {a.out}/sweep.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
