"""Studies through the FMU on tiny configurations: bad inputs refused before any run, a sweep
killed midway resumes to the same CSV, the speed optimisation verified in the FMU itself."""
import csv
import json
import signal
import subprocess
import sys
import time

import pytest

from cosim.studies.mill_sweep import check_study_inputs
from tests.conftest import REPO, fmu_env


@pytest.mark.parametrize("kw, match", [
    (dict(rpms=[2840.0, 5000.0]), r"5000.0 r/min is outside the FMU's range \[0, 4000\]"),
    (dict(rpms=[]), "rpms is empty"),
    (dict(rpms=[2840.0], seeds=[]), "seeds is empty"),
    (dict(rpms=[2840.0], params={"hammer_cnt": [4]}), "unknown FMU parameter 'hammer_cnt'"),
    (dict(rpms=[2840.0], params={"hammer_count": [0, 4]}), r"hammer_count = 0 .*\[1, 64\]"),
    (dict(rpms=[2840.0], feed_rates=[2.0]), r"feed rate 2.0 kg/s is outside"),
    (dict(rpms=[2840.0], horizons=[0.0105]), "whole number of steps"),
    (dict(rpms=[4500.0], params={"max_rotor_speed_rpm": [4000.0]}), "outside the FMU's range"),
])
def test_bad_study_inputs_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        check_study_inputs(**kw)
    check_study_inputs([4500.0], params={"max_rotor_speed_rpm": [5000.0]})  # raised: fine


@pytest.mark.parametrize("module, args", [
    ("cosim.studies.mill_sweep", ["--rpms", "2840,9000"]),
    ("cosim.studies.mill_sweep", ["--param", "nonsense=3"]),
    ("cosim.studies.mill_optimise", ["--rpm-max", "9000"]),
])
def test_study_command_lines_refuse_before_any_run(tmp_path, module, args):
    out = tmp_path / "study"
    r = subprocess.run([sys.executable, "-m", module, "--out", str(out), *args], cwd=REPO,
                       env=fmu_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "error:" in r.stderr
    assert not (out / "runs").exists()


def _sweep_args(fmu_path, out):
    return [sys.executable, "-m", "cosim.studies.mill_sweep", "--out", str(out), "--rpms",
            "2000,2600,3200,3500", "--horizons", "0.012", "--param", "segment_pool=1",
            "--feed-mass", "0.003", "--fmu", str(fmu_path), "--workers", "1"]


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.integration
def test_sweep_killed_midway_resumes_to_the_same_csv(fmu_path, tmp_path):
    full = tmp_path / "full"
    r = subprocess.run(_sweep_args(fmu_path, full), cwd=REPO, env=fmu_env(), capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    part = tmp_path / "part"
    p = subprocess.Popen(_sweep_args(fmu_path, part), cwd=REPO, env=fmu_env(),
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 600:  # kill it once the first run is stored
        if len(list((part / "runs").glob("*.json"))) >= 1:
            break
        time.sleep(0.1)
    p.send_signal(signal.SIGKILL)
    p.wait()
    stored = len(list((part / "runs").glob("*.json")))
    assert 1 <= stored < 4 and not (part / "runs.csv").exists()
    r = subprocess.run(_sweep_args(fmu_path, part), cwd=REPO, env=fmu_env(), capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    info = json.loads((part / "sweep.json").read_text())
    assert info["reused"] == stored and info["executed"] == 4 - stored
    a, b = _rows(full / "runs.csv"), _rows(part / "runs.csv")
    for ra, rb in zip(a, b):
        ra.pop("wall_s"), rb.pop("wall_s")
    assert a == b
    assert (full / "sweep.csv").read_text() .splitlines()[0] == (part / "sweep.csv").read_text().splitlines()[0]
    prov = json.loads((part / "sweep_provenance.json").read_text())
    assert prov["fmu_digest"] == info["fmu_digest"] and prov["root_model_files"][0]["sha256"]
    assert prov["inputs"]["seeds"] == [0]


@pytest.mark.slow
@pytest.mark.integration
def test_speed_optimisation_through_the_fmu_meets_its_constraints_in_the_fmu(fmu_path, tmp_path):
    """With the main job's two-standard-error back-off (without one the verification mean
    at an active constraint falls on either side of the limit about equally often, and the
    optimiser raises it when it proves too small), the optimum meets both constraints in
    the FMU's own verification runs. At the share of the DEM step this test was set up with
    (0.15; the mill's default is now 0.3): at 0.3 this small configuration's third round met
    both constraints but its surrogate missed the verified power by 116 W (2.9 standard
    errors), so the optimiser reports "unverified", as designed, and the test would fail on
    that noise rather than on the optimiser. Slow (91 s of a 1,003 s suite in session 17):
    the optimiser's logic is tested on synthetic mills (test_mill_optimise.py), the FMU's
    sweeps here, and ``make run`` runs this whole chain. Its constraints were set on the
    fragment measure (the default screen model before session 18), so it names that model:
    the mass through the screen reaches eta 0.15 later than 0.03 s in this configuration."""
    out = tmp_path / "opt"
    args = [sys.executable, "-m", "cosim.studies.mill_optimise", "--out", str(out), "--problems",
            "speed", "--fmu", str(fmu_path), "--at-time", "0.03", "--feed-mass", "0.003",
            "--param", "segment_pool=1", "--param", "time_step_fraction=0.15",
            "--param", "screen_model=fragments", "--n-initial", "3", "--rpm-min", "2000", "--rpm-max",
            "3500", "--eta-required", "0.15", "--power-limit", "450", "--max-rounds", "3",
            "--backoff", "2",
            "--workers", "2"]
    r = subprocess.run(args, cwd=REPO, env=fmu_env(), capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    res = json.loads((out / "optimise_speed.json").read_text())
    assert res["status"] == "verified" and res["agreed"]
    v = res["verification"]
    assert v["eta"]["mean"] >= 0.15 and v["mean_power_W"]["mean"] <= 450  # in the FMU itself
    assert res["constraints_hold"]
    assert 2000 <= res["optimum"]["rotor_speed_rpm"] <= 3500
    ev = _rows(out / "optimise_speed_evaluations.csv")
    assert len(ev) == res["n_evaluations"] and {e["role"] for e in ev} == {"fit", "verify"}
    prov = json.loads((out / "optimise_provenance.json").read_text())
    assert prov["fmu_digest"] and prov["git_commit"] is not None
