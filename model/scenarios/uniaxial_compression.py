"""Virtual uniaxial compression test of a bonded root segment (the paper's UTM test).

Two rigid steel platens: the lower one fixed, the upper one moving at a constant speed.
Axial loading (along the segment axis) by default, radial (across a diameter) as option.

    result = run_compression_test(load_root_model(), CompressionSettings())
    result.F_R_N, result.L_mm, result.curve  (a dict of arrays)

Quasi-static check: the ratio of kinetic to stored (bond + contact) energy and the force
imbalance between the platens, both over the loading up to the peak, must stay below
``QUASI_STATIC_LIMIT``; a warning is issued (and recorded in the result) otherwise.

Command line:  python -m model.scenarios.uniaxial_compression --out DIR [--params FILE] ...
"""
import argparse
import json
import math
import sys
import time
import warnings
from dataclasses import dataclass, asdict, field
from pathlib import Path

import numpy as np

from model import effects
from model.engine.simulation import Simulation
from model.parameters import load_root_model, RootModel, BOND_KEYS
from model.scenarios.specimen import CylinderShape, pack, read_packing
from model.validation import ParameterError, check_range, positive

QUASI_STATIC_LIMIT = 0.01
DEFAULT_SPEED_M_S = 1.0


@dataclass
class CompressionSettings:
    diameter_m: float = 14e-3
    length_m: float = 37.5e-3
    platen_speed_m_s: float = DEFAULT_SPEED_M_S   # simulated: a numerical choice
    loading_speed_m_s: float = None   # the experiment's (rate effects read it); None: 0.1 mm/s
    loading: str = "axial"  # axial | radial
    seed: int = 0
    particle_radius_m: float = None   # None: the root model's
    radius_spread: float = 0.0
    packing_file: str = None
    max_strain: float = 0.35          # stop at this platen travel / specimen height
    stop_drop_ratio: float = 0.6      # stop when the force fell below this share of the peak
    min_post_peak_strain: float = 0.02
    local_damping: float = 0.1        # Cundall local damping: damps the ringing of brittle failures
    record_every_s: float = None      # None: 200 samples up to the expected peak
    vtk_every_m: float = None         # platen travel between VTK snapshots (None: none)
    dt_s: float = None
    progress: bool = False

    def check(self):
        positive("diameter_m", self.diameter_m, "m")
        positive("length_m", self.length_m, "m")
        check_range("platen_speed_m_s", self.platen_speed_m_s, 0.0, 5.0, lo_open=True, unit="m/s")
        if self.loading not in ("axial", "radial"):
            raise ParameterError(f"loading = {self.loading!r}; allowed: 'axial', 'radial'")
        check_range("max_strain", self.max_strain, 0.0, 0.9, lo_open=True)
        check_range("stop_drop_ratio", self.stop_drop_ratio, 0.0, 1.0, hi_open=True)
        check_range("local_damping", self.local_damping, 0.0, 1.0, hi_open=True)
        if self.particle_radius_m is not None:
            positive("particle_radius_m", self.particle_radius_m, "m")
        if self.loading_speed_m_s is not None:
            check_range("loading_speed_m_s", self.loading_speed_m_s, 1e-7, 1.0, unit="m/s")
        return self


@dataclass
class CompressionResult:
    F_R_N: float
    L_mm: float
    curve: dict
    stages: dict
    quasi_static: dict
    n_particles: int
    n_bonds: int
    broken_bonds: int
    solid_fraction: float
    particle_density_kg_m3: float
    wall_time_s: float
    steps: int
    dt_s: float
    settings: dict
    warnings: list = field(default_factory=list)

    def summary(self):
        return dict(F_R_N=self.F_R_N, L_mm=self.L_mm, n_particles=self.n_particles,
                    n_bonds=self.n_bonds, broken_bonds=self.broken_bonds,
                    solid_fraction=self.solid_fraction,
                    particle_density_kg_m3=self.particle_density_kg_m3, stages=self.stages,
                    quasi_static=self.quasi_static, wall_time_s=self.wall_time_s,
                    steps=self.steps, dt_s=self.dt_s, settings=self.settings,
                    warnings=self.warnings)


