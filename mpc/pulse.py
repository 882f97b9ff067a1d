"""Valve openings shorter than the control interval: the command and its rounding.

An on/off valve driven at 50 Hz whose commands only change on the 20 ms grid moves the
arm by a whole quantum per correction (on the nominal model at the targets of the steps
-10, -25, -5 deg, 0.11-0.99 deg per 20 ms opening, as much as a 0.5 deg band). A
controller board times a valve edge to well below a millisecond, so a command can open a
valve for part of the interval:

    valve v acts with code c_v over [t_k + a_v, t_k + a_v + on_v] and holds otherwise.

:class:`ValveCommand` is that command and :meth:`ValveCommand.edges` its one expansion
into the plain code changes ``(offset, (code1, code2))`` that a
:class:`pam_casadi.measurement.ValveLine`, a stepped plant and the estimators receive
(:func:`send_command`, :func:`step_plant`): the actuation edge itself (delay, what acts
when) stays the model package's.

:class:`PulseRounding` turns the relaxed first-interval weights into such a command: the
relaxed weight of a valve's fill (or exhaust) mode is the share of the interval over which
the relaxed model lets that mode act, so the opening time is that share of ``dt``,
quantised to ``resolution_s`` with the quantisation error carried to the next sample (the
sum-up rounding memory on the fine grid), openings below ``min_on_s`` dropped (kept in the
memory), a valve kept closed for ``min_off_s`` after it closed. A valve whose weight is 1
stays open the whole interval, as with plain sum-up rounding.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.errors import PamError

from ._types import FloatArray

if TYPE_CHECKING:
    from pam_casadi.measurement import ValveLine

#: What a stepped plant returns: readings by name (deg, kPa, N).
Readings = dict[str, Any]


@dataclass(frozen=True)
class ValveCommand:
    """Valve codes and when each acts within the interval.

    Attributes
    ----------
    codes : (int, int)
        Codes (modes) of valve 1 and valve 2 in {-1, 0, +1} for the interval.
    on_s : (float, float)
        How long each valve's code acts [s]; the valve holds outside
        ``[start_s, start_s + on_s]``. ``inf`` (the default) acts over the whole interval.
    start_s : (float, float)
        When each valve's opening starts, from the send time [s] (default 0).
    """

    codes: tuple[int, int]
    on_s: tuple[float, float] = (np.inf, np.inf)
    start_s: tuple[float, float] = (0.0, 0.0)

    def edges(self, dt: float) -> list[tuple[float, tuple[int, int]]]:
        """The code changes within an interval of ``dt`` [s]: ``[(offset [s], (c1, c2)),
        ...]`` starting at offset 0, in time order, each differing from the one before."""
        spans = [(float(a), float(a) + float(o)) if c != 0 else (0.0, np.inf)
                 for c, o, a in zip(self.codes, self.on_s, self.start_s)]
        cuts = sorted({t for span in spans for t in span if 0.0 < t < dt - 1e-12} | {0.0})
        out: list[tuple[float, tuple[int, int]]] = []
        for t in cuts:
            c1, c2 = (int(c) if a - 1e-12 <= t < b - 1e-12 else 0
                      for c, (a, b) in zip(self.codes, spans))
            codes = (c1, c2)
            if not out or out[-1][1] != codes:
                out.append((t, codes))
        return out

    def segments(self, dt: float) -> list[tuple[tuple[int, int], float]]:
        """``[(codes, duration [s]), ...]`` covering ``dt``: :meth:`edges` with lengths."""
        e = self.edges(dt)
        ends = [t for t, _ in e[1:]] + [dt]
        return [(c, b - a) for (a, c), b in zip(e, ends) if b - a > 1e-12]

    def weights(self, dt: float) -> FloatArray:
        """The mode weights (6) of the interval: each mode's share of ``dt`` (what the
        relaxed model sees of this command)."""
        w = np.zeros(6)
        for codes, h in self.segments(dt):
            for v, c in enumerate(codes):
                w[3 * v + (1 - c)] += h / dt
        return w


def as_command(u: ValveCommand | Sequence[float]) -> ValveCommand:
    """``u`` as a :class:`ValveCommand` (a pair of codes acts over the whole interval)."""
    if isinstance(u, ValveCommand):
        return u
    return ValveCommand((int(u[0]), int(u[1])))


def send_command(line: ValveLine, t: float, u: ValveCommand | Sequence[float], dt: float) -> None:
    """Send command ``u`` (codes or :class:`ValveCommand`) at ``t`` [s] on a
    :class:`pam_casadi.measurement.ValveLine`: one send per edge of the interval ``dt``."""
    for offset, codes in as_command(u).edges(dt):
        line.send(t + offset, codes)


def step_plant(step: Callable[[tuple[int, int], float], Readings],
               u: ValveCommand | Sequence[float], dt: float) -> Readings:
    """Advance a stepped plant by ``dt`` [s] under command ``u``: ``step(codes, h)`` is
    called once per segment (:meth:`ValveCommand.segments`); the last call's readings."""
    y = None
    for codes, h in as_command(u).segments(dt):
        y = step(codes, h)
    assert y is not None  # the segments cover dt: at least one
    return y


