"""FMI 2.0 co-simulation slave of the astramill hammer mill (pythonfmu).

This module is the FMU's slave script: it only translates between FMI variables and the
mill's own run-time API (``model.scenarios.mill.HammerMill``: ``set_inputs``,
``step_to``, ``get_state`` / ``from_state``). ``python -m fmu.build`` (``make fmu``) packs it
with the ``model`` package into ``build/AstragalusHammerMill.fmu``.

Inside an importer
- The FMU's ``resources/model`` is copied once into a per-user folder named by its content
  hash (``$ASTRAMILL_FMU_CACHE`` or ``$XDG_CACHE_HOME/astramill/fmu`` or
  ``~/.cache/astramill/fmu``, then ``<hash>/model``) and imported from there, so numba's
  compiled kernels, the segment packings and the coarse-graining corrections are cached
  under a path that stays the same from one extraction of the FMU to the next: the compile
  cost is paid once per machine and FMU version.
- The importer's Python needs the project's pinned requirements (numpy, numba, scipy;
  ``pip install -r requirements.txt``).
- Errors never raise into pythonfmu (an exception there is fmi2Fatal, and libcosim aborts
  its process on a fatal status during initialisation). Bad parameters, an unreadable root
  model file or a failed build are logged (status Error, naming the variable, the value and
  the allowed range) at exitInitializationMode, which returns OK, and every doStep then
  returns fmi2Discard with the same message. A bad input (outside its range) makes that
  doStep return fmi2Discard without stepping; a diverging DEM returns fmi2Discard with its
  reason, the outputs keep their last good values (never NaN) and the mill keeps its last
  good state.

Co-simulation semantics
- Any communication step size: the DEM sub-steps with its own stable time step and stops at
  the DEM step nearest to the requested time (at most dt/2 off, about 0.57 us at the default
  share; the target is absolute, so the offset never accumulates; ``dem_time_s`` shows the
  DEM's clock; the DEM's dt is logged at exitInitializationMode).
  Means over a step (power, torque, powder flow) are over the DEM time actually run. A step
  shorter than half a DEM step runs nothing and keeps the previous outputs.
- Inputs are sampled at the start of each doStep and held over it: a rotor speed change is
  applied from the start of the next step.
- canGetAndSetFMUstate and canSerializeFMUstate: the state is the whole mill (particles,
  bonds with their history, contact history, walls, feed queue and credit, ledgers), the
  variables' values and the FMU's clock, pickled. A serialized state holds Python pickles:
  load only states you made.
"""
import hashlib
import json
import math
import os
import shutil
import sys
import time
import traceback
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

BUNDLE_MANIFEST = "astramill_bundle.json"
STATE_FORMAT = "astramill-mill-fmu-state/1"
_RPM = 2 * math.pi / 60

# ---------------------------------------------------------------------- units (UnitDefinitions)
# name: (base-unit exponents, factor): value in SI = factor * value in this unit
UNITS = {
    "rpm": (dict(rad=1, s=-1), _RPM),
    "kg/s": (dict(kg=1, s=-1), 1.0),
    "kg": (dict(kg=1), 1.0),
    "W": (dict(kg=1, m=2, s=-3), 1.0),
    "N.m": (dict(kg=1, m=2, s=-2), 1.0),
    "J": (dict(kg=1, m=2, s=-2), 1.0),
    "kWh/t": (dict(m=2, s=-2), 3600.0),
    "m": (dict(m=1), 1.0),
    "deg": (dict(rad=1), math.pi / 180),
    "s": (dict(s=1), 1.0),
    "1": ({}, 1.0),
}

