"""Coulomb friction and rolling friction against rigid-body mechanics.

Inclined plane: the plane z = 0 stays put and gravity is tilted by alpha about y,
g = 9.81 (sin alpha, 0, -cos alpha), so "down the slope" is +x.

* Sphere (I = 2/5 m r^2) starting at rest. Rolling without slip: m a = m g sin - F,
  I a / r^2 = F  =>  a = 5/7 g sin alpha with F = 2/7 m g sin alpha; it needs
  F <= mu m g cos alpha, i.e. mu >= 2/7 tan alpha. Below that it slips: a = g (sin - mu cos)
  and its spin grows at 5 mu g cos alpha / (2 r).
* Block: four bonded spheres in a 2r x 2r square (cannot roll). Sticks while
  tan alpha < mu, slides with a = g (sin alpha - mu cos alpha) when tan alpha > mu.

Rolling friction (EDEM type A): a constant torque mu_r F_n r opposing the rotation. A
sphere rolling without slip on a level plane (omega = v / r about y, F_n = m g):
m a = F, I a / r = -r F - mu_r m g r  =>  a = -mu_r g / (1 + I / (m r^2)) = -5/7 mu_r g,
so it stops after v0^2 / (2 * 5/7 mu_r g), if mu >= 5/7 mu_r keeps it from slipping.

Spheres start at the static Hertz overlap d0 = (3 m g cos alpha / (4 E* sqrt(r)))^(2/3).
Accelerations are slopes of a least-squares line through v(t) after a 2 ms transient.
"""
import math

import numpy as np
import pytest

from conftest import (R, ROOT_E, ROOT_NU, STEEL_E, STEEL_NU, Recorder, e_star, make_materials,
                      sphere_mass)
from model.engine.simulation import BondParameters, Simulation

G = 9.81
ES = e_star(ROOT_E, ROOT_NU, STEEL_E, STEEL_NU)


def resting_overlap(load):
    return (3.0 * load / (4.0 * ES * math.sqrt(R))) ** (2.0 / 3.0)


def incline_sim(alpha_deg, mu, mu_r=0.0):
    a = math.radians(alpha_deg)
    sim = Simulation(make_materials(pw=(0.45, mu, mu_r)),
                     gravity=(G * math.sin(a), 0.0, -G * math.cos(a)))
    sim.add_plane("slope", (0, 0, 0), (0, 0, 1), "steel")
    return sim, a


def slope_of(t, v, t0=2e-3):
    t, v = np.asarray(t), np.asarray(v)
    k = t > t0
    return np.polyfit(t[k], v[k], 1)[0]


@pytest.mark.parametrize("mu,rolls", [(0.3, True), (0.05, False)])
def test_sphere_on_incline_rolls_or_slips(mu, rolls):
    alpha = 20.0
    sim, a = incline_sim(alpha, mu)
    m = sphere_mass()
    d0 = resting_overlap(m * G * math.cos(a))
    sim.add_particles([[0, 0, R - d0]], R, "root")
    sim.set_time_step()
    assert (mu >= 2.0 / 7.0 * math.tan(a)) == rolls
    rec = Recorder(lambda s: (s.vel[0, 0], s.omega[0, 1], s.vel[0, 0] - R * s.omega[0, 1]))
    sim.run(int(0.02 / sim.dt), chunk_steps=200, callback=rec)
    t, x = rec.arrays()
    acc = slope_of(t, x[:, 0])
    alpha_ang = slope_of(t, x[:, 1])
    if rolls:
        expected = 5.0 / 7.0 * G * math.sin(a)
        slip = np.abs(x[t > 2e-3, 2]).max() / np.abs(x[-1, 0])
        print(f"rolls: a = {acc:.5f} vs 5/7 g sin = {expected:.5f} ({acc / expected - 1:+.3%}); "
              f"max slip speed / speed {slip:.1e}")
        assert slip < 1e-3
        assert acc == pytest.approx(expected, rel=0.02)
        assert alpha_ang == pytest.approx(expected / R, rel=0.02)
    else:
        expected = G * (math.sin(a) - mu * math.cos(a))
        exp_ang = 5.0 * mu * G * math.cos(a) / (2.0 * R)
        print(f"slips: a = {acc:.5f} vs g (sin - mu cos) = {expected:.5f} "
              f"({acc / expected - 1:+.3%}); spin-up {alpha_ang:.2f} vs {exp_ang:.2f} rad/s^2 "
              f"({alpha_ang / exp_ang - 1:+.3%})")
        assert acc == pytest.approx(expected, rel=0.02)
        assert alpha_ang == pytest.approx(exp_ang, rel=0.02)


