"""Run an FMI 2.0 co-simulation FMU in fmpy (low level) or OSP libcosim, on one time grid.

    res = run_fmpy("build/AstragalusHammerMill.fmu", parameters={"hammer_count": 6},
                   inputs=[(0.0, {"rotor_speed_rpm": 2840, "feed_rate_kg_s": 1.0}),
                           (0.003, {"feed_rate_kg_s": 0.0})],
                   stop_time_s=0.05, step_s=1e-3)
    res["time_s"], res["breakage_rate"], res["status"], res["log"]

Inputs are a zero-order hold: before each communication step the importer sets every input
to the value of the last breakpoint at or before the step's start (so a step sees the value
that holds at its start, as the mill applies it). The communication grid is t_k = start + k
step (computed by multiplication, not accumulated). Both runners return the same dict:
``time_s`` and every output as numpy arrays (one row per communication point, t = start
included), ``status`` ("ok" or the reason the run stopped early), ``log`` (the FMU's log
messages) and ``wall_s``.

Nothing here imports the project's ``model`` package: the FMU brings its own.
"""
import math
import time
from pathlib import Path

import numpy as np


def exit_after_fmu(rc):
    """End a command-line study that may have run the FMU in this process: flush and leave
    with ``os._exit(rc)``, after every result is written, so the known abort at exit
    (README, the FMU's "Known issue": a corrupted heap found by an exit handler, about 1 in
    20-30 processes) cannot turn a finished study into a failed one."""
    import os
    import sys
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(rc or 0))


def fmu_digest(fmu_path):
    """sha256 of what an FMU computes with: every file in it (names and contents) except the
    parts a rebuild changes without changing the model (the model description's guid and
    generation date, the bundle manifest's build time and commit). Two builds of the same
    sources have the same digest; a run store keyed by it survives ``make fmu``."""
    import hashlib
    import re
    import zipfile
    h = hashlib.sha256()
    with zipfile.ZipFile(fmu_path) as z:
        for name in sorted(z.namelist()):
            data = z.read(name)
            if name == "modelDescription.xml":
                data = re.sub(rb'(guid|generationDateAndTime)="[^"]*"', rb'\1=""', data)
            elif name.endswith("astramill_bundle.json"):
                data = re.sub(rb'"(built|git_commit)": [^,\n]*', rb'"\1": null', data)
            h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _schedule(inputs):
    """[(t, {name: value}), ...] -> function t -> {name: value} (zero-order hold, each input
    keeps its last value)."""
    if inputs is None:
        return lambda t: {}
    if callable(inputs):
        return inputs
    pts = sorted(((float(t), dict(v)) for t, v in inputs), key=lambda p: p[0])

    def at(t):
        cur = {}
        for tb, vals in pts:
            if tb <= t + 1e-12:
                cur.update(vals)
        return cur
    return at


def _grid(start, stop, step):
    n = int(round((stop - start) / step))
    if n < 1 or not math.isclose(start + n * step, stop, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"stop_time_s - start_time_s = {stop - start:g} s is not a whole number "
                         f"of steps of {step:g} s")
    return [start + k * step for k in range(n + 1)]


def _variables(md):
    v = {x.name: x for x in md.modelVariables}
    outputs = [x.name for x in md.modelVariables if x.causality == "output"]
    return v, outputs


def _typed(var, value):
    return {"Real": float, "Integer": int, "Boolean": bool, "String": str}[var.type](value)