# ---------------------------------------------------------------------- variables
# (name, type, causality, unit, min, max, start (None: from the geometry file), description)
# The design parameters' defaults are read from the bundled geometry file at instantiation.
INPUTS = [
    ("rotor_speed_rpm", "Real", "input", "rpm", 0.0, 20000.0, 2840.0,
     "rotor speed; applied from the start of the next communication step; at most the "
     "parameter max_rotor_speed_rpm"),
    ("feed_rate_kg_s", "Real", "input", "kg/s", 0.0, 1.0, 0.0,
     "feed rate of root segments (5.26 g each) into the chute; 0: no new material. A segment "
     "is released once the integral of the feed rate owes half of it and the inlet is clear"),
]
OUTPUTS = [
    ("breakage_rate", "Real", "1", 0.0, 1.0,
     "the study's breakage rate eta over the mass fed so far (0 before any feed): with "
     "screen_model 'fines' (default), the mass through the 0.5 mm screen (sub-grid fines "
     "law); with 'fragments', fragments of at most one element (README)"),
    ("breakage_rate_fragments", "Real", "1", 0.0, 1.0,
     "fragment-based measure, either screen model: fragments of at most one element (or passed "
     "whole) over the batch's mass"),
    ("shaft_power_W", "Real", "W", None, None,
     "net shaft power (torque x angular speed), mean over the last communication step"),
    ("shaft_torque_Nm", "Real", "N.m", None, None,
     "shaft torque, mean over the last communication step"),
    ("powder_flow_kg_s", "Real", "kg/s", 0.0, None,
     "powder mass flow through the screen, mean over the last communication step"),
    ("discharged_mass_kg", "Real", "kg", 0.0, None, "powder mass passed through the screen so far"),
    ("powder_mass_kg", "Real", "kg", 0.0, None,
     "powder mass so far (passed through the screen and still in the chamber)"),
    ("chamber_mass_kg", "Real", "kg", 0.0, None, "mass held in the mill (chamber and chute)"),
    ("fed_mass_kg", "Real", "kg", 0.0, None, "mass fed so far"),
    ("specific_energy_kWh_t", "Real", "kWh/t", 0.0, None,
     "shaft energy so far per tonne of powder (0 before any powder)"),
    ("energy_J", "Real", "J", None, None, "shaft energy so far"),
    ("intact_bond_fraction", "Real", "1", 0.0, 1.0,
     "intact share of the bonds of the material fed so far (1 before any feed)"),
    ("dem_time_s", "Real", "s", 0.0, None,
     "the DEM's clock since the start (within half a DEM step of the FMU's time)"),
    ("stage", "Integer", "", 0, 3,
     "the study's comminution stage: 1 intact cluster, 2 dispersion, 3 fine fragments (0 before "
     "any feed); never goes back"),
    ("fed_segments", "Integer", "", 0, 200, "root segments fed so far"),
]
PARAMETERS = [
    ("root_model_file", "String", "", None, None, "",
     "root model JSON (bonded-particle parameters); empty: the calibrated Astragalus root model "
     "bundled with the FMU"),
    ("hammer_count", "Integer", "", 1, 64, ("rotor", "hammer_count"), "number of hammers"),
    ("hammer_length_m", "Real", "m", 0.005, 0.5, ("rotor", "hammer_length_m"),
     "radial hammer length (the hub radius follows: tip radius - hammer length)"),
    ("tip_clearance_m", "Real", "m", 0.0, 0.05, ("rotor", "tip_clearance_m"),
     "gap between the hammer tips and the toothed ring's tooth tips"),
    ("chamber_width_m", "Real", "m", 0.04, 0.5, ("chamber", "width_m"),
     "axial width of the grinding chamber (the segments, 37.5 mm long, lie along the shaft)"),
    ("screen_span_deg", "Real", "deg", 10.0, 180.0, ("screen", "span_deg"),
     "angular span of the screen arc at the bottom of the chamber"),
    ("element_radius_m", "Real", "m", 0.75e-3, 4e-3, 1.5e-3,
     "DEM element radius (coarse graining of the root model, with its compression-test "
     "correction; a radius without a stored correction runs that check first: minutes)"),
    ("packing_seed", "Integer", "", 0, 2 ** 31 - 1, 0,
     "seed of the segments' packings, orientations and flips"),
    ("threads", "Integer", "", 0, 256, 0, "DEM threads (0: the engine's choice)"),
    ("max_rotor_speed_rpm", "Real", "rpm", 100.0, 15000.0, 4000.0,
     "highest rotor speed the run may be given: the DEM time step is sized for it"),
    ("segment_pool", "Integer", "", 1, 200, 10,
     "root segments available to the feed (the most the run can feed; the feed stops when "
     "they are used up, logged)"),
    ("time_step_fraction", "Real", "1", 0.01, 0.5, 0.375,
     "DEM time step as a share of the bonds' Verlet stability limit 2/omega (default 0.375, "
     "2.5x fewer steps than 0.15; against 0.15 over 0.2 s: breakage rate within 0.3 standard "
     "errors, power within 4 %, +3.6 % at 3500 r/min; README 'speed, eighth round')"),
    ("screen_model", "String", "", None, None, "fines",
     "what passes the screen: 'fines' (default: only material finer than the aperture, by "
     "the sub-grid fines law of model/parameters/fines_law.json; breakage_rate is the mass "
     "through the screen over the mass fed) or 'fragments' (fragments of at most one "
     "element pass whole; the measure before session 18)"),
    ("fines_law_file", "String", "", None, None, "",
     "fines law JSON for screen_model 'fines' (model.laws.fines: f_mat, xW_min, progeny "
     "exponent, class ratio; one law for every element size, or entries per element radius); "
     "empty: the law bundled with the FMU, fitted per element radius from the calibrated root "
     "model (model/parameters/fines_law.json)"),
    ("fidelity", "String", "", None, None, "dem",
     "'dem' (the bonded-particle DEM) or 'reduced' (the batch grinding equation with the DEM's "
     "breakage kinetics, model/parameters/mill_reduced.json: the same inputs and outputs, "
     "breakage_rate = mass through the screen / fed, milliseconds per second of milling; "
     "default design only, at the element size it was calibrated at (element_radius_m left "
     "at its default, or set to that size); breakage_rate_fragments, intact_bond_fraction "
     "and stage are not modelled: NaN->0, 1, 0)"),
    ("rotational_inertia_scale", "Real", "1", 0.0, 100.0, 1.0,
     "factor on the elements' moments of inertia (rotational inertia scaling, lifts the "
     "rotational time-step limit); 0: automatic, rotation limits the step no more than "
     "translation; 1: none; otherwise at least 1"),
]
GEOMETRY_KEYS = {"hammer_count": "rotor.hammer_count", "hammer_length_m": "rotor.hammer_length_m",
                 "tip_clearance_m": "rotor.tip_clearance_m", "chamber_width_m": "chamber.width_m",
                 "screen_span_deg": "screen.span_deg"}
