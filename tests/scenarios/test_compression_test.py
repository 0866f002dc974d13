"""Virtual uniaxial compression test (issue 3): small specimens so the suite stays fast."""
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from model.engine.simulation import Simulation, BondParameters
from model.parameters import load_root_model
from model.scenarios.specimen import CylinderShape, pack, read_packing, write_packing, Packing
from model.scenarios.uniaxial_compression import (CompressionSettings, run_compression_test,
                                                  QUASI_STATIC_LIMIT)
from model.validation import ParameterError

# a 5 x 10 mm specimen (about 200 spheres): at 0.25 m/s it is as quasi-static as the
# paper's 14 x 37.5 mm segment at the default 1 m/s (same strain rate x size ratio order)
SMALL = dict(diameter_m=5e-3, length_m=10e-3, platen_speed_m_s=0.25)
GEOM = dict(diameter_m=5e-3, length_m=10e-3)


@pytest.fixture(scope="module")
def root():
    return load_root_model("astragalus_root_base")


@pytest.fixture(scope="module")
def small_run(root):
    return run_compression_test(root, CompressionSettings(**SMALL, seed=1))


def test_curve_rises_peaks_and_drops_with_bonds_breaking(small_run):
    r = small_run
    f = r.curve["force_upper_N"]
    k = int(np.argmax(f))
    assert 0 < k < len(f) - 1
    assert r.F_R_N > 50.0                      # a real load, not noise
    assert f[-1] < 0.7 * r.F_R_N               # post-peak decline
    assert r.curve["broken_bonds"][-1] > r.curve["broken_bonds"][k] > 0 or \
        r.curve["broken_bonds"][-1] > 0.05 * r.n_bonds
    # force rises before the peak: the first half of the loading branch is increasing overall
    assert f[k // 2] < f[k]
    st = r.stages
    assert 0.0 < st["stage_I_end_mm"] <= st["stage_II_end_mm"] == pytest.approx(r.L_mm)


def test_quasi_static_at_default_speed(small_run):
    qs = small_run.quasi_static
    assert qs["kinetic_to_stored_near_peak"] < QUASI_STATIC_LIMIT
    assert qs["force_imbalance_near_peak"] < QUASI_STATIC_LIMIT
    assert small_run.warnings == []


def test_too_fast_loading_is_flagged(root):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = run_compression_test(root, CompressionSettings(**dict(SMALL, platen_speed_m_s=4.0), seed=1))
    assert r.warnings, "a 4 m/s test of a 10 mm specimen must be flagged as not quasi-static"
    assert any("quasi-static" in str(x.message) for x in w)


def test_halving_the_speed_changes_F_R_and_L_by_less_than_2_percent(root, small_run):
    s = dict(SMALL, seed=1)
    s["platen_speed_m_s"] /= 2
    half = run_compression_test(root, CompressionSettings(**s))
    assert abs(half.F_R_N - small_run.F_R_N) / small_run.F_R_N < 0.02
    assert abs(half.L_mm - small_run.L_mm) / small_run.L_mm < 0.02


def test_same_seed_same_result_other_seed_other_specimen(root, small_run):
    again = run_compression_test(root, CompressionSettings(**SMALL, seed=1))
    assert again.F_R_N == small_run.F_R_N and again.L_mm == small_run.L_mm
    other = pack(CylinderShape(**GEOM), 0.5e-3, 0.59, seed=2)
    first = pack(CylinderShape(**GEOM), 0.5e-3, 0.59, seed=1)
    assert other.n == first.n
    assert not np.allclose(other.positions_m, first.positions_m)


def test_packing_is_dense_and_overlap_free():
    """A 5 mm specimen cannot hold 0.59 (walls): the packer removes spheres until no overlap
    is left rather than building contact prestress into the specimen."""
    p = pack(CylinderShape(**GEOM), 0.5e-3, 0.59, seed=1)
    assert 0.50 < p.solid_fraction <= 0.59
    from scipy.spatial import cKDTree
    d, _ = cKDTree(p.positions_m).query(p.positions_m, k=2)
    assert d[:, 1].min() >= 2 * 0.5e-3 * (1 - 0.002)   # no residual contact prestress
    r = np.hypot(p.positions_m[:, 0], p.positions_m[:, 1]) + p.radii_m
    assert r.max() <= 2.5e-3 * 1.02 and p.positions_m[:, 2].min() >= 0.5e-3 * 0.98


def test_packing_file_round_trip(tmp_path):
    p = pack(CylinderShape(**GEOM), 0.5e-3, 0.59, seed=1)
    f = tmp_path / "spec.txt"
    write_packing(f, p, "test")
    q = read_packing(f, p.shape_volume_m3)
    np.testing.assert_allclose(q.positions_m, p.positions_m, rtol=1e-8)
    np.testing.assert_allclose(q.radii_m, p.radii_m, rtol=1e-8)
    assert q.solid_fraction == pytest.approx(p.solid_fraction, rel=1e-6)
    bad = tmp_path / "bad.txt"
    bad.write_text("# x y z r\n0 0 0\n")
    with pytest.raises(ParameterError, match="expected 4 numbers"):
        read_packing(bad)


def test_pure_tension_breaks_at_sigma_c_times_bonded_area(root):
    """A simple cubic column bundle (bonds along the axes only, read as a packing file)
    pulled along z by heavy grips: every z-bond carries the same tension, so the bundle
    fails when the section force reaches n_columns x sigma_c x A_bond (exact; 1 %)."""
    r = 0.5e-3
    nx, nz = 3, 8
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(nx), np.arange(nz), indexing="ij"), -1)
    pos = g.reshape(-1, 3) * 2 * r
    mt = root.material_table()
    sim = Simulation(mt)
    sim.add_particles(pos, r, "astragalus")
    sigma_c = 5e6
    bp = BondParameters(1e11, 5e10, sigma_c, 50e6, 0.4e-3)
    sim.bond_touching(1.05, bp)
    assert sim.n_bonds == 3 * nx * nx * nz - 2 * nx * nz - nx * nx  # SC lattice bond count
    z = pos[:, 2]
    top = z == z.max()
    bottom = z == z.min()
    sim.mass[top | bottom] *= 1e9      # rigid grips: bond forces cannot slow them
    sim.inertia[top | bottom] *= 1e9
    sim.vel[top, 2] = 0.05
    sim.set_time_step()
    mid = (pos[sim.bond_i, 2] < 3.5 * 2 * r) & (pos[sim.bond_j, 2] > 3.5 * 2 * r)
    assert mid.sum() == nx * nx
    peak = [0.0]

    def record(s):
        f = -s.bond_fn[mid].sum()   # tension is negative F_n
        peak[0] = max(peak[0], f)
        return s.n_intact_bonds < s.n_bonds

    sim.run(200_000, chunk_steps=20, callback=record)
    expected = nx * nx * sigma_c * np.pi * bp.bond_radius_m ** 2
    assert sim.n_intact_bonds < sim.n_bonds
    assert peak[0] == pytest.approx(expected, rel=0.01)


