"""The statistics of the workflow against references: Holm against statsmodels, the
boundary-corrected LRT against a Monte Carlo of a constrained fit, the held-out rule."""
import numpy as np
import pytest
from statsmodels.stats.multitest import multipletests

from cosim.discrepancy.stats import ALPHA, holm, lrt_p
from cosim.discrepancy.workflow import held_out_conditions


def test_holm_matches_statsmodels():
    rng = np.random.default_rng(0)
    for _ in range(40):
        p = np.concatenate([rng.uniform(0, 1, 20), rng.uniform(0, 1e-4, rng.integers(0, 4))])
        ours = holm(p, ALPHA)
        ref = multipletests(p, alpha=ALPHA, method="holm")[0]
        assert np.array_equal(ours, ref)


def test_boundary_corrected_lrt_is_calibrated():
    """theta >= 0 estimated from n draws of N(theta, 1) under theta = 0: the LRT statistic is
    max(0, sqrt(n) mean)^2, a 50:50 mixture of chi2_0 and chi2_1."""
    rng = np.random.default_rng(1)
    z = rng.standard_normal(400_000)
    stat = np.maximum(z, 0.0) ** 2
    p = lrt_p(stat, 1)
    for a in (0.05, 0.01):
        assert np.mean(p < a) == pytest.approx(a, rel=0.05)
    # two parameters on the boundary: 1/4 chi2_0 + 1/2 chi2_1 + 1/4 chi2_2
    z2 = rng.standard_normal((200_000, 2))
    s2 = np.sum(np.maximum(z2, 0) ** 2, axis=1)
    p2 = lrt_p(s2, 2)
    assert np.mean(p2 < 0.05) == pytest.approx(0.05, rel=0.05)
    assert lrt_p(0.0, 1) == 1.0


def _obs(direction, d, v):
    return dict(experiment="compression", feature="F_R_N",
                condition=dict(direction=direction, diameter_mm=d, length_mm=2.68 * d,
                               loading_speed_mm_s=v))


def test_held_out_conditions_are_bracketed_interpolations():
    obs = [_obs("axial", 7, 0.1), _obs("axial", 7, 1), _obs("axial", 7, 10),
           _obs("radial", 7, 0.1), _obs("radial", 7, 10), _obs("axial", 10.5, 0.1)]
    held = held_out_conditions(obs)
    assert held == [("compression", "axial", 7, 2.68 * 7, 1)]        # the interior speed
    assert held_out_conditions(obs[3:] + obs[:1]) == []              # nothing is bracketed
    rest = [o for o in obs if ("compression", *o["condition"].values()) not in held]
    for k in ("direction", "diameter_mm", "loading_speed_mm_s"):
        every = {o["condition"][k] for o in obs}
        left = {o["condition"][k] for o in rest}
        assert min(every, key=str) in left and max(every, key=str) in left
    assert held == held_out_conditions(list(reversed(obs)))  # independent of the file order
