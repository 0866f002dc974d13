"""Measured data: plain CSV files with the units in the column names.

A data folder holds any of these (documented in the README):

``compression.csv``  whole curves, one row per sample:
    test_id, direction (axial|radial), diameter_mm, length_mm, loading_speed_mm_s,
    displacement_mm, force_N
``compression_summary.csv``  only the peaks (as in the study):
    test_id, direction, diameter_mm, length_mm, loading_speed_mm_s, F_R_N, L_mm
``mill.csv``  one row per sample time of a run:
    run_id, rotor_speed_rpm, fed_mass_kg, time_s, breakage_rate, shaft_power_W
    (no-load runs: fed_mass_kg 0 and breakage_rate empty)

Replicates are rows with the same conditions and another id. Unknown columns, columns
without units, values that are not numbers, time or displacement that does not increase
within a test (a displacement may repeat: a force drop at constant crosshead), or an empty file raise :class:`DataError` naming the file, the row (the line
in the file, the header is line 1) and the column.
"""
import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from model.validation import ParameterError


class DataError(ParameterError):
    pass


ID = {"compression.csv": "test_id", "compression_summary.csv": "test_id", "mill.csv": "run_id"}
SCHEMAS = {
    "compression.csv": ("test_id", "direction", "diameter_mm", "length_mm",
                        "loading_speed_mm_s", "displacement_mm", "force_N"),
    "compression_summary.csv": ("test_id", "direction", "diameter_mm", "length_mm",
                                "loading_speed_mm_s", "F_R_N", "L_mm"),
    "mill.csv": ("run_id", "rotor_speed_rpm", "fed_mass_kg", "time_s", "breakage_rate",
                 "shaft_power_W"),
}
TEXT = {"test_id", "run_id", "direction"}
OPTIONAL = {("mill.csv", "breakage_rate")}       # empty in no-load runs
DIRECTIONS = ("axial", "radial")
POSITIVE = {"diameter_mm", "length_mm", "loading_speed_mm_s", "F_R_N", "L_mm"}
NON_NEGATIVE = {"fed_mass_kg", "rotor_speed_rpm", "time_s", "shaft_power_W"}


def _stem(col):
    return col.split("_")[0].lower()


def _column_error(fname, col, expected):
    stems = {}
    for e in expected:
        base = e.rsplit("_", 1)[0] if "_" in e else e
        stems.setdefault(base.lower(), e)
    low = col.lower()
    if low in stems and stems[low] != col:
        return f"{fname}: column {col!r} has no unit; expected {stems[low]!r}"
    for base, e in stems.items():
        if low.startswith(base + "_") and col not in expected:
            return f"{fname}: column {col!r}: unit not accepted; expected {e!r}"
    return f"{fname}: unknown column {col!r}; allowed: {', '.join(expected)}"


def read_table(path):
    """Rows of one file as a dict of columns (numbers as floats, NaN for an empty optional
    value), checked against its schema."""
    path = Path(path)
    fname = path.name
    expected = SCHEMAS[fname]
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise DataError(f"{fname}: the file is empty (expected the header {','.join(expected)})")
    header = [c.strip() for c in rows[0]]
    for c in header:
        if c not in expected:
            raise DataError(_column_error(fname, c, expected))
    missing = [c for c in expected if c not in header]
    if missing:
        raise DataError(f"{fname}: missing column(s) {', '.join(missing)}")
    if len(rows) < 2:
        raise DataError(f"{fname}: no data rows below the header")
    cols = {c: [] for c in expected}
    lines = []
    for k, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise DataError(f"{fname}, row {k}: {len(r)} values for {len(header)} columns")
        for c, v in zip(header, r):
            v = v.strip()
            if c in TEXT:
                if not v:
                    raise DataError(f"{fname}, row {k}, column {c}: empty")
                if c == "direction" and v not in DIRECTIONS:
                    raise DataError(f"{fname}, row {k}, column direction: {v!r}; allowed: "
                                    f"{', '.join(DIRECTIONS)}")
                cols[c].append(v)
                continue
            if v == "":
                if (fname, c) in OPTIONAL:
                    cols[c].append(math.nan)
                    continue
                raise DataError(f"{fname}, row {k}, column {c}: empty")
            try:
                x = float(v)
            except ValueError:
                raise DataError(f"{fname}, row {k}, column {c}: {v!r} is not a number") from None
            if not math.isfinite(x):
                raise DataError(f"{fname}, row {k}, column {c}: {v!r} is not finite")
            if c in POSITIVE and x <= 0:
                raise DataError(f"{fname}, row {k}, column {c}: {x} must be > 0")
            if c in NON_NEGATIVE and x < 0:
                raise DataError(f"{fname}, row {k}, column {c}: {x} must be >= 0")
            if c == "breakage_rate" and not 0 <= x <= 1:
                raise DataError(f"{fname}, row {k}, column breakage_rate: {x} outside [0, 1] "
                                f"(a mass fraction, not a percentage)")
            cols[c].append(x)
        lines.append(k)
    out = {c: (np.array(v, dtype=object) if c in TEXT else np.array(v, float))
           for c, v in cols.items()}
    out["_line"] = np.array(lines)
    _check_groups(fname, out)
    return out


