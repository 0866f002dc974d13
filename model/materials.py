"""Materials and material-pair interaction tables for the contact law.

A ``MaterialTable`` maps material names to indices and turns the per-material elastic
properties and per-pair restitution / friction values into the (M, M) arrays the kernels
read: E*, G*, damping coefficient, static and rolling friction.
"""
from dataclasses import dataclass, field

import numpy as np

from model.laws.hertz_mindlin import (damping_coefficient, effective_modulus,
                                      effective_shear_modulus)
from model.validation import ParameterError, check_range, positive


@dataclass(frozen=True)
class Material:
    name: str
    youngs_modulus_Pa: float
    poisson_ratio: float
    density_kg_m3: float

    def __post_init__(self):
        positive(f"{self.name}.youngs_modulus_Pa", self.youngs_modulus_Pa, "Pa")
        check_range(f"{self.name}.poisson_ratio", self.poisson_ratio, -1.0, 0.5,
                    lo_open=True, hi_open=True)
        positive(f"{self.name}.density_kg_m3", self.density_kg_m3, "kg/m^3")

    @property
    def shear_modulus_Pa(self):
        return self.youngs_modulus_Pa / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class Interaction:
    restitution: float
    static_friction: float
    rolling_friction: float

    def check(self, pair):
        check_range(f"{pair}.restitution", self.restitution, 0.0, 1.0, lo_open=True)
        check_range(f"{pair}.static_friction", self.static_friction, 0.0, 10.0)
        check_range(f"{pair}.rolling_friction", self.rolling_friction, 0.0, 10.0)


@dataclass
class MaterialTable:
    materials: list = field(default_factory=list)
    interactions: dict = field(default_factory=dict)
    restitution_mode: str = "exact"

    def add(self, material: Material):
        if any(m.name == material.name for m in self.materials):
            raise ParameterError(f"material {material.name!r} is defined twice")
        self.materials.append(material)
        return len(self.materials) - 1

    def set_interaction(self, a, b, restitution, static_friction, rolling_friction):
        it = Interaction(float(restitution), float(static_friction), float(rolling_friction))
        it.check(f"{a}-{b}")
        self.interactions[frozenset((a, b))] = it

    def index(self, name):
        for k, m in enumerate(self.materials):
            if m.name == name:
                return k
        raise ParameterError(f"unknown material {name!r}; defined: "
                             f"{', '.join(m.name for m in self.materials)}")

    def __getitem__(self, name):
        return self.materials[self.index(name)]

    def interaction(self, a, b):
        key = frozenset((a, b))
        if key not in self.interactions:
            raise ParameterError(f"no interaction defined for material pair {a}-{b}")
        return self.interactions[key]

    def tables(self):
        """(E*, G*, damping coefficient, friction, rolling friction), each (M, M)."""
        m = len(self.materials)
        E = np.zeros((m, m))
        G = np.zeros((m, m))
        C = np.zeros((m, m))
        MU = np.zeros((m, m))
        MUR = np.zeros((m, m))
        for a, ma in enumerate(self.materials):
            for b, mb in enumerate(self.materials):
                E[a, b] = effective_modulus(ma.youngs_modulus_Pa, ma.poisson_ratio,
                                            mb.youngs_modulus_Pa, mb.poisson_ratio)
                G[a, b] = effective_shear_modulus(ma.youngs_modulus_Pa, ma.poisson_ratio,
                                                  mb.youngs_modulus_Pa, mb.poisson_ratio)
                key = frozenset((ma.name, mb.name))
                if key in self.interactions:
                    it = self.interactions[key]
                    C[a, b] = damping_coefficient(it.restitution, self.restitution_mode)
                    MU[a, b] = it.static_friction
                    MUR[a, b] = it.rolling_friction
                # pairs without an interaction (e.g. wall-wall) never meet: zeros are fine
        return E, G, C, MU, MUR

    @classmethod
    def from_dict(cls, d, restitution_mode="exact"):
        """Build from {"materials": {name: {...}}, "interactions": [{"pair": [a, b], ...}]}."""
        t = cls(restitution_mode=restitution_mode)
        for name, props in d["materials"].items():
            try:
                t.add(Material(name, props["youngs_modulus_Pa"], props["poisson_ratio"],
                               props["density_kg_m3"]))
            except KeyError as e:
                raise ParameterError(f"material {name!r}: missing parameter {e.args[0]}") from None
        for it in d["interactions"]:
            a, b = it["pair"]
            t.set_interaction(a, b, it["restitution"], it["static_friction"],
                              it["rolling_friction"])
        return t
