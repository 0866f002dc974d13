"""A second, independent importer (OSP libcosim through libcosimpy) runs the same FMU and
agrees with fmpy to round-off."""
import numpy as np
import pytest

from tests.conftest import run_script

pytestmark = pytest.mark.integration


CONFIGS = {
    # the DEM: a feed pulse and a speed step, 24 steps of 1 ms
    "dem": ({"segment_pool": 2, "hammer_count": 5}, 1.0, (0.003, 0.015), 0.024, 1e-3),
    # the reduced fidelity: the study's batch over a second, a speed step, 30 s in 24 steps
    "reduced": ({"fidelity": "reduced"}, 0.0263, (1.0, 10.0), 30.0, 1.25),
}


@pytest.mark.parametrize("config", list(CONFIGS))
def test_libcosim_agrees_with_fmpy(fmu_path, tmp_path, config):
    params, feed, (t_off, t_speed), stop, step = CONFIGS[config]
    code = f"""
    import json, sys
    from cosim.fmu_driver import run_fmpy, run_libcosim
    runner = run_libcosim if sys.argv[-1] == "libcosim" else run_fmpy
    inp = [(0.0, {{"rotor_speed_rpm": 2840.0, "feed_rate_kg_s": {feed!r}}}),
           ({t_off!r}, {{"feed_rate_kg_s": 0.0}}), ({t_speed!r}, {{"rotor_speed_rpm": 3300.0}})]
    r = runner({str(fmu_path)!r}, {params!r}, inp, stop_time_s={stop!r}, step_s={step!r})
    print(json.dumps({{k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in r.items()
                      if k not in ("log",)}}))
    """
    script_runs = {}
    import subprocess
    import sys
    import textwrap
    import json
    from tests.conftest import REPO, fmu_env, script_text
    path = tmp_path / "cmp.py"
    path.write_text(script_text(code))
    for who in ("fmpy", "libcosim"):
        r = subprocess.run([sys.executable, str(path), who], cwd=tmp_path, env=fmu_env(),
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        script_runs[who] = json.loads(r.stdout.strip().splitlines()[-1])
    f, c = script_runs["fmpy"], script_runs["libcosim"]
    assert f["status"] == c["status"] == "ok"
    assert len(c["time_s"]) == 24 and len(f["time_s"]) == 25  # libcosim: after each step
    np.testing.assert_allclose(c["time_s"], f["time_s"][1:], rtol=0, atol=1e-9 * stop)
    for k in f:
        if k in ("time_s", "status", "wall_s"):
            continue
        np.testing.assert_allclose(c[k], f[k][1:], rtol=1e-12, atol=1e-15, err_msg=k)
    # what was compared is a run that did something: the rotor worked and the material broke
    # (the DEM's 24 ms: the segment reaches the hammers at ~15 ms, so the first fines may not
    # have passed the screen yet; the reduced fidelity's 30 s grind the batch through it)
    assert f["energy_J"][-1] > 0
    if config == "dem":
        assert f["intact_bond_fraction"][-1] < 0.9 and f["breakage_rate_fragments"][-1] > 0
        assert f["stage"][-1] >= 2
    else:
        assert f["breakage_rate"][-1] > 0.5
