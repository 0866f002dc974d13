"""Derringer-Suich desirability optimisation of fitted response surfaces (CasADi + IPOPT).

Individual desirabilities (L, U: lower/upper limits, T: target, w: weights)::

    maximise   d = 0 below L, ((y - L)/(U - L))^w on [L, U], 1 above U
    minimise   d = 1 below L, ((U - y)/(U - L))^w on [L, U], 0 above U
    target     d = ((y - L)/(T - L))^w_low on [L, T], ((U - y)/(U - T))^w_high on [T, U], 0 outside
    in_range   a constraint L <= y <= U (d = 1 inside, 0 outside; like Design-Expert it does
               not enter the overall desirability)

Overall: D = (prod d_i^r_i)^(1/sum r_i) with importances r_i.

Why two phases. D is not smooth: a target goal has a kink at T, max/min goals kinks at
the limits, and D = 0 on a whole region where a gradient method has nothing to follow. So:

1. *Steering* (smooth, defined everywhere): minimise sum r_i g_i(y_i) with a piecewise
   quadratic deviation g (C1: for a target ((y-T)/(T-L))^2 below T and ((y-T)/(U-T))^2
   above; for maximise (max(0, U-y)/(U-L))^2; for minimise (max(0, y-L)/(U-L))^2), with
   in-range goals as constraints. When all targets can be met this already gives D = 1.
2. *Exact* (from each phase-1 point with D > 0): maximise log D in epigraph form, which is
   smooth and exact: ``log d_target = min(w_low log((y-L)/(T-L)), w_high log((U-y)/(U-T)))``
   and ``log d_max = min(0, w log((y-L)/(U-L)))`` etc., so we maximise sum r_i t_i subject to
   t_i <= each branch (and t_i <= 0). This handles trade-offs between goals properly.

Both run from several Latin-hypercube starts; the true (non-smooth) D is evaluated at every
end point, and the best distinct solutions are returned with the 95 % prediction intervals of
each response (statsmodels ``get_prediction``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from cosim.calibration.analysis import AnalysisError, FitResult

GOAL_KINDS = ("target", "maximise", "minimise", "in_range")


class DesirabilityError(AnalysisError):
    pass


@dataclass
class Goal:
    """Goal of one response. ``low``/``high`` default to the response's range in the fit's data."""

    response: str
    kind: str
    target: float | None = None
    low: float | None = None
    high: float | None = None
    weight: float = 1.0
    weight_high: float | None = None  # upper-side weight of a target goal (default: weight)
    importance: float = 1.0

    def __post_init__(self):
        aliases = {"maximize": "maximise", "minimize": "minimise", "max": "maximise",
                   "min": "minimise", "range": "in_range", "in-range": "in_range"}
        self.kind = aliases.get(self.kind, self.kind)
        if self.kind not in GOAL_KINDS:
            raise DesirabilityError(f"goal of {self.response}: kind must be one of {GOAL_KINDS}, not {self.kind!r}")
        if self.kind == "target" and self.target is None:
            raise DesirabilityError(f"goal of {self.response}: a target goal needs a target value")
        if self.weight <= 0 or (self.weight_high is not None and self.weight_high <= 0) or self.importance <= 0:
            raise DesirabilityError(f"goal of {self.response}: weights and importance must be positive")

    def resolved(self, fit: FitResult) -> "Goal":
        """Copy with limits filled in from the data and checked."""
        y = fit.data[fit.response]
        lo = float(y.min()) if self.low is None else float(self.low)
        hi = float(y.max()) if self.high is None else float(self.high)
        if not lo < hi:
            raise DesirabilityError(f"goal of {self.response}: lower limit {lo:g} must be below upper limit {hi:g}")
        if self.kind == "target" and not lo < self.target < hi:
            raise DesirabilityError(
                f"goal of {self.response}: target {self.target:g} must lie strictly inside the limits [{lo:g}, {hi:g}]")
        wh = self.weight if self.weight_high is None else self.weight_high
        return Goal(self.response, self.kind, self.target, lo, hi, self.weight, wh, self.importance)

    def d(self, y):
        """Individual desirability (exact, non-smooth) of response value(s) y."""
        y = np.asarray(y, dtype=float)
        L, U = self.low, self.high
        if self.kind == "maximise":
            return np.clip((y - L) / (U - L), 0.0, 1.0) ** self.weight
        if self.kind == "minimise":
            return np.clip((U - y) / (U - L), 0.0, 1.0) ** self.weight
        if self.kind == "in_range":  # tolerance: the NLP meets its constraints to ~1e-8
            tol = 1e-7 * (U - L)
            return ((y >= L - tol) & (y <= U + tol)).astype(float)
        T = self.target
        lower = np.clip((y - L) / (T - L), 0.0, 1.0) ** self.weight
        upper = np.clip((U - y) / (U - T), 0.0, 1.0) ** (self.weight_high or self.weight)
        return np.where(y <= T, lower, upper)


def overall_desirability(goals: Sequence[Goal], values: Mapping[str, float]) -> float:
    """D = (prod d_i^r_i)^(1/sum r_i) over the goals that are not in_range; 0 if an in_range
    constraint is violated."""
    num, den = 0.0, 0.0
    for g in goals:
        d = float(g.d(values[g.response]))
        if g.kind == "in_range":
            if d == 0.0:
                return 0.0
            continue
        if d <= 0.0:
            return 0.0
        num += g.importance * np.log(d)
        den += g.importance
    return float(np.exp(num / den)) if den > 0 else 1.0


@dataclass
class Solution:
    factors: dict
    predicted: dict
    intervals: dict  # response -> (pi_low, pi_high)
    d: dict
    desirability: float
    fixed: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"factors": self.factors, "fixed": self.fixed, "predicted": self.predicted,
                "prediction_interval_95": {k: list(v) for k, v in self.intervals.items()},
                "d": self.d, "desirability": self.desirability}


@dataclass
class OptimisationResult:
    solutions: list[Solution]
    goals: list[Goal]
    bounds: dict
    n_starts: int
    pi_level: float = 0.95

    @property
    def best(self) -> Solution:
        return self.solutions[0]

    def summary_text(self, max_solutions: int = 3) -> str:
        lines = ["Goals:"]
        for g in self.goals:
            extra = f" {g.target:g}" if g.kind == "target" else ""
            lines.append(f"  {g.response:<8} {g.kind}{extra}  limits [{g.low:g}, {g.high:g}]  "
                         f"weight {g.weight:g}  importance {g.importance:g}")
        lines.append("Factor box: " + ", ".join(
            f"{k} {'= ' + format(v[0], 'g') + ' (fixed)' if v[0] == v[1] else f'[{v[0]:g}, {v[1]:g}]'}"
            for k, v in self.bounds.items()))
        for i, s in enumerate(self.solutions[:max_solutions], 1):
            lines.append(f"Solution {i} of {len(self.solutions)}: desirability {s.desirability:.4f}")
            lines.append("  " + "   ".join(
                f"{k} = {v:.6g}{' (fixed)' if k in s.fixed else ''}" for k, v in s.factors.items()))
            for r, y in s.predicted.items():
                lo, hi = s.intervals[r]
                lines.append(f"  {r:<8} predicted {y:12.6g}   {100 * self.pi_level:.0f}% PI [{lo:.6g}, {hi:.6g}]"
                             f"   d = {s.d[r]:.4f}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"goals": [g.__dict__ for g in self.goals], "bounds": {k: list(v) for k, v in self.bounds.items()},
                "n_starts": self.n_starts, "solutions": [s.to_dict() for s in self.solutions]}


def _casadi_response(fit: FitResult, natural: Mapping[str, object]):
    """Symbolic prediction of a fit; ``natural`` maps factor names to CasADi expressions/floats."""
    x = [(natural[f.name] - f.centre) / f.half_range for f in fit.factors]
    y = 0
    for t, b in zip(fit.terms, fit.params):
        term = float(b)
        for i in t:
            term = term * x[i]
        y = y + term
    return y


def optimise_desirability(fits: Mapping[str, FitResult] | Sequence[FitResult], goals: Sequence[Goal],
                          bounds: Mapping[str, tuple] | None = None, fixed: Mapping[str, float] | None = None,
                          n_starts: int = 20, seed: int | None = 0, max_solutions: int = 5,
                          distinct_tol: float = 0.02, alpha: float = 0.05) -> OptimisationResult:
    """Maximise the overall desirability of fitted responses over a box of factor values.

    ``fits``: FitResults (or {response: FitResult}); ``goals``: one :class:`Goal` per response
    to optimise (responses without a goal are still predicted); ``bounds``: {factor: (lo, hi)}
    in natural units (default: each factor's coded -1..+1 range); ``fixed``: {factor: value}.
    ``n_starts`` Latin-hypercube starts (scipy ``qmc.LatinHypercube(seed=seed)``). Solutions
    closer than ``distinct_tol`` (fraction of each factor's box) to a better one are dropped;
    at most ``max_solutions`` are returned, best first, with (1-alpha) prediction intervals.
    """
    import casadi as ca
    from scipy.stats import qmc

    fit_list = list(fits.values()) if isinstance(fits, Mapping) else list(fits)
    by_resp = {f.response: f for f in fit_list}
    goals = [g.resolved(by_resp[g.response]) if g.response in by_resp else None for g in goals]
    if any(g is None for g in goals):
        raise DesirabilityError("a goal names a response without a fitted model")
    if not goals:
        raise DesirabilityError("no goals given")
    fixed = {k: float(v) for k, v in (fixed or {}).items()}
    bounds = {k: (float(v[0]), float(v[1])) for k, v in (bounds or {}).items()}
    factor_order: list[str] = []
    coding = {}
    for f in fit_list:
        for fac in f.factors:
            if fac.name not in coding:
                factor_order.append(fac.name)
                coding[fac.name] = fac
    unknown = (set(bounds) | set(fixed)) - set(coding)
    if unknown:
        raise DesirabilityError(f"bounds/fixed name unknown factor(s): {', '.join(sorted(unknown))}")
    both = set(bounds) & set(fixed)
    if both:
        raise DesirabilityError(f"factor(s) {', '.join(sorted(both))} are both fixed and bounded")
    free = [n for n in factor_order if n not in fixed]
    box = {}
    for n in factor_order:
        if n in fixed:
            box[n] = (fixed[n], fixed[n])
        else:
            lo, hi = bounds.get(n, (coding[n].low, coding[n].high))
            if not lo < hi:
                raise DesirabilityError(f"range of {n}: low {lo:g} must be below high {hi:g}")
            box[n] = (lo, hi)
    if not free:
        raise DesirabilityError("every factor is fixed: nothing to optimise")

    lo = np.array([box[n][0] for n in free])
    span = np.array([box[n][1] - box[n][0] for n in free])
    z = ca.SX.sym("z", len(free))
    natural = {n: fixed[n] for n in fixed}
    for i, n in enumerate(free):
        natural[n] = lo[i] + z[i] * span[i]
    yexpr = {g.response: _casadi_response(by_resp[g.response], natural) for g in goals}
    weights = [g for g in goals if g.kind != "in_range"]

    # ---- phase 1: smooth steering loss
    loss = ca.SX(0)
    for g in goals:
        y, L, U = yexpr[g.response], g.low, g.high
        if g.kind == "target":
            T = g.target
            loss += g.importance * ca.if_else(y < T, ((y - T) / (T - L)) ** 2, ((y - T) / (U - T)) ** 2)
        elif g.kind == "maximise":
            loss += g.importance * (ca.fmax(0, U - y) / (U - L)) ** 2
        elif g.kind == "minimise":
            loss += g.importance * (ca.fmax(0, y - L) / (U - L)) ** 2
    rng_goals = [g for g in goals if g.kind == "in_range"]
    rng_g = [yexpr[g.response] for g in rng_goals]
    rng_lb, rng_ub = [g.low for g in rng_goals], [g.high for g in rng_goals]
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": 1e-12, "ipopt.max_iter": 500}
    nlp1 = {"x": z, "f": loss}
    if rng_goals:
        nlp1["g"] = ca.vertcat(*rng_g)
    solver1 = ca.nlpsol("steer", "ipopt", nlp1, opts)

    # ---- phase 2: exact log-desirability in epigraph form
    t = ca.SX.sym("t", len(weights))
    cons, cl, cu = [], [], []
    for j, g in enumerate(weights):
        y, L, U = yexpr[g.response], g.low, g.high
        if g.kind == "target":
            branches = [g.weight * ca.log((y - L) / (g.target - L)),
                        g.weight_high * ca.log((U - y) / (U - g.target))]
        elif g.kind == "maximise":
            branches = [g.weight * ca.log((y - L) / (U - L))]
        else:
            branches = [g.weight * ca.log((U - y) / (U - L))]
        for b in branches:
            cons.append(b - t[j])
            cl.append(0.0)
            cu.append(np.inf)
    cons += rng_g
    cl += rng_lb
    cu += rng_ub
    rsum = sum(g.importance for g in weights) or 1.0
    obj2 = -sum(g.importance * t[j] for j, g in enumerate(weights)) / rsum
    solver2 = None
    if weights:
        solver2 = ca.nlpsol("desir", "ipopt", {"x": ca.vertcat(z, t), "f": obj2, "g": ca.vertcat(*cons)}, opts)

    def evaluate(zv):
        nat = dict(fixed)
        nat.update({n: float(lo[i] + zv[i] * span[i]) for i, n in enumerate(free)})
        nat = {n: nat[n] for n in factor_order}
        preds = {g.response: float(by_resp[g.response].predict(nat)[0]) for g in goals}
        return nat, preds, overall_desirability(goals, preds)

    starts = qmc.LatinHypercube(d=len(free), seed=seed).random(max(1, int(n_starts)))
    candidates = []
    for z0 in starts:
        s1 = solver1(x0=z0, lbx=0.0, ubx=1.0, **({"lbg": rng_lb, "ubg": rng_ub} if rng_goals else {}))
        z1 = np.clip(np.asarray(s1["x"]).ravel(), 0.0, 1.0)
        nat, preds, D1 = evaluate(z1)
        best = (D1, -float(s1["f"]), z1)
        if solver2 is not None and 0.0 < D1 < 1.0 - 1e-9:
            t0 = [float(np.log(max(g.d(preds[g.response]), 1e-300))) - 1e-6 for g in weights]
            s2 = solver2(x0=np.concatenate([z1, t0]), lbx=[0.0] * len(free) + [-50.0] * len(weights),
                         ubx=[1.0] * len(free) + [0.0] * len(weights), lbg=cl, ubg=cu)
            z2 = np.clip(np.asarray(s2["x"]).ravel()[: len(free)], 0.0, 1.0)
            D2 = evaluate(z2)[2]
            if D2 > D1:
                best = (D2, -float(s1["f"]), z2)
        candidates.append(best)

    candidates.sort(key=lambda c: (-c[0], -c[1]))
    kept: list = []
    for D, _, zv in candidates:
        if all(np.max(np.abs(zv - k[1])) > distinct_tol for k in kept):
            kept.append((D, zv))
        if len(kept) >= max_solutions:
            break
    solutions = []
    for D, zv in kept:
        nat, preds, _ = evaluate(zv)
        intervals, allpred = {}, {}
        for f in fit_list:
            pi = f.predict_interval(nat, alpha=alpha).iloc[0]
            allpred[f.response] = float(pi.predicted)
            intervals[f.response] = (float(pi.pi_low), float(pi.pi_high))
        dvals = {g.response: float(g.d(allpred[g.response])) for g in goals}
        solutions.append(Solution(nat, allpred, intervals, dvals, float(D), sorted(fixed)))
    return OptimisationResult(solutions, goals, box, int(n_starts), 1 - alpha)


def solutions_table(result: OptimisationResult) -> pd.DataFrame:
    """All returned solutions as one table (factors, predictions, PI, desirability)."""
    rows = []
    for s in result.solutions:
        row = dict(s.factors)
        for r, y in s.predicted.items():
            row[r] = y
            row[f"{r}_pi_low"], row[f"{r}_pi_high"] = s.intervals[r]
        row["desirability"] = s.desirability
        rows.append(row)
    return pd.DataFrame(rows)
