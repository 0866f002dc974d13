"""The problems (speed, fastest speed, design, Pareto front): the loop of fit, solve,
verify and refine, and the result; ``Infeasible``."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.studies.optimise.features import (AGREE_REL_SD_FLOOR, DEFAULT_DESIGN_BOUNDS, _fmt_point,
                                             _jsonable, _round_factor)
from cosim.studies.optimise.outputs import (_pareto_markdown, _plot_pareto, _write_outputs,
                                            _write_report_section)
from cosim.studies.optimise.solve import (_coded_distance, _local_radius, _refinement_points,
                                          _solve_mixed, _trust_box, initial_design)
from cosim.studies.optimise.study import Study, _check_bounds, _check_common
from cosim.studies.optimise.surrogate import quadratic_terms


class Infeasible(RuntimeError):
    """No point in the bounds meets the request (by the surrogate and by the data).

    ``details`` is the JSON-able result: ``status = "infeasible"``, ``message`` (names the
    constraint and the best achievable value), ``best_surrogate`` and ``best_data`` (the best
    point and value under the other constraint), ``n_evaluations``, ``rounds``.
    """

    def __init__(self, details: dict):
        super().__init__(details["message"])
        self.details = details


# --------------------------------------------------------------------------- verification
def _verify_stats(rows, feature, sur, point, n_verify):
    vals = np.array([r[feature] for r in rows], dtype=float)
    pred = float(sur.predict([point])[0])
    pooled = float(sur.seed_sd_at([point])[0])
    finite = vals[np.isfinite(vals)]
    mean = float(np.mean(finite)) if finite.size else float("nan")
    sd = float(np.std(finite, ddof=1)) if finite.size >= 2 else float("nan")
    sd_used = np.nanmax([sd, pooled, AGREE_REL_SD_FLOOR * abs(pred)])
    se = sd_used / math.sqrt(max(n_verify, 1))
    agree = bool(finite.size == vals.size and np.isfinite(se)
                 and abs(mean - pred) <= 2 * se)
    return {"prediction": pred, "mean": mean, "sd": sd, "pooled_seed_sd": pooled, "se": se,
            "n": int(vals.size), "n_finite": int(finite.size), "difference": mean - pred,
            "agree": agree}


def _constraint_checks(stats, constraints):
    out = {}
    for feat, op, lim in constraints:
        s = stats[feat]
        m, se = s["mean"], s["se"]
        if op == ">=":
            holds, cons = m >= lim, m - 2 * se >= lim
        else:
            holds, cons = m <= lim, m + 2 * se <= lim
        out[feat] = {"limit": lim, "sense": op, "mean": m, "holds": bool(np.isfinite(m) and holds),
                     "holds_conservative": bool(np.isfinite(m) and np.isfinite(se) and cons)}
    return out


# --------------------------------------------------------------------------- problems
@dataclass
class _Spec:
    problem: str
    objective: str
    sense: str
    constraints: list
    features: list
    eta_feature: str          # the breakage quantity of the constraint
    eta_required: float
    power_limit_W: float
    at_time_s: float


def _infeasibility(study, surs, spec, bounds):
    """Best achievable breakage under the power limit, by the surrogate and in the data;
    and the best data point (seed means) that meets both constraints, if any."""
    eta_f = spec.eta_feature
    power_ok = _solve_mixed(surs, "mean_power_W", "min", [], bounds)
    best_s = None
    if power_ok is not None and power_ok[1] <= spec.power_limit_W:
        r = _solve_mixed(surs, eta_f, "max", [("mean_power_W", "<=", spec.power_limit_W)], bounds)
        if r is not None:
            best_s = {"point": r[0], eta_f: r[1],
                      "mean_power_W": float(surs["mean_power_W"].predict([r[0]])[0])}
    df = study.frame().groupby(study.factors)[[eta_f, "mean_power_W"]].mean().reset_index()
    under = df[df["mean_power_W"] <= spec.power_limit_W]
    best_d = None
    if len(under):
        i = under[eta_f].idxmax()
        best_d = {"point": {f: under.loc[i, f].item() for f in study.factors},
                  eta_f: float(under.loc[i, eta_f]), "mean_power_W": float(under.loc[i, "mean_power_W"])}
    feas = under[under[eta_f] >= spec.eta_required]
    data_feasible = None
    if len(feas):
        col = spec.objective
        obj = study.frame().groupby(study.factors)[col].mean().reset_index()
        obj = obj.merge(feas[study.factors], on=study.factors)
        obj = obj[np.isfinite(obj[col])] if np.isfinite(obj[col]).any() else obj
        i = obj[col].idxmin() if np.isfinite(obj[col]).any() else obj.index[0]
        data_feasible = {f: obj.loc[i, f].item() for f in study.factors}
    min_power = None if power_ok is None else {"point": power_ok[0], "mean_power_W": power_ok[1]}
    return best_s, best_d, data_feasible, min_power


def _infeasible_message(spec, bounds, best_s, best_d, min_power, horizon_s):
    if len(bounds) == 1:
        lo, hi = bounds["rotor_speed_rpm"]
        where = f"no rotor speed in [{lo:.0f}, {hi:.0f}] r/min"
    else:
        where = "no design in " + ", ".join(f"{f} [{lo:g}, {hi:g}]" for f, (lo, hi) in bounds.items())
    when = (f"at {spec.at_time_s:g} s" if spec.eta_feature == "eta"
            else f"within the horizon {horizon_s:g} s")
    if best_s is None and min_power is not None and min_power["mean_power_W"] > spec.power_limit_W:
        msg = (f"{where} keeps the mean power <= {spec.power_limit_W:g} W: the lowest is "
               f"{min_power['mean_power_W']:.0f} W at {_fmt_point(min_power['point'])}")
    else:
        msg = f"{where} reaches eta >= {spec.eta_required:g} {when} under {spec.power_limit_W:g} W"
        if best_s is not None:
            msg += (f": the best under the power limit is eta = {best_s[spec.eta_feature]:.3f} "
                    f"at {_fmt_point(best_s['point'])} (surrogate)")
    if best_d is not None:
        msg += (f"; best run under the limit: eta = {best_d[spec.eta_feature]:.3f} at "
                f"{_fmt_point(best_d['point'])} with {best_d['mean_power_W']:.0f} W (seed mean)")
    else:
        msg += "; no run stayed under the power limit"
    return msg


def _verify_point(study, surs, spec, point, quantities, constraints, seeds_verify, r):
    """Run ``point`` with the verification seeds and compare with the surrogates: the
    round record's prediction, verification statistics, agreement and constraint checks."""
    vrows = study.run([point], seeds_verify, "verify", r)
    fresh = all(row["role"] == "verify" and row["round"] == r for row in vrows)
    stats = {f: _verify_stats(vrows, f, surs[f], point, len(seeds_verify)) for f in quantities}
    checks = _constraint_checks(stats, constraints)
    agreed = all(s["agree"] for s in stats.values())
    return {"prediction": {f: s["prediction"] for f, s in stats.items()},
            "verification": {f: {k: s[k] for k in ("mean", "sd", "se", "n", "n_finite",
                                                   "pooled_seed_sd", "difference", "agree")}
                             for f, s in stats.items()},
            "agreed": agreed, "fresh_verification": fresh, "constraints_in_simulation": checks,
            "constraints_hold": all(c["holds"] for c in checks.values()),
            "constraints_hold_conservative": all(c["holds_conservative"] for c in checks.values())}


