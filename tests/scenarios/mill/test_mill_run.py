"""A short batch run of the hammer mill (its default screen model, the sub-grid fines): mass
conservation at every output time, eta never decreasing, power = torque x angular speed, the
energy against the engine's wall-work ledger, outputs (CSV with units, size distributions,
VTK); and the fragment screen model's powder rule on a short run of its own."""
import csv
import math
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from model.scenarios.mill import MillSettings, run_mill, SERIES_COLUMNS  # noqa: E402

numba.set_num_threads(1)
DURATION = 0.06  # the first segment reaches the hammers at ~0.011 s, the second is released
# when the first has been drawn into the chamber (0.050 s with these settings)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mill")
    s = MillSettings(duration_s=DURATION, n_segments=2, batch_interval_s=0.001,
                     output_every_s=0.001, track_energy=True, snapshot_times_s=[0.0, DURATION],
                     fragment_times_s=[DURATION], resolution_correction="none")
    with pytest.warns(RuntimeWarning, match="without the compression-test correction"):
        res = run_mill(None, s, out)
    return res, out


@pytest.fixture(scope="module")
def run_fragments():
    """The fragment screen model (fragments of one element pass whole): one segment, 20 ms."""
    s = MillSettings(duration_s=0.02, n_segments=1, screen_model="fragments",
                     snapshot_times_s=[], fragment_times_s=[], resolution_correction="none")
    with pytest.warns(RuntimeWarning, match="without the compression-test correction"):
        res = run_mill(None, s)
    return res, None


def test_the_default_screen_model_is_the_mass_through_the_screen(run):
    res, _ = run
    assert res.mill.settings.screen_model == "fines"
    s = res.series
    np.testing.assert_allclose(s["eta"], s["fines_passed_kg"] / np.maximum(s["fed_mass_kg"], 1e-300),
                               rtol=1e-12, atol=0)
    assert s["eta"][-1] > 0 and s["eta_fragments"][-1] > s["eta"][-1]


def test_mass_conservation_at_every_output_time(run):
    res, _ = run
    s = res.series
    # element counts: exact
    assert np.array_equal(s["n_fed_elements"], s["n_chamber_elements"] + s["n_discharged_elements"])
    # masses: fed = chamber + discharged to rounding (sums of different subsets)
    np.testing.assert_allclose(s["fed_mass_kg"], s["chamber_mass_kg"] + s["discharged_mass_kg"],
                               rtol=1e-12, atol=1e-18)
    assert np.all(s["n_escaped_elements"] == 0)
    assert s["fed_mass_kg"][-1] == pytest.approx(2 * res.summary["segment_mass_kg"], rel=1e-12)
    # the fed mass is the segments' mass at the bulk density: 912 kg/m^3 x pi 7^2 x 37.5 mm^3
    assert res.summary["segment_mass_kg"] == pytest.approx(912 * math.pi * 7e-3 ** 2 * 37.5e-3,
                                                           rel=0.03)
    assert res.summary["n_segments_fed"] == 2
    # one at a time: the second (due 1 ms after the first) waits until the first is drawn
    # into the chamber (it reaches the hammers only ~11 ms after its release)
    t0, t1 = res.summary["feed_times_s"]
    assert t1 - t0 > 0.011


def test_eta_never_decreases_and_bonds_only_break(run):
    s = run[0].series
    assert np.all(np.diff(s["eta"]) >= 0)
    assert np.all(np.diff(s["eta_discharged"]) >= 0)
    assert np.all(np.diff(s["intact_bond_fraction"]) <= 1e-15)
    assert np.all((s["eta"] >= 0) & (s["eta"] <= 1))
    assert np.all(np.diff(s["stage"]) >= 0)


def test_power_is_torque_times_speed_and_energy_matches_ledger(run):
    res, _ = run
    s = res.series
    omega = s["rotor_speed_rpm"] * 2 * math.pi / 60
    np.testing.assert_allclose(s["power_W"][1:], s["torque_Nm"][1:] * omega[1:], rtol=1e-9,
                               atol=1e-9)
    # cumulative energy = integral of the interval powers
    dt = np.diff(s["time_s"])
    np.testing.assert_allclose(np.cumsum(s["power_W"][1:] * dt), s["energy_J"][1:], rtol=1e-9,
                               atol=1e-12)
    # the rotor is the only moving wall: its energy is the engine's wall-work ledger
    led = res.mill.sim.energy_ledger()
    assert s["energy_J"][-1] == pytest.approx(led["wall_work_J"], rel=1e-9)
    assert s["energy_J"][-1] > 0  # the hammers struck the segments
    assert s["power_W"].max() > 0


