"""Hertz normal impact: peak overlap, contact time and restitution against theory.

Undamped Hertz impact (Johnson 1985, Contact Mechanics, sec. 11.4): with the effective
modulus E*, radius R* and mass m*, the overlap obeys m* d'' = -(4/3) E* sqrt(R*) d^(3/2).
Energy conservation, (1/2) m* v0^2 = (8/15) E* sqrt(R*) d_max^(5/2), gives

    d_max = (15 m* v0^2 / (16 E* sqrt(R*)))^(2/5)

and the time of contact t_c = 2 int_0^d_max dd / d' with d' = v0 sqrt(1 - (d/d_max)^(5/2)):

    t_c = 2 (d_max / v0) int_0^1 (1 - x^(5/2))^(-1/2) dx = 2 (d_max / v0) (2/5) B(2/5, 1/2)

(~ 2.943 d_max / v0). Sphere on a wall: R* = r, m* = m; two equal spheres: R* = r / 2,
m* = m / 2. With damping the rebound/impact speed ratio must equal the restitution
coefficient of the material pair (the engine solves its damping coefficient for that).
"""
import math

import numpy as np
import pytest
from scipy.special import beta

from conftest import (R, ROOT_E, ROOT_NU, STEEL_E, STEEL_NU, e_star, make_materials,
                      sphere_mass, crossing_times)
from model.engine.simulation import Simulation
from model.geometry import plate
from model.laws.hertz_mindlin import hertz_contact_time, hertz_peak_overlap

TOL = 0.02  # 2 % on peak overlap, contact time and restitution


def hertz_theory(Es, Rs, ms, v0):
    d_max = (15.0 * ms * v0 ** 2 / (16.0 * Es * math.sqrt(Rs))) ** 0.4
    t_c = 2.0 * d_max / v0 * 0.4 * beta(0.4, 0.5)
    return d_max, t_c


def wall_impact(mt, v0, dt_fraction=None, wall="plane"):
    """wall: 'plane'; 'mesh' (a 2-triangle plate, hit inside a triangle); 'mesh_edge' (hit
    on the shared diagonal: the two triangles' contacts must count once)."""
    sim = Simulation(mt, gravity=(0, 0, 0))
    x0 = (1.3e-3, -0.7e-3) if wall == "mesh" else (0.0, 0.0)
    sim.add_particles([[x0[0], x0[1], R]], R, "root", velocities=[[0.0, 0.0, -v0]])
    if wall == "plane":
        sim.add_plane("floor", (0, 0, 0), (0, 0, 1), "steel")
    else:
        sim.add_mesh("floor", plate(0.01, 0.01), "steel")
    dt = sim.set_time_step(impact_speed_m_s=v0)
    if dt_fraction is not None:
        sim.set_time_step(dt * dt_fraction)
    return sim, lambda s: R - s.pos[0, 2], lambda s: s.vel[0, 2]


def pair_impact(mt, v0, dt_fraction=None):
    sim = Simulation(mt, gravity=(0, 0, 0))
    sim.add_particles([[-R, 0.0, 0.0], [R, 0.0, 0.0]], R, "root",
                      velocities=[[0.5 * v0, 0, 0], [-0.5 * v0, 0, 0]])
    dt = sim.set_time_step(impact_speed_m_s=v0)
    if dt_fraction is not None:
        sim.set_time_step(dt * dt_fraction)
    return (sim, lambda s: 2 * R - (s.pos[1, 0] - s.pos[0, 0]),
            lambda s: s.vel[1, 0] - s.vel[0, 0])


def record_impact(sim, overlap, n_max):
    """Step one at a time through the impact; returns (t, overlap) until separation."""
    t, d = [0.0], [overlap(sim)]
    for _ in range(n_max):
        sim.run(1, chunk_steps=1)
        t.append(sim.time_s)
        d.append(overlap(sim))
        if d[-1] < 0.0 and d[-2] >= 0.0 and len(d) > 3:
            break
    return np.array(t), np.array(d)


def test_theory_helpers_agree_with_the_derivation():
    # the library's closed forms against the derivation above (not the engine itself)
    Es, Rs, ms, v0 = 5e7, 2.5e-4, 4e-7, 1.3
    d_max, t_c = hertz_theory(Es, Rs, ms, v0)
    assert hertz_peak_overlap(Es, Rs, ms, v0) == pytest.approx(d_max, rel=1e-9)
    assert hertz_contact_time(Es, Rs, ms, v0) == pytest.approx(t_c, rel=1e-5)


