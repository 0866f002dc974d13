"""Experimental designs in coded and natural units (what Design-Expert's "New Design" does).

Every design is built from pyDOE3's matrices (``pbdesign``, ``ff2n``, ``fracfact``,
``bbdesign``, ``ccdesign``) and carried as a :class:`Design`: the coded matrix, the
factors that map it to natural units, and an optional randomised run order.

Coding convention (used everywhere in ``cosim.calibration``)::

    x = (v - centre) / half_range,  centre = (low + high) / 2,  half_range = (high - low) / 2

so ``x = -1`` at the low natural value and ``x = +1`` at the high one.

Notes on pyDOE3 (1.6.2) that this module works around:

* ``pbdesign(n)`` returns the *next multiple of 4 above n* rows, so 5 factors give 8 runs;
  a 12-run screening design for 5 factors is ``pbdesign(11)`` with 6 columns left as
  dummies.
* ``bbdesign(n, center=None)`` silently adds a default number of centre points (3 for 3 or 4
  factors, 6 for 5, ...). We always call it with ``center=0`` and add our own. For 6 and 7
  factors pyDOE3 builds the "every pair of factors" design (60 / 84 edge runs), not Box and
  Behnken's (1960) published designs built on incomplete blocks of three factors (48 / 56
  edge runs, the ones Design-Expert uses); for those two sizes we assemble the published
  block designs from ``ff2n(3)``.
* ``ccdesign(n, center=(4, 4), alpha="orthogonal", face="circumscribed")`` takes the centre
  points as a pair (factorial block, axial block) and defaults to an *orthogonal* alpha,
  not a rotatable one. We call it with ``center=(0, 0)`` and ``alpha="rotatable"`` /
  ``face="ccc"`` (alpha = (2^k)^(1/4)) or ``face="ccf"`` (alpha = 1) and add our own centre
  points.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
import pyDOE3


class DesignError(ValueError):
    """Invalid design request (bad factor, unsupported size, bad generator ...)."""


# --------------------------------------------------------------------------------------
# factors
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Factor:
    """A numeric factor with its natural range: coded -1 at ``low``, +1 at ``high``."""

    name: str
    low: float
    high: float
    unit: str = ""

    def __post_init__(self):
        if not self.name:
            raise DesignError("factor name must not be empty")
        lo, hi = float(self.low), float(self.high)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise DesignError(f"factor {self.name}: low/high must be finite numbers")
        if not lo < hi:
            raise DesignError(
                f"factor {self.name}: low ({lo:g}) must be smaller than high ({hi:g})"
            )
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    @property
    def centre(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def half_range(self) -> float:
        return 0.5 * (self.high - self.low)

    def to_coded(self, natural):
        """Natural value(s) -> coded value(s)."""
        return (np.asarray(natural, dtype=float) - self.centre) / self.half_range

    def to_natural(self, coded):
        """Coded value(s) -> natural value(s)."""
        return self.centre + np.asarray(coded, dtype=float) * self.half_range

    @classmethod
    def from_data(cls, name: str, values, unit: str = "") -> "Factor":
        """Factor whose -1/+1 are the smallest/largest value in ``values``."""
        v = np.asarray(values, dtype=float)
        return cls(name, float(np.min(v)), float(np.max(v)), unit)


def parse_factor_spec(spec: str) -> list[Factor]:
    """Parse ``"A=lo:hi,B=lo:hi"`` (optionally ``A=lo:hi:unit``) into factors."""
    factors = []
    for item in [s for s in spec.split(",") if s.strip()]:
        if "=" not in item:
            raise DesignError(f"factor spec {item!r}: expected NAME=low:high")
        name, rng = item.split("=", 1)
        parts = rng.split(":")
        if len(parts) not in (2, 3):
            raise DesignError(f"factor spec {item!r}: expected NAME=low:high")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise DesignError(f"factor spec {item!r}: low/high are not numbers") from None
        factors.append(Factor(name.strip(), lo, hi, parts[2] if len(parts) == 3 else ""))
    if not factors:
        raise DesignError("no factors given")
    names = [f.name for f in factors]
    if len(set(names)) != len(names):
        raise DesignError(f"duplicate factor names in {names}")
    return factors


# --------------------------------------------------------------------------------------
# design container
# --------------------------------------------------------------------------------------
@dataclass
class Design:
    """A design: coded matrix (rows in run order) plus the factors mapping it to natural units.

    ``coded`` has one column per factor (and, for Plackett-Burman, the dummy columns
    ``d1, d2, ...`` which have no natural values). ``std_order`` is the 1-based standard
    (un-randomised) order of each row.
    """

    kind: str
    factors: list[Factor]
    coded: pd.DataFrame
    std_order: np.ndarray
    dummies: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        return len(self.coded)

    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def natural(self) -> pd.DataFrame:
        return pd.DataFrame(
            {f.name: f.to_natural(self.coded[f.name].to_numpy()) for f in self.factors},
            index=self.coded.index,
        )

    def run_sheet(self) -> pd.DataFrame:
        """Run sheet: run, std_order, ``<name>_coded`` columns, natural columns."""
        sheet = pd.DataFrame({"run": np.arange(1, self.n_runs + 1), "std_order": self.std_order})
        for col in self.coded.columns:
            sheet[f"{col}_coded"] = self.coded[col].to_numpy()
        nat = self.natural
        for f in self.factors:
            sheet[f.name] = nat[f.name].to_numpy()
        return sheet

    def to_csv(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = [f"# {self.kind} design, {self.n_runs} runs"]
        for k, v in self.info.items():
            header.append(f"# {k}: {v}")
        for f in self.factors:
            unit = f" {f.unit}" if f.unit else ""
            header.append(f"# factor {f.name}: -1 = {f.low:g}{unit}, +1 = {f.high:g}{unit}")
        with open(path, "w", newline="") as fh:
            fh.write("\n".join(header) + "\n")
            self.run_sheet().to_csv(fh, index=False, float_format="%.10g")
        return path

    def randomised(self, seed=None) -> "Design":
        """Copy with the runs in random order (``numpy.random.default_rng(seed)``)."""
        rng = np.random.default_rng(seed)
        perm = rng.permutation(self.n_runs)
        coded = self.coded.iloc[perm].reset_index(drop=True)
        info = dict(self.info, run_order=f"randomised (seed={seed})")
        return Design(self.kind, self.factors, coded, self.std_order[perm], list(self.dummies), info)


def _as_factors(factors) -> list[Factor]:
    out = []
    for f in factors:
        if isinstance(f, Factor):
            out.append(f)
        elif isinstance(f, (tuple, list)) and len(f) in (3, 4):
            out.append(Factor(*f))
        else:
            raise DesignError(f"cannot make a Factor from {f!r}; use Factor(name, low, high, unit)")
    names = [f.name for f in out]
    if len(set(names)) != len(names):
        raise DesignError(f"duplicate factor names in {names}")
    if not out:
        raise DesignError("a design needs at least one factor")
    return out


def _make(kind, factors, matrix, centre=0, dummies=(), randomise=False, seed=None, info=None):
    names = [f.name for f in factors] + list(dummies)
    matrix = np.asarray(matrix, dtype=float)
    if centre:
        if centre < 0:
            raise DesignError("number of centre points must be >= 0")
        matrix = np.vstack([matrix, np.zeros((int(centre), matrix.shape[1]))])
    coded = pd.DataFrame(matrix + 0.0, columns=names)  # + 0.0 turns -0.0 into 0.0
    design = Design(kind, factors, coded, np.arange(1, len(coded) + 1), list(dummies), info or {})
    return design.randomised(seed) if randomise else design


# --------------------------------------------------------------------------------------
# designs
# --------------------------------------------------------------------------------------
def plackett_burman(factors: Sequence[Factor], n_runs: int | None = None, *,
                    randomise: bool = False, seed=None) -> Design:
    """Plackett-Burman screening design.

    ``n_runs`` (a multiple of 4 that pyDOE3 supports: 4, 8, 12, 16, 20, 24, ...) defaults to
    the smallest one with at least ``len(factors) + 1`` runs. The ``n_runs - 1 - k`` unused
    columns are returned as dummy columns ``d1, d2, ...`` (coded only) whose effects
    estimate the error in :func:`cosim.calibration.analysis.plackett_burman_analysis`.
    """
    factors = _as_factors(factors)
    k = len(factors)
    if n_runs is None:
        n_runs = 4 * (k // 4 + 1)
    if n_runs % 4 or n_runs < k + 1:
        raise DesignError(f"Plackett-Burman with {k} factors needs a multiple of 4 runs > {k}; got {n_runs}")
    H = pyDOE3.pbdesign(n_runs - 1)
    if H.shape != (n_runs, n_runs - 1):
        raise DesignError(f"pyDOE3 has no {n_runs}-run Plackett-Burman design")
    dummies = [f"d{i + 1}" for i in range(n_runs - 1 - k)]
    return _make("plackett-burman", factors, H, 0, dummies, randomise, seed,
                 {"dummy_columns": len(dummies)})


def full_factorial(factors: Sequence[Factor], centre: int = 0, *,
                   randomise: bool = False, seed=None) -> Design:
    """Two-level full factorial 2^k (pyDOE3 ``ff2n``) plus ``centre`` centre points."""
    factors = _as_factors(factors)
    return _make("full factorial", factors, pyDOE3.ff2n(len(factors)), centre,
                 randomise=randomise, seed=seed)


def fractional_factorial(factors: Sequence[Factor], generators: str, centre: int = 0, *,
                         randomise: bool = False, seed=None) -> Design:
    """Two-level fractional factorial from a pyDOE3 generator string.

    One word per factor, in the order of ``factors``: single letters ``a, b, c, ...`` are the
    base factors (full factorial), words such as ``abc`` or ``-ab`` are generated columns.
    Example: 5 factors in 16 runs, E = ABCD: ``"a b c d abcd"``.
    """
    factors = _as_factors(factors)
    words = generators.split()
    if len(words) != len(factors):
        raise DesignError(
            f"generator {generators!r} has {len(words)} words for {len(factors)} factors")
    try:
        H = pyDOE3.fracfact(" ".join(words))
    except (ValueError, IndexError) as exc:
        raise DesignError(f"bad generator {generators!r}: {exc}") from None
    return _make("fractional factorial", factors, H, centre, randomise=randomise, seed=seed,
                 info={"generators": " ".join(words)})


# Box & Behnken (1960): incomplete blocks of three factors, each crossed with a 2^3 factorial
_BBD_BLOCKS = {
    6: [(0, 1, 3), (1, 2, 4), (2, 3, 5), (0, 3, 4), (1, 4, 5), (0, 2, 5)],
    7: [(3, 4, 5), (0, 5, 6), (1, 4, 6), (0, 1, 3), (2, 3, 6), (0, 2, 4), (1, 2, 5)],
}


def box_behnken(factors: Sequence[Factor], centre: int = 3, *,
                randomise: bool = False, seed=None) -> Design:
    """Box-Behnken design for 3 to 7 factors with ``centre`` centre points.

    Edge runs: 12 (3 factors), 24 (4), 40 (5), 48 (6), 56 (7). 3-5 factors come from pyDOE3
    ``bbdesign(k, center=0)``; 6 and 7 factors use Box and Behnken's published incomplete
    block designs built from ``ff2n(3)`` (see the module notes).
    """
    factors = _as_factors(factors)
    k = len(factors)
    if not 3 <= k <= 7:
        raise DesignError(f"Box-Behnken designs are supported for 3 to 7 factors, not {k}")
    if k <= 5:
        H = pyDOE3.bbdesign(k, center=0)
    else:
        f3 = pyDOE3.ff2n(3)
        blocks = []
        for cols in _BBD_BLOCKS[k]:
            b = np.zeros((8, k))
            b[:, list(cols)] = f3
            blocks.append(b)
        H = np.vstack(blocks)
    return _make("box-behnken", factors, H, centre, randomise=randomise, seed=seed,
                 info={"centre_points": centre})


def central_composite(factors: Sequence[Factor], alpha: str | float = "rotatable",
                      centre: int = 5, *, randomise: bool = False, seed=None) -> Design:
    """Central composite design: 2^k factorial + 2k axial points + ``centre`` centre points.

    ``alpha``: ``"rotatable"`` (alpha = (2^k)^(1/4), circumscribed), ``"face"`` (alpha = 1,
    face-centred) or a number (axial distance in coded units). The factors' low/high are the
    factorial (+-1) levels; axial points lie at +-alpha, i.e. outside the box unless face-centred.
    """
    factors = _as_factors(factors)
    k = len(factors)
    if k < 2:
        raise DesignError("a central composite design needs at least 2 factors")
    if alpha in ("rotatable", "r"):
        H = pyDOE3.ccdesign(k, center=(0, 0), alpha="rotatable", face="ccc")
        a = (2.0 ** k) ** 0.25
    elif alpha in ("face", "faced", "f", "ccf"):
        H = pyDOE3.ccdesign(k, center=(0, 0), alpha="orthogonal", face="ccf")
        a = 1.0
    else:
        try:
            a = float(alpha)
        except (TypeError, ValueError):
            raise DesignError(f"alpha must be 'rotatable', 'face' or a number, not {alpha!r}") from None
        if a <= 0:
            raise DesignError("alpha must be positive")
        star = np.zeros((2 * k, k))
        for i in range(k):
            star[2 * i:2 * i + 2, i] = [-a, a]
        H = np.vstack([pyDOE3.ff2n(k), star])
    return _make("central composite", factors, H, centre, randomise=randomise, seed=seed,
                 info={"alpha": f"{a:.6g}", "centre_points": centre})


# --------------------------------------------------------------------------------------
# steepest ascent / descent
# --------------------------------------------------------------------------------------
def steepest_ascent_path(coefficients, factors: Sequence[Factor] | None = None, *,
                         base: str | None = None, step_coded: float | None = None,
                         step_natural: float | None = None, steps: int = 8,
                         direction: str = "ascent", target: float | None = None,
                         intercept: float | None = None, origin: Mapping[str, float] | None = None,
                         fixed: Mapping[str, float] | None = None) -> pd.DataFrame:
    """Path of steepest ascent/descent of a first-order model ``y = b0 + sum b_i x_i`` (coded).

    The move per step in coded units is ``dx_i = s * b_i / |b_base| * step`` where ``step`` is
    the base factor's coded step (``step_coded``, or ``step_natural`` / half-range of the base
    factor) and ``s = +1`` for ascent, ``-1`` for descent. ``base`` defaults to the factor
    with the largest |b_i|. ``direction="target"`` moves toward ``target``: ascent if the
    prediction at the origin is below it, descent otherwise (needs ``intercept`` = b0).

    ``coefficients`` maps factor names to coded coefficients b_i, or is a fitted
    :class:`~cosim.calibration.analysis.FitResult` (then ``factors`` and ``intercept`` default
    to its coding and b0, and its main-effect coefficients are used).
    Factors missing from ``coefficients`` do not move. ``origin`` (coded, default 0 = the
    design centre), ``fixed`` (natural values of factors kept out of the path, reported as
    columns). Returns a table: step, ``<name>_coded``, ``<name>`` (natural), and
    ``predicted`` when ``intercept`` is given (first-order extrapolation, a guide only).
    """
    if hasattr(coefficients, "linear_coefficients"):  # a FitResult
        fit = coefficients
        factors = fit.factors if factors is None else factors
        intercept = float(fit.params[0]) if intercept is None else intercept
        coefficients = fit.linear_coefficients()
    if factors is None:
        raise DesignError("steepest_ascent_path needs the factors (coding) of the model")
    factors = _as_factors(factors)
    names = [f.name for f in factors]
    b = np.array([float(coefficients.get(n, 0.0)) for n in names])
    if not np.any(b):
        raise DesignError("all first-order coefficients are zero: no steepest-ascent direction")
    unknown = set(coefficients) - set(names)
    if unknown:
        raise DesignError(f"coefficients for unknown factors: {sorted(unknown)}")
    if base is None:
        ib = int(np.argmax(np.abs(b)))
    else:
        if base not in names:
            raise DesignError(f"base factor {base!r} is not one of {names}")
        ib = names.index(base)
        if b[ib] == 0:
            raise DesignError(f"base factor {base!r} has a zero coefficient")
    if (step_coded is None) == (step_natural is None):
        raise DesignError("give exactly one of step_coded or step_natural")
    step = float(step_coded) if step_coded is not None else abs(float(step_natural)) / factors[ib].half_range
    if step <= 0:
        raise DesignError("step must be positive")
    if direction == "ascent":
        sign = 1.0
    elif direction == "descent":
        sign = -1.0
    elif direction == "target":
        if target is None or intercept is None:
            raise DesignError("direction='target' needs target and intercept")
        x0 = np.array([float((origin or {}).get(n, 0.0)) for n in names])
        y0 = float(intercept) + float(b @ x0)
        sign = 1.0 if y0 < target else -1.0
    else:
        raise DesignError(f"direction must be ascent, descent or target, not {direction!r}")
    dx = sign * b / abs(b[ib]) * step
    x0 = np.array([float((origin or {}).get(n, 0.0)) for n in names])
    rows = []
    for s in range(0, int(steps) + 1):
        x = x0 + s * dx
        row = {"step": s}
        for f, xi in zip(factors, x):
            row[f"{f.name}_coded"] = float(xi)
        for f, xi in zip(factors, x):
            row[f.name] = float(f.to_natural(xi))
        for n, v in (fixed or {}).items():
            row[n] = float(v)
        if intercept is not None:
            row["predicted"] = float(intercept) + float(b @ x)
        rows.append(row)
    path = pd.DataFrame(rows)
    path.attrs.update(base=names[ib], step_coded=step, direction="ascent" if sign > 0 else "descent",
                      step_natural={f.name: float(d * f.half_range) for f, d in zip(factors, dx)})
    return path