def _run_problem(study, spec, bounds, seeds_fit, seeds_verify, max_rounds, backoff, out_dir,
                 settings, initial_points):
    """The fit - solve - verify - refine loop shared by the speed, fastest and design
    problems; returns the result dict or raises ``Infeasible``.

    Round 1 fits every run unweighted and searches the whole box. After a disagreement the
    next round fits with the runs weighted around the last optimum (radius 0.5 in coded
    units, halved each further disagreement down to 0.15) and searches that neighbourhood
    (+- 2 radii), falling back to the unweighted fit over the whole box when it has no
    feasible point: a global quadratic cannot become exact near the optimum however many
    runs are added there, a locally weighted one can.

    When the surrogate has no feasible point, the best it can do under the power limit (the
    highest eta, or the lowest power if even that limit cannot be met) is run with the
    verification seeds. The request is declared infeasible only when the simulation
    confirms it there (agreement, and no run so far meets both constraints on its seed
    mean); otherwise that point or the run that met the constraints is refined like an
    optimum.
    """
    study.run(initial_points, seeds_fit, "fit", 1)
    rounds, notes = [], []
    results = []                     # (round record, surrogates) of every solved round
    centre = radius = None           # the weighted refit after a disagreement
    n_verify = len(seeds_verify)
    for r in range(1, max_rounds + 1):
        n_pts = 0
        rnotes = []                      # this round's fit notes
        if spec.objective == "time_to_reach_s":
            reach = [row for row in study.rows if np.isfinite(row["time_to_reach_s"])]
            n_never = len(study.rows) - len(reach)
            if n_never:
                rnotes.append(f"{n_never} of {len(study.rows)} runs never reached "
                             f"eta >= {spec.eta_required:g} within the horizon "
                             f"{study.horizon_s:g} s: the time surrogate is fitted on the runs "
                             f"that did, and the predicted eta at the horizon must reach the "
                             f"target")
            n_pts = len({study._key(row["point"]) for row in reach})
        feats = [f for f in spec.features if f != "time_to_reach_s" or n_pts >= 2]
        surs_all = study.fit(feats)
        surs, fit_text = surs_all, "all runs, unweighted; search over the bounds"
        sol = None
        if centre is not None and spec.objective in surs_all:
            c = centre
            n_terms = len(quadratic_terms(len(bounds)))
            for _ in range(8):          # moving least squares: re-centre on the candidate
                rho = _local_radius(study, c, n_terms, radius)
                surs_c = study.fit(feats, c, rho)
                box = _trust_box(c, rho, bounds)
                sol_c = _solve_mixed(surs_c, spec.objective, spec.sense, spec.constraints, box,
                                     backoff, n_verify)
                if sol_c is None:
                    break
                sol, surs = sol_c, surs_c
                fit_text = (f"runs weighted around {_fmt_point(c)} (radius {rho:.3g} coded); "
                            "search over " + ", ".join(f"{f} [{lo:g}, {hi:g}]"
                                                       for f, (lo, hi) in box.items()))
                moved = _coded_distance(sol_c[0], c, bounds)
                c = sol_c[0]
                if moved < 0.01:
                    break
        if sol is None and spec.objective in surs_all:
            if centre is not None:
                fit_text = "all runs, unweighted (no feasible point near the last optimum)"
            surs = surs_all
            sol = _solve_mixed(surs, spec.objective, spec.sense, spec.constraints, bounds,
                               backoff, n_verify)
        rnotes.extend(f"{s.name}: {n}" for s in surs.values() for n in s.notes)

        if sol is None:                      # infeasible by the surrogate: check it
            surs = surs_all
            best_s, best_d, data_feas, min_power = _infeasibility(study, surs, spec, bounds)
            probe = None
            if best_s is not None:
                probe = best_s["point"]
            elif min_power is not None:
                probe = min_power["point"]
            rd = {"round": r, "surrogate_fit": fit_text, "relaxed_optimum": None,
                  "notes": rnotes}
            confirmed = False
            if data_feas is None and probe is not None:
                probe = {f: _round_factor(f, v) for f, v in probe.items()}
                quantities = [spec.eta_feature, "mean_power_W"]
                rd.update(optimum=probe, **_verify_point(study, surs, spec, probe, quantities,
                                                         spec.constraints, seeds_verify, r))
                confirmed = rd["agreed"]
                if rd["constraints_hold"]:
                    data_feas, confirmed = probe, False
                rd["status"] = ("infeasible by the surrogate, confirmed by the simulation at "
                                "its best point" if confirmed else
                                "infeasible by the surrogate, not confirmed: refining")
            elif data_feas is not None:
                rd.update(optimum=data_feas, status="infeasible by the surrogate, but a run met "
                          "the constraints: refining around it")
            rd["n_evaluations"] = study.n_evaluations
            rounds.append(rd)
            target = data_feas if data_feas is not None else probe
            if not confirmed and target is not None and r < max_rounds:
                study.run(_refinement_points(target, bounds), seeds_fit, "fit", r + 1)
                centre = target
                radius = 0.5 if radius is None else max(radius * 0.7, 0.15)
                continue
            best_s, best_d, data_feas, min_power = _infeasibility(study, surs, spec, bounds)
            msg = _infeasible_message(spec, bounds, best_s, best_d, min_power, study.horizon_s)
            if "verification" in rd:
                power_case = best_s is None
                v = rd["verification"]["mean_power_W" if power_case else spec.eta_feature]
                sd = v["sd"] if v["sd"] is not None and math.isfinite(v["sd"]) else 0.0
                what = (f"a mean power of {v['mean']:.0f} +- {sd:.0f} W" if power_case
                        else f"eta = {v['mean']:.3f} +- {sd:.3f}")
                msg += (f"; the simulation at {_fmt_point(rd['optimum'])} gives {what} "
                        f"({'agrees' if v['agree'] else 'does not agree'} with the surrogate)")
            if data_feas is not None:
                msg += (f" (but a run at {_fmt_point(data_feas)} met the constraints on its "
                        f"seed mean: the surrogate found no feasible point in {max_rounds} rounds)")
            elif not confirmed:
                msg += f" (not confirmed by the simulation within {max_rounds} rounds)"
            details = _jsonable({
                "problem": spec.problem, "status": "infeasible", "message": msg,
                "settings": settings, "best_surrogate": best_s, "best_data": best_d,
                "min_power": min_power, "data_feasible_point": data_feas,
                "confirmed_by_simulation": confirmed, "rounds": rounds,
                "n_rounds": len(rounds), "notes": notes + rnotes,
                "n_evaluations": study.n_evaluations, "n_evaluate_calls": study.n_calls,
                "surrogates": {k: s.to_dict() for k, s in surs.items()}})
            if out_dir is not None:
                details["files"] = _write_outputs(study, spec, details, surs, None, out_dir)
            raise Infeasible(details)

        point, value, relaxed = sol
        point = {f: _round_factor(f, v) for f, v in point.items()}
        quantities = [spec.objective] + [c[0] for c in spec.constraints]
        rd = {"round": r, "optimum": point, "relaxed_optimum": relaxed,
              **_verify_point(study, surs, spec, point, quantities, spec.constraints,
                              seeds_verify, r),
              "surrogate_models": {k: s.model for k, s in surs.items()},
              "surrogate_fit": fit_text, "notes": rnotes, "n_evaluations": study.n_evaluations}
        rd["status"] = "agree" if rd["agreed"] else "disagree"
        rd["constraint_backoff"] = backoff
        rounds.append(rd)
        results.append((rd, surs))
        if rd["agreed"]:
            if rd["constraints_hold"] or r == max_rounds or backoff <= 0:
                break
            # a back-off was asked for (the simulation must meet the constraints), the
            # surrogate agrees within the noise, yet the verification mean breaks a
            # constraint: re-solve (the verification runs join the fit) with the back-off
            # raised by the excess in standard errors, at least one
            excess = max((abs(c["mean"] - c["limit"]) / rd["verification"][f]["se"]
                          for f, c in rd["constraints_in_simulation"].items()
                          if not c["holds"] and rd["verification"][f]["se"] > 0), default=0.0)
            backoff = backoff + max(1.0, float(excess))
            rd["status"] = "agree, constraint not met in the simulation: backing off"
            notes.append(f"round {r}: the surrogate agreed but a constraint failed on the "
                         f"verification mean; constraint back-off raised to {backoff:g} "
                         "standard errors")
            continue
        if r < max_rounds:
            n_before = study.n_evaluations
            study.run(_refinement_points(point, bounds), seeds_fit, "fit", r + 1)
            if not rd["fresh_verification"] and study.n_evaluations == n_before:
                notes.append(f"round {r}: the optimum and its refinement points were all run "
                             "before: no new information, stopped")
                break
            centre = point
            radius = 0.5 if radius is None else max(radius * 0.7, 0.15)
    if not results:
        raise RuntimeError(f"{spec.problem}: no round produced a solution")
    # the last round that agreed and met the constraints, else the last that agreed, else
    # the last: a later round can disagree (a refit moves), and must not undo a verified one
    rd, surs = next((x for x in reversed(results) if x[0]["agreed"] and x[0]["constraints_hold"]),
                    next((x for x in reversed(results) if x[0]["agreed"]), results[-1]))
    if rd is not results[-1][0]:
        notes.append(f"the result is round {rd['round']}'s, the last that "
                     f"{'agreed and met the constraints' if rd['constraints_hold'] else 'agreed'}")
    status = "verified" if rd["agreed"] else "unverified"
    agree_text = ("surrogate and simulation agree" if rd["agreed"] else
                  f"surrogate and simulation still disagree after {len(rounds)} rounds")
    margin = "" if rd["constraints_hold_conservative"] else ", not with a 2-standard-error margin"
    msg = (f"{spec.problem}: {_fmt_point(rd['optimum'])}; {agree_text}; constraints "
           f"{'hold' if rd['constraints_hold'] else 'do NOT hold'} in the simulation (seed "
           f"mean){margin}; {study.n_evaluations} simulation runs")
    out = _jsonable({
        "problem": spec.problem, "status": status, "message": msg, "settings": settings,
        "optimum": rd["optimum"], "relaxed_optimum": rd["relaxed_optimum"],
        "prediction": rd["prediction"], "verification": rd["verification"],
        "agreed": rd["agreed"], "constraints_hold": rd["constraints_hold"],
        "constraints_hold_conservative": rd["constraints_hold_conservative"],
        "rounds": rounds, "n_rounds": len(rounds), "n_evaluations": study.n_evaluations,
        "n_evaluate_calls": study.n_calls, "notes": notes + rd["notes"],
        "surrogates": {k: s.to_dict() for k, s in surs.items()}})
    if out_dir is not None:
        out["files"] = _write_outputs(study, spec, out, surs, rd["optimum"], out_dir)
    return out