@pytest.mark.parametrize("case", ["wall", "pair", "mesh", "mesh_edge"])
def test_undamped_impact_peak_overlap_and_contact_time(case):
    mt = make_materials(pp=(1.0, 0.0, 0.0), pw=(1.0, 0.0, 0.0))
    v0 = 1.0
    m = sphere_mass()
    if case in ("wall", "mesh", "mesh_edge"):
        sim, overlap, vrel = wall_impact(mt, v0, dt_fraction=0.25,
                                         wall="plane" if case == "wall" else case)
        Es, Rs, ms = e_star(ROOT_E, ROOT_NU, STEEL_E, STEEL_NU), R, m
    else:
        sim, overlap, vrel = pair_impact(mt, v0, dt_fraction=0.25)
        Es, Rs, ms = e_star(ROOT_E, ROOT_NU, ROOT_E, ROOT_NU), 0.5 * R, 0.5 * m
    d_max, t_c = hertz_theory(Es, Rs, ms, v0)
    t, d = record_impact(sim, overlap, n_max=int(3 * t_c / sim.dt))
    tc_sim = crossing_times(t[1:], d[1:])[-1]  # contact starts at t = 0 (touching)
    dmax_sim = d.max()
    err_d = dmax_sim / d_max - 1
    err_t = tc_sim / t_c - 1
    print(f"{case}: d_max {dmax_sim:.4e} vs {d_max:.4e} ({err_d:+.2%}), "
          f"t_c {tc_sim:.4e} vs {t_c:.4e} ({err_t:+.2%}), {t_c / sim.dt:.0f} steps")
    assert abs(err_d) < TOL
    assert abs(err_t) < TOL
    # undamped: the separation speed equals the approach speed
    assert abs(vrel(sim)) / v0 == pytest.approx(1.0, abs=TOL)


@pytest.mark.parametrize("v0", [0.5, 2.0])
@pytest.mark.parametrize("case,e", [("wall", 0.45), ("pair", 0.51)])
def test_restitution_coefficient(case, e, v0):
    """Default stable time step for the impact speed; e is speed-independent."""
    mt = make_materials(pp=(0.51, 0.0, 0.0), pw=(0.45, 0.0, 0.0))
    sim, overlap, vrel = (wall_impact if case == "wall" else pair_impact)(mt, v0)
    Es = e_star(ROOT_E, ROOT_NU, *((STEEL_E, STEEL_NU) if case == "wall" else (ROOT_E, ROOT_NU)))
    m = sphere_mass()
    _, t_c = hertz_theory(Es, R if case == "wall" else 0.5 * R,
                          m if case == "wall" else 0.5 * m, v0)
    sim.run(int(3 * t_c / sim.dt), chunk_steps=10_000)
    assert overlap(sim) < 0.0, "still in contact"
    e_sim = abs(vrel(sim)) / v0
    print(f"{case} v0={v0}: e = {e_sim:.4f} vs {e} ({e_sim / e - 1:+.2%})")
    assert e_sim == pytest.approx(e, rel=TOL)


def test_the_law_without_energy_tracking_gives_the_same_forces_bit_for_bit():
    """hertz_mindlin(track=False) skips the energy ledger's arithmetic (the engine passes
    its track_energy): forces and tangential history are those of track=True, bit for bit,
    over sticking and sliding contacts, and the energies are 0."""
    from model.laws.hertz_mindlin import hertz_mindlin
    rng = np.random.default_rng(3)
    slid = 0
    for _ in range(400):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        args = (rng.uniform(1e-7, 1e-4), *n, *rng.normal(scale=3.0, size=3),
                *rng.normal(scale=3.0, size=3), *rng.normal(scale=2e-5, size=3),
                1e8, 4e7, 1e-3, 1e-5, rng.uniform(0.0, 1.5), rng.uniform(0.1, 0.9), 1e-6)
        full = hertz_mindlin(*args)
        lean = hertz_mindlin(*args, False)
        assert full[:7] == lean[:7]
        assert lean[7:] == (0.0, 0.0) and full[7] != 0.0
        slid += math.hypot(*full[1:4]) >= 0.999999 * args[-2] * full[0] > 0.0
    assert 20 < slid < 380   # both sticking and sliding contacts were tried
