"""The doe command line: results, files, plots and clean errors (exit 2, no traceback)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.calibration import doe
from cosim.calibration.analysis import fit_response_surface, paper_table, plackett_burman_analysis, read_runs_csv

ROOT = Path(__file__).resolve().parents[3]
BBD = str(paper_table("bbd_runs.csv"))
PB = str(paper_table("pb_runs.csv"))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "cosim.calibration.doe", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_analyse_bbd_subprocess_json(tmp_path):
    out = tmp_path / "bbd.json"
    r = run_cli("analyse", "--design", "bbd", "--runs", BBD, "--factors", "A,B,D,E",
                "--responses", "F_R,L", "--json", str(out))
    assert r.returncode == 0, r.stderr
    assert "Lack of Fit" in r.stdout and "Pure Error" in r.stdout and "Cor Total" in r.stdout
    res = json.loads(out.read_text())["responses"]
    fit = fit_response_surface(read_runs_csv(BBD), ["A", "B", "D", "E"], "F_R", "quadratic")
    j = res["F_R"]
    assert j["model_type"] == "quadratic"
    assert j["residual"]["df"] == 14 and j["pure_error"]["df"] == 4 and j["lack_of_fit"]["df"] == 10
    assert j["pure_error"]["ss"] == pytest.approx(342.0)
    assert j["lack_of_fit"]["ss"] == pytest.approx(j["residual"]["ss"] - j["pure_error"]["ss"])
    assert j["model"]["ss"] + j["residual"]["ss"] == pytest.approx(j["cor_total"]["ss"])
    terms = {t["term"]: t for t in j["terms"]}
    assert set(terms) == set(fit.term_names[1:])
    assert terms["E"]["f"] == pytest.approx(fit.anova.loc["E", "f"])
    for key in ("r2", "adj_r2", "pred_r2", "adeq_precision"):
        assert j[key] == pytest.approx(fit.stats[key])
    assert len(j["coefficients_coded"]) == 15 and len(j["coefficients_natural"]) == 15
    assert {"term", "ss", "df", "ms", "f", "p"} <= set(j["terms"][0])


def test_analyse_pb_in_process_with_plots(tmp_path, capsys):
    rc = doe.main(["analyse", "--design", "pb", "--runs", PB, "--factors", "A,B,C,D,E",
                   "--responses", "F_R", "--json", str(tmp_path / "pb.json"), "--plots", str(tmp_path)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "dummy columns of the standard 12-run" in text
    assert (tmp_path / "pareto_F_R.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    j = json.loads((tmp_path / "pb.json").read_text())["responses"]["F_R"]
    ref = plackett_burman_analysis(read_runs_csv(PB), list("ABCDE"), "F_R")
    assert j["model_type"] == "linear"
    assert j["screening"]["error_df"] == 6
    assert j["residual"]["ss"] == pytest.approx(j["screening"]["error_ss"])
    eff = {e["term"]: e for e in j["screening"]["effects"]}
    assert eff["E"]["effect"] == pytest.approx(ref.effects.set_index("term").loc["E", "effect"])


def test_response_surface_plots(tmp_path):
    from cosim.calibration.plots import contour_plot, surface_plot

    fit = fit_response_surface(read_runs_csv(BBD), ["A", "B", "D", "E"], "F_R", "quadratic")
    for fn in (contour_plot, surface_plot):
        p = fn(fit, "A", "E", tmp_path / f"{fn.__name__}.png", hold={"B": 9.28e6, "D": 8.55e6}, n=15)
        assert p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size > 5000
    with pytest.raises(ValueError, match="Z"):
        contour_plot(fit, "A", "Z", tmp_path / "x.png")


def test_optimise_subprocess(tmp_path):
    r = run_cli("optimise", "--runs", BBD, "--factors", "A,B,D,E", "--target", "F_R=1451.8",
                "--target", "L=4.43", "--range", "A=4.55e6:6.25e6", "--range", "B=9.15e6:9.41e6",
                "--fix", "D=8.55e6", "--range", "E=0.635:0.645", "--starts", "8",
                "--json", str(tmp_path / "opt.json"))
    assert r.returncode == 0, r.stderr
    assert "PI" in r.stdout and "desirability" in r.stdout
    best = json.loads((tmp_path / "opt.json").read_text())["solutions"][0]
    assert abs(best["predicted"]["F_R"] - 1451.8) / 1451.8 < 1e-3
    assert best["factors"]["D"] == 8.55e6
    assert 0.635 <= best["factors"]["E"] <= 0.645


def test_design_commands(tmp_path, capsys):
    out = tmp_path / "bbd.csv"
    assert doe.main(["design", "--type", "bbd", "--factors", "A=4.55e6:6.25e6,B=9.15e6:9.41e6,D=8e6:9.1e6,E=0.625:0.645",
                     "--centre", "5", "--randomise", "--seed", "11", "--out", str(out)]) == 0
    sheet = pd.read_csv(out, comment="#")
    assert len(sheet) == 29 and (sheet[["A_coded", "B_coded", "D_coded", "E_coded"]] == 0).all(axis=1).sum() == 5
    assert sorted(sheet.std_order) == list(range(1, 30)) and list(sheet.std_order) != list(range(1, 30))
    assert set(sheet.A) == {4.55e6, 5.40e6, 6.25e6}
    out2 = tmp_path / "bbd2.csv"
    doe.main(["design", "--type", "bbd", "--factors", "A=4.55e6:6.25e6,B=9.15e6:9.41e6,D=8e6:9.1e6,E=0.625:0.645",
              "--centre", "5", "--randomise", "--seed", "11", "--out", str(out2)])
    assert out.read_text() == out2.read_text()
    assert doe.main(["design", "--type", "ccd", "--factors", "A=0:1,B=0:1,C=0:1", "--alpha", "face",
                     "--centre", "6", "--out", str(tmp_path / "ccd.csv")]) == 0
    assert len(pd.read_csv(tmp_path / "ccd.csv", comment="#")) == 8 + 6 + 6
    assert doe.main(["design", "--type", "pb", "--factors", "A=0:1,B=0:1,C=0:1,D=0:1,E=0:1",
                     "--n-runs", "12", "--out", str(tmp_path / "pb.csv")]) == 0
    pbs = pd.read_csv(tmp_path / "pb.csv", comment="#")
    X = pbs.filter(like="_coded").to_numpy()
    assert X.shape == (12, 11) and np.array_equal(X.T @ X, 12 * np.eye(11))
    assert doe.main(["design", "--type", "factorial", "--factors", "A=0:1,B=0:1,C=0:1,D=0:1",
                     "--fraction", "a b c abc", "--out", str(tmp_path / "ff.csv")]) == 0
    assert len(pd.read_csv(tmp_path / "ff.csv", comment="#")) == 8
    assert doe.main(["design", "--type", "ascent", "--runs", PB, "--factors", "A,B,D,E", "--response", "F_R",
                     "--base", "E", "--step-coded", "0.5", "--steps", "4", "--fix", "C=6.7e6",
                     "--out", str(tmp_path / "path.csv")]) == 0
    path = pd.read_csv(tmp_path / "path.csv")
    assert len(path) == 5 and (path.C == 6.7e6).all()
    np.testing.assert_allclose(np.diff(path.E_coded), 0.5)
    np.testing.assert_allclose(np.diff(path.E), 0.5 * 0.025)


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    text = paper_table("bbd_runs.csv").read_text()
    (d / "nonnum.csv").write_text(text.replace("1444.6", "n/a", 1))
    lines = text.splitlines()
    (d / "novar.csv").write_text("\n".join(
        [lines[0], lines[1]] + [",".join(c if i != 3 else "8.55e6" for i, c in enumerate(l.split(",")))
                                for l in lines[2:]]) + "\n")
    return d


@pytest.mark.parametrize("case", ["missing", "nonnumeric", "novariation", "too_few_runs"])
def test_cli_bad_input_exit_2(bad_files, case):
    args = {
        "missing": ["--runs", BBD, "--factors", "A,B,C,E", "--responses", "F_R", "--design", "bbd"],
        "nonnumeric": ["--runs", str(bad_files / "nonnum.csv"), "--factors", "A,B,D,E", "--responses", "F_R",
                       "--design", "bbd"],
        "novariation": ["--runs", str(bad_files / "novar.csv"), "--factors", "A,B,D,E", "--responses", "F_R",
                        "--design", "bbd"],
        "too_few_runs": ["--runs", PB, "--factors", "A,B,C,D,E", "--responses", "F_R", "--design", "pb",
                         "--model", "quadratic"],
    }[case]
    expect = {"missing": "C", "nonnumeric": "'F_R', data row 13: value 'n/a'", "novariation": "factor 'D'",
              "too_few_runs": "12 runs"}[case]
    r = run_cli("analyse", *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    err = [l for l in r.stderr.splitlines() if l.startswith("error:")]
    assert err and expect in err[0], r.stderr


def test_python_api_errors_are_value_errors(bad_files):
    with pytest.raises(ValueError, match="data row 13"):
        fit_response_surface(read_runs_csv(bad_files / "nonnum.csv"), ["A", "B", "D", "E"], "F_R")
    assert doe.main(["analyse", "--design", "bbd", "--runs", "nope.csv", "--factors", "A", "--responses", "F_R"]) == 2
