"""The whole campaign logic on the analytic stand-in runner: serial, process pool and Dask give
the same stored results and the same report."""

import json
from pathlib import Path

import pytest

from cosim.calibration import campaign as cp
from cosim.calibration.executor import DaskExecutor, LocalPoolExecutor, RunStore, SerialExecutor, run_key
from cosim.calibration.report import PROVENANCE_BEGIN, report_body


def cfg(out, **kw):
    kw = {"figures": False, **kw}
    return cp.CampaignConfig(out=str(out), runner="synthetic", preset="tiny", **cp.PRESETS["tiny"], **kw)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    res = cp.run_campaign(cfg(out), SerialExecutor(progress=False), command="test", log=lambda m: None)
    return out, res


def test_procedure(serial):
    out, res = serial
    T = res["targets"]
    assert T["F_R"] == pytest.approx(1451.8 * (5 / 14) ** 2) and T["L"] == pytest.approx(4.43 * 10 / 37.5)
    pb = res["pb"]
    assert len(pb["table"]) == 12 and set(pb["table"]["seed"]) == {0}
    assert set(pb["analyses"]["F_R"].dummy_effects.term) == {f"d{i}" for i in range(1, 7)}
    # the stand-in's weak factors are screened out and fixed at their centre
    assert {"A", "D", "E"} <= set(pb["significant"]) and "B" not in pb["chosen"]
    assert pb["fixed"]["B"] == pytest.approx(5e10)
    assert 3 <= len(pb["chosen"]) <= 4
    asc = res["ascent"]
    err = list(asc["table"]["error"])
    assert asc["best"] == err.index(min(err))
    assert "turned up" in asc["stop_reason"] and err[-1] > err[asc["best"]]
    assert all(err[i + 1] <= err[i] for i in range(asc["best"]))  # it went downhill up to the best
    srf = res["surface"]
    k = len(srf["chosen"])
    assert len(srf["table"]) == {3: 12, 4: 24}[k] + 5
    assert sorted(srf["table"].loc[srf["is_centre"], "seed"]) == [0, 1, 2, 3, 4]
    assert set(srf["table"].loc[~srf["is_centre"], "seed"]) == {0, 1, 2, 3, 4}
    centre0 = srf["table"].loc[srf["is_centre"] & (srf["table"].seed == 0), "key"].iloc[0]
    assert centre0 == asc["table"]["key"].iloc[asc["best"]]        # the best step is reused
    for fit in srf["fits"].values():
        assert fit.model_type == "quadratic"
        assert {"Lack of Fit", "Pure Error"} <= set(fit.anova.index) and fit.anova.loc["Pure Error", "df"] == 4
    ver = res["verification"]
    assert ver["seeds"] == [5, 6, 7]
    for r in ("F_R", "L"):
        s = ver["final"]["stats"][r]
        assert abs(s["error_percent"]) <= cfg(out).accept_percent[r]
        assert s["sd"] > 0 and s["min"] <= s["mean"] <= s["max"]
    assert all(ver["accepted"].values())
    # run accounting
    used = [k for v in res["used"].values() for k in v]
    assert res["n_runs"] == len(set(used)) and set(used) <= set(RunStore(out).keys())


def test_outputs(serial):
    out, res = serial
    from model.parameters import load_root_model
    p = out / "astragalus_root_calibrated.json"
    assert res["params_path"] == str(p) and p.is_file()
    m = load_root_model(p)
    assert m.name == "astragalus_root_calibrated"
    cal = m.meta["calibration"]
    assert cal["targets_measured"] == {"F_R": 1451.8, "L": 4.43}
    assert cal["git"]["commit"] and cal["date_utc"] and len(cal["screening"]) == 12
    assert cal["verification"]["F_R"]["mean"] == res["verification"]["final"]["stats"]["F_R"]["mean"]
    fin = res["verification"]["final"]["natural"]
    assert m.bond["bond_radius_m"] == pytest.approx(fin["E"] * 1e-3)
    assert m.materials == load_root_model("astragalus_root_base").materials
    summ = json.loads((out / "campaign.json").read_text())
    assert summ["n_runs"] == res["n_runs"] and summ["verification"]["final_round"] == res["verification"]["final"]["round"]
    text = (out / "report.md").read_text()
    for h in ("## 1. Screening levels", "## 2. Plackett-Burman", "## 3. Steepest ascent", "## 4. Box-Behnken",
              "## 5. Desirability", "Lack of Fit", "Pure Error", "figures/pareto_F_R.png",
              "figures/ascent_error.png", "figures/verification.png", "figures/contour_F_R_"):
        assert h in text, h
    assert PROVENANCE_BEGIN in text and PROVENANCE_BEGIN not in report_body(text)
    assert "OUT/astragalus_root_calibrated.json" in report_body(text)
    for t in ("screening", "ascent", "box_behnken", "verification"):
        assert (out / "tables" / f"{t}.csv").is_file()


def _same(a: Path, b: Path):
    assert report_body((a / "report.md").read_text()) == report_body((b / "report.md").read_text())
    assert (a / "campaign.json").read_text() == (b / "campaign.json").read_text()


def test_process_pool_same_report_with_figures(serial, tmp_path):
    out, _ = serial
    with LocalPoolExecutor(2, progress=False) as ex:
        res = cp.run_campaign(cfg(tmp_path, figures=True), ex, log=lambda m: None)
    _same(out, tmp_path)
    for name in ("pareto_F_R", "pareto_L", "ascent_error", "verification"):
        assert (tmp_path / "figures" / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    assert len(list((tmp_path / "figures").glob("contour_*.png"))) == 2 * {3: 3, 4: 6}[len(res["surface"]["chosen"])]


def test_dask_local_cluster_same_results(serial, tmp_path):
    from distributed import Client, LocalCluster
    out, sres = serial
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as lc, \
            Client(lc) as client:
        ex = DaskExecutor(client=client, progress=False)
        cp.run_campaign(cfg(tmp_path), ex, log=lambda m: None)
        assert ex.slots == 2 and ex.executed > 0
    _same(out, tmp_path)
    a, b = RunStore(out), RunStore(tmp_path)
    common = set(a.keys()) & set(b.keys())
    assert common >= {k for v in sres["used"].values() for k in v}
    for k in sorted(common):
        assert a.load(k)["result"] == b.load(k)["result"]


def test_cli_with_scheduler_address(serial, tmp_path, capsys):
    from distributed import LocalCluster
    out, _ = serial
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                      dashboard_address=None) as lc:
        rc = cp.main(["--runner", "synthetic", "--preset", "tiny", "--out", str(tmp_path), "--no-progress",
                      "--no-figures", "--scheduler", lc.scheduler_address])
    assert rc == 0
    assert "report:" in capsys.readouterr().out
    assert "dask.distributed at tcp://" in (tmp_path / "report.md").read_text()
    _same(out, tmp_path)