class PulseRounding:
    """The first interval's relaxed weights as openings of part of the interval.

    Per valve, with ``a = [fill, hold, exhaust]`` the relaxed weights and ``acc`` the
    memory [s] of the fill and exhaust modes:

        acc_m <- acc_m + a_m dt,   m = argmax(acc_fill, acc_exhaust),
        on = dt q(min(acc_m, dt) / dt),   acc_m <- acc_m - on,

    ``q`` rounding to ``resolution_s``, to 0 below ``min_on_s`` (or while the valve has
    been closed for less than ``min_off_s``) and to the whole interval within ``min_on_s``
    of it; the memory is kept in ``[-resolution_s, dt]``. A partial
    opening continues the valve's opening of the previous interval where that one was
    still open at its end (in the same mode): it then starts at the interval's start;
    otherwise it ends at the interval's end, so that the next interval's opening can
    continue it. A train of partial openings thus opens and closes the valve once per two
    intervals, not twice per interval.

    Parameters
    ----------
    dt : float
        Control interval [s].
    resolution_s : float
        Time resolution of a valve edge [s], at most ``dt``.
    min_on_s : float
        Shortest opening [s]; shorter ones are not sent (their time stays in the memory).
    min_off_s : float
        Shortest time a valve stays closed after it closed [s] (the memory accumulates
        meanwhile, so the next opening is the longer): without it, on a plant whose arm
        sticks (static friction) the loop sends a train of short openings that each move
        the arm too little, two valve edges apiece.
    """

    dt: float
    resolution_s: float
    min_on_s: float
    min_off_s: float
    memory: FloatArray
    open_at_end: list[int]
    closed_for: list[float]

    def __init__(self, dt: float, resolution_s: float, min_on_s: float = 0.0,
                 min_off_s: float = 0.0) -> None:
        self.dt = float(dt)
        if not (0 < resolution_s <= self.dt) or not (0 <= min_on_s <= self.dt):
            raise PamError(f"pulse resolution {resolution_s} s must be in (0, dt = {dt} s] "
                           f"and the shortest opening {min_on_s} s in [0, dt]")
        self.resolution_s, self.min_on_s = float(resolution_s), float(min_on_s)
        self.min_off_s = float(min_off_s)
        self.memory = np.zeros(4)   # fill1, exhaust1, fill2, exhaust2 [s]
        self.open_at_end = [0, 0]   # the code each valve had at the previous interval's end
        self.closed_for = [np.inf, np.inf]   # how long each valve has been closed [s]

    def reset(self) -> None:
        """Forget the memory: both valves hold over this interval (a hold the controller
        sends without rounding); the time since each valve closed runs on."""
        self.memory = np.zeros(4)
        for v in range(2):
            self.closed_for[v] = (0.0 if self.open_at_end[v] else self.closed_for[v]) + self.dt
        self.open_at_end = [0, 0]

    def make_step(self, w_first: ArrayLike) -> ValveCommand:
        """:class:`ValveCommand` for the first interval's weights ``w_first`` (6)."""
        w = np.asarray(w_first, float).ravel()
        res, dt, lo = self.resolution_s, self.dt, self.min_on_s
        codes, on, start = [], [], []
        for v in range(2):
            acc = self.memory[2 * v:2 * v + 2]
            acc += np.array([w[3 * v], w[3 * v + 2]]) * dt
            m = int(np.argmax(acc))
            t_on = res * np.round(min(acc[m], dt) / res)
            resting = self.open_at_end[v] == 0 and self.closed_for[v] < self.min_off_s - 1e-9
            if t_on < lo - 1e-12 or resting:
                t_on = 0.0
            elif t_on > dt - lo + 1e-12:
                t_on = dt
            acc[m] -= t_on
            np.clip(acc, -res, dt, out=acc)
            code = (1, -1)[m] if t_on > 0 else 0
            a = 0.0 if t_on >= dt or self.open_at_end[v] == code else dt - t_on
            codes.append(code)
            on.append(float(t_on) if 0 < t_on < dt else np.inf)
            start.append(float(a) if 0 < t_on < dt else 0.0)
            self.open_at_end[v] = code if (t_on >= dt or a > 0) else 0
            if self.open_at_end[v]:
                self.closed_for[v] = 0.0
            else:
                self.closed_for[v] = (self.closed_for[v] + dt if t_on == 0 else dt - t_on)
        return ValveCommand((codes[0], codes[1]), (on[0], on[1]), (start[0], start[1]))
