"""Response surfaces of noisy runs: quadratic terms in coded factors, least squares,
residual and pooled seed sd."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cosim.studies.optimise.features import _num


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
