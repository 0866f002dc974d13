"""Benchmarks: ``make bench`` (python -m model.bench [--cases ...] [--threads 1,2]).

Prints one JSON line per run: case, particles, bonds, threads, steps, wall_s,
particle_steps_per_s, bond_steps_per_s (and case-specific fields).

Cases
- bonded_cylinder: the 14 x 37.5 mm specimen (r = 0.5 mm, solid fraction 0.59), every pair
  within 1.05 x (r_i + r_j) bonded (bond radius 0.635 mm), compressed axially between two
  platens; 2,000 steps timed after a warm-up.
- loose_contacts: the same particles, unbonded, falling under gravity into a box.
- compression_test: one full virtual compression test at the paper's resolution (wall time).
- mill: the hammer mill at its default resolution with the fragment screen model (issue 15's
  definition, unchanged since: fragments of one element pass whole); prints the real-time
  factor, the step's profile (microseconds per kernel, ``model.engine.profile``) and the
  machine's state measured just before the window (``machine_state``: fork/join and
  cross-core read costs on 2 threads, which move this VM's 2-thread figure ~2x).
- mill_fines: the same with the mill's default screen model since session 18, the sub-grid
  fines (impacts logged, the screen's visits marked in the engine, fines passed at each
  engine call's end), measured in the same run for the side-by-side comparison.
- mill_mesh_rotor: the same with the rotor as its triangle mesh (``analytic_rotor=False``,
  as an STL rotor is), for a side-by-side comparison with ``mill`` (``--cases
  mill,mill_mesh_rotor``).
- mill_former: the same with the former settings (time-step share 0.15, no inertia
  scaling, no wall culling, the screen checked between short engine calls, the rotor as
  its mesh), measured in
  the same run for the side-by-side comparison.
- mill_reduced: the reduced-order mill (batch grinding with the DEM's kinetics,
  ``model/parameters/mill_reduced.json``): the study's 30 s in 0.1 s co-simulation steps
  at 2840 r/min with a feed pulse; prints the wall time and the real-time factor.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
from numba import njit, prange


def _bonded_cylinder(bonded=True):
    from model.engine.simulation import Simulation
    from model.parameters import load_root_model
    from model.scenarios.specimen import pack
    root = load_root_model("astragalus_root_base")
    p = pack()
    sim = Simulation(root.material_table(), gravity=(0, 0, 0 if bonded else -9.81))
    sim.add_particles(p.positions_m, p.radii_m, "astragalus", density_kg_m3=912.0 / p.solid_fraction)
    if bonded:
        sim.bond_touching(1.05, root.bond_parameters())
        top = float((p.positions_m[:, 2] + p.radii_m).max())
        sim.add_plane("lower_platen", (0, 0, 0), (0, 0, 1), "steel")
        sim.add_plane("upper_platen", (0, 0, top), (0, 0, -1), "steel")
        sim.set_wall_motion("upper_platen", velocity_m_s=(0, 0, -0.5))
    else:
        # a box a little wider than the cylinder, the particles start 5 mm above its floor
        sim.pos[:, 2] += 5e-3
        for k, ax in enumerate("xy"):
            n = np.zeros(3)
            n[k] = 1
            sim.add_plane(f"{ax}0", -8e-3 * n, n, "steel")
            sim.add_plane(f"{ax}1", 8e-3 * n, -n, "steel")
        sim.add_plane("floor", (0, 0, 0), (0, 0, 1), "steel")
    sim.set_time_step(None, impact_speed_m_s=1.0)
    return sim


FORMER_MILL = dict(time_step_fraction=0.15, rotational_inertia_scale=1.0,  # before issue 15
                   screen_in_engine=False)


def _mill_case(threads, warmup_s=0.1, window_s=0.003, former=False, analytic_rotor=True,
               screen_model="fragments", time_step_fraction=None):
    """Hammer mill at the default resolution (model.scenarios.mill): the study's batch
    of 5 segments at 2840 r/min, fed from t = 0 down the feed chute one at a time. Warm-up
    (one thread) until t = warmup_s, when every segment is in (the last at ~0.08 s), then ``window_s`` of simulated time timed
    with ``threads`` threads. real_time_factor = wall seconds per simulated second.
    ``time_step_fraction``: the mill's time-step share (None: its default), to measure a
    share side by side with the default in one run."""
    import warnings
    from model.scenarios.mill import HammerMill, MillSettings
    extra = dict(FORMER_MILL if former else {})
    if time_step_fraction is not None:
        extra["time_step_fraction"] = float(time_step_fraction)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mill = HammerMill(None, MillSettings(duration_s=warmup_s + window_s, threads=1,
                                             analytic_rotor=analytic_rotor,
                                             screen_model=screen_model, **extra))
    sim = mill.sim
    if former:
        sim.cull_walls = False
    mill.advance(warmup_s)
    sim.threads = threads
    mill.advance(warmup_s + 2 * mill.dt)  # settle the thread pool
    machine = machine_state()  # the cores' state just before the window (see machine_state)
    s0, r0, t_sim0 = sim.step, sim.rebuilds, sim.time_s
    e0, c0 = getattr(sim, "engine_wall_s", 0.0), getattr(sim, "engine_calls", 0)
    n_act = []
    t = time.time()
    while sim.time_s < warmup_s + window_s - 0.5 * mill.dt:
        mill.advance(min(sim.time_s + window_s / 10, warmup_s + window_s))
        n_act.append(int(sim.active.sum()))
    wall = time.time() - t
    steps = sim.step - s0
    inside_us = 1e6 * (sim.engine_wall_s - e0) / steps
    calls = sim.engine_calls - c0
    n = float(np.mean(n_act))
    from model.engine.profile import KERNELS, format_profile, profile_steps
    profile_steps(sim, 20)  # compiles the kernels called one by one (else in the averages)
    prof = profile_steps(sim, 300)
    step_us = 1e6 * wall / steps
    print(format_profile(prof) + f"\n    {'mill step in all':<20s} {step_us:8.1f}  (in run_steps "
          f"{inside_us:.1f}, outside it: feed, screen, snapshots, Python {step_us - inside_us:.1f}; "
          f"{calls} engine calls)\n    {'machine (2 threads)':<20s} fork/join "
          f"{machine['fork_join_us']} us, cross-core read {machine['cross_core_us_per_96kB']} us "
          f"per 96 kB (see machine_state)", file=sys.stderr, flush=True)
    case = "mill_former" if former else ("mill" if analytic_rotor else "mill_mesh_rotor")
    if screen_model == "fines":
        case = "mill_fines"
    return dict(case=case, particles=round(n), bonds=int(sim.n_intact_bonds), threads=threads,
                steps=steps, wall_s=round(wall, 3), particle_steps_per_s=round(n * steps / wall),
                bond_steps_per_s=round(sim.n_intact_bonds * steps / wall),
                neighbour_rebuilds=sim.rebuilds - r0, dt_s=mill.dt,
                dt_governed_by=min((v, k) for k, v in mill.stable.items() if k != "stable_s")[1],
                element_radius_m=mill.r_el, simulated_s=round(sim.time_s - t_sim0, 6),
                real_time_factor=round(wall / (sim.time_s - t_sim0), 1), step_us=round(step_us, 1),
                run_steps_us=round(inside_us, 1), engine_calls=calls,
                time_step_fraction=sim.bond_fraction, rotational_inertia_scale=round(mill.inertia_scale, 4),
                profile_us_per_step={k: round(1e6 * v, 2) for k, v in prof.items()
                                     if k.endswith("_s") or k in KERNELS},
                load_average_1min=round(os.getloadavg()[0], 2), **machine)


def _mill_reduced_case():
    from model.parameters import load_root_model
    from model.scenarios.mill.feed import segment_mass_kg
    from model.scenarios.mill.population_balance import ReducedMill, load_reduced
    model = load_reduced()
    m = ReducedMill(model, segment_mass_kg(load_root_model()), 10, model.max_speed_rpm)
    t = time.perf_counter()
    for k in range(1, 301):
        m.set_inputs(rotor_speed_rpm=2840.0, feed_rate_kg_s=0.0263 if k <= 10 else 0.0)
        row = m.step_to(0.1 * k)
    wall = time.perf_counter() - t
    return dict(case="mill_reduced", particles=0, bonds=0, threads=1, steps=300,
                simulated_s=30.0, wall_s=round(wall, 4), real_time_factor=wall / 30.0,
                eta_at_30_s=round(row["eta"], 4), classes=model.n_classes)


@njit(cache=True, parallel=True)
def _empty_region(x):
    for i in prange(x.shape[0]):
        x[i] += 1.0


@njit(cache=True)
def _empty_regions(x, k):
    for _ in range(k):
        _empty_region(x)


@njit(cache=True, parallel=True)
def _write_halves(a, v):
    n = a.shape[0]
    for t in prange(2):
        for i in range(t * n // 2, (t + 1) * n // 2):
            a[i] = v + i


@njit(cache=True, parallel=True)
def _read_halves(a, out, cross):
    n = a.shape[0]
    for t in prange(2):
        u = 1 - t if cross else t
        s = 0.0
        for i in range(u * n // 2, (u + 1) * n // 2):
            s += a[i]
        out[t] = s


@njit(cache=True)
def _write_then_read(a, out, cross, k):
    for r in range(k):
        _write_halves(a, float(r))
        _read_halves(a, out, cross)


def machine_state(reps=3):
    """What two cores of this machine cost each other, measured just before a timed run, so
    that a 2-thread figure can be read with the machine's state beside it:
    fork_join_us, one empty parallel region (128 iterations) on 2 threads, best of ``reps``
    x 2,000; cross_core_us_per_96kB, the extra time two threads take to read 48 kB each that
    the other one has just written, against what each wrote itself (best of ``reps`` x 500).
    None where numba has fewer than 2 threads.

    This project's 2-vCPU VM alternates, minutes at a time, between two states that the code
    cannot choose: fork/join 1.1-1.4 us, where the mill case ran at a real-time factor of
    121-129 on 2 threads, and 2.3-2.7 us, where it ran at 268-287, slower than on one thread
    (190-208 in both); the issue's code (25207ca) slows down with it, 482-531 -> 846-877
    (session 24, paired windows, before that session's affinity change, which gave 120-122 and
    222-232; README "speed, eighth round")."""
    import numba
    if numba.config.NUMBA_NUM_THREADS < 2:
        return dict(fork_join_us=None, cross_core_us_per_96kB=None)
    prev = numba.get_num_threads()
    numba.set_num_threads(2)
    try:
        x = np.zeros(128)
        _empty_regions(x, 10)
        fj = _best_s(lambda k: _empty_regions(x, k), 2000, reps)
        a = np.zeros(12_000)
        out = np.zeros(2)
        _write_then_read(a, out, False, 10)
        _write_then_read(a, out, True, 10)
        same = _best_s(lambda k: _write_then_read(a, out, False, k), 500, reps)
        cross = _best_s(lambda k: _write_then_read(a, out, True, k), 500, reps)
    finally:
        numba.set_num_threads(prev)
    return dict(fork_join_us=round(1e6 * fj, 2), cross_core_us_per_96kB=round(1e6 * (cross - same), 1))


def _best_s(run, k, reps):
    """Seconds per repetition of ``run(k)`` (k repetitions), best of ``reps`` calls."""
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        run(k)
        best = min(best, time.perf_counter() - t)
    return best / k


def bench_case(case, threads, steps=2000, warmup=200, time_step_fraction=None):
    import numba
    numba.set_num_threads(threads)
    if case == "mill_reduced":
        return _mill_reduced_case()
    if case in ("mill", "mill_former", "mill_mesh_rotor", "mill_fines"):
        return _mill_case(threads, former=case == "mill_former",
                          analytic_rotor=case in ("mill", "mill_fines"),  # former: its mesh
                          screen_model="fines" if case == "mill_fines" else "fragments",
                          time_step_fraction=time_step_fraction)
    if case == "compression_test":
        from model.parameters import load_root_model
        from model.scenarios.uniaxial_compression import run_compression_test, CompressionSettings
        t = time.time()
        res = run_compression_test(load_root_model(), CompressionSettings())
        wall = time.time() - t
        return dict(case=case, particles=res.n_particles, bonds=res.n_bonds, threads=threads,
                    steps=res.steps, wall_s=round(wall, 2),
                    particle_steps_per_s=round(res.n_particles * res.steps / wall),
                    bond_steps_per_s=round(res.n_bonds * res.steps / wall),
                    F_R_N=round(res.F_R_N, 1), L_mm=round(res.L_mm, 3))
    sim = _bonded_cylinder(bonded=(case == "bonded_cylinder"))
    sim.run(warmup, chunk_steps=warmup)
    t = time.time()
    sim.run(steps, chunk_steps=steps)
    wall = time.time() - t
    n = int(sim.active.sum())
    return dict(case=case, particles=n, bonds=sim.n_bonds, threads=threads, steps=steps,
                wall_s=round(wall, 3), particle_steps_per_s=round(n * steps / wall),
                bond_steps_per_s=round(sim.n_bonds * steps / wall),
                neighbour_rebuilds=sim.rebuilds, dt_s=sim.dt)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m model.bench")
    ap.add_argument("--cases", default="bonded_cylinder,loose_contacts,compression_test,mill,"
                                       "mill_fines,mill_former,mill_reduced")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--time-step-fraction", type=float, default=None,
                    help="the mill cases' time-step share of the bonds' Verlet limit (default: "
                         "the mill's own; mill_former keeps its 0.15 unless given)")
    a = ap.parse_args(argv)
    for case in a.cases.split(","):
        ths = ([2] if case == "compression_test" else [1] if case == "mill_reduced" else
               [int(t) for t in a.threads.split(",")])
        for th in ths:
            print(json.dumps(bench_case(case, th, a.steps, time_step_fraction=a.time_step_fraction)),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
