"""The mill with sub-grid fines (screen_model="fines"): only material finer than the
aperture passes the screen; mass is conserved class by class summed; eta = passed / fed."""
import json
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from model.scenarios.mill import MillSettings, run_mill  # noqa: E402
from model.validation import ParameterError  # noqa: E402

numba.set_num_threads(1)
DURATION = 0.04


def _weak_law(folder):
    """A weak material's fines law (thresholds of 7-40 J/kg), so that a short run makes fines."""
    law = folder / "weak_law.json"
    law.write_text(json.dumps(dict(law=dict(f_mat_kg_J_m=5.0, xWmin_J_m_kg=0.02,
                                            progeny_exponent=1.0, class_ratio=2.0))))
    return law


def _weak_run(out, **kw):
    law = _weak_law(out)
    s = MillSettings(duration_s=DURATION, n_segments=1, output_every_s=0.002,
                     snapshot_times_s=[], fragment_times_s=[DURATION],
                     resolution_correction="none", screen_model="fines",
                     fines_law_file=str(law), **kw)
    with pytest.warns(RuntimeWarning, match="without the compression-test correction"):
        return run_mill(None, s, out)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _weak_run(tmp_path_factory.mktemp("mill_fines"))


@pytest.fixture(scope="module")
def run_removing(tmp_path_factory):
    return _weak_run(tmp_path_factory.mktemp("mill_fines_remove"), fines_floor_action="remove")


def _ledger_balance(m):
    led = m.fines_ledger()
    fed = led["fed_kg"].sum()
    return led, fed, led["chamber_kg"].sum() + led["retained_kg"].sum() + led["passed_kg"].sum()


def test_elements_below_the_floor_hand_their_material_on(run, run_removing):
    """merge (the default): an element leaving below the mass floor gives its material to its
    nearest neighbours with room, so nothing is stranded; remove (the former rule): it is
    retained and never passes. Both conserve mass; no element ever exceeds its fed mass."""
    m = run.mill
    led, fed, total = _ledger_balance(m)
    assert m.fines_removed > 10                      # the floor is reached in this run
    merged = sum(b.get("merged_kg", 0.0) for b in m.kinetics_bins)
    assert merged > 0.01 * fed
    assert total == pytest.approx(fed, rel=1e-12)
    act = m.sim.active.astype(bool)
    assert np.all(m.sim.mass[act] <= m.mass_fed[act] * (1 + 1e-12))
    r = run_removing.mill
    led_r, fed_r, total_r = _ledger_balance(r)
    assert r.fines_removed > 10 and led_r["retained_kg"].sum() > 0.01 * fed_r
    # merging strands only what found no room at the time (the rule itself: the next test)
    assert led["retained_kg"].sum() < led_r["retained_kg"].sum()
    assert sum(b.get("merged_kg", 0.0) for b in r.kinetics_bins) == 0.0
    assert total_r == pytest.approx(fed_r, rel=1e-12)
    with pytest.raises(ParameterError, match="fines_floor_action"):
        from model.scenarios.mill import HammerMill
        HammerMill(None, MillSettings(screen_model="fines", fines_floor_action="drop"))


