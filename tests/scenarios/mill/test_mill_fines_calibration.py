"""The fines law's parameters from the calibrated model's own impacts (fines_calibration)."""
import numpy as np
import pytest

from model.scenarios.mill.fines_calibration import _prob, binned_table, fit_element_breakage
from model.validation import ParameterError


@pytest.mark.parametrize("truth", [(0.4, 0.375, 0.02), (2.0, 0.15, 0.005)])
def test_the_fit_recovers_known_parameters_from_synthetic_trials(truth):
    """Trials drawn from P(W) = 1 - (1 - p0) exp(-f x (W - xWmin / x)+) with a spectrum like
    the mill's (many weak impacts, a tail to ~700 J/kg): the maximum-likelihood fit finds
    f_mat and xW_min within 3 of its own standard errors."""
    rng = np.random.default_rng(11)
    x_el = 3e-3
    W = rng.exponential(120.0, 20000)
    y = (rng.uniform(size=W.size) < _prob(truth, W, x_el)).astype(float)
    fit = fit_element_breakage(W, y, x_el)
    for k, name in ((0, "f_mat"), (1, "xWmin")):
        key = "f_mat_kg_J_m" if k == 0 else "xWmin_J_m_kg"
        rel = abs(np.log(fit[key] / truth[k]))
        assert rel < 3 * fit[f"relative_se_{name}"] + 1e-3, (key, fit[key], truth[k], fit)
    assert fit["background_p0"] == pytest.approx(truth[2], abs=0.01)
    assert fit["likelihood_ratio"] > 50  # the energy dependence is real, not noise
    rows = binned_table(W, y)
    assert sum(r["n"] for r in rows) == len(W)
    # the measured breakage fraction rises with the impact energy
    fr = [r["breakage_fraction"] for r in rows if r["n"] > 200]
    assert fr[-1] > fr[0]


def test_too_few_trials_is_a_clear_error():
    with pytest.raises(ParameterError, match="too few trials"):
        fit_element_breakage(np.ones(10), np.zeros(10), 3e-3)


def test_the_law_is_looked_up_by_element_radius(tmp_path):
    """The element-scale fit depends on the resolution (README): one entry per element
    radius; another radius is a clear error naming it and the command that fits it."""
    import json
    from model.scenarios.mill.fines import load_fines_law
    p = tmp_path / "law.json"
    e = lambda r, f: dict(element_radius_m=r, law=dict(f_mat_kg_J_m=f, xWmin_J_m_kg=0.01))  # noqa: E731
    p.write_text(json.dumps(dict(entries=[e(1e-3, 0.6), e(1.5e-3, 0.2)])))
    assert load_fines_law(p, 1e-3).f_mat_kg_J_m == 0.6
    assert load_fines_law(p, 1.5e-3).f_mat_kg_J_m == 0.2
    with pytest.raises(ParameterError, match="element_radius_m = 0.00125.*--element-radius"):
        load_fines_law(p, 1.25e-3)
    # the committed file has a law at the mill's default radius and at 1 mm
    load_fines_law(None, 1.5e-3)
    load_fines_law(None, 1e-3)


def test_a_carried_entry_uses_the_source_fit_with_the_element_scale_breakage_kept(tmp_path):
    """``carry_from_element_radius_m``: the fit at that radius with f_mat x_el and the
    element's threshold xW_min / x_el unchanged; a chain of carries is refused."""
    import json
    from model.scenarios.mill.fines import load_fines_law
    p = tmp_path / "law.json"
    src = dict(element_radius_m=1e-3, law=dict(f_mat_kg_J_m=0.6, xWmin_J_m_kg=0.01))
    car = dict(element_radius_m=1.5e-3, own_law=dict(f_mat_kg_J_m=0.2, xWmin_J_m_kg=0.5),
               carry_from_element_radius_m=1e-3)
    p.write_text(json.dumps(dict(entries=[src, car])))
    law = load_fines_law(p, 1.5e-3)
    assert law.f_mat_kg_J_m * 3e-3 == pytest.approx(0.6 * 2e-3, rel=1e-14)
    assert law.xWmin_J_m_kg / 3e-3 == pytest.approx(0.01 / 2e-3, rel=1e-14)
    assert load_fines_law(p, 1e-3).f_mat_kg_J_m == 0.6
    chain = dict(element_radius_m=2e-3, law=src["law"], carry_from_element_radius_m=1.5e-3)
    p.write_text(json.dumps(dict(entries=[src, car, chain])))
    with pytest.raises(ParameterError, match="itself carried"):
        load_fines_law(p, 2e-3)
    # the committed file: the default 1.5 mm carries the 1.0 mm fit (README, resolution)
    e1, e15 = load_fines_law(None, 1e-3), load_fines_law(None, 1.5e-3)
    assert e15.f_mat_kg_J_m * 3e-3 == pytest.approx(e1.f_mat_kg_J_m * 2e-3, rel=1e-14)


def test_a_stronger_root_gets_a_law_with_less_breakage_per_joule():
    """The fit records the bonds it was made with; a root whose bonds hold more energy at
    failure (strengths x s: energy x s^2) breaks 1 / s^2 as much per J/kg; the same bonds,
    or a law without that record, leave it as fitted."""
    from model.parameters import load_root_model
    from model.scenarios.mill.fines import bond_failure_energy, load_fines_law
    root = load_root_model()
    b = root.bond
    base = load_fines_law(None, 1.25e-3, root)
    assert base == load_fines_law(None, 1.25e-3)
    for s in (0.8, 1.5):
        strong = root.with_bond(critical_normal_stress_Pa=b["critical_normal_stress_Pa"] * s,
                                critical_shear_stress_Pa=b["critical_shear_stress_Pa"] * s)
        assert bond_failure_energy(strong.bond) == pytest.approx(s * s * bond_failure_energy(b))
        law = load_fines_law(None, 1.25e-3, strong)
        assert law.f_mat_kg_J_m == pytest.approx(base.f_mat_kg_J_m / s ** 2, rel=1e-12)
        assert law.xWmin_J_m_kg == base.xWmin_J_m_kg
    stiff = root.with_bond(normal_stiffness_per_area_N_m3=2 * b["normal_stiffness_per_area_N_m3"],
                           shear_stiffness_per_area_N_m3=2 * b["shear_stiffness_per_area_N_m3"])
    assert load_fines_law(None, 1.25e-3, stiff).f_mat_kg_J_m == pytest.approx(2 * base.f_mat_kg_J_m)
