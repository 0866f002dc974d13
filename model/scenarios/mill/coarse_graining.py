"""Coarse graining: the root model at the mill's element size, with the strength and
stiffness corrections fitted on the compression test (cached in
``model/parameters/coarse_grain_corrections.json``)."""
import hashlib
import json
import math
import time
import warnings
from dataclasses import asdict, replace

import numpy as np

from model.parameters import RootModel
from model.scenarios.mill.geometry import SEGMENT_DIAMETER_M, SEGMENT_LENGTH_M
from model.scenarios.mill.settings import (COMPRESSION_TOLERANCE, CORRECTIONS_FILE,
                                           PACKING_SEEDS, REFERENCE_SEEDS)
from model.scenarios.specimen import CylinderShape, pack
from model.validation import ParameterError


def root_hash(root: RootModel):
    d = dict(materials=root.materials, interactions=root.interactions, bond=root.bond,
             specimen=root.specimen)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def scaled_root(root: RootModel, element_radius_m, strength_factor=1.0, stiffness_factor=1.0):
    """The root model at element radius r' = s r by the scaling rule (module docstring),
    times the correction factors."""
    r0 = float(root.specimen["particle_radius_m"])
    s = element_radius_m / r0
    b = root.bond
    new = root.with_bond(
        normal_stiffness_per_area_N_m3=b["normal_stiffness_per_area_N_m3"] / s * stiffness_factor,
        shear_stiffness_per_area_N_m3=b["shear_stiffness_per_area_N_m3"] / s * stiffness_factor,
        critical_normal_stress_Pa=b["critical_normal_stress_Pa"] * strength_factor,
        critical_shear_stress_Pa=b["critical_shear_stress_Pa"] * strength_factor,
        bond_radius_m=b["bond_radius_m"] * s)
    spec = dict(root.specimen, particle_radius_m=float(element_radius_m))
    return replace(new, specimen=spec, name=f"{root.name}@r={element_radius_m * 1e3:g}mm")


def _read_corrections():
    if CORRECTIONS_FILE.exists():
        return json.loads(CORRECTIONS_FILE.read_text())
    return dict(meta=dict(
        description="Coarse-graining corrections of the root model's bond parameters, found by "
                    "model.scenarios.mill.calibrate_resolution: the compression test "
                    "(model.scenarios.uniaxial_compression, default settings) at the coarse "
                    "element radius, mean over the packings 'seeds' (the mill's segments use "
                    "the same packings), against the same test at the root model's own radius "
                    "(packing seed 0).",
        rule="S_n' = S_n / s * stiffness_factor, S_s' = S_s / s * stiffness_factor, "
             "R_B' = s R_B, sigma_c' = sigma_c * strength_factor, tau_c' = tau_c * "
             "strength_factor, s = r' / r; bulk density unchanged"), entries=[])


def packing_digest(radius_m, solid_fraction, seed=0):
    """Digest of the segment packing at this radius (its cache key: the packing algorithm's
    version and all inputs); corrections are only valid for the packings they were made on."""
    return pack(CylinderShape(SEGMENT_DIAMETER_M, SEGMENT_LENGTH_M), radius_m, solid_fraction,
                seed=seed).meta["digest"]


def compression_settings_digest():
    """Digest of the compression test's default settings (they define the check)."""
    from model.scenarios.uniaxial_compression import CompressionSettings
    d = asdict(CompressionSettings())
    d.pop("seed", None)
    if d.get("loading_speed_m_s") is None:   # added later; its default leaves the check as it was
        d.pop("loading_speed_m_s", None)
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _entry_key(root, element_radius_m, seeds):
    phi = float(root.specimen["solid_fraction"])
    return dict(root_hash=root_hash(root), element_radius_m=float(element_radius_m),
                seeds=[int(x) for x in seeds],
                packings=[packing_digest(element_radius_m, phi, k) for k in seeds],
                compression_settings=compression_settings_digest())


def _same(e, key):
    return all(e.get(k) == key[k] for k in ("root_hash", "seeds", "packings",
                                            "compression_settings")) and \
        math.isclose(e["element_radius_m"], key["element_radius_m"], rel_tol=1e-9)


