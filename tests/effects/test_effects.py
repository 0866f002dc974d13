"""The effect library: parameters and ranges, each law against its closed form, the root
model file switching effects on, and the scenarios applying them."""
import math

import numpy as np
import pytest

from cosim.discrepancy.features import curve_features
from model import effects
from model.effects.weibull_bond_strength import weibull_modulus
from model.parameters import load_root_model, save_root_model
from model.validation import ParameterError


def test_library_has_the_named_mechanisms_all_off_by_default():
    assert {"weibull_bond_strength", "rate_dependent_strength", "fibre_anisotropy",
            "no_load_power_loss", "machine_compliance"} <= set(effects.EFFECTS)
    for e in effects.EFFECTS.values():
        assert e.description and e.typical_note and e.parameters
        for p in e.parameters:
            assert p.lo <= p.off <= p.typical <= p.hi and p.typical != p.off
        assert effects.resolve({e.name: {}}) == []          # all parameters at "off"
        assert e.is_off(e.typical(0.0)) and not e.is_off(e.typical(1.0))
    assert load_root_model().effects == {}


@pytest.mark.parametrize("table, words", [
    ({"moisture": {}}, ["unknown effect 'moisture'", "weibull_bond_strength"]),
    ({"fibre_anisotropy": {"a": 0.3}}, ["unknown parameter", "across_fibre_weakening"]),
    ({"fibre_anisotropy": {"across_fibre_weakening": 1.5}},
     ["effects.fibre_anisotropy.across_fibre_weakening", "0.9"]),
    ({"weibull_bond_strength": 0.3}, ["must be a table"]),
])
def test_bad_effect_tables_name_the_parameter_and_range(table, words):
    with pytest.raises(ParameterError) as e:
        effects.resolve(table)
    for w in words:
        assert w in str(e.value)


def test_root_model_file_switches_effects_on(tmp_path):
    root = load_root_model().with_effects(fibre_anisotropy={"across_fibre_weakening": 0.4})
    p = tmp_path / "root.json"
    save_root_model(root, p)
    back = load_root_model(p)
    assert back.effects == {"fibre_anisotropy": {"across_fibre_weakening": 0.4}}
    text = p.read_text().replace('"across_fibre_weakening": 0.4', '"across_fibre_weakening": 2.0')
    p.write_text(text)
    with pytest.raises(ParameterError, match="across_fibre_weakening"):
        load_root_model(p)


@pytest.mark.parametrize("cv", [0.1, 0.25, 0.5])
def test_weibull_factors_have_mean_one_and_the_asked_scatter(cv):
    n = 400_000
    normals = np.tile([0.0, 0.0, 1.0], (n, 1))
    f = effects.bond_strength_factors({"weibull_bond_strength": {"strength_cv": cv}}, normals, seed=3)
    assert abs(f.mean() - 1) < 4 * cv / math.sqrt(n)
    assert f.std() / f.mean() == pytest.approx(cv, rel=0.01)
    # the Weibull modulus: ln(-ln(1 - F)) is linear in ln x with slope m
    x = np.sort(f)
    F = (np.arange(n) + 0.5) / n
    sl = np.polyfit(np.log(x[n // 20: -n // 20]), np.log(-np.log1p(-F[n // 20: -n // 20])), 1)[0]
    assert sl == pytest.approx(weibull_modulus(cv), rel=0.02)
    g = effects.bond_strength_factors({"weibull_bond_strength": {"strength_cv": cv}}, normals, seed=3)
    assert np.array_equal(f, g)                                  # the seed fixes the draws
    h = effects.bond_strength_factors({"weibull_bond_strength": {"strength_cv": cv}}, normals, seed=4)
    assert not np.array_equal(f, h)


def test_anisotropy_and_rate_factors_match_their_laws():
    th = np.linspace(0, math.pi / 2, 7)
    normals = np.column_stack([np.sin(th), np.zeros_like(th), np.cos(th)])
    f = effects.bond_strength_factors({"fibre_anisotropy": {"across_fibre_weakening": 0.4}}, normals)
    assert np.allclose(f, 1 - 0.4 * np.sin(th) ** 2)
    r = {"rate_dependent_strength": {"rate_sensitivity": 0.03}}
    assert np.allclose(effects.bond_strength_factors(r, normals, loading_speed_m_s=1e-4), 1.0)
    assert np.allclose(effects.bond_strength_factors(r, normals, loading_speed_m_s=1e-2),
                       1 + 0.03 * math.log(100))
    both = effects.bond_strength_factors({**r, "fibre_anisotropy": {"across_fibre_weakening": 0.4}},
                                         normals, loading_speed_m_s=1e-2)
    assert np.allclose(both, (1 - 0.4 * np.sin(th) ** 2) * (1 + 0.03 * math.log(100)))


def test_compliance_on_features_is_exact_for_a_straight_branch():
    """The surrogate's feature map equals the features of the transformed curve."""
    k, F_R = 400.0, 300.0                       # N/mm, N
    d = np.linspace(0, 1.2, 601)
    f = np.where(d <= F_R / k, k * d, F_R - 900.0 * (d - F_R / k))
    f = np.maximum(f, 0)
    p = {"compliance_m_N": 8e-7}
    feats = curve_features(d, f)
    dm, fm = effects.transform_curve({"machine_compliance": p}, d * 1e-3, f)
    direct = curve_features(dm * 1e3, fm)
    mapped = effects.EFFECTS["machine_compliance"].transform_features(p, feats)
    for key in ("F_R_N", "L_mm", "initial_stiffness_N_mm", "post_peak_slope_N_mm"):
        assert mapped[key] == pytest.approx(direct[key], rel=2e-3), key
    assert direct["L_mm"] == pytest.approx(F_R / k + 8e-4 * F_R, rel=2e-3)


def test_no_load_power_loss_law():
    p = {"no_load_power_loss": {"bearing_torque_N_m": 0.25, "windage_W_s3": 1.5e-6}}
    w = 2840 * 2 * math.pi / 60
    assert effects.power_loss_W(p, w) == pytest.approx(w * 0.25 + 1.5e-6 * w ** 3)
    assert effects.power_loss_W({}, w) == 0.0
