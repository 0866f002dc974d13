"""One-factor sweep of a bond parameter through the compression test, with a plot.

    python -m cosim.studies.bond_sweep --param critical_shear_stress_Pa \
        --values 4e6,5e6,6e6,7e6,8e6 --out runs/sweep_tau [--diameter 14e-3 --length 37.5e-3]

Writes sweep.csv (value, F_R_N, L_mm, broken_bonds, wall_s) and sweep.png; a value whose
run folder holds a result.json is not run again (an interrupted sweep resumes). Runs go to a
process pool (spawn: safe with numba's OpenMP threads), one numba thread per worker.
"""
import argparse
import csv
import sys
from concurrent.futures import ProcessPoolExecutor
import multiprocessing as mp
from pathlib import Path

from model.parameters import BOND_KEYS


def _one(job):
    import numba
    numba.set_num_threads(1)
    from model.parameters import load_root_model
    from model.scenarios.uniaxial_compression import run_compression_test, CompressionSettings
    import json
    params, name, value, geom, out = job
    run_dir = Path(out) / f"{name}_{value:.4g}"
    done = run_dir / "result.json"
    if done.exists():  # finished before: a rerun of the sweep resumes
        d = json.loads(done.read_text())
        return dict(value=value, F_R_N=d["F_R_N"], L_mm=d["L_mm"],
                    broken_bonds=d["broken_bonds"], wall_s=d["wall_time_s"],
                    warnings="; ".join(d.get("warnings", [])))
    root = load_root_model(params).with_bond(**{name: value})
    r = run_compression_test(root, CompressionSettings(**geom, vtk_every_m=1e-3), run_dir)
    return dict(value=value, F_R_N=r.F_R_N, L_mm=r.L_mm, broken_bonds=r.broken_bonds,
                wall_s=r.wall_time_s, warnings="; ".join(r.warnings))


def plot_sweep(rows, name, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x = [r["value"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, [r["F_R_N"] for r in rows], "o-", label="F_R (N)")
    ax.set_xlabel(name)
    ax.set_ylabel("ultimate load F_R (N)")
    ax2 = ax.twinx()
    ax2.plot(x, [r["L_mm"] for r in rows], "s--", color="tab:orange", label="L (mm)")
    ax2.set_ylabel("ultimate displacement L (mm)", color="tab:orange")
    ax.grid(alpha=0.3)
    ax.set_title(f"One-factor sweep: {name}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.bond_sweep")
    ap.add_argument("--param", required=True, choices=BOND_KEYS)
    ap.add_argument("--values", required=True, help="comma-separated values (SI)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--params", default=None, help="root model (default: the default one)")
    ap.add_argument("--diameter", type=float, default=14e-3)
    ap.add_argument("--length", type=float, default=37.5e-3)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    vals = [float(v) for v in a.values.split(",")]
    geom = dict(diameter_m=a.diameter, length_m=a.length)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(a.params, a.param, v, geom, str(out)) for v in vals]
    with ProcessPoolExecutor(a.workers, mp_context=mp.get_context("spawn")) as ex:
        rows = list(ex.map(_one, jobs))
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot_sweep(rows, a.param, out / "sweep.png")
    for r in rows:
        print(f"{a.param} = {r['value']:.4g}: F_R = {r['F_R_N']:.1f} N, L = {r['L_mm']:.3f} mm")
    print(f"{out / 'sweep.csv'}, {out / 'sweep.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
