"""Engine infrastructure: neighbour search, contact history, determinism, checkpoints,
time-step and parameter checks, blow-up handling.

Reference for the neighbour search: the O(n^2) brute force (every active pair whose surfaces
are closer than the skin). Determinism: the kernels split work into fixed chunks, so 1 and
2 threads must give bit-identical states; a checkpointed run resumed from disk must
continue bit for bit.
"""
import math

import numba
import numpy as np
import pytest

from conftest import R, make_materials
from model.engine.neighbour import brute_force_pairs, build_pairs, transfer_history
from model.engine.simulation import BondParameters, Simulation, SimulationUnstable
from model.geometry import box
from model.materials import Material, MaterialTable
from model.validation import ParameterError


def pair_set(start, pj, pi):
    start, pj, pi = np.asarray(start), np.asarray(pj), np.asarray(pi)
    n = len(start) - 1
    for i in range(n):  # CSR grouped by i, sorted by j inside a group
        seg = pj[start[i]:start[i + 1]]
        assert np.all(pi[start[i]:start[i + 1]] == i)
        assert np.all(np.diff(seg) > 0) and np.all(seg > i)
    return set(zip(pi.tolist(), pj.tolist()))


@pytest.mark.parametrize("layout", ["cloud", "far_outliers", "dense", "all_inactive"])
def test_neighbour_grid_matches_brute_force(layout):
    rng = np.random.default_rng({"cloud": 1, "far_outliers": 2, "dense": 3, "all_inactive": 4}[layout])
    n = 600
    radius = rng.uniform(0.3, 1.0, n) * R  # polydisperse
    if layout == "dense":
        pos = rng.uniform(0, 12 * R, (n, 3))
    else:
        pos = rng.uniform(0, 40 * R, (n, 3))
    if layout == "far_outliers":  # a grid this large must coarsen its cells
        pos[:5] = rng.uniform(-1.0, 1.0, (5, 3)) * 10.0
    active = (rng.uniform(size=n) > 0.2).astype(np.uint8)
    if layout == "all_inactive":
        active[:] = 0
    skin = 0.3 * R
    start, pj, pi = build_pairs(pos, radius, active, skin)
    got = pair_set(start, pj, pi)
    want = brute_force_pairs(pos, radius, active, skin)
    print(f"{layout}: {len(want)} pairs")
    assert got == want
    if layout == "dense":
        assert len(want) > 500


def test_neighbour_search_with_more_partners_than_one_scan_row_holds():
    """A large particle among many small ones has more partners than build_pairs' scratch
    row (SCAN_WIDTH): they are found by the second scan, sorted, and the list matches the
    brute-force search exactly."""
    from model.engine.neighbour import SCAN_WIDTH
    rng = np.random.default_rng(7)
    n = 400
    radius = np.full(n, 0.2 * R)
    pos = rng.uniform(-3 * R, 3 * R, (n, 3))
    radius[0] = 2.5 * R  # a big sphere at the middle of a cloud of small ones
    pos[0] = 0.0
    active = np.ones(n, np.uint8)
    skin = 0.1 * R
    start, pj, pi = build_pairs(pos, radius, active, skin)
    assert start[1] - start[0] > SCAN_WIDTH  # the case under test
    assert np.all(np.diff(pj[start[0]:start[1]]) > 0)
    assert pair_set(start, pj, pi) == brute_force_pairs(pos, radius, active, skin)


def test_neighbour_search_leaves_out_non_finite_particles():
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 20 * R, (200, 3))
    radius = np.full(200, R)
    active = np.ones(200, np.uint8)
    pos[3] = [np.nan, 0.0, 0.0]
    pos[4] = [np.inf, -np.inf, 1.0]
    start, pj, pi = build_pairs(pos, radius, active, 0.2 * R)
    got = pair_set(start, pj, pi)
    ok = active.copy()
    ok[[3, 4]] = 0
    assert got == brute_force_pairs(pos, radius, ok, 0.2 * R)


