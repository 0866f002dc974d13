"""ANOVA, coefficients and screening checked against independent numpy/scipy computations
on the study's own tables (copies in cosim/data/paper)."""

from itertools import combinations

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from scipy import stats
from statsmodels.stats.anova import anova_lm

from cosim.calibration.analysis import (
    InsufficientRunsError, MissingColumnError, NoVariationError, NonNumericError,
    fit_response_surface, match_plackett_burman, paper_table, plackett_burman_analysis,
    read_runs_csv, validate_runs,
)
from cosim.calibration.designs import Factor

FACTORS = ["A", "B", "D", "E"]


@pytest.fixture(scope="module")
def bbd():
    return validate_runs(read_runs_csv(paper_table("bbd_runs.csv")), FACTORS, ["F_R", "L"])


@pytest.fixture(scope="module")
def pb():
    return validate_runs(read_runs_csv(paper_table("pb_runs.csv")), list("ABCDE"), ["F_R", "L"])


@pytest.fixture(scope="module")
def fits(bbd):
    return {r: fit_response_surface(bbd, FACTORS, r, "quadratic") for r in ("F_R", "L")}


def coded(df, names):
    """Independent coding: -1 at the column minimum, +1 at the maximum."""
    out = {}
    for n in names:
        v = df[n].to_numpy(float)
        out[n] = (2 * v - v.max() - v.min()) / (v.max() - v.min())
    return pd.DataFrame(out)


def quad_matrix(x):
    names = list(x.columns)
    cols = {"1": np.ones(len(x))}
    cols.update({n: x[n].to_numpy() for n in names})
    cols.update({a + b: x[a].to_numpy() * x[b].to_numpy() for a, b in combinations(names, 2)})
    cols.update({n + "^2": x[n].to_numpy() ** 2 for n in names})
    return pd.DataFrame(cols)


def rss(X, y):
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    return float(np.sum((y - X @ beta) ** 2))


# ---------------------------------------------------------------- BBD ANOVA
@pytest.mark.parametrize("resp", ["F_R", "L"])
def test_bbd_anova_against_textbook(bbd, fits, resp):
    fit = fits[resp]
    a = fit.anova
    y = bbd[resp].to_numpy()
    X = quad_matrix(coded(bbd, FACTORS))
    n, p = X.shape
    ss_res = rss(X.to_numpy(), y)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ms_res = ss_res / (n - p)
    assert (n, p) == (29, 15)
    assert a.loc["Residual", "ss"] == pytest.approx(ss_res, rel=1e-10)
    assert a.loc["Residual", "df"] == 14
    assert a.loc["Cor Total", "ss"] == pytest.approx(ss_tot, rel=1e-12)
    assert a.loc["Cor Total", "df"] == 28
    assert a.loc["Model", "ss"] == pytest.approx(ss_tot - ss_res, rel=1e-10)
    assert a.loc["Model", "df"] == 14
    f_model = (ss_tot - ss_res) / 14 / ms_res
    assert a.loc["Model", "f"] == pytest.approx(f_model, rel=1e-9)
    assert a.loc["Model", "p"] == pytest.approx(stats.f.sf(f_model, 14, 14), rel=1e-6)
    for term in X.columns[1:]:
        c = X[term].to_numpy()
        if term.endswith("^2"):  # not orthogonal: extra sum of squares of the nested models
            ss = rss(X.drop(columns=term).to_numpy(), y) - ss_res
        else:  # main effects and interactions are orthogonal contrasts in a BBD
            assert np.allclose(X.drop(columns=term).to_numpy().T @ c, 0)
            ss = (c @ y) ** 2 / (c @ c)
        assert a.loc[term, "ss"] == pytest.approx(ss, rel=1e-8, abs=1e-10), term
        assert a.loc[term, "df"] == 1
        assert a.loc[term, "f"] == pytest.approx(ss / ms_res, rel=1e-8, abs=1e-10), term
        assert a.loc[term, "p"] == pytest.approx(stats.f.sf(ss / ms_res, 1, 14), rel=1e-6), term