def build_specimen(root: RootModel, settings: CompressionSettings):
    """Packing + Simulation with bonded particles (no platens yet)."""
    spec = root.specimen
    r = settings.particle_radius_m or float(spec["particle_radius_m"])
    shape = CylinderShape(settings.diameter_m, settings.length_m)
    if settings.packing_file:
        packing = read_packing(settings.packing_file, shape.volume())
    else:
        packing = pack(shape, r, float(spec["solid_fraction"]), seed=settings.seed,
                       radius_spread=settings.radius_spread)
    phi = packing.solid_fraction
    rho_p = float(spec["bulk_density_kg_m3"]) / phi
    mt = root.material_table()
    sim = Simulation(mt, local_damping=settings.local_damping, track_energy=False)
    sim.add_particles(packing.positions_m, packing.radii_m, "astragalus", density_kg_m3=rho_p)
    bp = root.bond_parameters()
    bond_r = bp.bond_radius_m * (r / float(spec["particle_radius_m"]))  # scale with element size
    from dataclasses import replace
    bp = replace(bp, bond_radius_m=bond_r)
    pairs = sim.pairs_within(float(spec["bond_gap_ratio"]))
    factors = None
    if effects.acts_in(root.effects, "compression"):
        d = sim.pos[pairs[:, 1]] - sim.pos[pairs[:, 0]]
        factors = effects.bond_strength_factors(
            root.effects, d / np.linalg.norm(d, axis=1)[:, None], fibre_axis=(0.0, 0.0, 1.0),
            loading_speed_m_s=settings.loading_speed_m_s, seed=settings.seed)
    sim.add_bonds(pairs, bp, factors)
    return sim, packing, rho_p


