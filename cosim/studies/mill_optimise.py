"""Optimisation of the hammer mill's speed and design on surrogates of noisy simulation runs.

    python -m cosim.studies.mill_optimise --out runs/mill_optimise [--fmu FILE | --direct |
        --synthetic] [--eta-required 0.6] [--power-limit 1200] [--at-time 0.2]
        [--problems speed,fastest,design,pareto] [--param segment_pool=5] [--feed-mass KG]
        [--seeds-fit 0,1] [--seeds-verify 100,101] [--n-initial 5] [--workers 2]

By default every simulation run is the mill FMU in fmpy (``cosim.studies.mill_sweep.
make_evaluator``: each (point, seed) is one run of ``--at-time`` seconds, kept in the sweep's
run store under ``--out/runs``, so an interrupted or repeated optimisation reuses finished
runs); ``--synthetic`` uses the analytic stand-in below.

Each run of the mill (the FMU, 1-2 minutes) returns time series whose end values scatter
from seed to seed and are not smooth in the factors, so the optimiser never sees the
simulation directly. The loop is:

1. an initial design (speeds over the box; for the design problem a Box-Behnken set) is run
   with the fit seeds ``seeds_fit``;
2. every feature (breakage rate, mean shaft power, specific energy, time to reach the target)
   gets a smooth surrogate: a full quadratic response surface in coded factors fitted by
   least squares to all runs so far (linear when there are too few distinct points, with a
   note), with its residual sd and the pooled seed-to-seed sd;
3. casadi ``Opti`` + IPOPT (exact derivatives of the surrogates) solves the problem from
   several starts, the best feasible solution is kept; an integer factor (hammer_count) is
   relaxed, then fixed at the neighbouring integers and re-solved;
4. the optimum is run with fresh verification seeds ``seeds_verify``; surrogate and
   simulation agree when, for the objective and each constraint quantity,
   ``|simulation mean - prediction| <= 2 sd / sqrt(n_verify)``, the sd being the
   verification runs' own sd floored by the pooled seed sd of the fit (and by 0.5 % of
   the prediction, so that a nearly deterministic simulation can agree at all);
5. if they disagree and rounds remain, the verification runs join the data, points at the
   optimum +- 10 % of each factor's range are run with the fit seeds, and 2-4 repeat, the
   refit now weighting the runs near the last optimum (a global quadratic never becomes
   exact near the optimum however many runs are added there; see ``_run_problem``).

"Agree" says the surrogate is right at the point it chose, not that the point is the true
optimum: on a flat objective the verification (2 seeds, 5-8 % scatter) cannot tell
optima a few per cent apart. At an active constraint the simulation's mean falls on
either side of the limit about equally often; ``constraint_backoff`` tightens the
surrogate constraints by that many standard errors when the simulation must meet them.
When a back-off is set, a round agrees but the verification mean still breaks a
constraint, and rounds remain, the next round re-solves with the back-off raised by the
excess in standard errors (at least one); the result is the last round that agreed and met the constraints (else the last that
agreed, else the last), so a later round that disagrees never undoes a verified one.

The single seam to the simulation is the callable ``evaluate(points, seeds) -> records``
(see ``Study``); ``synthetic_evaluator`` is an analytic stand-in with the mill's physics
shape, used by the tests and by ``--synthetic``. Infeasible requests raise ``Infeasible``
(its ``details`` is the JSON-able result with ``status = "infeasible"``), declared when the
surrogate has no feasible point, no run meets the constraints on its seed mean and the
simulation confirms the surrogate at its best point under the power limit (or the rounds
run out, which the message says); the command line exits with status 3 when any problem
is infeasible.

Outputs with ``out_dir``: ``<problem>.json`` (the result), ``<problem>_evaluations.csv``
(every run: factors, seed, features, round, role fit|verify), ``<problem>.png`` and a
section of ``report.md``; ``pareto_front`` writes ``pareto.csv`` and ``pareto.png``.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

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


class Infeasible(RuntimeError):
    """No point in the bounds meets the request (by the surrogate and by the data).

    ``details`` is the JSON-able result: ``status = "infeasible"``, ``message`` (names the
    constraint and the best achievable value), ``best_surrogate`` and ``best_data`` (the best
    point and value under the other constraint), ``n_evaluations``, ``rounds``.
    """

    def __init__(self, details: dict):
        super().__init__(details["message"])
        self.details = details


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


# --------------------------------------------------------------------------- synthetic mill
class SyntheticMill:
    """Analytic stand-in for the mill's FMU with its physics shape and its scatter.

    For speed n (r/min), hammer count h and tip clearance c (m), with x = n / 2840:

    * breakage is first order, eta(t) = 1 - exp(-k t), with a Vogel-Peukert rate: the impact
      energy per mass (~ tip speed^2) above a threshold (``threshold_rpm``) breaks,
      k = a (x^2 - x_c^2) / (1 - x_c^2) (h/4)^0.5 (0.003/c)^0.3, a such that
      eta(0.2 s) = 0.7 at 2840 r/min, 4 hammers, 3 mm;
    * shaft power P = P0 x^1.5 (h/4)^0.7 + b x^3 (comminution load plus a windage-like
      no-load part), 1100 W at the defaults; energy = integral of P;
    * powder = eta * fed mass, counted in whole elements (``powder_element_kg``), so the
      breakage rate is a non-decreasing staircase;
    * scatter: k and P multiplied by exp(noise z) with z ~ N(0, 1) drawn from
      numpy's default_rng seeded with (seed_offset, seed, the point), so a (point, seed) pair
      always gives the same run and different points or seeds are independent; the power
      also fluctuates sample to sample (``ripple``, relative).

    The specific energy has an interior minimum in speed (about 2100 r/min at the default
    design, eta(0.2 s) = 0.44): slower, fewer impacts exceed the threshold; faster, the
    breakage saturates while the power keeps rising. ``truth`` gives the noise-free values.
    """

    def __init__(self, noise: float = 0.06, seed_offset: int = 0, horizon_s: float = 0.3,
                 dt_s: float = 1e-3, fed_mass_kg: float = FED_MASS_KG,
                 powder_element_kg: float = FED_MASS_KG / 400, ripple: float = 0.2,
                 threshold_rpm: float = 1000.0, load_power_W: float = 700.0,
                 no_load_power_W: float = 400.0):
        if not (0 <= noise < 1):
            raise ValueError(f"noise = {noise}: must be in [0, 1) (relative sd of k and P)")
        if not (0 <= ripple < 1):
            raise ValueError(f"ripple = {ripple}: must be in [0, 1)")
        if not (horizon_s > 0 and 0 < dt_s <= horizon_s):
            raise ValueError(f"horizon_s = {horizon_s}, dt_s = {dt_s}: need 0 < dt_s <= horizon_s")
        if not (0 <= threshold_rpm < REFERENCE_RPM):
            raise ValueError(f"threshold_rpm = {threshold_rpm}: must be in [0, {REFERENCE_RPM})")
        self.noise, self.seed_offset, self.ripple = float(noise), int(seed_offset), float(ripple)
        self.horizon_s, self.dt_s = float(horizon_s), float(dt_s)
        self.fed_mass_kg, self.powder_element_kg = float(fed_mass_kg), float(powder_element_kg)
        self.threshold_rpm = float(threshold_rpm)
        self.load_power_W, self.no_load_power_W = float(load_power_W), float(no_load_power_W)
        self.rate_ref_per_s = -math.log(1 - 0.7) / 0.2     # eta(0.2 s) = 0.7 at the defaults
        n_steps = int(round(horizon_s / dt_s))
        self.time_s = np.linspace(0.0, n_steps * dt_s, n_steps + 1)

    @staticmethod
    def _design(point):
        n = float(point["rotor_speed_rpm"])
        h = float(point.get("hammer_count", DEFAULT_HAMMER_COUNT))
        c = float(point.get("tip_clearance_m", DEFAULT_TIP_CLEARANCE_M))
        if not (n > 0 and h > 0 and c > 0):
            raise ValueError(f"point {point}: rotor_speed_rpm, hammer_count and tip_clearance_m "
                             "must be > 0")
        return n, h, c

    def rate_per_s(self, n_rpm, h, c_m):
        """Noise-free first-order breakage rate k (1/s); 0 below the threshold speed."""
        x, xc = np.asarray(n_rpm, float) / REFERENCE_RPM, self.threshold_rpm / REFERENCE_RPM
        k = (self.rate_ref_per_s * (x ** 2 - xc ** 2) / (1 - xc ** 2)
             * (np.asarray(h, float) / 4) ** 0.5 * (0.003 / np.asarray(c_m, float)) ** 0.3)
        return np.maximum(k, 0.0)

    def power_W(self, n_rpm, h, c_m=None):
        """Noise-free shaft power (W)."""
        x = np.asarray(n_rpm, float) / REFERENCE_RPM
        return (self.load_power_W * x ** 1.5 * (np.asarray(h, float) / 4) ** 0.7
                + self.no_load_power_W * x ** 3)

    def truth(self, point: dict, at_time_s: float = 0.2, eta_target: float | None = None) -> dict:
        """Noise-free features at ``point`` (arrays allowed): eta and mean power at
        ``at_time_s``, specific energy (kWh/t), and the time to reach ``eta_target``."""
        n = np.asarray(point["rotor_speed_rpm"], float)
        h = np.asarray(point.get("hammer_count", DEFAULT_HAMMER_COUNT), float)
        c = np.asarray(point.get("tip_clearance_m", DEFAULT_TIP_CLEARANCE_M), float)
        k, p = self.rate_per_s(n, h, c), self.power_W(n, h, c)
        eta = 1 - np.exp(-k * at_time_s)
        with np.errstate(divide="ignore", invalid="ignore"):
            se = np.where(eta > 0, p * at_time_s / (eta * self.fed_mass_kg) / 3600, np.nan)
            out = {"eta": eta, "mean_power_W": p + 0 * eta, "specific_energy_kWh_t": se}
            if eta_target is not None:
                t_hit = -np.log(1 - eta_target) / k
                out["time_to_reach_s"] = np.where(t_hit <= self.horizon_s, t_hit, np.nan)
        return {key: (float(v) if np.ndim(v) == 0 else v) for key, v in out.items()}

    def _key(self, point):
        text = ",".join(f"{name}={float(point[name]):.9g}" for name in sorted(point))
        return zlib.crc32(text.encode())

    def run(self, point: dict, seed: int) -> dict:
        """One run (a record) at ``point`` with ``seed``."""
        if int(seed) != seed or seed < 0:
            raise ValueError(f"seed = {seed}: must be a non-negative integer")
        n, h, c = self._design(point)
        rng = np.random.default_rng([self.seed_offset & 0xFFFFFFFF, int(seed), self._key(point)])
        z = rng.standard_normal(2)
        k = float(self.rate_per_s(n, h, c)) * math.exp(self.noise * z[0])
        p = float(self.power_W(n, h, c)) * math.exp(self.noise * z[1])
        t = self.time_s
        eta = 1 - np.exp(-k * t)
        powder = eta * self.fed_mass_kg
        if self.powder_element_kg > 0:
            powder = np.floor(powder / self.powder_element_kg + 1e-9) * self.powder_element_kg
        p_steps = p * (1 + self.ripple * rng.standard_normal(t.size - 1))
        energy = np.concatenate([[0.0], np.cumsum(np.maximum(p_steps, 0) * np.diff(t))])
        return {"point": dict(point), "seed": int(seed), "time_s": t.copy(),
                "breakage_rate": powder / self.fed_mass_kg, "energy_J": energy,
                "powder_mass_kg": powder}

    def __call__(self, points, seeds):
        return [self.run(p, s) for p in points for s in seeds]


def synthetic_evaluator(noise: float = 0.06, seed_offset: int = 0, **kwargs) -> SyntheticMill:
    """The synthetic mill as an ``evaluate(points, seeds)`` callable (``SyntheticMill``)."""
    return SyntheticMill(noise=noise, seed_offset=seed_offset, **kwargs)


# --------------------------------------------------------------------------- surrogates
def quadratic_terms(d: int, model: str = "quadratic") -> list[tuple]:
    """Terms of a response surface in d coded factors: () the constant, (i,) linear,
    (i, i) square, (i, j) interaction; ``model`` is quadratic, linear or constant."""
    if model not in ("quadratic", "linear", "constant"):
        raise ValueError(f"model = {model!r}: must be 'quadratic', 'linear' or 'constant'")
    terms = [()]
    if model in ("linear", "quadratic"):
        terms += [(i,) for i in range(d)]
    if model == "quadratic":
        terms += [(i, j) for i in range(d) for j in range(i, d)]
    return terms


def _columns(u, terms):
    """Model matrix of coded points u (m, d)."""
    return np.column_stack([np.prod(u[:, list(t)], axis=1) if t else np.ones(len(u))
                            for t in terms])


@dataclass
class Surrogate:
    """A fitted response surface of one feature: prediction in numpy and in casadi.

    ``predict`` and ``casadi`` take natural factor values; internally the factors are coded
    to [-1, 1] over the bounds. With ``transform = "log"`` the quadratic is in log(feature)
    and the prediction is exp of it (the median under multiplicative scatter).
    ``residual_sd`` (lack of fit + scatter) and ``seed_sd`` (pooled sd of the seeds at the
    same point) are in the fit's scale (log units for "log"); ``seed_sd_at`` gives the
    seed sd in the feature's units at a point.
    """
    name: str
    factors: list
    lows: np.ndarray
    highs: np.ndarray
    terms: list
    coef: np.ndarray
    transform: str
    model: str
    residual_sd: float
    seed_sd: float
    seed_sd_raw: float
    n_runs: int
    n_points: int
    notes: list = field(default_factory=list)

    def _natural(self, X):
        if isinstance(X, dict):
            X = [X]
        if isinstance(X, (list, tuple)) and X and isinstance(X[0], dict):
            X = [[float(p[f]) for f in self.factors] for p in X]
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != len(self.factors):
            raise ValueError(f"surrogate {self.name}: points need {len(self.factors)} factor "
                             f"values ({', '.join(self.factors)}), got {X.shape[1]}")
        return X

    def coded(self, X) -> np.ndarray:
        """Coded factors (-1 at the low bound, +1 at the high one)."""
        mid, half = (self.highs + self.lows) / 2, (self.highs - self.lows) / 2
        return (self._natural(X) - mid) / half

    def predict_fit_scale(self, X) -> np.ndarray:
        return _columns(self.coded(X), self.terms) @ self.coef

    def predict(self, X) -> np.ndarray:
        """Prediction in the feature's units at natural points X ((m, d), dict or dicts)."""
        z = self.predict_fit_scale(X)
        return np.exp(z) if self.transform == "log" else z

    def seed_sd_at(self, X) -> np.ndarray:
        """Pooled seed sd in the feature's units at X (log: prediction x sd of the log)."""
        if self.transform == "log":
            return self.predict(X) * self.seed_sd
        return np.full(len(self._natural(X)), self.seed_sd)

    def casadi(self, x):
        """casadi expression of the prediction in natural factors ``x`` (a sequence of d
        casadi scalars or numbers, or a d-vector), for IPOPT's exact derivatives."""
        import casadi as ca
        xs = [x[i] for i in range(len(self.factors))]
        u = [(xs[i] - (self.highs[i] + self.lows[i]) / 2) / ((self.highs[i] - self.lows[i]) / 2)
             for i in range(len(xs))]
        z = 0
        for c, t in zip(self.coef, self.terms):
            term = float(c)
            for i in t:
                term = term * u[i]
            z = z + term
        return ca.exp(z) if self.transform == "log" else z

    def seed_sd_casadi(self, x):
        return self.casadi(x) * self.seed_sd if self.transform == "log" else self.seed_sd

    def to_dict(self) -> dict:
        names = [("1" if not t else "*".join(self.factors[i] for i in t)) for t in self.terms]
        return {"feature": self.name, "model": self.model, "transform": self.transform,
                "factors": list(self.factors),
                "bounds": {f: [float(lo), float(hi)] for f, lo, hi in
                           zip(self.factors, self.lows, self.highs)},
                "coefficients_coded": dict(zip(names, map(float, self.coef))),
                "residual_sd": _num(self.residual_sd), "seed_sd": _num(self.seed_sd),
                "seed_sd_raw": _num(self.seed_sd_raw), "n_runs": self.n_runs,
                "n_points": self.n_points, "notes": list(self.notes)}


