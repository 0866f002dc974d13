"""Surrogate-based optimisation of the mill (cosim.studies.optimise; its command line
cosim.studies.mill_optimise) on the synthetic mill only: analytic responses with seed
scatter, no DEM, no FMU.

Reference values of the noise-free synthetic mill (``SyntheticMill.truth``, default design
4 hammers, 3 mm, at 0.2 s): the specific energy has its unconstrained minimum at about
2105 r/min (eta = 0.44, 2.91 kWh/t); eta >= 0.6 needs 2526 r/min (3.06 kWh/t); 1200 W is
reached at about 2963 r/min.
"""
import json
import math
import random

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

from cosim.studies import optimise as mo
from cosim.studies.mill_optimise import main as cli_main


# --------------------------------------------------------------------------- helpers
class Counting:
    """Wraps an evaluator: records every (point, seed) it is asked for and returns the
    records shuffled (the interface allows any order)."""

    def __init__(self, evaluate):
        self.evaluate = evaluate
        self.pairs = []
        self.calls = 0
        self.rng = random.Random(7)

    def __call__(self, points, seeds):
        self.calls += 1
        self.pairs += [(tuple(sorted(p.items())), s) for p in points for s in seeds]
        recs = list(self.evaluate(points, seeds))
        self.rng.shuffle(recs)
        return recs


def brute_force_speed(mill, eta_required, power_limit_W, design=None, at_time_s=0.2):
    """Noise-free optimum of the speed problem on a 0.5 r/min grid."""
    n = np.linspace(1500.0, 3600.0, 4201)
    tr = mill.truth({"rotor_speed_rpm": n, **(design or {})}, at_time_s)
    ok = (tr["eta"] >= eta_required) & (tr["mean_power_W"] <= power_limit_W)
    se = np.where(ok, tr["specific_energy_kWh_t"], np.inf)
    i = int(np.argmin(se))
    return float(n[i]), float(se[i])


def record(t, eta, energy, powder=None):
    t = np.asarray(t, float)
    eta = np.asarray(eta, float)
    return {"point": {"rotor_speed_rpm": 2840.0}, "seed": 0, "time_s": t,
            "breakage_rate": eta, "energy_J": np.asarray(energy, float),
            "powder_mass_kg": eta * mo.FED_MASS_KG if powder is None else np.asarray(powder, float)}


# --------------------------------------------------------------------------- features
def test_eta_at_interpolates_linearly_and_rejects_times_off_the_grid():
    rec = record([0.0, 0.1, 0.2], [0.0, 0.4, 0.6], [0.0, 100.0, 200.0])
    assert mo.eta_at(rec, 0.05) == pytest.approx(0.2)
    assert mo.eta_at(rec, 0.15) == pytest.approx(0.5)
    assert mo.eta_at(rec, 0.2) == pytest.approx(0.6)
    with pytest.raises(ValueError, match=r"t_s = 0.3 s is outside .*\[0, 0.2\]"):
        mo.eta_at(rec, 0.3)


def test_mean_power_is_energy_over_time():
    rec = record([0.0, 0.1, 0.2], [0.0, 0.4, 0.6], [0.0, 100.0, 300.0])
    assert mo.mean_power_W(rec, 0.2) == pytest.approx(1500.0)
    assert mo.mean_power_W(rec, 0.15) == pytest.approx(200.0 / 0.15)   # interpolated energy
    with pytest.raises(ValueError, match="t_s > 0"):
        mo.mean_power_W(rec, 0.0)


def test_specific_energy_units_and_nan_without_powder():
    # 3.6e6 J per 1000 kg of powder is 1 kWh per tonne
    rec = record([0.0, 1.0], [0.0, 1.0], [0.0, 3.6e6], powder=[0.0, 1000.0])
    assert mo.specific_energy_kWh_t(rec, 1.0) == pytest.approx(1.0)
    assert math.isnan(mo.specific_energy_kWh_t(rec, 0.0))          # no powder yet
    rec0 = record([0.0, 1.0], [0.0, 0.0], [0.0, 5.0], powder=[0.0, 0.0])
    assert math.isnan(mo.specific_energy_kWh_t(rec0, 1.0))


