"""Run store and executors of the calibration campaign.

Every simulation of the campaign is described by its *inputs*: a plain JSON-able dict with
everything that determines its result (the runner, the full root model - materials,
interactions, bond, specimen -, the compression settings, the packing seed and a code
version tag). Its store key is the SHA-256 of the canonical JSON of these inputs::

    OUT/runs/<key>.json        {"key", "inputs", "status", "result", "meta"}
    OUT/runs/<key>.curve.npz   force-displacement curve (displacement_mm, force_upper_N, ...)

Both are written atomically (temporary file + ``os.replace``; the curve first, the JSON
last, so a JSON file means a complete run) by the controlling process as soon as the run
finishes. A campaign asks the store before it submits anything, so an interrupted campaign
(Ctrl-C, kill) redoes only the runs that are missing.

Executors (all with the same ``run(items, store, desc)`` method):

* :class:`SerialExecutor` - in this process, one run after the other;
* :class:`LocalPoolExecutor` - a ``concurrent.futures.ProcessPoolExecutor`` with the
  ``fork`` context (workers inherit the imported modules); each worker sets its numba
  threads (default 1: on a machine with busy cores every parallel region of numba's OpenMP
  layer can wait for its second thread), ignores SIGINT (the parent handles Ctrl-C) and
  dies with its parent (``PR_SET_PDEATHSIG``), so a killed campaign leaves no orphans;
* :class:`DaskExecutor` - ``dask.distributed`` ``Client(address).submit`` (or a given
  Client, e.g. of a ``LocalCluster``).

Runners (the task a worker executes, dispatched on ``inputs["runner"]``):

* ``"compression"`` - :func:`model.scenarios.uniaxial_compression.run_compression_test`
  with the root model and settings of the inputs;
* ``"fmu"`` / ``"mill_direct"`` - one hammer-mill run through the FMU in fmpy, or through
  the same mill API in this process (:func:`cosim.studies.mill_sweep.run_mill_task`);
* ``"mill_batch"`` - a batch mill run of the discrepancy workflow (eta and shaft power at
  sample times, :func:`cosim.discrepancy.simulate.run_mill_batch`);
* ``"synthetic"`` - an analytic stand-in with seed-to-seed scatter (see
  :func:`synthetic_response`), so the whole campaign logic can be run and tested in seconds.

The engine's results do not depend on the numba thread count (checked bit for bit), so the
thread count is not part of the key.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import socket
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

REPO = Path(__file__).resolve().parents[2]
STORE_VERSION = 1
KEY_DIGITS = 12  # significant digits of every float in the inputs (and in what is run)

# the model sources whose content is the code version of a compression run
# (only what a compression run executes: editing the mill scenario must not void the store)
MODEL_SOURCES = ("model/engine", "model/laws", "model/scenarios/specimen.py",
                 "model/scenarios/uniaxial_compression.py", "model/materials.py",
                 "model/validation.py", "model/parameters/__init__.py")
SYNTHETIC_VERSION = "synthetic-1"


class RunFailed(RuntimeError):
    """A run raised an exception; the record is stored with status 'failed'."""


# --------------------------------------------------------------------------------------
# keys
# --------------------------------------------------------------------------------------
def normalise(obj):
    """JSON-able copy with floats rounded to ``KEY_DIGITS`` significant digits, numpy scalars
    and tuples converted, dict keys as strings. NaN/inf are refused (they have no canonical
    JSON)."""
    if isinstance(obj, dict):
        return {str(k): normalise(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [normalise(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not math.isfinite(x):
            raise ValueError(f"non-finite number {x!r} in run inputs")
        x = float(f"{x:.{KEY_DIGITS}g}")
        return 0.0 if x == 0 else x
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"cannot put {type(obj).__name__} {obj!r} into run inputs")


def canonical_json(inputs) -> str:
    """Canonical JSON of (normalised) inputs: sorted keys, no spaces, ASCII."""
    return json.dumps(normalise(inputs), sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def run_key(inputs) -> str:
    """SHA-256 (hex) of the canonical JSON of the inputs. Top-level keys that start with "_"
    say where to find something (e.g. ``_fmu_path``), not what is run, and are left out."""
    keyed = {k: v for k, v in inputs.items() if not str(k).startswith("_")}
    return hashlib.sha256(canonical_json(keyed).encode("ascii")).hexdigest()


def model_code_tag(repo: Path = REPO) -> str:
    """``model-<16 hex>``: hash of the model sources (engine, laws, scenarios, materials,
    validation, parameter loader). A change of the engine gives new keys, so stored results
    of older code are never mixed with new ones."""
    h = hashlib.sha256()
    files = []
    for rel in MODEL_SOURCES:
        p = repo / rel
        files += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    for f in files:
        h.update(str(f.relative_to(repo)).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return "model-" + h.hexdigest()[:16]


def _jsonable(obj):
    """Results to JSON: numpy -> python, non-finite floats -> None."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