def _speed_settings(name, rpm_bounds, at_time_s, eta_required, power_limit_W, seeds_fit,
                    seeds_verify, n_initial, max_rounds, backoff):
    return {"problem": name, "bounds": {"rotor_speed_rpm": list(map(float, rpm_bounds))},
            "at_time_s": at_time_s, "eta_required": eta_required, "power_limit_W": power_limit_W,
            "seeds_fit": list(seeds_fit), "seeds_verify": list(seeds_verify),
            "n_initial": n_initial, "max_rounds": max_rounds, "constraint_backoff": backoff}


def _speed_points(rpm_bounds, n_initial, initial_points):
    if initial_points is not None:
        pts = [{"rotor_speed_rpm": float(p["rotor_speed_rpm"] if isinstance(p, dict) else p)}
               for p in initial_points]
        lo, hi = rpm_bounds
        for p in pts:
            if not lo <= p["rotor_speed_rpm"] <= hi:
                raise ValueError(f"initial_points: {p['rotor_speed_rpm']} r/min is outside "
                                 f"rpm_bounds [{lo}, {hi}]")
        if len(pts) < 2:
            raise ValueError("initial_points: at least 2 speeds are needed")
        return pts
    if int(n_initial) != n_initial or n_initial < 2:
        raise ValueError(f"n_initial = {n_initial}: must be an integer >= 2")
    return initial_design({"rotor_speed_rpm": rpm_bounds}, n_initial)