def test_the_shaft_energy_split_accounts_for_the_work(run):
    """With the energy ledger on, the summary says where the work went: every sink >= 0, the
    dissipation dominant in a mill, and what left with the material is the small remainder.
    That remainder also holds the ledger's integration error (impacts at the tips' speed last
    a few steps): measured -0.2 % to -1.3 % of the work over 0.02 s, before material leaves, at
    time-step shares 0.15, 0.3 and 0.375 (seed 0), so it may be negative by up to 2 %."""
    res, out = run
    sp = res.summary["shaft_energy_split"]
    W = sp["work_on_material_J"]
    assert W == pytest.approx(res.series["energy_J"][-1], rel=0.01)   # + gravity's small work
    for k in ("contact_damping_J", "friction_J", "rolling_friction_J", "bond_breakage_J",
              "kinetic_in_chamber_J", "elastic_in_chamber_J"):
        assert sp[k] >= 0.0, k
    assert sp["contact_damping_J"] > 0 and sp["friction_J"] > 0 and sp["bond_breakage_J"] > 0
    assert sp["local_damping_J"] == 0.0          # the mill runs without local damping
    assert -0.02 * W < sp["left_with_material_J"] < 0.1 * W
    assert sum(sp["shares"].values()) == pytest.approx(1.0, rel=1e-12)
    assert "shaft_energy_split" in (out / "summary.json").read_text()


def test_command_line_energy_ledger_and_correction(capsys, tmp_path):
    """--energy-ledger reports the shaft energy split; --resolution-correction reaches the
    settings (none: a warning that the bonds are not corrected)."""
    import json
    from model.scenarios.mill.run import main as mill_main
    with pytest.warns(RuntimeWarning, match="without the compression-test correction"):
        rc = mill_main(["--duration", "0.004", "--output-every", "0.002", "--segments", "1", "--energy-ledger",
                      "--resolution-correction", "none", "--snapshots", "", "--no-plots",
                      "--out", str(tmp_path)])
    assert rc == 0
    summ = json.loads((tmp_path / "summary.json").read_text())
    assert summ["settings"]["resolution_correction"] == "none"
    assert summ["settings"]["track_energy"] is True
    sp = summ["shaft_energy_split"]
    assert set(sp["shares"]) >= {"contact_damping_J", "friction_J", "left_with_material_J"}
    assert "work on the material" in capsys.readouterr().out


def test_outputs_written(run):
    res, out = run
    with open(out / "mill_timeseries.csv") as f:
        head = next(csv.reader(f))
    assert tuple(head) == SERIES_COLUMNS
    for col in ("time_s", "eta", "fed_mass_kg", "chamber_mass_kg", "discharged_mass_kg",
                "torque_Nm", "power_W", "specific_energy_kWh_t", "intact_bond_fraction",
                "n_fragments", "largest_fragment_mass_kg", "mean_speed_m_s"):
        assert col in head
    frag = list(csv.DictReader(open(out / f"fragments_t{DURATION:.4f}s.csv")))
    m = sum(float(r["mass_kg"]) for r in frag)
    # every kg fed: passed, finer than an element inside the elements, element fragments
    assert m == pytest.approx(res.series["fed_mass_kg"][-1], rel=1e-9)
    assert float(frag[-1]["cumulative_mass_fraction"]) == pytest.approx(1.0)
    parts = [r["part"] for r in frag]
    assert parts[0] == "passed" and parts[-1] == "fragments" and "sub-grid" in parts
    assert float(frag[0]["mass_kg"]) == pytest.approx(res.series["fines_passed_kg"][-1], rel=1e-12)
    lo = [float(r["d_eq_min_mm"]) for r in frag]
    assert lo == sorted(lo)                                  # finest first
    assert float(frag[0]["d_eq_max_mm"]) == pytest.approx(0.5)   # the screen's aperture
    sub = sum(float(r["mass_kg"]) for r in frag if r["part"] == "sub-grid")
    assert sub > 0    # the impacts have ground material finer than an element
    vtk = out / "vtk"
    assert (vtk / "mill.pvd").exists()
    for name in ("particles_0001.vtu", "bonds_0001.vtu", "rotor_0001.vtu", "wall_chamber.vtu",
                 "wall_toothed_ring.vtu", "wall_screen.vtu"):
        assert (vtk / name).stat().st_size > 0, name
    assert (out / "summary.json").exists()
    assert res.summary["real_time_factor"] > 0