def test_history_transfer_keeps_rows_of_surviving_pairs_and_zeros_new_ones():
    rng = np.random.default_rng(6)
    n = 300
    pos = rng.uniform(0, 15 * R, (n, 3))
    radius = rng.uniform(0.5, 1.0, n) * R
    active = np.ones(n, np.uint8)
    skin = 0.4 * R
    s0, j0, i0 = build_pairs(pos, radius, active, skin)
    hist = np.stack([i0, j0, i0 * 1000 + j0], axis=1).astype(float) + 0.5
    pos2 = pos + rng.normal(0, 0.2 * R, pos.shape)
    active[rng.choice(n, 20, replace=False)] = 0
    s1, j1, i1 = build_pairs(pos2, radius, active, skin)
    h1 = transfer_history(s0, j0, hist, s1, j1, i1)
    old = set(zip(i0.tolist(), j0.tolist()))
    kept = 0
    for p, (i, j) in enumerate(zip(i1.tolist(), j1.tolist())):
        if (i, j) in old:
            assert np.array_equal(h1[p], [i + 0.5, j + 0.5, i * 1000 + j + 0.5])
            kept += 1
        else:
            assert np.all(h1[p] == 0.0)
    assert 0 < kept < len(i1)


def loaded_contact(with_trigger):
    """A sphere pushed against a fixed (very heavy) one by a force with a tangential part
    below mu F_n, rolling held by rolling friction: the tangential spring carries the load
    only through its history."""
    sim = Simulation(make_materials(pp=(0.51, 0.43, 0.5)), gravity=(0, 0, 0))
    sim.add_particles([[0, 0, 0]], R, "root", density_kg_m3=1546.0 * 1e12)
    sim.add_particles([[2 * R - 2e-6, 0, 0]], R, "root")
    if with_trigger:  # a far particle racing through the domain: neighbour rebuilds
        sim.add_particles([[0, 50 * R, 0]], R, "root", velocities=[[3.0, 0, 0]])
    F = 1e-3
    sim.external_force[1] = [-F, 0.2 * F, 0]
    sim.set_time_step()
    sim.run(3000, chunk_steps=3000)
    return sim


def test_tangential_history_survives_neighbour_rebuilds():
    a = loaded_contact(False)
    b = loaded_contact(True)
    print(f"rebuilds: {a.rebuilds} without, {b.rebuilds} with the trigger particle")
    assert b.rebuilds > 20 and a.rebuilds <= 1
    assert np.linalg.norm(a.pair_hist[0, :3]) > 0  # the spring is loaded
    # the pair's motion is bit for bit the same as without any rebuild
    assert np.array_equal(a.pos[:2], b.pos[:2]) and np.array_equal(a.vel[:2], b.vel[:2])
    assert np.array_equal(a.omega[:2], b.omega[:2])


def busy_system(seed=0):
    """Bonded cluster with contacts, a plane, a moving/rotating mesh box, gravity, random
    motion, weak bonds (some break), energy tracking and an external force."""
    rng = np.random.default_rng(seed)
    sim = Simulation(make_materials(), gravity=(0, 0, -9.81), track_energy=True,
                     local_damping=0.05)
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = g * 2.0 * R + np.array([0, 0, 1.05 * R])
    sim.add_particles(x, rng.uniform(0.95, 1.0, len(x)) * R, "root",
                      velocities=rng.normal(0, 0.5, x.shape))
    sim.omega[:] = rng.normal(0, 100, x.shape)
    sim.bond_touching(1.05, BondParameters(1e11, 5e10, 3e5, 3e5, 0.5 * R))
    sim.add_plane("floor", (0, 0, 0), (0, 0, 1), "steel")
    sim.add_mesh("paddle", box((-2 * R, -2 * R, 0), (0.5 * R, 8 * R, 6 * R)), "steel",
                 origin=(0, 3 * R, 3 * R))
    sim.set_wall_motion("paddle", velocity_m_s=(0.05, 0, 0), angular_velocity_rad_s=(0, 0, 5))
    sim.external_force[5] = [1e-5, 0, 0]
    sim.set_time_step()
    return sim


def state_of(sim):
    keys = sim._STATE + ("time_s", "step")
    return {k: np.array(getattr(sim, k)) for k in keys}


def assert_same_state(a, b):
    sa, sb = state_of(a), state_of(b)
    for k in sa:
        assert np.array_equal(sa[k], sb[k], equal_nan=True), k