def optimise_speed(evaluate, rpm_bounds=(1500.0, 3600.0), at_time_s=0.2, eta_required=0.6,
                   power_limit_W=1500.0, seeds_fit=(0, 1), seeds_verify=(100, 101),
                   n_initial=5, max_rounds=3, out_dir=None, initial_points=None,
                   constraint_backoff=0.0) -> dict:
    """Rotor speed of least specific energy (kWh/t at ``at_time_s``) subject to
    eta(at_time_s) >= eta_required and mean power over [0, at_time_s] <= power_limit_W.

    ``initial_points`` (speeds) replaces the evenly spaced initial design of ``n_initial``
    speeds. ``constraint_backoff`` tightens the surrogate constraints by that many standard
    errors of the verification mean (0: the plain problem; 2: the constraints should then
    also hold in the verification, at some cost in energy). Raises ``Infeasible``.
    """
    return _speed_problem(
        evaluate, ("optimise_speed", "specific_energy_kWh_t", "min", "eta"), rpm_bounds,
        at_time_s, eta_required, power_limit_W, seeds_fit, seeds_verify, n_initial, max_rounds,
        out_dir, initial_points, constraint_backoff)


def _speed_problem(evaluate, what, rpm_bounds, at_time_s, eta_required, power_limit_W,
                   seeds_fit, seeds_verify, n_initial, max_rounds, out_dir, initial_points,
                   constraint_backoff):
    """The speed-only problems: ``what`` = (name, objective feature, sense, eta feature)."""
    name, objective, sense, eta_feature = what
    rpm_bounds = tuple(map(float, rpm_bounds))
    bounds = _check_bounds({"rotor_speed_rpm": rpm_bounds})
    seeds_fit, seeds_verify = _check_common(at_time_s, eta_required, power_limit_W, seeds_fit,
                                            seeds_verify, max_rounds)
    pts = _speed_points(rpm_bounds, n_initial, initial_points)
    spec = _Spec(name, objective, sense,
                 [(eta_feature, ">=", eta_required), ("mean_power_W", "<=", power_limit_W)],
                 [objective, eta_feature, "mean_power_W"], eta_feature, eta_required,
                 power_limit_W, at_time_s)
    study = Study(evaluate, bounds, at_time_s, eta_required)
    settings = _speed_settings(spec.problem, rpm_bounds, at_time_s, eta_required, power_limit_W,
                               seeds_fit, seeds_verify, n_initial, max_rounds, constraint_backoff)
    return _run_problem(study, spec, bounds, seeds_fit, seeds_verify, max_rounds,
                        constraint_backoff, out_dir, settings, pts)