def test_a_donor_fills_the_nearest_room_and_keeps_only_what_finds_none(run):
    """The merge rule on the run's hold-up: a donor's material goes to the nearest elements
    with room, each filled up to its fed mass, with the donor's class fractions and momentum;
    while the hold-up has room nothing is kept, and what exceeds all of it is returned
    (retained). The run's state is restored afterwards."""
    m = run.mill
    sim = m.sim
    saved = {k: getattr(sim, k).copy() for k in ("mass", "vel", "inertia")}
    frac = m.fines_frac.copy()
    try:
        cand = np.flatnonzero(sim.active.astype(bool) & m._fed_elements())
        cand = cand[m._entered_chamber(cand)]
        room = m.mass_fed[cand] - sim.mass[cand]
        has = room > 1e-15 * m.mass_fed[cand]
        assert has.sum() >= 3                            # the run left room in the hold-up
        donor = int(np.flatnonzero(~sim.active.astype(bool) & m._fed_elements())[0])
        v = np.array([[3.0, -2.0, 1.0]])
        # half the hold-up's room: all of it placed, nearest first
        half = 0.5 * room[has].sum()
        left = m._merge_into_neighbours(np.array([donor]), np.array([half]), v)
        assert left[0] == 0.0
        gained = sim.mass[cand] - saved["mass"][cand]
        assert gained.sum() == pytest.approx(half, rel=1e-12)
        assert np.all(sim.mass[cand] <= m.mass_fed[cand] * (1 + 1e-12))
        d = ((sim.pos[cand] - sim.pos[donor]) ** 2).sum(axis=1)
        full = has & (gained >= room * (1 - 1e-9))
        got = gained > 0
        assert full.any() and (has & ~got).any()
        assert d[full].max() <= d[has & ~got].min()      # nearer receivers filled first
        r = int(cand[np.argmax(gained)])
        w = gained.max() / sim.mass[r]
        np.testing.assert_allclose(sim.vel[r], (1 - w) * saved["vel"][r] + w * v[0], rtol=1e-12)
        np.testing.assert_allclose(m.fines_frac[r], (1 - w) * frac[r] + w * frac[donor], rtol=1e-12)
        # more than all the room that is left: every element full, the excess returned
        rest = room[has].sum() - half
        left = m._merge_into_neighbours(np.array([donor]), np.array([rest + 1e-6]), v)
        assert left[0] == pytest.approx(1e-6, rel=1e-6)
        np.testing.assert_allclose(sim.mass[cand], m.mass_fed[cand], rtol=1e-12)
    finally:
        for k, a in saved.items():
            getattr(sim, k)[:] = a
        m.fines_frac[:] = frac


def test_fines_pass_the_screen_and_eta_is_the_passed_share_of_the_batch(run):
    s = run.series
    m = run.mill
    assert m.fines_impacts > 1000
    assert s["eta"][-1] > 0.0
    assert np.all(np.diff(s["eta"]) >= 0)
    batch = m.seg_mass.sum()
    assert s["eta"][-1] == pytest.approx(m.passed_kg.sum() / batch, rel=1e-12)
    assert s["fines_passed_kg"][-1] == pytest.approx(m.passed_kg.sum(), rel=1e-12)
    # no element passes whole: a 3 mm element cannot pass a 0.5 mm aperture
    assert s["n_discharged_elements"][-1] == 0
    assert np.all(np.isfinite(s["eta_fragments"]))
    assert np.all(np.diff(s["eta_fragments"]) >= 0)  # on fed masses: never decreases


def test_mass_is_conserved_class_by_class_summed(run):
    m = run.mill
    led = m.fines_ledger()
    fed = led["fed_kg"].sum()
    assert fed == pytest.approx(m.seg_mass.sum(), rel=1e-12)
    total = led["chamber_kg"].sum() + led["retained_kg"].sum() + led["passed_kg"].sum()
    assert total == pytest.approx(fed, rel=1e-12)
    # only the finest class passes; fractions stay fractions
    assert np.all(led["passed_kg"][:-1] == 0.0)
    act = m.sim.active.astype(bool)
    np.testing.assert_allclose(m.fines_frac[act].sum(axis=1), 1.0, atol=1e-12)
    assert np.all(m.fines_frac >= -1e-15)
    # an element in the simulation keeps at least the floor of its fed mass
    assert np.all(m.sim.mass[act] >= m.settings.fines_mass_floor * m.mass_fed[act] * (1 - 1e-12))


def test_fines_mode_runs_long_engine_calls(run):
    from model.engine import core
    m = run.mill
    assert m.engine_screen and m.sim.capture_zone[14] == core.CAPTURE_MARK
    assert m.sim.step > 100 * m.sim.engine_calls       # not the ~10-step chunks of a check