def _pooled_sd(values, groups):
    """Pooled within-group sd: sqrt(sum (n_i - 1) s_i^2 / sum (n_i - 1)); NaN without
    replicates."""
    num = den = 0.0
    for g in np.unique(groups):
        v = values[groups == g]
        if v.size >= 2:
            num += (v.size - 1) * float(np.var(v, ddof=1))
            den += v.size - 1
    return math.sqrt(num / den) if den > 0 else float("nan")


def fit_surrogate(X, y, bounds: dict, name: str = "y", transform: str = "none",
                  model: str = "quadratic", weights=None) -> Surrogate:
    """Least-squares response surface of y over the factors (the keys of ``bounds``, in
    order; X holds natural values, one column per factor, one row per run).

    ``weights`` (one per run, > 0) makes it weighted least squares: the refinement rounds
    weight the runs near the last optimum, so the surface is accurate where it is used
    while the far runs still hold its shape; the residual sd is then the weighted one
    with the effective number of runs (sum w)^2 / sum w^2.

    Non-finite y (and y <= 0 with the log transform) are left out, with a note. The full
    quadratic needs at least as many distinct points as terms and a full-rank model matrix
    on them; otherwise the fit falls back to linear (then constant), and says so in
    ``notes``.
    """
    if transform not in ("none", "log"):
        raise ValueError(f"transform = {transform!r}: must be 'none' or 'log'")
    if model not in ("quadratic", "linear", "constant"):
        raise ValueError(f"model = {model!r}: must be 'quadratic', 'linear' or 'constant'")
    factors = list(bounds)
    lows = np.array([float(bounds[f][0]) for f in factors])
    highs = np.array([float(bounds[f][1]) for f in factors])
    if np.any(~(highs > lows)):
        raise ValueError(f"bounds {bounds}: every factor needs low < high")
    X = np.atleast_2d(np.asarray(X, dtype=float))
    y = np.asarray(y, dtype=float).ravel()
    if X.shape != (y.size, len(factors)):
        raise ValueError(f"fit_surrogate({name}): X must be (n, {len(factors)}) for n = {y.size} "
                         f"values, got {X.shape}")
    notes = []
    w = np.ones(y.size) if weights is None else np.asarray(weights, dtype=float).ravel()
    if w.shape != y.shape or np.any(~(w > 0)):
        raise ValueError(f"fit_surrogate({name}): weights must be {y.size} values > 0")
    ok = np.isfinite(y) & np.all(np.isfinite(X), axis=1)
    if transform == "log":
        ok &= y > 0
    if (~ok).any():
        notes.append(f"{int((~ok).sum())} of {y.size} runs left out (no finite"
                     f"{' positive' if transform == 'log' else ''} {name})")
    X, y, w = X[ok], y[ok], w[ok]
    if y.size == 0:
        raise ValueError(f"fit_surrogate({name}): no finite values to fit")
    z = np.log(y) if transform == "log" else y
    pts, groups = np.unique(X, axis=0, return_inverse=True)
    groups = np.asarray(groups).ravel()
    d = len(factors)
    mid, half = (highs + lows) / 2, (highs - lows) / 2
    order = ["quadratic", "linear", "constant"]
    for m in order[order.index(model):]:
        terms = quadratic_terms(d, m)
        F_pts = _columns((pts - mid) / half, terms)
        if m == "constant" or (len(pts) >= len(terms)
                               and np.linalg.matrix_rank(F_pts) == len(terms)):
            break
    if m != model:
        n_want = len(quadratic_terms(d, model))
        notes.append(f"{len(pts)} distinct points cannot determine the {n_want}-term {model} "
                     f"surface in {d} factor(s): fitted {m} instead")
    F = _columns((X - mid) / half, terms)
    sw = np.sqrt(w / w.max())
    coef, *_ = np.linalg.lstsq(F * sw[:, None], z * sw, rcond=None)
    n_eff = float(w.sum() ** 2 / np.sum(w ** 2))
    rss = float(np.sum(w * (z - F @ coef) ** 2) / w.sum() * n_eff)
    dof = n_eff - len(terms)
    return Surrogate(name=name, factors=factors, lows=lows, highs=highs, terms=terms, coef=coef,
                     transform=transform, model=m,
                     residual_sd=math.sqrt(rss / dof) if dof > 0 else float("nan"),
                     seed_sd=_pooled_sd(z, groups), seed_sd_raw=_pooled_sd(y, groups),
                     n_runs=int(y.size), n_points=int(len(pts)), notes=notes)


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


