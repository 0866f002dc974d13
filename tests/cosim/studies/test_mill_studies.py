"""The mill studies' own logic (the runs themselves are in tests/scenarios, slow)."""
import math

import pytest

from cosim.studies.mill_resolution import resolution_table
from cosim.studies.mill_sweep import write_sweep, plot_sweep, read_series


def _run(r, seed, eta, power):
    return dict(element_radius_m=r, seed=seed, breakage_rate=eta, mean_power_W=power,
                breakage_rate_fragments=0.5, intact_bond_fraction=0.1, wall_s=10.0)


def test_resolution_table_means_sds_and_spread():
    runs = [_run(1.5e-3, 0, 0.30, 1000.0), _run(1.5e-3, 1, 0.34, 1100.0),
            _run(1.0e-3, 0, 0.20, 1000.0), _run(1.0e-3, 1, 0.20, 1100.0)]
    rows, summary = resolution_table(runs, goal=0.15)
    assert [r["element_radius_m"] for r in rows] == [1.5e-3, 1.0e-3]   # coarse to fine
    assert math.isclose(rows[0]["breakage_rate"], 0.32)
    assert math.isclose(rows[0]["breakage_rate_sd"], math.sqrt(0.0008))
    assert math.isclose(rows[0]["breakage_rate_vs_finest"], 0.6)
    assert rows[1]["breakage_rate_vs_finest"] == 0.0
    # eta: (0.32 - 0.20) / 0.26 = 46 %, not within 15 %; power the same at both radii
    assert math.isclose(summary["outputs"]["breakage_rate"]["spread_of_means"], 0.12 / 0.26)
    assert not summary["outputs"]["breakage_rate"]["within_goal"]
    assert summary["outputs"]["mean_power_W"] == dict(spread_of_means=0.0, within_goal=True)


