"""Fracture pattern of a compression test from its last VTK snapshot.

    python -m cosim.studies.fracture DIR/vtk [--out fracture.png]

Draws the particles of a slice through the specimen axis (|y| < one diameter), coloured by
fragment (the largest fragments in colour, the rest grey), and the broken bonds of the same
slice, so the oblique shear band the study describes can be seen without ParaView.
"""
import argparse
import sys
from pathlib import Path

import numpy as np


def last_snapshot(vtk_dir):
    vtk_dir = Path(vtk_dir)
    parts = sorted(vtk_dir.glob("particles_*.vtu"))
    bonds = sorted(vtk_dir.glob("bonds_*.vtu"))
    if not parts or not bonds:
        raise FileNotFoundError(f"no particles_*.vtu / bonds_*.vtu in {vtk_dir}")
    return parts[-1], bonds[-1]


def plot_fracture(vtk_dir, path, slab_m=None, n_colour=6):
    import meshio
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    pf, bf = last_snapshot(vtk_dir)
    p = meshio.read(pf)
    b = meshio.read(bf)
    x = p.points
    r = p.point_data["radius_m"]
    frag = p.point_data["fragment_id"].astype(int)
    slab = slab_m or 2.0 * float(np.median(r))
    sel = np.abs(x[:, 1]) < slab
    ids, counts = np.unique(frag[frag >= 0], return_counts=True)
    big = ids[np.argsort(-counts)][:n_colour]
    fig, ax = plt.subplots(figsize=(4.5, 8))
    grey = sel & ~np.isin(frag, big)
    ax.scatter(x[grey, 0] * 1e3, x[grey, 2] * 1e3, s=6, c="0.8", lw=0)
    for k, f in enumerate(big):
        m = sel & (frag == f)
        ax.scatter(x[m, 0] * 1e3, x[m, 2] * 1e3, s=8, lw=0, color=plt.cm.tab10(k),
                   label=f"fragment {k + 1}: {int(counts[ids == f][0])} spheres")
    lines = b.cells_dict["line"]
    broken = b.cell_data["broken"][0].astype(bool)
    mid = 0.5 * (b.points[lines[:, 0]] + b.points[lines[:, 1]])
    mb = broken & (np.abs(mid[:, 1]) < slab)
    ax.scatter(mid[mb, 0] * 1e3, mid[mb, 2] * 1e3, s=2, c="k", marker="x", lw=0.5,
               label=f"broken bonds in slice ({int(mb.sum())})")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z, loading axis (mm)")
    ax.set_title("Fracture: axial slice |y| < %.1f mm" % (slab * 1e3), fontsize=9)
    ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.fracture")
    ap.add_argument("vtk_dir")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    out = a.out or str(Path(a.vtk_dir).parent / "fracture.png")
    print(plot_fracture(a.vtk_dir, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
