"""The model side: full DEM runs of the measured conditions, through the calibration's
resumable run store and executors (``OUT/runs``: an interrupted workflow redoes only what is
missing; a store shared between workflows, ``--store``, reuses every run with equal inputs).

Compression: one DEM configuration per (direction, diameter, length); the simulated platen
speed is a numerical choice (1 m/s, quasi-static by the scenario's own check), the
experiment's loading speed reaches the model only through the effects that read it.
Mill: batch runs of whole segments (fed mass / segment mass) at each rotor speed; no-load
runs are not simulated (without material the DEM's shaft power is zero: the model's no-load
power is the effects' loss alone).
"""
from dataclasses import replace

import numpy as np

from cosim.calibration.executor import RunStore, model_code_tag
from model import effects as effects_lib
from model.parameters import RootModel
from model.scenarios.mill.feed import segment_mass_kg

PLATEN_SPEED_M_S = 1.0
MILL_SEED_OFFSET = 0


def scaled_root(root: RootModel, strength_scale=1.0, effects=None):
    """The root model with both critical stresses x ``strength_scale`` and these effects."""
    b = dict(root.bond)
    for k in ("critical_normal_stress_Pa", "critical_shear_stress_Pa"):
        b[k] = float(b[k]) * float(strength_scale)
    return replace(root, bond=b, effects=dict(effects or {}))


def model_dict(root: RootModel):
    return dict(name=root.name, materials=root.materials, interactions=root.interactions,
                bond=root.bond, specimen=root.specimen, effects=root.effects)


def reads_speed(root):
    """Whether the model's effects read the experiment's loading speed (then each speed is
    its own DEM configuration)."""
    return any(e.surrogate == "strength_scale" and "compression" in e.scenarios
               for e, _ in effects_lib.resolve(root.effects))


def obs_cfg(o, root):
    """The DEM configuration an observation needs (None for mill observations)."""
    if o["experiment"] != "compression":
        return None
    c = o["condition"]
    return (c["direction"], c["diameter_mm"], c["length_mm"],
            c["loading_speed_mm_s"] if reads_speed(root) else None)


def compression_item(root, cfg, seed):
    direction, d_mm, l_mm, loading_speed_mm_s = cfg
    s = dict(diameter_m=d_mm * 1e-3, length_m=l_mm * 1e-3, loading=direction,
             platen_speed_m_s=PLATEN_SPEED_M_S)
    if loading_speed_mm_s is not None:
        s["loading_speed_m_s"] = loading_speed_mm_s * 1e-3
    return dict(runner="compression", model=model_dict(root), settings=s, seed=int(seed),
                code=model_code_tag())


def mill_item(root, rpm, fed_kg, times_s, seed, strength_scale=1.0):
    """A batch mill run of ``root`` (its effects left out: the mill's only effect, its loss,
    does not change the DEM and is added after, by the mill's own loss function) with both
    critical stresses x ``strength_scale`` after the coarse-graining correction of ``root``
    itself (the correction is a ratio of coarse to fine strength: a uniform strength scale
    leaves it unchanged, so the workflow never re-calibrates it per candidate)."""
    n_seg = max(1, int(round(fed_kg / segment_mass_kg(root))))
    times = sorted(float(t) for t in times_s)
    return dict(runner="mill_batch", model=model_dict(replace(root, effects={})), seed=int(seed),
                settings=dict(rotor_speed_rpm=float(rpm), n_segments=n_seg,
                              duration_s=max(times), sample_times_s=times,
                              strength_scale=float(strength_scale)),
                code=model_code_tag())


def run_mill_batch(inputs):
    """Executor runner ``mill_batch``: eta and interval-mean shaft power at the sample times."""
    from model.scenarios.mill import MillSettings, run_mill
    from model.scenarios.mill.coarse_graining import resolution_model
    from model.scenarios.mill.settings import element_radius
    m = inputs["model"]
    root = RootModel(name=m.get("name", "discrepancy"), materials=m["materials"],
                     interactions=m["interactions"], bond=m["bond"], specimen=m["specimen"],
                     effects=m.get("effects", {}))
    st = inputs["settings"]
    times = np.asarray(st["sample_times_s"], float)
    every = float(np.min(np.diff(np.r_[0.0, times])))
    s = MillSettings(rotor_speed_rpm=st["rotor_speed_rpm"], n_segments=int(st["n_segments"]),
                     duration_s=float(st["duration_s"]), output_every_s=every / 2,
                     seed=int(inputs["seed"]), snapshot_times_s=[], fragment_times_s=[],
                     # the candidate effects act on the bonds, so the experiment's breakage
                     # rate is the fragment measure (its data were made with it); "fines"
                     # adds a separately fitted sub-grid law between effect and output
                     screen_model=str(st.get("screen_model", "fragments")))
    coarse, _ = resolution_model(root, element_radius(root, s), s.resolution_correction,
                                 log=lambda *a: None)
    coarse = scaled_root(coarse, float(st.get("strength_scale", 1.0)), coarse.effects)
    res = run_mill(coarse, s)     # at its own element radius: no second correction
    t = res.series["time_s"]
    e = np.interp(np.r_[0.0, times], t, res.series["energy_J"])
    eta = np.interp(times, t, res.series["eta"])
    power = np.diff(e) / np.diff(np.r_[0.0, times])
    fed = float(res.summary["segment_mass_kg"]) * int(st["n_segments"])
    return {"result": dict(time_s=times.tolist(), breakage_rate=eta.tolist(),
                           shaft_power_W=power.tolist(), fed_mass_kg=fed,
                           wall_time_s=res.summary["wall_time_s"]),
            "curve": {"time_s": t, "eta": res.series["eta"], "energy_J": res.series["energy_J"]}}


def compression_configs(obs, root):
    cfgs = []
    for o in obs:
        if o["experiment"] == "compression":
            key = obs_cfg(o, root)
            if key not in cfgs:
                cfgs.append(key)
    return cfgs


def mill_loaded(obs):
    """{(rpm, fed_kg): sorted sample times} of the loaded mill observations."""
    out = {}
    for o in obs:
        if o["experiment"] == "mill" and o["feature"] != "no_load_power_W":
            c = o["condition"]
            out.setdefault((c["rotor_speed_rpm"], c["fed_mass_kg"]), set()).add(c["time_s"])
    return {k: sorted(v) for k, v in out.items()}


def run_items(executor, store: RunStore, items, desc):
    """Run (or load) every item; returns [(result, curve)] in order; a failed run raises."""
    outs = executor.run(items, store, desc=desc)
    got = []
    for it, o in zip(items, outs):
        if o.get("status") != "ok":
            raise RuntimeError(f"{desc}: a model run failed ({it['runner']}, seed {it['seed']}): "
                               f"{o.get('error', '')[:400]}")
        got.append((o["result"], store.load_curve(o["key"]) if "key" in o else None))
    return got


def compression_values(result_curve):
    """Curve features of one stored compression run (the stored curve is the recorded one:
    the run's own effects are in it)."""
    from cosim.discrepancy.features import curve_features
    _, curve = result_curve
    return curve_features(curve["displacement_mm"], curve["force_upper_N"])