def test_engine_takes_out_free_elements_at_the_screen_in_the_step_they_reach_it(run_fragments):
    """The fragment screen model: the engine's capture zone (arc screen, single elements as
    powder) takes a free element out in the step after it is put at the screen, the mill
    books it as discharged; a free element at the side of the chamber stays."""
    res, _ = run_fragments
    mill = res.mill
    sim = mill.sim
    parts = mill.parts
    assert mill.engine_screen and sim.capture_zone.size
    act = np.flatnonzero(sim.active)
    i, k = act[1], act[-2]
    for e in (i, k):
        sim.bond_intact[mill.adj_bond[np.arange(mill.adj_start[e], mill.adj_start[e + 1])]] = 0
    led0 = mill.ledger()
    sim.pos[i] = [0.0, 0.0, -(parts.chamber_radius_m - sim.radius[i] * 1.1)]
    sim.pos[k] = [parts.chamber_radius_m - sim.radius[k] * 1.1, 0.0, 0.0]
    sim.vel[[i, k]] = 0.0
    step = sim.step
    mill.advance(sim.time_s + mill.dt)
    assert sim.step == step + 1
    assert mill.discharged[i] and sim.active[i] == 0 and sim.captured_step[i] == step + 1
    assert not mill.discharged[k] and sim.active[k] == 1
    led = mill.ledger()
    assert led["n_discharged"] == led0["n_discharged"] + 1
    assert led["n_fed"] == led["n_chamber"] + led["n_discharged"]
    assert led["discharged_mass_kg"] == pytest.approx(led0["discharged_mass_kg"] + sim.mass[i])


def test_mill_runs_long_engine_calls_only_when_nothing_is_due():
    """With the engine's screen a call runs up to LONG_CALL_STEPS, ends when the next
    segment falls due, and is short while a segment waits or the speed ramps."""
    from model.scenarios.mill import HammerMill
    from model.scenarios.mill.mill import LONG_CALL_STEPS
    with pytest.warns(RuntimeWarning):
        m = HammerMill(None, MillSettings(n_segments=2, batch_interval_s=0.01,
                                          resolution_correction="none",
                                          screen_model="fragments"))
    assert m.engine_screen
    chunk = 20
    m.next_seg = 1
    wait = m.due[1] - m.sim.time_s
    assert m._call_steps(chunk) == min(LONG_CALL_STEPS, math.ceil(wait / m.dt - 1e-9))
    m.sim.time_s = m.due[1]                   # due (waiting at the inlet): short calls
    assert m._call_steps(chunk) == chunk
    m.next_seg = 2                            # all fed: long calls
    assert m._call_steps(chunk) == LONG_CALL_STEPS
    # controlled feed: the call ends a chunk before the credit (paid at a call's start) is due
    m.settings.feed_mode = "controlled"
    m.next_seg = 1
    m.feed_rate_kg_s = 0.05
    m.feed_credit_kg = 0.0                    # due in ~58,000 steps: long calls
    assert m._call_steps(chunk) == LONG_CALL_STEPS
    m.feed_credit_kg = 0.5 * m.seg_mass[1] - 0.05 * m.dt * 500.5   # due in 500 steps
    assert m._call_steps(chunk) == 500 - chunk
    m.feed_credit_kg = 0.5 * m.seg_mass[1] - 0.05 * m.dt * chunk
    assert m._call_steps(chunk) == chunk
    m.feed_credit_kg = m.seg_mass[1]          # owed, waiting at the inlet: short calls
    assert m._call_steps(chunk) == chunk
    m.feed_rate_kg_s = 0.0                    # no feed: long calls
    assert m._call_steps(chunk) == LONG_CALL_STEPS
    m.settings.feed_mode = "batch"
    m.next_seg = 2
    m.knots = (np.array([0.0, 1.0]), np.array([0.0, 2840.0]))  # speed ramping: short
    assert m._call_steps(chunk) == chunk
    m.engine_screen = False
    m.knots = (np.array([0.0]), np.array([2840.0]))
    assert m._call_steps(chunk) == chunk


