"""Wall culling (core.wall_reach): skipping the walls out of a particle's reach changes nothing.

A drum of bonded and loose spheres stirred by a rotating paddle mesh, inside an analytic
cylinder with a window, between two end planes, under a one-way flap plane, with a static
mesh chute above and a plane wall that starts moving half way: the run with culling and the
run testing every wall for every particle agree bit for bit, while culling really skips
walls (most particles are out of reach of most static walls). A checkpoint written before
culling existed (no reach arrays) loads and continues the same.
"""
import numpy as np

from conftest import R, make_materials
from model.engine.simulation import BondParameters, Simulation
from model.geometry import box

D = 0.012  # drum radius (m)


def drum(cull, seed=3):
    rng = np.random.default_rng(seed)
    sim = Simulation(make_materials(), gravity=(0, 0, -9.81), track_energy=True)
    g = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g - 2.5) * 2.05 * R
    x = x[np.hypot(x[:, 0], x[:, 2]) < D - 3 * R]
    sim.add_particles(x, rng.uniform(0.9, 1.0, len(x)) * R, "root",
                      velocities=rng.normal(0, 0.3, x.shape))
    sim.bond_touching(1.1, BondParameters(1e11, 5e10, 2e5, 2e5, 0.5 * R),
                      indices=np.arange(len(x) // 2))
    sim.add_cylinder("drum", (0, 0, 0), (0, 1, 0), D, length_m=0.02, inside=True,
                     opening_direction=(0, 0, 1), opening_width_m=3 * R, opening_length_m=0.004)
    sim.add_plane("front", (0, -5.5 * R, 0), (0, 1, 0), "steel")
    sim.add_plane("back", (0, 5.5 * R, 0), (0, -1, 0), "steel")
    sim.add_plane("flap", (0, 0, D - 0.5 * R), (0, 0, -1), "steel", one_way=True)
    sim.add_mesh("chute", box((-3 * R, -4 * R, D), (3 * R, 4 * R, D + 8 * R)), "steel")
    sim.add_mesh("paddle", box((-D + 2 * R, -R, -0.6 * R), (D - 2 * R, R, 0.6 * R)), "steel")
    sim.set_wall_motion("paddle", angular_velocity_rad_s=(0, 300.0, 0))
    sim.add_plane("pusher", (0, 0, -D + 0.2 * R), (0, 0, 1), "steel")
    sim.cull_walls = cull
    sim.set_time_step(impact_speed_m_s=5.0)
    return sim


def run(sim):
    sim.run(1500, chunk_steps=500)
    sim.set_wall_motion("pusher", velocity_m_s=(0, 0, 0.2))  # a static wall starts moving
    sim.run(1500, chunk_steps=500)
    return sim


def same(a, b):
    for k in a._STATE:
        if k in ("wall_near", "wall_ref"):
            continue  # culling's bookkeeping, not the physics
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k
    assert a.energy_ledger() == b.energy_ledger()


def test_culling_is_exact_and_skips_walls():
    a, b = drum(True), drum(False)
    run(a)
    run(b)
    assert a.rebuilds > 3
    assert a.contact_count() > 0
    same(a, b)
    for w in a.walls:
        assert np.array_equal(a.wall_force(w.name), b.wall_force(w.name)), w.name
    for w in ("paddle", "drum", "front", "pusher"):  # every kind of wall was touched
        assert np.any(a.wall_impulse(w) != 0), w
        assert np.array_equal(a.wall_impulse(w), b.wall_impulse(w)), w
    # culling skipped walls: active particles out of reach of at least one static wall
    act = a.active.astype(bool)
    nw = len(a.walls)
    reach = (a.wall_near[act][:, None] >> np.arange(nw)) & 1
    assert reach.sum() < 0.6 * act.sum() * nw
    assert np.all(b.wall_near == -1)


def test_checkpoint_without_reach_arrays_loads_and_continues(tmp_path):
    ref = drum(True)
    ref.run(1200, chunk_steps=400)
    sim = drum(True)
    sim.run(600, chunk_steps=400)
    p = tmp_path / "c.npz"
    sim.save_checkpoint(p)
    z = dict(np.load(p, allow_pickle=False))
    z.pop("wall_near")
    z.pop("wall_ref")
    old = tmp_path / "old.npz"
    np.savez(old, **z)
    back = Simulation.load_checkpoint(old)
    back.run(600, chunk_steps=400)
    same(ref, back)


def test_a_wall_out_of_reach_is_really_skipped_and_a_moved_one_is_not():
    """The culling branch itself: with the reach mask cleared by hand, a static plane the
    sphere touches is skipped (no force) until the next rebuild; a wall that moved since the
    mask was made is tested anyway."""
    def one(move):
        sim = Simulation(make_materials(), gravity=(0, 0, 0))
        sim.add_particles([[0, 0, 0.9 * R]], R, "root")  # overlapping the floor by 0.1 R
        sim.add_plane("floor", (0, 0, 0), (0, 0, 1), "steel")
        sim.set_time_step()
        sim.run(1)
        assert sim.wall_force("floor")[2] < 0  # touching: the floor is pushed down
        sim.wall_near[:] = 0  # as if out of reach at the last rebuild
        if move:
            sim.set_wall_motion("floor", velocity_m_s=(0, 0, 1e-9))
        sim.run(1)
        return sim.wall_force("floor")[2]
    assert one(move=False) == 0.0
    assert one(move=True) < 0
