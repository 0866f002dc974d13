"""A straight bonded chain clamped at one end and loaded at the tip: static deflection.

Chain of N spheres along x at centre distance l (small gap, no contacts), one parallel
bond (k_n, k_s, R_B) between neighbours. Sphere 0 is the clamp: a density 1e12 times the
material's makes its translation and rotation negligible (checked). The tip sphere carries
a constant transverse force F (``Simulation.external_force``); local damping takes the
chain to its static state.

Continuum beam (span L = (N - 1) l from the clamp centre to the tip centre), with the
bond's material E = k_n l, G = k_s l, section A = pi R_B^2, I = pi R_B^4 / 4:

    Euler-Bernoulli   d_b = F L^3 / (3 E I)
    Timoshenko shear  d_s = F L / (kappa G A),  kappa = 1

kappa = 1 because a parallel bond carries shear as a uniform stress over its section
(F_s = k_s A s): there is no shear-stress profile to correct for.

Discrete chain (exact for the model): with slope phi_k and deflection w_k of sphere k,
w_0 = phi_0 = 0, the bond k -> k+1 carries the bending moment of the load about its centre,
M_k = F (L - (k + 1/2) l) = k_n I (phi_{k+1} - phi_k), and the shear force
F = k_s A s_k with the bond-centre shear displacement s_k = w_{k+1} - w_k
- (l/2)(phi_k + phi_{k+1}). Summing the segments,

    phi_{k+1} = phi_k + M_k / (k_n I),   w_{k+1} = w_k + l (phi_k + phi_{k+1}) / 2 + F / (k_s A)

The midpoint sum of the linear M is exact, so phi_k equals the continuum slope; the
trapezoid sum of the quadratic slope gives d_b - F L l^2 / (12 E I) for the bending part,
and the shear part is exactly (N - 1) F / (k_s A) = d_s. The test asserts the measured tip
deflection against the continuum (EB + Timoshenko) within 5 % (the brief's tolerance) and
against the exact discrete sum within 0.1 %.
"""
import math

import numpy as np
import pytest

from conftest import R, ROOT_RHO, make_materials
from model.engine.simulation import BondParameters, Simulation

KN, KS = 1.0e11, 5.0e10


def discrete_tip_deflection(F, n, l, kn, ks, rb):
    A = math.pi * rb ** 2
    I = math.pi * rb ** 4 / 4.0
    L = (n - 1) * l
    phi, w = 0.0, 0.0
    for k in range(n - 1):
        phi_new = phi + F * (L - (k + 0.5) * l) / (kn * I)
        w += 0.5 * l * (phi + phi_new) + F / (ks * A)
        phi = phi_new
    return w


@pytest.mark.parametrize("n,rb_ratio", [(11, 0.5), (6, 1.0)])
def test_cantilever_tip_deflection(n, rb_ratio):
    rb = rb_ratio * R
    l = 2.02 * R
    L = (n - 1) * l
    A, I = math.pi * rb ** 2, math.pi * rb ** 4 / 4.0
    E, G = KN * l, KS * l
    EI = E * I
    F = 3e-3 * L * 3 * EI / L ** 3  # tip deflection ~ 0.3 % of the span: linear regime
    d_eb = F * L ** 3 / (3 * EI)
    d_ts = F * L / (1.0 * G * A)
    d_cont = d_eb + d_ts
    d_disc = discrete_tip_deflection(F, n, l, KN, KS, rb)

    sim = Simulation(make_materials(), gravity=(0, 0, 0), local_damping=0.7)
    x = np.zeros((n, 3))
    x[:, 0] = np.arange(n) * l
    sim.add_particles(x[:1], R, "root", density_kg_m3=ROOT_RHO * 1e12)  # the clamp
    sim.add_particles(x[1:], R, "root")
    sim.add_bonds([(k, k + 1) for k in range(n - 1)], BondParameters(KN, KS, 1e12, 1e12, rb))
    sim.external_force[n - 1, 2] = F
    sim.set_time_step()
    prev = None
    for _ in range(200):
        sim.run(5000, chunk_steps=5000)
        w = sim.pos[n - 1, 2] - sim.pos[0, 2]
        # at rest: the tip moved less than 1e-6 w over the chunk and would not at its speed
        if prev is not None and abs(w - prev) < 1e-6 * abs(w) and \
                np.abs(sim.vel).max() * 5000 * sim.dt < 1e-6 * abs(w):
            break
        prev = w
    else:
        pytest.fail("the chain did not come to rest")
    # the clamp stayed put
    assert abs(sim.pos[0, 2]) < 1e-6 * w
    assert np.abs(sim.quat[0, 1:]).max() < 1e-6 * w / L
    assert sim.contact_count() == 0
    err_c = w / d_cont - 1
    err_d = w / d_disc - 1
    print(f"N={n} R_B/r={rb_ratio}: tip {w:.6e} m; continuum {d_cont:.6e} ({err_c:+.3%}, "
          f"shear part {d_ts / d_cont:.2%}), discrete {d_disc:.6e} ({err_d:+.3%}); "
          f"{sim.step} steps")
    assert abs(err_c) < 0.05
    assert abs(err_d) < 0.001
    # every bond carries the load's moment about its centre and the shear force F
    xc = 0.5 * (sim.pos[sim.bond_i, 0] + sim.pos[sim.bond_j, 0])
    M = F * (sim.pos[n - 1, 0] - xc)
    assert np.allclose(np.linalg.norm(sim.bond_mb, axis=1), M, rtol=1e-3)
    assert np.allclose(np.linalg.norm(sim.bond_fs, axis=1), F, rtol=1e-3)
