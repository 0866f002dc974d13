"""The reduced-order mill (batch grinding equation): exact against an ODE integrator, mass
conserved, physically ordered, fast; its rates read from the DEM's kinetics bins."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from model.laws.fines import FinesLaw, progeny_matrix, size_classes
from model.scenarios.mill.population_balance import BatchGrinding, ReducedMill, batch_curve
from model.scenarios.mill.fines import broken_from_change
from model.validation import ParameterError


def toy(S=(20.0, 8.0, 4.0), D=30.0, c=3.0e4):
    cl = size_classes(3e-3, 0.5e-3, 2.0)
    K = cl.n
    b = progeny_matrix(cl, 1.0)
    S = np.array(list(S)[:K - 1] + [0.0])
    return BatchGrinding(tuple(cl.names()), b, np.array([0.0, 1500.0, 3000.0]),
                         np.vstack([np.zeros(K), 0.4 * S, S]), np.array([0.0, 0.4 * D, D]),
                         np.array([0.0, 0.5 * c, c]))


def grinding_rhs(m, S, D, c, feed, x):
    """The batch grinding equation's right-hand side, written out (the reference)."""
    K = m.n_classes
    dx = np.zeros(K + 2)
    for k in range(K - 1):
        dx[k] -= S[k] * x[k]
        for j in range(k + 1, K):
            dx[j] += m.progeny[j, k] * S[k] * x[k]
    dx[K - 1] -= D * x[K - 1]
    dx[K] = D * x[K - 1]
    dx[0] += feed
    dx[K + 1] = c * x[:K].sum()
    return dx


def test_exact_step_matches_an_ode_integration_and_conserves_mass():
    m = toy()
    K = m.n_classes
    S, D, c = m.rates(2200.0)
    feed = 0.01

    def rhs(t, x):
        return grinding_rhs(m, S, D, c, feed, x)

    x0 = np.zeros(K + 2)
    x0[0] = 0.02
    ref = solve_ivp(rhs, (0, 0.7), x0, rtol=1e-11, atol=1e-14).y[:, -1]
    got = m.advance(x0, 0.7, 2200.0, feed)
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-12)
    # mass: what is in the chamber and what passed = the initial mass + the feed
    assert got[:K + 1].sum() == pytest.approx(0.02 + feed * 0.7, rel=1e-12)


def test_rates_interpolate_in_speed_and_refuse_speeds_outside_the_table():
    m = toy()
    S, D, c = m.rates(750.0)
    np.testing.assert_allclose(S, 0.5 * m.selection_per_s[1])
    assert D == pytest.approx(6.0) and c == pytest.approx(7.5e3)
    assert m.rates(0.0)[1] == 0.0
    with pytest.raises(ParameterError, match=r"rotor_speed_rpm .*\[0, 3000\]"):
        m.rates(3100.0)


def test_batch_eta_rises_to_one_faster_at_higher_speed_and_mass_is_conserved():
    m = toy()
    t = np.linspace(0, 30, 61)
    lo, hi = batch_curve(m, 0.0263, t, 1500.0), batch_curve(m, 0.0263, t, 3000.0)
    for rows in (lo, hi):
        eta = np.array([r["eta"] for r in rows])
        assert np.all(np.diff(eta) >= -1e-15) and eta[0] == 0.0
        for r in rows:
            assert r["chamber_mass_kg"] + r["eta"] * 0.0263 == pytest.approx(0.0263, rel=1e-10)
    assert all(h["eta"] >= l["eta"] for h, l in zip(hi[1:], lo[1:]))
    assert hi[-1]["eta"] > 0.999


