"""The ``bonded_cylinder`` benchmark of model.bench, run in LAMMPS, for a speed comparison.

    .venv/bin/python -m model.bench_lammps --write-packing .cache/bench_lammps/packing.txt
    .venv-peers/bin/python -m model.bench_lammps --threads 1,2 --steps 2000

The first line (main venv) writes the project's packing as ``x y z r`` lines; the second
(``.venv-peers``, from requirements-peers.txt: the PyPI ``lammps`` wheel and ``mpich``)
builds the same case in LAMMPS, runs 200 warm-up steps and times ``--steps`` more, once
per entry of ``--threads``, and prints one JSON line per run in model.bench's format
(case ``bonded_cylinder_lammps``). Nothing here imports numba: the packer does, so
the packing comes in as a file.

Parallelism: the wheel is built with MPI (MPICH, from the ``mpich`` wheel) and OPENMP, but
OPENMP has no variant of pair granular, bond bpm/rotational or fix nve/bpm/sphere, so
"threads" = MPI ranks (``mpiexec -n N``, spatial decomposition).

The case (model.bench._bonded_cylinder with astragalus_root_base.json, read as JSON):
- the packing's 6,505 spheres (r 0.5 mm), density 912 kg/m^3 / solid fraction; a bond for
  every pair closer than 1.05 (r_i + r_j) (the project's ``pairs_within``: 22,579 bonds);
- bond ``bpm/rotational``, from the parallel bond (S_n, S_s per area, R_B; A = pi R_B^2,
  J = pi R_B^4 / 2, I = J / 2). LAMMPS: F_r = k_r (r - r0), F_s = k_s r gamma (arc length),
  M_t = k_t psi, M_b = k_b theta, so k_r = S_n A, k_s = S_s A [N/m], k_t = S_s J,
  k_b = S_n I [N m/rad]. Pure-mode strengths: f_rc = sigma_c A, f_sc = tau_c A,
  tau_bc = sigma_c I / R_B, tau_tc = tau_c J / R_B (LAMMPS breaks at the *sum* of the four
  ratios, the project at the max of a tensile and a shear stress). No bond damping (the
  project has none), ``smooth no``, ``overlay/pair yes``: bonded pairs keep their Hertz
  contact, as in the project;
- pair ``granular``: hertz/material (E, nu of the root), Tsuji damping from the
  restitution, Mindlin tangential (k_t from E, nu) with Coulomb friction, rolling ``sds``
  with mu_roll = 2 mu_r (LAMMPS' lever is R_eff = r/2, the project's EDEM type A lever is
  r; LAMMPS' spring ROLL_K has no project counterpart);
- platens: fix wall/gran at z = 0 and fix wall/gran/region (a plane moving down at
  0.5 m/s) at the top of the packing, with the same contact model; LAMMPS' wall E_eff is
  E / (2 (1 - nu^2)), so E_wall is chosen to give the project's root-steel E*;
- dt = the project's automatic dt for this case (DT_S), neighbour skin 0.2 r with a
  rebuild when any sphere moved half the skin (the project's Verlet criterion).
wall_s is LAMMPS' "Loop time" of the timed run (setup excluded).
"""
import argparse
import json
import math
import os
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BASE_JSON = REPO / "model" / "parameters" / "astragalus_root_base.json"
PACKING = REPO / ".cache" / "bench_lammps" / "packing.txt"
WORKDIR = REPO / "build" / "bench_lammps"
# model.bench._bonded_cylinder().dt: the project's stable dt for this case, governed by the
# bonds' rotation (0.15 x 2/omega); `sim = model.bench._bonded_cylinder(); sim.dt`
DT_S = 1.2650923468851773e-07
PLATEN_SPEED_M_S = 0.5
SKIN_RATIO = 0.2  # model.engine.simulation.Simulation default: skin = 0.2 x largest radius
ROLL_K = 1e3  # N/m, rolling-spring stiffness of LAMMPS' sds model (the slider limit matters)


def write_packing(path):
    """Main venv only: the project's default packing, and its particle density."""
    from model.scenarios.specimen import pack, write_packing as write
    p = pack()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write(path, p, comment=f"density_kg_m3 {912.0 / p.solid_fraction!r}")
    print(f"wrote {p.n} spheres to {path}")


