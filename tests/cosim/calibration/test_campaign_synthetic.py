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
    # three seed sets, kept apart
    ss = res["seed_sets"]
    assert ss["design"] == [0, 1, 2, 3, 4]
    assert ss["verification"] == [100, 101, 102, 103, 104, 105]
    assert ss["correction"] == list(range(5, 5 + len(ss["correction"])))
    assert 3 <= len(ss["correction"]) <= 12 and res["correction"]["rule"]["n"] == len(ss["correction"])
    assert not (set(ss["design"]) | set(ss["correction"])) & set(ss["verification"])
    cor = res["correction"]
    assert all(set(rd["table"]["seed"]) == set(ss["correction"]) for rd in cor["rounds"])
    # pooled bias correction: each aim is the target less the mean bias of the rounds before
    T = res["targets"]
    for k, rd in enumerate(cor["rounds"]):
        for r in ("F_R", "L"):
            assert rd["bias"][r] == pytest.approx(rd["stats"][r]["mean"] - rd["stats"][r]["predicted"])
            if k:
                pooled = sum(q["bias"][r] for q in cor["rounds"][:k]) / k
                assert rd["aim"][r] == pytest.approx(T[r] - pooled)
    fin = cor["final"]
    if fin["kind"] == "pooled":
        n = len(cor["rounds"])
        assert n == cfg(out).refine + 1 and fin["round"] == n + 1
        for r in ("F_R", "L"):
            assert fin["aim"][r] == pytest.approx(T[r] - sum(q["bias"][r] for q in cor["rounds"]) / n)
    else:
        assert all(abs(fin["stats"][r]["error_percent"]) <= 0.5 for r in ("F_R", "L"))
    # the rule: the chosen n_c meets z cv sqrt(1/(n_c R) + 1/n_v) <= goal where that is possible
    R = cor["rule"]["rounds"]
    for r, p in cor["rule"]["per_response"].items():
        if p["needed"] <= 12:
            assert p["cv_percent"] * (1 / (cor["rule"]["n"] * R) + 1 / 6) ** 0.5 <= p["goal_percent"] + 1e-12
    ver = res["verification"]
    assert list(ver["table"]["seed"]) == ss["verification"]
    assert ver["natural"] == cor["final"]["natural"]
    for r in ("F_R", "L"):
        s = ver["stats"][r]
        assert s["n"] == 6 and s["sd"] > 0 and s["min"] <= s["mean"] <= s["max"]
        assert s["ci_low"] < s["mean"] < s["ci_high"]
        # a t interval: 2.571 sem either side for 5 degrees of freedom
        assert s["ci_high"] - s["mean"] == pytest.approx(2.5706 * s["sd"] / 6 ** 0.5, rel=1e-4)
        h = ver["holds"][r]
        assert h["ci_contains_target"] == (s["ci_low"] <= T[r] <= s["ci_high"])
        assert h["mean_within_goal"] == (abs(s["error_percent"]) <= 1.5)
        assert h["holds"] == (h["ci_contains_target"] and h["mean_within_goal"])
    assert ver["accepted"] == all(h["holds"] for h in ver["holds"].values())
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
    assert cal["verification"]["F_R"]["mean"] == res["verification"]["stats"]["F_R"]["mean"]
    assert cal["verification"]["L"]["ci_high"] == res["verification"]["stats"]["L"]["ci_high"]
    assert cal["verification_seeds"] == res["seed_sets"]["verification"] == cal["seed_sets"]["verification"]
    assert cal["correction_seeds"] == res["seed_sets"]["correction"]
    assert cal["design_seeds"] == res["seed_sets"]["design"]
    fin = res["correction"]["final"]["natural"]
    assert m.bond["bond_radius_m"] == pytest.approx(fin["E"] * 1e-3)
    assert m.materials == load_root_model("astragalus_root_base").materials
    summ = json.loads((out / "campaign.json").read_text())
    assert summ["n_runs"] == res["n_runs"] and summ["correction"]["final_round"] == res["correction"]["final"]["round"]
    text = (out / "report.md").read_text()
    for h in ("## 1. Screening levels", "## 2. Plackett-Burman", "## 3. Steepest ascent", "## 4. Box-Behnken",
              "## 5. Desirability", "## 6. Verification on unseen packings", "Lack of Fit", "Pure Error", "figures/pareto_F_R.png",
              "figures/ascent_error.png", "figures/verification.png", "figures/contour_F_R_"):
        assert h in text, h
    assert PROVENANCE_BEGIN in text and PROVENANCE_BEGIN not in report_body(text)
    assert "OUT/astragalus_root_calibrated.json" in report_body(text)
    for t in ("screening", "ascent", "box_behnken", "correction", "verification"):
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