def _check_common(at_time_s, eta_required, power_limit_W, seeds_fit, seeds_verify, max_rounds):
    if not (isinstance(at_time_s, (int, float)) and at_time_s > 0):
        raise ValueError(f"at_time_s = {at_time_s}: must be a time > 0 s within the horizon")
    if not (0 < eta_required < 1):
        raise ValueError(f"eta_required = {eta_required}: must be in (0, 1)")
    if not (power_limit_W > 0):
        raise ValueError(f"power_limit_W = {power_limit_W}: must be > 0 W")
    seeds_fit, seeds_verify = [int(s) for s in seeds_fit], [int(s) for s in seeds_verify]
    if not seeds_fit or len(set(seeds_fit)) != len(seeds_fit):
        raise ValueError(f"seeds_fit = {seeds_fit}: needs at least one seed, no repeats")
    if not seeds_verify or len(set(seeds_verify)) != len(seeds_verify):
        raise ValueError(f"seeds_verify = {seeds_verify}: needs at least one seed, no repeats")
    if set(seeds_fit) & set(seeds_verify):
        raise ValueError(f"seeds_verify = {seeds_verify} must not share seeds with "
                         f"seeds_fit = {seeds_fit} (the verification must be fresh)")
    if int(max_rounds) != max_rounds or max_rounds < 1:
        raise ValueError(f"max_rounds = {max_rounds}: must be an integer >= 1")
    return seeds_fit, seeds_verify


def _check_bounds(bounds):
    if not bounds or "rotor_speed_rpm" not in bounds:
        raise ValueError(f"bounds {bounds}: must include rotor_speed_rpm")
    out = {}
    for name, b in bounds.items():
        try:
            lo, hi = float(b[0]), float(b[1])
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"bounds[{name!r}] = {b!r}: expected (low, high)") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds[{name!r}] = ({lo}, {hi}): need finite low < high")
        if name == "rotor_speed_rpm" and lo <= 0:
            raise ValueError(f"bounds['rotor_speed_rpm'] = ({lo}, {hi}): speeds must be > 0 r/min")
        if name == "tip_clearance_m" and lo <= 0:
            raise ValueError(f"bounds['tip_clearance_m'] = ({lo}, {hi}): clearances must be > 0 m")
        if name in INTEGER_FACTORS:
            if lo != int(lo) or hi != int(hi) or lo < 1:
                raise ValueError(f"bounds[{name!r}] = ({lo}, {hi}): integers >= 1 expected")
        out[name] = (lo, hi)
    return out


# --------------------------------------------------------------------------- the study
class Study:
    """The runs of one problem: every (point, seed) evaluated, its features, round and role.

    ``evaluate(points, seeds)`` is the seam to the simulation: ``points`` a list of dicts
    {factor: value}, ``seeds`` a list of ints; it returns one record per (point, seed) in
    any order: {"point", "seed", "time_s", "breakage_rate", "energy_J", "powder_mass_kg"}.
    A (point, seed) already run is not run again; ``n_evaluations`` counts every pair sent.
    """

    def __init__(self, evaluate, bounds, at_time_s, eta_target):
        self.evaluate = evaluate
        self.bounds = dict(bounds)
        self.factors = list(bounds)
        self.at_time_s, self.eta_target = float(at_time_s), float(eta_target)
        self.rows: list[dict] = []
        self.n_evaluations = 0
        self.n_calls = 0
        self.horizon_s = float("inf")

    def _key(self, point):
        return tuple(point[f] for f in self.factors)

    def run(self, points, seeds, role: str, round_: int) -> list[dict]:
        """Run the points (rounded to machine settings) with the seeds; returns the rows
        for every requested (point, seed), new or already there."""
        pts, seen = [], set()
        for p in points:
            q = {f: _round_factor(f, p[f]) for f in self.factors}
            if self._key(q) not in seen:
                seen.add(self._key(q))
                pts.append(q)
        have = {(self._key(r["point"]), r["seed"]) for r in self.rows}
        seeds = [int(s) for s in seeds]
        groups = {}          # points grouped by the seeds they still lack: one call per group
        for p in pts:
            missing = tuple(s for s in seeds if (self._key(p), s) not in have)
            if missing:
                groups.setdefault(missing, []).append(p)
        for missing, todo in groups.items():
            recs = list(self.evaluate(todo, list(missing)))
            self.n_calls += 1
            self.n_evaluations += len(todo) * len(missing)
            self._add(recs, todo, missing, role, round_)
        want = {(self._key(p), s) for p in pts for s in seeds}
        return [r for r in self.rows if (self._key(r["point"]), r["seed"]) in want]

    def _add(self, recs, todo, seeds, role, round_):
        byk = {self._key(p): p for p in todo}
        got = set()
        for rec in recs:
            try:
                k = tuple(_round_factor(f, rec["point"][f]) for f in self.factors)
                seed = int(rec["seed"])
            except KeyError as e:
                raise ValueError(f"evaluate returned a record that lacks {e}") from None
            if k not in byk or seed not in seeds or (k, seed) in got:
                raise ValueError(f"evaluate returned an unexpected or repeated record "
                                 f"(point {rec['point']}, seed {rec['seed']})")
            got.add((k, seed))
            t = np.asarray(rec["time_s"], float)
            self.horizon_s = min(self.horizon_s, float(t[-1]))
            feats = record_features(rec, self.at_time_s, self.eta_target)
            self.rows.append({"point": byk[k], "seed": seed, "round": int(round_), "role": role,
                              **feats})
        if len(got) != len(byk) * len(seeds):
            raise ValueError(f"evaluate returned {len(got)} records for {len(byk)} points "
                             f"x {len(seeds)} seeds")

    def frame(self) -> pd.DataFrame:
        """Every run: factors, seed, round, role and features."""
        cols = self.factors + ["seed", "round", "role", *FEATURES]
        return pd.DataFrame([{**r["point"], **{c: r[c] for c in cols[len(self.factors):]}}
                             for r in self.rows], columns=cols)

    def fit(self, features, centre=None, radius=None) -> dict:
        """Surrogates of the features on all runs so far; with ``centre`` (a point) and
        ``radius`` (coded units) the runs are weighted exp(-d^2 / (2 radius^2)), d the coded
        distance to the centre (floored at 1e-6 so every run still counts a little)."""
        X = np.array([[float(r["point"][f]) for f in self.factors] for r in self.rows])
        w = None
        if centre is not None:
            lo = np.array([self.bounds[f][0] for f in self.factors])
            hi = np.array([self.bounds[f][1] for f in self.factors])
            c = np.array([float(centre[f]) for f in self.factors])
            d2 = np.sum(((X - c) / ((hi - lo) / 2)) ** 2, axis=1)
            w = np.maximum(np.exp(-d2 / (2 * radius ** 2)), 1e-6)
        return {name: fit_surrogate(X, [r[name] for r in self.rows], self.bounds, name,
                                    TRANSFORMS[name], weights=w) for name in features}



# --------------------------------------------------------------------------- optimisation
_OPS = {">=": lambda v, lim, tol: v >= lim - tol, "<=": lambda v, lim, tol: v <= lim + tol}


def _starts(d, n=N_STARTS):
    """Coded starting points: spread on a line for one factor, otherwise the centre and
    Halton points over [-0.8, 0.8]^d."""
    if d == 1:
        return [np.array([u]) for u in np.linspace(-0.8, 0.8, n)]
    from scipy.stats import qmc
    h = qmc.Halton(d, scramble=False).random(n)[1:]
    return [np.zeros(d)] + [0.8 * (2 * p - 1) for p in h]


def _nlp(surs, objective, sense, constraints, bounds, fixed, backoff=0.0, n_verify=1):
    """Best feasible solution of: min (or max) surs[objective] subject to constraints
    [(feature, ">=" | "<=", limit)], over the free factors in ``bounds`` (continuous) with
    ``fixed`` factors held, by IPOPT from several starts. The constraints are tightened by
    ``backoff`` standard errors (seed sd / sqrt(n_verify)). Returns (point, value) or None."""
    import casadi as ca
    factors = surs[objective].factors
    free = [f for f in factors if f not in fixed]
    lo = np.array([bounds[f][0] for f in free])
    hi = np.array([bounds[f][1] for f in free])
    if not free:
        raise ValueError("no free factor to optimise")
    opti = ca.Opti()
    u = opti.variable(len(free))

    def natural(uv):
        vals, j = [], 0
        for f in factors:
            if f in fixed:
                vals.append(float(fixed[f]))
            else:
                vals.append(lo[j] + (hi[j] - lo[j]) * (uv[j] + 1) / 2)
                j += 1
        return vals

    x = natural(u)
    sign = 1.0 if sense == "min" else -1.0
    centre = natural(np.zeros(len(free)))
    scale = max(abs(float(surs[objective].predict([centre])[0])), 1e-12)
    opti.minimize(sign * surs[objective].casadi(x) / scale)
    for feat, op, lim in constraints:
        s = surs[feat]
        g = s.casadi(x)
        se = s.seed_sd_casadi(x) / math.sqrt(n_verify)
        cs = max(abs(lim), 1e-12)
        if op == ">=":
            opti.subject_to((g - backoff * se - lim) / cs >= 0)
        else:
            opti.subject_to((g + backoff * se - lim) / cs <= 0)
    opti.subject_to(opti.bounded(-1, u, 1))
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": 300, "tol": 1e-9})
    best = None
    for u0 in _starts(len(free)):
        opti.set_initial(u, u0)
        try:
            sol = opti.solve()
            uv = np.atleast_1d(sol.value(u))
        except RuntimeError:
            uv = np.atleast_1d(opti.debug.value(u))
        uv = np.clip(uv, -1, 1)
        pt = dict(zip(factors, map(float, natural(uv))))
        val = float(surs[objective].predict([pt])[0])
        ok = np.isfinite(val)
        for feat, op, lim in constraints:
            s = surs[feat]
            se = float(s.seed_sd_at([pt])[0]) / math.sqrt(n_verify) if backoff else 0.0
            v = float(s.predict([pt])[0]) + (-backoff * se if op == ">=" else backoff * se)
            ok &= bool(_OPS[op](v, lim, 1e-6 * max(abs(lim), 1.0)))
        if ok and (best is None or sign * val < sign * best[1] - 1e-12):
            best = (pt, val)
    return best


