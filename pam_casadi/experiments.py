"""The experiments the project knows, each defined once.

- The paper's exhaust pulses (Tables 3 and 4, Figs. 8-16): from the set-up (theta = 0,
  both muscles at 548 kPa) muscle 2's valve exhausts for T0 = 0.1 ... 1.5 s, then holds.
- The paper's deflate-then-fill tests (Figs. 17-18): muscle 2 exhausts for T_od, holds,
  and is filled for T_oi from :data:`FILL_START_S` on. The paper does not give the fill's
  start; 1.5 s leaves the arm settled after the longest deflation's oscillation.
- Seeded random valve sequences (the random part of a diagnosis set).

Each function returns ``{name: (schedule, duration_s)}``.
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import TypeAlias

import numpy as np

from .errors import InputError
from .schedule import ValveSchedule

#: named experiments: name -> (the commands, the duration [s])
ExperimentSet: TypeAlias = dict[str, tuple[ValveSchedule, float]]

#: Opening times of the paper's 15 exhaust experiments [s].
PAPER_T_OPEN_S = tuple(float(t) for t in np.round(np.arange(0.1, 1.55, 0.1), 10))
#: (T_od, T_oi) of the paper's Figs. 17 and 18 [s].
DEFLATE_FILL = ((0.76, 0.28), (0.92, 0.16))
#: When the fill of a deflate-then-fill test starts [s].
FILL_START_S = 1.5
#: Time left after a fill closes, for the arm to settle [s].
FILL_SETTLE_S = 1.5
#: The exhaust pulses of the ten-experiment diagnosis set (``mix``).
MIX_T_OPEN_S = (0.1, 0.4, 0.7, 1.0, 1.3)
KINDS = ("paper", "fills", "random", "all", "mix")


def exhaust_name(t_open: float) -> str:
    """``exhaust_<T0>``, the name of a paper exhaust pulse."""
    return f"exhaust_{t_open:g}"


def exhaust_pulse(t_open: float, duration: float = 2.5) -> tuple[ValveSchedule, float]:
    """One paper exhaust pulse of muscle 2: ``(schedule, duration)``."""
    return ValveSchedule.pulse(float(t_open)), float(duration)


def deflate_then_fill(t_deflate: float, t_inflate: float) -> tuple[ValveSchedule, float]:
    """Figs. 17-18: exhaust muscle 2 for ``t_deflate``, fill it for ``t_inflate`` from
    :data:`FILL_START_S`; ``(schedule, duration)``."""
    t_fill = FILL_START_S
    if not 0 < t_deflate < t_fill:
        raise InputError(f"the deflation must end before the fill starts at {t_fill} s")
    sched = ValveSchedule([0.0, t_deflate, t_fill, t_fill + t_inflate], [0, 0, 0, 0],
                          [-1, 0, 1, 0])
    return sched, t_fill + t_inflate + FILL_SETTLE_S


def deflate_fill_name(t_deflate: float, t_inflate: float) -> str:
    """``deflate_<T_od>_fill_<T_oi>``, the name of a deflate-then-fill test."""
    return f"deflate_{t_deflate:g}_fill_{t_inflate:g}"


def paper_pulses(t_opens: Iterable[float] = PAPER_T_OPEN_S,
                 duration: float = 2.5) -> ExperimentSet:
    """``{exhaust_T0: (schedule, duration)}`` for each opening time."""
    return {exhaust_name(t): exhaust_pulse(t, duration) for t in t_opens}


def fills(pairs: Iterable[tuple[float, float]] = DEFLATE_FILL) -> ExperimentSet:
    """``{deflate_..._fill_...: (schedule, duration)}`` for each (T_od, T_oi)."""
    return {deflate_fill_name(a, b): deflate_then_fill(a, b) for a, b in pairs}


def random_sequences(n: int, seed: int = 0) -> ExperimentSet:
    """``n`` seeded random valve sequences (2-5 rows before 1.2 s, then a hold)."""
    rng = np.random.default_rng(seed)
    out: ExperimentSet = {}
    for i in range(n):
        k = int(rng.integers(2, 6))
        t = np.r_[0.0, np.sort(rng.uniform(0.05, 1.2, k - 1))]
        t = np.unique(np.round(t, 2))
        v1, v2 = rng.integers(-1, 2, t.size), rng.integers(-1, 2, t.size)
        t_hold = round(float(t[-1] + rng.uniform(0.1, 0.4)), 2)
        out[f"random_{i + 1}"] = (ValveSchedule(np.r_[t, t_hold], np.r_[v1, 0], np.r_[v2, 0]),
                                  t_hold + 1.5)
    return out


def experiment_set(kind: str = "paper", n_random: int = 5, seed: int = 0,
                   duration: float = 2.5) -> ExperimentSet:
    """Named ``(schedule, duration)`` pairs.

    ``kind``: ``paper`` (the 15 exhaust pulses), ``fills`` (the two deflate-then-fill
    tests), ``random`` (``n_random`` seeded sequences), ``all``, or ``mix``: ten
    experiments for a diagnosis, five exhaust pulses (:data:`MIX_T_OPEN_S`), both fills
    and three random sequences.
    """
    if kind not in KINDS:
        raise InputError(f"kind must be one of {', '.join(KINDS)}")
    if kind == "mix":
        return {**paper_pulses(MIX_T_OPEN_S, duration), **fills(), **random_sequences(3, seed)}
    exps: ExperimentSet = {}
    if kind in ("paper", "all"):
        exps.update(paper_pulses(duration=duration))
    if kind in ("fills", "all"):
        exps.update(fills())
    if kind in ("random", "all"):
        exps.update(random_sequences(n_random, seed))
    return exps
