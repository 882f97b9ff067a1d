"""Argument types for the command line: numbers checked where they enter.

Each is an ``argparse`` ``type=``: a value out of range is refused by the parser with its
usage line and exit status 2, before any work starts.
"""
import argparse
import math
from collections.abc import Callable


def _number(text: str, kind: type[float] | type[int] = float) -> float:
    try:
        v = kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"'{text}' is not {what}") from None
    if kind is float and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number")
    return v


def finite(text: str) -> float:
    """Any finite number."""
    return _number(text)


def positive(text: str) -> float:
    """A finite number > 0."""
    v = _number(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def nonnegative(text: str) -> float:
    """A finite number >= 0."""
    v = _number(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def count(minimum: int) -> Callable[[str], int]:
    """An integer >= ``minimum``."""
    def check(text: str) -> int:
        v = int(_number(text, int))
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text}")
        return v
    check.__name__ = f"integer >= {minimum}"
    return check


def gauge_kpa(text: str) -> float:
    """A gauge pressure [kPa]: finite, above vacuum (absolute pressure > 0), at most
    1,100 kPa (the upper bound of the supply-pressure parameter)."""
    v = _number(text)
    if not -101.325 < v <= 1100.0:
        raise argparse.ArgumentTypeError(
            f"{text} kPa is not a gauge pressure a muscle can hold (above -101.3 kPa, "
            "at most 1100 kPa)")
    return v
