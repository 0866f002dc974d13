"""A sphere on a rotating triangle-mesh disk is carried round; the wall records the loads.

A flat disk mesh (a fan of 48 triangles, radius 20 mm) in the plane z = 0 turns about z at
Omega = 2 pi rad/s. A sphere set down at rest at R0 = 10 mm under gravity is dragged by
friction until it moves with the disk. Co-rotation is a steady state only if the contact
can supply the centripetal force m Omega^2 R0 by friction (mu g >= Omega^2 R0) and can
balance the torque this force has about the sphere's centre, r m Omega^2 R0, by rolling
resistance (mu_r m g r >= r m Omega^2 R0, i.e. mu_r g >= Omega^2 R0); otherwise a free
sphere on a turntable rolls on circles of its own. Here Omega^2 R0 = 0.39 m/s^2,
mu g = 4.9 and mu_r g = 2.9 m/s^2. Then, after the transient:

* the sphere's velocity is Omega x r (2 %), and it stays at R0;
* the force on the wall is the weight, -m g e_z (1 %), plus the outward reaction of the
  centripetal force, m Omega^2 r (5 %);
* the wall's torque about its origin is (contact point) x (force on the wall) (1 %; the
  reaction of the rolling torque is 0.2 % of it);
* the angular impulse the wall received about z equals minus the angular momentum the
  sphere gained, -(m (r x v)_z + I omega_z) (2 %).
"""
import math

import numpy as np
import pytest

from conftest import (R, ROOT_E, ROOT_NU, STEEL_E, STEEL_NU, Recorder, e_star, make_materials,
                      sphere_mass)
from model.engine.simulation import Simulation
from model.geometry import disk
from model.validation import ParameterError

G = 9.81
OMEGA = 2 * math.pi
R0 = 10e-3


def test_sphere_is_carried_round_by_a_rotating_mesh_disk():
    mu, mu_r = 0.5, 0.3
    assert mu * G > OMEGA ** 2 * R0 and mu_r * G > OMEGA ** 2 * R0
    sim = Simulation(make_materials(pw=(0.45, mu, mu_r)), gravity=(0, 0, -G))
    sim.add_mesh("turntable", disk(0.02, 48), "steel", origin=(0, 0, 0))
    sim.set_wall_motion("turntable", angular_velocity_rad_s=(0, 0, OMEGA))
    m = sphere_mass()
    I = 0.4 * m * R ** 2
    d0 = (3 * m * G / (4 * e_star(ROOT_E, ROOT_NU, STEEL_E, STEEL_NU) * math.sqrt(R))) ** (2 / 3)
    start = np.array([R0 * math.cos(0.1), R0 * math.sin(0.1), R - d0])  # inside a triangle
    sim.add_particles(start[None], R, "root")
    sim.set_time_step()

    def sample(s):
        p, v = s.pos[0], s.vel[0]
        F = s.wall_force("turntable")
        T = s.wall_torque("turntable")
        c = np.array([p[0], p[1], 0.0])  # contact point on the disk
        return np.concatenate([p, v, F, T, np.cross(c, F), s.wall_angular_impulse("turntable"),
                               s.omega[0]])

    rec = Recorder(sample)
    sim.run(int(0.1 / sim.dt), chunk_steps=200, callback=rec)
    t, x = rec.arrays()
    p, v, F, T, cF, H, w = (x[:, 3 * k:3 * k + 3] for k in range(7))
    late = t > 0.05
    carried = np.cross([0, 0, OMEGA], p)
    err_v = np.linalg.norm(v - carried, axis=1) / np.linalg.norm(carried, axis=1)
    rho = np.hypot(p[:, 0], p[:, 1])
    Fz = F[late, 2].mean()
    e_r = p[:, :2] / rho[:, None]
    F_rad = np.sum(F[late, :2] * e_r[late], axis=1).mean()
    err_T = np.linalg.norm(T[late] - cF[late], axis=1).max() / np.linalg.norm(cF[late], axis=1).min()
    Lz = m * np.cross(p[-1], v[-1])[2] + I * w[-1, 2]
    print(f"max |v - Omega x r| / |Omega x r| after 0.05 s: {err_v[late].max():.2e}; radius "
          f"{rho[-1] * 1e3:.4f} mm; F_z {Fz:.5e} vs -m g {-m * G:.5e} ({Fz / (-m * G) - 1:+.3%}); "
          f"F_radial {F_rad:.4e} vs m W^2 r {m * OMEGA ** 2 * rho[-1]:.4e} "
          f"({F_rad / (m * OMEGA ** 2 * rho[-1]) - 1:+.2%}); torque vs c x F {err_T:.1e}; "
          f"angular impulse z {H[-1, 2]:.5e} vs -L_z {-Lz:.5e} ({H[-1, 2] / -Lz - 1:+.3%})")
    print("transient |v - Omega x r| / |Omega x r| at t =", [f"{tt:.3f}: {ee:.1e}" for tt, ee in zip(t[::60], err_v[::60])])
    assert err_v[late].max() < 0.02
    assert rho[-1] == pytest.approx(R0, rel=0.01)
    assert Fz == pytest.approx(-m * G, rel=0.01)
    assert F_rad == pytest.approx(m * OMEGA ** 2 * rho[-1], rel=0.05)
    assert err_T < 0.01
    assert H[-1, 2] == pytest.approx(-Lz, rel=0.02)
    # the wall is the only thing that turns the sphere: wall impulse = -sphere momentum
    assert np.allclose(sim.wall_impulse("turntable")[:2], -m * v[-1, :2], rtol=0.02,
                       atol=0.02 * m * np.linalg.norm(v[-1]))


