"""The DEM mill's breakage kinetics, and the reduced-order model's calibration from them.

    python -m model.scenarios.mill.kinetics [--speeds 1500,2840,4000] [--seeds 0,1]
        [--duration 0.2] [--out model/parameters/mill_reduced.json] [--runs DIR]
        [--long 2840:1.0]

(the committed ``mill_reduced.json``: ``--speeds 1500,2840,4000 --seeds 0,1 --duration 0.2
--long 2840:1.0``, the long runs also serving ``python -m cosim.studies.mill_horizon --check``)

Runs batch mills in ``screen_model="fines"`` (the default batch of 5 segments) at each speed
and seed and reads their kinetics bins (``FinesMixin.kinetics_bins``: impacts, the mass
each impact would break per class, the mass broken, the chamber's class masses x time, the
mass passed and the shaft work, per millisecond). The model's rates (``hold_up_table``):
every bin from ``WINDOW_FROM`` (the batch is in the chamber) to each run's end, pooled over
the seeds and grouped by the bin's hold-up M, with the realised rates of each group

* S_k(M) = mass broken out of class k / integral of class k's mass dt  (1/s)
* D(M)   = mass passed / integral of the fines held in the chamber dt   (1/s)

and every bin with material grouped by its coarse share f = m_0 / M for

* c(f)   = shaft work on the material / integral of the chamber mass dt  (W/kg)

Beside them, over the window from ``WINDOW_FROM`` to ``--duration``, the pooled spectrum
rates S_k = sum_impacts m_i s_k(W_i) / integral of the chamber mass dt, D and c, with their
seed-to-seed spread (the model of sessions 15-20; ``--pooled-only`` writes a file with only
these). Writes the ``BatchGrinding`` table (``model.scenarios.mill.population_balance``)
with its provenance: runs, settings, git commit, wall time.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from model.parameters import load_root_model
from model.scenarios.mill.fines_calibration import _git_commit
from model.scenarios.mill.population_balance import REDUCED_FILE, BatchGrinding
from model.validation import ParameterError

#: the window starts when the batch is in the chamber: at the default feed (5 segments 4 ms
#: apart, down the chute at 2 m/s) the last reaches the rotor by about 0.05 s
WINDOW_FROM_S = 0.06


def kinetics_from_bins(bins, t_from_s, t_to_s=math.inf):
    """Sums of the bins starting in [t_from_s, t_to_s) and the rates they give."""
    sel = [b for b in bins if t_from_s - 1e-12 <= b["t0_s"] < t_to_s - 1e-12]
    if not sel:
        raise ParameterError(f"no kinetics bins in [{t_from_s:g}, {t_to_s:g}) s: the run is "
                             f"shorter than the window")
    tot = {k: sum(np.asarray(b[k], float) for b in sel)
           for k in ("duration_s", "impacts", "energy_J", "broken_kg", "class_kg_s",
                     "passed_kg", "removed_kg", "selection_kg")}
    tot["impact_energy_J"] = float(sum(b.get("impact_energy_J", math.nan) for b in sel))
    return tot


def rates(tot):
    M = float(np.sum(tot["class_kg_s"]))          # kg s of the whole hold-up
    if M <= 0:
        raise ParameterError("the window holds no material in the chamber")
    ck = np.asarray(tot["class_kg_s"], float)
    fines = ck[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        realised = np.where(ck > 0, tot["broken_kg"] / ck, np.nan)
    return dict(selection_per_s=(np.asarray(tot["selection_kg"], float) / M),
                realised_selection_per_s=realised,
                screen_rate_per_s=float(tot["passed_kg"] / fines) if fines > 0 else 0.0,
                specific_power_W_kg=float(tot["energy_J"] / M),
                impacts_per_kg_s=float(tot["impacts"] / M),
                impact_power_W_kg=float(tot.get("impact_energy_J", math.nan) / M),
                mean_hold_up_kg=M / float(tot["duration_s"]) if tot["duration_s"] > 0 else math.nan)


#: the hold-up table's groups: bins whose hold-up lies within a factor HOLD_UP_GROUP_RATIO;
#: a group is measured at a speed with at least MIN_BINS_PER_NODE bins (of 1 ms), and a
#: class's rate in it when the class holds at least MIN_CLASS_SHARE of the group's mass
HOLD_UP_GROUP_RATIO = math.sqrt(2.0)
MIN_BINS_PER_NODE = 10
MIN_CLASS_SHARE = 1e-3
#: the specific power's groups by coarse share m_0 / M (edges; the nodes are their midpoints)
COARSE_SHARE_EDGES = (0.0, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8,
                      0.9, 1.0)


def _carry_donor_shape(v, measured, donor):
    """Fill v[i, j] (n x m [x K]) where ``measured[i, j]`` is False: from speed i's nearest
    measured node e, times the donor speed's shape v_donor(j) / v_donor(e) where the donor
    measured both and v_donor(e) > 0, else v(e) itself."""
    for i in range(v.shape[0]):
        have = np.flatnonzero(measured[i])
        if not have.size:
            continue
        for j in np.flatnonzero(~measured[i]):
            e = int(have[np.argmin(np.abs(have - j))])
            if i != donor and measured[donor, j] and measured[donor, e]:
                vd = v[donor]
                with np.errstate(divide="ignore", invalid="ignore"):
                    f = np.where(vd[e] > 0, vd[j] / vd[e], 1.0)
                v[i, j] = v[i, e] * f
            else:
                v[i, j] = v[i, e]


def _donor(measured, speeds, what):
    """The speed row that measured the most groups; refused where a speed measured none."""
    bad = [f"{speeds[i]:g}" for i in range(len(speeds)) if not measured[i].any()]
    if bad:
        raise ParameterError(f"the kinetics runs at {', '.join(bad)} r/min have no {what}: "
                             f"run them longer")
    return int(np.argmax(measured.sum(axis=1)))


def hold_up_table(bins_by_speed, t_from_s, names, power_from_s=0.0):
    """The realised rates as functions of the chamber's state, from the kinetics bins of each
    speed's runs (``{speed: [bins of all its seeds]}``).

    S and D from the bins starting at or after ``t_from_s``, grouped by their hold-up M (the
    bin's mean chamber mass) on one geometric grid for all speeds:

    * S_k(M) = mass broken out of class k / integral of class k's mass dt (what the fines law
      did on the impacts of the elements that carried class k, not the spectrum's mean over
      the chamber: in the DEM the coarse material is not where the blows are hardest);
    * D(M) = mass passed / integral of the fines held dt.

    The specific power from the bins starting at or after ``power_from_s`` (by default all:
    the feed's arrival included, where the coarse share is highest), grouped by the coarse
    share f = m_0 / M (``COARSE_SHARE_EDGES``): c(f) = shaft work / integral of M dt. The
    work goes mostly into the material still at the element scale: at 2840 r/min c is
    ~45 kW/kg with f < 0.2 and 90-180 kW/kg with f > 0.6, at any hold-up; grouped by the
    hold-up instead, a continuously fed mill (whose hold-up is small but whose fresh
    segments are intact) drew 26 % more work than that table gave.

    A class's rate in a group where it holds less than ``MIN_CLASS_SHARE`` of the mass is the
    nearest group's that has it. Groups a speed never reached are filled from its nearest
    measured group, carried with the shape of the speed that measured the most groups (the
    "donor"): v(j) = v(e) x v_donor(j) / v_donor(e), or v(e) where the donor lacks either.
    Returns (HoldUpTable without the rest row, provenance dict)."""
    from model.scenarios.mill.population_balance import HoldUpTable
    K = len(names)
    speeds = sorted(bins_by_speed)
    n_sp = len(speeds)

    def after(t0):
        out = {n: [b for b in bins_by_speed[n] if b["t0_s"] >= t0 - 1e-12 and b["duration_s"] > 0
                   and np.sum(b["class_kg_s"]) > 0] for n in speeds}
        if not any(out.values()):
            raise ParameterError(f"no kinetics bins with material after {t0:g} s")
        return out

    # ---- S and D by hold-up
    sel = after(t_from_s)
    hold = {n: np.array([np.sum(b["class_kg_s"]) / b["duration_s"] for b in sel[n]]) for n in speeds}
    allM = np.concatenate([hold[n] for n in speeds])
    r = HOLD_UP_GROUP_RATIO
    e0 = math.floor(math.log(allM.min()) / math.log(r))
    m = max(1, int(math.ceil(math.log(allM.max()) / math.log(r) - e0 + 1e-12)))
    edges = r ** (e0 + np.arange(m + 1, dtype=float))
    nodes = np.sqrt(edges[:-1] * edges[1:])
    S = np.full((n_sp, m, K), np.nan)
    D = np.full((n_sp, m), np.nan)
    count = np.zeros((n_sp, m), int)
    for i, n in enumerate(speeds):
        g = np.clip(np.searchsorted(edges, hold[n], side="right") - 1, 0, m - 1)
        for j in range(m):
            grp = [b for b, gj in zip(sel[n], g) if gj == j]
            count[i, j] = len(grp)
            if len(grp) < MIN_BINS_PER_NODE:
                continue
            ck = sum(np.asarray(b["class_kg_s"], float) for b in grp)
            br = sum(np.asarray(b["broken_kg"], float) for b in grp)
            with np.errstate(divide="ignore", invalid="ignore"):
                s_ = np.where(ck >= MIN_CLASS_SHARE * ck.sum(), br / ck, np.nan)
            s_[-1] = 0.0
            S[i, j] = s_
            D[i, j] = sum(b["passed_kg"] for b in grp) / ck[-1] if ck[-1] > 0 else 0.0
        for k in range(K - 1):                 # classes too thin in a measured group
            have = np.flatnonzero(np.isfinite(S[i, :, k]))
            for j in np.flatnonzero(count[i] >= MIN_BINS_PER_NODE):
                if not np.isfinite(S[i, j, k]) and have.size:
                    S[i, j, k] = S[i, have[np.argmin(np.abs(have - j))], k]
    measured = count >= MIN_BINS_PER_NODE
    donor = _donor(measured, speeds, f"hold-up group with {MIN_BINS_PER_NODE} bins after {t_from_s:g} s")
    _carry_donor_shape(S, measured, donor)
    _carry_donor_shape(D, measured, donor)
    S[~np.isfinite(S)] = 0.0                   # a class that never held mass at this speed
    S[:, :, -1] = 0.0

    # ---- c by coarse share
    psel = after(power_from_s)
    fe = np.asarray(COARSE_SHARE_EDGES, float)
    p = fe.size - 1
    shares = 0.5 * (fe[:-1] + fe[1:])
    c = np.full((n_sp, p), np.nan)
    pcount = np.zeros((n_sp, p), int)
    for i, n in enumerate(speeds):
        f = np.array([b["class_kg_s"][0] / np.sum(b["class_kg_s"]) for b in psel[n]])
        g = np.clip(np.searchsorted(fe, f, side="right") - 1, 0, p - 1)
        for j in range(p):
            grp = [b for b, gj in zip(psel[n], g) if gj == j]
            pcount[i, j] = len(grp)
            if len(grp) >= MIN_BINS_PER_NODE:
                c[i, j] = sum(b["energy_J"] for b in grp) / sum(np.sum(b["class_kg_s"]) for b in grp)
    pmeas = pcount >= MIN_BINS_PER_NODE
    pdonor = _donor(pmeas, speeds, f"coarse-share group with {MIN_BINS_PER_NODE} bins")
    _carry_donor_shape(c, pmeas, pdonor)

    table = HoldUpTable(nodes, S, D, measured, shares, c, pmeas)
    prov = dict(group_ratio=r, min_bins_per_node=MIN_BINS_PER_NODE, min_class_share=MIN_CLASS_SHARE,
                bins_per_node=count.tolist(), donor_speed_rpm=float(speeds[donor]),
                from_s=float(t_from_s), coarse_share_edges=list(COARSE_SHARE_EDGES),
                power_bins_per_node=pcount.tolist(), power_donor_speed_rpm=float(speeds[pdonor]),
                power_from_s=float(power_from_s),
                note="realised rates of the DEM's kinetics bins: S and D grouped by hold-up (bins "
                     "from the window's start to each run's end), c grouped by the coarse share "
                     "m_0 / M (all bins); groups a speed did not reach carry the donor speed's "
                     "shape (an assumption: the dependence has the same shape at every speed)")
    return table, prov


def run_kinetics(root, rotor_speed_rpm, seed, duration_s, element_radius_m=None, log=None,
                 progress=False, runs_dir=None, feed_rate_kg_s=None):
    """One batch mill in fines mode; returns a record: its kinetics bins, its series (time,
    eta, energy, chamber mass, fed mass), the fines classes and progeny. With
    ``feed_rate_kg_s`` the mill is fed as the FMU feeds it (``feed_mode="controlled"``: the
    batch's 5 segments as the pool, a segment released whenever the rate has credited half
    of one) instead of the batch; such a run checks the reduced model under a feed
    (``cosim.studies.mill_horizon --check``), not its calibration. With ``runs_dir`` the
    record is stored there as JSON and reused (a campaign resumes without redoing runs); the
    file name holds the inputs and the root model's digest."""
    from model.scenarios.mill import MillSettings, run_mill
    path = None
    if runs_dir is not None:
        dig = root_digest(root)[:12]
        er = "default" if element_radius_m is None else f"{element_radius_m:g}"
        fd = "" if feed_rate_kg_s is None else f"_feed{feed_rate_kg_s:g}kgs"
        path = Path(runs_dir) / f"kinetics_{rotor_speed_rpm:g}rpm_seed{int(seed)}_{duration_s:g}s_r{er}{fd}_{dig}.json"
        if path.exists():
            return json.loads(path.read_text())
    kw = dict(rotor_speed_rpm=float(rotor_speed_rpm), seed=int(seed), duration_s=float(duration_s),
              screen_model="fines", progress=progress, output_every_s=0.01,
              snapshot_times_s=[], fragment_times_s=[])
    if feed_rate_kg_s is not None:
        kw.update(feed_mode="controlled", feed_rate_kg_s=float(feed_rate_kg_s))
    if element_radius_m is not None:
        kw["element_radius_m"] = float(element_radius_m)
    res = run_mill(root, MillSettings(**kw), log=log)
    rec = record_from_result(res)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(rec))
        tmp.replace(path)
    return rec