def _solve_mixed(surs, objective, sense, constraints, bounds, backoff=0.0, n_verify=1):
    """``_nlp`` with integer factors: the relaxed problem, then the integer factor(s) fixed at
    the neighbouring integers and re-solved (every integer in the bounds when no neighbour
    is feasible); the best feasible. Returns (point, value, relaxed point) or None."""
    ints = [f for f in bounds if f in INTEGER_FACTORS]
    relaxed = _nlp(surs, objective, sense, constraints, bounds, {}, backoff, n_verify)
    if not ints:
        return None if relaxed is None else (relaxed[0], relaxed[1], None)
    sign = 1.0 if sense == "min" else -1.0

    def over(cands):
        best = None
        for combo in itertools.product(*cands):
            fixed = dict(zip(ints, combo))
            if len(fixed) == len(bounds):
                pt = {f: float(fixed[f]) for f in bounds}
                r = (pt, float(surs[objective].predict([pt])[0]))
                if not all(_OPS[op](float(surs[f].predict([pt])[0]), lim, 1e-6 * max(abs(lim), 1))
                           for f, op, lim in constraints):
                    r = None
            else:
                r = _nlp(surs, objective, sense, constraints, bounds, fixed, backoff, n_verify)
            if r is not None and (best is None or sign * r[1] < sign * best[1]):
                best = r
        return best

    best = None
    if relaxed is not None:
        cands = [sorted({int(min(max(math.floor(relaxed[0][f]), bounds[f][0]), bounds[f][1])),
                         int(min(max(math.ceil(relaxed[0][f]), bounds[f][0]), bounds[f][1]))})
                 for f in ints]
        best = over(cands)
    if best is None:
        best = over([list(range(int(bounds[f][0]), int(bounds[f][1]) + 1)) for f in ints])
    if best is None:
        return None
    pt = {f: (int(round(best[0][f])) if f in INTEGER_FACTORS else best[0][f]) for f in bounds}
    return pt, best[1], (None if relaxed is None else relaxed[0])


def _coded_distance(a, b, bounds):
    return math.sqrt(sum(((float(a[f]) - float(b[f])) / ((hi - lo) / 2)) ** 2
                         for f, (lo, hi) in bounds.items()))


def _local_radius(study, centre, n_terms, r_min):
    """Radius (coded) of the weights around ``centre``: the smallest >= r_min whose
    neighbourhood holds the equivalent of n_terms + 2 distinct points (sum of their
    weights), so the local quadratic stays determined by nearby runs; at most 3 (about
    unweighted)."""
    pts = {study._key(r["point"]): r["point"] for r in study.rows}.values()
    d2 = np.array([_coded_distance(p, centre, study.bounds) ** 2 for p in pts])
    rho = r_min
    while rho < 3 and np.sum(np.exp(-d2 / (2 * rho ** 2))) < n_terms + 2:
        rho *= 1.2
    return min(rho, 3.0)


def _trust_box(centre, radius, bounds):
    """The search box of a weighted refit: the centre +- 2 radius (coded), within the
    bounds; integer factors widened to whole numbers and to at least +- 1."""
    box = {}
    for f, (lo, hi) in bounds.items():
        half = 2 * radius * (hi - lo) / 2
        a, b = max(lo, centre[f] - half), min(hi, centre[f] + half)
        if f in INTEGER_FACTORS:
            a = max(lo, min(math.floor(a), centre[f] - 1))
            b = min(hi, max(math.ceil(b), centre[f] + 1))
        box[f] = (float(a), float(b))
    return box


def _refinement_points(opt, bounds, fraction=REFINE_FRACTION):
    """The optimum +- fraction of each factor's range, one factor at a time, clipped to the
    bounds (integer factors moved by at least one)."""
    pts = []
    for f, (lo, hi) in bounds.items():
        step = fraction * (hi - lo)
        if f in INTEGER_FACTORS:
            step = max(1.0, round(step))
        for sgn in (-1, 1):
            q = dict(opt)
            q[f] = float(min(max(opt[f] + sgn * step, lo), hi))
            pts.append(q)
    return pts


def initial_design(bounds: dict, n_initial: int | None = None) -> list[dict]:
    """The first points: ``n_initial`` evenly spaced speeds for one factor; a 3-level full
    factorial (9 points) for two; for three or more a Box-Behnken design (every pair of
    factors at their +-1 corners, the others at the centre) plus the centre point: 13 points
    for three factors, each on 3 levels. Integer factors take the nearest integer levels."""
    factors = list(bounds)
    d = len(factors)
    if d == 1:
        n = 5 if n_initial is None else int(n_initial)
        if n < 2:
            raise ValueError(f"n_initial = {n_initial}: needs at least 2 points")
        coded = [[u] for u in np.linspace(-1, 1, n)]
    elif d == 2:
        coded = [list(c) for c in itertools.product((-1, 0, 1), repeat=2)]
    else:
        coded = []
        for i, j in itertools.combinations(range(d), 2):
            for si, sj in itertools.product((-1, 1), repeat=2):
                c = [0] * d
                c[i], c[j] = si, sj
                coded.append(c)
        coded.append([0] * d)
    pts = []
    for c in coded:
        p = {}
        for f, ui in zip(factors, c):
            lo, hi = bounds[f]
            p[f] = _round_factor(f, lo + (hi - lo) * (ui + 1) / 2)
        pts.append(p)
    return pts


# --------------------------------------------------------------------------- verification
def _verify_stats(rows, feature, sur, point, n_verify):
    vals = np.array([r[feature] for r in rows], dtype=float)
    pred = float(sur.predict([point])[0])
    pooled = float(sur.seed_sd_at([point])[0])
    finite = vals[np.isfinite(vals)]
    mean = float(np.mean(finite)) if finite.size else float("nan")
    sd = float(np.std(finite, ddof=1)) if finite.size >= 2 else float("nan")
    sd_used = np.nanmax([sd, pooled, AGREE_REL_SD_FLOOR * abs(pred)])
    se = sd_used / math.sqrt(max(n_verify, 1))
    agree = bool(finite.size == vals.size and np.isfinite(se)
                 and abs(mean - pred) <= 2 * se)
    return {"prediction": pred, "mean": mean, "sd": sd, "pooled_seed_sd": pooled, "se": se,
            "n": int(vals.size), "n_finite": int(finite.size), "difference": mean - pred,
            "agree": agree}


def _constraint_checks(stats, constraints):
    out = {}
    for feat, op, lim in constraints:
        s = stats[feat]
        m, se = s["mean"], s["se"]
        if op == ">=":
            holds, cons = m >= lim, m - 2 * se >= lim
        else:
            holds, cons = m <= lim, m + 2 * se <= lim
        out[feat] = {"limit": lim, "sense": op, "mean": m, "holds": bool(np.isfinite(m) and holds),
                     "holds_conservative": bool(np.isfinite(m) and np.isfinite(se) and cons)}
    return out


# --------------------------------------------------------------------------- problems
@dataclass
class _Spec:
    problem: str
    objective: str
    sense: str
    constraints: list
    features: list
    eta_feature: str          # the breakage quantity of the constraint
    eta_required: float
    power_limit_W: float
    at_time_s: float


def _infeasibility(study, surs, spec, bounds):
    """Best achievable breakage under the power limit, by the surrogate and in the data;
    and the best data point (seed means) that meets both constraints, if any."""
    eta_f = spec.eta_feature
    power_ok = _solve_mixed(surs, "mean_power_W", "min", [], bounds)
    best_s = None
    if power_ok is not None and power_ok[1] <= spec.power_limit_W:
        r = _solve_mixed(surs, eta_f, "max", [("mean_power_W", "<=", spec.power_limit_W)], bounds)
        if r is not None:
            best_s = {"point": r[0], eta_f: r[1],
                      "mean_power_W": float(surs["mean_power_W"].predict([r[0]])[0])}
    df = study.frame().groupby(study.factors)[[eta_f, "mean_power_W"]].mean().reset_index()
    under = df[df["mean_power_W"] <= spec.power_limit_W]
    best_d = None
    if len(under):
        i = under[eta_f].idxmax()
        best_d = {"point": {f: under.loc[i, f].item() for f in study.factors},
                  eta_f: float(under.loc[i, eta_f]), "mean_power_W": float(under.loc[i, "mean_power_W"])}
    feas = under[under[eta_f] >= spec.eta_required]
    data_feasible = None
    if len(feas):
        col = spec.objective
        obj = study.frame().groupby(study.factors)[col].mean().reset_index()
        obj = obj.merge(feas[study.factors], on=study.factors)
        obj = obj[np.isfinite(obj[col])] if np.isfinite(obj[col]).any() else obj
        i = obj[col].idxmin() if np.isfinite(obj[col]).any() else obj.index[0]
        data_feasible = {f: obj.loc[i, f].item() for f in study.factors}
    min_power = None if power_ok is None else {"point": power_ok[0], "mean_power_W": power_ok[1]}
    return best_s, best_d, data_feasible, min_power


def _infeasible_message(spec, bounds, best_s, best_d, min_power, horizon_s):
    if len(bounds) == 1:
        lo, hi = bounds["rotor_speed_rpm"]
        where = f"no rotor speed in [{lo:.0f}, {hi:.0f}] r/min"
    else:
        where = "no design in " + ", ".join(f"{f} [{lo:g}, {hi:g}]" for f, (lo, hi) in bounds.items())
    when = (f"at {spec.at_time_s:g} s" if spec.eta_feature == "eta"
            else f"within the horizon {horizon_s:g} s")
    if best_s is None and min_power is not None and min_power["mean_power_W"] > spec.power_limit_W:
        msg = (f"{where} keeps the mean power <= {spec.power_limit_W:g} W: the lowest is "
               f"{min_power['mean_power_W']:.0f} W at {_fmt_point(min_power['point'])}")
    else:
        msg = f"{where} reaches eta >= {spec.eta_required:g} {when} under {spec.power_limit_W:g} W"
        if best_s is not None:
            msg += (f": the best under the power limit is eta = {best_s[spec.eta_feature]:.3f} "
                    f"at {_fmt_point(best_s['point'])} (surrogate)")
    if best_d is not None:
        msg += (f"; best run under the limit: eta = {best_d[spec.eta_feature]:.3f} at "
                f"{_fmt_point(best_d['point'])} with {best_d['mean_power_W']:.0f} W (seed mean)")
    else:
        msg += "; no run stayed under the power limit"
    return msg


