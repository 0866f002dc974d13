"""The compression test at the paper's resolution (14 x 37.5 mm, r = 0.5 mm): slow checks,
run with `make test-slow` (each run takes minutes on 2 cores)."""
import numpy as np
import pytest

from model.parameters import load_root_model
from model.scenarios.specimen import pack
from model.scenarios.uniaxial_compression import (CompressionSettings, run_compression_test,
                                                  QUASI_STATIC_LIMIT)

pytestmark = pytest.mark.slow


def test_paper_specimen_packing_is_dense():
    p = pack()
    assert p.solid_fraction >= 0.58
    assert 6000 < p.n < 7000


@pytest.fixture(scope="module")
def full_runs():
    root = load_root_model()
    a = run_compression_test(root, CompressionSettings())
    b = run_compression_test(root, CompressionSettings(platen_speed_m_s=CompressionSettings().platen_speed_m_s / 2))
    return a, b


def test_default_speed_is_quasi_static(full_runs):
    a, _ = full_runs
    assert a.quasi_static["kinetic_to_stored_near_peak"] < QUASI_STATIC_LIMIT
    assert a.quasi_static["force_imbalance_near_peak"] < QUASI_STATIC_LIMIT


def test_halving_the_default_speed_changes_F_R_and_L_by_less_than_2_percent(full_runs):
    a, b = full_runs
    assert abs(b.F_R_N - a.F_R_N) / a.F_R_N < 0.02
    assert abs(b.L_mm - a.L_mm) / a.L_mm < 0.02


def test_three_stages_and_many_broken_bonds(full_runs):
    a, _ = full_runs
    st = a.stages
    assert 0 < st["stage_I_end_mm"] < st["stage_II_end_mm"]
    assert a.broken_bonds > 0.05 * a.n_bonds