# --------------------------------------------------------------------------------------
# store
# --------------------------------------------------------------------------------------
class RunStore:
    """One JSON file (and one curve file) per run under ``OUT/runs``, keyed by :func:`run_key`."""

    def __init__(self, out_dir):
        self.out = Path(out_dir)
        self.dir = self.out / "runs"
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def curve_path(self, key: str) -> Path:
        return self.dir / f"{key}.curve.npz"

    def has(self, key: str) -> bool:
        return self.path(key).is_file()

    def keys(self) -> list[str]:
        return sorted(p.name[:-5] for p in self.dir.glob("*.json") if len(p.name) == 69)

    def load(self, key: str) -> dict:
        return json.loads(self.path(key).read_text())

    def load_curve(self, key: str) -> dict:
        p = self.curve_path(key)
        if not p.is_file():
            return {}
        with np.load(p) as z:
            return {k: z[k] for k in z.files}

    def save(self, key: str, inputs: dict, output: dict, meta: dict) -> dict:
        """Store one finished run atomically; returns the record."""
        if run_key(inputs) != key:
            raise ValueError("store key does not match the inputs")
        curve = output.get("curve") or {}
        if curve:
            tmp = self.dir / f".{key}.curve.{os.getpid()}.tmp.npz"
            np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in curve.items()})
            os.replace(tmp, self.curve_path(key))
        record = {"store_version": STORE_VERSION, "key": key, "inputs": normalise(inputs),
                  "status": output.get("status", "ok"), "result": _jsonable(output.get("result", {})),
                  "error": output.get("error"), "meta": _jsonable(meta)}
        tmp = self.dir / f".{key}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, self.path(key))
        return record


# --------------------------------------------------------------------------------------
# the task a worker runs
# --------------------------------------------------------------------------------------
def _set_threads(threads):
    if threads:
        try:
            import numba
            numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
        except ImportError:  # pragma: no cover
            pass


def execute(inputs: dict, options: dict | None = None) -> dict:
    """Run one simulation described by ``inputs``; returns ``{"status", "result", "curve",
    "error", "meta"}``. Exceptions of the model are caught and returned as status 'failed'
    (they are deterministic properties of the inputs); KeyboardInterrupt/SystemExit pass."""
    options = options or {}
    _set_threads(options.get("threads", 1))
    t0 = time.time()
    try:
        kind = inputs["runner"]
        if kind == "compression":
            out = _run_compression(inputs)
        elif kind == "synthetic":
            out = _run_synthetic(inputs, float(options.get("synthetic_delay_s", 0.0)))
        elif kind == "mill_batch":
            from cosim.discrepancy.simulate import run_mill_batch
            out = run_mill_batch(inputs)
        elif kind in ("fmu", "mill_direct"):
            from cosim.studies.mill_sweep import run_mill_task
            out = run_mill_task(inputs, options)
        else:
            raise ValueError(f"unknown runner {kind!r}")
        out["status"] = "ok"
    except Exception as exc:  # noqa: BLE001 - stored as a failed run
        out = {"status": "failed", "result": {},
               "error": f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=6)}"}
    out["meta"] = {"wall_time_s": round(time.time() - t0, 3),
                   "finished_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                   "host": socket.gethostname(), "pid": os.getpid(),
                   "threads": int(options.get("threads", 1) or 1)}
    return out