PYTYPE = {"Real": float, "Integer": int, "String": str}


def cache_base():
    env = os.environ.get("ASTRAMILL_FMU_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "astramill" / "fmu"


def install_bundle(resources):
    """Copy the FMU's ``model`` package to the per-user cache (once per content hash) and
    put it first on sys.path; returns (folder, manifest)."""
    res = Path(resources)
    manifest = json.loads((res / BUNDLE_MANIFEST).read_text())
    dest = cache_base() / manifest["bundle_sha256"][:16]
    if not (dest / ".complete").exists():
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.parent / f".{dest.name}.{os.getpid()}.{time.time_ns()}.tmp"
        shutil.copytree(res / "model", tmp / "model")
        (tmp / BUNDLE_MANIFEST).write_text(json.dumps(manifest, indent=2))
        (tmp / ".complete").write_text("")
        try:
            os.rename(tmp, dest)
        except OSError:  # another process installed it first
            shutil.rmtree(tmp, ignore_errors=True)
            if not (dest / ".complete").exists():
                raise
    if str(dest) not in sys.path:
        sys.path.insert(0, str(dest))
    # numba's cache of this package: its own folder, whatever the importer's environment says
    # (an inherited NUMBA_CACHE_DIR / ASTRAMILL_NUMBA_CACHE_BASE of the repository's package,
    # e.g. from a test process that imported it, let processes abort at exit with a corrupted
    # heap in about a third of the runs: measured, cause not found)
    if "model" not in sys.modules:
        os.environ["ASTRAMILL_NUMBA_CACHE_BASE"] = str(dest / ".numba_cache")
        os.environ.pop("NUMBA_CACHE_DIR", None)
    return dest, manifest


def import_model(dest):
    """Import the bundled package (or check that the ``model`` already loaded is the same)."""
    loaded = sys.modules.get("model")
    if loaded is not None:
        where = Path(getattr(loaded, "__file__", "") or "").resolve().parent.parent
        if where != Path(dest).resolve():
            sc = where / "model" / "scenarios"
            # the astramill package: its mill (a package since the mill got its own folder;
            # a module before)
            if not ((sc / "mill" / "population_balance.py").exists()
                    or (sc / "mill" / "__init__.py").exists() or (sc / "hammer_mill.py").exists()):
                raise ImportError(
                    f"another package named 'model' is already loaded in this process (from "
                    f"{where}); the astramill FMU needs that name: load the FMU in a fresh process")
            return f"the astramill 'model' package already loaded in this process ({where}) is used"
    import model  # noqa: F401
    return None


class AstragalusHammerMill(Fmi2Slave):
    author = "astramill"
    description = ("Hammer mill for dried Astragalus root (bonded-particle DEM, calibrated root "
                   "model): inputs rotor speed and feed rate, outputs breakage rate, shaft power "
                   "and the mill's mass and energy ledgers")
    license = "MIT"
    version = "1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mill = None
        self.problems = []
        self.t_start = 0.0
        self.t_fmu = 0.0   # FMU time since start reached by the last doStep
        self._warned_pool = False
        self.timing = dict(do_steps=0, do_step_s=0.0, mill_s=0.0)  # logged at terminate
        geometry = {}
        try:  # defaults of the design parameters: the bundled geometry file (plain JSON)
            p = Path(self.resources or ".") / "model" / "parameters" / "hammer_mill_geometry.json"
            geometry = json.loads(p.read_text())
        except (OSError, ValueError):
            pass
        self.specs = {}
        for name, typ, caus, unit, lo, hi, start, desc in INPUTS:
            self._add(name, typ, Fmi2Causality.input, Fmi2Variability.continuous, unit, lo, hi,
                      start, desc)
        for name, typ, unit, lo, hi, desc in OUTPUTS:
            var = Fmi2Variability.continuous if typ == "Real" else Fmi2Variability.discrete
            self._add(name, typ, Fmi2Causality.output, var, unit, lo, hi,
                      0.0 if typ == "Real" else 0, desc)
        for name, typ, unit, lo, hi, start, desc in PARAMETERS:
            if isinstance(start, tuple):
                start = geometry.get(start[0], {}).get(start[1], lo)
            self._add(name, typ, Fmi2Causality.parameter, Fmi2Variability.fixed, unit, lo, hi,
                      start, desc)
        setattr(self, "intact_bond_fraction", 1.0)

    def _add(self, name, typ, causality, variability, unit, lo, hi, start, desc):
        conv = PYTYPE[typ]
        setattr(self, name, conv(start))
        self.specs[name] = dict(type=typ, causality=causality.name, unit=unit, min=lo, max=hi,
                                description=desc)
        cls = {"Real": Real, "Integer": Integer, "String": String}[typ]
        kw = dict(causality=causality, variability=variability, description=desc)
        if causality == Fmi2Causality.output:
            kw["initial"] = Fmi2Initial.calculated
            self.register_variable(cls(name, **kw, getter=lambda n=name: getattr(self, n)))
        else:
            self.register_variable(cls(name, **kw, getter=lambda n=name: getattr(self, n),
                                       setter=lambda v, n=name, c=conv: self._set(n, v, c)))

    def _set(self, name, value, conv):
        # never raise here (an exception is fmi2Fatal): keep the value, check it later
        try:
            setattr(self, name, conv(value))
        except (TypeError, ValueError):
            setattr(self, name, value)

    # .................................................................. model description
    def to_xml(self, model_options=None):
        from xml.etree.ElementTree import Element, SubElement
        root = super().to_xml(model_options or {})
        # units, ranges (FMI 2.0 puts UnitDefinitions right after CoSimulation)
        used = sorted({s["unit"] for s in self.specs.values() if s["unit"]})
        units = Element("UnitDefinitions")
        for u in used:
            exps, factor = UNITS[u]
            el = SubElement(units, "Unit", name=u)
            attrs = {k: str(v) for k, v in exps.items()}
            if factor != 1.0:
                attrs["factor"] = repr(factor)
            SubElement(el, "BaseUnit", attrs)
        kids = list(root)
        pos = next(i for i, c in enumerate(kids) if c.tag == "CoSimulation") + 1
        root.insert(pos, units)
        index = {}
        for i, sv in enumerate(root.find("ModelVariables")):
            name = sv.get("name")
            index[name] = i + 1
            s = self.specs[name]
            typ = sv[0]
            if s["type"] == "Real" and s["unit"]:
                typ.set("unit", s["unit"])
            if s["type"] in ("Real", "Integer"):
                for key in ("min", "max"):
                    if s[key] is not None:
                        typ.set(key, repr(float(s[key])) if s["type"] == "Real" else str(int(s[key])))
        # ModelStructure: outputs (no direct feedthrough from the inputs: a co-simulation step
        # reads the inputs at its start) and the initial unknowns (the outputs, calculated at
        # initialisation from the parameters)
        old = root.find("ModelStructure")
        root.remove(old)
        ms = SubElement(root, "ModelStructure")
        outs = SubElement(ms, "Outputs")
        init = SubElement(ms, "InitialUnknowns")
        for name, *_ in OUTPUTS:
            SubElement(outs, "Unknown", index=str(index[name]), dependencies="")
            SubElement(init, "Unknown", index=str(index[name]))
        return root

    # .................................................................. FMI calls
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.t_start = float(start_time or 0.0)

    def _fail(self, msg):
        self.problems.append(msg)
        self.log(msg, Fmi2Status.error)

    def _check_parameters(self):
        bad = []
        for name, typ, unit, lo, hi, start, desc in PARAMETERS:
            v = getattr(self, name)
            if typ == "String":
                if not isinstance(v, str):
                    bad.append(f"parameter {name} = {v!r} is not a string")
                elif name == "screen_model" and v not in ("fragments", "fines"):
                    bad.append(f"parameter screen_model = {v!r}; allowed: 'fragments', 'fines'")
                elif name == "fidelity" and v not in ("dem", "reduced"):
                    bad.append(f"parameter fidelity = {v!r}; allowed: 'dem', 'reduced'")
                elif name == "fines_law_file" and v and not os.path.isfile(v):
                    bad.append(f"parameter fines_law_file = {v!r}: no such file (empty: the "
                               f"bundled law)")
                continue
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if ok and typ == "Integer":
                ok = float(v).is_integer()
            u = f" {unit}" if unit else ""
            if not ok or not lo <= v <= hi:
                bad.append(f"parameter {name} = {v!r}{u} is outside the allowed range "
                           f"[{lo:g}, {hi:g}]{u}")
        return bad

    def exit_initialization_mode(self):
        try:
            bad = self._check_parameters()
            if bad:
                for b in bad:
                    self._fail(b)
                return
            dest, manifest = install_bundle(self.resources)
            note = import_model(dest)
            if note:
                self.log(note, Fmi2Status.warning)
            self.mill = self._build()
            self._read(self.mill.observe())
            self.t_fmu = 0.0
            what = (self.mill.describe() if hasattr(self.mill, "describe") else
                    f"{self.mill.sim.n_particles} elements in the pool, dt = {self.mill.dt:.3e} s")
            self.log(f"hammer mill ready: {what}, model package {dest}", Fmi2Status.ok)
        except Exception as e:  # never into pythonfmu: logged, every doStep discards
            self._fail(self._describe(e, "initialisation"))

    @staticmethod
    def _describe(e, when):
        try:
            from model.validation import ParameterError
        except ImportError:
            ParameterError = ValueError
        if isinstance(e, (ParameterError, FileNotFoundError)):
            return f"{when}: {e}"
        if isinstance(e, ImportError):
            return (f"{when}: {e}; the importer's Python needs the astramill requirements "
                    f"(pip install -r requirements.txt)")
        return f"{when}: {type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}"

    def _build(self):
        return build_mill({name: getattr(self, name) for name, *_ in PARAMETERS},
                          log=lambda msg: self.log(str(msg), Fmi2Status.ok))

    def do_step(self, current_time, step_size):
        self._t_call = time.perf_counter()
        if self.problems:
            self.log(f"doStep at t = {current_time:g} s refused: " + "; ".join(self.problems),
                     Fmi2Status.discard)
            return False
        if self.mill is None:
            self.log("doStep before exitInitializationMode", Fmi2Status.discard)
            return False
        from model.engine.simulation import SimulationUnstable
        from model.validation import ParameterError
        mill = self.mill
        t0 = current_time - self.t_start
        tol = max(0.5 * mill.dt, 1e-9 * max(1.0, abs(t0)))
        if abs(t0 - self.t_fmu) > tol:
            self.log(f"doStep at t = {current_time:.9g} s, but the FMU is at t = "
                     f"{self.t_fmu + self.t_start:.9g} s (restore a state with setFMUstate to "
                     f"go back)", Fmi2Status.discard)
            return False
        try:
            mill.set_inputs(rotor_speed_rpm=self.rotor_speed_rpm, feed_rate_kg_s=self.feed_rate_kg_s)
        except ParameterError as e:
            self.log(f"input {e} (at t = {current_time:g} s; the step was not taken)",
                     Fmi2Status.discard)
            return False
        target = t0 + step_size
        w0 = time.perf_counter()
        try:
            row = mill.step_to(target)
        except SimulationUnstable as e:
            self.log(f"the DEM diverged in the step from t = {current_time:g} s: {e}; outputs "
                     f"keep their last good values", Fmi2Status.discard)
            return False
        except Exception as e:
            self.log(self._describe(e, f"doStep at t = {current_time:g} s"), Fmi2Status.discard)
            return False
        w1 = time.perf_counter()
        self._read(row)
        self.t_fmu = target
        self.timing["do_steps"] += 1
        self.timing["mill_s"] += w1 - w0
        self.timing["do_step_s"] += time.perf_counter() - self._t_call
        if mill.pool_exhausted_s is not None and not self._warned_pool:
            self._warned_pool = True
            self.log(f"all {int(self.segment_pool)} segments of the pool (parameter segment_pool) "
                     f"were fed by t = {mill.pool_exhausted_s:.4f} s: no more feed",
                     Fmi2Status.warning)
        return True

    def terminate(self):
        t = self.timing
        self.log(f"timing: {t['do_steps']} doSteps, {t['do_step_s']:.6f} s in do_step, "
                 f"{t['mill_s']:.6f} s of it in the mill's step_to", Fmi2Status.ok)

    def _read(self, row):
        for name, value in outputs_from_row(row).items():
            setattr(self, name, value)

    # .................................................................. FMU state
    def _values(self):
        return {name: getattr(self, name) for name in self.specs}

    def _get_fmu_state(self):
        return dict(format=STATE_FORMAT, values=self._values(), t_start=self.t_start,
                    t_fmu=self.t_fmu, problems=list(self.problems), warned_pool=self._warned_pool,
                    mill=self.mill.get_state() if self.mill is not None else None,
                    mill_kind=type(self.mill).__name__ if self.mill is not None else None)

    def _set_fmu_state(self, state):
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a state of this FMU (expected {STATE_FORMAT})")
        for name, v in state["values"].items():
            setattr(self, name, v)
        self.t_start, self.t_fmu = state["t_start"], state["t_fmu"]
        self.problems = list(state["problems"])
        self._warned_pool = state["warned_pool"]
        if state["mill"] is None:
            self.mill = None
        elif state.get("mill_kind") == "ReducedMill":
            if self.mill is None or type(self.mill).__name__ != "ReducedMill":
                self.mill = self._build()
            self.mill.restore(state["mill"])
        else:
            from model.scenarios.mill import HammerMill
            self.mill = HammerMill.from_state(
                state["mill"], log=lambda msg: self.log(str(msg), Fmi2Status.ok))

    @staticmethod
    def _fmu_state_to_bytes(state):
        import pickle
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data):
        import pickle
        return pickle.loads(data)