class _ShiftVerification:
    """An executor that returns other responses for the verification seeds (and only those)."""

    def __init__(self, inner, seeds, factor):
        self.inner, self.seeds, self.factor = inner, set(seeds), factor
        self.slots = getattr(inner, "slots", 1)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def run(self, items, store, desc=""):
        recs = self.inner.run(items, store, desc=desc)
        out = []
        for item, rec in zip(items, recs):
            if int(item["seed"]) in self.seeds:
                rec = dict(rec, result=dict(rec["result"], F_R=rec["result"]["F_R"] * self.factor,
                                            L=rec["result"]["L"] / self.factor))
            out.append(rec)
        return out


def test_verification_seeds_never_enter_a_fit(serial, tmp_path):
    """What the verification runs return changes the reported verification and nothing else."""
    out, res = serial
    ver_seeds = res["seed_sets"]["verification"]
    ex = _ShiftVerification(SerialExecutor(progress=False), ver_seeds, 1.1)
    res2 = cp.run_campaign(cfg(tmp_path), ex, command="test", log=lambda m: None)
    assert res2["correction"]["final"]["natural"] == res["correction"]["final"]["natural"]
    assert res2["surface"]["table"][["F_R", "L"]].equals(res["surface"]["table"][["F_R", "L"]])
    for a, b in zip(res["correction"]["rounds"], res2["correction"]["rounds"]):
        assert a["stats"] == b["stats"] and a["natural"] == b["natural"]
    assert res2["correction"]["pooled_bias"] == res["correction"]["pooled_bias"]
    assert res2["seed_sets"] == res["seed_sets"]
    for r, f in (("F_R", 1.1), ("L", 1 / 1.1)):
        assert res2["verification"]["stats"][r]["mean"] == pytest.approx(f * res["verification"]["stats"][r]["mean"])
    from model.parameters import load_root_model
    a = load_root_model(out / "astragalus_root_calibrated.json")
    b = load_root_model(tmp_path / "astragalus_root_calibrated.json")
    assert a.bond == b.bond
    assert b.meta["calibration"]["verification"]["F_R"]["mean"] != a.meta["calibration"]["verification"]["F_R"]["mean"]
    # and the shifted verification is what the report says
    assert f"{res2['verification']['stats']['F_R']['mean']:.5g}" in (tmp_path / "report.md").read_text()


def test_seed_sets_must_not_overlap(tmp_path):
    with pytest.raises(cp.CampaignError, match="verification seeds .* overlap"):
        cp.run_campaign(cfg(tmp_path, verification_seed0=3), SerialExecutor(progress=False), log=lambda m: None)


@pytest.mark.parametrize("cv, n_expected", [((1.0, 1.0), 3), ((2.0, 2.4), 3), ((2.0, 3.0), 4),
                                             ((2.0, 3.4), 12), ((3.2, 3.9), 6)])
def test_number_of_correction_seeds_follows_the_design_scatter(tmp_path, cv, n_expected):
    """n_c: the smallest number with z cv sqrt(1/(n_c R) + 1/n_v) <= goal (at least 3, at most 12);
    where no n_c can reach it (cv / sqrt(n_v) > goal), as many as verification seeds."""
    camp = cp.Campaign(cfg(tmp_path), SerialExecutor(progress=False), log=lambda m: None)
    srf = {"scatter": {"F_R": {"cv_percent": cv[0]}, "L": {"cv_percent": cv[1]}}}
    rule = camp.correction_count(srf)
    assert rule["n"] == n_expected
    for r, p in rule["per_response"].items():
        sd = p["cv_percent"] * (1 / (rule["n"] * rule["rounds"]) + 1 / 6) ** 0.5
        assert p["sd_of_verified_error_percent"] == pytest.approx(sd)
        assert 0 < p["probability_within_goal"] <= 1