def test_screen_passes_powder_only(run_fragments):
    """The fragment screen model checked between short engine calls (``screen_in_engine=False``;
    also for larger powder and STL screens)."""
    res, _ = run_fragments
    mill = res.mill
    mill.engine_screen = False
    mill.sim.clear_capture_zone()
    sim = mill.sim
    parts = mill.parts
    act = np.flatnonzero(sim.active)
    # a single element whose bonds have all broken: powder; put it on the screen (bottom)
    i = act[0]
    e = np.arange(mill.adj_start[i], mill.adj_start[i + 1])
    sim.bond_intact[mill.adj_bond[e]] = 0
    j = next(k for k in act[1:] if k not in mill.adj_nbr[e] and
             np.any(sim.bond_intact[mill.adj_bond[np.arange(mill.adj_start[k], mill.adj_start[k + 1])]]))
    bottom = parts.chamber_radius_m - sim.radius[i] * 1.1
    led0 = mill.ledger()
    sim.pos[i] = [0.0, 0.0, -bottom]
    sim.pos[j] = [0.01, 0.0, -bottom + 1e-4]  # bonded (fragment of many): stays
    n = mill._discharge()
    assert n == 1 and mill.discharged[i] and not mill.discharged[j]
    assert sim.active[i] == 0 and sim.active[j] == 1
    led = mill.ledger()
    assert led["n_discharged"] == led0["n_discharged"] + 1
    assert led["n_fed"] == led["n_chamber"] + led["n_discharged"]
    assert led["discharged_mass_kg"] == pytest.approx(led0["discharged_mass_kg"] + sim.mass[i])
    # the same element beside the screen arc (at the side of the chamber) would stay
    k = act[-1]
    e = np.arange(mill.adj_start[k], mill.adj_start[k + 1])
    sim.bond_intact[mill.adj_bond[e]] = 0
    sim.pos[k] = [parts.chamber_radius_m - sim.radius[k], 0.0, 0.0]
    assert mill._discharge() == 0


def test_rotor_accelerates_from_rest_and_feed_waits_for_speed():
    s = MillSettings(rotor_speed_rpm=2840.0, ramp_s=0.003, duration_s=0.0045, n_segments=1,
                     output_every_s=0.0005, snapshot_times_s=[], fragment_times_s=[],
                     resolution_correction="none")
    with pytest.warns(RuntimeWarning):
        res = run_mill(None, s)
    rpm = res.series["rotor_speed_rpm"]
    t = res.series["time_s"]
    assert np.all(np.diff(rpm) >= 0) and rpm[-1] == pytest.approx(2840.0)
    # piecewise constant per chunk at the chunk's mid-time: within one chunk of the ramp
    ramp = 2840.0 * np.minimum(t / 0.003, 1.0)
    assert np.all(np.abs(rpm[1:] - ramp[1:]) < 2840.0 * 0.05)
    assert res.summary["feed_times_s"][0] >= 0.003 - 1e-9
    assert np.all(res.series["fed_mass_kg"][t < 0.003 - 1e-9] == 0)


def test_speed_schedule_is_followed():
    from model.scenarios.mill import rpm_at, speed_schedule
    knots = speed_schedule(MillSettings(speed_schedule=[[0.0, 1000.0], [0.1, 3000.0], [0.2, 2000.0]]))
    assert rpm_at(knots, 0.05) == pytest.approx(2000.0)
    assert rpm_at(knots, 0.15) == pytest.approx(2500.0)
    assert rpm_at(knots, 1.0) == pytest.approx(2000.0)
    knots = speed_schedule(MillSettings(rotor_speed_rpm=1234.0))
    assert rpm_at(knots, 5.0) == 1234.0


