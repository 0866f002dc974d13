"""Free vibration of two bonded spheres: axial, twist, bending and shear frequencies.

Two equal spheres (mass m, moment of inertia I = (2/5) m r^2) at centre distance
L = 2 r + g (a small gap g, so there is no contact), joined by one parallel bond of radius
R_B < r: A = pi R_B^2, J = pi R_B^4 / 2, I_B = J / 2, stiffness per area k_n, k_s. The bond
acts at its centre, at the lever arm l_c = L / 2 from each centre. Particle 0 sits at +x,
particle 1 at -x (n = e_x points from 1 to 0). With u_0 = -u_1 (centre of mass at rest):

* axial: m u'' / 2 = -k_n A u (u = relative stretch)      -> w^2 = k_n A / (m / 2)
* twist, theta_0 = -theta_1 about n: the twist moment is -k_s J (theta_0 - theta_1), so
  I theta_rel'' = -2 k_s J theta_rel                      -> w^2 = k_s J / (I / 2)
* bending, theta_0 = -theta_1 about e_y: the bond-centre velocities of the two spheres,
  w x (-l_c n) and -w x (l_c n), are equal, so no shear is produced, only the bending
  moment -k_n I_B theta_rel                                -> w^2 = k_n I_B / (I / 2)
* shear: transverse relative displacement u = z_0 - z_1 and equal rotations theta about
  e_y (the antisymmetric rotation is the bending mode above, decoupled). The shear
  displacement at the bond centre is s = u + 2 l_c theta (a rigid rotation, u = -L phi,
  theta = phi, gives s = 0). The shear force -k_s A s acts on sphere 0 and +k_s A s on 1;
  each feels the torque -l_c k_s A s about e_y; the relative rotation stays zero, so
  there is no bending moment:
      m u'' / 2 = -k_s A s,   I theta'' = -l_c k_s A s
  =>  s'' = -k_s A (2 / m + 2 l_c^2 / I) s               -> w^2 = k_s A (2/m + L^2 / (2 I))
  the second mode of this 2-DOF system is the rigid rotation (w = 0); it is not excited
  when the angular momentum is zero: 2 I theta' = m L u' / 2, so the initial state is a
  pure shear mode and z_0(t) oscillates at the shear frequency.

Frequencies are measured from the zero crossings over >= 20 periods and compared within
1 %; the engine's default (stable) time step is used, so the velocity Verlet dispersion
is part of that error. Velocity Verlet on a linear mode has exactly
cos(w_num dt) = 1 - (w dt)^2 / 2, i.e. w_num = (2 / dt) asin(w dt / 2) ~ w (1 + (w dt)^2/24),
and the incremental bond law is exactly linear here (F_{n+1} = F_n - k v_{n+1/2} dt =
-k x_{n+1}), so the measured frequencies must also match that discrete value within 0.05 %:
a check of the stiffnesses that does not depend on the time step.
"""
import math

import numpy as np
import pytest

from conftest import R, make_materials, sphere_mass, zero_crossing_frequency
from model.engine.simulation import BondParameters, Simulation

TOL = 0.01
KN, KS = 1.0e11, 5.0e10
RB = 0.5 * R
GAP = 0.02 * R
L = 2 * R + GAP


def bonded_pair():
    sim = Simulation(make_materials(), gravity=(0, 0, 0))
    sim.add_particles([[0.5 * L, 0, 0], [-0.5 * L, 0, 0]], R, "root")
    sim.add_bonds([(0, 1)], BondParameters(KN, KS, 1e12, 1e12, RB))
    sim.set_time_step()
    return sim


def measure(sim, signal, periods, w_expected):
    n = int(periods * 2 * math.pi / w_expected / sim.dt)
    t, x = [], []
    for _ in range(n):
        sim.run(1, chunk_steps=1)
        t.append(sim.time_s)
        x.append(signal(sim))
    assert sim.contact_count() == 0
    return zero_crossing_frequency(t, x)


def test_axial_twist_bending_and_shear_frequencies():
    m = sphere_mass()
    I = 0.4 * m * R ** 2
    A = math.pi * RB ** 2
    J = 0.5 * math.pi * RB ** 4
    IB = 0.5 * J
    expected = dict(axial=math.sqrt(KN * A / (0.5 * m)),
                    twist=math.sqrt(KS * J / (0.5 * I)),
                    bending=math.sqrt(KN * IB / (0.5 * I)),
                    shear=math.sqrt(KS * A * (2.0 / m + L ** 2 / (2.0 * I))))
    errors, errors_discrete = {}, {}
    for mode, w in expected.items():
        sim = bonded_pair()
        if mode == "axial":
            sim.vel[0, 0], sim.vel[1, 0] = 5e-4, -5e-4
            signal = lambda s: s.pos[0, 0] - s.pos[1, 0]
        elif mode == "twist":
            sim.omega[0, 0], sim.omega[1, 0] = 1.0, -1.0
            signal = lambda s: s.omega[0, 0]
        elif mode == "bending":
            sim.omega[0, 1], sim.omega[1, 1] = 1.0, -1.0
            signal = lambda s: s.omega[0, 1]
        else:
            du = 1e-3  # relative transverse speed u' (m/s)
            sim.vel[0, 2], sim.vel[1, 2] = 0.5 * du, -0.5 * du
            sim.omega[:, 1] = m * L * du / (4.0 * I)  # zero angular momentum
            signal = lambda s: s.pos[0, 2]
        w_sim = measure(sim, signal, 25, w)
        errors[mode] = w_sim / w - 1
        w_verlet = 2.0 / sim.dt * math.asin(0.5 * w * sim.dt)
        errors_discrete[mode] = w_sim / w_verlet - 1
        print(f"{mode}: w = {w_sim:.5e} vs {w:.5e} rad/s ({errors[mode]:+.3%}), "
              f"w dt = {w * sim.dt:.3f}, vs Verlet's discrete {errors_discrete[mode]:+.4%}")
    for mode, err in errors.items():
        assert abs(err) < TOL, (mode, err)
        assert abs(errors_discrete[mode]) < 5e-4, (mode, errors_discrete[mode])


def test_shear_mode_keeps_zero_angular_momentum_and_bending_free():
    """In the pure shear mode the bond carries shear force but no bending or twist."""
    sim = bonded_pair()
    m = sphere_mass()
    I = 0.4 * m * R ** 2
    du = 1e-3
    sim.vel[0, 2], sim.vel[1, 2] = 0.5 * du, -0.5 * du
    sim.omega[:, 1] = m * L * du / (4.0 * I)
    fs_max, mb_max = 0.0, 0.0
    for _ in range(200):
        sim.run(1, chunk_steps=1)
        fs_max = max(fs_max, np.linalg.norm(sim.bond_fs[0]))
        mb_max = max(mb_max, np.linalg.norm(sim.bond_mb[0]))
    # a bending moment of the size of the shear force times the lever arm would matter
    assert mb_max < 1e-6 * fs_max * 0.5 * L
    # angular momentum about the centre of mass stays zero
    c = sim.pos.mean(axis=0)
    Lz = (np.cross(sim.pos - c, m * sim.vel).sum(axis=0) + I * sim.omega.sum(axis=0))
    assert np.linalg.norm(Lz) < 1e-9 * m * L * du
