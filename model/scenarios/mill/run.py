"""One mill run from settings to files (``run_mill``) and the command line
(``python -m model.scenarios.mill``)."""
import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from model.parameters import RootModel, load_root_model
from model.scenarios.mill.coarse_graining import calibrate_resolution
from model.scenarios.mill.mill import HammerMill
from model.scenarios.mill.recording import MillResult, SERIES_COLUMNS
from model.scenarios.mill.settings import DEFAULT_ELEMENT_RADIUS_M, DEFAULT_RPM, MillSettings
from model.validation import ParameterError


def _times(req, duration, default):
    t = default if req is None else list(req)
    return sorted({round(float(x), 12) for x in t if 0 <= float(x) <= duration + 1e-12})


def run_mill(root: RootModel = None, settings: MillSettings = None, out_dir=None, geometry=None,
             log=None):
    """Build and run one mill simulation; writes outputs into ``out_dir`` when given."""
    s = settings or MillSettings()
    t_wall = time.time()
    mill = HammerMill(root, s, geometry, log=log)
    sim = mill.sim
    out = Path(out_dir) if out_dir is not None else None
    T = s.duration_s
    snaps = _times(s.snapshot_times_s, T, [0.0, 0.5 * T, T])
    frags = _times(s.fragment_times_s, T, [T * k / 4 for k in range(1, 5)])
    n_out = max(1, int(round(T / s.output_every_s)))
    grid = {round(T * k / n_out, 12) for k in range(n_out + 1)}
    events = sorted(grid | set(snaps) | set(frags))
    pvd = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if snaps:
            from model.io.vtk import PvdCollection, write_mesh
            (out / "vtk").mkdir(exist_ok=True)
            pvd = PvdCollection(out / "vtk" / "mill.pvd")
            for name, m in mill.parts.visual_meshes().items():
                if m is not None:
                    write_mesh(out / "vtk" / f"wall_{name}.vtu", m)
    bar = None
    if s.progress:
        from tqdm import tqdm
        bar = tqdm(total=T, desc="hammer mill", unit="sim s", mininterval=1.0,
                   bar_format="{l_bar}{bar}| {n:.4f}/{total:.4f} sim s [{elapsed}<{remaining}]")
    t_prev, e_prev = 0.0, 0.0
    t_run = time.time()
    steps0 = sim.step
    try:
        for te in events:
            if te > 0:
                mill.advance(te, bar)
            row, frag = mill.record(t_prev, e_prev) if te in grid or te == 0 else (None, None)
            if row is not None:
                t_prev, e_prev = sim.time_s, mill.energy_J
            if te in frags and te > 0:
                frag = frag or mill.fragments()
                mill.fragment_tables[te] = mill.size_distribution(frag)
            if te in snaps and out is not None:
                write_snapshot(mill, out / "vtk", pvd)
    finally:
        if bar is not None:
            bar.close()
    run_wall = time.time() - t_run
    series = {k: np.array([r[k] for r in mill.rows]) for k in SERIES_COLUMNS}
    n_act_mean = float(np.mean(series["n_chamber_elements"])) if mill.rows else 0.0
    steps = sim.step - steps0
    summary = dict(
        root_model=mill.root.name, geometry=mill.geometry.name,
        settings={k: v for k, v in asdict(s).items()},
        resolution=mill.resolution, element_radius_m=mill.r_el,
        elements_per_segment=int(mill.seg_elements.mean()),
        bonds_per_segment=float(mill.seg_bonds.mean()), segment_mass_kg=float(mill.seg_mass.mean()),
        particle_density_kg_m3=mill.particle_density, dt_s=mill.dt,
        stable_time_step=mill.stable, time_step_fraction=mill.sim.bond_fraction,
        rotational_inertia_scale=mill.inertia_scale, governing_time_step=min(
            (v, k) for k, v in mill.stable.items() if k != "stable_s")[1],
        tip_radius_m=mill.parts.rotor_max_radius_m,
        tip_speed_m_s=mill.parts.rotor_max_radius_m * mill.rpm_max * 2 * math.pi / 60,
        n_segments_fed=int(mill.fed.sum()), n_segments_planned=len(mill.due),
        feed_times_s=[float(x) for x in mill.fed_time[mill.fed]],
        final=mill.rows[-1] if mill.rows else {},
        stages={f"stage_{['0', 'I', 'II', 'III'][k]}_from_s": v for k, v in mill.stage_times.items()},
        steps=int(steps), wall_time_s=round(time.time() - t_wall, 2), run_wall_s=round(run_wall, 2),
        real_time_factor=run_wall / T, mean_chamber_elements=n_act_mean,
        particle_steps_per_s=n_act_mean * steps / run_wall if run_wall > 0 else math.nan,
        warnings=list(mill.parts.warnings))
    if mill.settings.feed_mode == "rate":
        summary["feed_rate_kg_s"] = mill.settings.feed_rate_kg_s
    if s.track_energy:
        summary["shaft_energy_split"] = shaft_energy_split(mill)
    res = MillResult(series, summary, {float(k): v for k, v in mill.fragment_tables.items()}, mill)
    if out is not None:
        write_outputs(res, out)
    return res