def test_the_engine_marks_the_screen_visitors_and_their_fines_pass(tmp_path):
    """The engine's capture zone marks every element at the screen at each step (bonded or
    not) and at the end of the call the finest class of each visitor passes; an element
    away from the screen keeps its fines."""
    from model.scenarios.mill import HammerMill
    with pytest.warns(RuntimeWarning, match="without the compression-test correction"):
        m = HammerMill(None, MillSettings(n_segments=1, resolution_correction="none",
                                          screen_model="fines"))
    sim = m.sim
    m.advance(m.due[0] + 5 * m.dt)                     # the segment is in the chute
    K = m.fines.classes.n
    act = np.flatnonzero(sim.active)
    i, k = act[0], act[-1]
    for e in (i, k):
        sim.bond_intact[m.adj_bond[np.arange(m.adj_start[e], m.adj_start[e + 1])]] = 0
        m.fines_frac[e] = 0.0
        m.fines_frac[e, [0, K - 1]] = 0.5
    mi, mk = sim.mass[i], sim.mass[k]
    sim.pos[i] = [0.0, 0.0, -(m.parts.chamber_radius_m - sim.radius[i] * 1.1)]  # at the screen
    sim.pos[k] = [m.parts.chamber_radius_m - sim.radius[k] * 1.1, 0.0, 0.0]     # at the side
    sim.vel[[i, k]] = 0.0
    m.advance(sim.time_s + 3 * m.dt)
    assert sim.active[i] and sim.mass[i] == pytest.approx(0.5 * mi, rel=1e-12)
    assert m.fines_frac[i, K - 1] == 0.0 and m.fines_frac[i, 0] == pytest.approx(1.0)
    assert m.passed_kg[K - 1] == pytest.approx(0.5 * mi, rel=1e-12)
    assert sim.active[k] and sim.mass[k] == mk and m.fines_frac[k, K - 1] == 0.5
    led = m.fines_ledger()
    assert led["chamber_kg"].sum() + led["passed_kg"].sum() == pytest.approx(
        led["fed_kg"].sum(), rel=1e-12)


def test_fines_made_after_an_elements_visit_to_the_screen_wait_for_its_next_visit(tmp_path):
    """Within one engine call the impacts and screen visits are taken in time order per
    element: fines made by an impact before the element's last step at the screen pass at
    the call's end; fines made after it (the element had left the screen) stay. The call's
    records are the engine's own: its impact log and the marking zone's steps."""
    from model.scenarios.mill import HammerMill
    law = _weak_law(tmp_path)
    with pytest.warns(RuntimeWarning, match="without the compression-test correction"):
        m = HammerMill(None, MillSettings(n_segments=1, resolution_correction="none",
                                          screen_model="fines", fines_law_file=str(law)))
    sim = m.sim
    m.advance(m.due[0] + 5 * m.dt)
    K = m.fines.classes.n
    act = np.flatnonzero(sim.active)
    i, k = act[0], act[-1]              # i: hit after its visit; k: hit before its visit
    m.fines_frac[[i, k]] = 0.0
    m.fines_frac[[i, k], 0] = 1.0
    mi, mk = sim.mass[i], sim.mass[k]
    s0 = sim.step
    sim._captured_taken = s0 - 10
    sim.captured_step[:] = -1
    sim.captured_step[i], sim.captured_step[k] = s0 - 5, s0 - 1
    wall = -1                            # partner -1 - 0: the first wall (not a bonded pair)
    i3 = np.array([[s0 - 3, k, wall], [s0 - 2, i, wall]], np.int64)
    f2 = np.array([[40.0, 800.0], [40.0, 800.0]])
    sim._impacts_pending = [(i3, f2, np.zeros(2))]
    m._fines_step()
    assert m.fines_frac[i, K - 1] > 0.01 and sim.mass[i] == mi        # made after: stays
    assert m.fines_frac[k, K - 1] == 0.0 and sim.mass[k] < 0.99 * mk    # made before: passed
    assert m.passed_kg[K - 1] == pytest.approx(mk - sim.mass[k], rel=1e-12)
    led = m.fines_ledger()
    assert led["chamber_kg"].sum() + led["passed_kg"].sum() == pytest.approx(
        led["fed_kg"].sum(), rel=1e-12)


