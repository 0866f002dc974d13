"""The study's constants, the features of a mill run record (breakage rate, power,
specific energy, time to reach a target) and small formatting helpers."""
from __future__ import annotations

import math

import numpy as np


FED_MASS_KG = 0.0263               # mass of the batch fed into the mill (the segments)
REFERENCE_RPM = 2840.0              # the mill's nominal speed
DEFAULT_HAMMER_COUNT = 4
DEFAULT_TIP_CLEARANCE_M = 0.003
INTEGER_FACTORS = frozenset({"hammer_count"})
DEFAULT_DESIGN_BOUNDS = {"rotor_speed_rpm": (1500.0, 3600.0), "hammer_count": (2, 8),
                         "tip_clearance_m": (0.002, 0.008)}
FEATURES = ("eta", "mean_power_W", "specific_energy_kWh_t", "time_to_reach_s", "eta_horizon")
# Response transform of each feature's surrogate: the positive ones (power, energy per mass,
# time) scatter multiplicatively and follow power laws of the speed, so their quadratic is
# fitted to the logarithm (the surrogate is exp(quadratic): still smooth, still positive);
# the breakage rate (0..1, additive scatter) is fitted as it is.
TRANSFORMS = {"eta": "none", "eta_horizon": "none", "mean_power_W": "log",
              "specific_energy_kWh_t": "log", "time_to_reach_s": "log"}
LABELS = {"eta": "breakage rate eta", "eta_horizon": "eta at the horizon",
          "mean_power_W": "mean shaft power (W)",
          "specific_energy_kWh_t": "specific energy (kWh/t)",
          "time_to_reach_s": "time to reach the target (s)"}
REFINE_FRACTION = 0.10              # refinement points: optimum +- 10 % of each range
N_STARTS = 5                        # IPOPT starts spread over the box
# Floor of the sd in the agreement test, relative to the prediction: a (nearly) deterministic
# simulation would otherwise have to match the surrogate exactly. 0.5 % is far below the
# mill's seed scatter (5-8 %), so with the real FMU the seed sd decides.
AGREE_REL_SD_FLOOR = 0.005


# --------------------------------------------------------------------------- features
def _series(rec: dict, key: str):
    t = np.asarray(rec["time_s"], dtype=float)
    y = np.asarray(rec[key], dtype=float)
    if t.ndim != 1 or t.size < 2 or y.shape != t.shape:
        raise ValueError(f"record: time_s and {key} must be 1-D arrays of the same length >= 2 "
                         f"(got shapes {t.shape} and {y.shape})")
    return t, y


def _check_time(t: np.ndarray, t_s: float):
    tol = 1e-9 * max(t[-1] - t[0], 1e-300)
    if not (np.isfinite(t_s) and t[0] - tol <= t_s <= t[-1] + tol):
        raise ValueError(f"t_s = {t_s} s is outside the record's time grid "
                         f"[{t[0]:g}, {t[-1]:g}] s")
    return float(min(max(t_s, t[0]), t[-1]))


def eta_at(rec: dict, t_s: float) -> float:
    """Breakage rate (powder / fed mass) at time ``t_s``, linear between the samples."""
    t, eta = _series(rec, "breakage_rate")
    return float(np.interp(_check_time(t, t_s), t, eta))


def _energy_at(rec, t_s):
    t, e = _series(rec, "energy_J")
    return float(np.interp(_check_time(t, t_s), t, e))


def mean_power_W(rec: dict, t_s: float) -> float:
    """Mean shaft power over [0, t_s]: the cumulative energy at ``t_s`` divided by ``t_s``."""
    if not t_s > 0:
        raise ValueError(f"t_s = {t_s} s: the mean power needs t_s > 0")
    return _energy_at(rec, t_s) / t_s


def specific_energy_kWh_t(rec: dict, t_s: float) -> float:
    """Shaft energy per powder mass at ``t_s`` in kWh/t (J/kg / 3600).

    NaN when no powder has been made yet (no finite specific energy); such runs are left
    out of the fits.
    """
    e = _energy_at(rec, t_s)
    t, m = _series(rec, "powder_mass_kg")
    m_t = float(np.interp(_check_time(t, t_s), t, m))
    if not (m_t > 0 and np.isfinite(m_t) and np.isfinite(e)):
        return float("nan")
    return e / m_t / 3600.0


def time_to_reach_s(rec: dict, eta_target: float) -> float:
    """First time the breakage rate reaches ``eta_target``, linear between the two samples
    around the crossing; NaN when it never does within the record's horizon."""
    if not (0.0 < eta_target <= 1.0):
        raise ValueError(f"eta_target = {eta_target}: must be in (0, 1]")
    t, eta = _series(rec, "breakage_rate")
    hit = np.flatnonzero(eta >= eta_target)
    if hit.size == 0:
        return float("nan")
    i = int(hit[0])
    if i == 0:
        return float(t[0])
    e0, e1 = eta[i - 1], eta[i]
    return float(t[i - 1] + (eta_target - e0) / (e1 - e0) * (t[i] - t[i - 1]))


def record_features(rec: dict, at_time_s: float, eta_target: float) -> dict:
    """All the features the problems use, for one record: eta, mean power and specific
    energy at ``at_time_s``, the time to reach ``eta_target`` and eta at the horizon."""
    t = np.asarray(rec["time_s"], dtype=float)
    return {"eta": eta_at(rec, at_time_s), "mean_power_W": mean_power_W(rec, at_time_s),
            "specific_energy_kWh_t": specific_energy_kWh_t(rec, at_time_s),
            "time_to_reach_s": time_to_reach_s(rec, eta_target),
            "eta_horizon": eta_at(rec, float(t[-1]))}


# --------------------------------------------------------------------------- helpers
def _num(x):
    """JSON-able float (NaN/inf as None)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _jsonable(obj):
    """Results to JSON (numpy -> python, NaN/inf -> None): the run store's converter."""
    from cosim.calibration.executor import _jsonable as store_jsonable
    return store_jsonable(obj)


def _round_factor(name, value):
    """Settings as a machine takes them: whole hammers, 0.1 r/min, 1 um of clearance; other
    factors to 6 significant digits."""
    if name in INTEGER_FACTORS:
        return int(round(float(value)))
    if name == "rotor_speed_rpm":
        return round(float(value), 1)
    if name.endswith("_m"):
        return round(float(value), 6)
    return float(f"{float(value):.6g}")


def _fmt_point(point):
    parts = []
    for k, v in point.items():
        if k == "rotor_speed_rpm":
            parts.append(f"{v:.0f} r/min")
        elif k == "tip_clearance_m":
            parts.append(f"clearance {1e3 * v:.2f} mm")
        elif k == "hammer_count":
            parts.append(f"{int(v)} hammers")
        else:
            parts.append(f"{k} = {v:.4g}")
    return ", ".join(parts)