def test_time_to_reach_interpolates_and_is_nan_when_never_reached():
    rec = record([0.0, 0.1, 0.2, 0.3], [0.0, 0.2, 0.6, 0.8], [0, 1, 2, 3])
    assert mo.time_to_reach_s(rec, 0.4) == pytest.approx(0.15)     # halfway between 0.2 and 0.6
    assert mo.time_to_reach_s(rec, 0.6) == pytest.approx(0.2)      # exactly on a sample
    assert math.isnan(mo.time_to_reach_s(rec, 0.9))                 # not within the horizon
    # the first crossing counts, not a later one after a noisy dip
    rec2 = record([0.0, 0.1, 0.2, 0.3], [0.0, 0.5, 0.45, 0.7], [0, 1, 2, 3])
    assert mo.time_to_reach_s(rec2, 0.5) == pytest.approx(0.1)
    with pytest.raises(ValueError, match=r"eta_target = 1.5: must be in \(0, 1\]"):
        mo.time_to_reach_s(rec, 1.5)


# --------------------------------------------------------------------------- synthetic mill
def test_synthetic_mill_shape_and_determinism():
    mill = mo.synthetic_evaluator()
    tr = mill.truth({"rotor_speed_rpm": 2840.0}, 0.2)
    assert tr["eta"] == pytest.approx(0.7, abs=1e-9)
    assert tr["mean_power_W"] == pytest.approx(1100.0)
    a, b = mill([{"rotor_speed_rpm": 2500.0}], [3]), mill([{"rotor_speed_rpm": 2500.0}], [3])
    assert np.array_equal(a[0]["energy_J"], b[0]["energy_J"])          # same (point, seed)
    c = mill([{"rotor_speed_rpm": 2500.0}], [4])[0]
    assert not np.array_equal(a[0]["breakage_rate"], c["breakage_rate"])  # another seed
    assert np.all(np.diff(c["breakage_rate"]) >= 0)                    # non-decreasing
    assert np.all(np.diff(c["energy_J"]) >= 0)
    # seed scatter of the power is a few per cent
    p = [mo.mean_power_W(r, 0.2) for r in mill([{"rotor_speed_rpm": 2500.0}], range(40))]
    assert 0.03 < np.std(p) / np.mean(p) < 0.10


# --------------------------------------------------------------------------- surrogates
def test_quadratic_surrogate_recovers_a_known_quadratic_and_casadi_matches():
    import casadi as ca
    rng = np.random.default_rng(1)
    bounds = {"a_m": (0.0, 2.0), "b": (10.0, 30.0)}
    X = np.array([[a, b] for a in (0.0, 1.0, 2.0) for b in (10.0, 20.0, 30.0)] * 2)

    def f(x):
        u = (x[:, 0] - 1.0) / 1.0, (x[:, 1] - 20.0) / 10.0
        return 3 + 0.5 * u[0] - 2 * u[1] + 0.7 * u[0] ** 2 - 0.4 * u[1] ** 2 + 1.1 * u[0] * u[1]

    for transform, y in (("none", f(X)), ("log", np.exp(0.1 * f(X)))):
        s = mo.fit_surrogate(X, y, bounds, "y", transform)
        assert s.model == "quadratic" and not s.notes
        Xt = np.column_stack([rng.uniform(0, 2, 20), rng.uniform(10, 30, 20)])
        want = f(Xt) if transform == "none" else np.exp(0.1 * f(Xt))
        assert np.allclose(s.predict(Xt), want, rtol=1e-10, atol=1e-10)
        assert s.residual_sd == pytest.approx(0.0, abs=1e-10)
        x = ca.SX.sym("x", 2)
        fun = ca.Function("f", [x], [s.casadi(x)])
        assert np.allclose([float(fun(xt)) for xt in Xt], s.predict(Xt), rtol=1e-12)
    coef = mo.fit_surrogate(X, f(X), bounds).to_dict()["coefficients_coded"]
    assert coef["a_m*b"] == pytest.approx(1.1) and coef["b*b"] == pytest.approx(-0.4)


def test_surrogate_falls_back_to_linear_and_pools_the_seed_sd():
    bounds = {"rotor_speed_rpm": (1500.0, 3600.0)}
    X = np.array([[1500.0], [1500.0], [3600.0], [3600.0]])
    y = np.array([1.0, 3.0, 10.0, 14.0])
    s = mo.fit_surrogate(X, y, bounds, "y")
    assert s.model == "linear"
    assert any("cannot determine the 3-term quadratic" in n for n in s.notes)
    # pooled sd: sqrt(((1-2)^2+(3-2)^2 + (10-12)^2+(14-12)^2) / 2) = sqrt(5)
    assert s.seed_sd == pytest.approx(math.sqrt(5.0))
    assert s.predict([[2550.0]])[0] == pytest.approx(7.0)
    s = mo.fit_surrogate(X, [1.0, np.nan, 10.0, 14.0], bounds, "y")
    assert s.n_runs == 3 and "1 of 4 runs left out" in s.notes[0]


