"""Stable time step from the Rayleigh, Hertz-impact and bond-stiffness criteria.

- Rayleigh: dt_R = pi r sqrt(rho / G) / (0.1631 nu + 0.8766), used at ``RAYLEIGH_FRACTION``
  (EDEM recommends 20-40 %).
- Hertz: the duration of an impact at the expected speed, used at ``HERTZ_FRACTION`` so a
  contact is resolved by at least 1/HERTZ_FRACTION steps.
- Bonds: a particle with total translational bond stiffness K = sum S_n A and rotational
  stiffness K_r = sum (S_n I + S_s J + S_s A l^2) oscillates with omega = sqrt(K/m) and
  sqrt(K_r/I); velocity Verlet is stable below 2/omega, used at ``BOND_FRACTION``.
"""
import math

import numpy as np

from model.laws.hertz_mindlin import hertz_contact_time

RAYLEIGH_FRACTION = 0.3
HERTZ_FRACTION = 0.05
BOND_FRACTION = 0.15  # of 2/omega: omega dt = 0.3, a Verlet frequency error of 0.4 %
MAX_BOND_FRACTION = 0.5  # omega dt = 1: coupled modes (up to ~sqrt(2) omega) stay below 2


def rayleigh_time(radius, density, shear_modulus, poisson):
    return math.pi * radius * math.sqrt(density / shear_modulus) / (0.1631 * poisson + 0.8766)


def check_bond_fraction(bond_fraction, name="bond_fraction"):
    from model.validation import ParameterError
    try:
        f = float(bond_fraction)
    except (TypeError, ValueError):
        f = float("nan")
    if not (0.0 < f <= MAX_BOND_FRACTION):
        raise ParameterError(f"{name} = {bond_fraction} is outside the allowed range "
                             f"(0, {MAX_BOND_FRACTION}] (share of the bonds' Verlet limit 2/omega)")
    return f


def stable_time_step(sim, impact_speed_m_s=1.0, bond_fraction=BOND_FRACTION):
    """Return {criterion: dt} and the governing minimum under key 'stable_s'.

    ``bond_fraction`` is the share of the bond modes' Verlet limit 2/omega (default 0.15).
    Velocity Verlet's frequency error on a mode is (omega dt)^2 / 24: 0.4 % at 0.15, 1.5 %
    at 0.3, 4 % at 0.5 (measured in tests/engine/test_engine_bond_vibration.py)."""
    bond_fraction = check_bond_fraction(bond_fraction)
    out = {}
    act = sim.active.astype(bool)
    if not act.any():
        raise ValueError("no active particles: nothing to integrate")
    r = sim.radius[act]
    m = sim.mass[act]
    mats = sim.mat[act]
    E, G, C, MU, MUR = sim.material_tables
    dt_r = np.inf
    dt_h = np.inf
    for k in np.unique(mats):
        mk = sim.materials.materials[k]
        sel = mats == k
        rmin = r[sel].min()
        rho = (m[sel] / (4.0 / 3.0 * np.pi * r[sel] ** 3)).max()
        dt_r = min(dt_r, rayleigh_time(rmin, rho, mk.shear_modulus_Pa, mk.poisson_ratio))
        # particle-particle of the smallest element, and particle-wall
        mmin = m[sel].min()
        dt_h = min(dt_h, hertz_contact_time(E[k, k], rmin / 2, mmin / 2, impact_speed_m_s))
        for w in range(len(sim.walls)):
            mw = sim.wall_mat[w]
            dt_h = min(dt_h, hertz_contact_time(E[k, mw], rmin, mmin, impact_speed_m_s))
    out["rayleigh_s"] = RAYLEIGH_FRACTION * dt_r
    out["hertz_impact_s"] = HERTZ_FRACTION * dt_h
    nb = sim.bond_i.shape[0]
    if nb:
        intact = sim.bond_intact.astype(bool)
        bi, bj = sim.bond_i[intact], sim.bond_j[intact]
        rb = sim.bond_rb[intact]
        A = np.pi * rb ** 2
        J = 0.5 * np.pi * rb ** 4
        kt = sim.bond_kn[intact] * A
        li = sim.radius[bi]
        lj = sim.radius[bj]
        kr_i = sim.bond_kn[intact] * 0.5 * J + sim.bond_ks[intact] * J + sim.bond_ks[intact] * A * li ** 2
        kr_j = sim.bond_kn[intact] * 0.5 * J + sim.bond_ks[intact] * J + sim.bond_ks[intact] * A * lj ** 2
        n = sim.pos.shape[0]
        K = np.bincount(bi, kt, n) + np.bincount(bj, kt, n)
        Kr = np.bincount(bi, kr_i, n) + np.bincount(bj, kr_j, n)
        has = K > 0
        if has.any():
            w_t = np.sqrt(K[has] / sim.mass[has]).max()
            w_r = np.sqrt(Kr[has] / sim.inertia[has]).max()
            out["bond_translation_s"] = bond_fraction * 2.0 / w_t
            out["bond_rotation_s"] = bond_fraction * 2.0 / w_r
    out["stable_s"] = min(out.values())
    return out
