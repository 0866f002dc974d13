"""Where a step's time goes: the kernels of ``core.run_steps`` called one by one and timed.

``profile_steps(sim, nsteps)`` advances ``sim`` by ``nsteps`` steps exactly as ``run`` does
(same kernels, same order, same results bit for bit, see the test), but from Python, timing
each kernel with ``time.perf_counter``. Each call then pays numba's dispatch (unboxing some
60 arguments, a few microseconds), which ``run_steps`` pays once per chunk; the report gives
the sum of the kernels and the fused step side by side, so that cost is visible too.
"""
import time

import numpy as np

from model.engine import core
from model.engine.simulation import _no_impact_log

KERNELS = ("kick_drift_check", "move_walls", "neighbour_rebuild", "pairs", "bonds",
           "gather_walls_kick", "wall_sums")


def profile_steps(sim, nsteps=200):
    """Advance ``nsteps`` steps kernel by kernel; returns {kernel: seconds per step, ...}
    with 'sum_s' (all kernels), 'fused_step_s' (the same number of steps through
    ``run_steps``, timed right after) and 'dispatch_share' (1 - fused / sum)."""
    import numba
    sim._ensure_prepared()
    sim._upgrade_history()
    threads = sim.threads or numba.get_num_threads()
    prev = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        out = _profile(sim, int(nsteps))
        t0 = time.perf_counter()
        sim.run(nsteps, chunk_steps=nsteps)
        out["fused_step_s"] = (time.perf_counter() - t0) / nsteps
    finally:
        numba.set_num_threads(prev)
    out["dispatch_share"] = 1.0 - out["fused_step_s"] / out["sum_s"] if out["sum_s"] > 0 else 0.0
    out["threads"] = threads
    return out