def _run_compression(inputs: dict) -> dict:
    from model.parameters import RootModel
    from model.scenarios.uniaxial_compression import CompressionSettings, run_compression_test

    m = inputs["model"]
    root = RootModel(name=m.get("name", "campaign"), materials=m["materials"],
                     interactions=m["interactions"], bond=m["bond"], specimen=m["specimen"],
                     effects=m.get("effects", {}))
    s = dict(inputs["settings"])
    s["seed"] = int(inputs["seed"])
    settings = CompressionSettings(**s)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # recorded in res.warnings
        res = run_compression_test(root, settings)
    c = res.curve
    curve = {"displacement_mm": np.asarray(c["displacement_m"]) * 1e3,
             "force_upper_N": np.asarray(c["force_upper_N"]),
             "force_lower_N": np.asarray(c["force_lower_N"]),
             "broken_bonds": np.asarray(c["broken_bonds"])}
    result = {"F_R": float(res.F_R_N), "L": float(res.L_mm), "n_particles": int(res.n_particles),
              "n_bonds": int(res.n_bonds), "broken_bonds": int(res.broken_bonds),
              "broken_fraction": float(res.broken_bonds / max(res.n_bonds, 1)),
              "solid_fraction": float(res.solid_fraction), "steps": int(res.steps),
              "dt_s": float(res.dt_s), "stages": res.stages, "quasi_static": res.quasi_static,
              "warnings": list(res.warnings)}
    return {"result": result, "curve": curve}


# ---------------------------------------------------------------- synthetic stand-in
def _unit_normal(*parts) -> float:
    """A deterministic standard-normal number from a hash of ``parts``."""
    h = hashlib.sha256(repr(parts).encode()).digest()
    u1 = (int.from_bytes(h[:8], "big") + 0.5) / 2 ** 64
    u2 = (int.from_bytes(h[8:16], "big") + 0.5) / 2 ** 64
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def synthetic_response(bond: dict, settings: dict, seed: int, model: dict | None = None):
    """Analytic stand-in of the compression test: ``(F_R [N], L [mm])``.

    Power laws with the physics of a bonded packing (strength ~ bond strength x bonded area,
    strain at the peak ~ strength / bond stiffness), calibrated so that the base model gives
    16 MPa at 17 % strain, times a seed factor (the specimen, 3 % / 4 % scatter) and a small
    jitter that depends on seed and parameters together (0.4 %; the brittle failure's
    sensitivity). The critical normal stress has a weak effect, as in the study's screening.
    """
    r_ref = float((model or {}).get("specimen", {}).get("particle_radius_m", 0.5e-3))
    sn = bond["normal_stiffness_per_area_N_m3"] / 1e11
    ss = bond["shear_stiffness_per_area_N_m3"] / 5e10
    lam = bond["bond_radius_m"] / r_ref / 1.27
    s_eff = (bond["critical_normal_stress_Pa"] / 6.7e6) ** 0.08 * \
        (bond["critical_shear_stress_Pa"] / 8.55e6) ** 0.92
    stress = 16e6 * s_eff * lam ** 1.8 * sn ** 0.12 * ss ** 0.05 * (1 + 0.08 * (lam - 1) * (sn - 1))
    strain = 0.17 * s_eff ** 1.1 * sn ** -0.75 * ss ** -0.12 * lam ** 0.3
    nat = tuple(float(f"{bond[k]:.6g}") for k in sorted(bond))
    f = math.exp(0.03 * _unit_normal("F", seed)) * (1 + 0.004 * _unit_normal("jF", seed, nat))
    g = math.exp(0.04 * _unit_normal("L", seed)) * (1 + 0.004 * _unit_normal("jL", seed, nat))
    area = math.pi * (settings["diameter_m"] / 2) ** 2
    return stress * area * f, strain * settings["length_m"] * 1e3 * g


