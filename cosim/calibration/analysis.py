"""Regression, ANOVA and Plackett-Burman screening (what Design-Expert's "Analysis" does).

Conventions
-----------
* Every factor is coded by a :class:`~cosim.calibration.designs.Factor`; by default its
  -1/+1 are the smallest/largest natural value in the data, so a positive coded
  coefficient means the response grows with the factor's natural value (whatever sign
  convention a printed design table used).
* Terms are tuples of factor indices: ``()`` intercept, ``(i,)`` main effect, ``(i, j)``
  two-factor interaction, ``(i, i)`` square. Names follow Design-Expert: ``A``, ``AB``,
  ``A^2`` (``A*B`` when factor names are longer than one character).
* Sums of squares of the terms are **Type III (partial)**: the increase of the residual
  sum of squares when that one term is dropped from the full model (nested-model extra sum
  of squares), which is Design-Expert's default. For orthogonal designs (Plackett-Burman,
  two-level factorials) Type I, II and III coincide. For the Box-Behnken design the main
  effects and interactions are orthogonal to everything else, the squares are not (they
  are correlated with each other and the intercept), so their partial SS differ from the
  sequential ones.
* The fit itself is statsmodels OLS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
import pyDOE3
import statsmodels.api as sm
from scipy import stats
from statsmodels.stats.outliers_influence import variance_inflation_factor

from cosim.calibration.designs import Factor

PAPER_DIR = Path(__file__).resolve().parent.parent / "data" / "paper"
MODELS = ("linear", "2fi", "quadratic")


# --------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------
class AnalysisError(ValueError):
    """Base class of the input errors of the analysis (all are ValueErrors)."""


class MissingColumnError(AnalysisError):
    pass


class NonNumericError(AnalysisError):
    pass


class NoVariationError(AnalysisError):
    pass


class InsufficientRunsError(AnalysisError):
    pass


# --------------------------------------------------------------------------------------
# data input
# --------------------------------------------------------------------------------------
def paper_table(name: str) -> Path:
    """Path of one of the study's tables copied into ``cosim/data/paper`` (e.g. 'bbd_runs.csv')."""
    return PAPER_DIR / name


def read_runs_csv(path) -> pd.DataFrame:
    """Read a runs CSV (``#`` lines are comments). Values are left as read; see :func:`validate_runs`."""
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"runs file {str(path)!r} not found")
    try:
        df = pd.read_csv(path, comment="#", skipinitialspace=True, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"cannot read {str(path)!r} as CSV: {exc}") from None
    df.columns = [str(c).strip() for c in df.columns]
    return df


def validate_runs(df: pd.DataFrame, factors: Sequence[str], responses: Sequence[str],
                  source: str = "the runs table") -> pd.DataFrame:
    """Check columns exist, are numeric and that factors vary; return a float DataFrame.

    Raises :class:`MissingColumnError`, :class:`NonNumericError` (names column, row and
    value) or :class:`NoVariationError`.
    """
    factors, responses = list(factors), list(responses)
    if not factors:
        raise AnalysisError("no factors given")
    if not responses:
        raise AnalysisError("no responses given")
    missing = [c for c in factors + responses if c not in df.columns]
    if missing:
        raise MissingColumnError(
            f"missing column(s) {', '.join(missing)} in {source}; it has: {', '.join(map(str, df.columns))}")
    out = pd.DataFrame(index=range(len(df)))
    for c in dict.fromkeys(factors + responses):
        raw = df[c].reset_index(drop=True)
        if raw.dtype == object or pd.api.types.is_string_dtype(raw):
            raw = raw.astype(str).str.strip()
        num = pd.to_numeric(raw, errors="coerce")
        bad = num.isna() | ~np.isfinite(num.to_numpy(dtype=float, na_value=np.nan))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            val = raw.iloc[i]
            what = "is empty" if str(val) in ("", "nan", "None") else f"{str(val)!r} is not a number"
            raise NonNumericError(f"column {c!r}, data row {i + 1}: value {what}")
        out[c] = num.astype(float).to_numpy()
    if len(out) == 0:
        raise InsufficientRunsError(f"{source} has no runs")
    for f in factors:
        if out[f].nunique() < 2:
            raise NoVariationError(
                f"factor {f!r} has no variation (every run at {out[f].iloc[0]:g}); drop it or fix it")
    for r in responses:
        if out[r].nunique() < 2:
            raise NoVariationError(f"response {r!r} is constant ({out[r].iloc[0]:g}); nothing to model")
    return out