def _profile(sim, nsteps):
    E, G, C, MU, MUR = sim.material_tables
    acc = dict.fromkeys(KERNELS, 0.0)
    n = sim.n_particles
    nw = len(sim.walls)
    nb = sim.n_bonds
    npair = sim.pair_j.shape[0]
    pf, pti, ptj, pe = (np.zeros((npair, 3)) for _ in range(4))
    live, bstart, brev_start, brev = core.live_bonds(n, sim.bond_i, sim.bond_j, sim.bond_intact)
    bf, bti, btj = (np.zeros((live.shape[0], 3)) for _ in range(3))
    be = np.zeros(live.shape[0])
    wf = np.zeros((core.N_CHUNKS, nw, 3))
    wt = np.zeros((core.N_CHUNKS, nw, 3))
    ech = np.zeros((core.N_CHUNKS, core.N_ENERGY))
    half_skin_sq = (0.5 * sim.skin) ** 2
    static = np.zeros(nw, np.uint8)
    dt = sim.dt
    clock = time.perf_counter
    for _ in range(nsteps):
        t = clock()
        d2 = core.kick_drift_displacement(dt, sim.pos, sim.vel, sim.omega, sim.quat, sim.force,
                                          sim.torque, sim.mass, sim.inertia, sim.active, sim.x_ref)
        t1 = clock()
        acc["kick_drift_check"] += t1 - t
        core.move_walls(dt, sim.wall_origin, sim.wall_R, sim.wall_vel, sim.wall_omega)
        t3 = clock()
        acc["move_walls"] += t3 - t1
        sim.time_s += dt
        if d2 > half_skin_sq:
            start, pj, pi = core.build_pairs(sim.pos, sim.radius, sim.active, sim.skin)
            sim.pair_hist = core.transfer_history(sim.pair_start, sim.pair_j, sim.pair_hist,
                                                  start, pj, pi)
            sim.pair_start, sim.pair_j, sim.pair_i = start, pj, pi
            sim.rev_start, sim.rev_pair = core.build_reverse(n, pj)
            npair = pj.shape[0]
            pf, pti, ptj, pe = (np.zeros((npair, 3)) for _ in range(4))
            sim.x_ref[:, :] = sim.pos
            sim.rebuilds += 1
            core.wall_reach(sim.pos, sim.radius, sim.active,
                            sim.skin if getattr(sim, "cull_walls", True) else -1.0, sim.wall_type,
                            sim.wall_origin, sim.wall_R, sim.wall_param, sim._grid_lo,
                            sim._grid_cell, sim._grid_dims, sim._grid_off, sim._cell_start, sim._cell_near,
                            sim.wall_near, sim.wall_ref)
            if live.shape[0] != core.live_count(sim.bond_intact):
                live, bstart, brev_start, brev = core.live_bonds(n, sim.bond_i, sim.bond_j,
                                                                 sim.bond_intact)
                bf, bti, btj = (np.zeros((live.shape[0], 3)) for _ in range(3))
                be = np.zeros(live.shape[0])
            t3b = clock()
            acc["neighbour_rebuild"] += t3b - t3
            t3 = t3b
        core.walls_static(sim.wall_type, sim.wall_origin, sim.wall_R, sim.wall_ref, static)
        core.pair_forces(dt, sim.pos, sim.vel, sim.omega, sim.force, sim.torque, sim.radius,
                         sim.mass, sim.inertia, sim.mat, sim.active, sim.pair_start,
                         sim.pair_i, sim.pair_j,
                         sim.pair_hist, pf, pti, ptj, pe, E, G, C, MU, MUR, sim.track_energy,
                         False, np.zeros(0))
        t4 = clock()
        acc["pairs"] += t4 - t3
        core.bond_forces(dt, sim.time_s, sim.pos, sim.vel, sim.omega, sim.radius, sim.bond_i,
                         sim.bond_j, sim.bond_intact, sim.bond_rb, sim.bond_kn, sim.bond_ks,
                         sim.bond_sc, sim.bond_tc, sim.bond_fn, sim.bond_fs, sim.bond_mn,
                         sim.bond_mb, sim.bond_nrm, sim.bond_sigma, sim.bond_tau,
                         sim.bond_break_time, sim.bond_break_mode, live, bstart, bf, bti, btj, be)
        t5 = clock()
        acc["bonds"] += t5 - t4
        core.gather_kick(dt, sim.pos, sim.vel, sim.omega, sim.radius, sim.mass, sim.inertia,
                         sim.mat, sim.active, sim.force, sim.torque, sim.pair_start,
                         sim.rev_start, sim.rev_pair, pf, pti, ptj, pe, bstart,
                         brev_start, brev, bf, bti, btj, be, sim.wall_type,
                         sim.wall_mat, sim.wall_origin, sim.wall_R, sim.wall_vel, sim.wall_omega,
                         sim.wall_param, sim._tri, sim._grid_lo, sim._grid_cell, sim._grid_dims,
                         sim._grid_off, sim._cell_start, sim._cell_tris, sim.wall_hist, E, G, C,
                         MU, MUR, sim.gravity, sim.external_force, sim.local_damping,
                         sim.track_energy, wf, wt, ech, True, sim.wall_near, static,
                         False, np.zeros(0), sim.pair_i, sim.pair_j, *_no_impact_log(), 0,
                         *core.no_fused_jobs())
        t6 = clock()
        acc["gather_walls_kick"] += t6 - t5
        f = wf.sum(axis=0)
        tq = wt.sum(axis=0)
        sim._wall_force[:] = f
        sim._wall_torque[:] = tq
        sim._wall_impulse += f * dt
        sim._wall_angular_impulse += tq * dt
        if sim.track_energy:
            sim.energy += ech.sum(axis=0)
        sim.step += 1
        acc["wall_sums"] += clock() - t6
    out = {k: v / nsteps for k, v in acc.items()}
    out["sum_s"] = sum(out[k] for k in KERNELS)
    out["steps"] = nsteps
    return out


def format_profile(p) -> str:
    """One line per kernel: microseconds per step and share of the kernels' sum."""
    lines = [f"  step profile ({p['steps']} steps, {p['threads']} thread(s)), us per step:"]
    for k in KERNELS:
        lines.append(f"    {k:<20s} {1e6 * p[k]:8.1f}  {100 * p[k] / p['sum_s']:5.1f} %")
    lines.append(f"    {'sum of kernels':<20s} {1e6 * p['sum_s']:8.1f}")
    lines.append(f"    {'fused run_steps':<20s} {1e6 * p['fused_step_s']:8.1f}  "
                 f"(per-call dispatch of the kernels: {100 * p['dispatch_share']:.0f} % of their sum)")
    return "\n".join(lines)
