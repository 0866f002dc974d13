"""Parameter sets as data files (JSON, SI units in the keys) with provenance.

``load_root_model(name_or_path)`` returns a checked ``RootModel``: the material table, the
bond parameters and the specimen settings. The default root model is the calibrated one when
``astragalus_root_calibrated.json`` exists (written by the calibration campaign), else the
base model.
"""
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from model.materials import MaterialTable
from model.validation import ParameterError, require_keys, check_range, positive

HERE = Path(__file__).resolve().parent
BASE = "astragalus_root_base"
CALIBRATED = "astragalus_root_calibrated"

BOND_KEYS = ("normal_stiffness_per_area_N_m3", "shear_stiffness_per_area_N_m3",
             "critical_normal_stress_Pa", "critical_shear_stress_Pa", "bond_radius_m")
SPECIMEN_KEYS = ("bulk_density_kg_m3", "particle_radius_m", "solid_fraction", "bond_gap_ratio")


@dataclass(frozen=True)
class RootModel:
    name: str
    materials: dict
    interactions: list
    bond: dict
    specimen: dict
    meta: dict = field(default_factory=dict)
    effects: dict = field(default_factory=dict)
    source_path: str = ""

    def material_table(self, restitution_mode="exact"):
        return MaterialTable.from_dict(dict(materials=self.materials,
                                            interactions=self.interactions), restitution_mode)

    def bond_parameters(self):
        from model.engine.simulation import BondParameters
        return BondParameters(**{k: float(self.bond[k]) for k in BOND_KEYS})

    def with_bond(self, **changes):
        """A copy with some bond parameters replaced (unknown keys are refused)."""
        bad = [k for k in changes if k not in BOND_KEYS]
        if bad:
            raise ParameterError(f"unknown bond parameter(s) {bad}; allowed: {list(BOND_KEYS)}")
        b = dict(self.bond)
        b.update({k: float(v) for k, v in changes.items()})
        return replace(self, bond=b)

    def with_materials(self, material, **changes):
        m = {k: dict(v) for k, v in self.materials.items()}
        if material not in m:
            raise ParameterError(f"unknown material {material!r}")
        m[material].update(changes)
        return replace(self, materials=m)

    def with_effects(self, **effects):
        """A copy with these effects set ({name: {parameter: value}}; None switches one off)."""
        from model.effects import resolve
        e = {k: dict(v) for k, v in self.effects.items()}
        for name, params in effects.items():
            if params is None:
                e.pop(name, None)
            else:
                e[name] = {k: float(v) for k, v in params.items()}
        resolve(e)
        return replace(self, effects=e)

    def to_dict(self):
        """A deep copy as plain data (changing it leaves the model untouched)."""
        import copy
        return copy.deepcopy(dict(meta=self.meta, materials=self.materials,
                                  interactions=self.interactions, bond=self.bond,
                                  specimen=self.specimen, effects=self.effects))


def _check(d, where):
    require_keys(where, d, ("materials", "interactions", "bond", "specimen"))
    require_keys(f"{where} [bond]", d["bond"], BOND_KEYS)
    require_keys(f"{where} [specimen]", d["specimen"], SPECIMEN_KEYS)
    unknown = [k for k in d["bond"] if k not in BOND_KEYS]
    if unknown:
        raise ParameterError(f"{where} [bond]: unknown key(s) {unknown}; allowed: {list(BOND_KEYS)}")
    s = d["specimen"]
    positive("specimen.particle_radius_m", s["particle_radius_m"], "m")
    check_range("specimen.solid_fraction", s["solid_fraction"], 0.3, 0.74)
    check_range("specimen.bond_gap_ratio", s["bond_gap_ratio"], 1.0, 2.0)
    positive("specimen.bulk_density_kg_m3", s["bulk_density_kg_m3"], "kg/m^3")
    mt = MaterialTable.from_dict(d)  # checks materials and interactions
    from model.effects import resolve
    if not isinstance(d.get("effects", {}), dict):
        raise ParameterError(f"{where} [effects]: must be a table {{effect name: {{parameter: value}}}}")
    resolve(d.get("effects", {}))  # names, parameters and ranges
    from model.engine.simulation import BondParameters
    BondParameters(**{k: float(d["bond"][k]) for k in BOND_KEYS}).check(
        float(s["particle_radius_m"]))
    return mt


def load_root_model(name_or_path=None):
    """Load a root model by name (file in model/parameters) or path; None = default."""
    if name_or_path is None:
        name_or_path = CALIBRATED if (HERE / f"{CALIBRATED}.json").exists() else BASE
    p = Path(name_or_path)
    if not p.suffix:
        p = HERE / f"{name_or_path}.json"
    if not p.exists():
        raise FileNotFoundError(f"parameter file {p} not found; available: "
                                f"{sorted(q.stem for q in HERE.glob('*.json'))}")
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ParameterError(f"{p}: not valid JSON ({e})") from None
    _check(d, str(p))
    return RootModel(name=d.get("meta", {}).get("name", p.stem), materials=d["materials"],
                     interactions=d["interactions"], bond=d["bond"], specimen=d["specimen"],
                     meta=d.get("meta", {}), effects=d.get("effects", {}), source_path=str(p))


def save_root_model(model: RootModel, path):
    d = model.to_dict()
    _check(d, str(path))
    Path(path).write_text(json.dumps(d, indent=2) + "\n")
