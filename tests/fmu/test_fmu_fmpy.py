"""The FMU in fmpy, each run in a fresh process: simulate_fmu with an input table, the
outputs' physical direction, and two instances in one process."""
import json
import re

import numpy as np
import pytest

from tests.conftest import FMU_CACHE, run_script

pytestmark = pytest.mark.integration
SMALL = {"segment_pool": 2}
FEED_PULSE = [(0.0, {"rotor_speed_rpm": 2840.0, "feed_rate_kg_s": 1.0}),
              (0.003, {"feed_rate_kg_s": 0.0})]


def test_simulate_fmu_with_an_input_table(fmu_path, tmp_path):
    """fmpy.simulate_fmu: a feed that starts and stops, a rotor-speed step during the run."""
    code = f"""
    import json, numpy as np
    from fmpy import simulate_fmu
    # steps as repeated times: feed 1 kg/s over [0, 3 ms), rotor 2840 -> 3500 r/min at 12 ms
    rows = [(0.0, 2840.0, 1.0), (0.003, 2840.0, 1.0), (0.003, 2840.0, 0.0),
            (0.012, 2840.0, 0.0), (0.012, 3500.0, 0.0), (0.03, 3500.0, 0.0)]
    inp = np.array(rows, dtype=[("time", float), ("rotor_speed_rpm", float), ("feed_rate_kg_s", float)])
    log = []
    r = simulate_fmu({str(fmu_path)!r}, stop_time=0.03, output_interval=1e-3, input=inp,
                     start_values={SMALL!r}, debug_logging=True,
                     logger=lambda *a: log.append(a[-1].decode() if isinstance(a[-1], bytes) else str(a[-1])))
    print(json.dumps(dict({{k: r[k].tolist() for k in r.dtype.names}}, log=log)))
    """
    out, _ = run_script(code, tmp_path)
    t = np.array(out["time"])
    assert abs(t[-1] - 0.03) < 1e-9 and len(t) == 31
    for k, v in out.items():
        if k not in ("log", "time"):
            assert np.all(np.isfinite(v)), k
    fed = np.array(out["fed_mass_kg"])
    assert fed[0] == 0.0 and fed[-1] > 0
    assert np.all(fed[t >= 0.004] == fed[-1])  # the feed stopped at 3 ms: no more mass
    assert out["fed_segments"][-1] == 1
    # the DEM's clock: within half of the DEM's step (the FMU logs it when ready), no drift
    ready = [m for m in out["log"] if "hammer mill ready" in m]
    assert len(ready) == 1, out["log"][:5]
    dt = float(re.search(r"dt = ([0-9.eE+-]+) s", ready[0]).group(1))
    assert 1e-7 < dt < 1e-5
    dem = np.array(out["dem_time_s"])
    assert np.all(np.abs(dem - t) <= 0.5 * dt * (1 + 1e-3))  # dt is logged to 4 digits
    assert np.all(np.diff(out["energy_J"]) >= -1e-9)
    assert out["breakage_rate"][-1] > 0 and out["intact_bond_fraction"][-1] < 1
    assert out["stage"][-1] >= 2
    assert any("model package" in m and str(FMU_CACHE) in m for m in out["log"]), out["log"][:5]


def test_outputs_respond_in_the_physical_direction(fmu_path, tmp_path):
    """Same feed pulse at 1500 and 3500 r/min, and a run with no feed: more speed gives more
    shaft energy, more mass through the screen and faster breakage into fragments; no feed
    gives no fed mass, no power, no breakage."""
    code = f"""
    import json
    from cosim.fmu_driver import run_fmpy
    out = {{}}
    for rpm in (0, 1500.0, 3500.0):
        feed = 0.0 if rpm == 0 else 1.0
        inp = [(0.0, {{"rotor_speed_rpm": rpm or 2840.0, "feed_rate_kg_s": feed}}),
               (0.003, {{"feed_rate_kg_s": 0.0}})]
        r = run_fmpy({str(fmu_path)!r}, {SMALL!r}, inp, stop_time_s=0.03, step_s=1e-3)
        out[str(rpm)] = {{k: r[k][-1].item() for k in ("breakage_rate", "energy_J", "fed_mass_kg",
                         "shaft_power_W", "intact_bond_fraction", "chamber_mass_kg",
                         "breakage_rate_fragments")}}
        out[str(rpm)]["status"] = r["status"]
    print(json.dumps(out))
    """
    out, _ = run_script(code, tmp_path)
    none, slow, fast = out["0"], out["1500.0"], out["3500.0"]
    assert none["status"] == slow["status"] == fast["status"] == "ok"
    assert none["fed_mass_kg"] == 0 and none["energy_J"] == 0 and none["breakage_rate"] == 0
    assert none["chamber_mass_kg"] == 0
    assert slow["fed_mass_kg"] == fast["fed_mass_kg"] > 0
    assert fast["energy_J"] > 2 * slow["energy_J"] > 0
    # the mass through the screen (the default screen model) and the fragment measure
    assert fast["breakage_rate"] > slow["breakage_rate"]
    assert fast["breakage_rate_fragments"] > slow["breakage_rate_fragments"] + 0.1
    assert fast["intact_bond_fraction"] < slow["intact_bond_fraction"]


