"""Hammer mill: rotor-speed sweeps through the FMU, and plots of one run.

    python -m cosim.studies.mill_sweep --out runs/mill_sweep [--rpms 1500,2000,2500,2840,3500]
        [--feed-rates 1.0] [--feed-mass 0.0263] [--horizons 0.2] [--seeds 0,1]
        [--param hammer_count=4,6] [--fmu build/AstragalusHammerMill.fmu] [--direct]
        [--workers 2] [--scheduler tcp://host:8786]

A sweep is a full factorial of rotor speeds, feed rates, horizons, FMU parameter values
(``--param NAME=V1,V2``, any parameter of the FMU) and packing seeds. Each run loads the FMU
in fmpy (``cosim.fmu_driver.run_fmpy``, 1 ms communication steps): the rotor at its speed
from t = 0 (started at speed, as in the study) and the feed at the feed rate until the feed
mass (default the study's batch of 5 segments) has been asked for; the mill releases the
segments one at a time as its inlet clears. ``--direct`` runs the same mill through its own
API in the worker (``HammerMill.step_to``, the FMU's code path: same outputs to the last
bit, tested) for users without a built FMU. Runs go out through the calibration campaign's
executor (local processes, or Dask with ``--scheduler``) with a progress bar; each is stored
under the SHA-256 of its full inputs, the FMU's content digest included
(``cosim.fmu_driver.fmu_digest``: a rebuild of the same sources keeps it), in ``DIR/runs/``,
so a sweep run again after an interruption, or extended, redoes only what is missing.

Outputs: ``DIR/runs.csv`` (one row per run: its conditions and seed, the outputs at the end,
eta at each quarter of the horizon, mean shaft power and torque since the first feed,
energy, specific energy, masses), ``DIR/sweep.csv`` (per condition: the means over the seeds,
the sds of eta, power and specific energy, the seed count), ``DIR/sweep.json``,
``DIR/sweep.png`` (final eta, mean power and specific energy against speed, seed sd as error
bars) and ``DIR/sweep_eta_time.png`` (eta against time per condition). ``plot_run(DIR)``
turns one direct run's ``mill_timeseries.csv`` into ``DIR/mill_timeseries.png``.

``run(root, out_dir)`` is the short batch run of ``make run`` (cosim.studies.main_job).
"""
import argparse
import csv
import itertools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
STAGE_COLOURS = {1: "tab:green", 2: "tab:orange", 3: "tab:red"}
STAGE_NAMES = {1: "I intact cluster", 2: "II dispersion, bond breakage", 3: "III fine fragments"}


def read_series(path):
    """A CSV as {column: numpy array}: numbers as floats, other columns as strings."""
    with open(path) as f:
        r = csv.reader(f)
        head = next(r)
        rows = [line for line in r if line]
    out = {}
    for k, h in enumerate(head):
        col = [line[k] if k < len(line) else "" for line in rows]
        try:
            out[h] = np.array([float(x) if x != "" else math.nan for x in col])
        except ValueError:
            out[h] = np.array(col, dtype=object)
    return out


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


# ---------------------------------------------------------------------- sweeps through the FMU
BATCH_SEGMENTS = 5           # the study's batch
SEGMENT_MASS_KG = 0.005264680968885777  # a 14 x 37.5 mm segment at 912 kg/m^3 (the mill's)
FMU_DEFAULT = REPO / "build" / "AstragalusHammerMill.fmu"


def feed_schedule(rpm, feed_rate_kg_s, feed_mass_kg, step_s):
    """Zero-order-hold input schedule: the rotor at ``rpm`` from t = 0 (started at speed) and
    the feed at ``feed_rate_kg_s`` until ``feed_mass_kg`` has been asked for (rounded up to
    whole communication steps), then none. The mill releases a segment once the feed owes half
    of one, one at a time as the inlet clears: a high rate over a short time is the study's
    batch."""
    on = 0.0 if feed_rate_kg_s <= 0 or feed_mass_kg <= 0 else \
        math.ceil(feed_mass_kg / feed_rate_kg_s / step_s - 1e-9) * step_s
    sched = [[0.0, {"rotor_speed_rpm": float(rpm), "feed_rate_kg_s": float(feed_rate_kg_s if on else 0.0)}]]
    if on:
        sched.append([on, {"feed_rate_kg_s": 0.0}])
    return sched


