"""Virtual compression test with plots: ``python -m cosim.studies.compression --out DIR``.

Runs ``model.scenarios.uniaxial_compression`` (same options) and adds the PNG figures:
force-displacement curve with the three stages and the measured point, broken bonds
against displacement.
"""
import sys
from pathlib import Path

import numpy as np

MEASURED = dict(F_R_N=1451.8, L_mm=4.43)


def plot_curve(res, path, measured=MEASURED, title=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = res.curve
    d = c["displacement_m"] * 1e3
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(d, c["force_upper_N"], lw=1.5, label="upper platen")
    ax.plot(d, c["force_lower_N"], lw=0.8, alpha=0.7, label="lower platen")
    st = res.stages
    if "stage_I_end_mm" in st:
        ax.axvspan(0, st["stage_I_end_mm"], color="tab:green", alpha=0.08, label="I local damage")
        ax.axvspan(st["stage_I_end_mm"], st["stage_II_end_mm"], color="tab:orange", alpha=0.08,
                   label="II main failure")
        ax.axvspan(st["stage_II_end_mm"], d.max(), color="tab:red", alpha=0.06,
                   label="III post-peak decline")
    ax.plot([res.L_mm], [res.F_R_N], "o", color="k", label=f"peak {res.F_R_N:.0f} N at {res.L_mm:.2f} mm")
    if measured:
        ax.plot([measured["L_mm"]], [measured["F_R_N"]], "*", ms=12, color="tab:red",
                label=f"measured {measured['F_R_N']} N at {measured['L_mm']} mm")
    ax2 = ax.twinx()
    ax2.plot(d, c["broken_bonds"], color="gray", ls="--", lw=1)
    ax2.set_ylabel("broken bonds", color="gray")
    ax.set_xlabel("platen displacement from first contact (mm)")
    ax.set_ylabel("force (N)")
    ax.set_title(title or f"Uniaxial compression ({res.n_particles} spheres, {res.n_bonds} bonds)")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None):
    from model.scenarios import uniaxial_compression as uc
    argv = list(sys.argv[1:] if argv is None else argv)
    # reuse the model's command line, then plot
    import argparse
    ap = argparse.ArgumentParser(add_help=False)
    ap.add_argument("--out", required=True)
    known, _ = ap.parse_known_args(argv)
    captured = {}
    orig = uc.run_compression_test

    def run_and_keep(*a, **k):
        captured["res"] = orig(*a, **k)
        return captured["res"]

    uc.run_compression_test = run_and_keep
    try:
        rc = uc.main(argv)
    finally:
        uc.run_compression_test = orig
    if rc == 0:
        p = plot_curve(captured["res"], Path(known.out) / "force_displacement.png")
        print(f"plot: {p}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
