"""`make run`: the project's main job on embedded defaults.

1. A virtual uniaxial compression test of the 14 x 37.5 mm root segment at the paper's
   resolution with the default root model (the calibrated one once the campaign has
   written it), compared with the measured F_R = 1451.8 N, L = 4.43 mm.
2. If the hammer-mill scenario is available, a short batch mill run with that root.

Everything lands under --out (default runs/main): CSV, JSON, PNG, VTK.
"""
import argparse
import json
import sys
import time
from pathlib import Path

from cosim.studies.compression import MEASURED, plot_curve


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.main_job")
    ap.add_argument("--out", default="runs/main")
    ap.add_argument("--skip-mill", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from model.parameters import load_root_model
    from model.scenarios.uniaxial_compression import run_compression_test, CompressionSettings
    root = load_root_model()
    print(f"root model: {root.name} ({root.source_path})")
    print("1/2 virtual compression test (14 x 37.5 mm, r = 0.5 mm) ...")
    t = time.time()
    res = run_compression_test(root, CompressionSettings(progress=True, vtk_every_m=0.5e-3),
                               out / "compression")
    plot_curve(res, out / "compression" / "force_displacement.png")
    eF = (res.F_R_N - MEASURED["F_R_N"]) / MEASURED["F_R_N"]
    eL = (res.L_mm - MEASURED["L_mm"]) / MEASURED["L_mm"]
    print(f"   F_R = {res.F_R_N:.1f} N (measured {MEASURED['F_R_N']}, error {eF:+.2%})")
    print(f"   L   = {res.L_mm:.3f} mm (measured {MEASURED['L_mm']}, error {eL:+.2%})")
    print(f"   {res.n_particles} spheres, {res.n_bonds} bonds, {res.broken_bonds} broken, "
          f"{time.time() - t:.0f} s; curve, plot and VTK in {out / 'compression'}")
    ver = (root.meta or {}).get("calibration", {}).get("verification")
    if ver:  # one packing (seed 0) against the calibration's mean over several packings
        print(f"   (one packing; the calibration's verification over "
              f"{len(root.meta['calibration']['verification_seeds'])} packings: F_R = "
              f"{ver['F_R']['mean']:.1f} +- {ver['F_R']['sd']:.1f} N, L = {ver['L']['mean']:.3f} "
              f"+- {ver['L']['sd']:.3f} mm)")
    summary = dict(root_model=root.name, compression=dict(F_R_N=res.F_R_N, L_mm=res.L_mm,
                                                          error_F_R=eF, error_L=eL))
    if not a.skip_mill:
        from cosim.studies import mill_sweep
        print("2/2 hammer mill: short batch run at 2840 r/min with the same root ...")
        t = time.time()
        m = mill_sweep.run(root, out / "mill")
        f = m["final"]
        print(f"   t = {f['time_s']:.3f} s: eta = {f['eta']:.4f}, shaft power = {f['power_W']:.1f} W, "
              f"intact bonds {f['intact_bond_fraction']:.1%}; real-time factor "
              f"{m['real_time_factor']:.0f} ({time.time() - t:.0f} s); outputs in {out / 'mill'}")
        summary["mill"] = m
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    print(f"summary: {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
