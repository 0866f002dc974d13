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


def transform(params, displacement_m, force_N):
    c = params["compliance_m_N"]
    return np.asarray(displacement_m) + c * np.maximum(np.asarray(force_N), 0.0), force_N


def transform_features(params, feats):
    """The compared features as the machine records them (exact for a straight loading
    branch): F_R unchanged, L + c F_R, stiffness and post-peak secant 1 / (1/k + c)."""
    c_mm_N = params["compliance_m_N"] * 1e3
    out = dict(feats)
    if "L_mm" in out and "F_R_N" in out:
        out["L_mm"] = feats["L_mm"] + c_mm_N * feats["F_R_N"]
    for k in ("initial_stiffness_N_mm", "post_peak_slope_N_mm"):
        if k in out and out[k] != 0:
            out[k] = 1.0 / (1.0 / feats[k] + c_mm_N)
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