def test_two_instances_stepped_alternately_match_separate_runs(fmu_path, tmp_path):
    code = """
    import json, sys
    from cosim.fmu_driver import FmpyInstance
    fmu, mode = sys.argv[1], sys.argv[2]
    cfg = {"a": ({"segment_pool": 2, "packing_seed": 0}, 2840.0),
           "b": ({"segment_pool": 2, "packing_seed": 1, "hammer_count": 6}, 3500.0)}
    names = ["a", "b"] if mode == "both" else [mode]
    inst = {n: FmpyInstance(fmu, n, cfg[n][0]) for n in names}
    res = {n: [] for n in names}
    for k in range(22):
        for n in names:  # alternately
            i = inst[n]
            i.set({"rotor_speed_rpm": cfg[n][1], "feed_rate_kg_s": 1.0 if k < 3 else 0.0})
            i.step(1e-3)
            res[n].append(i.get())
    for i in inst.values():
        i.free()
    print(json.dumps(res))
    """
    script = tmp_path / "alt.py"
    from tests.conftest import REPO, fmu_env, script_text
    import subprocess
    import sys
    import textwrap
    script.write_text(script_text(code))
    runs = {}
    for mode in ("both", "a", "b"):
        r = subprocess.run([sys.executable, str(script), str(fmu_path), mode], cwd=tmp_path,
                           env=fmu_env(), capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        runs[mode] = json.loads(r.stdout.splitlines()[-1])
    assert runs["both"]["a"] == runs["a"]["a"]
    assert runs["both"]["b"] == runs["b"]["b"]
    assert runs["a"]["a"] != runs["b"]["b"]  # the two configurations do differ
    assert runs["b"]["b"][-1]["energy_J"] > 0


def test_any_communication_step_size(fmu_path, tmp_path):
    """Steps that are not whole numbers of DEM steps, long and short, and one shorter than
    half a DEM step: the DEM's clock stays within half a DEM step of the FMU's, without
    drift; the sub-step step runs nothing and keeps the outputs. The share 0.15 fixes the
    DEM step at 4.5e-7 s, so half a step is the 2.5e-7 s asserted (the clock's rule does not
    depend on the share)."""
    code = f"""
    import json
    from cosim.fmu_driver import FmpyInstance
    inst = FmpyInstance({str(fmu_path)!r}, "m", {{"segment_pool": 1, "time_step_fraction": 0.15}})
    inst.set({{"rotor_speed_rpm": 2840.0, "feed_rate_kg_s": 1.0}})
    out = []
    for h in [0.5e-3, 1.7e-3, 0.3e-3, 2.5e-3, 1e-7, 1.3e-3, 0.77e-3]:
        inst.step(h)
        out.append(dict(t=inst.t, **inst.get()))
    inst.free()
    print(json.dumps(dict(rows=out)))
    """
    res, _ = run_script(code, tmp_path)
    out = res["rows"]
    for r in out:
        assert abs(r["dem_time_s"] - r["t"]) < 2.5e-7, r
    assert out[4]["dem_time_s"] == out[3]["dem_time_s"]  # 0.1 us: no DEM step
    assert out[4]["energy_J"] == out[3]["energy_J"] and out[4]["fed_mass_kg"] == out[3]["fed_mass_kg"]
    assert out[-1]["fed_mass_kg"] > 0


def test_the_default_screen_model_reports_the_mass_through_the_screen(fmu_path, tmp_path):
    """The FMU's default screen model in fmpy is the sub-grid fines: breakage_rate is the mass
    through the screen over the fed mass (the discharged mass), never decreasing, and the
    fragment measure is reported beside it; screen_model = 'fragments' reports that measure
    as the breakage rate (a screen model outside the two: test_fmu_errors)."""
    code = f"""
    import json
    from cosim.fmu_driver import run_fmpy
    inp = [(0.0, {{"rotor_speed_rpm": 3500.0, "feed_rate_kg_s": 1.0}}), (0.003, {{"feed_rate_kg_s": 0.0}})]
    r = run_fmpy({str(fmu_path)!r}, {SMALL!r}, inp, stop_time_s=0.06, step_s=2e-3)
    f = run_fmpy({str(fmu_path)!r}, dict({SMALL!r}, screen_model="fragments"), inp,
                 stop_time_s=0.02, step_s=2e-3)
    r, f = ({{k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in x.items() if k != "log"}}
            for x in (r, f))
    print(json.dumps(dict(r=r, f=f)))
    """
    out, _ = run_script(code, tmp_path)
    r = out["r"]
    eta = np.array(r["breakage_rate"])
    fed = np.array(r["fed_mass_kg"])
    passed = np.array(r["discharged_mass_kg"])
    assert eta[-1] > 0
    assert np.all(np.diff(eta) >= -1e-12)
    np.testing.assert_allclose(eta[fed > 0], passed[fed > 0] / fed[fed > 0], rtol=1e-9)
    assert np.all(np.array(r["breakage_rate_fragments"]) >= 0)
    assert r["breakage_rate_fragments"][-1] > eta[-1]  # 3 mm fragments come before fines
    f = out["f"]
    assert f["breakage_rate_fragments"][-1] > 0
    np.testing.assert_array_equal(f["breakage_rate"], f["breakage_rate_fragments"])


def test_the_reduced_fidelity_runs_the_study_horizon_and_matches_the_library(fmu_path, tmp_path):
    """fidelity = 'reduced' in fmpy: a 20.5 g-like feed pulse, then 30 s of milling at the
    study's speed in 0.5 s steps (well under a second of wall time per simulated minute);
    breakage_rate = mass through the screen / fed, never decreasing, equal to the reduced
    model of the library run on the same inputs; a design it was not calibrated for is
    refused by name."""
    code = f"""
    import json, time
    from cosim.fmu_driver import run_fmpy
    inp = [(0.0, {{"rotor_speed_rpm": 2840.0, "feed_rate_kg_s": 0.0263}}), (1.0, {{"feed_rate_kg_s": 0.0}})]
    w = time.perf_counter()
    r = run_fmpy({str(fmu_path)!r}, dict(fidelity="reduced"), inp, stop_time_s=30.0, step_s=0.5)
    wall = time.perf_counter() - w
    r = {{k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in r.items() if k != "log"}}
    from model.scenarios.mill.population_balance import ReducedMill, load_reduced
    from model.scenarios.mill.feed import segment_mass_kg
    from model.parameters import load_root_model
    m = ReducedMill(load_reduced(), segment_mass_kg(load_root_model()), 10, 4000.0)
    lib = []
    for k in range(1, 61):
        t = 0.5 * k
        m.set_inputs(rotor_speed_rpm=2840.0, feed_rate_kg_s=0.0263 if t <= 1.0 else 0.0)
        lib.append(m.step_to(t)["eta_fed"])
    b = run_fmpy({str(fmu_path)!r}, dict(fidelity="reduced", hammer_count=6), inp, stop_time_s=1.0, step_s=0.5)
    bad = dict(status=b["status"], log=[str(x) for x in b["log"]])
    print(json.dumps(dict(r=r, wall=wall, lib=lib, bad=bad, m_seg=segment_mass_kg(load_root_model()))))
    """
    out, _ = run_script(code, tmp_path)
    r = out["r"]
    eta = np.array(r["breakage_rate"])
    fed = np.array(r["fed_mass_kg"])
    # whole segments, as the DEM feeds them: the 5 whose half is credited by 1 s
    assert fed[-1] == pytest.approx(5 * out["m_seg"], rel=1e-12)
    t = np.array(r["time_s"])
    assert np.all(np.diff(eta[t >= 1.0]) >= -1e-12) and 0.0 < eta[-1] <= 1.0
    np.testing.assert_allclose(eta[1:], out["lib"], rtol=1e-9, atol=1e-12)
    passed = np.array(r["discharged_mass_kg"])
    np.testing.assert_allclose(eta[fed > 0], passed[fed > 0] / fed[fed > 0], rtol=1e-9)
    # power drawn while there is material to grind (no no-load loss in the default root)
    pw, held = np.array(r["shaft_power_W"]), np.array(r["chamber_mass_kg"])
    assert np.all(pw >= 0) and np.all(pw[1:][held[:-1] > 1e-6] > 0)
    np.testing.assert_allclose(np.array(r["energy_J"])[-1], 0.5 * pw[1:].sum(), rtol=1e-9)
    assert out["wall"] < 30.0
    assert out["bad"]["status"] != "ok"
    assert any("hammer_count" in m and "reduced" in m for m in out["bad"]["log"]), out["bad"]