def _verify_point(study, surs, spec, point, quantities, constraints, seeds_verify, r):
    """Run ``point`` with the verification seeds and compare with the surrogates: the
    round record's prediction, verification statistics, agreement and constraint checks."""
    vrows = study.run([point], seeds_verify, "verify", r)
    fresh = all(row["role"] == "verify" and row["round"] == r for row in vrows)
    stats = {f: _verify_stats(vrows, f, surs[f], point, len(seeds_verify)) for f in quantities}
    checks = _constraint_checks(stats, constraints)
    agreed = all(s["agree"] for s in stats.values())
    return {"prediction": {f: s["prediction"] for f, s in stats.items()},
            "verification": {f: {k: s[k] for k in ("mean", "sd", "se", "n", "n_finite",
                                                   "pooled_seed_sd", "difference", "agree")}
                             for f, s in stats.items()},
            "agreed": agreed, "fresh_verification": fresh, "constraints_in_simulation": checks,
            "constraints_hold": all(c["holds"] for c in checks.values()),
            "constraints_hold_conservative": all(c["holds_conservative"] for c in checks.values())}


def _run_problem(study, spec, bounds, seeds_fit, seeds_verify, max_rounds, backoff, out_dir,
                 settings, initial_points):
    """The fit - solve - verify - refine loop shared by the speed, fastest and design
    problems; returns the result dict or raises ``Infeasible``.

    Round 1 fits every run unweighted and searches the whole box. After a disagreement the
    next round fits with the runs weighted around the last optimum (radius 0.5 in coded
    units, halved each further disagreement down to 0.15) and searches that neighbourhood
    (+- 2 radii), falling back to the unweighted fit over the whole box when it has no
    feasible point: a global quadratic cannot become exact near the optimum however many
    runs are added there, a locally weighted one can.

    When the surrogate has no feasible point, the best it can do under the power limit (the
    highest eta, or the lowest power if even that limit cannot be met) is run with the
    verification seeds. The request is declared infeasible only when the simulation
    confirms it there (agreement, and no run so far meets both constraints on its seed
    mean); otherwise that point or the run that met the constraints is refined like an
    optimum.
    """
    study.run(initial_points, seeds_fit, "fit", 1)
    rounds, notes = [], []
    results = []                     # (round record, surrogates) of every solved round
    centre = radius = None           # the weighted refit after a disagreement
    n_verify = len(seeds_verify)
    for r in range(1, max_rounds + 1):
        n_pts = 0
        rnotes = []                      # this round's fit notes
        if spec.objective == "time_to_reach_s":
            reach = [row for row in study.rows if np.isfinite(row["time_to_reach_s"])]
            n_never = len(study.rows) - len(reach)
            if n_never:
                rnotes.append(f"{n_never} of {len(study.rows)} runs never reached "
                             f"eta >= {spec.eta_required:g} within the horizon "
                             f"{study.horizon_s:g} s: the time surrogate is fitted on the runs "
                             f"that did, and the predicted eta at the horizon must reach the "
                             f"target")
            n_pts = len({study._key(row["point"]) for row in reach})
        feats = [f for f in spec.features if f != "time_to_reach_s" or n_pts >= 2]
        surs_all = study.fit(feats)
        surs, fit_text = surs_all, "all runs, unweighted; search over the bounds"
        sol = None
        if centre is not None and spec.objective in surs_all:
            c = centre
            n_terms = len(quadratic_terms(len(bounds)))
            for _ in range(8):          # moving least squares: re-centre on the candidate
                rho = _local_radius(study, c, n_terms, radius)
                surs_c = study.fit(feats, c, rho)
                box = _trust_box(c, rho, bounds)
                sol_c = _solve_mixed(surs_c, spec.objective, spec.sense, spec.constraints, box,
                                     backoff, n_verify)
                if sol_c is None:
                    break
                sol, surs = sol_c, surs_c
                fit_text = (f"runs weighted around {_fmt_point(c)} (radius {rho:.3g} coded); "
                            "search over " + ", ".join(f"{f} [{lo:g}, {hi:g}]"
                                                       for f, (lo, hi) in box.items()))
                moved = _coded_distance(sol_c[0], c, bounds)
                c = sol_c[0]
                if moved < 0.01:
                    break
        if sol is None and spec.objective in surs_all:
            if centre is not None:
                fit_text = "all runs, unweighted (no feasible point near the last optimum)"
            surs = surs_all
            sol = _solve_mixed(surs, spec.objective, spec.sense, spec.constraints, bounds,
                               backoff, n_verify)
        rnotes.extend(f"{s.name}: {n}" for s in surs.values() for n in s.notes)

        if sol is None:                      # infeasible by the surrogate: check it
            surs = surs_all
            best_s, best_d, data_feas, min_power = _infeasibility(study, surs, spec, bounds)
            probe = None
            if best_s is not None:
                probe = best_s["point"]
            elif min_power is not None:
                probe = min_power["point"]
            rd = {"round": r, "surrogate_fit": fit_text, "relaxed_optimum": None,
                  "notes": rnotes}
            confirmed = False
            if data_feas is None and probe is not None:
                probe = {f: _round_factor(f, v) for f, v in probe.items()}
                quantities = [spec.eta_feature, "mean_power_W"]
                rd.update(optimum=probe, **_verify_point(study, surs, spec, probe, quantities,
                                                         spec.constraints, seeds_verify, r))
                confirmed = rd["agreed"]
                if rd["constraints_hold"]:
                    data_feas, confirmed = probe, False
                rd["status"] = ("infeasible by the surrogate, confirmed by the simulation at "
                                "its best point" if confirmed else
                                "infeasible by the surrogate, not confirmed: refining")
            elif data_feas is not None:
                rd.update(optimum=data_feas, status="infeasible by the surrogate, but a run met "
                          "the constraints: refining around it")
            rd["n_evaluations"] = study.n_evaluations
            rounds.append(rd)
            target = data_feas if data_feas is not None else probe
            if not confirmed and target is not None and r < max_rounds:
                study.run(_refinement_points(target, bounds), seeds_fit, "fit", r + 1)
                centre = target
                radius = 0.5 if radius is None else max(radius * 0.7, 0.15)
                continue
            best_s, best_d, data_feas, min_power = _infeasibility(study, surs, spec, bounds)
            msg = _infeasible_message(spec, bounds, best_s, best_d, min_power, study.horizon_s)
            if "verification" in rd:
                power_case = best_s is None
                v = rd["verification"]["mean_power_W" if power_case else spec.eta_feature]
                sd = v["sd"] if v["sd"] is not None and math.isfinite(v["sd"]) else 0.0
                what = (f"a mean power of {v['mean']:.0f} +- {sd:.0f} W" if power_case
                        else f"eta = {v['mean']:.3f} +- {sd:.3f}")
                msg += (f"; the simulation at {_fmt_point(rd['optimum'])} gives {what} "
                        f"({'agrees' if v['agree'] else 'does not agree'} with the surrogate)")
            if data_feas is not None:
                msg += (f" (but a run at {_fmt_point(data_feas)} met the constraints on its "
                        f"seed mean: the surrogate found no feasible point in {max_rounds} rounds)")
            elif not confirmed:
                msg += f" (not confirmed by the simulation within {max_rounds} rounds)"
            details = _jsonable({
                "problem": spec.problem, "status": "infeasible", "message": msg,
                "settings": settings, "best_surrogate": best_s, "best_data": best_d,
                "min_power": min_power, "data_feasible_point": data_feas,
                "confirmed_by_simulation": confirmed, "rounds": rounds,
                "n_rounds": len(rounds), "notes": notes + rnotes,
                "n_evaluations": study.n_evaluations, "n_evaluate_calls": study.n_calls,
                "surrogates": {k: s.to_dict() for k, s in surs.items()}})
            if out_dir is not None:
                details["files"] = _write_outputs(study, spec, details, surs, None, out_dir)
            raise Infeasible(details)

        point, value, relaxed = sol
        point = {f: _round_factor(f, v) for f, v in point.items()}
        quantities = [spec.objective] + [c[0] for c in spec.constraints]
        rd = {"round": r, "optimum": point, "relaxed_optimum": relaxed,
              **_verify_point(study, surs, spec, point, quantities, spec.constraints,
                              seeds_verify, r),
              "surrogate_models": {k: s.model for k, s in surs.items()},
              "surrogate_fit": fit_text, "notes": rnotes, "n_evaluations": study.n_evaluations}
        rd["status"] = "agree" if rd["agreed"] else "disagree"
        rd["constraint_backoff"] = backoff
        rounds.append(rd)
        results.append((rd, surs))
        if rd["agreed"]:
            if rd["constraints_hold"] or r == max_rounds or backoff <= 0:
                break
            # a back-off was asked for (the simulation must meet the constraints), the
            # surrogate agrees within the noise, yet the verification mean breaks a
            # constraint: re-solve (the verification runs join the fit) with the back-off
            # raised by the excess in standard errors, at least one
            excess = max((abs(c["mean"] - c["limit"]) / rd["verification"][f]["se"]
                          for f, c in rd["constraints_in_simulation"].items()
                          if not c["holds"] and rd["verification"][f]["se"] > 0), default=0.0)
            backoff = backoff + max(1.0, float(excess))
            rd["status"] = "agree, constraint not met in the simulation: backing off"
            notes.append(f"round {r}: the surrogate agreed but a constraint failed on the "
                         f"verification mean; constraint back-off raised to {backoff:g} "
                         "standard errors")
            continue
        if r < max_rounds:
            n_before = study.n_evaluations
            study.run(_refinement_points(point, bounds), seeds_fit, "fit", r + 1)
            if not rd["fresh_verification"] and study.n_evaluations == n_before:
                notes.append(f"round {r}: the optimum and its refinement points were all run "
                             "before: no new information, stopped")
                break
            centre = point
            radius = 0.5 if radius is None else max(radius * 0.7, 0.15)
    if not results:
        raise RuntimeError(f"{spec.problem}: no round produced a solution")
    # the last round that agreed and met the constraints, else the last that agreed, else
    # the last: a later round can disagree (a refit moves), and must not undo a verified one
    rd, surs = next((x for x in reversed(results) if x[0]["agreed"] and x[0]["constraints_hold"]),
                    next((x for x in reversed(results) if x[0]["agreed"]), results[-1]))
    if rd is not results[-1][0]:
        notes.append(f"the result is round {rd['round']}'s, the last that "
                     f"{'agreed and met the constraints' if rd['constraints_hold'] else 'agreed'}")
    status = "verified" if rd["agreed"] else "unverified"
    agree_text = ("surrogate and simulation agree" if rd["agreed"] else
                  f"surrogate and simulation still disagree after {len(rounds)} rounds")
    margin = "" if rd["constraints_hold_conservative"] else ", not with a 2-standard-error margin"
    msg = (f"{spec.problem}: {_fmt_point(rd['optimum'])}; {agree_text}; constraints "
           f"{'hold' if rd['constraints_hold'] else 'do NOT hold'} in the simulation (seed "
           f"mean){margin}; {study.n_evaluations} simulation runs")
    out = _jsonable({
        "problem": spec.problem, "status": status, "message": msg, "settings": settings,
        "optimum": rd["optimum"], "relaxed_optimum": rd["relaxed_optimum"],
        "prediction": rd["prediction"], "verification": rd["verification"],
        "agreed": rd["agreed"], "constraints_hold": rd["constraints_hold"],
        "constraints_hold_conservative": rd["constraints_hold_conservative"],
        "rounds": rounds, "n_rounds": len(rounds), "n_evaluations": study.n_evaluations,
        "n_evaluate_calls": study.n_calls, "notes": notes + rd["notes"],
        "surrogates": {k: s.to_dict() for k, s in surs.items()}})
    if out_dir is not None:
        out["files"] = _write_outputs(study, spec, out, surs, rd["optimum"], out_dir)
    return out