def infer_coding(df: pd.DataFrame, factors: Sequence[str], design: str = "bbd") -> list[Factor]:
    """Factors (coding) from the data: -1/+1 at each column's min/max.

    For ``design="ccd"`` a column with five levels (-alpha, -1, 0, +1, +alpha) is coded by its
    second and fourth levels, so the factorial points are +-1 and the axial points +-alpha.
    """
    out = []
    for f in factors:
        v = np.asarray(df[f], dtype=float)
        levels = np.unique(v)
        tol = 1e-9 * (levels[-1] - levels[0])
        levels = levels[np.concatenate([[True], np.diff(levels) > tol])]  # merge float noise
        if design == "ccd" and len(levels) == 5:
            out.append(Factor(f, float(levels[1]), float(levels[3])))
        else:
            out.append(Factor(f, float(levels[0]), float(levels[-1])))
    return out


# --------------------------------------------------------------------------------------
# terms
# --------------------------------------------------------------------------------------
def model_terms(k: int, model: str) -> list[tuple]:
    """Terms (without intercept) of a 'linear', '2fi' or 'quadratic' model in k factors."""
    if model not in MODELS:
        raise AnalysisError(f"model must be one of {', '.join(MODELS)}, not {model!r}")
    terms = [(i,) for i in range(k)]
    if model in ("2fi", "quadratic"):
        terms += list(combinations(range(k), 2))
    if model == "quadratic":
        terms += [(i, i) for i in range(k)]
    return terms


def term_name(term: tuple, names: Sequence[str]) -> str:
    if len(term) == 0:
        return "Intercept"
    sep = "" if all(len(n) == 1 for n in names) else "*"
    if len(term) == 2 and term[0] == term[1]:
        return f"{names[term[0]]}^2"
    return sep.join(names[i] for i in term)


def term_columns(coded: np.ndarray, terms: Sequence[tuple]) -> np.ndarray:
    """Model matrix: one column per term (product of the coded factor columns)."""
    coded = np.atleast_2d(np.asarray(coded, dtype=float))
    cols = [np.prod(coded[:, list(t)], axis=1) if t else np.ones(len(coded)) for t in terms]
    return np.column_stack(cols)


def _parents(term: tuple) -> set:
    if len(term) <= 1:
        return set()
    return {(i,) for i in set(term)}


# --------------------------------------------------------------------------------------
# fit result
# --------------------------------------------------------------------------------------
def _fmt_p(p):
    if p is None or not np.isfinite(p):
        return ""
    return "< 0.0001" if p < 1e-4 else f"{p:.4f}"


def _g(x, width=14, prec=6):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return " " * width
    return f"{x:>{width}.{prec}g}"


def _clean(x):
    """JSON-safe scalar."""
    if x is None:
        return None
    if isinstance(x, (np.integer,)):
        return int(x)
    x = float(x)
    return x if np.isfinite(x) else None