def fastest_speed(evaluate, rpm_bounds=(1500.0, 3600.0), at_time_s=0.2, eta_required=0.6,
                  power_limit_W=1500.0, seeds_fit=(0, 1), seeds_verify=(100, 101),
                  n_initial=5, max_rounds=3, out_dir=None, initial_points=None,
                  constraint_backoff=0.0) -> dict:
    """Rotor speed that reaches eta_required soonest, with the mean power over
    [0, at_time_s] <= power_limit_W.

    Runs that never reach the target within the horizon have no time: the time surrogate is
    fitted on the runs that do, and the optimiser must also keep the predicted eta at the
    horizon >= eta_required, so it cannot pick a speed where the target is only reached by
    extrapolation (both are said in ``notes``). A verification run that never reaches the
    target makes the round disagree. Raises ``Infeasible``.
    """
    return _speed_problem(
        evaluate, ("fastest_speed", "time_to_reach_s", "min", "eta_horizon"), rpm_bounds,
        at_time_s, eta_required, power_limit_W, seeds_fit, seeds_verify, n_initial, max_rounds,
        out_dir, initial_points, constraint_backoff)


def optimise_design(evaluate, bounds=None, at_time_s=0.2, eta_required=0.6,
                    power_limit_W=1500.0, seeds_fit=(0, 1), seeds_verify=(100, 101),
                    max_rounds=3, out_dir=None, initial_points=None,
                    constraint_backoff=0.0) -> dict:
    """Speed and design (hammer_count, tip_clearance_m by default) of least specific energy
    under the same constraints as ``optimise_speed``.

    Initial design: ``initial_design(bounds)`` (Box-Behnken + centre, 13 points for the three
    factors, each on 3 levels; hammer_count on 2, 5, 8 for the default bounds). hammer_count
    is an integer: the relaxed problem is solved, then re-solved with it fixed at the
    neighbouring integers, and the best of those is verified. Raises ``Infeasible``.
    """
    bounds = _check_bounds(dict(DEFAULT_DESIGN_BOUNDS if bounds is None else bounds))
    seeds_fit, seeds_verify = _check_common(at_time_s, eta_required, power_limit_W, seeds_fit,
                                            seeds_verify, max_rounds)
    pts = initial_design(bounds) if initial_points is None else [dict(p) for p in initial_points]
    spec = _Spec("optimise_design", "specific_energy_kWh_t", "min",
                 [("eta", ">=", eta_required), ("mean_power_W", "<=", power_limit_W)],
                 ["specific_energy_kWh_t", "eta", "mean_power_W"], "eta", eta_required,
                 power_limit_W, at_time_s)
    study = Study(evaluate, bounds, at_time_s, eta_required)
    settings = {"problem": spec.problem, "bounds": {f: list(b) for f, b in bounds.items()},
                "at_time_s": at_time_s, "eta_required": eta_required,
                "power_limit_W": power_limit_W, "seeds_fit": seeds_fit,
                "seeds_verify": seeds_verify, "initial_design": "box-behnken + centre"
                if initial_points is None else "given", "n_initial": len(pts),
                "max_rounds": max_rounds, "constraint_backoff": constraint_backoff}
    return _run_problem(study, spec, bounds, seeds_fit, seeds_verify, max_rounds,
                        constraint_backoff, out_dir, settings, pts)


