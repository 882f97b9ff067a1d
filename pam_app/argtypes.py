"""Argument types for the command line: numbers checked where they enter.

Each is an ``argparse`` ``type=``: a value out of range is refused by the parser with its
usage line and exit status 2, before any work starts.
"""
import argparse
import math


def _number(text, kind=float):
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a{'n integer' if kind is int else ' number'}") from None
    if kind is float and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number")
    return v


def finite(text):
    """Any finite number."""
    return _number(text)


def positive(text):
    """A finite number > 0."""
    v = _number(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def nonnegative(text):
    """A finite number >= 0."""
    v = _number(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def count(minimum):
    """An integer >= ``minimum``."""
    def check(text):
        v = _number(text, int)
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text}")
        return v
    check.__name__ = f"integer >= {minimum}"
    return check


def gauge_kpa(text):
    """A gauge pressure [kPa]: finite, above vacuum (absolute pressure > 0), at most
    1,100 kPa (the upper bound of the supply-pressure parameter)."""
    v = _number(text)
    if not -101.325 < v <= 1100.0:
        raise argparse.ArgumentTypeError(
            f"{text} kPa is not a gauge pressure a muscle can hold (above -101.3 kPa, "
            "at most 1100 kPa)")
    return v