def test_sweep_table_and_plot(tmp_path):
    rows = [dict(rotor_speed_rpm=r, breakage_rate=e, mean_power_W=p, specific_energy_kWh_t=3.0,
                 horizon_s=0.1) for r, e, p in ((1500, 0.1, 300.0), (2840, 0.3, 900.0))]
    write_sweep(rows, tmp_path)
    s = read_series(tmp_path / "sweep.csv")
    assert list(s["rotor_speed_rpm"]) == [1500, 2840]
    assert math.isclose(s["mean_power_W"][1], 900.0)
    plot_sweep(rows, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").stat().st_size > 1000


def test_feed_schedule_is_the_batch_at_the_feed_rate():
    from cosim.studies.mill_sweep import feed_schedule
    s = feed_schedule(2840, 1.0, 0.0263, 1e-3)
    assert s == [[0.0, {"rotor_speed_rpm": 2840.0, "feed_rate_kg_s": 1.0}],
                 [0.027, {"feed_rate_kg_s": 0.0}]]  # rounded up to whole steps
    assert feed_schedule(2000, 0.0, 0.0263, 1e-3) == [[0.0, {"rotor_speed_rpm": 2000.0,
                                                             "feed_rate_kg_s": 0.0}]]


def test_sweep_rows_average_the_seeds():
    from cosim.studies.mill_sweep import mean_rows
    runs = []
    for rpm, seed, eta, p, hc in ((1500, 0, 0.1, 300.0, 4), (1500, 1, 0.2, 500.0, 4),
                                  (2840, 0, 0.5, 800.0, 4), (2840, 1, 0.7, 1000.0, 4),
                                  (2840, 0, 0.6, 900.0, 6)):
        runs.append(dict(rotor_speed_rpm=rpm, feed_rate_kg_s=1.0, feed_mass_kg=0.02, horizon_s=0.2,
                         hammer_count=hc, seed=seed, key="x", breakage_rate=eta, mean_power_W=p,
                         specific_energy_kWh_t=p / 100, energy_J=p * 0.2))
    rows = mean_rows(runs)
    assert len(rows) == 3 and all("seed" not in r for r in rows)
    r = next(r for r in rows if r["rotor_speed_rpm"] == 2840 and r["hammer_count"] == 4)
    assert r["breakage_rate"] == pytest.approx(0.6) and r["n_seeds"] == 2
    assert r["mean_power_W_sd"] == pytest.approx(math.sqrt(2) * 100.0)
    r6 = next(r for r in rows if r["hammer_count"] == 6)
    assert r6["n_seeds"] == 1 and r6["breakage_rate_sd"] == 0.0


@pytest.mark.integration
def test_sweep_through_the_fmu_resumes_and_matches_the_direct_run(fmu_path, tmp_path):
    """A small sweep (2 speeds x 2 hammer counts, one seed, 20 ms) through the real FMU in
    worker processes: CSV and plots; run again, nothing is executed; the direct run of the
    mill's API gives the same outputs."""
    import json
    import subprocess
    import sys
    from tests.conftest import REPO, fmu_env
    args = [sys.executable, "-m", "cosim.studies.mill_sweep", "--rpms", "2000,3500",
            "--horizons", "0.02", "--param", "segment_pool=1", "--param", "hammer_count=4,6",
            "--feed-mass", "0.003", "--fmu", str(fmu_path), "--workers", "2"]
    out = tmp_path / "sweep"
    for k in range(2):
        r = subprocess.run(args + ["--out", str(out)], cwd=REPO, env=fmu_env(),
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        info = json.loads((out / "sweep.json").read_text())
        assert info["runs"] == 4 and info["executed"] == (4 if k == 0 else 0)
    rows = read_series(out / "runs.csv")
    assert sorted(rows["rotor_speed_rpm"]) == [2000, 2000, 3500, 3500]
    assert set(rows["hammer_count"]) == {4, 6}
    assert all(rows["fed_segments"] == 1)
    for f in ("sweep.png", "sweep_eta_time.png", "sweep.csv"):
        assert (out / f).stat().st_size > 1000 or f.endswith(".csv")
    direct = tmp_path / "direct"
    r = subprocess.run(args[:-4] + ["--direct", "--workers", "1", "--rpms", "3500",
                                    "--out", str(direct)], cwd=REPO, env=fmu_env(),
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    d = read_series(direct / "runs.csv")
    for hc in (4, 6):
        i = [k for k in range(4) if rows["rotor_speed_rpm"][k] == 3500 and rows["hammer_count"][k] == hc][0]
        j = [k for k in range(2) if d["hammer_count"][k] == hc][0]
        for name in ("breakage_rate", "energy_J", "mean_power_W", "fed_mass_kg", "intact_bond_fraction"):
            assert d[name][j] == rows[name][i], name


def test_param_values_take_the_fmu_parameters_types():
    """--param values are read as the FMU declares them: strings stay strings (a string
    parameter such as screen_model used to be refused as "could not convert to float")."""
    from cosim.studies.mill_sweep import _param_arg
    got = _param_arg(["screen_model=fragments,fines", "hammer_count=4,6", "tip_clearance_m=0.003"])
    assert got == {"screen_model": ["fragments", "fines"], "hammer_count": [4, 6],
                   "tip_clearance_m": [0.003]}
    assert isinstance(got["hammer_count"][0], int)
    with pytest.raises(ValueError, match="unknown FMU parameter"):
        _param_arg(["rotor_colour=red"])


def test_the_fines_strength_check_refuses_a_strength_factor_out_of_range():
    from cosim.studies.fines_strength_check import check
    from model.validation import ParameterError
    with pytest.raises(ParameterError, match=r"strength_factor = 0.1 is outside the allowed range"):
        check(strength_factor=0.1)


def _study(tmp_path, name, powers, clearance):
    import json
    from cosim.studies.mill_resolution import resolution_table
    runs = [_run(r, s, 0.5, p + 10 * s) for r, p in zip((1.5e-3, 1.0e-3), powers) for s in (0, 1)]
    rows, summary = resolution_table(runs, goal=0.15)
    summary.update(rotor_speed_rpm=2840.0, horizon_s=0.2, seeds=[0, 1], screen_model="fines",
                   params=dict(screen_model=["fines"], tip_clearance_m=[clearance]))
    d = tmp_path / name
    d.mkdir()
    (d / "resolution.json").write_text(json.dumps(dict(summary, rows=rows)))
    return d


def test_compare_puts_studies_side_by_side(tmp_path):
    import json
    from cosim.studies.mill_resolution import compare_studies, main
    a = _study(tmp_path, "c3", (1300.0, 1000.0), 0.003)
    b = _study(tmp_path, "c6", (1000.0, 1000.0), 0.006)
    rows, summary = compare_studies([a, b], tmp_path / "cmp")
    assert [s["label"] for s in summary["studies"]] == ["tip_clearance_m = 0.003",
                                                         "tip_clearance_m = 0.006"]
    # the first study's power means 1305 and 1005 W (seeds +0, +10): spread 300 / 1155
    assert math.isclose(summary["studies"][0]["outputs"]["mean_power_W"]["spread_of_means"],
                        300.0 / 1155.0)
    assert summary["studies"][1]["outputs"]["mean_power_W"]["within_goal"]
    assert len(rows) == 4 and rows[0]["study"] == "tip_clearance_m = 0.003"
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000
    assert json.loads((tmp_path / "cmp" / "compare.json").read_text())["rows"][3]["mean_power_W"] == 1005.0
    # a folder without a finished study is a clear error
    assert main(["--compare", f"{a},{tmp_path / 'none'}", "--out", str(tmp_path / "x")]) == 2
    assert main(["--compare", f"{a},{b}", "--labels", "one", "--out", str(tmp_path / "x")]) == 2
    rows, summary = compare_studies([a, b], tmp_path / "cmp", labels=["3 mm", "6 mm"])
    assert rows[2]["study"] == "6 mm"


def test_resolution_study_refuses_a_parameter_with_several_values(tmp_path):
    from cosim.studies.mill_resolution import resolution_study
    with pytest.raises(ValueError, match="tip_clearance_m: one value per resolution study"):
        resolution_study(tmp_path, params=dict(tip_clearance_m=[0.003, 0.006]))