def test_bad_inputs_give_clear_errors(root, tmp_path):
    with pytest.raises(ParameterError, match="platen_speed_m_s"):
        CompressionSettings(platen_speed_m_s=-0.1).check()
    with pytest.raises(ParameterError, match="too small for particles"):
        pack(CylinderShape(0.8e-3, 10e-3), 0.5e-3, 0.59)
    with pytest.raises(ParameterError, match="loading"):
        CompressionSettings(loading="diagonal").check()
    d = root.to_dict()
    del d["bond"]["critical_shear_stress_Pa"]
    f = tmp_path / "broken.json"
    f.write_text(json.dumps(d))
    with pytest.raises(ParameterError, match="critical_shear_stress_Pa"):
        load_root_model(f)
    with pytest.raises(ParameterError, match="bond_radius_m"):
        root.with_bond(bond_radius_m=5e-3).bond_parameters().check(0.5e-3)


def test_command_line_prints_F_R_and_L(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "model.scenarios.uniaxial_compression",
                        "--out", str(out), "--diameter", "5e-3", "--length", "10e-3",
                        "--seed", "1", "--vtk-every", "1e-3", "--params", "astragalus_root_base",
                        "--speed", "1.0"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "F_R =" in p.stdout and "L =" in p.stdout
    assert (out / "force_displacement.csv").exists() and (out / "result.json").exists()
    assert (out / "vtk" / "compression.pvd").exists()
    bad = subprocess.run([sys.executable, "-m", "model.scenarios.uniaxial_compression",
                          "--out", str(out), "--speed", "-1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "platen_speed_m_s" in bad.stderr and "Traceback" not in bad.stderr


def test_packing_fills_an_stl_defined_shape(tmp_path):
    """The builder packs any closed mesh (here a box written to and read from STL)."""
    from model.geometry.mesh import read_stl, write_stl
    from model.geometry.primitives import box
    from model.scenarios.specimen import MeshShape
    f = tmp_path / "slice.stl"
    write_stl(f, box((0, 0, 0), (6e-3, 6e-3, 4e-3)), binary=False)
    shape = MeshShape(read_stl(f, require_closed=True))
    p = pack(shape, 0.5e-3, 0.55, seed=3, use_cache=False)
    assert p.n > 50 and 0.45 < p.solid_fraction <= 0.55
    lo, hi = np.array([0, 0, 0]), np.array([6e-3, 6e-3, 4e-3])
    assert np.all(p.positions_m - p.radii_m[:, None] >= lo - 0.05 * 0.5e-3)
    assert np.all(p.positions_m + p.radii_m[:, None] <= hi + 0.05 * 0.5e-3)


def test_radial_loading_compresses_across_a_diameter(root, small_run):
    r = run_compression_test(root, CompressionSettings(**SMALL, seed=1, loading="radial"))
    assert r.settings["loading"] == "radial"
    assert r.F_R_N > 0 and r.broken_bonds > 0
    assert 0 < r.L_mm < 5.0                    # platen travel below the 5 mm diameter
    assert r.L_mm < small_run.L_mm            # less material between the platens than axially
    k = int(np.argmax(r.curve["force_upper_N"]))
    assert abs(r.curve["force_upper_N"][k] - r.curve["force_lower_N"][k]) < 0.05 * r.F_R_N
