"""No element ever leaves the mill through a wall: single elements are fired at tip speed
at every wall part (screen arc of the chamber wall, the inlet opening, the feed chute's
side walls, its lid and the opening's edges, both end walls, the teeth of the ring, the hub) and the turning hammers strike elements at rest; after every
few steps no centre may be outside the chamber or inside a solid part."""
import math
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from model.engine.simulation import Simulation  # noqa: E402
from model.parameters import load_root_model  # noqa: E402
from model.scenarios.mill.geometry import build_parts, load_mill_geometry  # noqa: E402

numba.set_num_threads(1)
R_EL = 1.5e-3
RPM = 2840.0


def _polar(r, deg, y=0.0):
    t = math.radians(deg)
    return np.array([r * math.cos(t), y, r * math.sin(t)])


def _radial(deg):
    t = math.radians(deg)
    return np.array([math.cos(t), 0.0, math.sin(t)])


def _tangential(deg):  # direction of the hammers' motion at angle deg (rotation +y)
    t = math.radians(deg)
    return np.array([math.sin(t), 0.0, -math.cos(t)])


@pytest.mark.parametrize("flap, analytic_rotor", [(True, False), (False, False), (True, True)])
def test_elements_fired_at_every_wall_part_stay_inside(flap, analytic_rotor):
    """With the feed chute's flap (a one-way wall) the shots up the chute stop under it;
    without it they reach the lid. The rotor as its mesh and as analytic solids."""
    parts = build_parts(load_mill_geometry(inlet__flap=flap), R_EL)
    g = parts.geometry
    omega = RPM * 2 * math.pi / 60
    v = g.tip_speed_m_s(RPM)  # 22.75 m/s
    hw = parts.half_width_m
    shots = []  # (name, position, velocity)
    for deg in (-150, -120, -90, -60, -30):  # screen arc, straight and glancing
        shots.append((f"screen {deg}", _polar(0.077, deg, 0.01), v * _radial(deg)))
        shots.append((f"screen glancing {deg}", _polar(0.077, deg, -0.01),
                      v * (0.6 * _radial(deg) + 0.8 * _tangential(deg))))
    # up the feed chute into its lid, against its side walls and the opening's edges
    xc = parts.chute_offset_m
    up = np.array([0.0, 0.0, 1.0])
    zc = math.sqrt(0.0795 ** 2 - xc ** 2)  # between the hammer tips and the wall
    shots.append(("chute lid", np.array([xc, 0.0, zc]), v * up))
    for sgn in (-1, 1):
        shots.append((f"chute side {sgn}", np.array([xc, 0.01 * sgn, zc]),
                      v * np.array([0.5 * sgn, 0.0, 0.866])))
        x = xc + sgn * (parts.chute_half_width_m - 0.2 * R_EL)  # half the sphere beside it
        shots.append((f"opening edge {sgn}", np.array([x, 0.0, math.sqrt(0.0795 ** 2 - x ** 2)]),
                      v * up))
    for sgn in (-1, 1):
        shots.append((f"end wall {sgn}", np.array([0.055, sgn * (hw - 3e-3), -0.02]),
                      np.array([0.0, sgn * v, 0.0])))
        shots.append((f"end wall corner {sgn}", np.array([0.0, sgn * (hw - 4e-3), 0.076]),
                      v * np.array([0.0, sgn * 0.7, 0.7])))
    for deg in (0.0, 30.0, 150.0, 200.0):  # tooth tips, head on and from the side
        shots.append((f"tooth {deg}", _polar(0.077, deg), v * _radial(deg)))
        shots.append((f"tooth side {deg}", _polar(0.0805, deg + 4.0), -v * _tangential(deg)))
    for k in range(4):  # hub between the hammers
        deg = g.rotor.first_hammer_deg + 90.0 * k + 45.0
        shots.append((f"hub {k}", _polar(0.045, deg), -v * _radial(deg)))
    for k in range(4):  # at rest in front of each hammer, and head on against it
        deg = g.rotor.first_hammer_deg + 90.0 * k - 12.0
        shots.append((f"hammer face {k}", _polar(0.070, deg, 0.005 * (k - 2)), np.zeros(3)))
        deg2 = g.rotor.first_hammer_deg + 90.0 * k - 25.0
        shots.append((f"hammer head-on {k}", _polar(0.060, deg2, -0.01), -v * _tangential(deg2)))
        # the tip's shot nearer the hammer than the face's: struck before the face's
        # element (struck first) can knock it into the tip clearance, out of reach
        shots.append((f"hammer tip {k}", _polar(0.0775, deg + 6.0, 0.0), np.zeros(3)))
    names = [s[0] for s in shots]
    pos = np.array([s[1] for s in shots])
    vel = np.array([s[2] for s in shots])

    root = load_root_model()
    sim = Simulation(root.material_table(), gravity=(0, 0, -9.81))
    rho = float(root.specimen["bulk_density_kg_m3"]) / float(root.specimen["solid_fraction"])
    sim.add_particles(pos, R_EL, "astragalus", density_kg_m3=rho, velocities=vel)
    rotor = parts.add_walls(sim, "steel", analytic_rotor=analytic_rotor)
    assert sim.wall(rotor).kind == ("rotor" if analytic_rotor else "mesh")
    sim.set_wall_motion(rotor, angular_velocity_rad_s=(0.0, omega, 0.0))
    assert not parts.outside(sim.pos).any()
    assert not parts.inside_solids(sim.pos).any()
    sim.set_time_step(None, impact_speed_m_s=2.5 * v)
    v0 = sim.vel.copy()
    hit = np.zeros(len(names), bool)
    max_overlap = 0.0
    reached_lid = np.zeros(len(names), bool)
    highest = np.full(len(names), -np.inf)
    w = sim.wall(rotor).index
    n_rounds = int(math.ceil(0.4 * 2 * math.pi / omega / (200 * sim.dt)))  # 0.4 revolutions
    for _ in range(n_rounds):
        sim.run(200, chunk_steps=200)
        out = parts.outside(sim.pos)
        inside = parts.inside_solids(sim.pos, sim.wall_R[w], sim.wall_origin[w])
        bad = np.flatnonzero(out | inside)
        assert bad.size == 0, f"elements through a wall: {[names[i] for i in bad]}"
        # overlaps with the chamber wall (outside the opening) and with the chute's lid
        rho_c = np.hypot(sim.pos[:, 0], sim.pos[:, 2])
        in_window = (np.abs(sim.pos[:, 0] - xc) < parts.chute_half_width_m) & (sim.pos[:, 2] > 0)
        ov = np.where(in_window, 0.0, rho_c + R_EL - parts.chamber_radius_m)
        ov = np.maximum(ov, sim.pos @ parts.chute_axis + R_EL - parts.chute_top_m)
        max_overlap = max(max_overlap, float(np.max(ov)) / R_EL)
        # in the chute and coming back down fast: only the lid can have turned it round
        reached_lid |= (sim.pos @ parts.chute_axis > parts.chamber_radius_m) & \
            (sim.vel @ parts.chute_axis < -0.2 * v)
        highest = np.maximum(highest, sim.pos[:, 2])
        sp = np.linalg.norm(sim.vel - v0, axis=1)
        hit |= sp > 0.3 * v
    assert hit.all(), f"never hit anything: {[names[i] for i in np.flatnonzero(~hit)]}"
    up_chute = [names.index(n) for n in ("chute lid", "chute side -1", "chute side 1")]
    if flap:  # stopped by the flap (sampled every 200 steps: within 2 radii above it)
        assert np.all(highest[up_chute] < parts.flap_z_m + 2 * R_EL), highest[up_chute]
    else:
        assert reached_lid[names.index("chute lid")], "the shot up the chute never reached its lid"
    # the deepest overlap with the chamber wall stays a fraction of the radius
    assert max_overlap < 0.6