def shaft_energy_split(mill: HammerMill):
    """Where the work done on the material went (J, and as shares of it), from the engine's
    energy ledger (``track_energy=True`` from the start): contact damping, sliding friction,
    rolling friction, local damping, bond breakage (the elastic energy a bond held when it
    broke), the kinetic and elastic energy still in the chamber, and what left with the
    material (passed, taken out, or lost with the fines an element passed: the balance's
    remainder, which also holds the ledger's integration error). The work is the rotor's
    (``wall_work_J``) plus gravity's; the mill's no-load loss is not part of it."""
    led = mill.sim.energy_ledger()
    work = led["work_in_J"]
    split = {k: led[k] for k in ("contact_damping_J", "friction_J", "rolling_friction_J",
                                 "local_damping_J", "bond_breakage_J")}
    split["kinetic_in_chamber_J"] = led["kinetic_J"]
    split["elastic_in_chamber_J"] = led["stored_J"]
    split["left_with_material_J"] = work - sum(split.values())
    out = dict(work_on_material_J=work, rotor_work_J=led["wall_work_J"], **split)
    out["shares"] = {k: (v / work if work > 0 else math.nan) for k, v in split.items()}
    return out


def write_snapshot(mill: HammerMill, vtk_dir: Path, pvd=None):
    from model.io.vtk import write_particles, write_bonds, write_mesh
    sim = mill.sim
    k = len(pvd) // 3 if pvd is not None else 0
    lab, sizes, masses = mill.fragments()
    act = sim.active.astype(bool)
    idx = np.flatnonzero(act)
    fsize = np.where(lab[idx] >= 0, sizes[np.maximum(lab[idx], 0)] if sizes.size else 0, 0)
    pf = write_particles(vtk_dir / f"particles_{k:04d}.vtu", sim.pos[idx], sim.radius[idx],
                         dict(velocity_m_s=sim.vel[idx], speed_m_s=np.linalg.norm(sim.vel[idx], axis=1),
                              fragment_id=lab[idx], fragment_elements=fsize,
                              powder=(fsize <= mill.settings.powder_max_elements).astype(np.int32),
                              segment=mill.seg_of[idx]))
    fed_b = mill.fed[mill.bond_seg] & act[sim.bond_i] & act[sim.bond_j]
    remap = np.full(sim.n_particles, -1, np.int64)
    remap[idx] = np.arange(idx.size)
    bsel = np.flatnonzero(fed_b)
    bf = write_bonds(vtk_dir / f"bonds_{k:04d}.vtu", sim.pos[idx], remap[sim.bond_i[bsel]],
                     remap[sim.bond_j[bsel]],
                     dict(intact=sim.bond_intact[bsel].astype(np.int32),
                          break_mode=sim.bond_break_mode[bsel].astype(np.int32),
                          normal_stress_Pa=sim.bond_sigma[bsel], shear_stress_Pa=sim.bond_tau[bsel]))
    v, f = sim.mesh_world_vertices(mill.rotor_name)
    rf = write_mesh(vtk_dir / f"rotor_{k:04d}.vtu", (v, f))
    if pvd is not None:
        for part, fp in enumerate((pf, bf, rf)):
            pvd.add(sim.time_s, fp, part=part)
        pvd.save()


def write_outputs(res: MillResult, out: Path):
    out.mkdir(parents=True, exist_ok=True)
    cols = SERIES_COLUMNS
    arr = np.column_stack([res.series[c].astype(float) for c in cols])
    np.savetxt(out / "mill_timeseries.csv", arr, delimiter=",", header=",".join(cols),
               comments="", fmt="%.10g")
    for t, rows in res.size_distributions.items():
        keys = list(rows[0].keys())
        with open(out / f"fragments_t{t:.4f}s.csv", "w") as f:
            f.write(",".join(keys) + "\n")
            for r in rows:
                f.write(",".join(f"{r[k]:.12g}" if isinstance(r[k], float) else str(r[k])
                                 for k in keys) + "\n")
    (out / "summary.json").write_text(json.dumps(res.summary, indent=2, default=_json) + "\n")


