"""A triangle mesh touches a sphere as the solid it bounds does, however it is cut into
triangles: no extra contacts where a sphere reaches over an edge between triangles.

- A box (turned off the axes), its faces cut into triangles much smaller than the sphere
  and into triangles larger than it: the force on spheres all around it (on its faces,
  over its edges and corners, centres from 0.05 to 0.95 R off the surface) equals Hertz's
  law for the single closest point of the solid box, to round-off.
- A valley (a wall standing on a floor, one mesh): a sphere in the corner gets the two
  faces' contacts and nothing from the corner line; on the floor beside the wall, on the
  wall's face, over its top ridge, one contact each. Reference: each box's closest point,
  with the engine's merging of near-parallel normals.

Before the fix (README "Walls") a sphere whose closest point lay on a triangle's face
within R of an edge got a second, tilted contact from the neighbouring triangle: these
tests failed there by up to the whole force.
"""
import math

import numpy as np
import pytest

from conftest import R, hertz_normal, make_materials, wall_hertz_force
from model.engine.simulation import Simulation
from model.scenarios.mill.geometry import _merge, box_mesh

TURN = np.array([[math.cos(0.5), 0.0, math.sin(0.5)], [0.0, 1.0, 0.0],
                 [-math.sin(0.5), 0.0, math.cos(0.5)]]) @ \
    np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.3), -math.sin(0.3)],
              [0.0, math.sin(0.3), math.cos(0.3)]])


def engine_forces(pos, mesh):
    sim = Simulation(make_materials(), gravity=(0, 0, 0))
    sim.add_particles(pos, R, "root")
    sim.add_mesh("body", mesh, "steel")
    sim.set_time_step()
    sim.wall_force("body")
    return sim.force.copy(), sim


def spaced(candidates, gap=2.1 * R):
    pts = []
    for p in candidates:
        if all(np.linalg.norm(p - q) > gap for q in pts):
            pts.append(p)
    return np.array(pts)


def box_probes(rng, lo, hi, n):
    """Centres (box frame) touching the box: over its faces (0.05-0.7 R out), over its
    edges and corners (0.3-0.95 R from them, outside both or all three faces)."""
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    out = []
    for _ in range(n):
        kind = rng.integers(3)
        s = rng.choice([-1.0, 1.0], size=3)
        u = rng.uniform(-1, 1, size=3) * h
        if kind == 0:        # face: one coordinate on the face, out along its normal
            k = rng.integers(3)
            u[k] = s[k] * (h[k] + rng.uniform(0.05, 0.7) * R)
        else:                # edge (kind 1) or corner (kind 2): out along a mixed normal
            ks = rng.choice(3, size=kind + 1, replace=False)
            d = np.zeros(3)
            d[ks] = s[ks] * rng.uniform(0.2, 1.0, size=ks.size)
            d /= np.linalg.norm(d)
            u[ks] = s[ks] * h[ks]
            u = u + d * rng.uniform(0.3, 0.95) * R
        out.append(c + u)
    return out


@pytest.mark.parametrize("edge", [0.4 * R, 3.0 * R])
def test_a_box_cut_into_triangles_touches_like_the_solid_box(edge):
    rng = np.random.default_rng(11)
    lo, hi = np.array([-6e-3, -4e-3, -3e-3]), np.array([6e-3, 4e-3, 3e-3])
    mesh = box_mesh(lo, hi, edge).transformed(TURN)
    local = spaced(box_probes(rng, lo, hi, 1500))
    pos = local @ TURN.T
    F, sim = engine_forces(pos, mesh)
    worst = 0.0
    for i, p in enumerate(local):
        ref, k = wall_hertz_force(sim, [p - np.clip(p, lo, hi)])
        assert k == 1
        ref = TURN @ ref
        err = np.linalg.norm(F[i] - ref) / np.linalg.norm(ref)
        worst = max(worst, err)
        assert err < 1e-9, (i, p, F[i], ref)
    print(f"{len(local)} spheres, triangles {edge / R:.1f} R: largest relative error {worst:.1e}")
    assert len(local) > 150


def test_a_sphere_in_a_valley_gets_both_faces_and_nothing_from_the_corner():
    rng = np.random.default_rng(5)
    floor = (np.array([-4e-3, -10e-3, -1e-3]), np.array([4e-3, 10e-3, 0.0]))
    wall = (np.array([-4e-3, -10e-3, 0.0]), np.array([-2e-3, 10e-3, 4e-3]))
    mesh = _merge([box_mesh(*floor, 0.5 * R), box_mesh(*wall, 0.5 * R)], "valley")
    cand = []
    for _ in range(400):
        y = rng.uniform(-9.5e-3, 9.5e-3)
        a, b = rng.uniform(0.3, 0.95, size=2) * R
        cand.append(np.array([-2e-3 + a, y, b]))                           # in the corner
        cand.append(np.array([rng.uniform(-1e-3, 3.5e-3), y, rng.uniform(0.05, 0.7) * R]))  # floor
        cand.append(np.array([-2e-3 + rng.uniform(0.05, 0.7) * R, y, rng.uniform(1e-3, 3.5e-3)]))  # wall
        t = rng.uniform(0.0, 0.5 * math.pi)                                  # over the ridge
        cand.append(np.array([-2e-3, y, 4e-3]) + rng.uniform(0.3, 0.95) * R
                    * np.array([math.cos(t), 0.0, math.sin(t)]))
    pos = spaced(cand)
    F, sim = engine_forces(pos, mesh)
    twos = 0
    for i, p in enumerate(pos):
        ref, k = wall_hertz_force(sim, [p - np.clip(p, *floor), p - np.clip(p, *wall)])
        twos += k == 2
        assert np.linalg.norm(F[i] - ref) <= 1e-9 * np.linalg.norm(ref), (i, p, F[i], ref)
    print(f"{len(pos)} spheres, {twos} touching both faces")
    assert twos >= 10  # spheres in the corner touching both faces


def test_a_solid_mesh_pushes_a_centre_that_passed_a_face_back_out():
    """``add_mesh(..., solid=True)``: a centre s behind the top face of a closed box (and
    more than R from every other face) is pushed out along the face normal with Hertz's
    force for the depth R + s; as a two-sided mesh the same box pulls it on in (depth
    R - s, normal inwards: in a plate one diameter thick that holds a centre inside, as
    the mill's chute plates held elements before they were solids)."""
    rng = np.random.default_rng(2)
    lo, hi = np.array([-6e-3, -6e-3, -4e-3]), np.array([6e-3, 6e-3, 0.0])
    mesh = box_mesh(lo, hi, 2 * R)
    s = rng.uniform(0.05, 0.9, 40) * R
    xy = spaced(np.column_stack([rng.uniform(-3.5e-3, 3.5e-3, (200, 2)), np.zeros(200)]))[:len(s)]
    pos = np.column_stack([xy[:, :2], -s[:len(xy)]])
    for solid in (True, False):
        sim = Simulation(make_materials(), gravity=(0, 0, 0))
        sim.add_particles(pos, R, "root")
        sim.add_mesh("body", mesh, "steel", solid=solid)
        sim.set_time_step()
        sim.wall_force("body")
        for i, p in enumerate(pos):   # p[2] = -s < 0
            ref = (hertz_normal(sim, (0.0, 0.0, 1.0), R - p[2]) if solid
                   else hertz_normal(sim, (0.0, 0.0, -1.0), R + p[2]))
            np.testing.assert_allclose(sim.force[i], ref, rtol=1e-9, atol=1e-12)
