"""The reduced mill's calibration from DEM kinetics bins (model.scenarios.mill.kinetics): the
hold-up table recovers the rates it was made from (S and D by hold-up, the specific power by
coarse share), fills what a speed did not reach with the donor speed's shape, and refuses
runs that give it nothing."""
import math

import numpy as np
import pytest

from model.scenarios.mill.kinetics import (MIN_BINS_PER_NODE, batch_grinding_from_rates,
                                           hold_up_table)
from model.validation import ParameterError

K = 4
NAMES = ("a", "b", "c", "fines")
BIN_S = 1e-3


def coarse_share(M):
    """The coarse share falling with the hold-up, as in a batch: 0.9 full, 0 empty."""
    return min(0.9, 0.9 * (M / 0.025) ** 1.5)


def power(scale):
    """A specific power rising with the coarse share (an invented law to recover)."""
    return lambda f: scale * 4e4 * (1.0 + 2.0 * f)


def bins_with(rates_of, holds, t0=0.1, power_of=power(1.0)):
    """1 ms bins at these hold-ups (kg) whose realised S and D are rates_of(M) and whose
    specific power is power_of(coarse share)."""
    out = []
    for i, M in enumerate(holds):
        S, D, _ = rates_of(M)
        f = coarse_share(M)
        c = power_of(f)
        ck = np.array([f] + [(1.0 - f) * x for x in (0.5, 1 / 6, 1 / 3)]) * M * BIN_S
        out.append(dict(t0_s=t0 + i * BIN_S, duration_s=BIN_S, class_kg_s=ck.tolist(),
                        broken_kg=(np.asarray(S) * ck).tolist(), passed_kg=D * ck[-1],
                        energy_J=c * M * BIN_S, removed_kg=0.0, impacts=0,
                        selection_kg=[0.0] * K))
    return out


def law(scale):
    """Rates falling with the hold-up as M^-0.2 (an invented law to recover)."""
    return lambda M: (scale * np.array([20.0, 8.0, 5.0, 0.0]) * (M / 0.01) ** -0.2,
                      scale * 27.0 * (M / 0.01) ** -0.2, scale * 5e4 * (M / 0.01) ** -0.2)


def test_the_table_recovers_the_rates_and_carries_the_donor_shape_where_a_speed_did_not_reach():
    wide = np.geomspace(3e-4, 2.5e-2, 400)         # the long run: from a full chamber to empty
    narrow = np.geomspace(1.2e-2, 2.5e-2, 200)     # a short run: only the full chamber
    early = bins_with(law(5.0), [2e-3] * 50, t0=0.0)   # before the window: left out
    tab, prov = hold_up_table({2840.0: bins_with(law(1.0), wide),
                               1500.0: early + bins_with(law(0.3), narrow, power_of=power(0.3))},
                              0.06, NAMES, power_from_s=0.06)
    assert prov["donor_speed_rpm"] == 2840.0
    i15, i28 = 0, 1
    M = tab.hold_up_kg
    # where measured, each node holds the pooled rate of its group, within its spread of M
    for i, sc in ((i28, 1.0), (i15, 0.3)):
        for j in np.flatnonzero(tab.measured[i]):
            S, D, _ = law(sc)(M[j])
            assert tab.screen_rate_per_s[i, j] == pytest.approx(D, rel=0.05)
            np.testing.assert_allclose(tab.selection_per_s[i, j], S, rtol=0.05)
        # the power by coarse share, at the groups' midpoints
        for j in np.flatnonzero(tab.power_measured[i]):
            assert tab.specific_power_W_kg[i, j] == pytest.approx(power(sc)(tab.coarse_share[j]), rel=0.06)
    assert tab.measured[i28].sum() > tab.measured[i15].sum() >= 1
    assert not tab.measured[i15, 0]
    # the slow speed, below what it reached: its edge value x the donor's shape (the law's)
    S, D, _ = law(0.3)(M[0])
    assert tab.screen_rate_per_s[i15, 0] == pytest.approx(D, rel=0.1)
    np.testing.assert_allclose(tab.selection_per_s[i15, 0, :3], S[:3], rtol=0.1)
    assert np.all(tab.selection_per_s[..., -1] == 0.0)
    # and at coarse shares it never had, the donor's shape of the power too
    lo = int(np.flatnonzero(~tab.power_measured[i15])[0])
    assert tab.specific_power_W_kg[i15, lo] == pytest.approx(power(0.3)(tab.coarse_share[lo]), rel=0.1)
    # into a model: the rest row added, and its rates are the table's
    rows = [(1500.0, dict(selection_per_s=np.ones(K), screen_rate_per_s=1.0, specific_power_W_kg=1.0)),
            (2840.0, dict(selection_per_s=np.ones(K), screen_rate_per_s=1.0, specific_power_W_kg=1.0))]
    b = np.zeros((K, K))
    b[1:, 0], b[2:, 1], b[3, 2] = [0.5, 0.1, 0.4], [0.2, 0.8], 1.0
    model = batch_grinding_from_rates(NAMES, b, rows, hold_up=tab)
    assert model.hold_up.selection_per_s.shape == (3, M.size, K)
    assert model.rates(2840.0, 3e-3)[1] == pytest.approx(law(1.0)(3e-3)[1], rel=0.1)
    assert model.rates(2840.0, 3e-3, 0.5)[2] == pytest.approx(power(1.0)(0.5), rel=0.06)
    assert model.rates(0.0, 3e-3)[1] == 0.0


def test_a_class_too_thin_in_a_group_takes_the_nearest_groups_rate():
    wide = np.geomspace(1e-3, 2e-2, 300)
    bins = bins_with(law(1.0), wide)
    for b in bins:
        if np.sum(b["class_kg_s"]) / BIN_S < 3e-3:          # class a gone at low hold-up
            b["class_kg_s"][0] = 0.0
            b["broken_kg"][0] = 0.0
    tab, _ = hold_up_table({2840.0: bins}, 0.0, NAMES)
    low = int(np.flatnonzero(tab.measured[0])[0])
    assert np.isfinite(tab.selection_per_s[0, low, 0]) and tab.selection_per_s[0, low, 0] > 0


def test_runs_without_enough_bins_at_a_speed_are_refused():
    few = bins_with(law(1.0), [1e-2] * (MIN_BINS_PER_NODE - 1))
    wide = bins_with(law(1.0), np.geomspace(1e-3, 2e-2, 300))
    with pytest.raises(ParameterError, match="1500 r/min"):
        hold_up_table({1500.0: few, 2840.0: wide}, 0.0, NAMES)
    with pytest.raises(ParameterError, match="no kinetics bins"):
        hold_up_table({2840.0: wide}, 10.0, NAMES)
