"""The discrepancy workflow: simulate, locate, name, add; verdict.json and report.md.

    python -m cosim.discrepancy --measured DIR --out DIR [--root-model FILE] [--seeds 8]

1. Simulate the measured conditions with the current model (``--seeds`` packings per
   compression configuration, ``--mill-seeds`` per mill condition), plus the runs the
   surrogate needs (strength x 1.15; each DEM-resolved effect at 1 and 2 x its typical
   size; same packings).
2. Locate: z per observation against the noise model (:mod:`cosim.discrepancy.stats`),
   flagged after Holm's correction.
3. Name: every candidate of the effect library (those not already on) fitted as a nested
   extension together with the base strength scale on the fitted conditions; BIC, boundary
   corrected LRT, held-out RMS z; the verdict by the thresholds in ``stats.THRESHOLDS``.
4. Add: the new root model file(s) with the effect switched on and fitted, re-run in full
   at every measured condition; the gap (RMS z) before and after per experiment on the
   fitted and held-out conditions, from full runs only.
"""
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cosim.calibration.executor import RunStore, make_executor
from cosim.discrepancy import simulate as sim_
from cosim.discrepancy.data import read_measured
from cosim.discrepancy.features import observations
from cosim.discrepancy.stats import (BASE_REFIT, THRESHOLDS, decide, fit_candidate, locate,
                                     noise_model, score)
from cosim.discrepancy.surrogate import STRENGTH_STEP, Surrogate
from model import effects as effects_lib
from model.parameters import load_root_model, save_root_model

HOLD_OUT_SHARE = 1 / 3


# ------------------------------------------------------------------ held-out conditions
def condition_key(o):
    c = o["condition"]
    if o["experiment"] == "compression":
        return ("compression", c["direction"], c["diameter_mm"], c["length_mm"],
                c["loading_speed_mm_s"])
    if o["feature"] == "no_load_power_W":
        return ("mill_no_load", c["rotor_speed_rpm"])
    return ("mill", c["rotor_speed_rpm"], c["fed_mass_kg"])


def held_out_conditions(obs):
    """The conditions held out of every fit: those at an interior level of some factor
    (a speed or size between two others measured with everything else equal), so that their
    prediction is an interpolation the fitted conditions bracket; at most a third of each
    experiment's conditions, the most interior first, then those whose levels the other
    conditions repeat most. Deterministic; none where no factor has three levels."""
    keys = list(dict.fromkeys(condition_key(o) for o in obs))
    held = []
    for group in ("compression", "mill", "mill_no_load"):
        ks = [k for k in keys if k[0] == group]
        nf = len(ks[0]) - 1 if ks else 0

        def bracketed(k, pool):
            n = 0
            for j in range(nf):
                same = [q for q in pool if all(q[1 + i] == k[1 + i] for i in range(nf) if i != j)]
                lv = [q[1 + j] for q in same if q != k]
                if any(x < k[1 + j] for x in lv) and any(x > k[1 + j] for x in lv):
                    n += 1
            return n

        def rank(k):
            repeats = sum(sum(1 for q in ks if q != k and q[1 + j] == k[1 + j]) for j in range(nf))
            return (-bracketed(k, ks), -repeats, str(k))

        chosen = []
        for k in sorted(ks, key=rank):
            if len(chosen) + 1 > int(HOLD_OUT_SHARE * len(ks) + 1e-9):
                break
            rest = [q for q in ks if q not in chosen]
            if bracketed(k, [q for q in rest if q != k] + [k]) and bracketed(k, rest):
                chosen.append(k)
        held += chosen
    return held


# ------------------------------------------------------------------ simulation
def _points(candidates):
    pts = {"base": (1.0, {}), "strength": (STRENGTH_STEP, {})}
    for name in candidates:
        eff = effects_lib.get_effect(name)
        if eff.surrogate == "dem" and "compression" in eff.scenarios:
            for k in (1, 2):
                pts[f"{name}:{k}"] = (1.0, {name: eff.typical(float(k))})
    return pts


def simulate_points(obs, root, points, executor, store, seeds, mill_seeds, desc="model runs"):
    loaded = sim_.mill_loaded(obs)
    items, where = [], []
    cfgs_of = {}
    for pname, (scale, eff) in points.items():
        r = sim_.scaled_root(root, scale, {**root.effects, **eff})
        cfgs = cfgs_of[pname] = sim_.compression_configs(obs, r)   # per speed if r reads it
        for cfg in cfgs:
            for sd in seeds:
                items.append(sim_.compression_item(r, cfg, sd))
                where.append(("comp", pname, cfg))
        if pname in ("base", "strength"):             # the mill's DEM: losses are added after
            for (rpm, fed), times in loaded.items():
                for sd in mill_seeds:
                    items.append(sim_.mill_item(root, rpm, fed, times, sd, scale))
                    where.append(("mill", pname, (rpm, fed)))
    outs = sim_.run_items(executor, store, items, desc)
    comp = {p: {c: [] for c in cfgs_of[p]} for p in points}
    mill = {p: {k: [] for k in loaded} for p in ("base", "strength")}
    for (kind, pname, key), out in zip(where, outs):
        if kind == "comp":
            comp[pname][key].append(sim_.compression_values(out))
        else:
            mill[pname][key].append(out[0])
    return comp, mill


