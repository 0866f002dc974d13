"""Derringer-Suich desirability and its optimisation (CasADi/IPOPT), checked against grids."""

import numpy as np
import pytest

from cosim.calibration.analysis import fit_response_surface, paper_table, read_runs_csv
from cosim.calibration.desirability import (
    DesirabilityError, Goal, optimise_desirability, overall_desirability,
)
from cosim.calibration.designs import Factor, central_composite

FACTORS = ["A", "B", "D", "E"]
BOX = {"A": (4.55e6, 6.25e6), "B": (9.15e6, 9.41e6), "E": (0.635, 0.645)}


@pytest.fixture(scope="module")
def fits():
    df = read_runs_csv(paper_table("bbd_runs.csv"))
    return {r: fit_response_surface(df, FACTORS, r, "quadratic") for r in ("F_R", "L")}


def test_individual_desirabilities_by_hand():
    g = Goal("y", "maximise", low=0.0, high=10.0)
    np.testing.assert_allclose(g.d([-1, 0, 5, 10, 12]), [0, 0, 0.5, 1, 1])
    g2 = Goal("y", "maximise", low=0.0, high=10.0, weight=2.0)
    assert g2.d(5.0) == pytest.approx(0.25)
    m = Goal("y", "minimise", low=0.0, high=10.0)
    np.testing.assert_allclose(m.d([-1, 2.5, 10, 11]), [1, 0.75, 0, 0])
    t = Goal("y", "target", target=4.0, low=0.0, high=10.0, weight=1.0, weight_high=0.5)
    np.testing.assert_allclose(t.d([-1, 2, 4, 7, 10, 11]), [0, 0.5, 1, np.sqrt(0.5), 0, 0])
    r = Goal("y", "in_range", low=1.0, high=2.0)
    np.testing.assert_allclose(r.d([0.5, 1.5, 2.5]), [0, 1, 0])
    goals = [Goal("a", "maximise", low=0, high=1, importance=3), Goal("b", "maximise", low=0, high=1),
             Goal("c", "in_range", low=0, high=1)]
    assert overall_desirability(goals, {"a": 0.5, "b": 0.8, "c": 0.5}) == pytest.approx((0.5 ** 3 * 0.8) ** 0.25)
    assert overall_desirability(goals, {"a": 0.5, "b": 0.8, "c": 1.5}) == 0.0


def test_study_optimum_hits_the_measured_load(fits):
    goals = [Goal("F_R", "target", 1451.8), Goal("L", "target", 4.43)]
    res = optimise_desirability(fits, goals, BOX, {"D": 8.55e6}, n_starts=12, seed=2)
    best = res.best
    print("\nstudy optimum:", {k: f"{v:.6g}" for k, v in best.factors.items()},
          "F_R", round(best.predicted["F_R"], 2), "L", round(best.predicted["L"], 4),
          "PI L", [round(v, 3) for v in best.intervals["L"]], "D", round(best.desirability, 4))
    assert best.factors["D"] == 8.55e6
    for f, (lo, hi) in BOX.items():
        assert lo - 1e-9 * abs(lo) <= best.factors[f] <= hi + 1e-9 * abs(hi)
    f_r = best.predicted["F_R"]
    assert abs(f_r - 1451.8) / 1451.8 < 1e-3
    assert f_r == pytest.approx(fits["F_R"].predict(best.factors)[0])
    lo, hi = best.intervals["F_R"]
    assert lo < f_r < hi
    # L = 4.43 cannot be met together with F_R inside this box: the optimum trades it off
    assert 4.2 < best.predicted["L"] < 4.43
    assert 0.9 < best.desirability < 1.0
    # no point of a dense grid of the box does better than the optimiser
    n = 41
    A, B, E = np.meshgrid(*(np.linspace(*BOX[f], n) for f in ("A", "B", "E")), indexing="ij")
    pts = {"A": A.ravel(), "B": B.ravel(), "D": np.full(A.size, 8.55e6), "E": E.ravel()}
    rg = [g.resolved(fits[g.response]) for g in goals]
    grid_d = np.sqrt(rg[0].d(fits["F_R"].predict(pts)) * rg[1].d(fits["L"].predict(pts)))
    assert best.desirability >= grid_d.max() - 1e-6