def _speed_settings(name, rpm_bounds, at_time_s, eta_required, power_limit_W, seeds_fit,
                    seeds_verify, n_initial, max_rounds, backoff):
    return {"problem": name, "bounds": {"rotor_speed_rpm": list(map(float, rpm_bounds))},
            "at_time_s": at_time_s, "eta_required": eta_required, "power_limit_W": power_limit_W,
            "seeds_fit": list(seeds_fit), "seeds_verify": list(seeds_verify),
            "n_initial": n_initial, "max_rounds": max_rounds, "constraint_backoff": backoff}


def _speed_points(rpm_bounds, n_initial, initial_points):
    if initial_points is not None:
        pts = [{"rotor_speed_rpm": float(p["rotor_speed_rpm"] if isinstance(p, dict) else p)}
               for p in initial_points]
        lo, hi = rpm_bounds
        for p in pts:
            if not lo <= p["rotor_speed_rpm"] <= hi:
                raise ValueError(f"initial_points: {p['rotor_speed_rpm']} r/min is outside "
                                 f"rpm_bounds [{lo}, {hi}]")
        if len(pts) < 2:
            raise ValueError("initial_points: at least 2 speeds are needed")
        return pts
    if int(n_initial) != n_initial or n_initial < 2:
        raise ValueError(f"n_initial = {n_initial}: must be an integer >= 2")
    return initial_design({"rotor_speed_rpm": rpm_bounds}, n_initial)


def optimise_speed(evaluate, rpm_bounds=(1500.0, 3600.0), at_time_s=0.2, eta_required=0.6,
                   power_limit_W=1500.0, seeds_fit=(0, 1), seeds_verify=(100, 101),
                   n_initial=5, max_rounds=3, out_dir=None, initial_points=None,
                   constraint_backoff=0.0) -> dict:
    """Rotor speed of least specific energy (kWh/t at ``at_time_s``) subject to
    eta(at_time_s) >= eta_required and mean power over [0, at_time_s] <= power_limit_W.

    ``initial_points`` (speeds) replaces the evenly spaced initial design of ``n_initial``
    speeds. ``constraint_backoff`` tightens the surrogate constraints by that many standard
    errors of the verification mean (0: the plain problem; 2: the constraints should then
    also hold in the verification, at some cost in energy). Raises ``Infeasible``.
    """
    return _speed_problem(
        evaluate, ("optimise_speed", "specific_energy_kWh_t", "min", "eta"), rpm_bounds,
        at_time_s, eta_required, power_limit_W, seeds_fit, seeds_verify, n_initial, max_rounds,
        out_dir, initial_points, constraint_backoff)


def _speed_problem(evaluate, what, rpm_bounds, at_time_s, eta_required, power_limit_W,
                   seeds_fit, seeds_verify, n_initial, max_rounds, out_dir, initial_points,
                   constraint_backoff):
    """The speed-only problems: ``what`` = (name, objective feature, sense, eta feature)."""
    name, objective, sense, eta_feature = what
    rpm_bounds = tuple(map(float, rpm_bounds))
    bounds = _check_bounds({"rotor_speed_rpm": rpm_bounds})
    seeds_fit, seeds_verify = _check_common(at_time_s, eta_required, power_limit_W, seeds_fit,
                                            seeds_verify, max_rounds)
    pts = _speed_points(rpm_bounds, n_initial, initial_points)
    spec = _Spec(name, objective, sense,
                 [(eta_feature, ">=", eta_required), ("mean_power_W", "<=", power_limit_W)],
                 [objective, eta_feature, "mean_power_W"], eta_feature, eta_required,
                 power_limit_W, at_time_s)
    study = Study(evaluate, bounds, at_time_s, eta_required)
    settings = _speed_settings(spec.problem, rpm_bounds, at_time_s, eta_required, power_limit_W,
                               seeds_fit, seeds_verify, n_initial, max_rounds, constraint_backoff)
    return _run_problem(study, spec, bounds, seeds_fit, seeds_verify, max_rounds,
                        constraint_backoff, out_dir, settings, pts)


def fastest_speed(evaluate, rpm_bounds=(1500.0, 3600.0), at_time_s=0.2, eta_required=0.6,
                  power_limit_W=1500.0, seeds_fit=(0, 1), seeds_verify=(100, 101),
                  n_initial=5, max_rounds=3, out_dir=None, initial_points=None,
                  constraint_backoff=0.0) -> dict:
    """Rotor speed that reaches eta_required soonest, with the mean power over
    [0, at_time_s] <= power_limit_W.

    Runs that never reach the target within the horizon have no time: the time surrogate is
    fitted on the runs that do, and the optimiser must also keep the predicted eta at the
    horizon >= eta_required, so it cannot pick a speed where the target is only reached by
    extrapolation (both are said in ``notes``). A verification run that never reaches the
    target makes the round disagree. Raises ``Infeasible``.
    """
    return _speed_problem(
        evaluate, ("fastest_speed", "time_to_reach_s", "min", "eta_horizon"), rpm_bounds,
        at_time_s, eta_required, power_limit_W, seeds_fit, seeds_verify, n_initial, max_rounds,
        out_dir, initial_points, constraint_backoff)


def optimise_design(evaluate, bounds=None, at_time_s=0.2, eta_required=0.6,
                    power_limit_W=1500.0, seeds_fit=(0, 1), seeds_verify=(100, 101),
                    max_rounds=3, out_dir=None, initial_points=None,
                    constraint_backoff=0.0) -> dict:
    """Speed and design (hammer_count, tip_clearance_m by default) of least specific energy
    under the same constraints as ``optimise_speed``.

    Initial design: ``initial_design(bounds)`` (Box-Behnken + centre, 13 points for the three
    factors, each on 3 levels; hammer_count on 2, 5, 8 for the default bounds). hammer_count
    is an integer: the relaxed problem is solved, then re-solved with it fixed at the
    neighbouring integers, and the best of those is verified. Raises ``Infeasible``.
    """
    bounds = _check_bounds(dict(DEFAULT_DESIGN_BOUNDS if bounds is None else bounds))
    seeds_fit, seeds_verify = _check_common(at_time_s, eta_required, power_limit_W, seeds_fit,
                                            seeds_verify, max_rounds)
    pts = initial_design(bounds) if initial_points is None else [dict(p) for p in initial_points]
    spec = _Spec("optimise_design", "specific_energy_kWh_t", "min",
                 [("eta", ">=", eta_required), ("mean_power_W", "<=", power_limit_W)],
                 ["specific_energy_kWh_t", "eta", "mean_power_W"], "eta", eta_required,
                 power_limit_W, at_time_s)
    study = Study(evaluate, bounds, at_time_s, eta_required)
    settings = {"problem": spec.problem, "bounds": {f: list(b) for f, b in bounds.items()},
                "at_time_s": at_time_s, "eta_required": eta_required,
                "power_limit_W": power_limit_W, "seeds_fit": seeds_fit,
                "seeds_verify": seeds_verify, "initial_design": "box-behnken + centre"
                if initial_points is None else "given", "n_initial": len(pts),
                "max_rounds": max_rounds, "constraint_backoff": constraint_backoff}
    return _run_problem(study, spec, bounds, seeds_fit, seeds_verify, max_rounds,
                        constraint_backoff, out_dir, settings, pts)