@dataclass
class FitResult:
    """A fitted response-surface model (coded units inside, natural units outside).

    Attributes: ``response``, ``factors`` (coding), ``terms`` and ``term_names`` (intercept
    first), ``model_type``, ``ols`` (statsmodels results), ``anova`` (DataFrame indexed by
    source: Model, each term, Residual, Lack of Fit, Pure Error, Cor Total; columns ss, df,
    ms, f, p), ``stats`` (r2, adj_r2, pred_r2, adeq_precision, std_dev, mean, cv_percent,
    press), ``coefficients_coded`` and ``coefficients_natural`` (estimate, se, ci_low,
    ci_high, and vif for coded), ``notes``.
    """

    response: str
    factors: list[Factor]
    terms: list[tuple]
    term_names: list[str]
    model_type: str
    ols: object
    anova: pd.DataFrame
    stats: dict
    coefficients_coded: pd.DataFrame
    coefficients_natural: pd.DataFrame
    data: pd.DataFrame
    notes: list[str] = field(default_factory=list)

    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def params(self) -> np.ndarray:
        """Coded coefficients in the order of ``terms``."""
        return np.asarray(self.ols.params, dtype=float)

    def _coded_matrix(self, natural) -> np.ndarray:
        names = self.factor_names
        if isinstance(natural, Mapping):
            missing = [n for n in names if n not in natural]
            if missing:
                raise AnalysisError(f"prediction needs values for factor(s) {', '.join(missing)}")
            cols = [np.atleast_1d(np.asarray(natural[n], dtype=float)) for n in names]
            n = max(len(c) for c in cols)
            nat = np.column_stack([np.broadcast_to(c, (n,)) for c in cols])
        elif isinstance(natural, pd.DataFrame):
            missing = [n for n in names if n not in natural.columns]
            if missing:
                raise AnalysisError(f"prediction needs column(s) {', '.join(missing)}")
            nat = natural[names].to_numpy(dtype=float)
        else:
            nat = np.atleast_2d(np.asarray(natural, dtype=float))
        return np.column_stack([f.to_coded(nat[:, i]) for i, f in enumerate(self.factors)])

    def predict(self, natural) -> np.ndarray:
        """Predicted response at natural factor values (dict of scalars/arrays or DataFrame)."""
        X = term_columns(self._coded_matrix(natural), self.terms)
        return X @ self.params

    def predict_interval(self, natural, alpha: float = 0.05) -> pd.DataFrame:
        """Prediction with (1-alpha) confidence interval of the mean and prediction interval
        of a new observation (statsmodels ``get_prediction``)."""
        X = term_columns(self._coded_matrix(natural), self.terms)
        sf = self.ols.get_prediction(X).summary_frame(alpha=alpha)
        return pd.DataFrame({
            "predicted": sf["mean"].to_numpy(),
            "ci_low": sf["mean_ci_lower"].to_numpy(), "ci_high": sf["mean_ci_upper"].to_numpy(),
            "pi_low": sf["obs_ci_lower"].to_numpy(), "pi_high": sf["obs_ci_upper"].to_numpy(),
        })

    def linear_coefficients(self) -> dict:
        """Coded first-order coefficients {factor: b_i} (for a steepest-ascent path)."""
        out = {}
        for t, b in zip(self.terms, self.params):
            if len(t) == 1:
                out[self.factor_names[t[0]]] = float(b)
        return out

    # ---------------------------------------------------------------- output
    def summary_text(self) -> str:
        a = self.anova
        lines = [
            f"ANOVA for {self.model_type} model, response {self.response}",
            "(Type III partial sums of squares; coded -1/+1 = "
            + ", ".join(f"{f.name} {f.low:g}/{f.high:g}" for f in self.factors) + ")",
            f"{'Source':<14}{'Sum of Squares':>16}{'df':>5}{'Mean Square':>15}{'F-value':>11}{'p-value':>11}",
        ]
        for src, row in a.iterrows():
            flag = ""
            if src == "Model" and np.isfinite(row.p):
                flag = "significant" if row.p < 0.05 else "not significant"
            elif src == "Lack of Fit" and np.isfinite(row.p):
                flag = "not significant" if row.p >= 0.1 else "significant"
            f_txt = f"{row.f:>11.2f}" if np.isfinite(row.f) else " " * 11
            ms_txt = _g(row.ms, 15) if src != "Cor Total" else " " * 15
            lines.append(f"{src:<14}{_g(row.ss, 16)}{int(row.df):>5}{ms_txt}{f_txt}{_fmt_p(row.p):>11}  {flag}".rstrip())
        s = self.stats
        lines += [
            "",
            f"Std. Dev. {s['std_dev']:.4g}   Mean {s['mean']:.6g}   C.V. % {s['cv_percent']:.3f}   PRESS {s['press']:.6g}",
            f"R^2 {s['r2']:.4f}   Adjusted R^2 {s['adj_r2']:.4f}   Predicted R^2 {s['pred_r2']:.4f}   "
            f"Adeq Precision {s['adeq_precision']:.4f}",
            "",
            "Coefficients in terms of coded factors",
            f"{'Term':<12}{'Estimate':>14}{'Std Error':>12}{'95% CI Low':>14}{'95% CI High':>14}{'VIF':>8}",
        ]
        for _, r in self.coefficients_coded.iterrows():
            vif = f"{r.vif:>8.3f}" if np.isfinite(r.vif) else ""
            lines.append(f"{r.term:<12}{_g(r.estimate, 14)}{_g(r.se, 12, 4)}{_g(r.ci_low, 14)}{_g(r.ci_high, 14)}{vif}")
        lines += ["", "Final equation in terms of actual (natural) factors", f"{self.response} ="]
        for _, r in self.coefficients_natural.iterrows():
            term = "" if r.term == "Intercept" else f" * {r.term}"
            lines.append(f"    {r.estimate:+.8e}{term}")
        for n in self.notes:
            lines.append(f"note: {n}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        a = self.anova

        def row(src):
            if src not in a.index:
                return None
            r = a.loc[src]
            return {"ss": _clean(r.ss), "df": int(r.df), "ms": _clean(r.ms), "f": _clean(r.f), "p": _clean(r.p)}

        return {
            "response": self.response,
            "model_type": self.model_type,
            "sum_of_squares_type": "III (partial)",
            "n_runs": int(len(self.data)),
            "coding": {f.name: {"low": f.low, "high": f.high} for f in self.factors},
            "model": row("Model"),
            "terms": [dict(term=n, **row(n)) for n in self.term_names[1:]],
            "residual": row("Residual"),
            "lack_of_fit": row("Lack of Fit"),
            "pure_error": row("Pure Error"),
            "cor_total": row("Cor Total"),
            **{k: _clean(v) for k, v in self.stats.items()},
            "coefficients_coded": [{k: (_clean(v) if k != "term" else v) for k, v in r.items()}
                                   for r in self.coefficients_coded.to_dict("records")],
            "coefficients_natural": [{k: (_clean(v) if k != "term" else v) for k, v in r.items()}
                                     for r in self.coefficients_natural.to_dict("records")],
            "notes": list(self.notes),
        }


# --------------------------------------------------------------------------------------
# fitting
# --------------------------------------------------------------------------------------
def _rss(X, y):
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ beta
    return float(r @ r)


def _natural_transform(factors: Sequence[Factor], terms: Sequence[tuple]):
    """Matrix T with beta_natural = T @ beta_coded, and the natural monomials (rows of T)."""
    a = [1.0 / f.half_range for f in factors]
    c = [-f.centre / f.half_range for f in factors]
    contrib = {}
    for j, t in enumerate(terms):
        # expand prod_i (a_i v_i + c_i) over the factor indices of the term
        expansions = {(): 1.0}
        for i in t:
            new = {}
            for mono, coef in expansions.items():
                m1 = tuple(sorted(mono + (i,)))
                new[m1] = new.get(m1, 0.0) + coef * a[i]
                new[mono] = new.get(mono, 0.0) + coef * c[i]
            expansions = new
        for mono, coef in expansions.items():
            contrib.setdefault(mono, {})[j] = contrib.get(mono, {}).get(j, 0.0) + coef
    monos = sorted(contrib, key=lambda m: (len(m), len(set(m)) == 1 and len(m) > 1, m))
    T = np.zeros((len(monos), len(terms)))
    for r, m in enumerate(monos):
        for j, v in contrib[m].items():
            T[r, j] = v
    return T, monos


def _pure_error(coded: np.ndarray, y: np.ndarray):
    keys = [tuple(row) for row in np.round(coded, 9)]
    groups: dict = {}
    for k, v in zip(keys, y):
        groups.setdefault(k, []).append(v)
    ss = sum(float(np.sum((np.array(g) - np.mean(g)) ** 2)) for g in groups.values())
    df = sum(len(g) - 1 for g in groups.values())
    return ss, df


def _fit_terms(data, factors, response, terms, model_type, notes):
    names = [f.name for f in factors]
    coded = np.column_stack([f.to_coded(data[f.name].to_numpy()) for f in factors])
    y = data[response].to_numpy(dtype=float)
    all_terms = [()] + list(terms)
    tnames = [term_name(t, names) for t in all_terms]
    X = term_columns(coded, all_terms)
    n, p = X.shape
    if n <= p:
        raise InsufficientRunsError(
            f"{model_type} model of {response} has {p} terms (with intercept) but there are only {n} runs; "
            f"at least {p + 1} runs are needed for an ANOVA")
    if np.linalg.matrix_rank(X) < p:
        raise InsufficientRunsError(
            f"{model_type} model of {response}: the design cannot estimate all {p} terms "
            f"(model matrix rank {np.linalg.matrix_rank(X)}); use a smaller model")
    ols = sm.OLS(y, pd.DataFrame(X, columns=tnames)).fit()
    resid = np.asarray(ols.resid)
    ss_res, df_res = float(resid @ resid), n - p
    ms_res = ss_res / df_res
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ss_model, df_model = ss_tot - ss_res, p - 1

    def frow(ss, df, denom_ms=ms_res, denom_df=df_res):
        ms = ss / df if df > 0 else np.nan
        f = ms / denom_ms if denom_ms > 0 and df > 0 else np.nan
        pv = float(stats.f.sf(f, df, denom_df)) if np.isfinite(f) else np.nan
        return {"ss": ss, "df": df, "ms": ms, "f": f, "p": pv}

    rows = {"Model": frow(ss_model, df_model)}
    for j in range(1, p):
        ss_j = _rss(np.delete(X, j, axis=1), y) - ss_res  # Type III: drop this term only
        rows[tnames[j]] = frow(max(ss_j, 0.0), 1)
    ss_pe, df_pe = _pure_error(coded, y)
    rows["Residual"] = {"ss": ss_res, "df": df_res, "ms": ms_res, "f": np.nan, "p": np.nan}
    if df_pe > 0:
        ss_lof, df_lof = ss_res - ss_pe, df_res - df_pe
        ms_pe = ss_pe / df_pe
        if df_lof > 0:
            rows["Lack of Fit"] = frow(max(ss_lof, 0.0), df_lof, ms_pe, df_pe)
        rows["Pure Error"] = {"ss": ss_pe, "df": df_pe, "ms": ms_pe, "f": np.nan, "p": np.nan}
    else:
        notes.append("no replicated runs: lack of fit cannot be tested (no pure error)")
    rows["Cor Total"] = {"ss": ss_tot, "df": n - 1, "ms": np.nan, "f": np.nan, "p": np.nan}
    anova = pd.DataFrame.from_dict(rows, orient="index")[["ss", "df", "ms", "f", "p"]]

    h = np.asarray(ols.get_influence().hat_matrix_diag)
    press = float(np.sum((resid / (1.0 - h)) ** 2)) if np.all(h < 1 - 1e-12) else np.nan
    fitted = np.asarray(ols.fittedvalues)
    std_dev = np.sqrt(ms_res)
    st = {
        "r2": 1.0 - ss_res / ss_tot,
        "adj_r2": 1.0 - ms_res / (ss_tot / (n - 1)),
        "pred_r2": 1.0 - press / ss_tot,
        "adeq_precision": (fitted.max() - fitted.min()) / np.sqrt(p * ms_res / n) if ms_res > 0 else np.inf,
        "std_dev": std_dev,
        "mean": float(y.mean()),
        "cv_percent": 100.0 * std_dev / float(y.mean()) if y.mean() != 0 else np.nan,
        "press": press,
    }

    bse = np.asarray(ols.bse)
    tcrit = stats.t.ppf(0.975, df_res)
    vif = [np.nan] + [float(variance_inflation_factor(X, j)) for j in range(1, p)]
    coef_coded = pd.DataFrame({
        "term": tnames, "estimate": np.asarray(ols.params), "se": bse,
        "ci_low": np.asarray(ols.params) - tcrit * bse, "ci_high": np.asarray(ols.params) + tcrit * bse,
        "vif": vif,
    })
    T, monos = _natural_transform(factors, all_terms)
    beta_n = T @ np.asarray(ols.params)
    se_n = np.sqrt(np.maximum(np.diag(T @ np.asarray(ols.cov_params()) @ T.T), 0.0))
    coef_nat = pd.DataFrame({
        "term": [term_name(m, names) for m in monos], "estimate": beta_n, "se": se_n,
        "ci_low": beta_n - tcrit * se_n, "ci_high": beta_n + tcrit * se_n,
    })
    return FitResult(response, list(factors), all_terms, tnames, model_type, ols, anova, st,
                     coef_coded, coef_nat, data.reset_index(drop=True), notes)


def fit_response_surface(df: pd.DataFrame, factors: Sequence[str | Factor], response: str,
                         model: str = "quadratic", *, coding: Sequence[Factor] | None = None,
                         backward: bool = False, alpha_out: float = 0.10,
                         hierarchical: bool = True) -> FitResult:
    """Fit a 'linear', '2fi' or 'quadratic' model of ``response`` by OLS and build its ANOVA.

    ``factors``: column names (coded by the data's min/max) or :class:`Factor` objects (their
    low/high define the coding; use this for CCDs whose axial points lie outside +-1).
    ``coding`` can alternatively supply the Factors for the named columns. With
    ``backward=True`` terms are removed one at a time, largest p-value first, while p >
    ``alpha_out``; with ``hierarchical=True`` a main effect is kept while any of its
    interactions or its square is in the model.
    """
    names = [f.name if isinstance(f, Factor) else str(f) for f in factors]
    data = validate_runs(df, names, [response])
    if coding is None:
        coding = [f if isinstance(f, Factor) else Factor.from_data(f, data[f]) for f in factors]
    else:
        by_name = {f.name: f for f in coding}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise AnalysisError(f"coding has no Factor for {', '.join(missing)}")
        coding = [by_name[n] for n in names]
    terms = model_terms(len(names), model)
    notes: list[str] = []
    fit = _fit_terms(data, coding, response, terms, model, notes)
    if not backward:
        return fit
    removed = []
    while True:
        kept = fit.terms[1:]
        candidates = []
        for t in kept:
            if hierarchical and any(t in _parents(u) for u in kept if u != t):
                continue
            candidates.append((fit.anova.loc[term_name(t, names), "p"], t))
        if not candidates:
            break
        pmax, worst = max(candidates)
        if not pmax > alpha_out or len(kept) == 1:
            break
        removed.append(term_name(worst, names))
        fit = _fit_terms(data, coding, response, [t for t in kept if t != worst],
                         f"reduced {model}", list(notes))
    if removed:
        fit.notes.append(f"backward elimination (alpha out {alpha_out}) removed: {', '.join(removed)}")
    return fit


# --------------------------------------------------------------------------------------
# Plackett-Burman screening
# --------------------------------------------------------------------------------------
def match_plackett_burman(coded: np.ndarray):
    """Embed the n x k (+-1) columns in pyDOE3's n-run Plackett-Burman matrix.

    Searches (depth-first, pruning on the multiset of row patterns) for k distinct columns
    of ``pbdesign(n - 1)`` and signs such that, after some permutation of rows, they equal
    ``coded``. Returns ``(dummies, columns, signs)`` with ``dummies`` the remaining
    ``n - 1 - k`` columns put in the data's row order, or ``None`` when no match exists.
    """
    X = np.asarray(coded, dtype=float)
    n, k = X.shape
    if n % 4 or n < k + 1 or not np.allclose(np.abs(X), 1.0):
        return None
    X = np.sign(X)
    try:
        H = np.asarray(pyDOE3.pbdesign(n - 1), dtype=float)
    except AssertionError:
        return None
    if H.shape != (n, n - 1):
        return None
    weights = 2 ** np.arange(k)

    def codes(M):
        return ((M > 0).astype(np.int64) * weights[: M.shape[1]]).sum(axis=1)

    targets = [np.sort(codes(X[:, : d + 1])) for d in range(k)]

    def search(cols, signs):
        d = len(cols)
        if d == k:
            return cols, signs
        for c in range(H.shape[1]):
            if c in cols:
                continue
            for s in (1.0, -1.0):
                M = H[:, cols + [c]] * np.array(signs + [s])
                if np.array_equal(np.sort(codes(M)), targets[d]):
                    found = search(cols + [c], signs + [s])
                    if found:
                        return found
        return None

    found = search([], [])
    if found is None:
        return None
    cols, signs = found
    hcodes = list(codes(H[:, cols] * np.array(signs)))
    used = [False] * n
    perm = []
    for code in codes(X):
        j = next(j for j in range(n) if not used[j] and hcodes[j] == code)
        used[j] = True
        perm.append(j)
    others = [c for c in range(H.shape[1]) if c not in cols]
    dummies = H[perm][:, others]
    full = np.column_stack([X, dummies])
    if not np.allclose(full.T @ full, n * np.eye(n - 1)):
        return None
    return dummies, cols, signs


@dataclass
class PBResult:
    """Plackett-Burman screening: effects, t-tests and the ANOVA of the main-effects model.

    ``effects``: one row per real factor (term, effect = mean(high) - mean(low), coefficient
    = effect/2, ss = n effect^2 / 4, t, p, rank by |effect|, contribution % of the total SS).
    ``dummy_effects``: the same for the dummy columns. ``error_source`` says whether the
    error was estimated from dummy columns or from the main-effects residual.
    """

    response: str
    effects: pd.DataFrame
    dummy_effects: pd.DataFrame
    error_ss: float
    error_df: int
    se_effect: float
    error_source: str
    t_limit: float
    bonferroni_limit: float
    alpha: float
    coded_design: pd.DataFrame
    fit: FitResult

    def summary_text(self) -> str:
        lines = [
            f"Plackett-Burman screening, response {self.response}",
            f"error estimate: {self.error_source}; SS {self.error_ss:.6g} on {self.error_df} df, "
            f"s.e.(effect) {self.se_effect:.4g}",
            "(orthogonal two-level design: effect SS = n effect^2 / 4, Type I = Type III)",
            f"{'Term':<10}{'Effect':>12}{'Coefficient':>13}{'Sum of Sq':>14}{'% Contr':>9}{'t':>9}{'p-value':>10}{'Rank':>6}",
        ]
        for _, r in pd.concat([self.effects, self.dummy_effects]).iterrows():
            rank = "" if pd.isna(r["rank"]) else f"{int(r['rank']):>6}"
            lines.append(f"{r.term:<10}{r.effect:>12.5g}{r.coefficient:>13.5g}{r.ss:>14.6g}"
                         f"{r.contribution:>9.2f}{r.t:>9.3f}{_fmt_p(r.p):>10}{rank}")
        lines.append(f"t limit (alpha {self.alpha}, {self.error_df} df): {self.t_limit:.3f}; "
                     f"Bonferroni limit: {self.bonferroni_limit:.3f}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        def recs(df):
            return [{k: (v if k == "term" else _clean(v)) for k, v in r.items()} for r in df.to_dict("records")]

        return {
            "response": self.response, "error_source": self.error_source,
            "error_ss": _clean(self.error_ss), "error_df": int(self.error_df),
            "se_effect": _clean(self.se_effect), "t_limit": _clean(self.t_limit),
            "bonferroni_limit": _clean(self.bonferroni_limit), "alpha": self.alpha,
            "effects": recs(self.effects), "dummy_effects": recs(self.dummy_effects),
        }


def plackett_burman_analysis(df: pd.DataFrame, factors: Sequence[str], response: str, *,
                             dummies: Sequence[str] | None = None, alpha: float = 0.05,
                             coding: Sequence[Factor] | None = None) -> PBResult:
    """Effects, ranking and t-tests of a two-level screening design.

    Error estimate, in order of preference: the ``dummies`` columns if given; else the
    dummy columns reconstructed by :func:`match_plackett_burman` (the data's factor columns
    embedded in the standard n-run PB matrix); else (no match) the residual of the
    main-effects model, which is then stated in ``error_source``. For an orthogonal design
    with n runs and k factors both have n - 1 - k df and the same sum of squares.
    """
    factors = list(factors)
    cols = factors + list(dummies or [])
    data = validate_runs(df, cols, [response])
    coding = list(coding) if coding is not None else [Factor.from_data(f, data[f]) for f in factors]
    X = np.column_stack([f.to_coded(data[f.name].to_numpy()) for f in coding])
    if not np.allclose(np.abs(X), 1.0):
        bad = [f.name for f, col in zip(coding, X.T) if not np.allclose(np.abs(col), 1.0)]
        raise AnalysisError(f"factor(s) {', '.join(bad)} are not at two levels; a screening analysis needs two-level factors")
    X = np.sign(X)
    y = data[response].to_numpy()
    n = len(y)
    fit = fit_response_surface(data, coding, response, "linear")

    if dummies:
        D = np.column_stack([Factor.from_data(d, data[d]).to_coded(data[d]) for d in dummies])
        dnames = list(dummies)
        source = f"dummy columns given ({', '.join(dnames)})"
    else:
        m = match_plackett_burman(X)
        if m is not None:
            D = m[0]
            dnames = [f"d{i + 1}" for i in range(D.shape[1])]
            source = (f"{D.shape[1]} dummy columns of the standard {n}-run Plackett-Burman matrix "
                      f"(data matched to pyDOE3 pbdesign columns {[c + 1 for c in m[1]]})")
        else:
            D = np.zeros((n, 0))
            dnames = []
            source = ("residual of the main-effects model (the runs could not be matched to a "
                      f"standard {n}-run Plackett-Burman design, so no dummy columns)")

    def effect_table(M, names):
        eff = np.array([y[M[:, j] > 0].mean() - y[M[:, j] < 0].mean() for j in range(M.shape[1])])
        return pd.DataFrame({"term": names, "effect": eff, "coefficient": eff / 2, "ss": n * eff ** 2 / 4})

    eff = effect_table(X, factors)
    deff = effect_table(D, dnames) if D.shape[1] else pd.DataFrame(columns=["term", "effect", "coefficient", "ss"])
    if D.shape[1]:
        err_ss, err_df = float(deff.ss.sum()), int(D.shape[1])
        se = float(np.sqrt(np.mean(deff.effect.to_numpy() ** 2)))
    else:
        err_ss, err_df = float(fit.anova.loc["Residual", "ss"]), int(fit.anova.loc["Residual", "df"])
        se = float(2.0 * np.sqrt(err_ss / err_df) / np.sqrt(n))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    for tab in (eff, deff):
        tab["contribution"] = 100.0 * tab.ss.astype(float) / ss_tot
        tab["t"] = tab.effect.astype(float) / se
        tab["p"] = 2.0 * stats.t.sf(np.abs(tab.t.astype(float)), err_df)
    eff["rank"] = eff.effect.abs().rank(ascending=False, method="min").astype(int)
    deff["rank"] = np.nan
    k = len(factors)
    coded_design = pd.DataFrame(np.column_stack([X, D]), columns=factors + dnames)
    return PBResult(response, eff, deff, err_ss, err_df, se, source,
                    float(stats.t.ppf(1 - alpha / 2, err_df)),
                    float(stats.t.ppf(1 - alpha / (2 * k), err_df)), alpha, coded_design, fit)