def test_a_stronger_root_makes_fewer_fines_at_the_same_speed(tmp_path):
    """The same batch and packing at the same speed, a law (weak enough not to saturate in
    25 ms) recorded as fitted with the calibrated root's bonds: a root whose bond strengths
    are 1.5x (each bond holds 2.25x the energy at failure) gets f_mat / 2.25 and grinds
    clearly less material out of the element class."""
    from model.parameters import load_root_model
    root = load_root_model()
    b = root.bond
    law = tmp_path / "weak_law_fitted.json"
    law.write_text(json.dumps(dict(
        law=dict(f_mat_kg_J_m=0.1, xWmin_J_m_kg=0.02, progeny_exponent=1.0, class_ratio=2.0),
        meta=dict(root_bond=dict(b)))))
    strong = root.with_bond(critical_normal_stress_Pa=1.5 * b["critical_normal_stress_Pa"],
                            critical_shear_stress_Pa=1.5 * b["critical_shear_stress_Pa"])
    made = []
    for i, r in enumerate((root, strong)):
        s = MillSettings(duration_s=0.025, n_segments=1, output_every_s=0.005,
                         snapshot_times_s=[], fragment_times_s=[],
                         resolution_correction="none", screen_model="fines",
                         fines_law_file=str(law))
        with pytest.warns(RuntimeWarning, match="without the compression-test correction"):
            res = run_mill(r, s, tmp_path / f"root{i}")
        m = res.mill
        led = m.fines_ledger()
        made.append(led["fed_kg"].sum() - led["chamber_kg"][0] - led["retained_kg"][0])
        assert m.fines.law.f_mat_kg_J_m == pytest.approx(0.1 / (1.0 if i == 0 else 2.25))
    assert made[0] > 0.0
    assert made[1] < 0.8 * made[0], made


def test_the_screen_model_is_checked():
    with pytest.raises(ParameterError, match="screen_model"):
        from model.scenarios.mill import HammerMill
        HammerMill(None, MillSettings(screen_model="sieve"))


def test_kinetics_bins_account_for_every_impact_breakage_and_pass(run):
    """The bins of the breakage kinetics (the reduced model's calibration) add up to the
    run's own totals, and class by class: fed - broken out + broken in = chamber + retained
    (+ passed for the finest), to round-off."""
    from model.scenarios.mill.kinetics import kinetics_from_bins, rates
    m = run.mill
    tot = kinetics_from_bins(m.kinetics_bins, 0.0)
    assert tot["impacts"] == m.fines_impacts
    assert tot["passed_kg"] == pytest.approx(m.passed_kg.sum(), rel=1e-12)
    # time counts from when material is inside the ring (the segment falls down the chute first)
    assert 0.25 * DURATION < tot["duration_s"] <= DURATION + 1e-12
    led = m.fines_ledger()
    br = tot["broken_kg"]
    balance = led["fed_kg"] - br + m.fines.b @ br
    end = led["chamber_kg"] + led["retained_kg"] + led["passed_kg"]
    np.testing.assert_allclose(balance, end, rtol=0, atol=1e-12 * led["fed_kg"].sum())
    r = rates(tot)
    S = r["selection_per_s"]
    assert np.all(S[:-1] > 0) and S[-1] == 0.0
    # larger pieces break more easily per impact (the law's size-dependent threshold)
    assert np.all(np.diff(S[:-1]) < 0)
    assert r["screen_rate_per_s"] > 0 and r["specific_power_W_kg"] > 0
    # the impact energy (sum of m W over the impacts) bounds what the law can select:
    # 1 - exp(-f x (W - W_min)) <= f x W, so selection_k <= f x_k * impact energy
    assert r["impact_power_W_kg"] > 0
    assert np.all(tot["selection_kg"] <= m.fines.f_x * tot["impact_energy_J"] * (1 + 1e-12))


def test_the_reduced_model_from_the_runs_kinetics_follows_the_dem(run):
    """The batch grinding equation with the rates of this run's second half, started from
    its state at the half, gives the mass through the screen at the end within 20 % of the
    DEM's (the check of the first-order form on a short horizon; python -m
    cosim.studies.mill_horizon --check compares over a second)."""
    from model.scenarios.mill.kinetics import (batch_grinding_from_rates, kinetics_from_bins,
                                               rates, record_from_result)
    from model.scenarios.mill.population_balance import predict_eta, state_from_record
    rec = record_from_result(run)
    t_a = 0.5 * DURATION
    r = rates(kinetics_from_bins(rec["bins"], t_a))
    rpm = rec["rotor_speed_rpm"]
    model = batch_grinding_from_rates(rec["classes"], rec["progeny"], [(rpm, r)])
    x, fed = state_from_record(model, rec, t_a)
    eta_a = x[model.n_classes] / fed
    eta_end = predict_eta(model, x, t_a, [DURATION], rpm, fed)[0]
    dem_end = run.series["eta"][-1]
    assert dem_end > 1.5 * eta_a                    # the half is not already done
    assert eta_end - eta_a == pytest.approx(dem_end - eta_a, rel=0.2)
