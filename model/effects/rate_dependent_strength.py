"""Strain-rate dependent bond strength.

Root tissue is viscoelastic: it is stronger when loaded faster. The bonds' critical stresses
are scaled by 1 + C ln(v / v_ref), v the experiment's loading speed (the test machine's, not
the simulated platen speed, which is a numerical choice), v_ref = 0.1 mm/s, the speed of the
test the model was calibrated on (so at v_ref the model is unchanged).

Typical size: C = 0.03 per unit of ln v, i.e. 7 % stronger per decade of loading speed (wood
and dried plant tissue: 3-10 % per decade).
"""
import math

import numpy as np

from model.effects.base import Effect, Parameter

REFERENCE_SPEED_M_S = 1e-4
MIN_FACTOR = 0.2


def strength_factor(params, loading_speed_m_s):
    v = loading_speed_m_s if loading_speed_m_s else REFERENCE_SPEED_M_S
    return max(MIN_FACTOR, 1.0 + params["rate_sensitivity"] * math.log(v / REFERENCE_SPEED_M_S))


def factors(params, ctx):
    return np.full(len(ctx.normals), strength_factor(params, ctx.loading_speed_m_s))


EFFECT = Effect(
    name="rate_dependent_strength",
    description="Bond strength rising with the loading speed: 1 + C ln(v / 0.1 mm/s).",
    parameters=(Parameter("rate_sensitivity", "1/ln(speed)", 0.0, 0.15, 0.03, 0.0,
                          "C: relative strength gain per unit of ln(loading speed)"),),
    scenarios=("compression",),
    typical_note="C = 0.03 (7 % per decade of loading speed)",
    bond_strength_factors=factors,
    surrogate="strength_scale",
    strength_factor=strength_factor,
    extra=dict(reference_speed_m_s=REFERENCE_SPEED_M_S),
)