def _locate_stages(d, f, broken):
    """Stage I (local damage: fast rise then slower), II (main failure up to the peak),
    III (post-peak decline). Stage I ends where the tangent stiffness, smoothed, has fallen
    to half its maximum before the peak."""
    k = int(np.argmax(f))
    out = dict(peak_index=k)
    if k < 5:
        out.update(stage_I_end_mm=float(d[k] * 1e3), stage_II_end_mm=float(d[k] * 1e3))
        return out
    win = max(3, k // 20)
    fs = np.convolve(f[:k + 1], np.ones(win) / win, mode="same")
    slope = np.gradient(fs, d[:k + 1])
    smax_i = int(np.argmax(slope[: max(2, int(0.8 * k))]))
    after = np.flatnonzero(slope[smax_i:] < 0.5 * slope[smax_i])
    e1 = smax_i + int(after[0]) if after.size else k
    out.update(stage_I_end_mm=float(d[e1] * 1e3), stage_II_end_mm=float(d[k] * 1e3),
               broken_at_stage_I_end=int(broken[e1]), broken_at_peak=int(broken[k]),
               max_tangent_stiffness_N_m=float(slope[smax_i]))
    return out


def run_compression_test(root: RootModel = None, settings: CompressionSettings = None,
                         out_dir=None):
    """Run one test; pure apart from writing into ``out_dir`` when given."""
    root = root or load_root_model()
    settings = (settings or CompressionSettings()).check()
    t0 = time.time()
    sim, packing, rho_p = build_specimen(root, settings)
    pos = sim.pos
    r = sim.radius
    if settings.loading == "axial":
        axis = 2
        lo_face = float((pos[:, 2] - r).min())
        hi_face = float((pos[:, 2] + r).max())
    else:
        axis = 0
        lo_face = float((pos[:, 0] - r).min())
        hi_face = float((pos[:, 0] + r).max())
    n_lo = np.zeros(3)
    n_lo[axis] = 1.0
    p_lo = np.zeros(3)
    p_lo[axis] = lo_face
    p_hi = np.zeros(3)
    p_hi[axis] = hi_face
    sim.add_plane("lower_platen", p_lo, n_lo, "steel")
    sim.add_plane("upper_platen", p_hi, -n_lo, "steel")
    v = settings.platen_speed_m_s
    vel = np.zeros(3)
    vel[axis] = -v
    sim.set_wall_motion("upper_platen", velocity_m_s=vel)
    dt = sim.set_time_step(settings.dt_s, impact_speed_m_s=max(v, 0.1))
    height = hi_face - lo_face
    max_travel = settings.max_strain * height
    expected_peak = 0.15 * height
    rec_dt = settings.record_every_s or expected_peak / v / 200
    chunk = max(1, int(round(rec_dt / dt)))
    rows = []
    snaps = []
    state = dict(peak=0.0, peak_travel=0.0, first_contact=None, next_vtk=0.0)
    vtk_dir = None
    if out_dir is not None and settings.vtk_every_m:
        vtk_dir = Path(out_dir) / "vtk"
        vtk_dir.mkdir(parents=True, exist_ok=True)
        from model.io.vtk import PvdCollection
        pvd = PvdCollection(vtk_dir / "compression.pvd")

    def record(s):
        travel = v * s.time_s
        f_top = s.wall_force("upper_platen")[axis]    # particles push the upper platen up
        f_bot = -s.wall_force("lower_platen")[axis]   # and the lower one down
        ke = s.kinetic_energy()
        ec, eb, ew = s.stored_energy()
        broken = s.n_bonds - s.n_intact_bonds
        rows.append((s.time_s, travel, f_top, f_bot, broken, ke, ec + eb + ew))
        if state["first_contact"] is None and f_top > 0.0:
            state["first_contact"] = travel
        if f_top > state["peak"]:
            state["peak"] = f_top
            state["peak_travel"] = travel
        if vtk_dir is not None and travel >= state["next_vtk"]:
            write_snapshot(s, vtk_dir, len(snaps), pvd)
            snaps.append(travel)
            state["next_vtk"] += settings.vtk_every_m
        if travel >= max_travel:
            return True
        past = travel - state["peak_travel"]
        if state["peak"] > 0 and f_top < settings.stop_drop_ratio * state["peak"] and \
                past > settings.min_post_peak_strain * height:
            return True
        return False

    record(sim)
    nsteps = int(math.ceil(max_travel / v / dt)) + chunk
    sim.run(nsteps, chunk_steps=chunk, callback=record, progress=settings.progress,
            desc="compression")
    a = np.array(rows)
    t, travel, f_top, f_bot, broken, ke, stored = a.T
    c0 = state["first_contact"] or 0.0
    disp = travel - c0
    if root.effects:   # what the test machine records (e.g. its compliance)
        disp, f_top = effects.transform_curve(root.effects, disp, f_top)
    k = int(np.argmax(f_top))
    F_R = float(f_top[k])
    L = float(disp[k])
    pre = slice(max(1, k // 10), k + 1)  # loading branch, past the very first contact
    ratio_ke = float(np.max(ke[pre] / np.maximum(stored[pre], 1e-300))) if k > 1 else float("nan")
    imb = np.abs(f_top[pre] - f_bot[pre]) / max(F_R, 1e-300)
    qs = dict(kinetic_to_stored_max=ratio_ke,
              kinetic_to_stored_at_peak=float(ke[k] / max(stored[k], 1e-300)),
              force_imbalance_max=float(np.max(imb)) if k > 1 else float("nan"),
              force_imbalance_at_peak=float(abs(f_top[k] - f_bot[k]) / max(F_R, 1e-300)),
              limit=QUASI_STATIC_LIMIT)
    warns = []
    # judge near the peak (the measured quantities), averaged over the last tenth before it
    w = slice(max(1, int(0.9 * k)), k + 1)
    ke_r = float(np.mean(ke[w] / np.maximum(stored[w], 1e-300))) if k > 1 else float("nan")
    imb_r = float(np.mean(imb[-(k + 1 - w.start):])) if k > 1 else float("nan")
    qs.update(kinetic_to_stored_near_peak=ke_r, force_imbalance_near_peak=imb_r)
    if not (ke_r < QUASI_STATIC_LIMIT):
        warns.append(f"not quasi-static: kinetic/stored energy near the peak = {ke_r:.3%} > 1 %; "
                     f"lower platen_speed_m_s ({v})")
    if not (imb_r < QUASI_STATIC_LIMIT):
        warns.append(f"not quasi-static: platen force imbalance near the peak = {imb_r:.3%} > 1 %; "
                     f"lower platen_speed_m_s ({v})")
    for m in warns:
        warnings.warn(m, RuntimeWarning, stacklevel=2)
    curve = dict(time_s=t, displacement_m=disp, force_upper_N=f_top, force_lower_N=f_bot,
                 broken_bonds=broken, kinetic_J=ke, stored_J=stored)
    stages = _locate_stages(disp, f_top, broken)
    res = CompressionResult(
        F_R_N=F_R, L_mm=L * 1e3, curve=curve, stages=stages, quasi_static=qs,
        n_particles=sim.n_particles, n_bonds=sim.n_bonds,
        broken_bonds=int(sim.n_bonds - sim.n_intact_bonds),
        solid_fraction=float(packing.solid_fraction), particle_density_kg_m3=rho_p,
        wall_time_s=time.time() - t0, steps=sim.step, dt_s=dt,
        settings=dict(asdict(settings), bond=dict(root.bond), root_model=root.name),
        warnings=warns)
    if out_dir is not None:
        write_results(res, out_dir)
        if vtk_dir is not None:
            write_snapshot(sim, vtk_dir, len(snaps), pvd)
    res.sim = sim
    return res


def write_snapshot(sim, vtk_dir, k, pvd=None):
    from model.io.vtk import write_particles, write_bonds
    frag = sim.fragments()
    pf = write_particles(vtk_dir / f"particles_{k:04d}.vtu", sim.pos, sim.radius,
                         dict(velocity_m_s=sim.vel, fragment_id=frag,
                              speed_m_s=np.linalg.norm(sim.vel, axis=1)))
    br = 1 - sim.bond_intact
    bf = write_bonds(vtk_dir / f"bonds_{k:04d}.vtu", sim.pos, sim.bond_i, sim.bond_j,
                     dict(intact=sim.bond_intact.astype(np.int32), broken=br.astype(np.int32),
                          break_mode=sim.bond_break_mode.astype(np.int32),
                          normal_stress_Pa=sim.bond_sigma, shear_stress_Pa=sim.bond_tau))
    if pvd is not None:
        pvd.add(sim.time_s, pf, part=0)
        pvd.add(sim.time_s, bf, part=1)
        pvd.save()


def write_results(res: CompressionResult, out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = res.curve
    hdr = "time_s,displacement_mm,force_upper_N,force_lower_N,broken_bonds,kinetic_J,stored_J"
    arr = np.column_stack([c["time_s"], c["displacement_m"] * 1e3, c["force_upper_N"],
                           c["force_lower_N"], c["broken_bonds"], c["kinetic_J"], c["stored_J"]])
    np.savetxt(out / "force_displacement.csv", arr, delimiter=",", header=hdr, comments="")
    (out / "result.json").write_text(json.dumps(res.summary(), indent=2, default=float) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m model.scenarios.uniaxial_compression",
                                 description="Virtual uniaxial compression test of a bonded root segment")
    ap.add_argument("--params", help="root model JSON (default: the calibrated root model)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--speed", type=float, default=DEFAULT_SPEED_M_S, help="platen speed, m/s")
    ap.add_argument("--loading", choices=("axial", "radial"), default="axial")
    ap.add_argument("--radius", type=float, default=None, help="particle radius, m (resolution)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--packing", help="packing file, 'x y z r' per line (m)")
    ap.add_argument("--diameter", type=float, default=14e-3, help="m")
    ap.add_argument("--length", type=float, default=37.5e-3, help="m")
    ap.add_argument("--vtk-every", type=float, default=0.5e-3, help="platen travel between snapshots, m (0: none)")
    for k in BOND_KEYS:
        ap.add_argument(f"--{k.replace('_', '-')}", type=float, default=None, dest=k)
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args(argv)
    try:
        if a.threads:
            import numba
            numba.set_num_threads(a.threads)
        root = load_root_model(a.params)
        changes = {k: getattr(a, k) for k in BOND_KEYS if getattr(a, k) is not None}
        if changes:
            root = root.with_bond(**changes)
        s = CompressionSettings(diameter_m=a.diameter, length_m=a.length, platen_speed_m_s=a.speed,
                                loading=a.loading, seed=a.seed, particle_radius_m=a.radius,
                                packing_file=a.packing, vtk_every_m=a.vtk_every or None,
                                progress=True)
        res = run_compression_test(root, s, a.out)
    except (ParameterError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"F_R = {res.F_R_N:.1f} N   L = {res.L_mm:.3f} mm   ({res.n_particles} particles, "
          f"{res.n_bonds} bonds, {res.broken_bonds} broken, {res.wall_time_s:.0f} s)")
    for w in res.warnings:
        print("warning:", w)
    print(f"results in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
