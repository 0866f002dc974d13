"""What every candidate effect is: a named mechanism with parameters, ranges and a typical size.

An effect is off unless the root model file switches it on::

    "effects": {"weibull_bond_strength": {"strength_cv": 0.25}}

Parameters not given take their ``off`` value (the value at which the effect does nothing),
so an effect with all parameters at ``off`` is the base model: the effects are nested
extensions of it, which is what the discrepancy workflow's likelihood-ratio test needs.

An effect acts through one or more hooks, each optional:

* ``bond_strength_factors(params, ctx)``: per-bond factors on both critical stresses
  (``ctx``: :class:`BondContext`), applied when a specimen is bonded;
* ``transform_curve(params, displacement_m, force_N)``: what the test machine records;
* ``power_loss_W(params, omega_rad_s)``: mill shaft power not spent on the material.

``surrogate`` says how the discrepancy workflow predicts the effect between full runs:
``"dem"`` (from DEM runs at 1 and 2 x the typical size), ``"strength_scale"`` (a uniform
strength factor per condition, ``strength_factor(params, loading_speed_m_s)``: exact through
the strength response), ``"features"`` (``transform_features(params, features)``: exact on
the compared features) or ``"power"`` (additive, ``power_loss_W``).
"""
from dataclasses import dataclass, field

import numpy as np

from model.validation import ParameterError, check_range


@dataclass(frozen=True)
class Parameter:
    name: str
    unit: str
    lo: float
    hi: float
    typical: float
    off: float
    description: str

    def check(self, effect, value):
        return check_range(f"effects.{effect}.{self.name}", float(value), self.lo, self.hi,
                           unit=self.unit)


@dataclass(frozen=True)
class BondContext:
    """What a bond-strength effect may read: bond directions (unit vectors, one row per
    bond), the root's fibre axis in the specimen frame, the experiment's loading speed and a
    seeded random generator (the packing seed fixes it)."""
    normals: np.ndarray
    fibre_axis: np.ndarray
    loading_speed_m_s: float
    rng: np.random.Generator


@dataclass(frozen=True)
class Effect:
    name: str
    description: str
    parameters: tuple
    scenarios: tuple                  # where it acts: "compression", "mill"
    typical_note: str = ""
    bond_strength_factors: object = None
    transform_curve: object = None
    power_loss_W: object = None
    surrogate: str = "dem"
    strength_factor: object = None
    transform_features: object = None
    extra: dict = field(default_factory=dict)

    def parameter(self, name):
        for p in self.parameters:
            if p.name == name:
                return p
        raise ParameterError(f"effect {self.name!r} has no parameter {name!r}; "
                             f"allowed: {[p.name for p in self.parameters]}")

    def resolve(self, given):
        """All parameters, checked: the given ones, the rest at their ``off`` value."""
        given = dict(given or {})
        out = {}
        for p in self.parameters:
            out[p.name] = p.check(self.name, given.pop(p.name, p.off))
        if given:
            raise ParameterError(f"effect {self.name!r}: unknown parameter(s) {sorted(given)}; "
                                 f"allowed: {[p.name for p in self.parameters]}")
        return out

    def typical(self, strength=1.0):
        """The parameters at ``strength`` x their documented typical size (0: off)."""
        out = {}
        for p in self.parameters:
            v = p.off + strength * (p.typical - p.off)
            out[p.name] = float(min(max(v, p.lo), p.hi))
        return out

    def is_off(self, params):
        return all(abs(params[p.name] - p.off) <= 1e-15 * max(1.0, abs(p.off))
                   for p in self.parameters)