def _json(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


# ---------------------------------------------------------------------- command line
def _schedule_arg(text):
    try:
        pts = [[float(v) for v in p.split(":")] for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError("speed schedule must look like 0:0,0.05:2840,0.2:2840")
    if any(len(p) != 2 for p in pts):
        raise argparse.ArgumentTypeError("speed schedule must look like 0:0,0.05:2840,0.2:2840")
    return pts


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m model.scenarios.mill",
                                 description="Hammer mill simulation with the calibrated root model")
    ap.add_argument("--out", help="output folder (CSV, JSON, VTK, plots)")
    ap.add_argument("--rotor-speed", type=float, default=DEFAULT_RPM, help="r/min")
    ap.add_argument("--ramp", type=float, default=0.0,
                    help="accelerate from rest over this many seconds (0: started at speed)")
    ap.add_argument("--speed-schedule", type=_schedule_arg, default=None,
                    help="t:rpm,t:rpm,... piecewise linear rotor speed (overrides --rotor-speed)")
    ap.add_argument("--duration", type=float, default=0.2, help="simulated seconds")
    ap.add_argument("--segments", type=int, default=5, help="batch: number of segments")
    ap.add_argument("--feed-rate", type=float, default=None, help="kg/s (rate mode instead of a batch)")
    ap.add_argument("--feed-start", type=float, default=None, help="s (default: rotor at speed)")
    ap.add_argument("--element-radius", type=float, default=DEFAULT_ELEMENT_RADIUS_M, help="m")
    ap.add_argument("--powder-elements", type=int, default=1,
                    help="fragments of at most this many elements are powder")
    ap.add_argument("--output-every", type=float, default=0.005, help="s")
    ap.add_argument("--snapshots", type=str, default=None, help="VTK times, s (comma list)")
    ap.add_argument("--params", help="root model JSON (default: the calibrated root model)")
    ap.add_argument("--geometry", help="mill geometry JSON (default: the parametric mill)")
    ap.add_argument("--rotor-stl", help="rotor STL (shaft on the y axis)")
    ap.add_argument("--chamber-stl", help="chamber STL (closed, normals inward)")
    ap.add_argument("--ring-stl", help="toothed ring STL (closed)")
    ap.add_argument("--screen-stl", help="screen STL (closed thin solid)")
    ap.add_argument("--stl-units", default="mm", choices=("m", "mm"))
    ap.add_argument("--inlet", type=str, default=None, help="segment release point x,y,z in m")
    ap.add_argument("--screen-model", default="fines", choices=("fragments", "fines"),
                    help="what passes the screen: small fragments whole, or sub-aperture fines")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--energy-ledger", action="store_true",
                    help="track the engine's energy ledger and report where the shaft work went "
                         "(summary.json: shaft_energy_split; a little slower)")
    ap.add_argument("--resolution-correction", default="auto", choices=("auto", "none", "require"),
                    help="the bonds' coarse-graining correction at --element-radius: auto (use "
                         "the stored one, or run the compression check first), none, require")
    ap.add_argument("--calibrate-resolution", action="store_true",
                    help="only run the compression check / correction at --element-radius")
    a = ap.parse_args(argv)
    try:
        root = load_root_model(a.params)
        if a.calibrate_resolution:
            e = calibrate_resolution(root, a.element_radius)
            print(json.dumps({k: e[k] for k in ("strength_factor", "stiffness_factor", "reference",
                                                "corrected", "within_tolerance")}, indent=2))
            return 0
        if not a.out:
            ap.error("--out is required")
        changes = {}
        for sec, p in (("rotor", a.rotor_stl), ("chamber", a.chamber_stl),
                       ("toothed_ring", a.ring_stl), ("screen", a.screen_stl)):
            if p:
                changes[f"{sec}.stl"] = str(Path(p).resolve())
                changes[f"{sec}.stl_units"] = a.stl_units
        if a.inlet:
            changes["inlet.center_m"] = [float(v) for v in a.inlet.split(",")]
        s = MillSettings(rotor_speed_rpm=a.rotor_speed, ramp_s=a.ramp, speed_schedule=a.speed_schedule,
                         duration_s=a.duration, n_segments=a.segments,
                         feed_mode="rate" if a.feed_rate else "batch", feed_rate_kg_s=a.feed_rate,
                         feed_start_s=a.feed_start, element_radius_m=a.element_radius,
                         powder_max_elements=a.powder_elements, output_every_s=a.output_every,
                         screen_model=a.screen_model,
                         snapshot_times_s=[float(v) for v in a.snapshots.split(",")] if a.snapshots else None,
                         seed=a.seed, threads=a.threads, progress=True, geometry_file=a.geometry,
                         geometry_changes=changes, track_energy=a.energy_ledger,
                         resolution_correction=a.resolution_correction)
        res = run_mill(root, s, a.out, log=print)
    except (ParameterError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    f = res.summary["final"]
    print(f"t = {f['time_s']:.4f} s: eta = {f['eta']:.4f}, power = {f['power_W']:.1f} W, "
          f"intact bonds {f['intact_bond_fraction']:.3f}, stage {f['stage']}; "
          f"fed {f['fed_mass_kg'] * 1e3:.2f} g, discharged {f['discharged_mass_kg'] * 1e3:.3f} g")
    print(f"{res.summary['steps']} steps of {res.summary['dt_s']:.3g} s in {res.summary['run_wall_s']:.0f} s: "
          f"real-time factor {res.summary['real_time_factor']:.0f}")
    if a.energy_ledger:
        sp = res.summary["shaft_energy_split"]
        print(f"work on the material {sp['work_on_material_J']:.2f} J: " + ", ".join(
            f"{k[:-2].replace('_', ' ')} {100 * v:.1f} %" for k, v in sp["shares"].items()))
    # plotting is a workflow (cosim/), not physics: the model only says how
    if not a.no_plots:
        print(f"plots: python -m cosim.studies.mill_sweep --plot-run {a.out}")
    print(f"results in {a.out}")
    return 0