def test_cylinder_opening_lets_spheres_through_only_inside_the_window():
    """A chamber cylinder with a window (where a feed chute joins it): a sphere fired
    radially through the window passes, one fired at the wall beside it bounces."""
    mt = make_materials()
    R0, r = 0.08, 1e-3
    sim = Simulation(mt)
    pos = np.array([[0.0, 0.0, 0.075], [0.02, 0.0, 0.075 * 0.96], [0.0, 0.03, 0.075]])
    v = 5.0
    vel = v * pos / np.linalg.norm(pos, axis=1)[:, None]
    vel[:, 1] = 0.0
    vel[2] = [0.0, 0.0, v]  # in the window's x range but beyond its length along the axis
    sim.add_particles(pos, r, "root", velocities=vel)
    sim.add_cylinder("wall", (0, 0, 0), (0, 1, 0), R0, inside=True, material="steel",
                     opening_direction=(0, 0, 1), opening_width_m=0.02, opening_length_m=0.04)
    sim.set_time_step(None, impact_speed_m_s=2 * v)
    sim.run(int(0.004 / sim.dt))
    rho = np.hypot(sim.pos[:, 0], sim.pos[:, 2])
    assert rho[0] > R0 + 5 * r and sim.vel[0, 2] > 0.99 * v  # through the window untouched
    assert rho[1] < R0 and sim.vel[1] @ pos[1] < 0  # beside the window (|x| > 10 mm): bounced
    assert rho[2] < R0 and sim.vel[2, 2] < 0  # beyond the window's half length (20 mm)
    with pytest.raises(ParameterError, match="opening_width_m"):
        sim.add_cylinder("w2", (0, 0, 0), (0, 1, 0), R0, opening_direction=(0, 0, 1),
                         opening_width_m=0.2)
    with pytest.raises(ParameterError, match="opening_direction"):
        sim.add_cylinder("w3", (0, 0, 0), (0, 1, 0), R0, opening_direction=(0, 1, 0),
                         opening_width_m=0.02)


def test_one_way_plane_stops_what_comes_from_its_side_and_passes_the_rest():
    """A check valve: a sphere rising at it from below bounces down; one falling through
    it from above passes untouched."""
    mt = make_materials()
    sim = Simulation(mt)
    sim.add_particles(np.array([[0.0, 0.0, -0.01], [0.05, 0.0, 0.01]]), 1e-3, "root",
                      velocities=np.array([[0.0, 0.0, 2.0], [0.0, 0.0, -2.0]]))
    sim.add_plane("flap", (0, 0, 0), (0, 0, -1), "steel", one_way=True)
    sim.set_time_step(None, impact_speed_m_s=4.0)
    e0 = sim.kinetic_energy()
    sim.run(int(0.008 / sim.dt))
    assert sim.pos[0, 2] < -1e-3 and -2.0 < sim.vel[0, 2] < -0.1  # stopped, sent back down
    assert sim.pos[1, 2] < -0.005 and sim.vel[1, 2] == pytest.approx(-2.0)  # passed
    assert sim.kinetic_energy() <= e0