def test_one_and_two_threads_give_identical_results():
    n0 = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        # short: with two threads on busy cores each parallel region can wait ~ms
        a = busy_system()
        a.run(20, chunk_steps=20)
        touching = a.contact_count()  # mid-run: the cluster flies apart as its bonds break
        a.run(20, chunk_steps=20)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        if numba.get_num_threads() < 2:
            pytest.skip("numba has only one thread here")
        b = busy_system()
        b.run(20, chunk_steps=20)
        b.run(20, chunk_steps=20)
    finally:
        numba.set_num_threads(n0)
    print(f"{touching} contacts at step 20, {a.n_bonds - a.n_intact_bonds} bonds broken, "
          f"{a.rebuilds} rebuilds")
    assert touching > 0 and a.n_intact_bonds < a.n_bonds
    assert_same_state(a, b)


def test_checkpoint_resume_continues_bit_for_bit(tmp_path):
    ref = busy_system()
    ref.run(600, chunk_steps=200)
    sim = busy_system()
    sim.run(300, chunk_steps=200)
    path = tmp_path / "state.npz"
    sim.save_checkpoint(path)
    del sim
    back = Simulation.load_checkpoint(path)
    back.run(300, chunk_steps=200)
    assert ref.n_intact_bonds < ref.n_bonds and ref.rebuilds > 0
    assert_same_state(ref, back)
    assert ref.energy_ledger() == back.energy_ledger()
    assert np.array_equal(ref.wall_force("paddle"), back.wall_force("paddle"))
    assert np.array_equal(ref.mesh_world_vertices("paddle")[0],
                          back.mesh_world_vertices("paddle")[0])


def test_step_profile_advances_exactly_like_run():
    """The kernel-by-kernel profile (make bench) is the same computation as run_steps."""
    from model.engine.profile import KERNELS, format_profile, profile_steps
    ref = busy_system()
    ref.run(600, chunk_steps=200)
    sim = busy_system()
    sim.run(200, chunk_steps=200)
    p = profile_steps(sim, 200)  # 200 kernel-by-kernel steps, then 200 fused ones
    assert sim.step == ref.step and sim.rebuilds == ref.rebuilds and ref.rebuilds > 0
    assert_same_state(ref, sim)
    assert ref.energy_ledger() == sim.energy_ledger()
    assert np.array_equal(ref.wall_force("paddle"), sim.wall_force("paddle"))
    assert all(p[k] >= 0 for k in KERNELS) and p["sum_s"] > 0 and p["fused_step_s"] > 0
    text = format_profile(p)
    assert all(k in text for k in KERNELS)


def test_time_step_above_the_stable_one_is_refused_with_the_stable_value():
    sim = busy_system()
    stable = sim.stable_time_step()["stable_s"]
    with pytest.raises(ParameterError) as err:
        sim.set_time_step(1.5 * stable)
    msg = str(err.value)
    print(msg)
    assert f"{stable:.3e}" in msg and "dt_s" in msg
    assert sim.set_time_step(0.5 * stable) == 0.5 * stable


def one_particle(material="root"):
    sim = Simulation(make_materials())
    sim.add_particles([[0, 0, 0], [2.02 * R, 0, 0]], R, material)
    return sim