@pytest.mark.parametrize("alpha_deg", [25.0, 12.0])
def test_block_slides_when_tan_above_mu_and_sticks_below(alpha_deg):
    mu = 0.3
    sim, a = incline_sim(alpha_deg, mu, mu_r=0.5)
    m = sphere_mass()
    d0 = resting_overlap(m * G * math.cos(a))
    x = np.array([[0, 0, 0], [2 * R, 0, 0], [0, 2 * R, 0], [2 * R, 2 * R, 0]], float)
    x[:, 2] = R - d0
    sim.add_particles(x, R, "root")
    assert sim.bond_touching(1.05, BondParameters(1e11, 5e10, 1e12, 1e12, 0.5 * R)) == 4
    sim.set_time_step()
    rec = Recorder(lambda s: s.vel[:, 0].mean())
    T = 0.02
    sim.run(int(T / sim.dt), chunk_steps=200, callback=rec)
    t, v = rec.arrays()
    moved = sim.pos[:, 0].mean() - x[:, 0].mean()
    free = 0.5 * G * math.sin(a) * T ** 2  # distance without friction
    if math.tan(a) > mu:
        expected = G * (math.sin(a) - mu * math.cos(a))
        acc = slope_of(t, v)
        print(f"alpha {alpha_deg}: slides, a = {acc:.5f} vs {expected:.5f} "
              f"({acc / expected - 1:+.3%})")
        assert acc == pytest.approx(expected, rel=0.02)
    else:
        print(f"alpha {alpha_deg}: moved {moved:.2e} m in {T} s ({moved / free:.1e} of a "
              f"frictionless slide), final speed {abs(v[-1]):.1e} m/s")
        assert abs(moved) < 1e-4 * free  # elastic tangential creep only
        assert abs(v[-1]) < 1e-4 * G * math.sin(a) * T


def test_rolling_friction_stops_a_rolling_sphere_at_the_predicted_distance():
    mu_r, v0 = 0.1, 0.02
    sim = Simulation(make_materials(pw=(0.45, 0.5, mu_r)), gravity=(0, 0, -G))
    sim.add_plane("floor", (0, 0, 0), (0, 0, 1), "steel")
    m = sphere_mass()
    sim.add_particles([[0, 0, R - resting_overlap(m * G)]], R, "root", velocities=[[v0, 0, 0]])
    sim.omega[0, 1] = v0 / R  # rolling without slip
    sim.set_time_step()
    decel = 5.0 / 7.0 * mu_r * G
    t_stop = v0 / decel
    d_expected = v0 ** 2 / (2 * decel)
    rec = Recorder(lambda s: s.vel[0, 0])
    sim.run(int(1.5 * t_stop / sim.dt), chunk_steps=100, callback=rec)
    t, v = rec.arrays()
    d = sim.pos[0, 0]
    acc = slope_of(t[t < 0.8 * t_stop], v[t < 0.8 * t_stop], t0=1e-3)
    print(f"stopping distance {d:.5e} vs {d_expected:.5e} m ({d / d_expected - 1:+.3%}); "
          f"deceleration {-acc:.4f} vs 5/7 mu_r g = {decel:.4f} ({-acc / decel - 1:+.3%}); "
          f"final v {sim.vel[0, 0]:.1e}, omega {sim.omega[0, 1]:.1e}")
    assert d == pytest.approx(d_expected, rel=0.05)
    assert -acc == pytest.approx(decel, rel=0.05)
    assert abs(sim.vel[0, 0]) < 1e-3 * v0 and abs(sim.omega[0, 1]) * R < 1e-3 * v0
