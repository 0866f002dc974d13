"""Hertz-Mindlin (no slip) contact with Coulomb friction and restitution damping.

Source: Hertz (1882) normal law, Mindlin (1949) no-slip tangential stiffness, damping of the
Tsuji et al. (1992) type as EDEM applies it (Hertz-Mindlin (no slip) model, EDEM theory
reference): the damping coefficient scales with sqrt(S m*), so the coefficient of
restitution does not depend on impact speed.

    F_n  = 4/3 E* sqrt(R*) delta^1.5           S_n = 2 E* sqrt(R* delta)
    F_nd = -c sqrt(S_n m*) v_n                 S_t = 8 G* sqrt(R* delta)
    F_t  = -S_t delta_t - c sqrt(S_t m*) v_t,  |F_t| <= mu F_n

EDEM writes c = 2 sqrt(5/6) |ln e| / sqrt(ln^2 e + pi^2), which is exact for a linear
spring but gives a Hertz contact a restitution that differs from e by up to a few per cent.
``damping_coefficient(e)`` solves the damped Hertz impact once and returns the c that gives
exactly e (``restitution_mode='exact'``, the default); ``'edem'`` keeps EDEM's formula.

Sign conventions: n is the unit vector from the partner (j or wall) to particle i; the
relative velocity is v_i - v_j at the contact point; the returned forces act on i.
"""
import math

import numpy as np
from numba import njit

SPEC = dict(slot="contact", choice="hertz_mindlin",
            params=("youngs_modulus_Pa", "poisson_ratio", "restitution", "static_friction",
                    "rolling_friction"),
            history=("tangential_displacement_m_xyz",),
            source="Hertz 1882; Mindlin 1949; Tsuji et al. 1992; EDEM Hertz-Mindlin (no slip)")


def effective_modulus(E1, nu1, E2, nu2):
    """E* of two materials: 1/E* = (1-nu1^2)/E1 + (1-nu2^2)/E2 (an infinite E is rigid)."""
    return 1.0 / ((1 - nu1 ** 2) / E1 + (1 - nu2 ** 2) / E2)


def effective_shear_modulus(E1, nu1, E2, nu2):
    """G* of two materials: 1/G* = 2(2-nu1)(1+nu1)/E1 + 2(2-nu2)(1+nu2)/E2."""
    return 1.0 / (2 * (2 - nu1) * (1 + nu1) / E1 + 2 * (2 - nu2) * (1 + nu2) / E2)


def edem_damping_coefficient(e):
    """EDEM's 2 sqrt(5/6) beta, beta = -ln e / sqrt(ln^2 e + pi^2)."""
    if e >= 1.0:
        return 0.0
    if e <= 0.0:
        raise ValueError(f"restitution = {e} is outside the allowed range (0, 1]")
    le = math.log(e)
    return 2.0 * math.sqrt(5.0 / 6.0) * (-le) / math.sqrt(le * le + math.pi ** 2)