def parameter_defaults(resources=None):
    """The parameters' start values as the FMU declares them (design parameters from the
    geometry file in ``resources/model/parameters``; default: this repository's)."""
    res = resources or Path(__file__).resolve().parents[1]
    inst = AstragalusHammerMill(instance_name="defaults", resources=str(res))
    return {name: getattr(inst, name) for name, *_ in PARAMETERS}


def build_mill(values, log=None):
    """The mill the FMU runs, from the parameters' values (a dict by FMU name; missing ones
    take their defaults): ``HammerMill`` in ``feed_mode="controlled"``. Used by the slave and
    by the studies' direct runs, so both are the same code path."""
    from model.parameters import load_root_model
    from model.scenarios.mill import HammerMill, MillSettings
    defaults = parameter_defaults()
    v = dict(defaults if set(values) != {p[0] for p in PARAMETERS} else {})
    v.update(values)
    root = load_root_model(v["root_model_file"] or None)
    if str(v.get("fidelity") or "dem") == "reduced":
        return build_reduced_mill(root, v, log)
    changes = {GEOMETRY_KEYS[k]: (int(v[k]) if k == "hammer_count" else float(v[k]))
               for k in GEOMETRY_KEYS}
    s = MillSettings(feed_mode="controlled", n_segments=int(v["segment_pool"]),
                     feed_rate_kg_s=0.0, rotor_speed_rpm=0.0,
                     max_rotor_speed_rpm=float(v["max_rotor_speed_rpm"]),
                     element_radius_m=float(v["element_radius_m"]), seed=int(v["packing_seed"]),
                     threads=int(v["threads"]) or None, duration_s=math.inf,
                     output_every_s=1.0, geometry_changes=changes,
                     time_step_fraction=float(v["time_step_fraction"]),
                     screen_model=str(v.get("screen_model") or "fines"),
                     fines_law_file=str(v.get("fines_law_file") or "") or None,
                     rotational_inertia_scale=(float(v["rotational_inertia_scale"])
                                               if float(v["rotational_inertia_scale"]) > 0 else "auto"))
    return HammerMill(root, s, log=log)