def run_inputs(rpm, seed, horizon_s, feed_rate_kg_s=1.0, feed_mass_kg=BATCH_SEGMENTS * SEGMENT_MASS_KG,
               parameters=None, step_s=1e-3, fmu=None, direct=False):
    """The store inputs of one run: through the FMU (``fmu``: its path; keyed by its content
    digest, not its path) or, with ``direct``, through the same mill API in the worker (keyed
    by the model sources)."""
    params = dict(parameters or {})
    params["packing_seed"] = int(seed)
    d = dict(parameters=params, schedule=feed_schedule(rpm, feed_rate_kg_s, feed_mass_kg, step_s),
             stop_time_s=float(horizon_s), step_s=float(step_s),
             condition=dict(rotor_speed_rpm=float(rpm), feed_rate_kg_s=float(feed_rate_kg_s),
                            feed_mass_kg=float(feed_mass_kg), horizon_s=float(horizon_s)))
    if direct:
        d.update(runner="mill_direct", code=_mill_code_tag())
    else:
        from cosim.fmu_driver import fmu_digest
        fmu = Path(fmu or FMU_DEFAULT).resolve()
        d.update(runner="fmu", fmu_digest=fmu_digest(fmu), _fmu_path=str(fmu))
    return d


def _mill_code_tag():
    import hashlib
    h = hashlib.sha256()
    for sub in ("model", "fmu/astramill_hammer_mill.py"):
        p = REPO / sub
        for f in (sorted(p.rglob("*.py")) + sorted(p.rglob("*.json"))) if p.is_dir() else [p]:
            if ".cache" in f.parts or "__pycache__" in f.parts:
                continue
            h.update(str(f.relative_to(REPO)).encode() + b"\0" + f.read_bytes() + b"\0")
    return "mill-" + h.hexdigest()[:16]


def _direct(inputs):
    """The run through the mill's own API: what the FMU's doStep does, step by step."""
    from fmu.astramill_hammer_mill import build_mill, outputs_from_row
    from cosim.fmu_driver import _grid, _schedule
    mill = build_mill(inputs["parameters"])
    at = _schedule(inputs["schedule"])
    grid = _grid(0.0, inputs["stop_time_s"], inputs["step_s"])
    inp = {"rotor_speed_rpm": 0.0, "feed_rate_kg_s": 0.0}
    rows = [(0.0, outputs_from_row(mill.observe()))]
    for k in range(len(grid) - 1):
        inp.update(at(grid[k]))
        mill.set_inputs(**inp)
        rows.append((grid[k + 1], outputs_from_row(mill.step_to(grid[k + 1]))))
    res = {"time_s": np.array([r[0] for r in rows])}
    for name in rows[0][1]:
        res[name] = np.array([r[1][name] for r in rows])
    res["status"] = "ok"
    res["kinetics"] = direct_kinetics(mill)
    return res


