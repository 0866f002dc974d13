"""Anisotropy along and across the root's fibres.

The root's fibres and vessels run along its axis; tissue bonded across them is weaker. A
bond at angle theta to the fibre axis has its critical stresses scaled by
1 - a sin^2(theta): bonds along the fibres keep the model's strength, bonds across them have
(1 - a) of it. Axial and radial compression load the two families differently, so the
effect shows as a ratio between the two directions that the isotropic model cannot change.

Typical size: a = 0.4 (across-fibre strength 60 % of the along-fibre one; wood: 5-20 %,
roots and tubers with a softer matrix: 40-80 %).
"""
import numpy as np

from model.effects.base import Effect, Parameter


def factors(params, ctx):
    a = params["across_fibre_weakening"]
    if a == 0 or len(ctx.normals) == 0:
        return np.ones(len(ctx.normals))
    cos = ctx.normals @ (ctx.fibre_axis / np.linalg.norm(ctx.fibre_axis))
    return 1.0 - a * (1.0 - cos ** 2)


EFFECT = Effect(
    name="fibre_anisotropy",
    description="Bonds across the fibres weaker than along them: 1 - a sin^2(angle to the "
                "root axis); axial and radial loading differ.",
    parameters=(Parameter("across_fibre_weakening", "", 0.0, 0.9, 0.4, 0.0,
                          "a: relative strength loss of a bond across the fibres"),),
    scenarios=("compression",),
    typical_note="a = 0.4 (across-fibre strength 60 % of along-fibre)",
    bond_strength_factors=factors,
)