def build_reduced_mill(root, v, log=None):
    """The reduced-order mill (``fidelity = "reduced"``): calibrated for the default design
    and element size, so any other value of those is refused by name."""
    from model import effects
    from model.scenarios.mill.feed import segment_mass_kg
    from model.scenarios.mill.population_balance import ReducedMill, load_reduced
    from model.validation import ParameterError
    from model.scenarios.mill.kinetics import root_digest
    model = load_reduced()
    want = model.meta.get("root_model_digest")
    if not want:
        raise ParameterError("parameter fidelity = 'reduced': the reduced model file names no "
                             "root_model_digest (re-run python -m model.scenarios.mill.kinetics)")
    if root_digest(root) != want:
        raise ParameterError(
            f"parameter root_model_file = {v['root_model_file']!r}: fidelity 'reduced' is "
            f"calibrated for the root model {model.meta.get('root_model')!r} only; use fidelity "
            f"'dem', or calibrate the reduced model for this root (python -m "
            f"model.scenarios.mill.kinetics --root-model FILE)")
    from model.parameters import HERE as params_dir
    from model.scenarios.mill.settings import DEFAULT_ELEMENT_RADIUS_M
    # what the calibration ran: the model package's default geometry and element size
    geo = json.loads((params_dir / "hammer_mill_geometry.json").read_text())
    ref = {k: geo[path.split(".")[0]][path.split(".")[1]] for k, path in GEOMETRY_KEYS.items()}
    # the element size of the DEM runs it was calibrated from (meta); element_radius_m left at
    # its default means "the reduced model's own"
    cal_r = float(model.meta.get("element_radius_m") or DEFAULT_ELEMENT_RADIUS_M)
    if abs(float(v["element_radius_m"]) - DEFAULT_ELEMENT_RADIUS_M) > 1e-12:
        ref["element_radius_m"] = cal_r
    if str(v.get("fines_law_file") or ""):
        raise ParameterError(
            f"parameter fines_law_file = {v['fines_law_file']!r}: fidelity 'reduced' is "
            f"calibrated with the bundled fines law only; use fidelity 'dem', or calibrate the "
            f"reduced model with it (python -m model.scenarios.mill.kinetics)")
    for k, want in ref.items():
        if abs(float(v[k]) - float(want)) > 1e-9 * max(1.0, abs(float(want))):
            raise ParameterError(
                f"parameter {k} = {v[k]!r}: fidelity 'reduced' is calibrated for the default "
                f"design at one element size only ({k} = {want!r}); use fidelity 'dem', or "
                f"calibrate the reduced model for it (python -m model.scenarios.mill.kinetics)")
    return ReducedMill(model, segment_mass_kg(root), int(v["segment_pool"]),
                       float(v["max_rotor_speed_rpm"]),
                       loss=(lambda w: effects.power_loss_W(root.effects, w)) if root.effects else None,
                       log=log)