def test_thirty_seconds_of_the_reduced_mill_in_co_simulation_steps():
    """(Its speed is measured by make bench, case mill_reduced.)"""
    m = toy()
    rm = ReducedMill(m, 0.00526, 100, 3000.0)
    rm.set_inputs(rotor_speed_rpm=2840.0, feed_rate_kg_s=0.002)
    for k in range(1, 301):                       # 0.1 s communication steps
        row = rm.step_to(0.1 * k)
    assert row["time_s"] == pytest.approx(30.0)
    # whole segments of 5.26 g, released when the credit reaches half of one: 11 by 30 s
    assert row["fed_mass_kg"] == pytest.approx(11 * 0.00526, rel=1e-12)
    assert row["n_fed_segments"] == 11
    assert row["discharged_mass_kg"] + row["chamber_mass_kg"] == pytest.approx(11 * 0.00526, rel=1e-10)
    assert 0 < row["eta"] < 1
    assert row["power_W"] > 0


def test_reduced_mill_pool_state_and_bad_input():
    m = toy()
    rm = ReducedMill(m, 0.005, 2, 3000.0)
    rm.set_inputs(rotor_speed_rpm=2840.0, feed_rate_kg_s=0.01)
    # segments enter when the credit reaches half of one: at 0.25 and 0.75 s
    assert rm.step_to(0.24)["fed_mass_kg"] == 0.0
    assert rm.step_to(0.26)["fed_mass_kg"] == pytest.approx(0.005)
    rm.step_to(0.5)
    s = rm.get_state()
    a = rm.step_to(2.0)
    # the pool is used up once the feed asks for more than it holds (as the DEM's)
    assert rm.pool_exhausted_s == pytest.approx(1.0) and a["fed_mass_kg"] == pytest.approx(0.01)
    rm.restore(s)
    b = rm.step_to(2.0)
    assert a == b
    with pytest.raises(ParameterError, match="rotor_speed_rpm"):
        rm.set_inputs(rotor_speed_rpm=3500.0)
    with pytest.raises(ParameterError, match="max_rotor_speed_rpm"):
        ReducedMill(m, 0.005, 2, 4000.0)
    with pytest.raises(ParameterError, match="feed = 'hopper'; allowed: segments, continuous"):
        ReducedMill(m, 0.005, 2, 3000.0, feed="hopper")
    # the continuous feed: the rate itself, the pool as a mass
    rc = ReducedMill(m, 0.005, 2, 3000.0, feed="continuous")
    rc.set_inputs(rotor_speed_rpm=2840.0, feed_rate_kg_s=0.01)
    assert rc.step_to(0.5)["fed_mass_kg"] == pytest.approx(0.005)
    assert rc.step_to(2.0)["fed_mass_kg"] == pytest.approx(0.01) and rc.pool_exhausted_s == pytest.approx(1.0)


def test_broken_mass_is_recovered_from_the_change_of_the_class_masses():
    cl = size_classes(3e-3, 0.5e-3, 2.0)
    b = progeny_matrix(cl, 1.3)
    broken = np.array([0.3, 0.1, 0.05, 0.0])[:cl.n]
    change = -broken + b @ broken
    np.testing.assert_allclose(broken_from_change(change, b), broken, atol=1e-15)


def test_a_table_with_wrong_shapes_or_progeny_is_refused():
    d = toy().to_dict()
    d["speeds_rpm"] = [100.0, 1500.0, 3000.0]
    with pytest.raises(ParameterError, match="start at 0"):
        BatchGrinding.from_dict(d)
    d = toy().to_dict()
    d["progeny"][1][0] += 0.1
    with pytest.raises(ParameterError, match="sum to 1"):
        BatchGrinding.from_dict(d)


