"""A parallel bond breaks at the load its strength gives (Potyondy & Cundall 2004).

Max-stress criterion on the bond section (A = pi R_B^2, I = pi R_B^4 / 4, J = 2 I):

    sigma = -F_n / A + |M_b| R_B / I  > sigma_c      tau = |F_s| / A + |M_n| R_B / J  > tau_c

Loading, one generalised force at a time, by displacement control: both spheres are 1e12
times heavier than the material's, so the bond's reaction does not change their prescribed
velocities (translation) and spins (rotation), and they cannot rotate under the lever
torque of a shear force. That last point is what makes the shear case clean: with free
spheres a shear force at the bond centre also turns the spheres and builds a bending
moment (see test_engine_bond_vibration); blocked rotation leaves F_s alone in the bond.
sigma_c is made strong in the shear and twist cases so the tau criterion governs.

    tension  v_rel along n:       F_n = -k_n A v t       breaks at  |F_n| = sigma_c A
    shear    v_rel normal to n:   |F_s| = k_s A v t                 |F_s| = tau_c A
    bending  w_rel normal to n:   |M_b| = k_n I w t                 |M_b| = sigma_c I / R_B
    twist    w_rel along n:       |M_n| = k_s J w t                 |M_n| = tau_c J / R_B

The load at failure is read from the spheres' own force/torque (not the bond's record) in
the last step before the bond broke, and the failure time from the prescribed rates; both
within 1 %. The shear displacement at failure is 1 % of the bond length, so the bond's tilt
(second order) stays negligible.
"""
import math

import numpy as np
import pytest

from conftest import R, ROOT_RHO, make_materials
from model.engine.simulation import BondParameters, Simulation

TOL = 0.01
KN, KS = 1.0e11, 1.0e11
RB = 0.5 * R
L = 2.02 * R
HEAVY = 1e12

A = math.pi * RB ** 2
I = math.pi * RB ** 4 / 4.0
J = 2 * I

# mode: (sigma_c, tau_c, relative rate, critical generalised force, its rate, which
#        observable of sphere 0, expected break mode 1 tensile / 2 shear)
CASES = {
    "tension": (6.7e6, 1e12, ("vel", 0, 1e-2), 6.7e6 * A, KN * A * 1e-2, "force", 1),
    "shear": (1e12, 1.0e6, ("vel", 2, 1e-2), 1.0e6 * A, KS * A * 1e-2, "force", 2),
    "bending": (1.0e6, 1e12, ("omega", 1, 1.0), 1.0e6 * I / RB, KN * I * 1.0, "torque", 1),
    "twist": (1e12, 1.0e6, ("omega", 0, 1.0), 1.0e6 * J / RB, KS * J * 1.0, "torque", 2),
}


@pytest.mark.parametrize("mode", list(CASES))
def test_bond_breaks_at_its_strength(mode):
    sc, tc, (what, axis, rate), q_crit, q_rate, obs, expected_mode = CASES[mode]
    sim = Simulation(make_materials(), gravity=(0, 0, 0))
    sim.add_particles([[0.5 * L, 0, 0], [-0.5 * L, 0, 0]], R, "root",
                      density_kg_m3=ROOT_RHO * HEAVY)
    sim.add_bonds([(0, 1)], BondParameters(KN, KS, sc, tc, RB))
    getattr(sim, what)[0, axis] = 0.5 * rate
    getattr(sim, what)[1, axis] = -0.5 * rate
    t_crit = q_crit / q_rate
    sim.set_time_step(t_crit / 2000)
    last = []

    def watch(s):
        if s.bond_intact[0]:
            last[:] = [np.linalg.norm(getattr(s, obs)[0])]
        return not s.bond_intact[0]

    sim.run(3000, chunk_steps=1, callback=watch)
    assert not sim.bond_intact[0], "bond did not break"
    q_break = last[0]
    t_break = sim.bond_break_time[0]
    err_q = q_break / q_crit - 1
    err_t = t_break / t_crit - 1
    print(f"{mode}: load at failure {q_break:.5e} vs {q_crit:.5e} ({err_q:+.3%}), "
          f"time {t_break:.5e} vs {t_crit:.5e} s ({err_t:+.3%})")
    assert abs(err_q) < TOL
    assert abs(err_t) < TOL
    assert sim.bond_break_mode[0] == expected_mode
    # a broken bond carries nothing: the spheres are free (gap, no contact)
    sim.run(1, chunk_steps=1)
    assert np.abs(sim.force).max() == 0.0 and np.abs(sim.torque).max() == 0.0
