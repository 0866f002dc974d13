"""The mill studies' own logic (the runs themselves are in tests/scenarios, slow)."""
import math

import pytest

from cosim.studies.mill_resolution import powder_elements
from cosim.studies.mill_sweep import write_sweep, plot_sweep, read_series


@pytest.mark.parametrize("size_m, r_m, expected", [
    (3e-3, 1.5e-3, 1),      # one element is a 3 mm fragment
    (3e-3, 1.0e-3, 3),      # (3 / 2)^3 = 3.375 elements of 2 mm
    (3e-3, 0.5e-3, 27),     # exactly 27 elements of 1 mm (no round-off loss)
    (1e-3, 1.5e-3, 1),      # never less than one element
])
def test_powder_is_the_same_size_at_every_resolution(size_m, r_m, expected):
    k = powder_elements(size_m, r_m)
    assert k == expected
    # k elements are at most the powder size, k + 1 are larger
    assert 2 * r_m * k ** (1 / 3) <= size_m * (1 + 1e-9) or k == 1
    assert 2 * r_m * (k + 1) ** (1 / 3) > size_m


def test_sweep_table_and_plot(tmp_path):
    rows = [dict(rotor_speed_rpm=r, eta=e, mean_power_W=p, duration_s=0.1)
            for r, e, p in ((1500, 0.1, 300.0), (2840, 0.3, 900.0))]
    write_sweep(rows, tmp_path)
    s = read_series(tmp_path / "sweep.csv")
    assert list(s["rotor_speed_rpm"]) == [1500, 2840]
    assert math.isclose(s["mean_power_W"][1], 900.0)
    plot_sweep(rows, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").stat().st_size > 1000


def test_sweep_averages_seeds_and_reuses_finished_runs(tmp_path):
    """Runs already in runs.csv (same speed, seed, duration, element size, batch) are not
    run again; each speed's row is the mean over its seeds, with the spread."""
    from cosim.studies.mill_sweep import sweep
    from model.scenarios.hammer_mill import DEFAULT_ELEMENT_RADIUS_M
    keys = ("eta", "eta_discharged", "mean_power_W", "energy_J")
    runs = []
    for rpm, seed, eta, p in ((1500, 0, 0.1, 300.0), (1500, 1, 0.2, 500.0),
                              (2840, 0, 0.5, 800.0), (2840, 1, 0.7, 1000.0)):
        runs.append(dict(rotor_speed_rpm=rpm, seed=seed, eta=eta, eta_discharged=eta / 2,
                         mean_power_W=p, energy_J=p * 0.2, duration_s=0.2,
                         element_radius_m=DEFAULT_ELEMENT_RADIUS_M, n_segments=5))
    write_sweep(runs, tmp_path, "runs.csv")
    rows = sweep([1500, 2840], 0.2, tmp_path, seeds=(0, 1), progress=False)  # runs nothing
    assert [r["rotor_speed_rpm"] for r in rows] == [1500, 2840]
    assert rows[0]["eta"] == pytest.approx(0.15) and rows[1]["mean_power_W"] == pytest.approx(900.0)
    assert rows[1]["mean_power_W_sd"] == pytest.approx(math.sqrt(2) * 100.0)
    assert all(r["n_seeds"] == 2 for r in rows) and "seed" not in rows[0]
    s = read_series(tmp_path / "sweep.csv")
    assert list(s["eta"]) == pytest.approx([0.15, 0.6])
    assert not any(p.name.startswith("rpm_") for p in tmp_path.iterdir())
    assert set(keys) <= set(rows[0])
