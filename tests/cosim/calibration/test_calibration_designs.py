"""Textbook properties of the designs and of the steepest-ascent path."""

import numpy as np
import pandas as pd
import pytest

from cosim.calibration.analysis import model_terms, term_columns
from cosim.calibration.designs import (
    DesignError, Factor, box_behnken, central_composite, fractional_factorial, full_factorial,
    parse_factor_spec, plackett_burman, steepest_ascent_path,
)


def unit_factors(k):
    return [Factor(f"x{i}", 10.0 * i, 10.0 * i + 4.0, "u") for i in range(k)]


# ---------------------------------------------------------------- Factor
def test_factor_coding_round_trip_and_ends():
    f = Factor("A", 4.55e6, 6.25e6, "N/m^3")
    assert f.to_coded(4.55e6) == pytest.approx(-1.0)
    assert f.to_coded(6.25e6) == pytest.approx(1.0)
    assert f.to_coded(5.40e6) == pytest.approx(0.0)
    v = np.linspace(3e6, 8e6, 17)
    np.testing.assert_allclose(f.to_natural(f.to_coded(v)), v, rtol=1e-14)
    x = np.linspace(-1.7, 1.7, 9)
    np.testing.assert_allclose(f.to_coded(f.to_natural(x)), x, atol=1e-12)


@pytest.mark.parametrize("lo,hi", [(1.0, 1.0), (2.0, 1.0), (float("nan"), 1.0)])
def test_factor_rejects_bad_range(lo, hi):
    with pytest.raises(DesignError, match="A"):
        Factor("A", lo, hi)


def test_parse_factor_spec():
    fs = parse_factor_spec("A=4.55e6:6.25e6,E=0.625:0.645:mm")
    assert [f.name for f in fs] == ["A", "E"]
    assert fs[0].low == 4.55e6 and fs[1].unit == "mm"
    with pytest.raises(DesignError):
        parse_factor_spec("A=1")


# ---------------------------------------------------------------- Plackett-Burman
def test_pb12_orthogonal_eleven_columns():
    d = plackett_burman(unit_factors(11), 12)
    X = d.coded.to_numpy()
    assert X.shape == (12, 11)
    assert set(np.unique(X)) == {-1.0, 1.0}
    np.testing.assert_array_equal(X.T @ X, 12 * np.eye(11))
    np.testing.assert_array_equal(X.sum(axis=0), 0)


def test_pb12_five_factors_has_six_dummies_and_natural_levels():
    fs = unit_factors(5)
    d = plackett_burman(fs, 12)
    assert d.dummies == [f"d{i}" for i in range(1, 7)]
    full = d.coded.to_numpy()
    np.testing.assert_array_equal(full.T @ full, 12 * np.eye(11))
    nat = d.natural
    for f in fs:
        assert set(nat[f.name]) == {f.low, f.high}
    # pyDOE3's own default for 5 factors is 8 runs
    assert plackett_burman(fs).n_runs == 8
    with pytest.raises(DesignError):
        plackett_burman(fs, 10)


# ---------------------------------------------------------------- factorials
def test_full_and_fractional_factorial():
    d = full_factorial(unit_factors(3), centre=2)
    assert d.n_runs == 8 + 2
    X = d.coded.to_numpy()[:8]
    assert len({tuple(r) for r in X}) == 8
    f = fractional_factorial(unit_factors(4), "a b c abc")
    X = f.coded.to_numpy()
    assert X.shape == (8, 4)
    np.testing.assert_array_equal(X[:, 3], X[:, 0] * X[:, 1] * X[:, 2])
    np.testing.assert_array_equal(X.T @ X, 8 * np.eye(4))
    with pytest.raises(DesignError):
        fractional_factorial(unit_factors(4), "a b c")


# ---------------------------------------------------------------- Box-Behnken
@pytest.mark.parametrize("k,edge", [(3, 12), (4, 24), (5, 40), (6, 48), (7, 56)])
@pytest.mark.parametrize("centre", [0, 5])
def test_bbd_run_counts_and_structure(k, edge, centre):
    d = box_behnken(unit_factors(k), centre=centre)
    X = d.coded.to_numpy()
    assert d.n_runs == edge + centre
    edges, centres = X[:edge], X[edge:]
    np.testing.assert_array_equal(centres, 0)
    assert not np.any(np.all(edges == 0, axis=1))
    nonzero = (edges != 0).sum(axis=1)
    assert set(nonzero) == ({2} if k <= 5 else {3})
    for j in range(k):  # three equally spaced levels, balanced
        assert set(np.unique(X[:, j])) == {-1.0, 0.0, 1.0}
        assert (X[:, j] == 1).sum() == (X[:, j] == -1).sum()
    G = X.T @ X  # main effects mutually orthogonal
    np.testing.assert_array_equal(G, np.diag(np.diag(G)))
    # the quadratic model is estimable with centre points; without them sum(x_i^2) is the
    # same on every edge run, so the squares are aliased with the intercept
    Q = term_columns(X, [()] + model_terms(k, "quadratic"))
    assert np.linalg.matrix_rank(Q) == Q.shape[1] - (0 if centre else 1)


def test_bbd_size_limits():
    for k in (2, 8):
        with pytest.raises(DesignError, match="3 to 7"):
            box_behnken(unit_factors(k))


def _variance_on_sphere(H, radius, n_dir=12, seed=0):
    k = H.shape[1]
    terms = [()] + model_terms(k, "quadratic")
    M = np.linalg.inv(term_columns(H, terms).T @ term_columns(H, terms))
    u = np.random.default_rng(seed).normal(size=(n_dir, k))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    P = term_columns(radius * u, terms)
    return np.einsum("ij,jk,ik->i", P, M, P)