# --------------------------------------------------------------------------- speed problems
def test_optimise_speed_interior_optimum_matches_brute_force_and_counts_runs():
    """eta >= 0.35 does not bind: the optimum is the interior energy minimum (2105 r/min).
    Tolerance: the true specific energy at the answer within 4 % of the true minimum, the
    speed within 350 r/min. The minimum is flat (300 r/min off costs 2-3 %), the global
    quadratic of 5 speeds x 2 seeds lies a few per cent off the curve and the verification
    resolves the energy only to 2 standard errors, about +-10 % with 2 seeds at 6-7 %
    scatter, so no closer optimum can be claimed from these runs. Over 30 noise
    realisations (seed_offset 0-29) the worst were 3.5 % and 343 r/min; seed_offset 0 gives
    1.2 % and 250 r/min."""
    mill = mo.synthetic_evaluator()
    ev = Counting(mill)
    r = mo.optimise_speed(ev, eta_required=0.35, power_limit_W=1500.0)
    n_star, se_star = brute_force_speed(mill, 0.35, 1500.0)
    n = r["optimum"]["rotor_speed_rpm"]
    assert mill.truth(r["optimum"])["specific_energy_kWh_t"] <= 1.04 * se_star
    assert abs(n - n_star) < 350
    assert r["status"] == "verified" and r["agreed"]
    assert r["constraints_hold"] and r["constraints_hold_conservative"]   # in the simulation
    c = r["rounds"][-1]["constraints_in_simulation"]
    assert c["eta"]["mean"] >= 0.35 and c["mean_power_W"]["mean"] <= 1500.0
    assert r["n_evaluations"] == len(ev.pairs) == len(set(ev.pairs))  # no pair run twice
    assert r["n_evaluate_calls"] == ev.calls
    json.dumps(r)                                                    # JSON-able


def test_optimise_speed_constraint_bound_optimum():
    """eta >= 0.6 binds: the optimum is where eta reaches 0.6 (2526 r/min). Tolerance 90
    r/min: eta rises 0.25 per 1000 r/min there, and the surrogate's eta from 10 runs at
    ~3 % scatter is uncertain by about 0.01-0.015, i.e. 40-60 r/min (worst of 30 noise
    realisations: 73 r/min; seed_offset 0: 16 r/min)."""
    mill = mo.synthetic_evaluator()
    ev = Counting(mill)
    r = mo.optimise_speed(ev, eta_required=0.6, power_limit_W=1500.0)
    n_star, _ = brute_force_speed(mill, 0.6, 1500.0)
    assert abs(r["optimum"]["rotor_speed_rpm"] - n_star) < 90
    assert r["prediction"]["eta"] == pytest.approx(0.6, abs=1e-4)     # active in the surrogate
    assert r["agreed"]
    assert r["n_evaluations"] == len(ev.pairs)
    v = r["verification"]["eta"]
    assert v["n"] == 2 and abs(v["mean"] - 0.6) <= 2 * v["se"]


def test_refinement_from_a_poor_initial_design_reaches_agreement():
    """Three speeds far below the optimum: the extrapolated surrogate is wrong in round 1;
    the verification runs and the points around each optimum are added and the weighted
    refit converges to the true optimum."""
    mill = mo.synthetic_evaluator()
    ev = Counting(mill)
    r = mo.optimise_speed(ev, eta_required=0.6, power_limit_W=1500.0,
                          initial_points=[1500.0, 1600.0, 1700.0], max_rounds=5)
    assert not r["rounds"][0]["agreed"]
    assert r["rounds"][-1]["agreed"] and r["status"] == "verified"
    assert len(r["rounds"]) >= 2
    n_star, _ = brute_force_speed(mill, 0.6, 1500.0)
    assert abs(r["optimum"]["rotor_speed_rpm"] - n_star) < 100
    assert r["n_evaluations"] == len(ev.pairs)
    # 3 x 2 initial runs, then per round 2 verification runs, and 2 x 2 refinement runs
    # between rounds
    k = len(r["rounds"])
    assert r["n_evaluations"] == 6 + 2 * k + 4 * (k - 1)