def pareto_front(evaluate, rpm_bounds=(1500.0, 3600.0), at_time_s=0.2, power_limit_W=1500.0,
                 eta_levels=None, n_levels=8, seeds_fit=(0, 1), seeds_verify=(100, 101),
                 n_initial=5, out_dir=None) -> pd.DataFrame:
    """Trade-off between specific energy and breakage rate at ``at_time_s`` under the power
    limit, by an epsilon-constraint sweep: for each level of eta_required, the surrogate
    optimum of ``optimise_speed``'s problem (one fit on the initial design, no refinement).

    Default levels: ``n_levels`` from the eta of the unconstrained energy optimum (below it
    the constraint does not bind and the front is one point) to the highest eta the
    surrogate reaches under the power limit. The end points and the middle are run with
    ``seeds_verify`` (``verified`` column). Returns the table (one row per level; infeasible
    levels have status "infeasible"); ``attrs["result"]`` holds the JSON-able summary.
    """
    rpm_bounds = tuple(map(float, rpm_bounds))
    bounds = _check_bounds({"rotor_speed_rpm": rpm_bounds})
    seeds_fit, seeds_verify = _check_common(at_time_s, 0.5, power_limit_W, seeds_fit,
                                            seeds_verify, 1)
    if eta_levels is None and (int(n_levels) != n_levels or n_levels < 2):
        raise ValueError(f"n_levels = {n_levels}: must be an integer >= 2")
    if eta_levels is not None:
        eta_levels = [float(e) for e in eta_levels]
        if not eta_levels or any(not 0 < e < 1 for e in eta_levels):
            raise ValueError(f"eta_levels = {eta_levels}: each level must be in (0, 1)")
    study = Study(evaluate, bounds, at_time_s, 0.5)
    study.run(_speed_points(rpm_bounds, n_initial, None), seeds_fit, "fit", 1)
    surs = study.fit(["specific_energy_kWh_t", "eta", "mean_power_W"])
    notes = [f"{s.name}: {n}" for s in surs.values() for n in s.notes]
    plim = [("mean_power_W", "<=", power_limit_W)]
    free = _solve_mixed(surs, "specific_energy_kWh_t", "min", plim, bounds)
    top = _solve_mixed(surs, "eta", "max", plim, bounds)
    if eta_levels is None:
        if free is None or top is None:
            lo, hi = bounds["rotor_speed_rpm"]
            raise Infeasible(_jsonable({
                "problem": "pareto_front", "status": "infeasible", "n_evaluations": study.n_evaluations,
                "message": f"no rotor speed in [{lo:.0f}, {hi:.0f}] r/min keeps the mean power "
                           f"<= {power_limit_W:g} W (surrogate): no front to sweep"}))
        e_lo = float(surs["eta"].predict([free[0]])[0])
        e_hi = top[1] - 1e-4 * max(top[1] - e_lo, 1e-3)
        eta_levels = list(np.linspace(e_lo, max(e_hi, e_lo), int(n_levels)))
        notes.append(f"levels from eta = {e_lo:.3f} (unconstrained energy optimum at "
                     f"{_fmt_point(free[0])}) to {top[1]:.3f} (highest under {power_limit_W:g} W)")
    rows = []
    for lev in eta_levels:
        sol = _solve_mixed(surs, "specific_energy_kWh_t", "min",
                           [("eta", ">=", lev)] + plim, bounds)
        row = {"eta_required": lev}
        if sol is None:
            row.update(status="infeasible")
        else:
            pt = {f: _round_factor(f, v) for f, v in sol[0].items()}
            row.update(status="optimal", **pt,
                       pred_specific_energy_kWh_t=float(surs["specific_energy_kWh_t"].predict([sol[0]])[0]),
                       pred_eta=float(surs["eta"].predict([sol[0]])[0]),
                       pred_mean_power_W=float(surs["mean_power_W"].predict([sol[0]])[0]))
        rows.append(row)
    df = pd.DataFrame(rows)
    for c in ("rotor_speed_rpm", "pred_specific_energy_kWh_t", "pred_eta", "pred_mean_power_W"):
        if c not in df:
            df[c] = np.nan
    df["verified"] = False
    for c in ("sim_specific_energy_kWh_t_mean", "sim_specific_energy_kWh_t_sd", "sim_eta_mean",
              "sim_eta_sd", "sim_mean_power_W_mean", "sim_mean_power_W_sd"):
        df[c] = np.nan
    df["agree"] = None
    ok = list(df.index[df["status"] == "optimal"])
    pick = sorted({ok[0], ok[len(ok) // 2], ok[-1]}) if ok else []
    for i in pick:
        pt = {f: df.loc[i, f].item() for f in bounds}
        vrows = study.run([pt], seeds_verify, "verify", 1)
        agree = True
        for f in ("specific_energy_kWh_t", "eta", "mean_power_W"):
            s = _verify_stats(vrows, f, surs[f], pt, len(seeds_verify))
            df.loc[i, f"sim_{f}_mean"], df.loc[i, f"sim_{f}_sd"] = s["mean"], s["sd"]
            agree &= s["agree"]
        df.loc[i, "verified"] = True
        df.loc[i, "agree"] = bool(agree)
    result = _jsonable({"problem": "pareto_front", "status": "ok", "settings": {
        "bounds": {"rotor_speed_rpm": list(rpm_bounds)}, "at_time_s": at_time_s,
        "power_limit_W": power_limit_W, "eta_levels": list(eta_levels), "seeds_fit": seeds_fit,
        "seeds_verify": seeds_verify, "n_initial": n_initial},
        "front": df.to_dict(orient="records"), "n_evaluations": study.n_evaluations,
        "n_evaluate_calls": study.n_calls, "notes": notes,
        "surrogates": {k: s.to_dict() for k, s in surs.items()}})
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        df.to_csv(out / "pareto.csv", index=False)
        _plot_pareto(df, study, surs, power_limit_W, out / "pareto.png")
        study.frame().to_csv(out / "pareto_evaluations.csv", index=False)
        result["files"] = [str(out / n) for n in ("pareto.json", "pareto.csv", "pareto.png",
                                                   "pareto_evaluations.csv", "report.md")]
        (out / "pareto.json").write_text(json.dumps(result, indent=2))
        _write_report_section(out, "pareto_front", _pareto_markdown(df, result))
    df.attrs["result"] = result
    return df
