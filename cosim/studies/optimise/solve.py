"""casadi ``Opti`` + IPOPT on the surrogates (several starts, integer factors fixed at
neighbouring integers), trust boxes and refinement points, the initial designs."""
from __future__ import annotations

import itertools
import math

import numpy as np

from cosim.studies.optimise.features import (INTEGER_FACTORS, N_STARTS, REFINE_FRACTION,
                                             _round_factor)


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