def test_infeasible_request_names_the_constraint_and_the_best_value(tmp_path):
    mill = mo.synthetic_evaluator()
    with pytest.raises(mo.Infeasible) as e:
        mo.optimise_speed(mill, eta_required=0.95, power_limit_W=800.0, out_dir=tmp_path)
    d = e.value.details
    assert d["status"] == "infeasible"
    msg = str(e.value)
    assert "no rotor speed in [1500, 3600] r/min reaches eta >= 0.95 at 0.2 s under 800 W" in msg
    # the truth: 800 W is reached at n_800; the best eta is there
    n_800 = brentq(lambda n: mill.power_W(n, 4) - 800.0, 1500, 3600)
    best_true = mill.truth({"rotor_speed_rpm": n_800})["eta"]
    best = d["best_surrogate"]["eta"]
    assert abs(best - best_true) < 0.04
    assert f"the best under the power limit is eta = {best:.3f}" in msg
    assert abs(d["best_surrogate"]["point"]["rotor_speed_rpm"] - n_800) < 150
    saved = json.loads((tmp_path / "optimise_speed.json").read_text())
    assert saved["status"] == "infeasible" and saved["message"] == msg
    assert "Infeasible" in (tmp_path / "report.md").read_text()


def test_cli_exit_code_3_when_infeasible(tmp_path, capsys):
    rc = cli_main(["--synthetic", "--out", str(tmp_path), "--problems", "speed",
                  "--eta-required", "0.95", "--power-limit", "800"])
    assert rc == 3
    assert "infeasible" in capsys.readouterr().err


def test_fastest_speed_is_the_power_limited_speed_when_power_binds():
    """The target is reached sooner the faster the rotor: with 1200 W binding the answer is
    the speed at which the mean power is 1200 W (2963 r/min). Tolerance 5 % of the speed:
    the power scatters 6-7 % from seed to seed, the surrogate's power is uncertain by 2-3 %
    and the power grows about as speed^2.2."""
    mill = mo.synthetic_evaluator()
    ev = Counting(mill)
    r = mo.fastest_speed(ev, eta_required=0.6, power_limit_W=1200.0)
    n_lim = brentq(lambda n: mill.power_W(n, 4) - 1200.0, 1500, 3600)
    assert abs(r["optimum"]["rotor_speed_rpm"] - n_lim) < 0.05 * n_lim
    # active in the surrogate (up to the 0.1 r/min the settings are rounded to)
    assert r["prediction"]["mean_power_W"] == pytest.approx(1200.0, rel=1e-4)
    assert r["agreed"]
    # runs at 1500 r/min never reach 0.6 in 0.3 s: said, and fitted without them
    assert any("never reached eta >= 0.6" in n for n in r["notes"])
    assert r["n_evaluations"] == len(ev.pairs)
    # without the power limit the upper speed bound is the answer
    r2 = mo.fastest_speed(mill, eta_required=0.6, power_limit_W=5000.0)
    assert r2["optimum"]["rotor_speed_rpm"] == pytest.approx(3600.0, abs=1.0)


# --------------------------------------------------------------------------- design
def test_optimise_design_integer_hammers_and_beats_the_default_design(tmp_path):
    mill = mo.synthetic_evaluator()
    ev = Counting(mill)
    r = mo.optimise_design(ev, eta_required=0.6, power_limit_W=1500.0, out_dir=tmp_path)
    opt = r["optimum"]
    assert isinstance(opt["hammer_count"], int) and 2 <= opt["hammer_count"] <= 8
    assert 0.002 <= opt["tip_clearance_m"] <= 0.008 and 1500 <= opt["rotor_speed_rpm"] <= 3600
    # the initial design: the 13-point Box-Behnken set (3 levels per factor), 2 seeds each
    design = mo.initial_design(mo.DEFAULT_DESIGN_BOUNDS)
    assert len(design) == 13 and {p["hammer_count"] for p in design} == {2, 5, 8}
    assert len({p for p, _ in ev.pairs[:26]}) == 13
    assert r["n_evaluations"] == len(ev.pairs)
    # noise-free: the design optimum beats the best speed at the default design
    _, se_default = brute_force_speed(mill, 0.6, 1500.0)
    truth = mill.truth(opt)
    assert truth["specific_energy_kWh_t"] <= se_default
    assert truth["eta"] >= 0.6 - 0.03 and truth["mean_power_W"] <= 1500.0
    assert r["relaxed_optimum"] is not None
    for name in ("optimise_design.json", "optimise_design.png", "optimise_design_evaluations.csv"):
        assert (tmp_path / name).stat().st_size > 500
    ev_csv = pd.read_csv(tmp_path / "optimise_design_evaluations.csv")
    assert len(ev_csv) == r["n_evaluations"]
    assert set(ev_csv["role"]) == {"fit", "verify"}
    assert {"hammer_count", "tip_clearance_m", "seed", "round"} <= set(ev_csv.columns)


