"""The library of candidate physical effects, each its own module, all off by default.

Switched on through the root model file's ``effects`` table, never by editing code::

    "effects": {"fibre_anisotropy": {"across_fibre_weakening": 0.4}}

``EFFECTS`` maps each name to its :class:`~model.effects.base.Effect` (description,
parameters with ranges, typical size, where it acts). The scenarios call the combined
hooks below; an empty table leaves every result bit for bit what it was.
"""
import zlib

import numpy as np

from model.effects.base import BondContext, Effect, Parameter
from model.effects import (fibre_anisotropy, machine_compliance, no_load_power_loss,
                           rate_dependent_strength, weibull_bond_strength)
from model.validation import ParameterError

EFFECTS = {m.EFFECT.name: m.EFFECT for m in (
    weibull_bond_strength, rate_dependent_strength, fibre_anisotropy, machine_compliance,
    no_load_power_loss)}

#: the random stream of the bond-strength draws, apart from the packing's (same seed)
BOND_STREAM = 7919


def get_effect(name) -> Effect:
    if name not in EFFECTS:
        raise ParameterError(f"unknown effect {name!r}; allowed: {', '.join(EFFECTS)}")
    return EFFECTS[name]


def resolve(effects):
    """[(Effect, params)] of the effects switched on (checked: names, parameters, ranges)."""
    out = []
    for name, given in (effects or {}).items():
        eff = get_effect(name)
        if given is None:
            given = {}
        if not isinstance(given, dict):
            raise ParameterError(f"effects.{name} must be a table of parameters, got {given!r}")
        p = eff.resolve(given)
        if not eff.is_off(p):
            out.append((eff, p))
    return out


def bond_strength_factors(effects, normals, fibre_axis=(0.0, 0.0, 1.0), loading_speed_m_s=None,
                          seed=0):
    """Per-bond factors on the critical stresses: the product over the effects switched on
    (ones when none is)."""
    normals = np.asarray(normals, float).reshape(-1, 3)
    f = np.ones(len(normals))
    on = [(e, p) for e, p in resolve(effects) if e.bond_strength_factors is not None]
    for eff, p in on:  # each effect its own stream: the draws do not depend on the order
        ctx = BondContext(normals, np.asarray(fibre_axis, float), loading_speed_m_s,
                          np.random.default_rng([int(seed), BOND_STREAM,
                                                 zlib.crc32(eff.name.encode())]))
        f = f * eff.bond_strength_factors(p, ctx)
    return f


def transform_curve(effects, displacement_m, force_N):
    """What the test machine records of a simulated force-displacement curve."""
    d, f = np.asarray(displacement_m, float), np.asarray(force_N, float)
    for eff, p in resolve(effects):
        if eff.transform_curve is not None:
            d, f = eff.transform_curve(p, d, f)
    return d, f


def power_loss_W(effects, omega_rad_s):
    """Shaft power the mill draws beyond the work on the material (W)."""
    return float(sum(eff.power_loss_W(p, omega_rad_s) for eff, p in resolve(effects)
                     if eff.power_loss_W is not None))


def acts_in(effects, scenario):
    return [e.name for e, _ in resolve(effects) if scenario in e.scenarios]


__all__ = ["EFFECTS", "Effect", "Parameter", "BondContext", "get_effect", "resolve",
           "bond_strength_factors", "transform_curve", "power_loss_W", "acts_in"]
