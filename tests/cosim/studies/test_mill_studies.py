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