def _check_groups(fname, t):
    idc = ID[fname]
    ids = t[idc]
    for tid in dict.fromkeys(ids):
        sel = np.flatnonzero(ids == tid)
        lines = t["_line"][sel]
        # conditions constant within a test / run
        for c in SCHEMAS[fname]:
            if c in (idc, "displacement_mm", "force_N", "time_s", "breakage_rate",
                     "shaft_power_W", "F_R_N", "L_mm"):
                continue
            v = t[c][sel]
            bad = np.flatnonzero(v != v[0])
            if bad.size:
                raise DataError(f"{fname}, row {lines[bad[0]]}, column {c}: {v[bad[0]]!r} differs "
                                f"from the first row of {idc} {tid!r} ({v[0]!r})")
        if fname == "compression_summary.csv" and sel.size > 1:
            raise DataError(f"{fname}, row {lines[1]}, column test_id: {tid!r} appears twice "
                            f"(one row per test; replicates need another id)")
        mono = {"compression.csv": "displacement_mm", "mill.csv": "time_s"}.get(fname)
        if mono:
            d = np.diff(t[mono][sel])
            # displacement may stay (a drop at constant crosshead), time must advance
            bad = np.flatnonzero(d < 0 if mono == "displacement_mm" else d <= 0)
            if bad.size:
                raise DataError(f"{fname}, row {lines[bad[0] + 1]}, column {mono}: does not "
                                f"increase within {idc} {tid!r} ({t[mono][sel][bad[0]]} then "
                                f"{t[mono][sel][bad[0] + 1]})")
        if fname == "mill.csv":
            fed = t["fed_mass_kg"][sel][0]
            eta = t["breakage_rate"][sel]
            if fed > 0 and np.isnan(eta).any():
                k = lines[np.flatnonzero(np.isnan(eta))[0]]
                raise DataError(f"{fname}, row {k}, column breakage_rate: empty in a run with "
                                f"feed (fed_mass_kg {fed}); only no-load runs leave it empty")


@dataclass
class Measured:
    folder: str
    compression: dict = None      # curves
    summary: dict = None          # peaks only
    mill: dict = None
    files: list = field(default_factory=list)

    def empty(self):
        return self.compression is None and self.summary is None and self.mill is None


def read_measured(folder):
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"measured data folder {folder} not found")
    m = Measured(str(folder))
    for fname, attr in (("compression.csv", "compression"),
                        ("compression_summary.csv", "summary"), ("mill.csv", "mill")):
        p = folder / fname
        if p.exists():
            setattr(m, attr, read_table(p))
            m.files.append(fname)
    others = sorted(p.name for p in folder.glob("*.csv") if p.name not in SCHEMAS)
    if m.empty():
        raise DataError(f"{folder}: none of {', '.join(SCHEMAS)} found"
                        + (f" (found {', '.join(others)})" if others else ""))
    return m


def write_table(path, fname, rows):
    """Write rows (dicts) of one schema; floats with 6 significant digits, NaN as empty."""
    cols = SCHEMAS[fname]
    with open(Path(path) / fname, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            out = []
            for c in cols:
                v = r[c]
                if isinstance(v, str):
                    out.append(v)
                elif v is None or (isinstance(v, float) and math.isnan(v)):
                    out.append("")
                else:
                    out.append(f"{float(v):.6g}")
            w.writerow(out)
