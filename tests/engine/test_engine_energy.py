"""Energy: conservation without dissipation, and the energy ledger with it.

Without damping, friction and rolling friction (restitution 1, mu = mu_r = 0, no local
damping, no gravity) the kinetic energy plus the elastic energy stored in contacts
(8/15 E* sqrt(R*) delta^(5/2)) and bonds (F_n^2/(2 k_n A) + |F_s|^2/(2 k_s A)
+ M_n^2/(2 k_s J) + |M_b|^2/(2 k_n I)) is a constant of motion. Velocity Verlet keeps it
within a bounded O(dt^2) fluctuation (for a linear mode the sampled E_n exceeds the
conserved shadow energy by dt^2/8 |F|^2/m, up to (w dt)^2/4 of the mode's potential
energy); there must be no drift.

With dissipation the ledger must close: kinetic + stored + dissipated - work in (walls,
gravity) = the initial kinetic + stored energy, to 1 % of the energy put in.
"""
import math

import numpy as np
import pytest

from conftest import R, make_materials, sphere_mass
from model.engine.simulation import BondParameters, Simulation

CONSERVATIVE = dict(pp=(1.0, 0.0, 0.0), pw=(1.0, 0.0, 0.0))
KN, KS, RB = 1.0e11, 5.0e10, 0.5 * R


def lattice(n=3, spacing=2.0 * R):
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return g * spacing


def total_energy(sim):
    led = sim.energy_ledger()
    return led["kinetic_J"] + led["stored_J"]


def test_bonded_cluster_conserves_energy_over_100k_steps():
    """27 touching spheres (contacts engaged), 54 bonds, random translation and spin plus
    a rigid spin of 100 rad/s, 100,000 steps at the default dt. Drift: the mean of E over
    the last 10 % of the run minus that over the first 10 %, < 0.1 % of E(0) (it was
    +0.27 % before the bond-frame fixes, at a smaller dt); the bounded Verlet fluctuation
    about E(0) stays below 0.5 %."""
    rng = np.random.default_rng(7)
    x = lattice()
    sim = Simulation(make_materials(**CONSERVATIVE), gravity=(0, 0, 0), track_energy=True)
    sim.add_particles(x, R, "root", velocities=rng.normal(0.0, 0.05, x.shape))
    W = np.array([0.0, 0.0, 100.0])
    sim.omega[:] = rng.normal(0.0, 50.0, x.shape) + W
    sim.vel[:] += np.cross(W, x - x.mean(axis=0))
    assert sim.bond_touching(1.05, BondParameters(KN, KS, 1e12, 1e12, RB)) == 54
    sim.set_time_step()
    e0 = total_energy(sim)
    e = []
    sim.run(100_000, chunk_steps=100, callback=lambda s: e.append(total_energy(s)) and False)
    e = np.array(e) / e0 - 1
    drift = e[-100:].mean() - e[:100].mean()
    n_contacts = sim.contact_count()
    print(f"drift {drift:+.2e}, max |E/E0 - 1| = {np.abs(e).max():.2e}, std {e.std():.1e}; "
          f"{n_contacts} contacts at the end, {sim.rebuilds} rebuilds, dt {sim.dt:.3e} s")
    assert n_contacts > 0
    assert abs(drift) < 1e-3
    assert np.abs(e).max() < 5e-3


def spinning_pair(W, vib=()):
    """Two bonded spheres (gap 0.02 r) spinning rigidly at W about z (the bond along x)."""
    L = 2.02 * R
    sim = Simulation(make_materials(**CONSERVATIVE), gravity=(0, 0, 0), track_energy=True)
    sim.add_particles([[0.5 * L, 0, 0], [-0.5 * L, 0, 0]], R, "root",
                      velocities=[[0, 0.5 * W * L, 0], [0, -0.5 * W * L, 0]])
    sim.omega[:, 2] = W
    for what, k, a, v in vib:
        getattr(sim, what)[k, a] += v
    sim.add_bonds([(0, 1)], BondParameters(KN, KS, 1e12, 1e12, RB))
    sim.set_time_step()
    return sim, L


def test_spinning_bonded_pair_keeps_its_length_and_carries_the_centripetal_force():
    """A rigidly spinning pair: the bond's normal force equals -k_n A (d - d_0) at all times
    (regression: the incremental update let the pair creep together ~1000x its stretch), and
    its time average is the centripetal force m W^2 L / 2 (1 %)."""
    W = 300.0
    sim, L = spinning_pair(W)
    A = math.pi * RB ** 2
    m = sphere_mass()
    s_c = m * W ** 2 * 0.5 * L / (KN * A)  # centrifugal stretch
    fn, mismatch = [], []
    for _ in range(50):
        sim.run(1000, chunk_steps=1000)
        for _ in range(20):
            sim.run(1, chunk_steps=1)
            d = np.linalg.norm(sim.pos[0] - sim.pos[1])
            mismatch.append(abs((d - L) + sim.bond_fn[0] / (KN * A)))
            fn.append(-sim.bond_fn[0])
    print(f"max |stretch + F_n/(k_n A)| = {max(mismatch):.2e} m, centrifugal stretch {s_c:.2e} m;"
          f" mean tension {np.mean(fn):.5e} vs m W^2 L/2 = {m * W ** 2 * 0.5 * L:.5e} N")
    assert max(mismatch) < 1e-3 * s_c
    assert np.mean(fn) == pytest.approx(m * W ** 2 * 0.5 * L, rel=0.01)