def _toy_fit(seed=0):
    """Quadratic test surface on a rotatable CCD with a small deterministic disturbance."""
    fs = [Factor("u", 0.0, 2.0), Factor("v", 10.0, 20.0)]
    d = central_composite(fs, "rotatable", centre=3)
    X = d.coded.to_numpy()
    noise = 0.01 * np.random.default_rng(seed).standard_normal(len(X))
    df = d.natural.assign(
        y=10 - (X[:, 0] - 0.3) ** 2 - 2 * (X[:, 1] + 0.2) ** 2 + noise,
        z=5 + X[:, 0] + 0.5 * X[:, 1] + 0.3 * X[:, 0] * X[:, 1] + noise[::-1],
    )
    return fs, df


def test_maximise_finds_the_stationary_point():
    fs, df = _toy_fit()
    fit = fit_response_surface(df, fs, "y", "quadratic")
    b = fit.params  # stationary point of the fitted quadratic, solved by hand
    names = fit.term_names
    B = np.array([[2 * b[names.index("u^2")], b[names.index("uv")]],
                  [b[names.index("uv")], 2 * b[names.index("v^2")]]])
    xs = np.linalg.solve(B, -np.array([b[names.index("u")], b[names.index("v")]]))
    res = optimise_desirability([fit], [Goal("y", "maximise", low=0.0, high=12.0)], n_starts=6, seed=0)
    s = res.best
    assert fs[0].to_coded(s.factors["u"]) == pytest.approx(xs[0], abs=1e-5)
    assert fs[1].to_coded(s.factors["v"]) == pytest.approx(xs[1], abs=1e-5)
    assert s.desirability == pytest.approx((s.predicted["y"] - 0.0) / 12.0, rel=1e-9)


def test_trade_off_and_in_range_against_grid():
    fs, df = _toy_fit(1)
    fy = fit_response_surface(df, fs, "y", "quadratic")
    fz = fit_response_surface(df, fs, "z", "quadratic")
    goals = [Goal("y", "maximise", low=5.0, high=10.5), Goal("z", "minimise", low=3.0, high=7.0, importance=2)]
    res = optimise_desirability([fy, fz], goals, n_starts=10, seed=4)
    u, v = np.meshgrid(np.linspace(0, 2, 201), np.linspace(10, 20, 201))
    pts = {"u": u.ravel(), "v": v.ravel()}
    rg = [g.resolved(f) for g, f in zip(goals, (fy, fz))]
    D = (rg[0].d(fy.predict(pts)) * rg[1].d(fz.predict(pts)) ** 2) ** (1 / 3)
    assert res.best.desirability >= D.max() - 1e-6
    assert 0.0 < res.best.desirability < 1.0
    # an in-range constraint on z that excludes the unconstrained optimum is respected
    z_opt = res.best.predicted["z"]
    fz2 = fit_response_surface(df.assign(z2=df.z), fs, "z2", "quadratic")  # same surface as z
    res_c = optimise_desirability([fy, fz, fz2], goals + [Goal("z2", "in_range", low=z_opt + 0.5, high=9.0)],
                                  n_starts=10, seed=4)
    assert res_c.best.predicted["z2"] >= z_opt + 0.5 - 1e-6
    assert res_c.best.desirability < res.best.desirability
    mask = fz.predict(pts) >= z_opt + 0.5
    assert res_c.best.desirability >= D[mask].max() - 1e-6


def test_bad_goals_and_bounds(fits):
    with pytest.raises(DesirabilityError, match="target"):
        optimise_desirability(fits, [Goal("F_R", "target", 2000.0)])
    with pytest.raises(DesirabilityError, match="both fixed and bounded"):
        optimise_desirability(fits, [Goal("F_R", "target", 1451.8)], {"D": (8e6, 9e6)}, {"D": 8.55e6})
    with pytest.raises(DesirabilityError, match="unknown"):
        optimise_desirability(fits, [Goal("F_R", "target", 1451.8)], {"Q": (0, 1)})
    with pytest.raises(DesirabilityError):
        Goal("F_R", "biggest")