# --------------------------------------------------------------------------- pareto
def test_pareto_front_is_monotone_and_writes_csv_and_png(tmp_path):
    mill = mo.synthetic_evaluator()
    ev = Counting(mill)
    df = mo.pareto_front(ev, power_limit_W=1200.0, out_dir=tmp_path)
    ok = df[df["status"] == "optimal"]
    assert len(ok) == 8
    se = ok.sort_values("eta_required")["pred_specific_energy_kWh_t"].to_numpy()
    assert np.all(np.diff(se) >= -1e-9)
    assert np.all(ok["pred_eta"] >= ok["eta_required"] - 1e-6)
    assert np.all(ok["pred_mean_power_W"] <= 1200.0 * (1 + 1e-6))
    verified = df.index[df["verified"]].tolist()
    assert verified == [0, 4, 7]                                    # the ends and the middle
    assert df.loc[verified, "sim_eta_mean"].notna().all()
    assert df.attrs["result"]["n_evaluations"] == len(ev.pairs) == 5 * 2 + 3 * 2
    back = pd.read_csv(tmp_path / "pareto.csv")
    assert len(back) == 8 and "verified" in back.columns
    assert (tmp_path / "pareto.png").stat().st_size > 1000
    # the same sweep with given levels, one beyond reach: that level is infeasible
    df2 = mo.pareto_front(mill, power_limit_W=1200.0, eta_levels=[0.5, 0.65, 0.99])
    assert list(df2["status"]) == ["optimal", "optimal", "infeasible"]


# --------------------------------------------------------------------------- outputs, CLI, errors
def test_outputs_of_a_speed_problem(tmp_path):
    mill = mo.synthetic_evaluator()
    r = mo.optimise_speed(mill, eta_required=0.6, power_limit_W=1200.0, out_dir=tmp_path)
    saved = json.loads((tmp_path / "optimise_speed.json").read_text())
    assert saved["optimum"] == r["optimum"] and saved["n_evaluations"] == r["n_evaluations"]
    for key in ("prediction", "verification", "rounds", "constraints_hold", "surrogates"):
        assert key in saved
    runs = pd.read_csv(tmp_path / "optimise_speed_evaluations.csv")
    assert len(runs) == r["n_evaluations"]
    assert (runs["role"] == "verify").sum() == 2 * len(r["rounds"])
    assert (tmp_path / "optimise_speed.png").stat().st_size > 1000
    report = (tmp_path / "report.md").read_text()
    assert "## optimise_speed" in report and "| round |" in report
    mo.optimise_speed(mill, eta_required=0.6, power_limit_W=1200.0, out_dir=tmp_path)
    assert (tmp_path / "report.md").read_text().count("## optimise_speed") == 1   # replaced


def test_cli_runs_all_problems_through_the_evaluate_seam(tmp_path, capsys):
    ev = Counting(mo.synthetic_evaluator())
    rc = cli_main(["--out", str(tmp_path)], evaluate=ev)
    assert rc == 0
    out = capsys.readouterr().out
    total = int(out.strip().splitlines()[-1].split()[0])
    assert total == len(ev.pairs)
    for name in ("optimise_speed.json", "fastest_speed.json", "optimise_design.json",
                 "pareto.csv", "pareto.png", "report.md"):
        assert (tmp_path / name).exists()
    # no evaluator, no --synthetic: the FMU; a speed outside its range is refused first
    assert cli_main(["--out", str(tmp_path / "fmu"), "--rpm-max", "9000"]) == 2
    assert not (tmp_path / "fmu" / "runs").exists()


