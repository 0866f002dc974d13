"""The study: every run so far (factors, seeds, features) through the ``evaluate`` seam,
and the checks of its settings."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from cosim.studies.optimise.features import (FEATURES, INTEGER_FACTORS, TRANSFORMS, _round_factor,
                                             record_features)
from cosim.studies.optimise.surrogate import fit_surrogate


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