def test_bbd_type3_matches_statsmodels_anova_lm(bbd, fits):
    x = coded(bbd, FACTORS)
    x["y"] = bbd["F_R"]
    formula = "y ~ " + " + ".join(FACTORS + [f"{a}:{b}" for a, b in combinations(FACTORS, 2)]
                                  + [f"I({f}**2)" for f in FACTORS])
    ref = anova_lm(smf.ols(formula, data=x).fit(), typ=3)
    a = fits["F_R"].anova
    assert a.loc["A", "ss"] == pytest.approx(ref.loc["A", "sum_sq"], rel=1e-9)
    assert a.loc["AE", "ss"] == pytest.approx(ref.loc["A:E", "sum_sq"], rel=1e-9)
    for f in FACTORS:
        assert a.loc[f"{f}^2", "ss"] == pytest.approx(ref.loc[f"I({f} ** 2)", "sum_sq"], rel=1e-9)
        assert a.loc[f"{f}^2", "p"] == pytest.approx(ref.loc[f"I({f} ** 2)", "PR(>F)"], rel=1e-7)


@pytest.mark.parametrize("resp", ["F_R", "L"])
def test_bbd_pure_error_and_lack_of_fit(bbd, fits, resp):
    a = fits[resp].anova
    centre = np.all([np.isclose(bbd[f], 0.5 * (bbd[f].min() + bbd[f].max())) for f in FACTORS], axis=0)
    yc = bbd.loc[centre, resp].to_numpy()
    assert len(yc) == 5  # the five centre runs are the only replicates
    ss_pe = float(np.sum((yc - yc.mean()) ** 2))
    if resp == "F_R":
        assert ss_pe == pytest.approx(342.0)  # 1462, 1452, 1471, 1447, 1458 about 1458, by hand
    assert a.loc["Pure Error", "ss"] == pytest.approx(ss_pe, rel=1e-12)
    assert a.loc["Pure Error", "df"] == 4
    ss_lof = a.loc["Residual", "ss"] - ss_pe
    assert a.loc["Lack of Fit", "ss"] == pytest.approx(ss_lof, rel=1e-10)
    assert a.loc["Lack of Fit", "df"] == 10
    f_lof = (ss_lof / 10) / (ss_pe / 4)
    assert a.loc["Lack of Fit", "f"] == pytest.approx(f_lof, rel=1e-9)
    assert a.loc["Lack of Fit", "p"] == pytest.approx(stats.f.sf(f_lof, 10, 4), rel=1e-7)


@pytest.mark.parametrize("resp", ["F_R", "L"])
def test_fit_statistics(bbd, fits, resp):
    s = fits[resp].stats
    y = bbd[resp].to_numpy()
    X = quad_matrix(coded(bbd, FACTORS)).to_numpy()
    n, p = X.shape
    ss_res, ss_tot = rss(X, y), float(np.sum((y - y.mean()) ** 2))
    press = 0.0  # leave-one-out refits, no hat-matrix shortcut
    for i in range(n):
        keep = np.arange(n) != i
        beta, *_ = np.linalg.lstsq(X[keep], y[keep], rcond=None)
        press += (y[i] - X[i] @ beta) ** 2
    fitted = X @ np.linalg.lstsq(X, y, rcond=None)[0]
    ms_res = ss_res / (n - p)
    assert s["r2"] == pytest.approx(1 - ss_res / ss_tot, rel=1e-10)
    assert s["adj_r2"] == pytest.approx(1 - (ss_res / (n - p)) / (ss_tot / (n - 1)), rel=1e-10)
    assert s["press"] == pytest.approx(press, rel=1e-8)
    assert s["pred_r2"] == pytest.approx(1 - press / ss_tot, rel=1e-8)
    assert s["adeq_precision"] == pytest.approx(np.ptp(fitted) / np.sqrt(p * ms_res / n), rel=1e-9)
    assert s["std_dev"] == pytest.approx(np.sqrt(ms_res), rel=1e-10)
    assert s["cv_percent"] == pytest.approx(100 * np.sqrt(ms_res) / y.mean(), rel=1e-10)
    assert s["adeq_precision"] > 4  # Design-Expert's threshold for an adequate signal