@pytest.mark.parametrize("kwargs, match", [
    (dict(eta_required=1.2), r"eta_required = 1.2: must be in \(0, 1\)"),
    (dict(power_limit_W=-5), r"power_limit_W = -5: must be > 0 W"),
    (dict(rpm_bounds=(3000, 2000)), r"bounds\['rotor_speed_rpm'\] = \(3000.0, 2000.0\): need finite low < high"),
    (dict(seeds_verify=(1, 2)), r"seeds_verify = \[1, 2\] must not share seeds"),
    (dict(n_initial=1), r"n_initial = 1: must be an integer >= 2"),
    (dict(max_rounds=0), r"max_rounds = 0: must be an integer >= 1"),
    (dict(at_time_s=0.5), r"t_s = 0.5 s is outside the record's time grid"),
])
def test_bad_arguments_raise_clear_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mo.optimise_speed(mo.synthetic_evaluator(), **kwargs)


def test_an_evaluator_that_loses_records_is_caught():
    mill = mo.synthetic_evaluator()

    def lossy(points, seeds):
        return mill(points, seeds)[:-1]

    with pytest.raises(ValueError, match="evaluate returned 9 records for 5 points x 2 seeds"):
        mo.optimise_speed(lossy)


@pytest.mark.parametrize("seed_offset", [2, 5, 6])
def test_a_backoff_too_small_for_the_simulation_is_raised_until_the_constraint_holds(seed_offset):
    """eta >= 0.6 binds and a back-off of 0.1 standard errors is asked for: in these noise
    realisations the round-1 optimum agrees with the surrogate but its verification mean
    falls below 0.6; the next round re-solves with the back-off raised by the excess (at
    least one standard error) and its verification meets the constraint."""
    mill = mo.synthetic_evaluator(seed_offset=seed_offset)
    r = mo.optimise_speed(mill, eta_required=0.6, power_limit_W=1500.0, constraint_backoff=0.1)
    first, last = r["rounds"][0], r["rounds"][-1]
    assert first["agreed"] and not first["constraints_hold"]
    v1 = first["verification"]["eta"]
    assert last["constraint_backoff"] >= 0.1 + max(1.0, (0.6 - v1["mean"]) / v1["se"]) - 1e-9
    assert r["status"] == "verified" and r["constraints_hold"]
    assert r["verification"]["eta"]["mean"] >= 0.6
    assert r["optimum"]["rotor_speed_rpm"] > first["optimum"]["rotor_speed_rpm"]
    # without a back-off the user asked for the unbiased optimum: no repair round
    r0 = mo.optimise_speed(mo.synthetic_evaluator(seed_offset=seed_offset), eta_required=0.6,
                           power_limit_W=1500.0)
    assert r0["n_rounds"] == 1 and not r0["constraints_hold"]


def test_report_table_shows_a_feasibility_probe_round_that_verified_only_the_constraints():
    """A round that probed feasibility verifies the constraint quantities only (no
    objective): its row says so instead of failing (``make run`` once stopped on it)."""
    from cosim.studies.optimise.outputs import _problem_markdown
    from cosim.studies.optimise.problems import _Spec
    spec = _Spec("speed", "specific_energy_kWh_t", "min", [("eta_at", ">=", 0.25),
                 ("mean_power_W", "<=", 450.0)], [], "eta_at", 0.25, 450.0, 0.04)
    stat = dict(mean=0.3, sd=0.01, se=0.005, n=2, n_finite=2, pooled_seed_sd=0.01,
                difference=0.0, agree=True)
    probe = dict(round=1, optimum={"rotor_speed_rpm": 2900.0}, prediction={"eta_at": 0.3,
                 "mean_power_W": 380.0}, verification={"eta_at": stat, "mean_power_W": stat},
                 agreed=True, constraints_hold=True, constraints_hold_conservative=False)
    full = dict(probe, round=2, prediction=dict(probe["prediction"], specific_energy_kWh_t=3.0),
                verification=dict(probe["verification"], specific_energy_kWh_t=stat))
    md = _problem_markdown(spec, dict(status="unverified", n_evaluations=4, rounds=[probe, full]))
    rows = [l for l in md.splitlines() if l.startswith("| 1 ") or l.startswith("| 2 ")]
    assert len(rows) == 2
    assert "- (not verified)" in rows[0] and "- (not verified)" not in rows[1]