def read_packing(path, density=None):
    text = Path(path).read_text()
    m = re.search(r"density_kg_m3 (\S+)", text)
    if density is None and not m:
        sys.exit(f"{path}: no 'density_kg_m3' comment; pass --density")
    xyzr = np.loadtxt(path, comments="#", ndmin=2)
    return xyzr[:, :3], xyzr[:, 3], float(density or m.group(1))


def bond_pairs(x, r, gap_ratio):
    """(i, j), i < j, of every pair closer than gap_ratio (r_i + r_j), as the project bonds."""
    out = []
    for a in range(0, len(x), 256):
        d = np.linalg.norm(x[a:a + 256, None] - x[None], axis=2)
        i, j = np.nonzero(d < gap_ratio * (r[a:a + 256, None] + r[None]))
        i += a
        out.append(np.column_stack([i, j])[i < j])
    return np.concatenate(out)


def write_data(path, x, r, density, pairs):
    lo = np.r_[x[:, :2].min(0) - 2 * r.max(), -2 * r.max()]
    hi = np.r_[x[:, :2].max(0) + 2 * r.max(), (x[:, 2] + r).max() + 2 * r.max()]
    with open(path, "w") as f:
        f.write(f"astramill bonded_cylinder\n\n{len(x)} atoms\n{len(pairs)} bonds\n"
                "1 atom types\n1 bond types\n\n")
        for k, ax in enumerate("xyz"):
            f.write(f"{lo[k]:.9e} {hi[k]:.9e} {ax}lo {ax}hi\n")
        f.write("\nAtoms # bpm/sphere\n\n")  # id mol type diameter density x y z
        for n, (p, ri) in enumerate(zip(x, r), 1):
            f.write(f"{n} 1 1 {2 * ri:.9e} {density:.9e} {p[0]:.9e} {p[1]:.9e} {p[2]:.9e}\n")
        f.write("\nBonds\n\n")
        for n, (i, j) in enumerate(pairs, 1):
            f.write(f"{n} 1 {i + 1} {j + 1}\n")


def contact_model(E, nu, e, mu, mur):
    return (f"hertz/material {E:.9e} {e} {nu} tangential mindlin NULL 1.0 {mu} "
            f"rolling sds {ROLL_K} 0.0 {2 * mur} damping tsuji")


def input_script(data, root, r_max, top, dt, warmup, steps):
    m, b = root["materials"], root["bond"]
    pp, pw = ({k: v for k, v in i.items() if k != "pair"} for i in root["interactions"])
    E, nu = m["astragalus"]["youngs_modulus_Pa"], m["astragalus"]["poisson_ratio"]
    Es, nus = m["steel"]["youngs_modulus_Pa"], m["steel"]["poisson_ratio"]
    E_wall = 2 * (1 - nu ** 2) / ((1 - nu ** 2) / E + (1 - nus ** 2) / Es)
    pp = contact_model(E, nu, pp["restitution"], pp["static_friction"], pp["rolling_friction"])
    pw = contact_model(E_wall, nu, pw["restitution"], pw["static_friction"],
                       pw["rolling_friction"])
    rb, Sn, Ss = b["bond_radius_m"], b["normal_stiffness_per_area_N_m3"], \
        b["shear_stiffness_per_area_N_m3"]
    A, J = math.pi * rb ** 2, 0.5 * math.pi * rb ** 4
    I = J / 2
    sc, tc = b["critical_normal_stress_Pa"], b["critical_shear_stress_Pa"]
    # bond_coeff order (src/BPM/bond_bpm_rotational.cpp coeff()): Kr Ks Kt Kb Fcr Fcs Tct
    # Tcb then 4 damping coefficients
    coeff = [Sn * A, Ss * A, Ss * J, Sn * I, sc * A, tc * A, tc * J / rb, sc * I / rb, 0, 0, 0, 0]
    # ghosts must reach every bonded partner: the longest bond plus the skin, and a margin
    comm_cut = (2 * root["specimen"]["bond_gap_ratio"] + SKIN_RATIO + 0.1) * r_max
    return f"""units si
atom_style bpm/sphere
boundary f f f
special_bonds lj/coul 1 1 1
comm_modify vel yes cutoff {comm_cut:.9e}
read_data {data}
pair_style granular
pair_coeff * * {pp}
bond_style bpm/rotational overlay/pair yes smooth no
bond_coeff 1 {' '.join(f'{c:.9e}' for c in coeff)}
neighbor {SKIN_RATIO * r_max:.9e} bin
neigh_modify delay 0 every 1 check yes
timestep {dt:.17g}
fix integrate all nve/bpm/sphere
fix lower all wall/gran granular {pw} zplane 0.0 NULL
variable dz equal -{PLATEN_SPEED_M_S}*time
region upper plane 0 0 {top:.9e} 0 0 -1 side in move NULL NULL v_dz units box
fix upper all wall/gran/region granular {pw} region upper
compute nb all nbond/atom
compute nbsum all reduce sum c_nb
variable intact equal c_nbsum/2
thermo_style custom step atoms v_intact ke
thermo_modify lost error
thermo {warmup + steps}
run {warmup}
run {steps}
"""


