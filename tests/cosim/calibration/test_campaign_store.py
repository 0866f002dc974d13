"""Run store, keys, executors (store on finish, failures) and the physically derived PB levels."""

import hashlib
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.calibration import campaign as cp
from cosim.calibration.executor import (LocalPoolExecutor, RunStore, SerialExecutor, canonical_json,
                                        model_code_tag, run_key)

ROOT = Path(__file__).resolve().parents[3]

INPUTS = {"runner": "synthetic", "code": "synthetic-1",
          "model": {"bond": {"bond_radius_m": 0.000525, "critical_normal_stress_Pa": 5.55e6,
                             "critical_shear_stress_Pa": 7.1e6, "normal_stiffness_per_area_N_m3": 1e11,
                             "shear_stiffness_per_area_N_m3": 5e10}},
          "settings": {"diameter_m": 0.005, "length_m": 0.01, "platen_speed_m_s": 1.0}, "seed": 3}


def test_key_is_stable_sha256_of_canonical_json():
    # pinned: a change of the canonical form would orphan every stored campaign
    assert run_key(INPUTS) == "ff4760df545c6a800b98d7b559aa4151956a90e26170e5929d47e4092ed6bdee"
    assert run_key(INPUTS) == hashlib.sha256(canonical_json(INPUTS).encode()).hexdigest()
    shuffled = json.loads(json.dumps(INPUTS))
    shuffled = dict(reversed(list(shuffled.items())))
    assert run_key(shuffled) == run_key(INPUTS)
    noisy = json.loads(json.dumps(INPUTS))
    noisy["model"]["bond"]["normal_stiffness_per_area_N_m3"] = 1e11 * (1 + 1e-15)  # float noise of a path
    assert run_key(noisy) == run_key(INPUTS)
    with pytest.raises(ValueError):
        run_key(dict(INPUTS, seed=math.nan))


@pytest.fixture(scope="module")
def camp(tmp_path_factory):
    cfg = cp.CampaignConfig(out=str(tmp_path_factory.mktemp("c")), **cp.PRESETS["tiny"], preset="tiny")
    return cp.Campaign(cfg, SerialExecutor(progress=False), log=lambda m: None)


CENTRE = {"A": 1e11, "B": 5e10, "C": 5.55e6, "D": 7.1e6, "E": 0.525}


def test_key_holds_every_input(camp):
    base = camp.inputs(CENTRE, 0)
    assert base["code"] == model_code_tag() and base["code"].startswith("model-")
    assert base["model"]["bond"]["bond_radius_m"] == pytest.approx(0.525e-3)
    keys = {run_key(base)}
    for f in CENTRE:  # each of the five bond values
        keys.add(run_key(camp.inputs(dict(CENTRE, **{f: CENTRE[f] * 1.01}), 0)))
    keys.add(run_key(camp.inputs(CENTRE, 1)))  # packing seed
    for path, value in ((("settings", "platen_speed_m_s"), 0.5), (("settings", "diameter_m"), 6e-3),
                        (("settings", "particle_radius_m"), 0.4e-3), (("model", "specimen", "solid_fraction"), 0.6),
                        (("model", "materials", "astragalus", "youngs_modulus_Pa"), 2e8),
                        (("model", "interactions", 0, "static_friction"), 0.5), (("code",), "model-other")):
        d = json.loads(json.dumps(base))
        node = d
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] = value
        keys.add(run_key(d))
    assert len(keys) == 1 + 5 + 1 + 7


def test_store_is_atomic_and_complete(tmp_path):
    store = RunStore(tmp_path)
    key = run_key(INPUTS)
    rec = store.save(key, INPUTS, {"result": {"F_R": np.float64(1.5), "L": 2.0, "x": np.arange(3)},
                                   "curve": {"displacement_mm": np.linspace(0, 1, 5)}}, {"wall_time_s": 1.0})
    assert store.has(key) and store.keys() == [key]
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [f"{key}.curve.npz", f"{key}.json"]
    back = store.load(key)
    assert back == json.loads(json.dumps(rec)) and back["result"]["x"] == [0, 1, 2]
    assert back["key"] == key and run_key(back["inputs"]) == key
    np.testing.assert_array_equal(store.load_curve(key)["displacement_mm"], np.linspace(0, 1, 5))
    with pytest.raises(ValueError):
        store.save("0" * 64, INPUTS, {}, {})