def full_run_predictions(obs, root, strength_scale, effects, executor, store, seeds,
                         mill_seeds, desc):
    """The seed means of every observation from full runs of ``root`` with its strengths x
    ``strength_scale`` and ``effects`` on (mill losses added with the mill's own loss
    function)."""
    new = sim_.scaled_root(root, strength_scale, {**root.effects, **effects})
    for o in obs:
        o["cfg"] = sim_.obs_cfg(o, new)
    comp, mill = simulate_points(obs, root, {"base": (strength_scale, effects)}, executor,
                                 store, seeds, mill_seeds, desc)
    comp["strength"] = comp["base"]
    mill["strength"] = mill["base"]
    s = Surrogate(obs, comp, mill, [])
    loss = {k: v for k, v in new.effects.items()
            if "mill" in effects_lib.get_effect(k).scenarios}
    return s.predict(0.0, loss), comp


# ------------------------------------------------------------------ the workflow
def run_workflow(measured_dir, out_dir, root_model=None, seeds=tuple(range(8)), mill_seeds=(0, 1),
                 workers=2, store_dir=None, candidates=None, progress=True, log=print,
                 confirm=True):
    """The whole workflow; ``confirm=False`` skips step 4's full runs (the verdict without
    its confirmation: for the confusion table only)."""
    t0 = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    measured = read_measured(measured_dir)
    obs = observations(measured)
    root = load_root_model(root_model)
    for o in obs:
        o["cfg"] = sim_.obs_cfg(o, root)
    if candidates is None:
        candidates = [n for n in effects_lib.EFFECTS if n not in root.effects]
    experiments = sorted({o["experiment"] for o in obs})
    candidates = [n for n in candidates
                  if set(effects_lib.get_effect(n).scenarios) & set(experiments)]
    store = RunStore(store_dir or out / "runs")
    ex = make_executor(workers, progress=progress)
    try:
        log(f"simulate: {len(obs)} observations, candidates {', '.join(candidates)}")
        comp, mill = simulate_points(obs, root, _points(candidates), ex, store, seeds, mill_seeds)
        sur = Surrogate(obs, comp, mill, candidates)
        keep = np.isfinite(sur.base)
        dropped = [f"{o['label']}: {o['feature']}" for o, k in zip(obs, keep) if not k]
        if not keep.all():
            obs = [o for o, k in zip(obs, keep) if k]
            sur = Surrogate(obs, comp, mill, candidates)
        sigma, pooled = noise_model(obs, sur)
        bad = [f for f, P in pooled.items() if not P["usable"]]
        if bad:
            keep = np.array([o["feature"] not in bad for o in obs])
            dropped += [f"{o['label']}: {o['feature']} (no scatter estimate: add replicates or "
                        f"model seeds)" for o, k in zip(obs, keep) if not k]
            obs = [o for o, k in zip(obs, keep) if k]
            sur = Surrogate(obs, comp, mill, candidates)
            sigma, pooled = noise_model(obs, sur)
        mean = np.array([float(np.mean(o["values"])) for o in obs])
        pred0 = sur.predict(0.0, {})     # the current model: seed means of full runs
        loc = locate(obs, pred0, sigma, pooled)
        flagged = [r for r in loc if r["flagged"]]
        log(f"locate: {len(flagged)} of {len(loc)} comparisons flagged")
        held = held_out_conditions(obs)
        held_mask = np.array([condition_key(o) in held for o in obs])
        fit_mask = ~held_mask
        fits = {BASE_REFIT: fit_candidate(BASE_REFIT, sur, mean, sigma, fit_mask)}
        for name in candidates:
            fits[name] = fit_candidate(name, sur, mean, sigma, fit_mask)
        score(fits, held_mask)
        verdict = decide(fits, bool(flagged))
        log(f"name: {verdict['status']} {verdict.get('effect') or verdict.get('candidates') or ''}")
        # 4. add: new model files, full runs
        chosen = ([verdict["effect"]] if verdict["status"] == "named" else
                  verdict.get("candidates", []) if verdict["status"] == "ambiguous" else [])
        if not confirm:
            chosen = []
        z_before = (mean - pred0) / sigma
        after = {}
        for name in chosen:
            f = fits[name]
            new = sim_.scaled_root(root, f["strength_scale"], {**root.effects, **f["effects"]})
            meta = dict(new.meta)
            meta.update(name=f"{root.name}+{name}", derived_from=root.source_path or root.name,
                        discrepancy=dict(effect=name, parameters=f["effects"][name],
                                         strength_scale=f["strength_scale"],
                                         measured=str(measured_dir)))
            new = replace(new, meta=meta)
            path = out / f"root_model_with_{name}.json"
            save_root_model(new, path)
            pred1, _ = full_run_predictions([dict(o) for o in obs], root, f["strength_scale"],
                                            f["effects"], ex, store, seeds, mill_seeds,
                                            desc=f"full runs with {name}")
            after[name] = dict(path=str(path), pred=pred1, z=(mean - pred1) / sigma,
                               surrogate_pred=f["pred"])
    finally:
        ex.close()
    gaps = {}
    for name, a in after.items():
        gaps[name] = gap_table(obs, z_before, a["z"], held_mask)
    res = dict(obs=obs, mean=mean, sigma=sigma, pooled=pooled, pred0=pred0, loc=loc,
               fits=fits, verdict=verdict, held=held, held_mask=held_mask, after=after,
               gaps=gaps, candidates=candidates, root=root, dropped=dropped,
               separating=None, wall_s=None, seeds=list(seeds), mill_seeds=list(mill_seeds),
               measured_dir=str(measured_dir), comp=comp, store=store)
    if verdict["status"] == "ambiguous":
        res["separating"] = separating_experiment(obs, sur, fits, verdict["candidates"], sigma)
    res["wall_s"] = time.time() - t0
    from cosim.discrepancy.report import write_outputs
    write_outputs(res, out)
    return res


