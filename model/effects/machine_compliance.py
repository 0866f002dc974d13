"""Compliance of the test machine's load train (frame, load cell, platens, seating).

A universal testing machine measures the crosshead travel, which includes the elastic
deflection of the machine itself: recorded displacement = specimen displacement + c F. The
peak load is unchanged; the displacement at the peak grows by c F_R and the initial
stiffness falls to 1 / (1/k + c). Every compression engineer corrects for it, or forgets to.

Typical size: c = 5e-7 m/N (0.7 mm at the study's 1452 N: a bench machine's frame and load
cell, 2e-8 - 1e-7 m/N, plus the seating of a root's uneven cut end faces on the platens).
"""
import numpy as np

from model.effects.base import Effect, Parameter

POST = 0.7   # the post-peak feature's end: 70 % of the peak (cosim.discrepancy.features)


def transform(params, displacement_m, force_N):
    """Recorded displacement: specimen's + c F, never decreasing: the crosshead moves on, so
    where the specimen unloads faster than the machine springs back (snap-back after a
    brittle peak) the machine records the force dropping at constant displacement."""
    c = params["compliance_m_N"]
    d = np.asarray(displacement_m) + c * np.maximum(np.asarray(force_N), 0.0)
    return np.maximum.accumulate(d), force_N


def transform_features(params, feats):
    """The compared features as the machine records them: F_R unchanged, L + c F_R and the
    initial stiffness 1 / (1/k + c), exact for a straight loading branch; the post-peak
    secant 1 / (1/s + c) while the machine follows the drop (approximate after a snap-back)."""
    c_mm_N = params["compliance_m_N"] * 1e3
    out = dict(feats)
    if "L_mm" in out and "F_R_N" in out:
        out["L_mm"] = feats["L_mm"] + c_mm_N * feats["F_R_N"]
    k = "initial_stiffness_N_mm"
    if k in out and out[k] != 0:
        out[k] = 1.0 / (1.0 / feats[k] + c_mm_N)
    k = "post_peak_slope_N_mm"
    if k in out and out[k] < 0 and "F_R_N" in out:
        # secant over the drop to 70 % of the peak: dd + c dF, dF = -0.3 F_R; a snap-back
        # (dd + c dF <= 0) is recorded as a drop at the peak's displacement, whose secant the
        # feature takes to the first sample beyond it: bounded here by 1 % of L
        dF = -(1.0 - POST) * feats["F_R_N"]
        dd = dF / feats[k] + c_mm_N * dF
        out[k] = dF / max(dd, 0.01 * out.get("L_mm", 1.0))
    return out


EFFECT = Effect(
    name="machine_compliance",
    description="Test-machine compliance: recorded displacement = specimen's + c F.",
    parameters=(Parameter("compliance_m_N", "m/N", 0.0, 3e-6, 5e-7, 0.0,
                          "c: machine deflection per newton of load"),),
    scenarios=("compression",),
    typical_note="c = 5e-7 m/N (0.7 mm at 1452 N)",
    transform_curve=transform,
    surrogate="features",
    transform_features=transform_features,
)