def direct_kinetics(mill, window_from_s=None):
    """A direct fines-mode run's breakage kinetics over the batch window (from
    ``model.scenarios.mill.kinetics.WINDOW_FROM_S`` to the end; {} otherwise): impacts and
    specific power per kg held, the selection rate of the coarsest class by the impact
    spectrum and as realised, the screen's passage rate, and the fraction of the fed mass
    taken out below the mass floor. What makes the breakage rate differ between two runs."""
    if not getattr(mill, "fines_on", False) or not getattr(mill, "kinetics_bins", None):
        return {}
    from model.scenarios.mill.kinetics import WINDOW_FROM_S, kinetics_from_bins, rates
    from model.validation import ParameterError
    try:
        r = rates(kinetics_from_bins(mill.kinetics_bins, WINDOW_FROM_S if window_from_s is None
                                     else window_from_s))
    except ParameterError:   # a run shorter than the window, or nothing held in it
        return {}
    fed = float(mill.fines_ledger()["fed_kg"].sum())
    return dict(impacts_per_kg_s=r["impacts_per_kg_s"], specific_power_W_kg=r["specific_power_W_kg"],
                impact_power_W_kg=r["impact_power_W_kg"],
                selection_coarsest_per_s=float(r["selection_per_s"][0]),
                realised_selection_coarsest_per_s=float(r["realised_selection_per_s"][0]),
                screen_rate_per_s=r["screen_rate_per_s"], mean_hold_up_kg=r["mean_hold_up_kg"],
                retained_fraction=float(mill.retained_kg.sum()) / fed if fed > 0 else 0.0)


def run_mill_task(inputs, options=None):
    """Executor runner ``fmu`` / ``mill_direct``: one run; result = the features, curve = the
    time series of every output."""
    t = time.time()
    if inputs["runner"] == "fmu":
        from cosim.fmu_driver import run_fmpy
        r = run_fmpy(inputs["_fmu_path"], inputs["parameters"], inputs["schedule"],
                     stop_time_s=inputs["stop_time_s"], step_s=inputs["step_s"])
        if r["status"] != "ok":
            msgs = [m["message"] for m in r["log"] if m["status"] > 0]
            raise RuntimeError(f"{r['status']}: {' | '.join(msgs[-3:])}")
    else:
        r = _direct(inputs)
    curve = {k: v for k, v in r.items() if isinstance(v, np.ndarray)}
    result = features(curve, inputs, time.time() - t)
    result.update(r.get("kinetics") or {})
    return {"result": result, "curve": curve}


def features(c, inputs, wall_s=math.nan):
    """One run's numbers: final outputs, mean shaft power since the first feed, specific
    energy, and eta at each quarter of the horizon."""
    t = c["time_s"]
    fed = c["fed_mass_kg"] > 0
    t0 = float(t[np.argmax(fed)]) if fed.any() else 0.0
    T = float(t[-1])
    e = float(c["energy_J"][-1])
    powder = float(c["powder_mass_kg"][-1])
    rpm = inputs["condition"]["rotor_speed_rpm"]
    out = dict(time_s=T, breakage_rate=float(c["breakage_rate"][-1]), energy_J=e,
               breakage_rate_fragments=float(c["breakage_rate_fragments"][-1])
               if "breakage_rate_fragments" in c else math.nan,
               mean_power_W=e / (T - t0) if T > t0 else 0.0,
               specific_energy_kWh_t=e / (powder * 3600.0) if powder > 0 else math.nan,
               fed_mass_kg=float(c["fed_mass_kg"][-1]), powder_mass_kg=powder,
               discharged_mass_kg=float(c["discharged_mass_kg"][-1]),
               chamber_mass_kg=float(c["chamber_mass_kg"][-1]),
               intact_bond_fraction=float(c["intact_bond_fraction"][-1]),
               stage=int(c["stage"][-1]), fed_segments=int(c["fed_segments"][-1]),
               first_feed_s=t0, wall_s=round(wall_s, 2))
    out["mean_torque_Nm"] = out["mean_power_W"] / (rpm * 2 * math.pi / 60) if rpm > 0 else 0.0
    for q in (0.25, 0.5, 0.75, 1.0):
        out[f"eta_at_{q * T:.4g}s"] = float(np.interp(q * T, t, c["breakage_rate"]))
    return out


def _factorial(rpms, feed_rates, horizons, seeds, params):
    names = sorted(params)
    for combo in itertools.product(*(params[n] for n in names)):
        for h in horizons:
            for f in feed_rates:
                for rpm in rpms:
                    for seed in seeds:
                        yield dict(zip(names, combo)), float(rpm), float(f), float(h), int(seed)


