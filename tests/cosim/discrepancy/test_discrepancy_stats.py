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


def _fit(name, bic, passes, chi2=0.0, k=2):
    return dict(name=name, bic=bic, passes=passes, chi2=chi2, k=k)


def test_verdict_rules():
    from cosim.discrepancy.stats import decide
    base = _fit("base_refit", 100.0, False, k=1)
    fits = {"base_refit": base, "a": _fit("a", 60.0, True), "b": _fit("b", 90.0, False)}
    assert decide(fits, True)["status"] == "named" and decide(fits, True)["effect"] == "a"
    fits["b"] = _fit("b", 64.0, True)                                   # within 6 of "a"
    v = decide(fits, True)
    assert v["status"] == "ambiguous" and v["candidates"] == ["a", "b"]
    fits = {"base_refit": base, "a": _fit("a", 99.0, False)}
    assert decide(fits, True)["status"] == "unexplained"
    assert decide(fits, False)["status"] == "no_disagreement"


def test_held_out_gate():
    """The held-out gate: not worse than 1.1 x the base re-fit's RMS z, or consistent with
    the noise model; the noise p is the chi^2 tail of the held-out z's, calibrated on N(0,1)."""
    from scipy import stats as st
    from cosim.discrepancy.stats import held_out_noise_p, held_out_not_worse
    z = np.array([1.0, -2.0, 0.5, 1.5])
    assert held_out_noise_p(z) == pytest.approx(st.chi2.sf(7.5, 4))
    rng = np.random.default_rng(2)
    p = np.array([held_out_noise_p(rng.standard_normal(13)) for _ in range(20_000)])
    assert np.mean(p < 0.01) == pytest.approx(0.01, rel=0.15)
    assert held_out_not_worse(0.935, 0.811, held_out_noise_p(np.full(13, 0.935)))  # at noise level
    assert held_out_not_worse(3.0, 2.8, 1e-9)                       # worse, but within 1.1 x
    assert not held_out_not_worse(3.2, 2.8, held_out_noise_p(np.full(13, 3.2)))    # worse, and a gap
    assert held_out_not_worse(float("nan"), 1.0, float("nan"))      # no held-out conditions


def test_separating_experiment_between_rate_law_and_compliance():
    """Two candidates fitted equally well at one speed differ at another: the rate law moves
    F_R with speed, the compliance does not."""
    from cosim.discrepancy.stats import BASE_REFIT
    from cosim.discrepancy.surrogate import Surrogate
    from cosim.discrepancy.workflow import separating_experiment
    cfg = ("axial", 7.0, 18.75, None)
    feats = [dict(F_R_N=300.0 + d, L_mm=2.0, initial_stiffness_N_mm=200.0,
                  post_peak_slope_N_mm=-900.0) for d in (-5.0, 0.0, 5.0)]
    strong = [dict(f, F_R_N=f["F_R_N"] * 1.15, L_mm=f["L_mm"] * 1.15) for f in feats]
    obs = [dict(experiment="compression", feature=f, cfg=cfg, label=f"axial at 0.1 mm/s",
                condition=dict(direction="axial", diameter_mm=7.0, length_mm=18.75,
                               loading_speed_mm_s=0.1), values=np.array([1.0]))
           for f in ("F_R_N", "L_mm")]
    sur = Surrogate(obs, {"base": {cfg: feats}, "strength": {cfg: strong}}, {}, [])
    fits = {"rate_dependent_strength": dict(log_strength_scale=0.0,
                                            effects={"rate_dependent_strength": {"rate_sensitivity": 0.05}}),
            "machine_compliance": dict(log_strength_scale=0.0,
                                       effects={"machine_compliance": {"compliance_m_N": 0.0}})}
    sep = separating_experiment(obs, sur, fits, ["rate_dependent_strength", "machine_compliance"],
                                np.array([5.0, 0.05]))
    assert sep["condition"].endswith("at 100 mm/s") or sep["condition"].endswith("at 0.01 mm/s")
    p = sep["predictions"]
    assert p["rate_dependent_strength"] != p["machine_compliance"] and sep["separation_sigma"] > 1