def find_correction(root: RootModel, element_radius_m, seeds=PACKING_SEEDS):
    key = _entry_key(root, element_radius_m, seeds)
    for e in _read_corrections()["entries"]:
        if _same(e, key):
            return e
    return None


def _compression(root, seed=0):
    from model.scenarios.uniaxial_compression import run_compression_test, CompressionSettings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = run_compression_test(root, CompressionSettings(seed=seed))
    return res


def reference_compression(root: RootModel, seeds=REFERENCE_SEEDS, recompute=False, log=print):
    """Mean F_R, L of the compression test at the root model's own resolution over the
    packings ``seeds`` (cached in the corrections file under the root model's content,
    the packings' digests and the test's settings)."""
    r0 = float(root.specimen["particle_radius_m"])
    key = _entry_key(root, r0, seeds)
    d = _read_corrections()
    for e in d.get("references", []):
        if _same(e, key) and not recompute:
            return e
    log(f"compression test of {root.name} at its own resolution r = {r0 * 1e3:g} mm (the "
        f"reference for coarse graining; minutes) ...")
    t = time.time()
    runs = [_compression(root, k) for k in seeds]
    ref = dict(key, root_model=root.name, F_R_N=float(np.mean([r.F_R_N for r in runs])),
               L_mm=float(np.mean([r.L_mm for r in runs])),
               per_seed=[dict(seed=k, F_R_N=r.F_R_N, L_mm=r.L_mm, n_particles=r.n_particles,
                              n_bonds=r.n_bonds) for k, r in zip(seeds, runs)],
               wall_time_s=round(time.time() - t, 1), date=time.strftime("%Y-%m-%d"))
    if not recompute:
        d = _read_corrections()
        d["references"] = [e for e in d.get("references", []) if not _same(e, key)] + [ref]
        _write_corrections(d)
    return ref


def _write_corrections(d):
    tmp = CORRECTIONS_FILE.with_suffix(".tmp")
    tmp.write_text(json.dumps(d, indent=2) + "\n")
    tmp.replace(CORRECTIONS_FILE)


def coarse_compression(root, element_radius_m, strength_factor, stiffness_factor,
                       seeds=PACKING_SEEDS):
    """Compression tests at r' (scaling rule x factors) on the packings ``seeds``:
    (mean F_R N, mean L mm, per-seed list)."""
    runs = [_compression(scaled_root(root, element_radius_m, strength_factor, stiffness_factor), k)
            for k in seeds]
    per = [dict(seed=k, F_R_N=r.F_R_N, L_mm=r.L_mm, n_particles=r.n_particles, n_bonds=r.n_bonds)
           for k, r in zip(seeds, runs)]
    return float(np.mean([r.F_R_N for r in runs])), float(np.mean([r.L_mm for r in runs])), per


