"""The scenarios apply the root model's effects: bond factors at bonding, the machine's
compliance on the recorded curve, the mill's loss in its shaft power and energy."""
import math

import numpy as np
import pytest

from model.parameters import load_root_model
from model.scenarios.uniaxial_compression import (CompressionSettings, build_specimen,
                                                  run_compression_test)

SMALL = dict(diameter_m=5e-3, length_m=10e-3, seed=1)


def test_bond_strengths_follow_the_effects_at_bonding():
    root = load_root_model()
    base, _, _ = build_specimen(root, CompressionSettings(**SMALL))
    sc0 = float(root.bond["critical_normal_stress_Pa"])
    assert np.all(base.bond_sc == sc0)
    a = root.with_effects(fibre_anisotropy={"across_fibre_weakening": 0.5},
                          rate_dependent_strength={"rate_sensitivity": 0.05})
    sim, _, _ = build_specimen(a, CompressionSettings(**SMALL, loading_speed_m_s=1e-2))
    assert np.array_equal(sim.bond_i, base.bond_i) and np.array_equal(sim.bond_j, base.bond_j)
    d = sim.pos[sim.bond_j] - sim.pos[sim.bond_i]
    cos2 = (d[:, 2] / np.linalg.norm(d, axis=1)) ** 2
    want = sc0 * (1 - 0.5 * (1 - cos2)) * (1 + 0.05 * math.log(100))
    assert np.allclose(sim.bond_sc, want, rtol=1e-12)
    assert np.allclose(sim.bond_tc / sim.bond_sc, base.bond_tc / base.bond_sc)


def test_machine_compliance_shifts_the_recorded_peak_by_c_F():
    root = load_root_model()
    c = 1e-6
    r0 = run_compression_test(root, CompressionSettings(**SMALL))
    r1 = run_compression_test(root.with_effects(machine_compliance={"compliance_m_N": c}),
                              CompressionSettings(**SMALL))
    assert r1.F_R_N == r0.F_R_N                                  # the specimen is the same
    assert r1.L_mm == pytest.approx(r0.L_mm + c * r0.F_R_N * 1e3, rel=1e-9)


def test_mill_shaft_energy_includes_the_no_load_loss():
    from model.scenarios.mill import MillSettings, run_mill
    root = load_root_model()
    p = dict(bearing_torque_N_m=0.3, windage_W_s3=2e-6)
    s = dict(rotor_speed_rpm=2000.0, n_segments=1, duration_s=0.004, output_every_s=0.002,
             snapshot_times_s=[], fragment_times_s=[])
    a = run_mill(root, MillSettings(**s))
    b = run_mill(root.with_effects(no_load_power_loss=p), MillSettings(**s))
    w = 2000 * 2 * math.pi / 60
    loss = w * (0.3 + 2e-6 * w * w)
    ea, eb = a.series["energy_J"], b.series["energy_J"]
    T = a.series["time_s"]
    assert np.allclose(eb - ea, loss * T, rtol=1e-9, atol=1e-12)
    assert np.allclose(b.series["power_W"][1:] - a.series["power_W"][1:], loss, rtol=1e-6)