def outputs_from_row(row):
    """The FMU's output values from a mill ``observe`` row (finite: NaN -> a documented
    default)."""
    def fin(x, default=0.0):
        x = float(x)
        return x if math.isfinite(x) else default
    return dict(breakage_rate=fin(row["eta_fed"]),
                breakage_rate_fragments=fin(row.get("eta_fragments", row["eta"])),
                shaft_power_W=fin(row["power_W"]),
                shaft_torque_Nm=fin(row["torque_Nm"]), powder_flow_kg_s=fin(row["powder_flow_kg_s"]),
                discharged_mass_kg=fin(row["discharged_mass_kg"]),
                powder_mass_kg=fin(row["powder_mass_kg"]), chamber_mass_kg=fin(row["chamber_mass_kg"]),
                fed_mass_kg=fin(row["fed_mass_kg"]),
                specific_energy_kWh_t=fin(row["specific_energy_kWh_t"]), energy_J=fin(row["energy_J"]),
                intact_bond_fraction=fin(row["intact_bond_fraction"], 1.0), dem_time_s=fin(row["time_s"]),
                stage=int(row["stage"]), fed_segments=int(row["n_fed_segments"]))


def bundle_digest(folder):
    """sha256 of the files of a folder (relative names and contents), as the build uses it."""
    h = hashlib.sha256()
    for p in sorted(Path(folder).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(folder)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()