def test_coefficient_signs_follow_natural_values(bbd, fits):
    # the study's Table 5 codes A downhill; our coding is by natural min/max, so the sign of a
    # main-effect coefficient is the sign of the response's trend with the natural value
    levels = pd.read_csv(paper_table("bbd_levels.csv"), comment="#").set_index("factor")
    assert levels.loc["A", "minus1"] > levels.loc["A", "plus1"]
    fit = fits["F_R"]
    assert fit.factors[0].low == 4.55e6 and fit.factors[0].high == 6.25e6
    for f in FACTORS:
        b = fit.coefficients_coded.set_index("term").loc[f, "estimate"]
        hi = bbd.loc[np.isclose(bbd[f], bbd[f].max()), "F_R"].mean()
        lo = bbd.loc[np.isclose(bbd[f], bbd[f].min()), "F_R"].mean()
        assert np.sign(b) == np.sign(hi - lo)
        assert b == pytest.approx((hi - lo) / 2, rel=1e-9)  # BBD: edge-pair contrast
    assert fit.coefficients_coded.set_index("term").loc["A", "estimate"] > 0


def test_coefficients_ci_vif(bbd, fits):
    fit = fits["F_R"]
    cc = fit.coefficients_coded.set_index("term")
    X = quad_matrix(coded(bbd, FACTORS)).to_numpy()
    y = bbd["F_R"].to_numpy()
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    ms = rss(X, y) / (29 - 15)
    se = np.sqrt(np.diag(np.linalg.inv(X.T @ X)) * ms)
    np.testing.assert_allclose(cc.estimate.to_numpy(), beta, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(cc.se.to_numpy(), se, rtol=1e-9)
    t = stats.t.ppf(0.975, 14)
    np.testing.assert_allclose(cc.ci_high - cc.ci_low, 2 * t * se, rtol=1e-9)
    for j, term in enumerate(cc.index[1:], start=1):  # VIF = 1 / (1 - R^2_j)
        xj, others = X[:, j], np.delete(X, j, axis=1)
        r2 = 1 - rss(others, xj) / np.sum((xj - xj.mean()) ** 2)
        assert cc.loc[term, "vif"] == pytest.approx(1 / (1 - r2), rel=1e-8), term
    assert cc.loc["A", "vif"] == pytest.approx(1.0)
    assert cc.loc["A^2", "vif"] > 1.0


def test_natural_coefficients_equal_a_fit_in_natural_units(bbd, fits):
    fit = fits["L"]
    nat = fit.coefficients_natural.set_index("term")
    v = bbd[FACTORS]
    M = quad_matrix(v)  # natural monomials, same naming
    M.columns = ["Intercept"] + list(M.columns[1:])
    scale = M.abs().max().to_numpy()  # scale columns: natural values span 0.6 .. 9e13
    Ms = M.to_numpy() / scale
    y = bbd["L"].to_numpy()
    beta_s = np.linalg.lstsq(Ms, y, rcond=None)[0]
    cov_s = np.linalg.inv(Ms.T @ Ms) * rss(Ms, y) / (29 - 15)
    beta = beta_s / scale
    se = np.sqrt(np.diag(cov_s)) / scale
    for name, b, s in zip(M.columns, beta, se):
        assert nat.loc[name, "estimate"] == pytest.approx(b, rel=1e-6), name
        assert nat.loc[name, "se"] == pytest.approx(s, rel=1e-6), name
    # and predictions agree with the coded model
    point = {"A": 5.0e6, "B": 9.3e6, "D": 8.3e6, "E": 0.64}
    mono = quad_matrix(pd.DataFrame({k: [val] for k, val in point.items()})).to_numpy()[0]
    assert fit.predict(point)[0] == pytest.approx(float(mono @ beta), rel=1e-9)


def test_prediction_interval(bbd, fits):
    fit = fits["F_R"]
    point = {"A": 5.3e6, "B": 9.25e6, "D": 8.55e6, "E": 0.637}
    pi = fit.predict_interval(point).iloc[0]
    X = quad_matrix(coded(bbd, FACTORS)).to_numpy()
    x = quad_matrix(pd.DataFrame({f: [fit.factors[i].to_coded(point[f])] for i, f in enumerate(FACTORS)})).to_numpy()[0]
    ms = fit.anova.loc["Residual", "ms"]
    se_obs = np.sqrt(ms * (1 + x @ np.linalg.inv(X.T @ X) @ x))
    t = stats.t.ppf(0.975, 14)
    assert pi.predicted == pytest.approx(fit.predict(point)[0])
    assert pi.pi_high - pi.pi_low == pytest.approx(2 * t * se_obs, rel=1e-9)
    assert pi.pi_low < pi.ci_low < pi.predicted < pi.ci_high < pi.pi_high


def test_backward_elimination_is_hierarchical(bbd):
    fit = fit_response_surface(bbd, FACTORS, "L", "quadratic", backward=True, alpha_out=0.1)
    names = set(fit.term_names)
    assert len(names) < 15
    assert {"A", "E", "AB", "A^2"} <= names  # p < 0.01 in the full model
    for t, name in zip(fit.terms, fit.term_names):
        if len(t) == 2:
            for i in set(t):
                assert FACTORS[i] in names, f"parent of {name} dropped"
    parents = {FACTORS[i] for t in fit.terms if len(t) == 2 for i in t}
    for name in fit.term_names[1:]:
        if name not in parents:
            assert fit.anova.loc[name, "p"] <= 0.1, name


# ---------------------------------------------------------------- Plackett-Burman
@pytest.mark.parametrize("resp", ["F_R", "L"])
def test_pb_effects_dummies_and_residual_equality(pb, resp):
    res = plackett_burman_analysis(pb, list("ABCDE"), resp)
    assert "dummy columns of the standard 12-run" in res.error_source
    full = res.coded_design.to_numpy()
    assert full.shape == (12, 11)
    np.testing.assert_array_equal(full.T @ full, 12 * np.eye(11))  # a complete PB12 matrix
    np.testing.assert_array_equal(full[:, :5], coded(pb, list("ABCDE")).round().to_numpy())
    y = pb[resp].to_numpy()
    eff = res.effects.set_index("term")
    for f in "ABCDE":
        hi = pb[f] == pb[f].max()
        assert eff.loc[f, "effect"] == pytest.approx(y[hi].mean() - y[~hi].mean(), rel=1e-12)
    # 12 runs, 5 factors: the main-effects residual (6 df) equals the dummy columns' SS
    X = np.column_stack([np.ones(12), full[:, :5]])
    ss_res = rss(X, y)
    dummy_ss = sum((full[:, j] @ y) ** 2 / 12 for j in range(5, 11))
    assert ss_res == pytest.approx(dummy_ss, rel=1e-10)
    assert res.error_ss == pytest.approx(ss_res, rel=1e-10) and res.error_df == 6
    assert res.fit.anova.loc["Residual", "ss"] == pytest.approx(ss_res, rel=1e-10)
    se = np.sqrt(np.mean(res.dummy_effects.effect.to_numpy() ** 2))
    assert se == pytest.approx(np.sqrt(4 * ss_res / 6 / 12), rel=1e-10)
    for f in "ABCDE":
        t = eff.loc[f, "effect"] / se
        assert eff.loc[f, "t"] == pytest.approx(t, rel=1e-10)
        assert eff.loc[f, "p"] == pytest.approx(2 * stats.t.sf(abs(t), 6), rel=1e-8)
        # for an orthogonal design the effect t equals the OLS t of the coefficient
        assert res.fit.ols.tvalues[f] == pytest.approx(t, rel=1e-9)
    assert res.t_limit == pytest.approx(stats.t.ppf(0.975, 6))
    assert res.bonferroni_limit == pytest.approx(stats.t.ppf(1 - 0.05 / 10, 6))


def test_pb_screening_ranks_the_study_factors(pb):
    eff = plackett_burman_analysis(pb, list("ABCDE"), "F_R").effects.set_index("term")
    assert eff.loc["E", "rank"] == 1
    assert eff.loc["C", "p"] > 0.5  # the study fixed C as not significant
    assert eff.loc["E", "p"] < 0.001 and eff.loc["B", "p"] < 0.001


def test_pb_matching_survives_permuted_rows_and_flipped_columns(pb):
    X = coded(pb, list("ABCDE")).round().to_numpy()
    rng = np.random.default_rng(3)
    Y = (X[rng.permutation(12)] * np.array([1, -1, 1, 1, -1]))[:, [4, 2, 0, 3, 1]]
    m = match_plackett_burman(Y)
    assert m is not None
    full = np.column_stack([Y, m[0]])
    np.testing.assert_array_equal(full.T @ full, 12 * np.eye(11))


def test_pb_falls_back_to_residual_when_not_a_pb_design():
    base = np.array([[-1, -1, -1], [-1, -1, 1], [-1, 1, -1], [-1, 1, 1],
                     [1, -1, -1], [1, -1, 1], [1, 1, -1], [1, 1, 1]], float)
    X = np.vstack([base, base[:4]])  # 12 runs, unbalanced first column: not a PB12 subset
    assert match_plackett_burman(X) is None
    y = 10 + 3 * X[:, 0] - 2 * X[:, 1] + np.array([0.3, -0.2, 0.1, 0.4, -0.5, 0.2, -0.1, 0.0, 0.25, -0.3, 0.15, -0.05])
    df = pd.DataFrame(X, columns=["P", "Q", "R"]).assign(y=y)
    res = plackett_burman_analysis(df, ["P", "Q", "R"], "y")
    assert "residual of the main-effects model" in res.error_source
    assert res.error_df == 12 - 4
    assert res.error_ss == pytest.approx(rss(np.column_stack([np.ones(12), X]), y), rel=1e-10)


# ---------------------------------------------------------------- bad input
def test_missing_column_message(bbd):
    with pytest.raises(MissingColumnError, match="C"):
        fit_response_surface(bbd, ["A", "B", "C"], "F_R")
    with pytest.raises(MissingColumnError, match="Force"):
        fit_response_surface(bbd, FACTORS, "Force")


def test_non_numeric_cell_message(tmp_path):
    text = paper_table("bbd_runs.csv").read_text().replace("1416.0", "12x4", 1)
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(NonNumericError, match=r"'F_R', data row 5: value '12x4'"):
        fit_response_surface(read_runs_csv(p), FACTORS, "F_R")
    p.write_text(paper_table("bbd_runs.csv").read_text().replace(",0.625,", ",,", 1))
    with pytest.raises(NonNumericError, match="'E'.*empty"):
        fit_response_surface(read_runs_csv(p), FACTORS, "F_R")


def test_no_variation_message(bbd):
    df = bbd.copy()
    df["D"] = 8.55e6
    with pytest.raises(NoVariationError, match="'D'"):
        fit_response_surface(df, FACTORS, "F_R")


def test_too_few_runs_message(pb, bbd):
    with pytest.raises(InsufficientRunsError, match="21 terms.*12 runs"):
        fit_response_surface(pb, list("ABCDE"), "F_R", "quadratic")
    with pytest.raises(InsufficientRunsError):
        fit_response_surface(bbd.iloc[:14], FACTORS, "F_R", "quadratic")


def test_explicit_coding_changes_coefficients_not_anova(bbd, fits):
    coding = [Factor("A", 5.0e6, 6.0e6), Factor("B", 9.0e6, 9.5e6), Factor("D", 8e6, 9.1e6), Factor("E", 0.6, 0.7)]
    other = fit_response_surface(bbd, FACTORS, "F_R", coding=coding)
    np.testing.assert_allclose(other.anova.loc["Model", "ss"], fits["F_R"].anova.loc["Model", "ss"], rtol=1e-9)
    pt = {"A": 5.7e6, "B": 9.2e6, "D": 8.4e6, "E": 0.641}
    assert other.predict(pt)[0] == pytest.approx(fits["F_R"].predict(pt)[0], rel=1e-10)
    assert other.coefficients_coded.estimate[1] != pytest.approx(fits["F_R"].coefficients_coded.estimate[1])
