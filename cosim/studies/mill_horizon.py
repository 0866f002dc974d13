"""The study's horizon (5 to 30 s) with the reduced-order mill, and its check against the DEM.

    python -m cosim.studies.mill_horizon --rotor-speed 2840 --until 30 [--out DIR]
        [--fed-mass 0.0263] [--model model/parameters/mill_reduced.json] [--check RUNS_DIR]

Prints the breakage rate (mass through the 0.5 mm screen / mass fed) at 5, 10, ..., the
horizon and the specific energy, from the batch grinding equation with the DEM's own
breakage kinetics (``model.scenarios.mill.population_balance``); writes ``horizon.csv``,
``horizon.json`` and ``horizon.png``. ``--check RUNS_DIR`` (the ``--runs`` folder of the
calibration, ``python -m model.scenarios.mill.kinetics``) compares it with every stored DEM
run at that speed that is longer than the calibration window: the reduced model starts from
the DEM's state at the window's start (class masses in the chamber, mass passed) and runs
on, fed as the DEM's chamber received the rest of the batch from the chute; ``check.csv`` and ``check.png``
hold eta(t) of both, with the DEM's seed scatter. Runs in that folder fed as the FMU feeds
(``model.scenarios.mill.kinetics.run_kinetics(..., feed_rate_kg_s=F)``) are compared from an
empty chamber on (``check_fed.csv``, and the lines printed).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

# the model package is imported inside the functions: with --fmu this process loads only
# the FMU (as an importer would; the FMU brings its own copy of the package)

FED_MASS_KG = 0.0263        # the default batch: 5 segments of the calibrated root


def horizon(model, rotor_speed_rpm, until_s, fed_kg=FED_MASS_KG, every_s=5.0, loss_W=0.0):
    """Rows at every ``every_s`` up to ``until_s`` (and a fine curve for the plot)."""
    from model.scenarios.mill.population_balance import batch_curve
    from model.validation import ParameterError
    if until_s <= 0:
        raise ParameterError(f"until_s = {until_s:g} s must be > 0")
    marks = [every_s * k for k in range(1, int(math.floor(until_s / every_s + 1e-9)) + 1)]
    if not marks or marks[-1] < until_s - 1e-9:
        marks.append(until_s)
    rows = batch_curve(model, fed_kg, marks, rotor_speed_rpm, loss_W)
    fine = batch_curve(model, fed_kg, np.linspace(0.0, until_s, 301), rotor_speed_rpm, loss_W)
    return rows, fine


def check_against_dem(model, runs_dir, rotor_speed_rpm):
    """Reduced model from each long DEM run's state at the calibration window's start, and
    both eta(t) on the DEM's output times; the DEM's seed mean and sd."""
    from model.scenarios.mill.population_balance import (arrivals_from_record, predict_eta,
                                                         removals_from_record, state_from_record,
                                                         work_from_record)
    from model.validation import ParameterError
    t_a = float(model.meta.get("window_s", [0.06, 0.2])[0])
    t_cal = float(model.meta.get("window_s", [0.06, 0.2])[1])
    recs = []
    for p in sorted(Path(runs_dir).glob("kinetics_*.json")):
        r = json.loads(p.read_text())
        if (abs(r["rotor_speed_rpm"] - rotor_speed_rpm) < 1e-6 and r["duration_s"] > t_cal + 1e-9
                and r.get("feed_rate_kg_s") is None):
            recs.append(r)
    if not recs:
        raise ParameterError(f"no DEM run at {rotor_speed_rpm:g} r/min longer than the "
                             f"calibration window ({t_cal:g} s) in {runs_dir}: run python -m "
                             f"model.scenarios.mill.kinetics --long {rotor_speed_rpm:g}:1.0 "
                             f"--runs {runs_dir}")
    T = min(r["duration_s"] for r in recs)
    t = np.array([x for x in recs[0]["series"]["time_s"] if t_a - 1e-12 <= x <= T + 1e-12])
    dem = np.array([np.interp(t, r["series"]["time_s"], r["series"]["eta"]) for r in recs])
    red, red_floor, red_work, dem_work = [], [], [], []
    for r in recs:
        x, fed = state_from_record(model, r, t_a, outside_to_coarsest=False)
        arr = arrivals_from_record(r)
        e, w = predict_eta(model, x, t_a, t, rotor_speed_rpm, fed, arrivals=arr, with_work=True)
        red.append(e)
        red_work.append(w)
        dem_work.append(work_from_record(r, t_a, t))
        red_floor.append(predict_eta(model, x, t_a, t, rotor_speed_rpm, fed, arrivals=arr,
                                     removals=removals_from_record(r)))
    red, red_floor = np.array(red), np.array(red_floor)
    # the DEM's unresolved remainder: material of elements taken out below the mass floor,
    # which never passes (the reduced model grinds it on)
    ret = []
    for r in recs:
        tb, cum = removals_from_record(r)
        ret.append(np.interp(t, tb, cum / r["fed_mass_kg"], left=0.0))
    ret = np.array(ret)
    sd = dem.std(axis=0, ddof=1) if len(recs) > 1 else np.full(t.size, math.nan)
    # the check's band: 2 seed sd or 1 point (one seed: no scatter, the band is 1 point)
    band = np.maximum(2 * np.nan_to_num(sd, nan=0.0), 0.01)
    seeds = [r["seed"] for r in recs]
    cal = set(int(s) for s in model.meta.get("seeds", []))
    fresh = [i for i, s in enumerate(seeds) if int(s) not in cal]
    return dict(time_s=t, dem_eta=dem, reduced_eta=red, reduced_floor_eta=red_floor,
                dem_work_J=np.array(dem_work), reduced_work_J=np.array(red_work),
                independent=fresh,
                reduced_floor_mean=red_floor.mean(axis=0), dem_retained=ret,
                dem_retained_mean=ret.mean(axis=0), dem_mean=dem.mean(axis=0), dem_sd=sd, band=band,
                reduced_mean=red.mean(axis=0), seeds=seeds, t_from_s=t_a,
                calibration_until_s=t_cal)


def check_fed_against_dem(model, runs_dir, rotor_speed_rpm):
    """The reduced model under a feed: every stored DEM run at this speed fed as the FMU feeds
    it (``run_kinetics(..., feed_rate_kg_s=...)``), against the reduced model from an empty
    chamber at 0 s, fed as the DEM's chamber received the segments. Per run: the breakage
    rate (passed / fed so far) of both on the DEM's output times, the material work of both.
    None if there is no such run."""
    from model.scenarios.mill.population_balance import (arrivals_from_record, predict_eta,
                                                         work_from_record)
    out = []
    for p in sorted(Path(runs_dir).glob("kinetics_*.json")):
        r = json.loads(p.read_text())
        if r.get("feed_rate_kg_s") is None or abs(r["rotor_speed_rpm"] - rotor_speed_rpm) > 1e-6:
            continue
        ser = r["series"]
        t = np.asarray(ser["time_s"], float)
        fed = np.asarray(ser["fed_mass_kg"], float)
        K = model.n_classes
        arr = arrivals_from_record(r)
        # on the bins' own times (1 ms): a segment enters within one bin, not spread over an
        # output interval (10 ms: 2 % of a segment's passage late at 2840 r/min)
        tf = np.union1d(t, arr[0][arr[0] <= t[-1]])
        pf, wf = predict_eta(model, np.zeros(K + 2), 0.0, tf, rotor_speed_rpm, 1.0,
                             arrivals=arr, with_work=True)
        passed, work = np.interp(t, tf, pf), np.interp(t, tf, wf)
        with np.errstate(divide="ignore", invalid="ignore"):
            red = np.where(fed > 0, passed / fed, 0.0)
        out.append(dict(seed=r["seed"], feed_rate_kg_s=r["feed_rate_kg_s"], time_s=t,
                        dem_eta=np.asarray(ser["eta"], float), reduced_eta=red,
                        dem_work_J=float(work_from_record(r, 0.0, [t[-1]])[0]),
                        reduced_work_J=float(work[-1]), fed_kg=float(fed[-1])))
    return out or None


def through_fmu(fmu_path, rotor_speed_rpm=2840.0, until_s=30.0, fed_kg=FED_MASS_KG,
                feed_s=1.0, step_s=0.5, every_s=5.0):
    """The same batch through the FMU (``fidelity = "reduced"``, fmpy): the batch fed at a
    constant rate over ``feed_s``; rows at every ``every_s`` and the whole series."""
    from cosim.fmu_driver import run_fmpy
    inp = [(0.0, {"rotor_speed_rpm": float(rotor_speed_rpm), "feed_rate_kg_s": fed_kg / feed_s}),
           (feed_s, {"feed_rate_kg_s": 0.0})]
    r = run_fmpy(fmu_path, {"fidelity": "reduced"}, inp, stop_time_s=until_s, step_s=step_s)
    if r["status"] != "ok":
        msgs = [m.get("message", str(m)) if isinstance(m, dict) else str(m) for m in r["log"]]
        errs = [m for m in msgs if "refused" in m or "error" in m.lower()] or msgs[-2:]
        raise RuntimeError(f"the FMU (fidelity reduced) stopped: {r['status']}: "
                           + " | ".join(errs[:2]))
    t = np.asarray(r["time_s"], float)
    rows = []
    for k in range(1, int(math.floor(until_s / every_s + 1e-9)) + 1):
        i = int(np.argmin(np.abs(t - every_s * k)))
        rows.append(dict(time_s=float(t[i]), eta=float(r["breakage_rate"][i]),
                         specific_energy_kWh_t=float(r["specific_energy_kWh_t"][i]),
                         energy_J=float(r["energy_J"][i])))
    return rows, r


def _plot_horizon(fine, rows, rpm, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot([r["time_s"] for r in fine], [100 * r["eta"] for r in fine], "-", color="tab:blue",
            label="reduced model (DEM kinetics)")
    ax.plot([r["time_s"] for r in rows], [100 * r["eta"] for r in rows], "o", color="tab:blue")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("breakage rate: mass through the 0.5 mm screen (%)")
    ax.set_title(f"batch at {rpm:g} r/min")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_check(chk, rpm, path):
    """eta(t) of the DEM's seeds and of the reduced model from each seed's state (top), and
    the difference of the means against the check's band, 2 seed sd or 1 point (bottom)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True,
                                 gridspec_kw=dict(height_ratios=[2, 1]))
    t = chk["time_s"]
    for i, sd in enumerate(chk["seeds"]):
        ax.plot(t, 100 * chk["dem_eta"][i], "-", color="0.4", lw=1,
                label="DEM (seeds)" if i == 0 else None)
        ax.plot(t, 100 * chk["reduced_eta"][i], "--", color="tab:blue", lw=1.2,
                label="reduced model from the DEM's state" if i == 0 else None)
        ax.plot(t, 100 * chk["reduced_floor_eta"][i], "-.", color="tab:green", lw=1.2,
                label="reduced model, less what the DEM stopped resolving" if i == 0 else None)
        ax.plot(t, 100 * (1.0 - chk["dem_retained"][i]), ":", color="tab:red", lw=1,
                label="DEM: 100 % - unresolved remainder (its ceiling)" if i == 0 else None)
    for x in (ax, bx):
        x.axvspan(chk["t_from_s"], chk["calibration_until_s"], color="tab:orange", alpha=0.15,
                  label="pooled rates' window" if x is ax else None)
        x.grid(alpha=0.3)
    lim = 100 * chk["band"]
    bx.fill_between(t, -lim, lim, color="0.85", label="2 seed sd or 1 point")
    bx.plot(t, 100 * (chk["reduced_mean"] - chk["dem_mean"]), "-", color="tab:blue", lw=1.2,
            label="reduced - DEM, all seeds")
    fr = chk.get("independent") or []
    if fr and len(fr) < len(chk["seeds"]):
        bx.plot(t, 100 * (chk["reduced_eta"][fr].mean(axis=0) - chk["dem_eta"][fr].mean(axis=0)),
                "--", color="tab:purple", lw=1.2,
                label="the same, seeds not in the calibration ("
                      + ", ".join(str(chk["seeds"][i]) for i in fr) + ")")
    bx.axhline(0.0, color="0.3", lw=0.8)
    bx.set_xlabel("time (s)")
    bx.set_ylabel("difference (points)")
    bx.legend(loc="lower right", fontsize=7)
    ax.set_ylabel("breakage rate (%)")
    ax.set_title(f"reduced model against the DEM, {rpm:g} r/min")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.mill_horizon",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--rotor-speed", type=float, default=2840.0, help="r/min")
    ap.add_argument("--until", type=float, default=30.0, help="horizon (s)")
    ap.add_argument("--every", type=float, default=5.0, help="report interval (s)")
    ap.add_argument("--fed-mass", type=float, default=FED_MASS_KG, help="batch mass (kg)")
    ap.add_argument("--model", help="reduced model file (default: model/parameters/mill_reduced.json)")
    ap.add_argument("--out", default="runs/mill_horizon", help="output folder")
    ap.add_argument("--check", help="folder of the calibration's DEM runs: compare with the long ones")
    ap.add_argument("--fmu", help="run the batch through this FMU (fidelity 'reduced', fmpy, "
                    "fed over the first second) instead: horizon_fmu.csv, horizon_fmu.json")
    a = ap.parse_args(argv)
    if a.fmu:
        return _main_fmu(a)
    from model.scenarios.mill.population_balance import load_reduced
    from model.validation import ParameterError
    try:
        model = load_reduced(a.model)
        rows, fine = horizon(model, a.rotor_speed, a.until, a.fed_mass, a.every)
        chk = fed = None
        if a.check:
            fed = check_fed_against_dem(model, a.check, a.rotor_speed)
            try:
                chk = check_against_dem(model, a.check, a.rotor_speed)
            except ParameterError:
                if not fed:            # neither kind of run: say what to run
                    raise
    except ParameterError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    r_el = model.meta.get("element_radius_m")
    print(f"batch of {a.fed_mass * 1e3:.1f} g at {a.rotor_speed:g} r/min (reduced model, "
          f"calibrated at {', '.join(f'{s:g}' for s in model.speeds_rpm[1:])} r/min"
          + (f" from DEM runs at r' = {1e3 * float(r_el):g} mm" if r_el else "") + "):")
    print("  time (s)   eta (%)   mean power (W)   specific energy (kWh/t)")
    for r in rows:
        print(f"  {r['time_s']:8.1f}   {100 * r['eta']:7.2f}   {r['mean_power_W']:14.1f}   "
              f"{r['specific_energy_kWh_t']:10.2f}")
    with open(out / "horizon.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "eta", "mean_power_W", "specific_energy_kWh_t", "chamber_mass_kg"])
        for r in fine:
            w.writerow([r["time_s"], r["eta"], r["mean_power_W"], r["specific_energy_kWh_t"],
                        r["chamber_mass_kg"]])
    info = dict(rotor_speed_rpm=a.rotor_speed, until_s=a.until, fed_mass_kg=a.fed_mass,
                model=str(a.model or "model/parameters/mill_reduced.json"),
                model_meta={k: v for k, v in model.meta.items() if k not in ("runs", "pooled")},
                at=[{k: v for k, v in r.items() if k != "class_mass_kg"} for r in rows])
    _plot_horizon(fine, rows, a.rotor_speed, out / "horizon.png")
    if chk is not None:
        with open(out / "check.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time_s", "dem_eta_mean", "dem_eta_sd", "reduced_eta_mean",
                        "dem_unresolved_remainder_mean", "reduced_less_unresolved_eta_mean"]
                       + [f"dem_eta_seed{s}" for s in chk["seeds"]]
                       + [f"reduced_eta_seed{s}" for s in chk["seeds"]]
                       + ["dem_work_J_mean", "reduced_work_J_mean"])
            for i, t in enumerate(chk["time_s"]):
                w.writerow([t, chk["dem_mean"][i], chk["dem_sd"][i], chk["reduced_mean"][i],
                            chk["dem_retained_mean"][i], chk["reduced_floor_mean"][i]]
                           + list(chk["dem_eta"][:, i]) + list(chk["reduced_eta"][:, i])
                           + [chk["dem_work_J"][:, i].mean(), chk["reduced_work_J"][:, i].mean()])
        _plot_check(chk, a.rotor_speed, out / "check.png")
        diff = np.abs(chk["reduced_mean"] - chk["dem_mean"])
        # where the DEM still resolves its material (unresolved remainder < 2 % of the batch)
        res_ok = chk["dem_retained"].max(axis=0) < 0.02
        t_res = float(chk["time_s"][res_ok][-1]) if res_ok.any() else float(chk["time_s"][0])
        sdv = np.nan_to_num(chk["dem_sd"], nan=0.0)
        lim = chk["band"]
        within = diff <= lim
        dfl = np.abs(chk["reduced_floor_mean"] - chk["dem_mean"])
        within_fl = dfl <= lim
        fr = chk["independent"]
        d_fr = (np.abs(chk["reduced_eta"][fr].mean(axis=0) - chk["dem_eta"][fr].mean(axis=0))
                if fr else None)
        wd, wr = chk["dem_work_J"].mean(axis=0), chk["reduced_work_J"].mean(axis=0)
        info["check"] = dict(seeds=chk["seeds"], until_s=float(chk["time_s"][-1]),
                             times=int(diff.size), within_2sd_or_1pt_times=int((diff <= lim).sum()),
                             within_2sd_times=int((diff <= 2 * sdv).sum()),
                             independent_seeds=[chk["seeds"][i] for i in fr],
                             independent_max_abs_difference=float(d_fr.max()) if fr else None,
                             independent_within_2sd_or_1pt_times=int((d_fr <= lim).sum()) if fr else None,
                             work_from_s=float(chk["t_from_s"]),
                             dem_work_J_end=float(wd[-1]), reduced_work_J_end=float(wr[-1]),
                             resolved_until_s=t_res,
                             within_2sd_while_resolved=bool(within[res_ok].all()),
                             max_abs_difference_while_resolved=float(diff[res_ok].max()) if res_ok.any() else None,
                             dem_unresolved_remainder_end=float(chk["dem_retained_mean"][-1]),
                             less_unresolved_max_abs_difference=float(dfl.max()),
                             less_unresolved_within_2sd_everywhere=bool(within_fl.all()),
                             max_abs_difference=float(diff.max()),
                             mean_dem_seed_sd=(float(np.nanmean(chk["dem_sd"]))
                                               if np.isfinite(chk["dem_sd"]).any() else None),
                             eta_dem_end=float(chk["dem_mean"][-1]),
                             eta_reduced_end=float(chk["reduced_mean"][-1]))
        c = info["check"]
        print(f"check against the DEM ({len(chk['seeds'])} seeds, to {c['until_s']:g} s): "
              f"eta {100 * c['eta_dem_end']:.1f} % (DEM) against {100 * c['eta_reduced_end']:.1f} % "
              f"(reduced); while the DEM resolves its material (to {c['resolved_until_s']:g} s, "
              f"unresolved remainder < 2 %) the largest difference is "
              f"{100 * (c['max_abs_difference_while_resolved'] or 0):.1f} points (within 2 seed sd "
              f"or 1 point: {c['within_2sd_while_resolved']}); the DEM's unresolved remainder at "
              f"the end: {100 * c['dem_unresolved_remainder_end']:.1f} % of the batch; with that "
              f"remainder taken out as the DEM did, the largest difference over the whole run is "
              f"{100 * c['less_unresolved_max_abs_difference']:.1f} points (within 2 seed sd or "
              f"1 point everywhere: {c['less_unresolved_within_2sd_everywhere']})")
        print(f"  within 2 seed sd or 1 point at {c['within_2sd_or_1pt_times']} of {c['times']} "
              f"output times (within 2 sd: {c['within_2sd_times']})"
              + (f"; the seeds not in the calibration ({', '.join(str(x) for x in c['independent_seeds'])}): "
                 f"largest difference {100 * c['independent_max_abs_difference']:.2f} points, within at "
                 f"{c['independent_within_2sd_or_1pt_times']} of {c['times']}" if fr else "")
              + f"; shaft work on the material from {c['work_from_s']:g} s: "
              f"{c['dem_work_J_end']:.1f} J (DEM) against {c['reduced_work_J_end']:.1f} J (reduced)")
    if fed:
        with open(out / "check_fed.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["seed", "feed_rate_kg_s", "time_s", "dem_eta", "reduced_eta"])
            for f in fed:
                for i, t in enumerate(f["time_s"]):
                    w.writerow([f["seed"], f["feed_rate_kg_s"], t, f["dem_eta"][i], f["reduced_eta"][i]])
        info["check_fed"] = []
        for f in fed:
            d = f["reduced_eta"] - f["dem_eta"]
            k = f["time_s"] >= 0.2            # once there is something to compare
            row = dict(seed=f["seed"], feed_rate_kg_s=f["feed_rate_kg_s"], until_s=float(f["time_s"][-1]),
                       fed_kg=f["fed_kg"], max_abs_difference=float(np.abs(d[k]).max()) if k.any() else None,
                       mean_difference=float(d[k].mean()) if k.any() else None,
                       eta_dem_end=float(f["dem_eta"][-1]), eta_reduced_end=float(f["reduced_eta"][-1]),
                       dem_work_J=f["dem_work_J"], reduced_work_J=f["reduced_work_J"])
            info["check_fed"].append(row)
            print(f"fed as the FMU feeds it ({row['feed_rate_kg_s']:g} kg/s, seed {row['seed']}, to "
                  f"{row['until_s']:g} s): breakage rate {100 * row['eta_dem_end']:.1f} % (DEM) against "
                  f"{100 * row['eta_reduced_end']:.1f} % (reduced), from 0.2 s the reduced model "
                  f"{100 * row['mean_difference']:+.1f} points on average ({100 * row['max_abs_difference']:.1f} "
                  f"at most); work on the material {row['dem_work_J']:.1f} J against "
                  f"{row['reduced_work_J']:.1f} J")
    (out / "horizon.json").write_text(json.dumps(info, indent=1, default=float) + "\n")
    print(f"outputs: {out}/horizon.csv, horizon.json, horizon.png" + (", check.csv, check.png" if chk else "")
          + (", check_fed.csv" if fed else ""))
    return 0


def _main_fmu(a):
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        rows, r = through_fmu(a.fmu, a.rotor_speed, a.until, a.fed_mass, every_s=a.every)
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    with open(out / "horizon_fmu.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "breakage_rate", "shaft_power_W", "specific_energy_kWh_t",
                    "chamber_mass_kg", "fed_mass_kg"])
        for i, ti in enumerate(r["time_s"]):
            w.writerow([ti, r["breakage_rate"][i], r["shaft_power_W"][i],
                        r["specific_energy_kWh_t"][i], r["chamber_mass_kg"][i], r["fed_mass_kg"][i]])
    info = dict(fmu=str(a.fmu), fidelity="reduced", rotor_speed_rpm=a.rotor_speed,
                until_s=a.until, fed_mass_kg=a.fed_mass, at=rows, wall_s=r["wall_s"])
    (out / "horizon_fmu.json").write_text(json.dumps(info, indent=1, default=float) + "\n")
    print(f"batch of {a.fed_mass * 1e3:.1f} g at {a.rotor_speed:g} r/min through the FMU "
          f"(fidelity 'reduced'), {r['wall_s']:.2f} s of wall time:")
    for row in rows:
        print(f"  {row['time_s']:6.1f} s: breakage rate {100 * row['eta']:6.2f} %, "
              f"{row['specific_energy_kWh_t']:.2f} kWh/t")
    return 0


if __name__ == "__main__":
    from cosim.fmu_driver import exit_after_fmu
    exit_after_fmu(main())
