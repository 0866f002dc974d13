"""What the time-step margin buys, and rotational inertia scaling (the mill's faster step).

* The bond modes of two bonded spheres (see test_engine_bond_vibration) at larger shares of
  Verlet's limit (``bond_fraction`` 0.15 = the default, 0.3, 0.375 = the mill's default,
  0.5): velocity Verlet stays exact to its own discrete dispersion, w_num = (2/dt) asin(w dt
  / 2), so the error against the continuous frequency is that dispersion - the accuracy the
  margin buys, measured on the fastest (axial) mode: +0.48 % at 0.15, +2.0 % at 0.3, +3.3 %
  at 0.375, +6.3 % at 0.5 (w dt = 0.34, 0.68, 0.85, 1.13: the criterion's one-sphere
  estimate is sqrt(2) below a free pair's mode).
* Scaling the moments of inertia by beta slows the rotational modes (twist, bending) by
  exactly sqrt(beta) and leaves the axial mode alone; the stable time step of the rotational
  modes grows by sqrt(beta).
* Bad values are refused with the parameter's name and range.
"""
import math

import pytest

from conftest import R, make_materials, sphere_mass, zero_crossing_frequency
from model.engine.simulation import BondParameters, Simulation
from model.validation import ParameterError

KN, KS = 1.0e11, 5.0e10
RB = 0.5 * R
L = 2 * R + 0.02 * R


def pair(bond_fraction=None, beta=1.0):
    sim = Simulation(make_materials(), gravity=(0, 0, 0))
    sim.add_particles([[0.5 * L, 0, 0], [-0.5 * L, 0, 0]], R, "root")
    sim.add_bonds([(0, 1)], BondParameters(KN, KS, 1e12, 1e12, RB))
    if beta != 1.0:
        sim.scale_rotational_inertia(beta)
    sim.set_time_step(bond_fraction=bond_fraction)
    # the bonds' criteria alone (the Hertz-impact one, for contacts this pair never makes,
    # would cap dt below them at the larger shares)
    c = sim.stable_time_step()
    sim.dt = min(c["bond_translation_s"], c["bond_rotation_s"])
    return sim


def frequency(sim, mode, periods=20):
    if mode == "axial":
        sim.vel[0, 0], sim.vel[1, 0] = 5e-4, -5e-4
        signal = lambda s: s.pos[0, 0] - s.pos[1, 0]
    elif mode == "twist":
        sim.omega[0, 0], sim.omega[1, 0] = 1.0, -1.0
        signal = lambda s: s.omega[0, 0]
    else:  # bending
        sim.omega[0, 1], sim.omega[1, 1] = 1.0, -1.0
        signal = lambda s: s.omega[0, 1]
    m = sphere_mass()
    inertia = sim.inertia[0]
    w = dict(axial=math.sqrt(KN * math.pi * RB ** 2 / (0.5 * m)),
             twist=math.sqrt(KS * 0.5 * math.pi * RB ** 4 / (0.5 * inertia)),
             bending=math.sqrt(KN * 0.25 * math.pi * RB ** 4 / (0.5 * inertia)))[mode]
    n = int(periods * 2 * math.pi / w / sim.dt)
    t, x = [], []
    for _ in range(n):
        sim.run(1, chunk_steps=1)
        t.append(sim.time_s)
        x.append(signal(sim))
    return zero_crossing_frequency(t, x), w


@pytest.mark.parametrize("fraction", [0.15, 0.3, 0.375, 0.5])
def test_larger_time_step_shares_follow_verlet_dispersion(fraction):
    for mode in ("axial", "twist", "bending"):
        sim = pair(fraction)
        w_sim, w = frequency(sim, mode)
        wdt = w * sim.dt
        verlet = 2.0 / sim.dt * math.asin(0.5 * wdt)
        # exact to Verlet's own dispersion, at every share of the limit
        assert w_sim / verlet - 1 == pytest.approx(0.0, abs=5e-4), (mode, fraction)
        # so the error against the continuous mode is Verlet's dispersion, ~ (w dt)^2 / 24
        err = w_sim / w - 1
        assert err == pytest.approx(verlet / w - 1, abs=5e-4), (mode, fraction, err)
        assert err < 0.07
        # the criterion takes one sphere against fixed neighbours (w^2 = K/m); a mode of two
        # free spheres is up to sqrt(2) faster: w dt <= 2 sqrt(2) x fraction, still < 2
        assert wdt <= 2 * math.sqrt(2) * fraction + 1e-12, (mode, wdt)
        print(f"fraction {fraction}: {mode} w dt = {wdt:.3f}, error {err:+.3%} (Verlet {wdt ** 2 / 24:.3%})")


def test_rotational_inertia_scaling_slows_rotation_only():
    beta = 2.5
    for mode, factor in (("axial", 1.0), ("twist", 1 / math.sqrt(beta)), ("bending", 1 / math.sqrt(beta))):
        a, b = pair(0.15, 1.0), pair(0.15, beta)
        b.dt = a.dt = min(a.dt, b.dt)  # one time step for both: the ratio is then Verlet's
        wa, _ = frequency(a, mode)
        wb, _ = frequency(b, mode)
        w0 = 2.0 / a.dt * math.sin(0.5 * wa * a.dt)  # the continuous frequency behind wa
        expected = 2.0 / a.dt * math.asin(0.5 * factor * w0 * a.dt)
        assert wb == pytest.approx(expected, rel=5e-4), mode
    s1, s2 = pair(0.15, 1.0).stable_time_step(), pair(0.15, beta).stable_time_step()
    assert s2["bond_rotation_s"] / s1["bond_rotation_s"] == pytest.approx(math.sqrt(beta), rel=1e-12)
    assert s2["bond_translation_s"] == s1["bond_translation_s"]


def test_time_step_options_refuse_bad_values():
    sim = pair()
    for bad in (0.0, -0.1, 0.6, float("nan")):
        with pytest.raises(ParameterError, match=r"bond_fraction .* allowed range \(0, 0.5\]"):
            sim.set_time_step(bond_fraction=bad)
    for bad in (0.5, -1.0, float("inf")):
        with pytest.raises(ParameterError, match=r"rotational inertia factor .* \[1, inf\)"):
            sim.scale_rotational_inertia(bad)
    # a refused value changes nothing
    assert sim.bond_fraction == 0.15 and sim.inertia[0] == pytest.approx(0.4 * sphere_mass() * R ** 2)


def test_bond_fraction_survives_a_checkpoint(tmp_path):
    sim = pair(0.3)
    sim.run(10)
    sim.save_checkpoint(tmp_path / "c.npz")
    back = Simulation.load_checkpoint(tmp_path / "c.npz")
    assert back.bond_fraction == 0.3 and back.stable_time_step() == sim.stable_time_step()