def sweep(out_dir, rpms, feed_rates=(1.0,), horizons=(0.2,), seeds=(0,), params=None,
          feed_mass_kg=BATCH_SEGMENTS * SEGMENT_MASS_KG, step_s=1e-3, fmu=None, direct=False,
          workers=None, scheduler=None, progress=True, plots=True):
    """Full factorial of rotor speeds x feed rates x horizons x FMU parameter values (``params``:
    {name: [values]}) x seeds, through the FMU in fmpy (default) or the mill's own API
    (``direct``). Runs go out through the campaign's executor (local processes, or Dask with
    ``scheduler``), each stored under the hash of its full inputs (the FMU's content digest
    included) in ``DIR/runs/``: a sweep run again (interrupted or extended) redoes only what
    is missing. Writes ``runs.csv`` (every run), ``sweep.csv`` (means and sds over the seeds)
    and the plots; returns (runs, rows)."""
    from cosim.calibration.executor import RunStore, make_executor
    params = {k: list(v) for k, v in (params or {}).items()}
    check_study_inputs(rpms, feed_rates, horizons, seeds, params, feed_mass_kg, step_s)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not direct:
        fmu = _the_fmu(fmu)
    todo = list(_factorial(rpms, feed_rates, horizons, seeds, params))
    items = [run_inputs(rpm, seed, h, f, feed_mass_kg, p, step_s, fmu, direct)
             for p, rpm, f, h, seed in todo]
    store = RunStore(out)
    with make_executor(workers=workers or min(2, len(items)), scheduler=scheduler, threads=1,
                       progress=progress) as ex:
        records = ex.run(items, store, desc="mill sweep")
        executed, reused = ex.executed, ex.reused
    runs = []
    for (p, rpm, f, h, seed), rec in zip(todo, records):
        if rec["status"] != "ok":
            raise RuntimeError(f"run at {rpm:g} r/min, seed {seed}, {p} failed: {rec['error']}")
        row = dict(rotor_speed_rpm=rpm, feed_rate_kg_s=f, feed_mass_kg=feed_mass_kg, horizon_s=h,
                   **p, seed=seed, key=rec["key"][:12])
        row.update({k: (math.nan if v is None else v) for k, v in rec["result"].items()})
        runs.append(row)
    write_rows(runs, out / "runs.csv")
    rows = mean_rows(runs)
    write_rows(rows, out / "sweep.csv")
    (out / "sweep.json").write_text(json.dumps(dict(
        runner="mill_direct" if direct else "fmu", fmu=None if direct else str(fmu),
        fmu_digest=None if direct else items[0].get("fmu_digest"), executed=executed,
        reused=reused, runs=len(runs)), indent=2) + "\n")
    write_provenance(out / "sweep_provenance.json", "mill_sweep", dict(
        rpms=list(rpms), feed_rates_kg_s=list(feed_rates), horizons_s=list(horizons),
        seeds=list(seeds), params=params, feed_mass_kg=feed_mass_kg, step_s=step_s,
        direct=direct), None if direct else fmu, params)
    if plots:
        plot_sweep(rows, out / "sweep.png")
        plot_eta_time(out, store, todo, records, out / "sweep_eta_time.png")
    return runs, rows


def _the_fmu(fmu=None):
    """A given FMU as it is (it must exist); the default one built, or rebuilt when the
    sources have changed since (``fmu.build.ensure_built``)."""
    if fmu is not None and Path(fmu).resolve() != FMU_DEFAULT.resolve():
        if not Path(fmu).exists():
            raise FileNotFoundError(f"FMU {fmu} not found")
        return Path(fmu)
    from fmu.build import ensure_built
    return ensure_built(FMU_DEFAULT.parent)


