"""One experiment: the valve commands sent, and what the sensors read (or nothing yet).

The same object is what a simulation produces (:meth:`pam_casadi.simulate.Trace.to_experiment`),
what a trace file holds (:meth:`Experiment.from_columns`), what identification and
diagnosis fit, and what ``pam synth`` writes. Signals are named with their units
(:data:`pam_casadi.measurement.SIGNAL_UNITS`); a sample not measured is NaN, and
:meth:`Experiment.mask` says which are.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._typing import Expr, FloatArray, ParamLookup
from .errors import InputError
from .measurement import SIGNAL_UNITS, SIGNALS, state_from_readings
from .params import P0_KPA
from .schedule import ValveSchedule

#: The set-up of the paper's experiments: at rest at theta = 0, both muscles at 548 kPa.
SETUP_READINGS = {"theta_deg": 0.0, "p1_kpa": P0_KPA, "p2_kpa": P0_KPA}


@dataclass
class Experiment:
    """Valve commands with their times, and the measured signals at the sample times.

    Attributes
    ----------
    name : str
    schedule : ValveSchedule
        The commands as sent (the valves follow them through the actuation edge).
    duration_s : float
        Length of the experiment [s].
    t_s : numpy.ndarray
        Sample times [s] (empty for an experiment not yet run).
    signals : dict
        Signal name (:data:`~pam_casadi.measurement.SIGNALS`) -> samples, NaN = missing.
    x0 : numpy.ndarray or None
        Known initial state (true, SI). None: it follows from the first readings
        (:meth:`initial_state`).
    """

    name: str
    schedule: ValveSchedule
    duration_s: float
    t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    signals: dict[str, FloatArray] = field(default_factory=dict)
    x0: FloatArray | None = None

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, float).ravel()
        unknown = set(self.signals) - set(SIGNAL_UNITS)
        if unknown:
            raise InputError(f"unknown signal(s) {sorted(unknown)}; known: {SIGNALS}")
        self.signals = {k: np.asarray(v, float).ravel() for k, v in self.signals.items()}
        for k, v in self.signals.items():
            if v.size != self.t_s.size:
                raise InputError(f"signal {k} has {v.size} samples, t_s has {self.t_s.size}")
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise InputError(f"experiment {self.name}: duration must be positive")

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def planned(cls, name: str, schedule: ValveSchedule, duration_s: float,
                x0: FloatArray | None = None) -> Experiment:
        """An experiment defined by its commands alone (nothing measured yet)."""
        return cls(name, schedule, float(duration_s), x0=x0)

    @classmethod
    def from_columns(cls, name: str, cols: Mapping[str, ArrayLike]) -> Experiment:
        """From one experiment's trace columns (``t_s, valve1, valve2`` and any signals,
        as :func:`pam_casadi.data.load_traces` returns them): the valve columns hold the
        code in force from each sample on."""
        t = np.asarray(cols["t_s"], float)
        sched = ValveSchedule.from_samples(t, np.asarray(cols["valve1"]).astype(int),
                                           np.asarray(cols["valve2"]).astype(int))
        sig = {c: np.asarray(cols[c], float) for c in SIGNALS if c in cols}
        return cls(name, sched, float(t[-1] - t[0]) if t.size > 1 else 1e-3, t, sig)

    # -- access -----------------------------------------------------------------------------
    def signal(self, name: str) -> FloatArray:
        """Samples of ``name`` (all NaN where the signal was not measured at all)."""
        return self.signals.get(name, np.full(self.t_s.size, np.nan))

    def mask(self, name: str) -> NDArray[np.bool_]:
        """Which samples of ``name`` are measured."""
        return np.isfinite(self.signal(name))

    def measured_signals(self) -> list[str]:
        """The signals with at least one measured sample."""
        return [c for c in SIGNALS if self.mask(c).any()]

    def initial_readings(self) -> tuple[dict[str, float], tuple[bool, bool]]:
        """First-sample readings of angle and pressures where measured, else the paper's
        set-up; and for each pressure whether it is a reading (True) or the set-up."""
        out: dict[str, float] = {}
        sensed: dict[str, bool] = {}
        for c, default in SETUP_READINGS.items():
            v = self.signal(c)[0] if self.t_s.size else np.nan
            out[c] = float(v) if np.isfinite(v) else default
            sensed[c] = bool(np.isfinite(v))
        return out, (sensed["p1_kpa"], sensed["p2_kpa"])

    def initial_state(self, params: ParamLookup | None, n_x: int = 4) -> Expr:
        """The state at the first sample: ``x0`` if known, else from the first readings
        through the sensor edge (offsets taken off readings, not off set-up values; then
        ``params`` is required)."""
        if self.x0 is not None:
            x0 = np.asarray(self.x0, float)
            return np.r_[x0, np.zeros(n_x - x0.size)] if x0.size < n_x else x0
        if params is None:
            raise InputError(f"experiment {self.name}: no known initial state; the parameters "
                             "are needed to read it from the first readings")
        r, sensed = self.initial_readings()
        return state_from_readings(r["theta_deg"], r["p1_kpa"], r["p2_kpa"], params, n_x=n_x,
                                   from_sensors=sensed)

    def columns(self) -> dict[str, Any]:
        """Trace CSV columns (:data:`pam_casadi.data.TRACE_COLUMNS`) of this experiment."""
        n = self.t_s.size
        v1, v2 = self.schedule.codes_at(self.t_s)
        out: dict[str, Any] = {"experiment": [self.name] * n, "t_s": self.t_s, "valve1": v1,
                               "valve2": v2}
        out.update({c: self.signal(c) for c in SIGNALS})
        return out

    def decimated(self, step: int) -> Experiment:
        """Every ``step``-th sample (the commands stay exact)."""
        idx = np.arange(0, self.t_s.size, int(step))
        return Experiment(self.name, self.schedule, self.duration_s, self.t_s[idx],
                          {k: v[idx] for k, v in self.signals.items()}, self.x0)


def experiments_from_traces(traces: Mapping[str, Mapping[str, ArrayLike]]) -> list[Experiment]:
    """``{name: columns}`` (as :func:`pam_casadi.data.load_traces` returns) -> experiments."""
    return [Experiment.from_columns(name, cols) for name, cols in traces.items()]


def columns_of(experiments: Iterable[Experiment]) -> dict[str, NDArray[Any]]:
    """Trace CSV columns of several experiments, stacked in order."""
    cols: dict[str, list[Any]] = {}
    for e in experiments:
        for k, v in e.columns().items():
            cols.setdefault(k, []).extend(list(v))
    return {k: (np.array(v, dtype=object) if k == "experiment" else np.array(v))
            for k, v in cols.items()}