def record_from_result(res):
    """The kinetics record (plain JSON types) of a finished fines-mode mill run."""
    m = res.mill
    s = m.settings
    return dict(rotor_speed_rpm=float(s.rotor_speed_rpm), seed=int(s.seed), duration_s=float(s.duration_s),
               feed_rate_kg_s=(float(s.feed_rate_kg_s) if s.feed_mode == "controlled" else None),
               element_radius_m=m.r_el, classes=list(m.fines.classes.names()),
               progeny=m.fines.b.tolist(), fed_mass_kg=float(m.mass_fed[m._fed_elements()].sum()),
               wall_s=res.summary["wall_time_s"], dt_s=m.dt,
               series={k: res.series[k].tolist() for k in ("time_s", "eta", "energy_J", "power_W",
                                                           "chamber_mass_kg", "fed_mass_kg")
                       if k in res.series},
               bins=[{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in b.items()}
                     for b in m.kinetics_bins])


def root_digest(root):
    """sha256 of the root model's content (what the reduced model was calibrated with)."""
    import hashlib
    return hashlib.sha256(json.dumps(root.to_dict(), sort_keys=True).encode()).hexdigest()


def calibrate(speeds_rpm, seeds, duration_s=0.2, root_model=None, window_from_s=WINDOW_FROM_S,
              element_radius_m=None, log=print, progress=False, runs_dir=None, run_durations=None,
              window_to_s=None, hold_up_dependent=True):
    """Kinetics at each speed (pooled over seeds) -> ``BatchGrinding`` with provenance.
    ``run_durations`` {speed: s} runs some speeds longer (for a check beyond the window,
    which ends at ``window_to_s``, default ``duration_s``). With ``hold_up_dependent`` the
    model carries the realised rates as functions of the hold-up (``hold_up_table``, from
    every bin after the window's start, the longer runs' included); the window's pooled
    spectrum rates are stored either way."""
    window_to_s = duration_s if window_to_s is None else window_to_s
    if duration_s <= window_from_s:
        raise ParameterError(f"duration_s = {duration_s:g} s must exceed the window start "
                             f"{window_from_s:g} s")
    root = load_root_model(root_model)
    t0 = time.time()
    rows, tables, runs = [], [], []
    names = b = None
    bins_by_speed = {}
    for n in sorted(float(x) for x in speeds_rpm):
        tots = []
        for sd in seeds:
            T = float((run_durations or {}).get(n, duration_s))
            rec = run_kinetics(root, n, sd, max(T, duration_s), element_radius_m,
                               progress=progress, runs_dir=runs_dir)
            names, b = tuple(rec["classes"]), np.asarray(rec["progeny"], float)
            bins_by_speed.setdefault(n, []).extend(rec["bins"])
            tot = kinetics_from_bins(rec["bins"], window_from_s, window_to_s)
            r = rates(tot)
            tots.append(tot)
            ser = rec["series"]
            eta_end = float(np.interp(window_to_s, ser["time_s"], ser["eta"]))
            runs.append(dict(rotor_speed_rpm=n, seed=int(sd), duration_s=rec["duration_s"],
                             element_radius_m=float(rec["element_radius_m"]),
                             eta_at_window_end=eta_end, wall_s=rec["wall_s"],
                             **{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}))
            log(f"  {n:.0f} r/min seed {sd}: S = {np.array2string(r['selection_per_s'], precision=3)} 1/s, "
                f"D = {r['screen_rate_per_s']:.3g} 1/s, c = {r['specific_power_W_kg']:.4g} W/kg, "
                f"eta({window_to_s:g} s) = {eta_end:.3f}")
        pooled = {k: sum(t[k] for t in tots) for k in tots[0]}
        rows.append((n, rates(pooled)))
    meta = dict(
        description="batch grinding rates of the DEM mill (fines mode), pooled over seeds, "
                    "from its impact-energy spectrum and the fines law",
        root_model=root.name, root_model_file=str(root.source_path or ""),
        root_model_digest=root_digest(root),
        window_s=[window_from_s, window_to_s], seeds=[int(s) for s in seeds],
        runs_dir=str(runs_dir) if runs_dir else None,
        element_radius_m=runs[0].get("element_radius_m", element_radius_m) if runs else element_radius_m,
        git_commit=_git_commit(),
        made_by="python -m model.scenarios.mill.kinetics", wall_s=round(time.time() - t0, 1),
        pooled={f"{n:g}": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
                for n, r in rows},
        runs=runs)
    hold_up = None
    if hold_up_dependent:
        hold_up, meta["hold_up_table"] = hold_up_table(bins_by_speed, window_from_s, names)
    return batch_grinding_from_rates(names, b, rows, meta, hold_up)