def check_study_inputs(rpms, feed_rates=(1.0,), horizons=(0.2,), seeds=(0,), params=None,
                       feed_mass_kg=0.0263, step_s=1e-3, base=None):
    """Refuse a bad study before any run starts: empty lists, unknown FMU parameter names,
    values outside the FMU's declared ranges (a rotor speed above max_rotor_speed_rpm)."""
    spec = {p[0]: p for p in _fmu_parameters()}
    params = dict(params or {})
    for name, vals in (("rpms", rpms), ("feed_rates", feed_rates), ("horizons", horizons),
                       ("seeds", seeds)):
        if not len(list(vals)):
            raise ValueError(f"{name} is empty: give at least one value")
    for name, vals in params.items():
        if name not in spec:
            raise ValueError(f"unknown FMU parameter {name!r}; allowed: {sorted(spec)}")
        if name == "packing_seed":
            raise ValueError("packing_seed is set by the seeds; give --seeds")
        if not len(list(vals)):
            raise ValueError(f"parameter {name} has no values")
        _, typ, unit, lo, hi, *_ = spec[name]
        for v in vals:
            if typ != "String" and not (lo <= float(v) <= hi):
                raise ValueError(f"{name} = {v!r} {unit} is outside the FMU's range "
                                 f"[{lo:g}, {hi:g}] {unit}")
    top = max(float(v) for v in params.get("max_rotor_speed_rpm", [(base or {}).get(
        "max_rotor_speed_rpm", spec["max_rotor_speed_rpm"][5])]))
    for r in rpms:
        if not 0 <= float(r) <= top:
            raise ValueError(f"rotor speed {r!r} r/min is outside the FMU's range [0, {top:g}] "
                             f"r/min (max_rotor_speed_rpm; raise it with --param "
                             f"max_rotor_speed_rpm=...)")
    for f in feed_rates:
        if not 0 <= float(f) <= 1.0:
            raise ValueError(f"feed rate {f!r} kg/s is outside the FMU's range [0, 1] kg/s")
    for h in horizons:
        if not float(h) > 0 or abs(round(float(h) / step_s) * step_s - float(h)) > 1e-9 * max(1, h):
            raise ValueError(f"horizon {h!r} s must be > 0 and a whole number of steps of "
                             f"{step_s:g} s")
    if not feed_mass_kg >= 0:
        raise ValueError(f"feed mass {feed_mass_kg!r} kg must be >= 0")
    for sd in seeds:
        if int(sd) != sd or not 0 <= int(sd) < 2 ** 31:
            raise ValueError(f"seed {sd!r} must be an integer in [0, 2^31)")


