"""The campaign's runs with the real engine: one tiny-specimen run through the process pool and
through Dask (same stored result), and the committed calibrated root model (loaded by default)
reproducing its verification (slow: one run at the paper's resolution)."""

import numpy as np
import pytest

from cosim.calibration import campaign as cp
from cosim.calibration.executor import DaskExecutor, LocalPoolExecutor, RunStore, run_key

CENTRE = {"A": 1e11, "B": 5e10, "C": 5.55e6, "D": 7.1e6, "E": 0.525}


def test_real_tiny_run_pool_and_dask_store_the_same(tmp_path):
    from distributed import Client, LocalCluster
    cfg = cp.CampaignConfig(out=str(tmp_path / "pool"), preset="tiny", **cp.PRESETS["tiny"])
    camp = cp.Campaign(cfg, None, log=lambda m: None)
    item = camp.inputs(CENTRE, 0)
    key = run_key(item)
    with LocalPoolExecutor(2, progress=False) as ex:
        rec = ex.run([item], RunStore(tmp_path / "pool"))[0]
    assert rec["status"] == "ok", rec.get("error")
    res = rec["result"]
    assert 150 < res["n_particles"] < 300 and res["n_bonds"] > 2 * res["n_particles"]
    # physically sound: a brittle peak of the order of the base model's strength on 19.6 mm^2
    assert 50 < res["F_R"] < 1000 and 0.3 < res["L"] < 5 and 0 < res["broken_fraction"] < 1
    curve = RunStore(tmp_path / "pool").load_curve(key)
    k = int(np.argmax(curve["force_upper_N"]))
    assert curve["force_upper_N"][k] == pytest.approx(res["F_R"]) and curve["displacement_mm"][k] == pytest.approx(res["L"])
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as lc, \
            Client(lc) as client:
        drec = DaskExecutor(client=client, progress=False).run([item], RunStore(tmp_path / "dask"))[0]
    assert drec["key"] == rec["key"] == key
    assert drec["result"] == rec["result"]                     # bit for bit
    np.testing.assert_array_equal(RunStore(tmp_path / "dask").load_curve(key)["force_upper_N"],
                                  curve["force_upper_N"])


@pytest.mark.slow
def test_calibrated_default_lands_within_the_reported_spread(tmp_path):
    """One compression run with the default (calibrated) root model on one verification seed lies
    within the seed-to-seed spread the campaign reported."""
    from model.parameters import load_root_model
    from model.scenarios.uniaxial_compression import CompressionSettings, run_compression_test
    import numba
    numba.set_num_threads(1)
    root = load_root_model()
    # the committed calibrated model is the loader's default
    assert root.name == "astragalus_root_calibrated", root.source_path
    cal = root.meta["calibration"]
    s = dict(cal["settings"])
    seed = cal["verification_seeds"][0]
    res = run_compression_test(root, CompressionSettings(**s, seed=seed))
    for r, got in (("F_R", res.F_R_N), ("L", res.L_mm)):
        v = cal["verification"][r]
        lo = min(v["min"], v["mean"] - 2 * v["sd"])
        hi = max(v["max"], v["mean"] + 2 * v["sd"])
        assert lo <= got <= hi, f"{r} = {got:.5g} outside the reported spread [{lo:.5g}, {hi:.5g}]"
