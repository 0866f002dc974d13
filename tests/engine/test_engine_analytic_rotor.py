"""The analytic hammer rotor (Simulation.add_rotor: a hub cylinder and hammer boxes).

- its force on a sphere equals a reference computed in the test from the solids (closest
  points, Hertz's law, the engine's merging of near-parallel normals) to round-off, for
  spheres all around it: on the hub's side and ends, on the hammers' faces, edges and
  corners, in the corners between hub and hammer; the hammers are placed as the mill's
  mesh builder places them; a centre inside a hammer is pushed out, never in;
- culling it (by distance from its axis, while it turns) changes nothing, bit for bit, in a
  stirred drum, and really skips the particles out of its reach;
- a checkpoint keeps it, with its picture, and continues bit for bit;
- bad arguments are refused by name.
"""
import math

import numpy as np
import pytest

from conftest import R, make_materials, wall_hertz_force
from model.engine.simulation import BondParameters, Simulation
from model.scenarios.mill.geometry import _merge, box_mesh, hub_mesh, rotation_about_y
from model.validation import ParameterError

HUB_R, HUB_W = 6e-3, 8e-3
N_HAM, TH0 = 3, math.radians(20.0)
X0, X1, HAM_W, HAM_T = 5e-3, 11e-3, 6e-3, 2e-3
SOLIDS = dict(hub_radius_m=HUB_R, hub_width_m=HUB_W, hammer_count=N_HAM, first_hammer_rad=TH0,
              hammer_inner_radius_m=X0, hammer_outer_radius_m=X1, hammer_width_m=HAM_W,
              hammer_thickness_m=HAM_T)


def rotor_mesh(edge):
    parts = [hub_mesh(HUB_R, HUB_W, edge)]
    for k in range(N_HAM):
        b = box_mesh((X0, -0.5 * HAM_W, -0.5 * HAM_T), (X1, 0.5 * HAM_W, 0.5 * HAM_T), edge)
        parts.append(b.transformed(rotation_about_y(TH0 + 2 * math.pi * k / N_HAM)))
    return _merge(parts, "rotor")


def probes(rng, n, fixed=()):
    """Sphere centres at 0.05-0.7 R off the rotor's surface (touching it), 2.1 R apart:
    points of the fine mesh's triangles moved out along the face normal."""
    mesh = rotor_mesh(0.25e-3)
    tri = mesh.triangles
    pts = [np.asarray(q, float) for q in fixed]
    while len(pts) < n + len(fixed):
        t = tri[rng.integers(len(tri))]
        u, v = rng.uniform(size=2)
        if u + v > 1:
            u, v = 1 - u, 1 - v
        p = t[0] + u * (t[1] - t[0]) + v * (t[2] - t[0])
        nrm = np.cross(t[1] - t[0], t[2] - t[0])
        p = p + nrm / np.linalg.norm(nrm) * rng.uniform(0.05, 0.7) * R
        if not inside_solids(p) and all(np.linalg.norm(p - q) > 2.1 * R for q in pts):
            pts.append(p)      # (faces inside another solid, e.g. the hub under a hammer, not)
    return np.array(pts)


def hammer_frames():
    """hammer k's frame -> world, as the mill's mesh builder turns it"""
    return [rotation_about_y(TH0 + 2 * math.pi * k / N_HAM) for k in range(N_HAM)]


BOX_LO, BOX_HI = np.array([X0, -0.5 * HAM_W, -0.5 * HAM_T]), np.array([X1, 0.5 * HAM_W, 0.5 * HAM_T])


def inside_solids(p):
    if math.hypot(p[0], p[2]) <= HUB_R and abs(p[1]) <= 0.5 * HUB_W:
        return True
    return any(np.all((Rk.T @ p >= BOX_LO) & (Rk.T @ p <= BOX_HI)) for Rk in hammer_frames())


def engine_forces(pos):
    sim = Simulation(make_materials(), gravity=(0, 0, 0))
    sim.add_particles(pos, R, "root")
    sim.add_rotor("rotor", material="steel", **SOLIDS)
    sim.set_time_step()
    sim.wall_force("rotor")
    return sim.force.copy(), sim