def gap_table(obs, z_before, z_after, held_mask):
    rows = {}
    for exp in sorted({o["experiment"] for o in obs}):
        em = np.array([o["experiment"] == exp for o in obs])
        for part, m in (("fitted", em & ~held_mask), ("held_out", em & held_mask)):
            if m.any():
                rows.setdefault(exp, {})[part] = dict(
                    rms_z_before=float(np.sqrt(np.mean(z_before[m] ** 2))),
                    rms_z_after=float(np.sqrt(np.mean(z_after[m] ** 2))), n=int(m.sum()))
    return rows


def separating_experiment(obs, sur, fits, names, sigma):
    """The new condition (an existing configuration at another loading speed, or a no-load
    run at another rotor speed) where the two candidates' predictions differ most, in units
    of the noise the observation of that feature would have."""
    a, b = (fits[n] for n in names)
    best = None
    speeds = (0.01, 0.1, 1.0, 10.0, 100.0)
    rpms = (500.0, 1000.0, 2000.0, 3000.0, 4000.0)
    trial = []
    for i, o in enumerate(obs):
        c = o["condition"]
        if o["experiment"] == "compression":
            for v in speeds:
                q = dict(o, condition=dict(c, loading_speed_mm_s=v))
                q["label"] = o["label"].rsplit(" at ", 1)[0] + f" at {v:g} mm/s"
                trial.append((q, sigma[i] / max(abs(sur.base[i]), 1e-300)))
        elif o["feature"] == "no_load_power_W":
            for w in rpms:
                q = dict(o, condition=dict(c, rotor_speed_rpm=w), label=f"{w:g} r/min, no load")
                trial.append((q, sigma[i]))
    if not trial:
        return None
    tobs = [t[0] for t in trial]
    ts = Surrogate.__new__(Surrogate)
    ts.__dict__.update(sur.__dict__)
    # the same per-observation arrays, re-indexed onto the trial conditions
    idx = []
    for q in tobs:
        idx.append(next(i for i, o in enumerate(obs) if o["feature"] == q["feature"]
                        and o.get("cfg") == q.get("cfg") and o["experiment"] == q["experiment"]
                        and (o["experiment"] == "compression" or o["feature"] == "no_load_power_W")))
    idx = np.array(idx)
    for k in ("base", "model_sd", "n_seeds", "beta", "omega"):
        setattr(ts, k, getattr(sur, k)[idx].copy())
    ts.kind = sur.kind[idx]
    ts.comp = np.flatnonzero(ts.kind == "compression")
    ts.obs = tobs
    ts.speed_m_s = np.array([q["condition"].get("loading_speed_mm_s", math.nan) * 1e-3
                             for q in tobs])
    ts.omega = np.array([q["condition"].get("rotor_speed_rpm", 0.0) * 2 * math.pi / 60
                         for q in tobs])
    ts.dem = {k: (p, off, th, a_[idx], b_[idx]) for k, (p, off, th, a_, b_) in sur.dem.items()}
    pa = ts.predict(a["log_strength_scale"], a["effects"])
    pb = ts.predict(b["log_strength_scale"], b["effects"])
    for (q, rel), x, y in zip(trial, pa, pb):
        s = rel * max(abs(x), abs(y)) if q["experiment"] == "compression" else rel
        d = abs(x - y) / max(s, 1e-300)
        if best is None or d > best["separation_sigma"]:
            best = dict(condition=q["label"], feature=q["feature"], separation_sigma=float(d),
                        predictions={names[0]: float(x), names[1]: float(y)})
    return best