def _run_synthetic(inputs: dict, delay_s: float = 0.0) -> dict:
    if delay_s > 0:
        time.sleep(delay_s)
    F, L = synthetic_response(inputs["model"]["bond"], inputs["settings"], int(inputs["seed"]),
                              inputs["model"])
    d = np.linspace(0.0, 1.6 * L, 161)
    x = d / L
    force = F * x * np.exp(1.0 - x) ** 1.0 * np.where(x > 1, np.exp(-2.0 * (x - 1)), 1.0)
    return {"result": {"F_R": F, "L": L, "warnings": []},
            "curve": {"displacement_mm": d, "force_upper_N": force, "force_lower_N": force,
                      "broken_bonds": np.zeros_like(d)}}


# --------------------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------------------
class _Progress:
    """tqdm bar: runs done / total, with 'running' and 'left' and an ETA from this session's
    run times and the number of parallel slots."""

    def __init__(self, total, cached, slots, desc, enabled):
        self.total, self.done, self.slots = total, cached, max(1, slots)
        self.t0 = time.time()
        self.new_done = 0
        self.bar = None
        if enabled and total:
            from tqdm import tqdm
            tqdm.monitor_interval = 0  # no monitor thread: the process pool forks this process
            self.bar = tqdm(total=total, initial=cached, desc=desc, unit="run", file=sys.stderr,
                            dynamic_ncols=True, mininterval=0.5,
                            bar_format="{desc}: {bar} {n_fmt}/{total_fmt} runs done{postfix}")
        self.update(0, 0)

    def update(self, finished, running):
        self.done += finished
        self.new_done += finished
        if self.bar is None:
            return
        left = self.total - self.done - running
        if self.new_done:
            per = (time.time() - self.t0) / self.new_done  # wall time per run, all slots busy
            eta = per * (self.total - self.done)
            eta_txt = time.strftime("%H:%M:%S", time.gmtime(eta))
        else:
            eta_txt = "?"
        self.bar.set_postfix_str(f"{running} running, {left} left, ETA {eta_txt}", refresh=False)
        self.bar.update(finished)
        self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()


class BaseExecutor:
    """Common logic: dedupe, ask the store, submit the missing runs, store each as it finishes."""

    slots = 1
    name = "base"

    def __init__(self, threads: int = 1, progress: bool = True, synthetic_delay_s: float = 0.0,
                 on_stored: Callable[[str], None] | None = None):
        self.threads = int(threads)
        self.progress = progress
        self.options = {"threads": self.threads, "synthetic_delay_s": float(synthetic_delay_s)}
        self.on_stored = on_stored
        self.executed = 0   # runs executed (not found in the store) by this executor
        self.reused = 0     # runs found in the store
        self.run_time_s = 0.0

    def describe(self) -> str:
        return self.name

    def run(self, items: Sequence[dict], store: RunStore, desc: str = "runs") -> list[dict]:
        """Records (from the store) of ``items`` (inputs dicts), in their order."""
        items = [normalise(i) for i in items]  # what runs is exactly what the key says
        keys = [run_key(i) for i in items]
        unique = list(dict.fromkeys(keys))
        inputs = {k: i for k, i in zip(keys, items)}
        missing = [k for k in unique if not store.has(k)]
        self.reused += len(unique) - len(missing)
        if missing:
            prog = _Progress(len(unique), len(unique) - len(missing), self.slots, desc, self.progress)
            try:
                self._submit_all(missing, inputs, store, prog)
            finally:
                prog.close()
        return [store.load(k) for k in keys]

    def _store(self, store, key, inputs, out):
        store.save(key, inputs, out, out.get("meta", {}))
        self.executed += 1
        self.run_time_s += float(out.get("meta", {}).get("wall_time_s", 0.0))
        if self.on_stored:
            self.on_stored(key)

    def _submit_all(self, keys, inputs, store, prog):  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SerialExecutor(BaseExecutor):
    name = "serial (in process)"

    def _submit_all(self, keys, inputs, store, prog):
        for k in keys:
            prog.update(0, 1)
            out = execute(inputs[k], self.options)
            self._store(store, k, inputs[k], out)
            prog.update(1, 0)


def _worker_init(threads):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    if sys.platform.startswith("linux"):
        try:  # die with the parent (kill -9 of the campaign leaves no orphans)
            import ctypes
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
            if os.getppid() == 1:
                os._exit(1)
        except OSError:  # pragma: no cover
            pass
    _set_threads(threads)