@pytest.mark.parametrize("what,name", [
    ("kn<0", "normal_stiffness_per_area_N_m3"),
    ("ks=0", "shear_stiffness_per_area_N_m3"),
    ("sigma_c<0", "critical_normal_stress_Pa"),
    ("tau_c=0", "critical_shear_stress_Pa"),
    ("rb>particle", "bond_radius_m"),
    ("rb=0", "bond_radius_m"),
    ("nu=0.5", "poisson_ratio"),
    ("nu=-1", "poisson_ratio"),
    ("nu=0.7", "poisson_ratio"),
    ("E<0", "youngs_modulus_Pa"),
    ("e=0", "restitution"),
    ("mu<0", "static_friction"),
    ("radius<0", "radius"),
    ("local_damping=1", "local_damping"),
])
def test_bad_parameters_raise_parameter_error_naming_the_parameter(what, name):
    good = dict(kn=1e11, ks=5e10, sc=1e6, tc=1e6, rb=0.5 * R)
    with pytest.raises(ParameterError) as err:
        if what.startswith(("kn", "ks", "sigma", "tau", "rb")):
            p = dict(good)
            key = {"kn": "kn", "ks": "ks", "si": "sc", "ta": "tc", "rb": "rb"}[what[:2]]
            p[key] = {"kn<0": -1e11, "ks=0": 0.0, "sigma_c<0": -1.0, "tau_c=0": 0.0,
                      "rb>particle": 2.5 * R, "rb=0": 0.0}[what]
            one_particle().add_bonds([(0, 1)], BondParameters(p["kn"], p["ks"], p["sc"],
                                                              p["tc"], p["rb"]))
        elif what.startswith("nu"):
            Material("root", 1e8, float(what[3:]), 1546.0)
        elif what == "E<0":
            Material("root", -1e8, 0.25, 1546.0)
        elif what in ("e=0", "mu<0"):
            mt = MaterialTable()
            mt.add(Material("root", 1e8, 0.25, 1546.0))
            mt.set_interaction("root", "root", 0.0 if what == "e=0" else 0.5,
                               -0.1 if what == "mu<0" else 0.4, 0.1)
        elif what == "radius<0":
            Simulation(make_materials()).add_particles([[0, 0, 0]], -R, "root")
        else:
            Simulation(make_materials(), local_damping=1.0)
    print(err.value)
    assert name in str(err.value)


def exploding_system():
    rng = np.random.default_rng(3)
    sim = Simulation(make_materials(), gravity=(0, 0, -9.81))
    g = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    sim.add_particles(g * 2 * R + np.array([0, 0, 1.5 * R]), R, "root",
                      velocities=rng.normal(0, 0.05, (27, 3)))
    sim.bond_touching(1.05, BondParameters(1e11, 5e10, 1e300, 1e300, 0.5 * R))  # unbreakable
    sim.add_plane("floor", (0, 0, 0), (0, 0, 1), "steel")
    sim.set_time_step()
    sim.run(100)
    return sim


@pytest.mark.parametrize("chunk", [1000, 50, 7])
def test_absurd_time_step_raises_and_restores_the_last_good_state(chunk):
    """dt forced 1000x above the stable value (bypassing the check): the run must stop with
    SimulationUnstable whatever the chunk length (chunks shorter than check_every were
    never checked), and the state must be the one before the failing chunk."""
    sim = exploding_system()
    sim.dt = 1e3 * sim.dt
    before = state_of(sim)
    with pytest.raises(SimulationUnstable) as err:
        sim.run(2000, chunk_steps=chunk)
    print(err.value)
    assert "stable estimate" in str(err.value)
    after = state_of(sim)
    for k in before:
        assert np.array_equal(before[k], after[k]), k
    assert np.all(np.isfinite(sim.pos))


def test_injected_non_finite_values_raise_without_corrupting_memory():
    """NaN velocity and an inf/NaN position while another particle forces a neighbour
    rebuild (binning a non-finite position wrote outside the grid: abort). The failing
    chunk is undone: the state is the one the run started from."""
    sim = exploding_system()
    sim.run(100, chunk_steps=100)
    sim.vel[3, 0] = np.nan
    sim.pos[7] = [np.nan, np.inf, 0.0]
    sim.vel[12] = [50.0, 0.0, 0.0]  # moves more than half the skin within the chunk
    before = state_of(sim)
    with pytest.raises(SimulationUnstable):
        sim.run(500, chunk_steps=100)
    after = state_of(sim)
    for k in before:
        assert np.array_equal(before[k], after[k], equal_nan=True), k


def test_kernel_cache_is_keyed_by_the_sources_even_when_numba_is_imported_first(tmp_path):
    """A script that imports numba before model must not get numba's default cache beside
    the sources (keyed by the jitted function's file only: an edited inlined law would run
    stale)."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    ROOT = Path(__file__).resolve().parents[2]
    code = ("import numba, model\n"
            "from numba.core import config\n"
            "print(config.CACHE_DIR)\n")
    env = dict(os.environ, ASTRAMILL_NUMBA_CACHE_BASE=str(tmp_path))
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=str(ROOT), check=True).stdout.strip()
    assert Path(out).parent == tmp_path and len(Path(out).name) == 12