def write_provenance(path, study, inputs, fmu=None, params=None):
    """What a study's results came from: its inputs, the root model file and its sha256, the
    FMU's content digest, the seeds, the git commit and the date."""
    import hashlib
    import subprocess
    params = params or {}
    root = [v for v in params.get("root_model_file", [""]) if v] if isinstance(
        params.get("root_model_file"), list) else [params.get("root_model_file") or ""]
    files = [Path(r) for r in root if r] or [REPO / "model" / "parameters" /
                                             "astragalus_root_calibrated.json"]
    try:
        commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "model",
                                     "fmu", "cosim"], capture_output=True, text=True,
                                    timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    d = dict(study=study, inputs=inputs,
             root_model_files=[dict(path=str(f), sha256=hashlib.sha256(f.read_bytes()).hexdigest()
                                    if f.exists() else None) for f in files],
             fmu=str(fmu) if fmu else None, git_commit=commit, uncommitted_changes=dirty,
             date=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    if fmu:
        from cosim.fmu_driver import fmu_digest
        d["fmu_digest"] = fmu_digest(fmu)
    Path(path).write_text(json.dumps(d, indent=2, default=str) + "\n")
    return d


def make_evaluator(out_dir, horizon_s, fmu=None, parameters=None, feed_rate_kg_s=1.0,
                   feed_mass_kg=BATCH_SEGMENTS * SEGMENT_MASS_KG, step_s=1e-3, direct=False,
                   workers=None, scheduler=None, progress=True):
    """``evaluate(points, seeds) -> records`` for the optimisation studies
    (``cosim.studies.mill_optimise``): each point is {"rotor_speed_rpm": ..., and any FMU
    parameter, e.g. "hammer_count", "tip_clearance_m"}; every (point, seed) is one FMU run
    of ``horizon_s`` through the sweep's store in ``out_dir`` (so repeated or interrupted
    optimisations reuse finished runs). A record: {"point", "seed", "time_s",
    "breakage_rate", "energy_J", "powder_mass_kg", "shaft_power_W", "fed_mass_kg", "key"}.
    ``evaluate.count`` counts the (point, seed) runs asked for, ``evaluate.executed`` those
    actually run."""
    from cosim.calibration.executor import RunStore, make_executor
    out = Path(out_dir)
    store = RunStore(out)
    if not direct:
        fmu = _the_fmu(fmu)

    def evaluate(points, seeds):
        todo = [(dict(p), int(sd)) for p in points for sd in seeds]
        items = []
        for p, sd in todo:
            pp = {k: v for k, v in p.items() if k != "rotor_speed_rpm"}
            if "hammer_count" in pp:
                pp["hammer_count"] = int(round(pp["hammer_count"]))
            params = dict(parameters or {}, **pp)
            items.append(run_inputs(p["rotor_speed_rpm"], sd, horizon_s, feed_rate_kg_s,
                                    feed_mass_kg, params, step_s, fmu, direct))
        with make_executor(workers=workers or min(2, len(items)), scheduler=scheduler, threads=1,
                           progress=progress) as ex:
            recs = ex.run(items, store, desc="mill runs")
            evaluate.executed += ex.executed
        evaluate.count += len(todo)
        out_recs = []
        for (p, sd), rec in zip(todo, recs):
            if rec["status"] != "ok":
                raise RuntimeError(f"run {p}, seed {sd} failed: {rec['error']}")
            c = store.load_curve(rec["key"])
            out_recs.append(dict(point=p, seed=sd, key=rec["key"],
                                 **{k: c[k] for k in ("time_s", "breakage_rate", "energy_J",
                                                      "powder_mass_kg", "shaft_power_W",
                                                      "fed_mass_kg")}))
        return out_recs
    evaluate.count = 0
    evaluate.executed = 0
    return evaluate


CONDITION_KEYS = ("rotor_speed_rpm", "feed_rate_kg_s", "feed_mass_kg", "horizon_s")
SPREAD_KEYS = ("breakage_rate", "mean_power_W", "specific_energy_kWh_t")


def mean_rows(runs):
    """One row per condition (everything but the seed): the means over its seeds, the
    standard deviations of eta, power and specific energy (0 for one seed), the seed count."""
    skip = {"seed", "key", "wall_s"}
    cond = [k for k in runs[0] if k not in skip and k in CONDITION_KEYS + tuple(_param_keys(runs))]
    groups = {}
    for r in runs:
        groups.setdefault(tuple(r[k] for k in cond), []).append(r)
    out = []
    for key, rs in groups.items():
        row = dict(zip(cond, key))
        for k in rs[0]:
            if k in skip or k in cond or not isinstance(rs[0][k], (int, float)):
                continue
            v = np.array([r[k] for r in rs], float)
            row[k] = float(np.nanmean(v)) if np.isfinite(v).any() else math.nan
        for k in SPREAD_KEYS:
            v = np.array([r[k] for r in rs], float)
            v = v[np.isfinite(v)]
            row[f"{k}_sd"] = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
        row["n_seeds"] = len(rs)
        out.append(row)
    return out


def _param_keys(runs):
    known = set(CONDITION_KEYS) | {"seed", "key"}
    return [k for k in runs[0] if k not in known and k in _PARAMETER_NAMES]


def _fmu_parameters():
    """The FMU's parameter table (fmu/astramill_hammer_mill.py; imports only pythonfmu)."""
    from fmu.astramill_hammer_mill import PARAMETERS
    return PARAMETERS


_PARAMETER_NAMES = {p[0] for p in _fmu_parameters()}
_PARAMETER_TYPES = {p[0]: p[1] for p in _fmu_parameters()}


def write_rows(rows, path):
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in r.items()})


