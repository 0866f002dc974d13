"""The study's horizon with the reduced mill (cosim.studies.mill_horizon): the command line on
the committed calibration, and the DEM check's plumbing on a record the reduced model wrote
itself (so the check must find no difference)."""
import json

import numpy as np
import pytest

from cosim.studies import mill_horizon
from model.scenarios.mill.fines import KINETICS_BIN_S
from model.scenarios.mill.population_balance import load_reduced


def test_cli_prints_eta_every_5_s_to_30_s_and_writes_its_files(tmp_path, capsys):
    assert mill_horizon.main(["--rotor-speed", "1500", "--until", "30", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "30.0" in text and "specific energy" in text
    info = json.loads((tmp_path / "horizon.json").read_text())
    eta = [r["eta"] for r in info["at"]]
    assert [r["time_s"] for r in info["at"]] == [5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
    assert all(b >= a for a, b in zip(eta, eta[1:])) and 0 < eta[0] < 1
    assert (tmp_path / "horizon.png").stat().st_size > 1000
    assert mill_horizon.main(["--rotor-speed", "9000", "--out", str(tmp_path)]) == 2
    assert "rotor_speed_rpm" in capsys.readouterr().err


def _record_from_the_model(model, rpm, fed, T=0.5, arrive_s=0.05, pulses=None, feed_rate_kg_s=None):
    """A kinetics record as the DEM writes it, made by the reduced model: the batch ``fed``
    over arrive_s, or with ``pulses`` ({bin index: kg}) whole segments put into the chamber
    at those bins (a run fed as the FMU feeds: eta against the mass fed so far)."""
    K = model.n_classes
    x = np.zeros(K + 2)
    bins, times, eta, fed_s = [], [0.0], [0.0], [0.0]
    so_far = 0.0
    n = int(round(T / KINETICS_BIN_S))
    for i in range(n):
        t0 = i * KINETICS_BIN_S
        f = fed / arrive_s if pulses is None and t0 < arrive_s - 1e-12 else 0.0
        if pulses and i in pulses:
            x = x.copy()
            x[0] += pulses[i]
            so_far += pulses[i]
        # mid-bin class masses (the bin mean to second order)
        xm = model.advance(x, 0.5 * KINETICS_BIN_S, rpm, f)
        x1 = model.advance(x, KINETICS_BIN_S, rpm, f)
        bins.append(dict(t0_s=t0, duration_s=KINETICS_BIN_S, impacts=0,
                         energy_J=float(x1[K + 1] - x[K + 1]),
                         broken_kg=[0.0] * K, class_kg_s=list(xm[:K] * KINETICS_BIN_S),
                         passed_kg=float(x1[K] - x[K]), removed_kg=0.0, selection_kg=[0.0] * K))
        x = x1
        if (i + 1) % 10 == 0:
            times.append((i + 1) * KINETICS_BIN_S)
            base = fed if pulses is None else so_far
            eta.append(float(x[K]) / base if base > 0 else 0.0)
            fed_s.append(fed if pulses is None else so_far)
    return dict(rotor_speed_rpm=rpm, seed=0, duration_s=T, fed_mass_kg=fed, bins=bins,
                feed_rate_kg_s=feed_rate_kg_s,
                series=dict(time_s=times, eta=eta, fed_mass_kg=fed_s), classes=list(model.class_names),
                progeny=model.progeny.tolist())


def test_the_dem_check_finds_no_difference_on_a_record_of_the_model_itself(tmp_path):
    """The feed still arriving when the check starts (0.06 s): the state taken at the start
    and the arrivals after it count each kilogram once (the bin that starts at 0.06 s
    counted 1 ms of feed twice, a point of eta here)."""
    model = load_reduced()
    rec = _record_from_the_model(model, 2840.0, 0.0263, arrive_s=0.1)
    (tmp_path / "kinetics_fake.json").write_text(json.dumps(rec))
    chk = mill_horizon.check_against_dem(model, tmp_path, 2840.0)
    assert chk["time_s"][-1] == pytest.approx(0.5)
    assert np.max(np.abs(chk["reduced_mean"] - chk["dem_mean"])) < 5e-3
    assert np.all(chk["dem_retained_mean"] == 0)
    with pytest.raises(Exception, match="no DEM run at 1500"):
        mill_horizon.check_against_dem(model, tmp_path, 1500.0)


def test_the_fed_check_finds_no_difference_on_a_fed_record_of_the_model_itself(tmp_path, capsys):
    """A run fed as the FMU feeds (one segment every 0.2 s), written by the reduced model in
    the DEM's record format: the fed check (from an empty chamber, the DEM's arrivals) finds
    no difference, and the batch check leaves the fed run out."""
    model = load_reduced()
    m_seg, rpm = 0.00526, 2840.0
    # a segment at 0.1, 0.3, 0.5 s
    rec = _record_from_the_model(model, rpm, 3 * m_seg, T=0.6, pulses={100: m_seg, 300: m_seg, 500: m_seg},
                                 feed_rate_kg_s=0.0263)
    rec["seed"] = 7
    (tmp_path / "kinetics_fed.json").write_text(json.dumps(rec))
    out = mill_horizon.check_fed_against_dem(model, tmp_path, rpm)
    assert len(out) == 1 and out[0]["seed"] == 7
    k = np.array(out[0]["time_s"]) >= 0.2
    assert np.max(np.abs(out[0]["reduced_eta"] - out[0]["dem_eta"])[k]) < 0.004
    assert out[0]["reduced_work_J"] == pytest.approx(out[0]["dem_work_J"], rel=0.005)
    assert mill_horizon.check_fed_against_dem(model, tmp_path, 1500.0) is None
    # no batch run here: the CLI still reports the fed check
    assert mill_horizon.main(["--rotor-speed", "2840", "--until", "5", "--check", str(tmp_path),
                              "--out", str(tmp_path / "o")]) == 0
    assert "fed as the FMU feeds it" in capsys.readouterr().out
    assert (tmp_path / "o" / "check_fed.csv").exists()
