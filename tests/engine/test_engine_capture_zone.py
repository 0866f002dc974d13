"""The capture zone (a screen in a cylinder wall, ``Simulation.set_capture_zone``).

No gravity, no walls: spheres fly at constant velocity, so the step at which a sphere's
surface comes within k r of the cylinder R is known in closed form: the first step n with
rho0 + n v dt >= R - (1 + k) r. Checked:

* a free sphere heading for the arc is taken out at exactly that step (active 0, velocity
  zeroed, its position frozen where the step put it), and listed once by take_captured;
* a sphere heading for the cylinder outside the arc's span, or beyond its half length,
  flies on;
* two spheres joined by an intact bond fly through the band untouched; once their bond is
  broken (between calls, without a neighbour rebuild) both are taken out at the next step;
* a checkpoint keeps the record and what has been taken;
* a marking zone (``mark=True``) takes nothing out: it notes each visitor, bonded or not,
  at every step it is in the band, and take_captured lists the visitors since the last call;
* bad zones are refused by name.
"""
import math

import numpy as np
import pytest

from conftest import R, make_materials
from model.engine.simulation import BondParameters, Simulation
from model.validation import ParameterError

RC = 20e-3          # cylinder radius (m)
K = 0.5             # band ratio
V = 2.0             # speed (m/s)
CENTRE = -0.5 * math.pi   # the arc at the bottom: angle from e1 = x towards e2 = z
HALF_SPAN = math.pi / 6
HALF_LEN = 10e-3
N_HIT = 40          # steps until the free sphere reaches the band (mid-step)
GAP = 0.02 * R


def build():
    sim = Simulation(make_materials(), gravity=(0, 0, 0))
    dt = 1e-6
    z0 = RC - (1 + K) * R - (N_HIT - 0.5) * V * dt
    L = 2 * R + GAP
    pos = [[0.0, 0.0, -z0],                                         # 0: free, into the arc
           [z0, 0.0, 0.0],                                          # 1: free, outside the span
           [0.0, 2 * HALF_LEN, -z0],                                # 2: free, beyond half length
           [3 * R, 0.5 * L, -z0], [3 * R, -0.5 * L, -z0]]           # 3-4: bonded pair
    vel = [[0, 0, -V], [V, 0, 0], [0, 0, -V], [0, 0, -V], [0, 0, -V]]
    sim.add_particles(pos, R, "root", velocities=vel)
    sim.add_bonds([(3, 4)], BondParameters(1e11, 5e10, 1e12, 1e12, 0.5 * R))
    sim.set_time_step(dt)
    sim.set_capture_zone((0, 0, 0), (1, 0, 0), (0, 0, 1), RC, CENTRE, HALF_SPAN, K, HALF_LEN)
    return sim, z0


def test_free_sphere_is_taken_out_at_the_step_it_reaches_the_band(tmp_path):
    sim, z0 = build()
    sim.run(N_HIT - 1, chunk_steps=7)
    assert sim.active.tolist() == [1, 1, 1, 1, 1]
    assert sim.take_captured()[0].size == 0
    sim.run(1)
    assert sim.active.tolist() == [0, 1, 1, 1, 1]
    assert sim.captured_step[0] == N_HIT
    assert np.all(sim.vel[0] == 0.0) and np.all(sim.omega[0] == 0.0)
    frozen = sim.pos[0].copy()
    rho = math.hypot(frozen[0], frozen[2])
    assert RC - rho - R <= K * R < RC - (rho - V * sim.dt) - R   # in the band, not a step before
    idx, steps = sim.take_captured()
    assert idx.tolist() == [0] and steps.tolist() == [N_HIT]
    sim.run(600)   # all fly on past the cylinder's radius (~415 steps): only the bonded pair
    assert np.all(sim.pos[0] == frozen)
    assert sim.active.tolist() == [0, 1, 1, 1, 1]
    assert math.hypot(sim.pos[1, 0], sim.pos[1, 2]) > RC      # outside the span: flew on
    assert math.hypot(sim.pos[2, 0], sim.pos[2, 2]) > RC      # beyond the half length
    assert math.hypot(sim.pos[3, 0], sim.pos[3, 2]) > RC and sim.bond_intact[0] == 1
    assert sim.take_captured()[0].size == 0
    # the bond broken between calls (the engine's bond list still lists it): both go next step
    sim.bond_intact[0] = 0
    step = sim.step
    sim.run(2)
    assert sim.active.tolist() == [0, 1, 1, 0, 0]
    idx, steps = sim.take_captured()
    assert idx.tolist() == [3, 4] and steps.tolist() == [step + 1, step + 1]
    # a checkpoint keeps the record and what was taken
    path = tmp_path / "c.npz"
    sim.save_checkpoint(path)
    back = Simulation.load_checkpoint(path)
    assert np.array_equal(back.captured_step, sim.captured_step)
    assert np.array_equal(back.capture_zone, sim.capture_zone)
    assert back.take_captured()[0].size == 0


