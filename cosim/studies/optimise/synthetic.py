"""An analytic stand-in for the mill with its physics' shape (tests, ``--synthetic``)."""
from __future__ import annotations

import math
import zlib

import numpy as np

from cosim.studies.optimise.features import DEFAULT_HAMMER_COUNT, DEFAULT_TIP_CLEARANCE_M, FED_MASS_KG, REFERENCE_RPM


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