class FmpyInstance:
    """One FMU instance in fmpy's low-level API (FMU2Slave), with its log collected."""

    def __init__(self, fmu_path, instance_name="mill", parameters=None, unzip_dir=None,
                 logging_on=True, start_time_s=0.0, stop_time_s=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
            defaultCallbacks
        self.md = read_model_description(str(fmu_path))
        self.vars, self.outputs = _variables(self.md)
        self.unzip_dir = unzip_dir or extract(str(fmu_path))
        self.log = []

        def logger(env, name, status, category, message):
            self.log.append(dict(status=int(status), category=(category or b"").decode(),
                                 message=(message or b"").decode(errors="replace")))
        self._logger = fmi2CallbackLoggerTYPE(logger)
        cb = fmi2CallbackFunctions()
        cb.logger = self._logger
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        self._callbacks = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
        self.fmu.setupExperiment(startTime=start_time_s, stopTime=stop_time_s)
        self.t = start_time_s
        self.set(parameters or {})
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values):
        for name, value in values.items():
            v = self.vars.get(name)
            if v is None:
                raise KeyError(f"the FMU has no variable {name!r}")
            vr = [v.valueReference]
            setter = dict(Real=self.fmu.setReal, Integer=self.fmu.setInteger,
                          Boolean=self.fmu.setBoolean, String=self.fmu.setString)[v.type]
            val = _typed(v, value)
            setter(vr, [val])

    def get(self, names=None):
        out = {}
        for name in names or self.outputs:
            v = self.vars[name]
            getter = dict(Real=self.fmu.getReal, Integer=self.fmu.getInteger,
                          Boolean=self.fmu.getBoolean, String=self.fmu.getString)[v.type]
            out[name] = getter([v.valueReference])[0]
        return out

    def step(self, step_s):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=step_s)
        self.t += step_s

    def free(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.fmi2FreeInstance(self.fmu.component)  # not freeLibrary (fmpy pitfall)


def _collect(rows, outputs):
    res = {"time_s": np.array([r[0] for r in rows])}
    for k, name in enumerate(outputs):
        res[name] = np.array([r[1][name] for r in rows])
    return res


def run_fmpy(fmu_path, parameters=None, inputs=None, stop_time_s=0.01, step_s=1e-3,
             start_time_s=0.0, instance_name="mill", progress=False):
    """Run the FMU in fmpy (low level) on the grid start, start + step, ..., stop."""
    from fmpy.fmi1 import FMICallException
    t_wall = time.time()
    inst = FmpyInstance(fmu_path, instance_name, parameters, start_time_s=start_time_s,
                        stop_time_s=stop_time_s)
    at = _schedule(inputs)
    grid = _grid(start_time_s, stop_time_s, step_s)
    rows, status = [], "ok"
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(grid) - 1, desc=Path(fmu_path).stem, unit="step", mininterval=1.0)
    try:
        rows.append((grid[0], inst.get()))
        for k in range(len(grid) - 1):
            inst.set(at(grid[k]))
            try:
                inst.fmu.doStep(currentCommunicationPoint=grid[k],
                                communicationStepSize=grid[k + 1] - grid[k])
            except FMICallException as e:
                status = f"doStep at t = {grid[k]:g} s returned {e}"
                break
            rows.append((grid[k + 1], inst.get()))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        inst.free()
    res = _collect(rows, inst.outputs)
    res.update(status=status, log=inst.log, wall_s=time.time() - t_wall)
    return res


def run_libcosim(fmu_path, parameters=None, inputs=None, stop_time_s=0.01, step_s=1e-3,
                 instance_name="mill", log_level="warning"):
    """Run the FMU in OSP libcosim (libcosimpy) with a fixed step (integer nanoseconds) from
    t = 0, inputs through an override manipulator, outputs from a last-value observer.
    libcosim prints its log (and, at ``log_level="trace"``, the FMU's messages) itself."""
    from fmpy import read_model_description
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel[log_level.upper()])
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    t_wall = time.time()
    md = read_model_description(str(fmu_path))
    vars_, outputs = _variables(md)
    step_ns = int(round(step_s * 1e9))
    if step_ns <= 0 or not math.isclose(step_ns * 1e-9, step_s, rel_tol=1e-9):
        raise ValueError(f"step_s = {step_s!r} is not a whole number of nanoseconds")
    n = int(round(stop_time_s / step_s))
    ex = CosimExecution.from_step_size(step_ns)
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(Path(fmu_path).resolve()),
                                             instance_name=instance_name))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    man = CosimManipulator.create_override()
    ex.add_manipulator(man)
    for name, value in (parameters or {}).items():
        v = vars_[name]
        setter = dict(Real=ex.real_initial_value, Integer=ex.integer_initial_value,
                      Boolean=ex.boolean_initial_value, String=ex.string_initial_value)[v.type]
        setter(idx, v.valueReference, _typed(v, value))
    at = _schedule(inputs)

    def apply(t):
        vals = at(t)
        for name, value in vals.items():
            v = vars_[name]
            if v.type == "Real":
                man.slave_real_values(idx, [v.valueReference], [float(value)])
            elif v.type == "Integer":
                man.slave_integer_values(idx, [v.valueReference], [int(value)])

    def read():
        out = {}
        reals = [o for o in outputs if vars_[o].type == "Real"]
        ints = [o for o in outputs if vars_[o].type == "Integer"]
        for names, fn in ((reals, obs.last_real_values), (ints, obs.last_integer_values)):
            if names:
                vals = fn(idx, [vars_[o].valueReference for o in names])
                out.update(zip(names, vals))
        return {o: out[o] for o in outputs}

    rows, status = [], "ok"
    # libcosim initialises on the first step; the values at t = 0 are read after it has
    # set the initial inputs (the first step's inputs are the schedule's values at 0)
    apply(0.0)
    for k in range(n):
        ok = ex.step()
        if not ok:
            status = f"step {k + 1} (t = {k * step_s:g} s) failed"
            break
        rows.append(((k + 1) * step_ns * 1e-9, read()))
        apply((k + 1) * step_s)
    ex.stop() if hasattr(ex, "stop") else None
    del ex  # before the interpreter exits (libcosim pitfall)
    res = _collect(rows, outputs)
    res.update(status=status, log=[], wall_s=time.time() - t_wall)
    return res