def calibrate_resolution(root: RootModel, element_radius_m, tol=0.02, max_iter=8,
                         seeds=PACKING_SEEDS, log=print, write=True):
    """Compression tests at r' with the scaling rule on the packings ``seeds``; if the mean
    F_R or L is off the reference by more than ``tol``, secant (Broyden) iteration on
    (log strength_factor, log stiffness_factor) to hit it. Returns (and stores) the entry."""
    ref = reference_compression(root, log=log)
    target = np.log([ref["F_R_N"], ref["L_mm"]])
    x = np.zeros(2)  # log factors
    J = np.array([[1.0, 0.0], [1.0, -1.0]])  # F_R ~ a, L ~ a / b (elastic-brittle)
    hist = []
    best = None
    for it in range(max_iter):
        a, b = np.exp(x)
        F, L, per = coarse_compression(root, element_radius_m, a, b, seeds)
        y = np.log([F, L]) - target
        hist.append(dict(strength_factor=float(a), stiffness_factor=float(b), F_R_N=F, L_mm=L,
                         error_F_R=float(math.expm1(y[0])), error_L=float(math.expm1(y[1])),
                         per_seed=per))
        log(f"  r' = {element_radius_m * 1e3:g} mm, strength x{a:.4f}, stiffness x{b:.4f}: "
            f"mean of {len(seeds)} packings F_R = {F:.1f} N ({math.expm1(y[0]):+.2%}), "
            f"L = {L:.3f} mm ({math.expm1(y[1]):+.2%})")
        if best is None or np.abs(y).max() < best[0]:
            best = (np.abs(y).max(), a, b, hist[-1])
        if np.abs(y).max() < math.log1p(tol):
            break
        if it > 0:
            dx, dy = x - x_prev, y - y_prev
            if dx @ dx > 0:
                J = J + np.outer(dy - J @ dx, dx) / (dx @ dx)
        x_prev, y_prev = x.copy(), y.copy()
        try:
            step = -np.linalg.solve(J, y)
        except np.linalg.LinAlgError:
            step = np.array([-y[0], 0.0])
        step = np.clip(step, -0.5, 0.5)
        x = x + step
    err, a, b, h = best
    fr = np.array([q["F_R_N"] for q in h["per_seed"]])
    lm = np.array([q["L_mm"] for q in h["per_seed"]])
    key = _entry_key(root, element_radius_m, seeds)
    entry = dict(key, root_model=root.name,
                 coarse_grain=float(element_radius_m / float(root.specimen["particle_radius_m"])),
                 reference=ref, uncorrected={k: v for k, v in hist[0].items()},
                 strength_factor=float(a), stiffness_factor=float(b),
                 corrected=dict(F_R_N=h["F_R_N"], L_mm=h["L_mm"],
                                F_R_seed_std_N=float(fr.std(ddof=1)) if len(fr) > 1 else 0.0,
                                L_seed_std_mm=float(lm.std(ddof=1)) if len(lm) > 1 else 0.0,
                                per_seed=h["per_seed"]),
                 within_tolerance=bool(err < math.log1p(COMPRESSION_TOLERANCE)),
                 iterations=[{k: v for k, v in q.items() if k != "per_seed"} for q in hist],
                 date=time.strftime("%Y-%m-%d"))
    if write:
        d = _read_corrections()
        d["entries"] = [e for e in d["entries"] if not _same(e, key)] + [entry]
        _write_corrections(d)
    return entry


def resolution_model(root: RootModel, element_radius_m, mode="auto", log=print):
    """(root model at r', info dict) with the stored correction (or a new one)."""
    r0 = float(root.specimen["particle_radius_m"])
    info = dict(element_radius_m=element_radius_m, coarse_grain=element_radius_m / r0,
                calibration_radius_m=r0, strength_factor=1.0, stiffness_factor=1.0,
                correction="none")
    if math.isclose(element_radius_m, r0, rel_tol=1e-9):
        info["correction"] = "not needed (calibration resolution)"
        return root, info
    if mode != "none":
        e = find_correction(root, element_radius_m)
        if e is None and mode == "require":
            raise ParameterError(
                f"no coarse-graining correction for root model {root.name!r} at r' = "
                f"{element_radius_m * 1e3:g} mm in {CORRECTIONS_FILE.name}; run "
                f"python -m model.scenarios.mill --calibrate-resolution --element-radius "
                f"{element_radius_m}")
        if e is None:
            log(f"no coarse-graining correction for {root.name} at r' = {element_radius_m * 1e3:g} mm: "
                f"running the compression check (a few minutes, done once) ...")
            e = calibrate_resolution(root, element_radius_m, log=log)
        if not e["within_tolerance"]:
            warnings.warn(f"the coarse-graining correction at r' = {element_radius_m * 1e3:g} mm "
                          f"misses the compression test by more than "
                          f"{COMPRESSION_TOLERANCE:.0%}: {e['corrected']}", RuntimeWarning,
                          stacklevel=2)
        info.update(strength_factor=e["strength_factor"], stiffness_factor=e["stiffness_factor"],
                    correction=f"{CORRECTIONS_FILE.name} ({e['date']})",
                    compression_check=dict(reference=e["reference"], corrected=e["corrected"],
                                           uncorrected=e["uncorrected"]))
    else:
        warnings.warn(f"coarse-grained root model at r' = {element_radius_m * 1e3:g} mm without "
                      f"the compression-test correction", RuntimeWarning, stacklevel=2)
    return scaled_root(root, element_radius_m, info["strength_factor"], info["stiffness_factor"]), info


# ---------------------------------------------------------------------- numba helpers
