"""Features compared between measurement and model, and the observations they form.

Compression curve features (the same code for measured and simulated curves):

* ``initial_stiffness_N_mm``: slope of a straight line through the loading branch between
  10 % and 40 % of the peak force;
* ``F_R_N``, ``L_mm``: the peak force and the displacement at it;
* ``post_peak_slope_N_mm``: secant from the peak to the first point after it below 70 % of
  the peak and beyond its displacement (missing when the curve never falls that far).

Mill features: the breakage rate at each sampled time, the shaft power at each sampled time
(the mean power over the interval ending there), and the no-load power per speed (the mean
over a run).

An *observation* is one feature of one condition: its measured replicate values; the model's
values per packing seed are added by the simulation step.
"""
import math
from collections import OrderedDict

import numpy as np

COMPRESSION_FEATURES = ("initial_stiffness_N_mm", "F_R_N", "L_mm", "post_peak_slope_N_mm")
SUMMARY_FEATURES = ("F_R_N", "L_mm")
LOW, HIGH, POST = 0.1, 0.4, 0.7


def curve_features(displacement_mm, force_N):
    d = np.asarray(displacement_mm, float)
    f = np.asarray(force_N, float)
    k = int(np.argmax(f))
    F_R = float(f[k])
    out = dict(F_R_N=F_R, L_mm=float(d[k]), initial_stiffness_N_mm=math.nan,
               post_peak_slope_N_mm=math.nan)
    sel = np.flatnonzero((f[:k + 1] >= LOW * F_R) & (f[:k + 1] <= HIGH * F_R))
    if sel.size >= 2:
        out["initial_stiffness_N_mm"] = float(np.polyfit(d[sel], f[sel], 1)[0])
    after = np.flatnonzero((f[k:] < POST * F_R) & (d[k:] > d[k]))
    if after.size:   # the first sample below 70 % beyond the peak's displacement
        j = k + int(after[0])
        out["post_peak_slope_N_mm"] = float((f[j] - F_R) / (d[j] - d[k]))
    return out


def compression_label(direction, diameter_mm, length_mm, speed_mm_s):
    return f"{direction} {diameter_mm:g}x{length_mm:g} mm at {speed_mm_s:g} mm/s"


def _group(ids, keys):
    groups = OrderedDict()
    for tid, key in zip(ids, keys):
        groups.setdefault(key, OrderedDict()).setdefault(tid, None)
    return groups


def observations(measured):
    """The measured observations: a list of dicts (experiment, condition, label, feature,
    values) in a stable order."""
    obs = []
    # compression: curves, then summaries (conditions may come from both)
    per_cond = OrderedDict()
    for table, feats in ((measured.compression, COMPRESSION_FEATURES),
                         (measured.summary, SUMMARY_FEATURES)):
        if table is None:
            continue
        ids = table["test_id"]
        for tid in dict.fromkeys(ids):
            sel = np.flatnonzero(ids == tid)
            r0 = sel[0]
            cond = dict(direction=str(table["direction"][r0]),
                        diameter_mm=float(table["diameter_mm"][r0]),
                        length_mm=float(table["length_mm"][r0]),
                        loading_speed_mm_s=float(table["loading_speed_mm_s"][r0]))
            key = tuple(cond.values())
            if "displacement_mm" in table:
                fv = curve_features(table["displacement_mm"][sel], table["force_N"][sel])
            else:
                fv = dict(F_R_N=float(table["F_R_N"][r0]), L_mm=float(table["L_mm"][r0]))
            entry = per_cond.setdefault(key, dict(cond=cond, tests={}))
            entry["tests"][str(tid)] = fv
    for key, e in per_cond.items():
        cond = e["cond"]
        label = compression_label(*key)
        for feat in COMPRESSION_FEATURES:
            vals = [fv[feat] for fv in e["tests"].values() if feat in fv and math.isfinite(fv[feat])]
            if vals:
                obs.append(dict(experiment="compression", condition=cond, label=label,
                                feature=feat, values=np.array(vals), tests=list(e["tests"])))
    m = measured.mill
    if m is not None:
        ids = m["run_id"]
        loaded = OrderedDict()
        idle = OrderedDict()
        for rid in dict.fromkeys(ids):
            sel = np.flatnonzero(ids == rid)
            rpm = float(m["rotor_speed_rpm"][sel[0]])
            fed = float(m["fed_mass_kg"][sel[0]])
            t = m["time_s"][sel]
            if fed > 0:
                e = loaded.setdefault((rpm, fed), dict(runs=[], times=None))
                e["runs"].append((t, m["breakage_rate"][sel], m["shaft_power_W"][sel]))
            else:
                idle.setdefault(rpm, []).append(float(np.mean(m["shaft_power_W"][sel])))
        for (rpm, fed), e in loaded.items():
            cond = dict(rotor_speed_rpm=rpm, fed_mass_kg=fed)
            label = f"{rpm:g} r/min, {fed * 1e3:g} g fed"
            times = sorted({round(float(x), 9) for run in e["runs"] for x in run[0]})
            for feat, col in (("breakage_rate", 1), ("shaft_power_W", 2)):
                for tt in times:
                    vals = [float(run[col][np.argmin(abs(run[0] - tt))]) for run in e["runs"]
                            if np.min(abs(run[0] - tt)) < 1e-9]
                    if vals:
                        obs.append(dict(experiment="mill", condition=dict(cond, time_s=tt),
                                        label=f"{label} at {tt:g} s", feature=feat,
                                        values=np.array(vals)))
        for rpm, vals in idle.items():
            obs.append(dict(experiment="mill", condition=dict(rotor_speed_rpm=rpm, fed_mass_kg=0.0),
                            label=f"{rpm:g} r/min, no load", feature="no_load_power_W",
                            values=np.array(vals)))
    return obs