def batch_grinding_from_rates(names, progeny, rows, meta=None, hold_up=None):
    """``BatchGrinding`` from [(speed r/min, ``rates(...)``), ...] (at rest: all zero);
    ``hold_up`` a ``HoldUpTable`` over the same speeds (without the rest row, added here)."""
    rows = sorted(rows, key=lambda x: x[0])
    sp = np.array([0.0] + [n for n, _ in rows])
    K = len(names)
    S = np.vstack([np.zeros(K)] + [r["selection_per_s"] for _, r in rows])
    S[:, -1] = 0.0
    D = np.array([0.0] + [r["screen_rate_per_s"] for _, r in rows])
    c = np.array([0.0] + [r["specific_power_W_kg"] for _, r in rows])
    if hold_up is not None:
        from model.scenarios.mill.population_balance import HoldUpTable
        z = lambda a: np.concatenate([np.zeros((1,) + a.shape[1:], a.dtype), a])
        t = hold_up
        hold_up = HoldUpTable(t.hold_up_kg, z(t.selection_per_s), z(t.screen_rate_per_s),
                              z(t.measured), t.coarse_share, z(t.specific_power_W_kg),
                              z(t.power_measured))
    return BatchGrinding(tuple(names), np.asarray(progeny, float), sp, S, D, c, dict(meta or {}),
                         hold_up)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m model.scenarios.mill.kinetics",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--speeds", default="1500,2840,4000", help="rotor speeds (r/min), comma-separated")
    ap.add_argument("--seeds", default="0,1", help="packing seeds, comma-separated")
    ap.add_argument("--duration", type=float, default=0.2, help="DEM time per run (s)")
    ap.add_argument("--window-from", type=float, default=WINDOW_FROM_S, help="window start (s)")
    ap.add_argument("--root-model", help="root model file (default: the calibrated one)")
    ap.add_argument("--out", default=str(REDUCED_FILE), help="output JSON")
    ap.add_argument("--runs", help="folder keeping every DEM run (reused: an interrupted "
                    "calibration resumes)")
    ap.add_argument("--element-radius", type=float, default=None,
                    help="m (default: the mill's; the fines law needs a fit at it)")
    ap.add_argument("--pooled-only", action="store_true",
                    help="leave out the hold-up table (the rates of the window, constant over a batch)")
    ap.add_argument("--long", default="", help="SPEED:SECONDS,...: run these speeds longer "
                    "(the window still ends at --duration; for python -m cosim.studies.mill_horizon --check)")
    a = ap.parse_args(argv)
    try:
        speeds = [float(x) for x in a.speeds.split(",") if x.strip()]
        seeds = [int(x) for x in a.seeds.split(",") if x.strip()]
        if not speeds or not seeds or min(speeds) <= 0:
            raise ParameterError("--speeds must be positive r/min and --seeds non-empty")
        longer = {float(k): float(v) for k, v in (x.split(":") for x in a.long.split(",") if x.strip())}
        m = calibrate(speeds, seeds, a.duration, a.root_model, a.window_from,
                      element_radius_m=a.element_radius, progress=sys.stderr.isatty(),
                      runs_dir=a.runs, run_durations=longer,
                      hold_up_dependent=not a.pooled_only)
    except ParameterError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(m.to_dict(), indent=1) + "\n")
    print(f"reduced mill model: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