def reference_force(p, sim):
    """The rotor's force on a sphere at rest at p, computed here: each solid's closest point
    (the hub in cylinder coordinates, each hammer in the frame the mill's mesh builder
    turns it into; p outside them all), Hertz's normal force of each (the law at zero velocity), the contacts
    with normals within 2.6 degrees merged to the deepest (the engine's rule for walls)."""
    contacts = []
    rho = math.hypot(p[0], p[2])
    u = np.array([p[0], 0.0, p[2]]) / rho
    q = min(rho, HUB_R) * u + np.array([0.0, np.clip(p[1], -0.5 * HUB_W, 0.5 * HUB_W), 0.0])
    contacts.append(p - q)
    for Rk in hammer_frames():
        contacts.append(p - Rk @ np.clip(Rk.T @ p, BOX_LO, BOX_HI))
    return wall_hertz_force(sim, contacts)


def test_contacts_equal_a_reference_computed_from_the_solids():
    # corners between the hub and each hammer's faces, hammer tips' corners, the hub's end
    extra = []
    for k in range(N_HAM):
        c, s = math.cos(TH0 + 2 * math.pi * k / N_HAM), math.sin(TH0 + 2 * math.pi * k / N_HAM)
        for lx, ly, lz in ((HUB_R + 0.7 * R, 0.0, 0.5 * HAM_T + 0.7 * R),
                           (X1 + 0.5 * R, 0.5 * HAM_W + 0.5 * R, 0.5 * HAM_T + 0.5 * R)):
            extra.append((c * lx - s * lz, ly, s * lx + c * lz))
    extra.append((0.0, 0.5 * HUB_W + 0.6 * R, 0.5 * HUB_R))
    pos = probes(np.random.default_rng(5), 200, fixed=extra)
    fa, sim = engine_forces(pos)
    assert not any(inside_solids(p) for p in pos)
    ref, count = zip(*(reference_force(p, sim) for p in pos))
    ref = np.array(ref)
    mag = np.linalg.norm(ref, axis=1)
    assert np.all(mag > 0)
    assert np.allclose(fa, ref, rtol=1e-9, atol=1e-9 * mag.max())
    assert all(c == 2 for c in count[0:6:2])     # the hub-hammer corners: two contacts
    assert max(count) == 2 and sum(c == 1 for c in count) > 150


def test_a_centre_inside_a_hammer_is_pushed_out_through_the_nearest_face():
    c, s = math.cos(TH0), math.sin(TH0)
    lx, lz = 0.5 * (HUB_R + X1), 0.5 * HAM_T - 0.2 * R   # inside, 0.2 R from the +z face
    f = engine_forces(np.array([[c * lx - s * lz, 0.0, s * lx + c * lz]]))[0][0]
    out = np.array([-s, 0.0, c])                          # the hammer's +z face normal
    assert f @ out > 0.999 * np.linalg.norm(f)


