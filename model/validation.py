"""Input checks that fail early with a message naming the parameter and its allowed range."""
import math


class ParameterError(ValueError):
    """A parameter is missing, not a number, or outside its allowed range."""


def check_range(name, value, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, unit=""):
    """Return float(value) or raise ParameterError naming ``name`` and the allowed range."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {value!r} is not a number") from None
    if math.isnan(v):
        raise ParameterError(f"{name} is NaN")
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if bad_lo or bad_hi:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        u = f" {unit}" if unit else ""
        raise ParameterError(
            f"{name} = {value!r}{u} is outside the allowed range {left}{lo:g}, {hi:g}{right}{u}")
    return v


def positive(name, value, unit=""):
    return check_range(name, value, 0.0, math.inf, lo_open=True, unit=unit)


def non_negative(name, value, unit=""):
    return check_range(name, value, 0.0, math.inf, unit=unit)


def require_keys(where, mapping, keys):
    missing = [k for k in keys if k not in mapping]
    if missing:
        raise ParameterError(f"{where}: missing parameter(s) {', '.join(missing)}")