def test_the_mass_a_dem_run_fed_the_chamber_is_on_the_hold_ups_time_base_and_never_above_the_batch():
    """arrivals_from_record: the hold-up is a mean over each kinetics bin, so the mass passed
    (and taken out) counts on the same base, half of a bin's own in it; and a burst of
    passage (an element passes all its fines at once) cannot make more than the batch."""
    from model.scenarios.mill.population_balance import arrivals_from_record
    bin_ = lambda t0, hold, passed: dict(t0_s=t0, duration_s=1e-3,  # noqa: E731
                                         class_kg_s=[hold * 1e-3, 0.0], passed_kg=passed,
                                         removed_kg=0.0)
    rec = dict(fed_mass_kg=1.0, bins=[bin_(0.0, 0.5, 0.0), bin_(1e-3, 0.8, 0.1),
                                      bin_(2e-3, 0.9, 0.4), bin_(3e-3, 0.5, 0.1)])
    t, e = arrivals_from_record(rec)
    np.testing.assert_allclose(t, [1e-3, 2e-3, 3e-3, 4e-3])
    # 0.5; 0.8 + 0.05; 0.9 + 0.1 + 0.2 = 1.2 -> the batch; then never less
    np.testing.assert_allclose(e, [0.5, 0.85, 1.0, 1.0], rtol=1e-12)


def toy_hold_up(m=None):
    """The toy with rates that rise as the hold-up falls (x2 between 20 g and 1 g) and a
    specific power that rises with the coarse share (x3 from none to all)."""
    from model.scenarios.mill.population_balance import HoldUpTable
    m = m or toy()
    nodes = np.array([1e-3, 5e-3, 2e-2])
    f = np.array([2.0, 1.4, 1.0])
    S = m.selection_per_s[:, None, :] * f[None, :, None]
    D = m.screen_rate_per_s[:, None] * f[None, :]
    shares = np.array([0.0, 0.5, 1.0])
    c = m.specific_power_W_kg[:, None] * np.array([1.0, 1.5, 3.0])[None, :]
    meas = np.ones((3, 3), bool)
    meas[0] = False
    return BatchGrinding(m.class_names, m.progeny, m.speeds_rpm, m.selection_per_s,
                         m.screen_rate_per_s, m.specific_power_W_kg, {},
                         HoldUpTable(nodes, S, D, meas, shares, c, meas.copy()))


def test_hold_up_rates_interpolate_in_log_hold_up_and_stay_at_the_end_nodes():
    m = toy_hold_up()
    S20, D20, c20 = m.rates(3000.0, 2e-2)
    np.testing.assert_allclose(S20, m.selection_per_s[2])
    S1, D1, _ = m.rates(3000.0, 1e-3)
    np.testing.assert_allclose(S1, 2.0 * m.selection_per_s[2])
    # halfway in log between 1 and 5 g: the factor 1.7; beyond the nodes: the end values
    assert m.rates(3000.0, np.sqrt(5e-6))[1] == pytest.approx(1.7 * D20)
    assert m.rates(3000.0, 1e-5)[1] == pytest.approx(D1)
    assert m.rates(3000.0, 0.5)[1] == pytest.approx(D20)
    # speed: linear between the rows, nothing at rest; without a hold-up the pooled rates
    assert m.rates(2250.0, 2e-2)[1] == pytest.approx(0.5 * (0.4 + 1.0) * D20)
    assert m.rates(0.0, 3e-3)[1] == 0.0
    assert m.rates(3000.0)[1] == pytest.approx(m.screen_rate_per_s[2])
    # the specific power follows the coarse share (linear between its nodes), not the hold-up
    c0 = m.specific_power_W_kg[2]
    assert m.rates(3000.0, 2e-2, 0.25)[2] == pytest.approx(1.25 * c0)
    assert m.rates(3000.0, 1e-3, 0.25)[2] == pytest.approx(1.25 * c0)
    assert m.rates(3000.0, 1e-3, 1.0)[2] == pytest.approx(3.0 * c0)
    assert m.rates(3000.0, 1e-3)[2] == pytest.approx(c0)              # no share: pooled c