def test_mesh_cells_list_every_triangle_a_sphere_in_them_can_touch():
    """The contact search looks only at the triangles of the cell of a sphere's centre
    (``geometry_kernels.bin_triangles``): for 4,000 random centres around a closed mesh (a
    box turned off the axes, triangles of many sizes), every triangle within the largest
    radius of the centre (brute force) is in that cell's list, and the lists are shorter
    than those of bounding-box binning (the pruning is real)."""
    from model.engine.geometry_kernels import closest_point_triangle
    from model.geometry import box
    rng = np.random.default_rng(7)
    a = 0.4
    rot = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    m = box((-6e-3, -4e-3, -3e-3), (6e-3, 4e-3, 3e-3)).transformed(rot)
    sim = Simulation(make_materials())
    sim.add_particles(np.zeros((1, 3)), R, "root")
    sim.add_mesh("body", m, "steel")
    sim._build_mesh_grids()
    lo, h, d = sim._grid_lo[0], sim._grid_cell[0], sim._grid_dims[0]
    tri = sim._tri[:, :3]
    assert np.allclose(np.einsum("kj,kj->k", sim._tri[:, 3], tri[:, 1] - tri[:, 0]), 0.0)
    found = 0
    for p in lo + rng.random((4000, 3)) * d * h:
        ix = np.minimum(np.floor((p - lo) / h).astype(int), d - 1)
        c = (ix[2] * d[1] + ix[1]) * d[0] + ix[0]
        listed = set(sim._cell_tris[sim._cell_start[c]:sim._cell_start[c + 1]].tolist())
        for k in range(len(tri)):
            q = np.array(closest_point_triangle(*p, *tri[k, 0], *tri[k, 1], *tri[k, 2]))
            if np.sum((p - q) ** 2) < R * R:
                found += 1
                assert k in listed
    assert found > 500
    # bounding-box binning (grown by the radius) lists more
    tmin = np.floor((tri.min(axis=1) - R - lo) / h).astype(int).clip(0, d - 1)
    tmax = np.floor((tri.max(axis=1) + R - lo) / h).astype(int).clip(0, d - 1)
    aabb = int(np.prod(tmax - tmin + 1, axis=1).sum())
    assert len(sim._cell_tris) < 0.9 * aabb



def test_near_cell_flags_cover_every_cell_within_the_skin():
    """Wall culling at a rebuild asks whether any grid cell within the skin of a particle
    lists a triangle; the one-look-up answer (``mesh_cell_near``: the cell or a neighbour
    lists one, valid for a skin up to one cell) must say yes wherever the box scan does,
    for points inside and up to two cells outside the grid, and must say no somewhere (it
    is not all ones)."""
    from model.engine import core
    from model.geometry import box
    rng = np.random.default_rng(3)
    m = box((-6e-3, -4e-3, -3e-3), (6e-3, 4e-3, 3e-3))
    sim = Simulation(make_materials())
    sim.add_particles(np.zeros((1, 3)), R, "root")
    sim.add_mesh("body", m, "steel")
    sim._build_mesh_grids()
    lo, h, d = sim._grid_lo, sim._grid_cell, sim._grid_dims
    near_core = numba_function(core._mesh_cell_near)
    listed_core = numba_function(core._mesh_cells_listed)
    yes = no = 0
    for p in lo[0] - 2 * h[0] + rng.random((3000, 3)) * (d[0] + 4) * h[0]:
        margin = h[0] * rng.random()
        box_scan = listed_core(0, *p, margin, lo, h, d, sim._grid_off, sim._cell_start)
        flag = near_core(0, *p, lo, h, d, sim._grid_off, sim._cell_near)
        assert flag or not box_scan
        yes += box_scan
        no += not flag
    assert yes > 300 and no > 300


def numba_function(inlined):
    """A callable of an inline="always" kernel helper (compiled apart, for the test)."""
    from numba import njit
    return njit(inlined.py_func)

def test_orientation_follows_the_spin_exactly_with_small_and_large_steps():
    """A free sphere spinning about z: its quaternion after n steps is (cos(w t / 2), 0, 0,
    sin(w t / 2)) to 1e-12, with the small-angle series (w dt / 2 < 1e-2) and with
    sin/cos."""
    for w in (3.0e2, 5.0e5):
        sim = Simulation(make_materials())
        sim.add_particles(np.zeros((1, 3)), R, "root")
        sim.omega[0] = (0.0, 0.0, w)
        sim.set_time_step(1e-7 if w < 1e3 else 1e-7 * 0.5)
        sim.run(400)
        t = sim.time_s
        ref = np.array([math.cos(0.5 * w * t), 0.0, 0.0, math.sin(0.5 * w * t)])
        assert np.abs(sim.quat[0] - ref).max() < 1e-12, (w, sim.quat[0], ref)
