"""The fines law's strength scaling checked against the DEM itself.

    python -m cosim.studies.fines_strength_check [--strength-factor 1.25] [--seeds 0,1]
        [--until 0.15] [--element-radius 0.0015] [--out DIR]

A mill with a root model other than the one the fines law was fitted with scales the law to
its bonds (``model.scenarios.mill.fines.strength_scaled_law``: f_mat x e_fit / e, e the
elastic energy a bond holds at failure; for both bond strengths x S that is 1 / S^2). This
study makes the law's element-scale fit (``model.scenarios.mill.fines_calibration``: every
wall impact on a bonded element a trial, a breakage when one of its bonds fails within
0.1 ms) twice on the same packings at 2840 r/min: with the calibrated root and with its
bond strengths x S, both without the coarse-graining correction (the same for both, so the
ratio is the bonds' alone), and compares the fitted f_mat ratio with the predicted one.
Writes ``DIR/fines_strength_check.json``.
"""
import argparse
import json
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def _trials(args):
    seed, factor, until_s, element_radius_m = args
    from model.parameters import load_root_model
    from model.scenarios.mill import HammerMill, MillSettings
    from model.scenarios.mill.fines_calibration import impact_trials
    root = load_root_model()
    b = root.bond
    root = root.with_bond(critical_normal_stress_Pa=b["critical_normal_stress_Pa"] * factor,
                          critical_shear_stress_Pa=b["critical_shear_stress_Pa"] * factor)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mill = HammerMill(root, MillSettings(seed=seed, duration_s=until_s, rotor_speed_rpm=2840.0,
                                             element_radius_m=element_radius_m,
                                             screen_model="fragments", resolution_correction="none"))
    t = time.time()
    W, y = impact_trials(mill, until_s, 1e-4, log=lambda *a: None)
    return factor, seed, W, y, float(2 * mill.r_el), time.time() - t


def check(strength_factor=1.25, seeds=(0, 1), until_s=0.15, element_radius_m=1.5e-3, workers=2):
    from model.parameters import load_root_model
    from model.scenarios.mill.fines import bond_failure_energy
    from model.scenarios.mill.fines_calibration import _git_commit, fit_element_breakage
    from model.validation import check_range
    check_range("strength_factor", strength_factor, 0.2, 5.0)
    S = float(strength_factor)
    jobs = [(int(s), f, float(until_s), float(element_radius_m)) for f in (1.0, S) for s in seeds]
    t0 = time.time()
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            res = list(ex.map(_trials, jobs))
    else:
        res = [_trials(j) for j in jobs]
    fits = {}
    for f in (1.0, S):
        rr = [r for r in res if r[0] == f]
        fit = fit_element_breakage(np.concatenate([r[2] for r in rr]),
                                   np.concatenate([r[3] for r in rr]), rr[0][4])
        fits[f"{f:g}"] = dict(strength_factor=f, fit=fit, wall_s=[round(r[5], 1) for r in rr])
    b = load_root_model().bond
    bs = dict(b, critical_normal_stress_Pa=b["critical_normal_stress_Pa"] * S,
              critical_shear_stress_Pa=b["critical_shear_stress_Pa"] * S)
    fa, fb = fits["1"]["fit"], fits[f"{S:g}"]["fit"]
    return dict(
        what="fitted f_mat of the root with bond strengths x S over that of the calibrated root, "
             "against the law's scaling e_fit / e",
        strength_factor=S, seeds=[int(s) for s in seeds], until_s=until_s,
        element_radius_m=element_radius_m, rotor_speed_rpm=2840.0, resolution_correction="none",
        fitted_ratio=fb["f_mat_kg_J_m"] / fa["f_mat_kg_J_m"],
        relative_se_ratio=float(np.hypot(fa["relative_se_f_mat"], fb["relative_se_f_mat"])),
        predicted_ratio=bond_failure_energy(b) / bond_failure_energy(bs),
        fits=fits, commit=_git_commit(), wall_s=round(time.time() - t0, 1),
        command="python -m cosim.studies.fines_strength_check " + " ".join(sys.argv[1:]))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.fines_strength_check",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--strength-factor", type=float, default=1.25)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--until", type=float, default=0.15, help="simulated s per run")
    ap.add_argument("--element-radius", type=float, default=1.5e-3, help="m")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/fines_strength_check")
    a = ap.parse_args(argv)
    from model.validation import ParameterError
    try:
        r = check(a.strength_factor, [int(s) for s in a.seeds.split(",")], a.until,
                  a.element_radius, a.workers)
    except ParameterError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fines_strength_check.json").write_text(json.dumps(r, indent=1) + "\n")
    print(f"f_mat ratio (strengths x {r['strength_factor']:g}): fitted {r['fitted_ratio']:.3f} "
          f"(+- {100 * r['relative_se_ratio']:.1f} %), predicted {r['predicted_ratio']:.3f}")
    print(f"written: {out / 'fines_strength_check.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