def test_spinning_bonded_pair_bending_vibration_is_not_pumped():
    """Bending vibration (relative spin +-10 rad/s about y) of a pair spinning at 300 rad/s
    about z: the total energy changes by < 1 % of the vibration energy in 0.1 s (it gained
    84 % when bond increments were added in the end-of-step frame)."""
    W, w = 300.0, 10.0
    sim, L = spinning_pair(W, [("omega", 0, 1, w), ("omega", 1, 1, -w)])
    I = 0.4 * sphere_mass() * R ** 2
    e_vib = 2 * 0.5 * I * w ** 2
    e0 = total_energy(sim)
    de = []
    sim.run(int(0.1 / sim.dt), chunk_steps=997,
            callback=lambda s: de.append(total_energy(s) - e0) and False)
    worst = np.abs(de).max() / e_vib
    print(f"max |dE| / E_vib = {worst:.2e} over {sim.step} steps")
    assert worst < 0.01


def ledger_balance(sim, e0):
    led = sim.energy_ledger()
    bal = led["kinetic_J"] + led["stored_J"] + led["dissipated_J"] - led["work_in_J"] - e0
    return bal, e0 + led["work_in_J"], led


@pytest.mark.parametrize("case", ["drop", "drop_local_damping", "pushed", "impact_breaks_bonds"])
def test_energy_ledger_balances_with_dissipation(case):
    """A bonded 27-sphere cluster on a steel plane with restitution, friction and rolling
    friction on (root-root 0.51/0.43/0.15, root-steel 0.45/0.22/0.10), tumbling rigidly
    (0.05 m/s sideways, spin (15, -10, 20) rad/s): dropped from 2 mm,
    the same with local damping 0.3, pushed along the floor by a moving plane (wall work),
    and thrown at the floor at 2 m/s with weak bonds that break (breakage energy).
    |balance| < 1 % of the energy put in (initial + gravity work + wall work) at every
    sample."""
    x = lattice() + np.array([0.0, 0.0, R + 2e-3])
    strength = 1e12
    sim = Simulation(make_materials(), gravity=(0, 0, -9.81), track_energy=True,
                     local_damping=0.3 if case == "drop_local_damping" else 0.0)
    v0 = (0.0, 0.0, -2.0) if case == "impact_breaks_bonds" else (0.0, 0.0, 0.0)
    if case == "impact_breaks_bonds":
        x[:, 2] -= 2e-3 - 1e-5
        strength = 2e5
    # a rigid tumble, so that the cluster lands on a corner, slides and rolls
    W = np.array([15.0, -10.0, 20.0])
    sim.add_particles(x, R, "root", velocities=np.array(v0) + np.array([0.05, 0.02, 0.0])
                      + np.cross(W, x - x.mean(axis=0)))
    sim.omega[:] = W
    sim.bond_touching(1.05, BondParameters(KN, KS, strength, strength, RB))
    sim.add_plane("floor", (0, 0, 0), (0, 0, 1), "steel")
    if case == "pushed":
        sim.add_plane("pusher", (-3 * R, 0, 0), (1, 0, 0), "steel")
        sim.set_wall_motion("pusher", velocity_m_s=(0.1, 0, 0))
    sim.set_time_step(impact_speed_m_s=2.0 if case == "impact_breaks_bonds" else 1.0)
    e0 = total_energy(sim)
    worst = [0.0]

    def check(s):
        bal, put_in, _ = ledger_balance(s, e0)
        if put_in > 0:
            worst[0] = max(worst[0], abs(bal) / put_in)

    sim.run(60_000, chunk_steps=500, callback=check)
    bal, put_in, led = ledger_balance(sim, e0)
    print(f"{case}: max |balance|/input {worst[0]:.2e}, end {bal / put_in:+.2e}; input "
          f"{put_in:.3e} J, dissipated {led['dissipated_J']:.3e} J (damping "
          f"{led['contact_damping_J']:.2e}, friction {led['friction_J']:.2e}, rolling "
          f"{led['rolling_friction_J']:.2e}, local {led['local_damping_J']:.2e}, breakage "
          f"{led['bond_breakage_J']:.2e}), wall work {led['wall_work_J']:.2e}, "
          f"bonds {sim.n_intact_bonds}/{sim.n_bonds}")
    assert led["dissipated_J"] > 0.3 * put_in  # the case really dissipates
    if case != "impact_breaks_bonds":  # a head-on impact barely slides
        assert led["friction_J"] > 0.01 * put_in and led["rolling_friction_J"] > 0
    if case == "pushed":
        assert led["wall_work_J"] > 0.3 * put_in
    if case == "impact_breaks_bonds":
        assert sim.n_intact_bonds < sim.n_bonds and led["bond_breakage_J"] > 0
    if case == "drop_local_damping":
        assert led["local_damping_J"] > 0.3 * put_in
    assert worst[0] < 0.01
