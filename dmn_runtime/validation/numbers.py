"""Numbers: the one check every option and API argument goes through (Python and numpy numbers alike, finite,
in range, whole where counted), the ranges the project allows, and the products that must not overflow.

Every number option's spec (``dmn_runtime.options``) checks through ``check_number``, so that a number on the
command line and the same number given to the API are held to the same rule and named in the same words.
"""
from __future__ import annotations

import math
import numbers
import sys

from dmn_runtime.errors import InputError

# float32's limits (numpy.finfo(numpy.float32).max and .tiny) written out: this module, which every option's check
# imports (dmn-infer --help too), does not import numpy.
FLOAT32_MAX = 3.4028234663852886e38
FLOAT32_TINY = 1.1754943508222875e-38  # the smallest normal float32; below it precision is lost, then 0
# Disparity scales the project accepts, px: from a KITTI PNG's step (1/256 px) to far beyond the widest image a
# model can run on (the largest published scale is 10500 px); outside, the output is no disparity anyone can use.
MIN_MAX_DISPARITY = 1.0 / 256.0
MAX_MAX_DISPARITY = 1e6
MAX_SCALE = 8.0  # --scale: the network at most 8x the input size
MAX_THREADS = 256
MAX_SEED = 2 ** 32 - 1  # a random seed: numpy's and torch's generators take every one of these


def check_number(value: object, what: str, *, minimum: float | None = None, maximum: float | None = None,
                 min_open: bool = False, whole: bool = False) -> float | int:
    """A real number (int, float, numpy scalar; not bool) -> float (int with ``whole``); InputError naming
    ``what`` unless it is finite, whole where asked, and within [minimum, maximum] (minimum excluded if
    ``min_open``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy's bool_ is no numbers.Real
        raise InputError(f"{what} must be a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # a Python int beyond float's range
        raise InputError(f"{what} must be a finite number, got an integer of {len(str(abs(value)))} digits") from None
    if not math.isfinite(number):
        raise InputError(f"{what} must be a finite number, got {shown(number)}")
    if whole and number != int(number):
        raise InputError(f"{what} must be a whole number, got {shown(value)}")
    low_fails = minimum is not None and (number <= minimum if min_open else number < minimum)
    if low_fails or (maximum is not None and number > maximum):
        raise InputError(f"{what} must be {_range(minimum, maximum, min_open)}, got {shown(value)}")
    return int(number) if whole else number


def numpy_scalar(value: object, kind: str) -> bool:
    """Whether ``value`` is a numpy scalar of ``kind`` ("bool_", "floating"), without importing numpy: a numpy
    scalar exists only where numpy is imported."""
    numpy = sys.modules.get("numpy")
    return numpy is not None and isinstance(value, getattr(numpy, kind))


def shown(number: float) -> str:
    """A number as a message prints it: ``:g`` (8, 1e+39) where that reads back as the number, else all its digits
    (2147483648, 8.0000001: never a rounded 8 that would contradict the bound it is compared with); a float32 or
    float16 scalar as its own type reads it back (np.float32(1e-30) is 1e-30, not its float64 digits)."""
    kind = type(number) if numpy_scalar(number, "floating") else float
    text = f"{float(number):g}"
    if kind(text) == number:
        return text
    return str(int(number)) if float(number).is_integer() else repr(number) if kind is float else str(number)


def _range(minimum: float | None, maximum: float | None, min_open: bool) -> str:
    low = None if minimum is None else f"{'>' if min_open else '>='} {shown(minimum)}"
    high = None if maximum is None else f"<= {shown(maximum)}"
    if low and high:
        return f"{low} and {high}"
    return low or high or "a number"


def check_float32(value: object, what: str, **limits) -> float | int:
    """``check_number(value, what, **limits)`` and a magnitude float32 holds (at most FLOAT32_MAX): a number the
    float32 arrays it meets would turn into inf is refused, naming ``what``."""
    number = check_number(value, what, **limits)
    if abs(number) > FLOAT32_MAX:
        raise InputError(f"{what} must fit float32 (at most {FLOAT32_MAX:g} in magnitude), got {shown(value)}")
    return number


def check_optional(value: object, what: str, **limits) -> float | int | None:
    """None, or ``check_number(value, what, **limits)``."""
    return None if value is None else check_number(value, what, **limits)


def check_max_disparity(value: object, what: str = "max disparity") -> float:
    """A disparity scale in px -> float; InputError outside [MIN_MAX_DISPARITY, MAX_MAX_DISPARITY]."""
    return check_number(value, what, minimum=MIN_MAX_DISPARITY, maximum=MAX_MAX_DISPARITY)


def check_scale(value: object) -> float:
    """The network's input scale -> float in (0, MAX_SCALE]."""
    return check_number(value, "scale", minimum=0, maximum=MAX_SCALE, min_open=True)


def check_threads(value: object) -> int | None:
    """None (the backend's default) or a whole number of threads from 1 to MAX_THREADS."""
    return check_optional(value, "threads", minimum=1, maximum=MAX_THREADS, whole=True)


def check_product(what: str, *factors: float, limit: float = FLOAT32_MAX, tiny: float = FLOAT32_TINY) -> float:
    """The product of finite ``factors`` -> float; InputError naming ``what`` where it overflows ``limit`` or, no
    factor being 0, underflows below ``tiny`` (float32's range by default: the arrays it scales are float32)."""
    product = math.prod(factors)
    if not math.isfinite(product) or abs(product) > limit:
        raise InputError(f"{what} = {' x '.join(f'{factor:g}' for factor in factors)} overflows ({product:g} is "
                         f"above {limit:g})")
    if abs(product) < tiny and all(factor != 0 for factor in factors):
        raise InputError(f"{what} = {' x '.join(f'{factor:g}' for factor in factors)} underflows ({product:g} is "
                         f"below {tiny:g})")
    return product