def _openmp_started():
    """Has this process launched numba's parallel threads (then fork is unsafe)?"""
    try:
        from numba.np.ufunc import parallel
        return bool(getattr(parallel, "_is_initialized", False))
    except Exception:  # pragma: no cover
        return True


class LocalPoolExecutor(BaseExecutor):
    """Process pool (fork context), ``workers`` processes, ``threads`` numba threads each."""

    def __init__(self, workers: int | None = None, **kw):
        super().__init__(**kw)
        self.workers = int(workers or os.cpu_count() or 1)
        self.slots = self.workers
        self._pool = None

    def describe(self):
        return f"local process pool, {self.workers} workers x {self.threads} numba thread(s)"

    @property
    def pool(self):
        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor
            # fork is only safe while this process has not started numba's (GNU OpenMP)
            # threads; after that a forked child aborts, so fork from a clean server process
            ctx = "forkserver" if _openmp_started() else "fork"
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context(ctx),
                                             initializer=_worker_init, initargs=(self.threads,))
        return self._pool

    def _submit_all(self, keys, inputs, store, prog):
        from concurrent.futures import FIRST_COMPLETED, wait
        pending = list(keys)
        running = {}
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    k = pending.pop(0)
                    running[self.pool.submit(execute, inputs[k], self.options)] = k
                prog.update(0, len(running))
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in done:
                    k = running.pop(fut)
                    self._store(store, k, inputs[k], fut.result())
                    prog.update(1, len(running))
        except BaseException:
            self._abort()
            raise

    def _abort(self):
        """Stop the workers now (Ctrl-C or an error): cancel queued runs, kill running ones."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            try:
                p.kill()
            except Exception:  # noqa: BLE001
                pass

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _dask_task(inputs, options):
    return execute(inputs, options)


class DaskExecutor(BaseExecutor):
    """dask.distributed: ``Client(address)`` (or the given ``client``); results are stored by
    this (the client) process as the futures complete."""

    def __init__(self, address=None, client=None, **kw):
        super().__init__(**kw)
        from distributed import Client
        self._own = client is None
        self.client = client if client is not None else Client(address)
        self.address = address or getattr(self.client.scheduler, "address", "?")
        try:
            n = sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values())
        except Exception:  # noqa: BLE001
            n = 1
        self.slots = max(1, n)

    def describe(self):
        return f"dask.distributed at {self.address} ({self.slots} worker threads)"

    def _submit_all(self, keys, inputs, store, prog):
        from distributed import as_completed
        futs = {}
        for k in keys:
            f = self.client.submit(_dask_task, inputs[k], self.options, key=f"astramill-run-{k}", pure=False)
            futs[f] = k
        n_left = len(futs)
        prog.update(0, min(self.slots, n_left))
        try:
            for fut in as_completed(list(futs)):
                k = futs[fut]
                self._store(store, k, inputs[k], fut.result())
                fut.release()
                n_left -= 1
                prog.update(1, min(self.slots, n_left))
        except BaseException:
            for f in futs:
                f.cancel()
            raise

    def close(self):
        if self._own:
            self.client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None, threads: int = 1,
                  progress: bool = True, synthetic_delay_s: float = 0.0, client=None,
                  on_stored=None) -> BaseExecutor:
    """Executor for the campaign: Dask when ``scheduler``/``client`` is given, else a local
    process pool with ``workers`` processes (default: the number of cores), serial for 1."""
    kw = dict(threads=threads, progress=progress, synthetic_delay_s=synthetic_delay_s, on_stored=on_stored)
    if scheduler or client is not None:
        return DaskExecutor(scheduler, client=client, **kw)
    workers = int(workers or os.cpu_count() or 1)
    if workers <= 1:
        return SerialExecutor(**kw)
    return LocalPoolExecutor(workers, **kw)


__all__ = ["RunStore", "run_key", "canonical_json", "normalise", "model_code_tag", "execute",
           "synthetic_response", "SerialExecutor", "LocalPoolExecutor", "DaskExecutor",
           "make_executor", "RunFailed", "KEY_DIGITS"]