def test_hold_up_dependent_step_follows_an_ode_integration_and_conserves_mass():
    """The sub-steps (rates at each one's midpoint hold-up) against a tight ODE integration of
    the non-linear system, with feed and without; mass to round-off."""
    m = toy_hold_up()
    K = m.n_classes

    def rhs(feed):
        def f(t, x):
            M = max(x[:K].sum(), 0.0)
            return grinding_rhs(m, *m.rates(2600.0, M, x[0] / M if M > 0 else 0.0), feed, x)
        return f

    for feed, T in ((0.0, 1.5), (0.02, 0.6)):
        x0 = np.zeros(K + 2)
        x0[0] = 0.0263
        ref = solve_ivp(rhs(feed), (0, T), x0, rtol=1e-10, atol=1e-14, method="DOP853").y[:, -1]
        got = m.advance(x0, T, 2600.0, feed)
        np.testing.assert_allclose(got[K], ref[K], rtol=2e-3)          # passed
        np.testing.assert_allclose(got[:K], ref[:K], rtol=5e-3, atol=2e-6 * 0.0263)
        np.testing.assert_allclose(got[K + 1], ref[K + 1], rtol=2e-3)  # work
        assert got[:K + 1].sum() == pytest.approx(0.0263 + feed * T, rel=1e-12)
        # the same time in many short calls (a co-simulation) gives the same state
        x = x0
        for _ in range(60):
            x = m.advance(x, T / 60, 2600.0, feed)
        np.testing.assert_allclose(x[:K + 1], got[:K + 1], rtol=2e-3, atol=1e-9)
    # the hold-up dependence matters here: the pooled (20 g) rates pass less
    pooled = BatchGrinding(m.class_names, m.progeny, m.speeds_rpm, m.selection_per_s,
                           m.screen_rate_per_s, m.specific_power_W_kg)
    x0 = np.zeros(K + 2)
    x0[0] = 0.0263
    assert m.advance(x0, 0.5, 2600.0)[K] > 1.05 * pooled.advance(x0, 0.5, 2600.0)[K]


def test_a_hold_up_table_round_trips_and_a_wrong_one_is_refused():
    m = toy_hold_up()
    d = m.to_dict()
    m2 = BatchGrinding.from_dict(d)
    np.testing.assert_array_equal(m2.hold_up.selection_per_s, m.hold_up.selection_per_s)
    assert m2.rates(2000.0, 4e-3)[2] == m.rates(2000.0, 4e-3)[2]
    bad = m.to_dict()
    bad["hold_up_table"]["hold_up_kg"] = [1e-3, 5e-3]
    with pytest.raises(ParameterError, match="hold_up_table"):
        BatchGrinding.from_dict(bad)
    bad = m.to_dict()
    bad["hold_up_table"]["hold_up_kg"] = [1e-3, 5e-3, 4e-3]
    with pytest.raises(ParameterError, match="increase"):
        BatchGrinding.from_dict(bad)


def test_thirty_seconds_of_the_committed_reduced_mill_in_short_steps():
    """The committed calibration (hold-up dependent) through ReducedMill: 30 s of feed and
    grinding in 0.1 s steps, mass balanced, eta rising. (Speed: make bench, mill_reduced.)"""
    from model.scenarios.mill.population_balance import load_reduced
    m = load_reduced()
    assert m.hold_up is not None
    rm = ReducedMill(m, 0.00526, 100, 2840.0)
    rm.set_inputs(rotor_speed_rpm=2840.0, feed_rate_kg_s=0.005)
    etas = []
    for k in range(1, 301):
        row = rm.step_to(0.1 * k)
        etas.append(row["eta"])
    assert abs(row["fed_mass_kg"] - 0.15) <= 0.5 * 0.00526 + 1e-12
    assert row["discharged_mass_kg"] + row["chamber_mass_kg"] == pytest.approx(row["fed_mass_kg"], rel=1e-10)
    assert 0.9 < row["eta"] < 1 and row["power_W"] > 0
    assert etas[-1] > etas[10]
    # its state (the FMU's get/set FMU state) round-trips with the table's caches in it
    s = rm.get_state()
    a = rm.step_to(31.0)
    rm.restore(s)
    assert rm.step_to(31.0) == a