def _mpi_env():
    """LD_LIBRARY_PATH with the mpich wheel's libmpi.so.12 (what the wheel's `lmp` does)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    lib = next(p for p in metadata.files("mpich") if p.name == "libmpi.so.12").locate().parent
    env["LD_LIBRARY_PATH"] = ":".join(filter(None, [str(lib), env.get("LD_LIBRARY_PATH")]))
    return env, Path(sys.prefix) / "bin" / "mpiexec"


def run_case(threads, steps, warmup, dt, packing, density, workdir):
    root = json.loads(BASE_JSON.read_text())
    x, r, rho = read_packing(packing, density)
    pairs = bond_pairs(x, r, root["specimen"]["bond_gap_ratio"])
    workdir.mkdir(parents=True, exist_ok=True)
    write_data(workdir / "bonded_cylinder.data", x, r, rho, pairs)
    top = float((x[:, 2] + r).max())
    (workdir / "in.bonded_cylinder").write_text(input_script(
        "bonded_cylinder.data", root, float(r.max()), top, dt, warmup, steps))
    lmp = Path(metadata.distribution("lammps").locate_file("lammps")) / "lmp"
    env, mpiexec = _mpi_env()
    log = workdir / f"log.{threads}"
    subprocess.run([str(mpiexec), "-n", str(threads), str(lmp), "-in", "in.bonded_cylinder",
                    "-log", log.name, "-screen", "none"], cwd=workdir, env=env, check=True)
    text = log.read_text()
    loops = re.findall(r"Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms",
                       text)
    wall, procs, n_steps, n_atoms = loops[-1]
    wall, n_atoms = float(wall), int(n_atoms)
    assert int(procs) == threads and int(n_steps) == steps, loops[-1]
    builds = sum(int(k) for k in re.findall(r"Neighbor list builds = (\d+)", text))
    last = re.findall(r"^\s*\d+\s+\d+\s+(\S+)\s+(\S+)\s*$", text, re.M)[-1]
    return dict(case="bonded_cylinder_lammps", particles=n_atoms, bonds=len(pairs),
                threads=threads, steps=steps, wall_s=round(wall, 3),
                particle_steps_per_s=round(n_atoms * steps / wall),
                bond_steps_per_s=round(len(pairs) * steps / wall),
                neighbour_rebuilds=builds, dt_s=dt, bonds_intact=int(float(last[0])),
                kinetic_energy_J=float(last[1]), parallel="mpi",
                lammps_version=metadata.version("lammps"))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m model.bench_lammps")
    ap.add_argument("--threads", default="1,2", help="MPI ranks, comma-separated")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--dt", type=float, default=DT_S)
    ap.add_argument("--packing", type=Path, default=PACKING, help="x y z r file (metres)")
    ap.add_argument("--density", type=float, help="particle density (default: the file's)")
    ap.add_argument("--workdir", type=Path, default=WORKDIR)
    ap.add_argument("--write-packing", type=Path, metavar="FILE",
                    help="write the project's packing to FILE (main venv) and exit")
    a = ap.parse_args(argv)
    if a.write_packing:
        write_packing(a.write_packing)
        return 0
    if not a.packing.exists():
        sys.exit(f"{a.packing} missing: run `.venv/bin/python -m model.bench_lammps "
                 f"--write-packing {a.packing}` first")
    for th in (int(t) for t in a.threads.split(",")):
        print(json.dumps(run_case(th, a.steps, a.warmup, a.dt, a.packing, a.density,
                                  a.workdir)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
