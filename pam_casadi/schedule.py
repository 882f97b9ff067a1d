"""Valve schedules: which code each valve holds when (the hybrid model's mode sequence)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ._typing import FloatArray, IntArray
from .data import VALVE_CODES, load_valve_file
from .errors import InputError


@dataclass
class ValveSchedule:
    """Piecewise-constant valve codes.

    Each row's codes hold from its start time until the next row's; before the first row
    both valves hold (0). Codes: -1 exhaust, 0 hold, +1 fill.

    Attributes
    ----------
    t_s : numpy.ndarray
        Strictly increasing start times [s].
    valve1, valve2 : numpy.ndarray of int

    The constructor takes any array-like (lists, arrays) and stores float times and integer
    codes.
    """

    t_s: FloatArray
    valve1: IntArray
    valve2: IntArray

    def __init__(self, t_s: ArrayLike, valve1: ArrayLike, valve2: ArrayLike) -> None:
        self.t_s = np.asarray(t_s, float).ravel()
        self.valve1 = np.asarray(valve1, int).ravel()
        self.valve2 = np.asarray(valve2, int).ravel()
        if not (len(self.t_s) == len(self.valve1) == len(self.valve2)) or len(self.t_s) == 0:
            raise InputError("t_s, valve1 and valve2 must have the same, non-zero length")
        if np.any(np.diff(self.t_s) <= 0) or self.t_s[0] < 0:
            raise InputError("schedule times must be >= 0 and strictly increasing")
        for v in (self.valve1, self.valve2):
            if not np.all(np.isin(v, VALVE_CODES)):
                raise InputError("valve codes must be -1, 0 or +1")

    @classmethod
    def pulse(cls, t_open: float, muscle: int = 2, mode: str = "exhaust") -> ValveSchedule:
        """One valve opened at t = 0 for ``t_open`` seconds, then held (the paper's tests).

        Parameters
        ----------
        t_open : float
            Opening time [s].
        muscle : {1, 2}
        mode : {"exhaust", "fill"}
        """
        code = {"exhaust": -1, "fill": 1}[mode]
        v = [0, 0]
        v[muscle - 1] = code
        if t_open <= 0:
            return cls([0.0], [0], [0])
        return cls([0.0, t_open], [v[0], 0], [v[1], 0])

    @classmethod
    def from_file(cls, path: Path | str) -> ValveSchedule:
        """The schedule of a valve file (:func:`pam_casadi.data.load_valve_file`)."""
        d = load_valve_file(path)
        return cls(d["t_s"], d["valve1"], d["valve2"])

    @classmethod
    def from_samples(cls, t_s: ArrayLike, valve1: ArrayLike, valve2: ArrayLike) -> ValveSchedule:
        """Compress a sampled code sequence (one row per sample) to its switching rows."""
        t_s, v1, v2 = (np.asarray(a) for a in (t_s, valve1, valve2))
        keep = np.r_[True, (np.diff(v1) != 0) | (np.diff(v2) != 0)]
        return cls(t_s[keep], v1[keep], v2[keep])

    def codes_at(self, t: ArrayLike) -> tuple[IntArray, IntArray]:
        """Codes ``(valve1, valve2)`` in force at times ``t`` (array) [s]."""
        t = np.atleast_1d(np.asarray(t, float))
        i = np.searchsorted(self.t_s, t + 1e-12, side="right") - 1
        v1 = np.where(i >= 0, self.valve1[np.clip(i, 0, None)], 0)
        v2 = np.where(i >= 0, self.valve2[np.clip(i, 0, None)], 0)
        return v1, v2

    def segments(self, t_end: float) -> list[tuple[float, float, tuple[int, ...]]]:
        """``[(t_start, t_stop, (valve1, valve2)), ...]`` covering [0, t_end]."""
        starts = [0.0] + [t for t in self.t_s if 0 < t < t_end]
        stops = starts[1:] + [float(t_end)]
        return [(a, b, tuple(int(c[0]) for c in self.codes_at(a))) for a, b in zip(starts, stops)]

    def last_switch(self) -> float:
        """Time of the last row [s]."""
        return float(self.t_s[-1])

    def holds_at_end(self) -> bool:
        """Whether both valves hold (0) from the last row on."""
        return bool(self.valve1[-1] == 0 and self.valve2[-1] == 0)