@pytest.mark.parametrize("k", [4, 7])
def test_bbd_4_and_7_are_rotatable(k):
    H = box_behnken(unit_factors(k), centre=3).coded.to_numpy()
    v = _variance_on_sphere(H, 0.9)
    assert np.ptp(v) < 1e-9 * v.mean()


# ---------------------------------------------------------------- central composite
@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_ccd_counts_alpha_rotatability(k):
    d = central_composite(unit_factors(k), "rotatable", centre=4)
    X = d.coded.to_numpy()
    assert d.n_runs == 2 ** k + 2 * k + 4
    alpha = (2.0 ** k) ** 0.25
    assert np.abs(X).max() == pytest.approx(alpha)
    axial = X[np.count_nonzero(X, axis=1) == 1]
    assert len(axial) == 2 * k
    np.testing.assert_allclose(np.abs(axial).max(axis=1), alpha)
    for r in (0.5, 1.0, 1.3):
        v = _variance_on_sphere(X, r)
        assert np.ptp(v) < 1e-9 * v.mean(), (k, r)
    # the face-centred design (alpha = 1) is not rotatable: the check can fail
    f = central_composite(unit_factors(k), "face", centre=4).coded.to_numpy()
    assert np.abs(f).max() == 1.0
    v = _variance_on_sphere(f, 1.0)
    assert np.ptp(v) > 1e-3 * v.mean()


def test_ccd_natural_axial_points_outside_box():
    fs = unit_factors(2)
    d = central_composite(fs, "rotatable", centre=1)
    nat = d.natural
    a = np.sqrt(2.0)
    assert nat["x0"].max() == pytest.approx(fs[0].centre + a * fs[0].half_range)


# ---------------------------------------------------------------- run order and sheets
def test_randomised_order_is_a_seeded_permutation(tmp_path):
    d = box_behnken(unit_factors(3), centre=3)
    r1, r2, r3 = d.randomised(7), d.randomised(7), d.randomised(8)
    np.testing.assert_array_equal(r1.std_order, r2.std_order)
    assert not np.array_equal(r1.std_order, r3.std_order)
    assert sorted(r1.std_order) == list(range(1, d.n_runs + 1))
    np.testing.assert_array_equal(r1.coded.to_numpy(), d.coded.to_numpy()[r1.std_order - 1])
    path = r1.to_csv(tmp_path / "sheet.csv")
    sheet = pd.read_csv(path, comment="#")
    assert list(sheet.columns) == ["run", "std_order", "x0_coded", "x1_coded", "x2_coded", "x0", "x1", "x2"]
    for f in d.factors:
        np.testing.assert_allclose(sheet[f.name], f.to_natural(sheet[f"{f.name}_coded"]), rtol=1e-9)


# ---------------------------------------------------------------- steepest ascent
def test_steepest_ascent_path_direction_and_steps():
    fs = [Factor("A", 0.0, 10.0), Factor("B", 100.0, 300.0), Factor("E", 0.5, 0.6)]
    b = {"A": 2.0, "B": -1.0, "E": 4.0}
    p = steepest_ascent_path(b, fs, base="A", step_coded=0.5, steps=4, intercept=10.0)
    assert list(p.step) == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(p.A_coded, 0.5 * p.step)
    np.testing.assert_allclose(p.B_coded, -0.25 * p.step)
    np.testing.assert_allclose(p.E_coded, 1.0 * p.step)
    np.testing.assert_allclose(p.A, 5.0 + 2.5 * p.step)  # half range 5
    np.testing.assert_allclose(p.B, 200.0 - 25.0 * p.step)
    dx = p[["A_coded", "B_coded", "E_coded"]].diff().iloc[1].to_numpy()
    g = np.array([2.0, -1.0, 4.0])
    np.testing.assert_allclose(dx / np.linalg.norm(dx), g / np.linalg.norm(g))  # along the gradient
    assert np.all(np.diff(p.predicted) > 0)
    # natural step of the base factor is the same path
    q = steepest_ascent_path(b, fs, base="A", step_natural=2.5, steps=4, intercept=10.0)
    pd.testing.assert_frame_equal(p, q)
    d = steepest_ascent_path(b, fs, step_coded=0.5, steps=3, direction="descent", intercept=10.0)
    assert d.attrs["base"] == "E"  # largest |b|
    np.testing.assert_allclose(d.E_coded, -0.5 * d.step)
    assert np.all(np.diff(d.predicted) < 0)
    t = steepest_ascent_path(b, fs, step_coded=0.5, steps=3, direction="target", target=5.0, intercept=10.0)
    assert t.attrs["direction"] == "descent"
    with pytest.raises(DesignError):
        steepest_ascent_path(b, fs, base="Z", step_coded=0.5)


def test_steepest_ascent_from_a_fit_of_the_study_screening():
    from cosim.calibration.analysis import fit_response_surface, paper_table, read_runs_csv

    fit = fit_response_surface(read_runs_csv(paper_table("pb_runs.csv")), list("ABDE"), "F_R", "linear")
    p = steepest_ascent_path(fit, base="E", step_natural=0.0125, steps=3)
    b = fit.linear_coefficients()
    np.testing.assert_allclose(p.E_coded, 0.5 * p.step)
    np.testing.assert_allclose(p.A_coded, 0.5 * p.step * b["A"] / b["E"])
    np.testing.assert_allclose(p.predicted, fit.predict(p[list("ABDE")]))  # first order: exact