def pareto_front(evaluate, rpm_bounds=(1500.0, 3600.0), at_time_s=0.2, power_limit_W=1500.0,
                 eta_levels=None, n_levels=8, seeds_fit=(0, 1), seeds_verify=(100, 101),
                 n_initial=5, out_dir=None) -> pd.DataFrame:
    """Trade-off between specific energy and breakage rate at ``at_time_s`` under the power
    limit, by an epsilon-constraint sweep: for each level of eta_required, the surrogate
    optimum of ``optimise_speed``'s problem (one fit on the initial design, no refinement).

    Default levels: ``n_levels`` from the eta of the unconstrained energy optimum (below it
    the constraint does not bind and the front is one point) to the highest eta the
    surrogate reaches under the power limit. The end points and the middle are run with
    ``seeds_verify`` (``verified`` column). Returns the table (one row per level; infeasible
    levels have status "infeasible"); ``attrs["result"]`` holds the JSON-able summary.
    """
    rpm_bounds = tuple(map(float, rpm_bounds))
    bounds = _check_bounds({"rotor_speed_rpm": rpm_bounds})
    seeds_fit, seeds_verify = _check_common(at_time_s, 0.5, power_limit_W, seeds_fit,
                                            seeds_verify, 1)
    if eta_levels is None and (int(n_levels) != n_levels or n_levels < 2):
        raise ValueError(f"n_levels = {n_levels}: must be an integer >= 2")
    if eta_levels is not None:
        eta_levels = [float(e) for e in eta_levels]
        if not eta_levels or any(not 0 < e < 1 for e in eta_levels):
            raise ValueError(f"eta_levels = {eta_levels}: each level must be in (0, 1)")
    study = Study(evaluate, bounds, at_time_s, 0.5)
    study.run(_speed_points(rpm_bounds, n_initial, None), seeds_fit, "fit", 1)
    surs = study.fit(["specific_energy_kWh_t", "eta", "mean_power_W"])
    notes = [f"{s.name}: {n}" for s in surs.values() for n in s.notes]
    plim = [("mean_power_W", "<=", power_limit_W)]
    free = _solve_mixed(surs, "specific_energy_kWh_t", "min", plim, bounds)
    top = _solve_mixed(surs, "eta", "max", plim, bounds)
    if eta_levels is None:
        if free is None or top is None:
            lo, hi = bounds["rotor_speed_rpm"]
            raise Infeasible(_jsonable({
                "problem": "pareto_front", "status": "infeasible", "n_evaluations": study.n_evaluations,
                "message": f"no rotor speed in [{lo:.0f}, {hi:.0f}] r/min keeps the mean power "
                           f"<= {power_limit_W:g} W (surrogate): no front to sweep"}))
        e_lo = float(surs["eta"].predict([free[0]])[0])
        e_hi = top[1] - 1e-4 * max(top[1] - e_lo, 1e-3)
        eta_levels = list(np.linspace(e_lo, max(e_hi, e_lo), int(n_levels)))
        notes.append(f"levels from eta = {e_lo:.3f} (unconstrained energy optimum at "
                     f"{_fmt_point(free[0])}) to {top[1]:.3f} (highest under {power_limit_W:g} W)")
    rows, prev = [], None
    for lev in eta_levels:
        sol = _solve_mixed(surs, "specific_energy_kWh_t", "min",
                           [("eta", ">=", lev)] + plim, bounds)
        row = {"eta_required": lev}
        if sol is None:
            row.update(status="infeasible")
        else:
            pt = {f: _round_factor(f, v) for f, v in sol[0].items()}
            row.update(status="optimal", **pt,
                       pred_specific_energy_kWh_t=float(surs["specific_energy_kWh_t"].predict([sol[0]])[0]),
                       pred_eta=float(surs["eta"].predict([sol[0]])[0]),
                       pred_mean_power_W=float(surs["mean_power_W"].predict([sol[0]])[0]))
        rows.append(row)
    df = pd.DataFrame(rows)
    for c in ("rotor_speed_rpm", "pred_specific_energy_kWh_t", "pred_eta", "pred_mean_power_W"):
        if c not in df:
            df[c] = np.nan
    df["verified"] = False
    for c in ("sim_specific_energy_kWh_t_mean", "sim_specific_energy_kWh_t_sd", "sim_eta_mean",
              "sim_eta_sd", "sim_mean_power_W_mean", "sim_mean_power_W_sd"):
        df[c] = np.nan
    df["agree"] = None
    ok = list(df.index[df["status"] == "optimal"])
    pick = sorted({ok[0], ok[len(ok) // 2], ok[-1]}) if ok else []
    for i in pick:
        pt = {f: df.loc[i, f].item() for f in bounds}
        vrows = study.run([pt], seeds_verify, "verify", 1)
        agree = True
        for f in ("specific_energy_kWh_t", "eta", "mean_power_W"):
            s = _verify_stats(vrows, f, surs[f], pt, len(seeds_verify))
            df.loc[i, f"sim_{f}_mean"], df.loc[i, f"sim_{f}_sd"] = s["mean"], s["sd"]
            agree &= s["agree"]
        df.loc[i, "verified"] = True
        df.loc[i, "agree"] = bool(agree)
    result = _jsonable({"problem": "pareto_front", "status": "ok", "settings": {
        "bounds": {"rotor_speed_rpm": list(rpm_bounds)}, "at_time_s": at_time_s,
        "power_limit_W": power_limit_W, "eta_levels": list(eta_levels), "seeds_fit": seeds_fit,
        "seeds_verify": seeds_verify, "n_initial": n_initial},
        "front": df.to_dict(orient="records"), "n_evaluations": study.n_evaluations,
        "n_evaluate_calls": study.n_calls, "notes": notes,
        "surrogates": {k: s.to_dict() for k, s in surs.items()}})
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        df.to_csv(out / "pareto.csv", index=False)
        _plot_pareto(df, study, surs, power_limit_W, out / "pareto.png")
        study.frame().to_csv(out / "pareto_evaluations.csv", index=False)
        result["files"] = [str(out / n) for n in ("pareto.json", "pareto.csv", "pareto.png",
                                                   "pareto_evaluations.csv", "report.md")]
        (out / "pareto.json").write_text(json.dumps(result, indent=2))
        _write_report_section(out, "pareto_front", _pareto_markdown(df, result))
    df.attrs["result"] = result
    return df


# --------------------------------------------------------------------------- outputs
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _write_outputs(study, spec, result, surs, optimum, out_dir) -> list:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = spec.problem
    files = [out / f"{name}.json", out / f"{name}_evaluations.csv", out / f"{name}.png",
             out / "report.md"]
    study.frame().to_csv(files[1], index=False)
    if len(study.factors) == 1:
        _plot_speed(study, spec, surs, optimum, files[2])
    else:
        _plot_design(study, spec, surs, optimum, files[2])
    _write_report_section(out, name, _problem_markdown(spec, result))
    result = dict(result, files=[str(f) for f in files])
    files[0].write_text(json.dumps(_jsonable(result), indent=2))
    return [str(f) for f in files]


def _plot_speed(study, spec, surs, optimum, path):
    """The surrogates against speed with the runs (seed mean +- sd), the verification runs,
    the constraint limits and the optimum."""
    plt = _plt()
    feats = [spec.objective] + [c[0] for c in spec.constraints]
    lo, hi = study.bounds["rotor_speed_rpm"]
    grid = np.linspace(lo, hi, 200)
    df = study.frame()
    fig, axs = plt.subplots(1, len(feats), figsize=(4.6 * len(feats), 4.0))
    for ax, f in zip(axs, feats):
        for role, colour, mk in (("fit", "tab:blue", "o"), ("verify", "tab:red", "s")):
            d = df[df["role"] == role].groupby("rotor_speed_rpm")[f].agg(["mean", "std"]).reset_index()
            if len(d):
                ax.errorbar(d["rotor_speed_rpm"], d["mean"], yerr=d["std"].fillna(0), fmt=mk,
                            color=colour, ms=4, capsize=3, label=f"runs ({role}), mean +- sd")
        if f in surs:
            ax.plot(grid, surs[f].predict(grid[:, None]), color="k", lw=1.2,
                    label=f"surrogate ({surs[f].model})")
        for cf, op, lim in spec.constraints:
            if cf == f:
                ax.axhline(lim, color="tab:orange", ls="--", lw=1, label=f"limit {op} {lim:g}")
        if f == "time_to_reach_s" and np.isfinite(study.horizon_s):
            ax.axhline(study.horizon_s, color="gray", ls=":", lw=1,
                       label=f"horizon {study.horizon_s:g} s (no runs beyond)")
        if optimum is not None:
            ax.axvline(optimum["rotor_speed_rpm"], color="tab:green", lw=1,
                       label=f"optimum {optimum['rotor_speed_rpm']:.0f} r/min")
        ax.set_xlabel("rotor speed (r/min)")
        ax.set_ylabel(LABELS[f])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle(f"{spec.problem}: surrogates and runs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_design(study, spec, surs, optimum, path):
    """Objective surrogate against speed for each hammer count at the optimum's other
    factors (the clearance), solid where the surrogate constraints hold."""
    plt = _plt()
    lo, hi = study.bounds["rotor_speed_rpm"]
    grid = np.linspace(lo, hi, 200)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    base = optimum if optimum is not None else {f: sum(b) / 2 for f, b in study.bounds.items()}
    if "hammer_count" in study.bounds:
        hlo, hhi = study.bounds["hammer_count"]
        counts = list(range(int(hlo), int(hhi) + 1))
    else:
        counts = [None]
    cmap = plt.get_cmap("viridis")
    for k, h in enumerate(counts):
        X = np.array([[g if f == "rotor_speed_rpm" else (h if f == "hammer_count" and h is not None
                                                         else base[f]) for f in study.factors]
                      for g in grid])
        y = surs[spec.objective].predict(X)
        ok = np.ones(len(grid), bool)
        for f, op, lim in spec.constraints:
            v = surs[f].predict(X)
            ok &= v >= lim if op == ">=" else v <= lim
        colour = cmap(k / max(len(counts) - 1, 1))
        ax.plot(grid, y, ls=":", color=colour, lw=1)
        ax.plot(grid, np.where(ok, y, np.nan), color=colour, lw=1.8,
                label=f"{h} hammers" if h is not None else "surrogate")
    if optimum is not None:
        ax.plot([optimum["rotor_speed_rpm"]], [surs[spec.objective].predict([optimum])[0]], "*",
                color="tab:red", ms=14, label=f"optimum: {_fmt_point(optimum)}")
    extra = ", ".join(f"{f} = {base[f]:g}" for f in study.factors
                      if f not in ("rotor_speed_rpm", "hammer_count"))
    ax.set_xlabel("rotor speed (r/min)")
    ax.set_ylabel(LABELS[spec.objective])
    ax.set_title(f"{spec.problem}: surrogate at {extra} (solid: constraints hold)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_pareto(df, study, surs, power_limit_W, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ok = df[df["status"] == "optimal"]
    ax.plot(ok["pred_eta"], ok["pred_specific_energy_kWh_t"], "o-", color="k", ms=4,
            label="surrogate front")
    v = ok[ok["verified"]]
    if len(v):
        ax.errorbar(v["sim_eta_mean"], v["sim_specific_energy_kWh_t_mean"],
                    xerr=v["sim_eta_sd"].fillna(0), yerr=v["sim_specific_energy_kWh_t_sd"].fillna(0),
                    fmt="s", color="tab:red", capsize=3, label="verified in the simulation (mean +- sd)")
    for _, r in v.iterrows():
        ax.plot([r["pred_eta"], r["sim_eta_mean"]],
                [r["pred_specific_energy_kWh_t"], r["sim_specific_energy_kWh_t_mean"]],
                color="tab:red", lw=0.6, alpha=0.6)
    for _, r in ok.iterrows():
        ax.annotate(f"{r['rotor_speed_rpm']:.0f}", (r["pred_eta"], r["pred_specific_energy_kWh_t"]),
                    fontsize=6, xytext=(3, -8), textcoords="offset points")
    ax.set_xlabel(f"breakage rate eta at {study.at_time_s:g} s")
    ax.set_ylabel(LABELS["specific_energy_kWh_t"])
    ax.set_title(f"Pareto front under {power_limit_W:g} W (labels: r/min)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_report_section(out, name, text):
    """Replace (or append) the problem's section of out/report.md."""
    path = Path(out) / "report.md"
    start, end = f"<!-- section: {name} -->", f"<!-- end: {name} -->"
    old = path.read_text() if path.exists() else "# Mill optimisation\n\n"
    block = f"{start}\n{text.rstrip()}\n{end}\n"
    if start in old and end in old:
        a, b = old.index(start), old.index(end) + len(end)
        new = old[:a] + block.rstrip("\n") + old[b:]
    else:
        new = old.rstrip("\n") + "\n\n" + block
    path.write_text(new)


def _f(x, fmt=".4g"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _problem_markdown(spec, result) -> str:
    lines = [f"## {spec.problem}", ""]
    if result.get("status") == "infeasible":
        lines += [f"**Infeasible**: {result['message']}", "",
                  f"Simulation runs spent: {result['n_evaluations']}."]
        return "\n".join(lines)
    feats = [spec.objective] + [c[0] for c in spec.constraints]
    cons = ", ".join(f"{f} {op} {lim:g}" for f, op, lim in spec.constraints)
    lines += [f"Minimise {spec.objective} subject to {cons} (at {spec.at_time_s:g} s). "
              f"Status: **{result['status']}**; {result['n_evaluations']} simulation runs.", "",
              "| round | optimum | " + " | ".join(f"{f} pred / sim mean +- sd" for f in feats)
              + " | agree | constraints in sim (mean / -2 se) |",
              "|" + "---|" * (4 + len(feats))]
    for rd in result["rounds"]:
        if "prediction" not in rd:
            lines.append(f"| {rd['round']} | {_fmt_point(rd['optimum'])} | "
                         + " | ".join("-" for _ in feats) + f" | - | {rd['status']} |")
            continue
        cells = []
        for f in feats:
            v = rd["verification"][f]
            cells.append(f"{_f(rd['prediction'][f])} / {_f(v['mean'])} +- {_f(v['sd'], '.2g')}")
        lines.append(f"| {rd['round']} | {_fmt_point(rd['optimum'])} | " + " | ".join(cells)
                     + f" | {'yes' if rd['agreed'] else 'no'} | "
                     f"{'yes' if rd['constraints_hold'] else 'no'} / "
                     f"{'yes' if rd['constraints_hold_conservative'] else 'no'} |")
    if result.get("notes"):
        lines += ["", "Notes (last round): " + "; ".join(dict.fromkeys(result["notes"]))]
    return "\n".join(lines)


def _pareto_markdown(df, result) -> str:
    lines = ["## pareto_front", "",
             f"Epsilon-constraint sweep of eta_required; {result['n_evaluations']} simulation runs.", "",
             "| eta required | status | speed (r/min) | SE pred (kWh/t) | eta pred | power pred (W) "
             "| verified: SE / eta / power (mean) | agree |", "|---|---|---|---|---|---|---|---|"]
    for _, r in df.iterrows():
        ver = (f"{_f(r['sim_specific_energy_kWh_t_mean'])} / {_f(r['sim_eta_mean'])} / "
               f"{_f(r['sim_mean_power_W_mean'])}" if r["verified"] else "-")
        lines.append(f"| {r['eta_required']:.3f} | {r['status']} | {_f(r['rotor_speed_rpm'], '.0f')} | "
                     f"{_f(r['pred_specific_energy_kWh_t'])} | {_f(r['pred_eta'])} | "
                     f"{_f(r['pred_mean_power_W'], '.0f')} | {ver} | "
                     f"{'-' if r['agree'] is None else ('yes' if r['agree'] else 'no')} |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- command line
PROBLEMS = ("speed", "fastest", "design", "pareto")


def main(argv=None, evaluate=None) -> int:
    """Run the problems; ``evaluate`` is the seam (None: ``--synthetic`` is required).
    Exit status 0, 3 when a problem is infeasible, 2 on bad arguments."""
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.mill_optimise")
    ap.add_argument("--synthetic", action="store_true",
                    help="use the analytic synthetic mill (no FMU)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--problems", default=",".join(PROBLEMS),
                    help=f"comma-separated subset of {','.join(PROBLEMS)}")
    ap.add_argument("--eta-required", type=float, default=0.6)
    ap.add_argument("--power-limit", type=float, default=1200.0, help="W")
    ap.add_argument("--at-time", type=float, default=0.2, help="s")
    ap.add_argument("--rpm-min", type=float, default=1500.0)
    ap.add_argument("--rpm-max", type=float, default=3600.0)
    ap.add_argument("--max-rounds", type=int, default=3)
    ap.add_argument("--backoff", type=float, default=0.0,
                    help="tighten the surrogate constraints by this many standard errors")
    ap.add_argument("--noise", type=float, default=0.06, help="synthetic mill: relative scatter")
    ap.add_argument("--fmu", default=None, help="the mill FMU (default build/AstragalusHammerMill"
                                                ".fmu, built when missing)")
    ap.add_argument("--direct", action="store_true",
                    help="run the mill's own API (the FMU's code path) instead of the FMU")
    ap.add_argument("--param", action="append",
                    help="NAME=VALUE a fixed FMU parameter for every run (e.g. segment_pool=2)")
    ap.add_argument("--feed-mass", type=float, default=None,
                    help="kg fed per run at 1 kg/s from t = 0 (default: the study's 5 segments)")
    ap.add_argument("--seeds-fit", default="0,1")
    ap.add_argument("--seeds-verify", default="100,101")
    ap.add_argument("--n-initial", type=int, default=5, help="speeds of the initial design")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None, help="dask.distributed scheduler address")
    a = ap.parse_args(argv)
    probs = [p.strip() for p in a.problems.split(",") if p.strip()]
    bad = [p for p in probs if p not in PROBLEMS]
    if bad:
        ap.error(f"--problems: unknown {bad}; choose from {', '.join(PROBLEMS)}")
    fmu_evaluator = evaluate is None and not a.synthetic
    if evaluate is None:
        if a.synthetic:
            evaluate = synthetic_evaluator(noise=a.noise)
        else:  # the FMU (or its code path), every run kept in the store under --out/runs
            from cosim.studies import mill_sweep
            try:
                fixed = {k: v[0] for k, v in mill_sweep._param_arg(a.param).items()}
                design = DEFAULT_DESIGN_BOUNDS if "design" in probs else {}
                mill_sweep.check_study_inputs(
                    [a.rpm_min, a.rpm_max], horizons=[a.at_time],
                    params=dict({k: [v] for k, v in fixed.items()},
                                **{k: list(v) for k, v in design.items() if k != "rotor_speed_rpm"}))
            except ValueError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            kw = {} if a.feed_mass is None else dict(feed_mass_kg=a.feed_mass)
            evaluate = mill_sweep.make_evaluator(a.out, a.at_time, fmu=a.fmu, parameters=fixed,
                                                 direct=a.direct, workers=a.workers,
                                                 scheduler=a.scheduler, **kw)
    seeds = dict(seeds_fit=tuple(int(x) for x in a.seeds_fit.split(",")),
                 seeds_verify=tuple(int(x) for x in a.seeds_verify.split(",")))
    common = dict(at_time_s=a.at_time, eta_required=a.eta_required, power_limit_W=a.power_limit,
                  max_rounds=a.max_rounds, out_dir=a.out, constraint_backoff=a.backoff, **seeds)
    rb = (a.rpm_min, a.rpm_max)
    status = 0
    total = 0
    for p in probs:
        try:
            if p == "speed":
                r = optimise_speed(evaluate, rb, n_initial=a.n_initial, **common)
            elif p == "fastest":
                r = fastest_speed(evaluate, rb, n_initial=a.n_initial, **common)
            elif p == "design":
                r = optimise_design(evaluate, dict(DEFAULT_DESIGN_BOUNDS, rotor_speed_rpm=rb),
                                    **common)
            else:
                df = pareto_front(evaluate, rb, a.at_time, a.power_limit, out_dir=a.out,
                                  n_initial=a.n_initial, **seeds)
                r = df.attrs["result"]
                r["message"] = (f"pareto_front: {int((df['status'] == 'optimal').sum())} levels, "
                                f"{int(df['verified'].sum())} verified; {r['n_evaluations']} runs")
        except Infeasible as e:
            print(f"{p}: infeasible: {e}", file=sys.stderr)
            total += e.details.get("n_evaluations", 0)
            status = 3
            continue
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        total += r["n_evaluations"]
        print(r["message"])
    print(f"{total} simulation runs in all; outputs in {a.out}")
    if fmu_evaluator:
        from cosim.studies import mill_sweep
        mill_sweep.write_provenance(
            Path(a.out) / "optimise_provenance.json", "mill_optimise", dict(vars(a)),
            None if a.direct else Path(a.fmu or mill_sweep.FMU_DEFAULT),
            {k: v[0] for k, v in mill_sweep._param_arg(a.param).items()})
    return status


if __name__ == "__main__":
    from cosim.fmu_driver import exit_after_fmu
    exit_after_fmu(main())