def test_mill_from_stl_parts_runs_and_its_screen_passes_powder(tmp_path):
    from model.geometry.mesh import write_stl
    from model.scenarios.mill import HammerMill
    from model.scenarios.mill.geometry import build_parts, load_mill_geometry, box_mesh
    par = build_parts(load_mill_geometry(), 1.5e-3)
    rotor = write_stl(tmp_path / "rotor.stl", par.rotor_mesh)
    ring = write_stl(tmp_path / "ring.stl", par.teeth_mesh)
    # a flat screen plate (thin solid) at the bottom, 80 mm below the shaft
    screen = write_stl(tmp_path / "screen.stl",
                       box_mesh((-0.04, -0.026, -0.083), (0.04, 0.026, -0.080), 0.005))
    changes = {"rotor.stl": str(rotor), "rotor.stl_units": "m", "toothed_ring.stl": str(ring),
               "toothed_ring.stl_units": "m", "screen.stl": str(screen), "screen.stl_units": "m",
               "inlet.center_m": [par.inlet_center_m[0], 0.0, 0.0747]}  # in the hammers' path
    s = MillSettings(duration_s=0.005, n_segments=1, resolution_correction="none",
                     output_every_s=0.001, geometry_changes=changes)
    with pytest.warns(RuntimeWarning):
        mill = HammerMill(None, s)
    assert mill.parts.rotor_max_radius_m == pytest.approx(par.rotor_max_radius_m, rel=1e-6)
    mill.advance(0.005)  # a hammer reaches the segment after ~3.5 ms
    led = mill.ledger()
    assert led["n_escaped"] == 0 and led["n_fed"] == led["n_chamber"] + led["n_discharged"]
    assert mill.energy_J > 0  # the STL hammers struck the segment
    sim = mill.sim
    i = np.flatnonzero(sim.active)[0]
    e = np.arange(mill.adj_start[i], mill.adj_start[i + 1])
    sim.bond_intact[mill.adj_bond[e]] = 0
    sim.pos[i] = [0.0, 0.0, -0.080 + 1.2 * sim.radius[i]]  # just above the plate
    assert mill._discharge() == 1 and mill.discharged[i]


def _graph(n, bonds):
    bi = np.array([b[0] for b in bonds], np.int64)
    bj = np.array([b[1] for b in bonds], np.int64)
    src = np.concatenate([bi, bj])
    order = np.argsort(src, kind="stable")
    nbr = np.concatenate([bj, bi])[order]
    bid = np.concatenate([np.arange(len(bi)), np.arange(len(bi))])[order]
    start = np.searchsorted(src[order], np.arange(n + 1)).astype(np.int64)
    return start, nbr, bid


@pytest.mark.parametrize("nmax, cands, expected", [
    (1, [0, 2], []),             # both ends of the chain 0-1-2: a fragment of 3, not powder
    (1, [3], [3]),               # single element
    (2, [4], [4, 5]),            # pair 4-5 is powder at N = 2 ...
    (1, [4, 5], []),             # ... but not at N = 1
    (2, [0, 1, 2, 3, 4], [3, 4, 5]),
    (3, [2, 0], [0, 1, 2]),
])
def test_powder_fragments_are_whole_components_of_at_most_n_elements(nmax, cands, expected):
    from model.scenarios.mill.screen import _small_fragments
    # components: chain 0-1-2, single 3, pair 4-5, chain 6-7-8-9
    start, nbr, bid = _graph(10, [(0, 1), (1, 2), (4, 5), (6, 7), (7, 8), (8, 9)])
    intact = np.ones(6, np.uint8)
    done = np.zeros(10, np.int64)
    members, frag = _small_fragments(np.array(cands, np.int64), nmax, start, nbr, bid, intact,
                                     np.ones(10, np.uint8), done)
    assert sorted(members.tolist()) == expected
    assert not done.any()
    # a broken bond splits the chain: 0 alone is powder at N = 1
    intact[0] = 0
    members, _ = _small_fragments(np.array([0, 2], np.int64), 1, start, nbr, bid, intact,
                                  np.ones(10, np.uint8), done)
    assert members.tolist() == [0]
