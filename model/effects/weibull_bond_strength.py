"""Weibull heterogeneity of the bond strengths.

Dried root tissue is not uniform: vessels, fibre bundles, cracks from drying. Each bond's
critical stresses are the model's values times a factor drawn from a Weibull distribution of
mean 1 and coefficient of variation ``strength_cv`` (the distribution's modulus m follows
from it: cv 0.25 <-> m = 4.5). The mean bond is unchanged; the weakest bonds fail first, so
larger specimens (more weak links) are weaker (a size effect) and replicates scatter more.

Typical size: cv 0.25 (m about 4.5). Weibull moduli of plant fibres and wood in tension are
3-8 (e.g. flax and hemp fibres m = 3-6), of brittle foods 3-10.
"""
import math

import numpy as np
from scipy.optimize import brentq
from scipy.special import gamma

from model.effects.base import Effect, Parameter


def weibull_modulus(cv):
    """The Weibull modulus m whose distribution has coefficient of variation ``cv``."""
    if cv <= 0:
        return math.inf
    f = lambda m: math.sqrt(gamma(1 + 2 / m) / gamma(1 + 1 / m) ** 2 - 1) - cv
    return brentq(f, 0.3, 2000.0)


def factors(params, ctx):
    cv = params["strength_cv"]
    n = len(ctx.normals)
    if cv <= 0 or n == 0:
        return np.ones(n)
    m = weibull_modulus(cv)
    scale = 1.0 / gamma(1 + 1 / m)                    # mean 1
    u = ctx.rng.random(n)
    return scale * (-np.log1p(-u)) ** (1.0 / m)


EFFECT = Effect(
    name="weibull_bond_strength",
    description="Weibull scatter of the bond strengths at unchanged mean: weakest links, a "
                "size effect (larger specimens weaker) and more scatter between replicates.",
    parameters=(Parameter("strength_cv", "", 0.0, 0.6, 0.25, 0.0,
                          "coefficient of variation of the bond strengths (Weibull, mean 1)"),),
    scenarios=("compression",),
    typical_note="cv 0.25 (Weibull modulus about 4.5; plant fibres and wood: m = 3-8)",
    bond_strength_factors=factors,
)