def _items(n):
    out = []
    for i in range(n):
        d = json.loads(json.dumps(INPUTS))
        d["seed"] = i
        out.append(d)
    return out


def test_pool_stores_each_result_as_soon_as_it_finishes(tmp_path):
    store = RunStore(tmp_path)
    seen = []

    def on_stored(key):
        seen.append((time.time(), store.has(key), len(store.keys())))

    items = _items(6)
    with LocalPoolExecutor(2, progress=False, synthetic_delay_s=0.4, on_stored=on_stored) as ex:
        recs = ex.run(items, store)
        assert ex.executed == 6
        # a second call finds everything stored and runs nothing
        ex.run(items, store)
        assert ex.executed == 6 and ex.reused == 6
    assert [r["key"] for r in recs] == [run_key(i) for i in items]
    assert all(has for _, has, _ in seen)
    assert seen[0][2] < 6                       # the first run was on disk while others still ran
    assert seen[-1][0] - seen[0][0] > 0.5       # three rounds of 0.4 s on two workers
    assert {r["meta"]["pid"] for r in recs} != {__import__("os").getpid()}


def test_failed_run_is_stored_and_reported(tmp_path):
    store = RunStore(tmp_path)
    bad = dict(json.loads(json.dumps(INPUTS)), runner="no-such-runner")
    rec = SerialExecutor(progress=False).run([bad], store)[0]
    assert rec["status"] == "failed" and "unknown runner" in rec["error"]
    assert not cp.Campaign._ok(rec)


def test_levels_file_is_the_physics_derivation():
    lv = cp.load_levels()
    derived = cp.physics_levels(lv["reference"])
    for f in cp.FACTORS:
        assert (lv["factors"][f]["low"], lv["factors"][f]["high"]) == pytest.approx(derived[f], rel=1e-12), f
        assert lv["factors"][f]["derivation"]
        lo, hi = lv["limits"][f]
        assert lo < lv["factors"][f]["low"] < lv["factors"][f]["high"] < hi
    ref = lv["reference"]
    # the strengths bracket the bond stress that carries the measured failure stress
    sigma_f = ref["measured_F_R_N"] / (math.pi * ref["specimen_diameter_m"] ** 2 / 4)
    assert sigma_f == pytest.approx(9.43e6, rel=1e-3)
    assert derived["C"][0] < 5.56e6 < derived["C"][1]
    assert derived["A"] == (5e10, 1.5e11) and derived["E"] == (0.4, 0.65)


def test_parameter_file_rules(tmp_path):
    paper = cp.CampaignConfig(out=str(tmp_path))
    assert paper.params_path() == cp.DEFAULT_PARAMS
    assert cp.CampaignConfig(out=str(tmp_path), runner="synthetic").params_path() == \
        tmp_path / "astragalus_root_calibrated.json"
    quick = cp.CampaignConfig(out=str(tmp_path), **cp.PRESETS["quick"])
    assert quick.params_path() == tmp_path / "astragalus_root_calibrated.json"
    assert cp.CampaignConfig(out=str(tmp_path), write_params="").params_path() is None
    assert cp.CampaignConfig(out=str(tmp_path), **cp.PRESETS["tiny"], write_params=str(tmp_path / "x.json")
                             ).params_path() == tmp_path / "x.json"
    t = cp.CampaignConfig(**cp.PRESETS["quick"]).sim_targets()
    assert t["F_R"] == pytest.approx(1451.8 / 4) and t["L"] == pytest.approx(4.43 * 15 / 37.5)


def test_cli_errors_exit_2():
    r = subprocess.run([sys.executable, "-m", "cosim.calibration.campaign", "--targets", "F_R=abc,L=4"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not a number" in r.stderr
    r = subprocess.run([sys.executable, "-m", "cosim.calibration.campaign", "--targets", "F_R=1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "missing L" in r.stderr