def drum(cull):
    """Bonded and loose spheres in a drum between two end planes, stirred by a turning
    rotor (its hammers 3 radii from the end planes); none starts inside the rotor."""
    rng = np.random.default_rng(7)
    sim = Simulation(make_materials(), gravity=(0, 0, -9.81))
    g = np.stack(np.meshgrid(*[np.arange(14), np.arange(6), np.arange(14)], indexing="ij"),
                 -1).reshape(-1, 3)
    x = (g - [6.5, 2.5, 6.5]) * 2.05 * R
    tip = 7e-3
    rotor = {**SOLIDS, "hub_radius_m": 1.5 * R, "hammer_inner_radius_m": R,
             "hammer_outer_radius_m": tip, "hub_width_m": 8 * R, "hammer_width_m": 8 * R}
    clear = np.array([not any(np.all(np.abs(Rk.T @ p - [0.5 * (tip + R), 0, 0])
                                     < [0.5 * (tip - R) + 1.1 * R, 5.1 * R, 0.5 * HAM_T + 1.1 * R])
                              for Rk in hammer_frames()) for p in x])
    x = x[(np.hypot(x[:, 0], x[:, 2]) < 0.0135) & (np.hypot(x[:, 0], x[:, 2]) > 2.7 * R) & clear]
    sim.add_particles(x, rng.uniform(0.9, 1.0, len(x)) * R, "root",
                      velocities=rng.normal(0, 0.3, x.shape))
    sim.bond_touching(1.1, BondParameters(1e11, 5e10, 2e5, 2e5, 0.5 * R),
                      indices=np.arange(len(x) // 3))
    sim.add_cylinder("drum", (0, 0, 0), (0, 1, 0), 0.0145, length_m=0.02, inside=True)
    sim.add_plane("front", (0, -7 * R, 0), (0, 1, 0), "steel")
    sim.add_plane("back", (0, 7 * R, 0), (0, -1, 0), "steel")
    sim.add_rotor("rotor", material="steel", mesh=rotor_mesh(1e-3), **rotor)
    sim.set_wall_motion("rotor", angular_velocity_rad_s=(0, 600.0, 0))
    sim.cull_walls = cull
    sim.set_time_step(impact_speed_m_s=8.0)
    return sim


def same(a, b):
    for k in a._STATE:
        if k in ("wall_near", "wall_ref"):
            continue
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k


def test_culling_a_turning_rotor_is_exact_and_skips_particles(tmp_path):
    a, b = drum(True), drum(False)
    a.run(1200, chunk_steps=400)
    b.run(1200, chunk_steps=400)
    assert a.rebuilds > 3
    assert np.any(a.wall_impulse("rotor") != 0)
    assert np.abs(a.vel).max() < 10.0           # stirred (tips at 4.2 m/s), not blown apart
    same(a, b)
    assert np.array_equal(a.wall_torque("rotor"), b.wall_torque("rotor"))
    w = a.wall("rotor").index
    act = a.active.astype(bool)
    reach = (a.wall_near[act] >> w) & 1
    assert 0 < reach.sum() < 0.7 * act.sum()     # the rotor is culled for the far ones
    # checkpoint: the rotor and its picture come back, and the run continues bit for bit
    p = tmp_path / "rotor.npz"
    a.save_checkpoint(p)
    back = Simulation.load_checkpoint(p)
    assert back.wall("rotor").kind == "rotor"
    assert np.array_equal(back.mesh_world_vertices("rotor")[0], a.mesh_world_vertices("rotor")[0])
    a.run(400)
    back.run(400)
    same(a, back)


@pytest.mark.parametrize("name, value", [("hammer_count", 2.5), ("hub_radius_m", -1e-3),
                                         ("hammer_inner_radius_m", 0.02)])
def test_bad_rotor_arguments_are_refused_by_name(name, value):
    sim = Simulation(make_materials())
    with pytest.raises(ParameterError, match=name):
        sim.add_rotor("rotor", material="steel", **{**SOLIDS, name: value})


def test_the_rotor_stores_its_reach_and_a_checkpoint_without_it_gets_it_back(tmp_path):
    """The reach the culling and the contact search use (stored, no square root per
    particle) is the formula's; a checkpoint written before the reach was stored (12
    parameters per wall) is given it on loading."""
    from model.engine.geometry_kernels import rotor_reach_of
    a = drum(True)
    w = a.wall("rotor").index
    assert tuple(a.wall_param[w, 12:14]) == rotor_reach_of(a.wall_param[w])
    p = tmp_path / "rotor.npz"
    a.save_checkpoint(p)
    z = dict(np.load(p, allow_pickle=False))
    z["wall_param"] = z["wall_param"][:, :12]
    np.savez(tmp_path / "old.npz", **z)
    back = Simulation.load_checkpoint(tmp_path / "old.npz")
    assert np.array_equal(back.wall_param, a.wall_param)
    a.run(300)
    back.run(300)
    same(a, back)