def restitution_of(c, n_steps=4000):
    """Restitution of a damped Hertz impact with coefficient c (dimensionless ODE).

    In units where E*, R*, m* and the impact speed are 1 the overlap obeys
    x'' = -4/3 x^1.5 - c sqrt(2) x^0.25 x', with the normal force clipped at zero; the
    restitution does not depend on the scales. Integrated with RK4 on a fine grid.
    """
    if c == 0.0:
        return 1.0

    def acc(x, v):
        if x <= 0:
            return 0.0
        f = 4.0 / 3.0 * x ** 1.5 + c * math.sqrt(2.0) * x ** 0.25 * v
        return -max(f, 0.0)

    # contact time of the undamped impact in these units ~ 3.2; integrate beyond it
    h = 4.0 / n_steps
    x, v = 0.0, 1.0
    for _ in range(50 * n_steps):
        k1x, k1v = v, acc(x, v)
        k2x, k2v = v + 0.5 * h * k1v, acc(x + 0.5 * h * k1x, v + 0.5 * h * k1v)
        k3x, k3v = v + 0.5 * h * k2v, acc(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
        k4x, k4v = v + h * k3v, acc(x + h * k3x, v + h * k3v)
        x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if x <= 0.0 and v < 0.0:
            break
    return -v


_TABLE = {}


def damping_coefficient(e, mode="exact"):
    """Damping coefficient c (see module docstring) that gives restitution e."""
    if not (0.0 < e <= 1.0):
        raise ValueError(f"restitution = {e} is outside the allowed range (0, 1]")
    if mode == "edem":
        return edem_damping_coefficient(e)
    if mode != "exact":
        raise ValueError(f"restitution_mode = {mode!r}; allowed: 'exact', 'edem'")
    if e == 1.0:
        return 0.0
    key = round(e, 12)
    if key not in _TABLE:
        lo, hi = 0.0, 4.0  # restitution falls monotonically with c
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if restitution_of(mid, 1500) > e:
                lo = mid
            else:
                hi = mid
        _TABLE[key] = 0.5 * (lo + hi)
    return _TABLE[key]


@njit(cache=True, inline="always")
def hertz_mindlin(delta, nx, ny, nz, vx, vy, vz, ex, ey, ez, hx, hy, hz,
                  Estar, Gstar, Rstar, mstar, cdamp, mu, dt, track=True):
    """One contact step. Returns (fn, ftx, fty, ftz, hx, hy, hz, e_damp, e_fric).

    v: relative contact velocity at the half step (drives the law); e: the same at the end
    of the step, used only for the energy dissipated (the step's force acts on both sides
    of the end of the step, so its power is force x that velocity).

    fn: normal force magnitude on i along n (>= 0); ft: tangential force on i;
    h: updated tangential displacement (history); e_damp: energy dissipated in this step
    by the normal and tangential dashpots (J); e_fric: the rest of the tangential energy
    balance, -F_t.v_t dt - d(1/2 S_t h^2): slip, and what S_t(delta) changes at fixed h (J).
    With ``track`` False the energies are not computed (returned as 0; e is not read): the
    forces and h are the same, bit for bit.
    """
    sq = math.sqrt(Rstar * delta)
    Sn = 2.0 * Estar * sq
    St = 8.0 * Gstar * sq
    vn = vx * nx + vy * ny + vz * nz
    cn = cdamp * math.sqrt(Sn * mstar)
    f_el = 4.0 / 3.0 * Estar * sq * delta
    fn = f_el - cn * vn
    if fn < 0.0:
        # the dashpot would pull: the force is clipped at zero, so the dashpot's share is
        # -f_el: it dissipates the elastic energy released in this step, which does no work
        # on the particles (it was counted as zero)
        fn = 0.0
    e_damp = 0.0
    tex = tey = tez = u_old = 0.0
    if track:
        en = ex * nx + ey * ny + ez * nz
        e_damp = -(fn - f_el) * en * dt
        tex = ex - en * nx
        tey = ey - en * ny
        tez = ez - en * nz
        # elastic energy of the tangential spring at the end of the last step, 1/2 S_t h^2
        # with S_t at last step's overlap (the drift changed it by -vn dt)
        delta_old = delta + vn * dt
        u_old = 4.0 * Gstar * math.sqrt(Rstar * delta_old) * (hx * hx + hy * hy + hz * hz) \
            if delta_old > 0.0 else 0.0
    tvx = vx - vn * nx
    tvy = vy - vn * ny
    tvz = vz - vn * nz
    # rotate the stored tangential displacement onto the current tangent plane
    hn = hx * nx + hy * ny + hz * nz
    old = math.sqrt(hx * hx + hy * hy + hz * hz)
    hx -= hn * nx
    hy -= hn * ny
    hz -= hn * nz
    new = math.sqrt(hx * hx + hy * hy + hz * hz)
    if new > 0.0:
        s = old / new
        hx *= s
        hy *= s
        hz *= s
    hx += tvx * dt
    hy += tvy * dt
    hz += tvz * dt
    ct = cdamp * math.sqrt(St * mstar)
    fsx = -St * hx
    fsy = -St * hy
    fsz = -St * hz
    fs = math.sqrt(fsx * fsx + fsy * fsy + fsz * fsz)
    fmax = mu * fn
    e_dash = 0.0
    if fs > fmax:
        # sliding: spring at the Coulomb limit, no tangential dashpot
        scale = fmax / fs if fs > 0.0 else 0.0
        hx *= scale
        hy *= scale
        hz *= scale
        ftx = fsx * scale
        fty = fsy * scale
        ftz = fsz * scale
    else:
        ftx = fsx - ct * tvx
        fty = fsy - ct * tvy
        ftz = fsz - ct * tvz
        ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
        if ft > fmax and ft > 0.0:
            s2 = fmax / ft
            ftx *= s2
            fty *= s2
            ftz *= s2
        if track:
            e_dash = -((ftx - fsx) * tex + (fty - fsy) * tey + (ftz - fsz) * tez) * dt
    # Tangential energy balance of the step: the relative motion did the work -F_t.v_t dt
    # on the contact, the spring's energy changed from u_old to 1/2 S_t h^2; the rest is
    # dissipated: by the dashpot (e_dash) and, counted as friction, by slip. The friction
    # share also takes the energy that S_t(delta) gains or loses at fixed h as the overlap
    # changes (the no-slip law is not a potential), e.g. a spring still loaded when the
    # contact opens; counting slip alone as mu F_n (slip length) misses it.
    e_fric = 0.0
    if track:
        u_new = 0.5 * St * (hx * hx + hy * hy + hz * hz)
        e_t = -(ftx * tex + fty * tey + ftz * tez) * dt - (u_new - u_old)
        e_damp += e_dash
        e_fric = e_t - e_dash
    return fn, ftx, fty, ftz, hx, hy, hz, e_damp, e_fric


@njit(cache=True, inline="always")
def rolling_torque(fn, mur, ri, wx, wy, wz, cap):
    """EDEM type A (constant directional torque) rolling resistance on i.

    tau = -mu_r F_n r_i w/|w| with w the angular velocity of i relative to its partner.
    ``cap`` is the largest torque magnitude that does not reverse w within one step.
    """
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if w == 0.0 or mur == 0.0 or fn == 0.0:
        return 0.0, 0.0, 0.0
    t = mur * fn * ri
    if t > cap:
        t = cap
    return -t * wx / w, -t * wy / w, -t * wz / w


def hertz_contact_time(Estar, Rstar, mstar, v_impact):
    """Duration of an undamped Hertz impact (s): 2.87 (m*^2 / (R* E*^2 v))^(1/5)."""
    return 2.868265 * (mstar ** 2 / (Rstar * Estar ** 2 * v_impact)) ** 0.2


def hertz_peak_overlap(Estar, Rstar, mstar, v_impact):
    """Largest overlap of an undamped Hertz impact (m): (15 m* v^2 / (16 E* sqrt(R*)))^(2/5)."""
    return (15.0 * mstar * v_impact ** 2 / (16.0 * Estar * math.sqrt(Rstar))) ** 0.4


def cdamp_array(restitution, mode="exact"):
    """Vectorised damping_coefficient over a table of restitution values."""
    r = np.asarray(restitution, dtype=float)
    return np.vectorize(lambda e: damping_coefficient(float(e), mode))(r).astype(float)