def write_sweep(rows, out, name="sweep.csv"):
    write_rows(rows, Path(out) / name)


def _others(rows):
    """The conditions other than speed that vary, and each row's label for them."""
    keys = [k for k in rows[0] if k in ("feed_rate_kg_s", "horizon_s") or k in _PARAMETER_NAMES]
    vary = [k for k in keys if len({r[k] for r in rows}) > 1]
    return vary, [", ".join(f"{k} = {r[k]:g}" for k in vary) for r in rows]


def plot_sweep(rows, path):
    """Final breakage rate, mean shaft power and specific energy against rotor speed, the
    seed scatter (sd) as error bars; one line per combination of the other varied conditions."""
    plt = _plt()
    vary, labels = _others(rows)
    fig, axs = plt.subplots(1, 3, figsize=(13, 4.0))
    for lab in dict.fromkeys(labels):
        sel = sorted((r for r, l in zip(rows, labels) if l == lab), key=lambda r: r["rotor_speed_rpm"])
        rpm = [r["rotor_speed_rpm"] for r in sel]
        for ax, k, scale in ((axs[0], "breakage_rate", 100), (axs[1], "mean_power_W", 1),
                             (axs[2], "specific_energy_kWh_t", 1)):
            ax.errorbar(rpm, [scale * r[k] for r in sel],
                        yerr=[scale * r.get(f"{k}_sd", 0.0) for r in sel], fmt="o-", capsize=3,
                        label=lab or None)
    axs[0].set_ylabel("breakage rate at the end (%)")
    axs[1].set_ylabel("mean shaft power (W)")
    axs[2].set_ylabel("specific energy (kWh/t of powder)")
    n = int(min(r.get("n_seeds", 1) for r in rows))
    for ax in axs:
        ax.set_xlabel("rotor speed (r/min)")
        ax.grid(alpha=0.3)
        if vary:
            ax.legend(fontsize=7)
    h = rows[0].get("horizon_s", rows[0].get("time_s", math.nan))
    fig.suptitle(f"hammer mill speed sweep ({h:g} s per run; mean and sd of {n} seed(s))",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_eta_time(out, store, todo, records, path):
    """Breakage rate against time, per condition: the mean over the seeds with the band of
    their range."""
    plt = _plt()
    groups = {}
    for (p, rpm, f, h, seed), rec in zip(todo, records):
        groups.setdefault((rpm, f, h, tuple(sorted(p.items()))), []).append(rec["key"])
    fig, ax = plt.subplots(figsize=(7, 4.3))
    for (rpm, f, h, p), keys in sorted(groups.items()):
        curves = [store.load_curve(k) for k in keys]
        t = curves[0]["time_s"]
        eta = np.array([np.interp(t, c["time_s"], c["breakage_rate"]) for c in curves])
        extra = ", ".join(f"{k} {v:g}" for k, v in p if len({dict(q).get(k) for *_, q in groups}) > 1)
        lab = f"{rpm:g} r/min" + (f", {extra}" if extra else "")
        line, = ax.plot(t, 100 * eta.mean(axis=0), lw=1.5, label=lab)
        if len(curves) > 1:
            ax.fill_between(t, 100 * eta.min(axis=0), 100 * eta.max(axis=0), color=line.get_color(),
                            alpha=0.15)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("breakage rate (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("breakage rate through the FMU (mean of the seeds, band: their range)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run(root, out_dir, duration_s=0.1):
    """Short batch run at 2840 r/min for ``make run``; returns its summary's final row."""
    from model.scenarios.mill import MillSettings, run_mill
    res = run_mill(root, MillSettings(duration_s=duration_s, progress=True), out_dir, log=print)
    plot_run(out_dir)
    f = res.summary["final"]
    return dict(final=f, real_time_factor=res.summary["real_time_factor"],
                element_radius_m=res.summary["element_radius_m"], stages=res.summary["stages"])


def _floats(text):
    return [float(x) for x in text.split(",") if x.strip()]


def _param_arg(items):
    """--param hammer_count=4,6 --param tip_clearance_m=0.003 -> {name: [values]}"""
    out = {}
    for it in items or []:
        name, _, vals = it.partition("=")
        if name not in _PARAMETER_NAMES:
            raise ValueError(f"--param {name}: unknown FMU parameter; allowed: "
                             f"{sorted(_PARAMETER_NAMES)}")
        typ = _PARAMETER_TYPES[name]
        conv = {"Integer": lambda v: int(float(v)), "Real": float, "String": str}[typ]
        out[name] = [conv(v) for v in vals.split(",")]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.mill_sweep",
                                 description="Rotor-speed sweeps of the hammer mill through its FMU")
    ap.add_argument("--out", default=None, help="output folder (needed unless --plot-run)")
    ap.add_argument("--rpms", default="1500,2000,2500,2840,3500", help="r/min, comma list")
    ap.add_argument("--feed-rates", default="1.0", help="kg/s, comma list (while feeding)")
    ap.add_argument("--feed-mass", type=float, default=BATCH_SEGMENTS * SEGMENT_MASS_KG,
                    help="kg fed per run (default: the study's batch of 5 segments)")
    ap.add_argument("--horizons", "--duration", default="0.2", help="simulated s per run, comma list")
    ap.add_argument("--seeds", default="0", help="packing seeds, comma list (averaged)")
    ap.add_argument("--param", action="append", help="NAME=V1,V2 an FMU parameter to sweep")
    ap.add_argument("--step", type=float, default=1e-3, help="communication step, s")
    ap.add_argument("--fmu", default=None, help=f"FMU file (default {FMU_DEFAULT.relative_to(REPO)}, "
                                                f"built when missing)")
    ap.add_argument("--direct", action="store_true",
                    help="run the mill's own API in the workers instead of the FMU (same code path)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None, help="dask.distributed scheduler address")
    ap.add_argument("--plot-only", action="store_true", help="re-plot DIR/sweep.csv")
    ap.add_argument("--plot-run", metavar="RUN_DIR", default=None,
                    help="plot one direct mill run (RUN_DIR/mill_timeseries.csv) and stop")
    a = ap.parse_args(argv)
    if a.plot_run:
        print(plot_run(Path(a.plot_run)))
        return 0
    if not a.out:
        ap.error("--out is required")
    try:
        a.param = _param_arg(a.param)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.plot_only:
        with open(Path(a.out) / "sweep.csv") as f:
            rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
        plot_sweep(rows, Path(a.out) / "sweep.png")
        return 0
    try:
        runs, rows = sweep(a.out, _floats(a.rpms), _floats(a.feed_rates), _floats(a.horizons),
                           [int(x) for x in a.seeds.split(",") if x.strip()], a.param,
                           a.feed_mass, a.step, a.fmu, a.direct, a.workers, a.scheduler)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for r in rows:
        print(f"{r['rotor_speed_rpm']:6.0f} r/min: eta {r['breakage_rate']:.3f} (sd "
              f"{r['breakage_rate_sd']:.3f}), mean power {r['mean_power_W']:.0f} W, "
              f"{r['specific_energy_kWh_t']:.2f} kWh/t, {r['n_seeds']} seed(s)")
    print(f"runs {a.out}/runs.csv, sweep {a.out}/sweep.csv, plots {a.out}/sweep.png, "
          f"{a.out}/sweep_eta_time.png")
    return 0


if __name__ == "__main__":
    from cosim.fmu_driver import exit_after_fmu
    exit_after_fmu(main())