def test_a_marking_zone_notes_every_visitor_and_takes_none_out():
    sim, _ = build()
    sim.set_capture_zone((0, 0, 0), (1, 0, 0), (0, 0, 1), RC, CENTRE, HALF_SPAN, K, HALF_LEN,
                         mark=True)
    sim.run(N_HIT - 1, chunk_steps=7)
    # the bonded pair, off the axis (larger rho), is in the band already; noted, not taken
    assert sim.captured_step[0] == -1
    assert sim.captured_step[3] == N_HIT - 1 and sim.captured_step[4] == N_HIT - 1
    assert sim.take_captured()[0].tolist() == [3, 4]
    sim.run(1)
    assert sim.active.tolist() == [1, 1, 1, 1, 1]
    assert sim.captured_step[0] == N_HIT                 # the same step as a take-out
    assert sim.vel[0, 2] == -V                           # flies on
    assert sim.captured_step[1] == -1 and sim.captured_step[2] == -1
    # noted at every step in the band (a step's last visit counts)
    sim.run(5)
    assert sim.captured_step[0] == N_HIT + 5
    idx, steps = sim.take_captured()
    assert idx.tolist() == [0, 3, 4] and steps.tolist() == [N_HIT + 5] * 3
    assert sim.take_captured()[0].size == 0                # nothing new since
    sim.run(1)
    assert sim.take_captured()[0].tolist() == [0, 3, 4]
    assert sim.active.tolist() == [1, 1, 1, 1, 1]


def test_a_zone_of_a_state_before_the_mark_mode_takes_free_spheres_out():
    sim, _ = build()
    sim.capture_zone = sim.capture_zone[:-1]             # as saved before the mode existed
    sim.run(N_HIT)
    assert sim.active.tolist() == [0, 1, 1, 1, 1]


def test_without_a_zone_nothing_is_taken_out():
    sim, _ = build()
    sim.clear_capture_zone()
    sim.run(3 * N_HIT)
    assert sim.active.tolist() == [1, 1, 1, 1, 1]
    assert np.all(sim.captured_step == -1)


@pytest.mark.parametrize("change, name", [
    (dict(e2=(0, 1, 1)), "orthonormal"),
    (dict(radius_m=0.0), "radius_m"),
    (dict(half_span_rad=4.0), "half_span_rad"),
    (dict(band_ratio=-1.0), "band_ratio"),
    (dict(half_length_m=0.0), "half_length_m"),
])
def test_bad_zones_are_refused_by_name(change, name):
    sim, _ = build()
    args = dict(origin=(0, 0, 0), e1=(1, 0, 0), e2=(0, 0, 1), radius_m=RC, centre_rad=CENTRE,
                half_span_rad=HALF_SPAN, band_ratio=K, half_length_m=HALF_LEN)
    args.update(change)
    with pytest.raises(ParameterError, match=name):
        sim.set_capture_zone(**args)
