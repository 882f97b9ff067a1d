"""The two edges between the model and the plant: actuation (commands -> valves) and
sensors (states -> readings), each written once and used both ways.

*Actuation.* A valve command sent at ``t`` moves the valve at ``t + valve_delay_s``
(a transport delay, 0 by default). :class:`Actuation` maps a whole command schedule to the
schedule the valves follow; :class:`ValveLine` does the same step by step (a controller
sending one command per interval), so a command still in flight keeps acting across the
interval boundary instead of being replaced by a hold.

*Sensors.* The encoder reads ``theta`` [deg]; each pressure sensor reads its muscle's
gauge pressure plus an offset,

    p_i,read [kPa] = (P_i - p_atm + offset_i) / 1e3,

and the force gauges each muscle's total tension [N]. :func:`pressure_reading_kpa` and
:func:`pressure_from_reading_pa` are the two directions (symbolic or numeric: ``prm`` is a
:class:`~pam_casadi.params.ParameterSet`, or the dict of parameter symbols of
:func:`pam_casadi.params.symbols`, or :func:`named` of a parameter vector).
:class:`Sensors` adds seeded white noise to readings.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._typing import Expr, FloatArray, IntArray, ParamLookup
from .errors import InputError
from .params import NAMES
from .schedule import ValveSchedule

#: The measured signals and their units, in the order of the model's outputs.
SIGNAL_UNITS = {"theta_deg": "deg", "p1_kpa": "kPa (gauge)", "p2_kpa": "kPa (gauge)",
                "force1_n": "N", "force2_n": "N"}
SIGNALS = list(SIGNAL_UNITS)
OFFSET_NAMES = ("p1_sensor_offset_pa", "p2_sensor_offset_pa")


def named(p: Expr) -> dict[str, Expr]:
    """Name -> entry of a full parameter vector (numpy, DM, SX or MX), in :data:`NAMES`."""
    if isinstance(p, (ca.MX, ca.SX, ca.DM)):
        return {n: p[i] for i, n in enumerate(NAMES)}
    p = np.asarray(p, float).ravel()
    return {n: float(p[i]) for i, n in enumerate(NAMES)}


def pressure_reading_kpa(p_abs: Expr, prm: ParamLookup, muscle: int) -> Expr:
    """What muscle ``muscle``'s sensor reads [kPa gauge] at absolute pressure ``p_abs`` [Pa]."""
    return (p_abs - prm["p_atm_pa"] + prm[OFFSET_NAMES[muscle - 1]]) / 1e3


def pressure_from_reading_pa(reading_kpa: Expr, prm: ParamLookup, muscle: int) -> Expr:
    """Absolute pressure [Pa] behind a reading of muscle ``muscle``'s sensor [kPa gauge]."""
    return prm["p_atm_pa"] + 1e3 * reading_kpa - prm[OFFSET_NAMES[muscle - 1]]


def state_from_readings(theta_deg: Expr, p1_kpa: Expr, p2_kpa: Expr, prm: ParamLookup,
                        omega_rad_s: Expr = 0.0, n_x: int = 4,
                        from_sensors: tuple[bool, bool] = (True, True)) -> Expr:
    """Model state behind angle and pressure readings (speed given, hysteresis forces 0).

    Parameters
    ----------
    theta_deg, p1_kpa, p2_kpa : float or casadi expression
        Readings [deg, kPa gauge].
    from_sensors : (bool, bool)
        Whether each pressure is a sensor reading (its offset is taken off) or a true
        gauge pressure (a set-up value, e.g. the paper's 548 kPa).

    Returns
    -------
    numpy.ndarray or casadi expression
        ``[theta rad, omega rad/s, P1, P2 Pa abs(, z1, z2 N)]``.
    """
    parts = [theta_deg * np.pi / 180.0, omega_rad_s]
    for i, (reading, sensed) in enumerate(zip((p1_kpa, p2_kpa), from_sensors)):
        p = pressure_from_reading_pa(reading, prm, i + 1)
        parts.append(p if sensed else p + prm[OFFSET_NAMES[i]])
    parts += [0.0] * (n_x - 4)
    if any(isinstance(v, (ca.MX, ca.SX)) for v in parts):
        return ca.vertcat(*parts)
    return np.array([float(v) for v in parts])


@dataclass(frozen=True)
class Actuation:
    """Commands -> valve positions: a transport delay ``delay_s`` [s] on both valves."""

    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.delay_s) and self.delay_s >= 0):
            raise InputError(f"valve delay must be a finite number >= 0 s, got {self.delay_s}")

    @classmethod
    def of(cls, params: ParamLookup) -> Actuation:
        """The actuation edge of a parameter set (its ``valve_delay_s``)."""
        return cls(float(params["valve_delay_s"]))

    def arrival(self, t_command: ArrayLike) -> FloatArray:
        """When commands sent at ``t_command`` [s] move the valves: ``t + delay_s``."""
        return np.asarray(t_command, float) + self.delay_s

    def applied(self, commands: ValveSchedule) -> ValveSchedule:
        """The schedule the valves follow for command schedule ``commands``: every row
        ``delay_s`` later, both valves holding until the first command arrives."""
        if self.delay_s <= 0:
            return commands
        return ValveSchedule(np.r_[0.0, self.arrival(commands.t_s)], np.r_[0, commands.valve1],
                             np.r_[0, commands.valve2])

    def applied_codes(self, commands: ValveSchedule, t: ArrayLike) -> tuple[IntArray, IntArray]:
        """Codes acting at times ``t`` [s] (two arrays)."""
        return self.applied(commands).codes_at(t)


@dataclass
class ValveLine:
    """Commands sent one at a time, as the valves see them (the stepwise actuation edge).

    Parameters
    ----------
    actuation : Actuation
    initial : (int, int)
        Codes acting before the first command (both hold by default).
    """

    actuation: Actuation = field(default_factory=Actuation)
    initial: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        self._t: list[float] = []
        self._codes: list[tuple[int, int]] = []

    def send(self, t: float, codes: Sequence[int]) -> None:
        """Record command ``codes`` (valve1, valve2) sent at time ``t`` [s]."""
        if self._t and t < self._t[-1] - 1e-12:
            raise InputError(f"commands must be sent in time order ({t} < {self._t[-1]})")
        self._t.append(float(t))
        self._codes.append((int(codes[0]), int(codes[1])))

    def commands(self) -> ValveSchedule:
        """Everything sent so far, as a :class:`ValveSchedule` of commands."""
        if not self._t:
            return ValveSchedule([0.0], [self.initial[0]], [self.initial[1]])
        t = np.array(self._t)
        keep = np.r_[np.diff(t) > 1e-12, True]  # a later command at the same time wins
        c = np.array(self._codes)[keep]
        return ValveSchedule(t[keep], c[:, 0], c[:, 1])

    def applied_over(self, t0: float, t1: float) -> ValveSchedule:
        """What the valves do over ``[t0, t1]``, as a schedule with time 0 at ``t0``.

        Each command acts from its send time plus the delay; the code in force at ``t0``
        is whatever arrived last before it (the previous command, not a hold).
        """
        arrivals = list(zip(self.actuation.arrival(self._t), self._codes))
        current = self.initial
        rows: list[tuple[float, tuple[int, int]]] = []
        for ta, c in arrivals:
            if ta <= t0 + 1e-12:
                current = c
            elif ta < t1 - 1e-12:
                rows.append((ta - t0, c))
        times = [0.0] + [r[0] for r in rows]
        codes = [current] + [r[1] for r in rows]
        keep = [0] + [i for i in range(1, len(times)) if times[i] - times[i - 1] > 1e-12]
        if len(keep) < len(times):  # two arrivals at one instant: the later one acts
            merged_t: list[float] = []
            merged_c: list[tuple[int, int]] = []
            for t, c in zip(times, codes):
                if merged_t and t - merged_t[-1] <= 1e-12:
                    merged_c[-1] = c
                else:
                    merged_t.append(t)
                    merged_c.append(c)
            times, codes = merged_t, merged_c
        table = np.array(codes)
        return ValveSchedule(times, table[:, 0], table[:, 1])


#: Default sensor noise (standard deviations): an encoder of 2500 pulses/rev reads to
#: about 0.05 deg, the pressure transducers 1 kPa, the force gauge 5 N.
DEFAULT_NOISE = {"theta_deg": 0.05, "p1_kpa": 1.0, "p2_kpa": 1.0, "force1_n": 5.0,
                 "force2_n": 5.0}


@dataclass
class Sensors:
    """Seeded white measurement noise on the readings of :data:`SIGNALS`.

    The offsets are parameters of the model (its outputs already read through
    :func:`pressure_reading_kpa`); this object adds the noise.

    Parameters
    ----------
    noise : dict
        Signal -> standard deviation in the signal's unit (missing: noiseless).
    seed : int
    """

    noise: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_NOISE))
    seed: int = 0

    def __post_init__(self) -> None:
        for k, v in self.noise.items():
            if k not in SIGNAL_UNITS:
                raise InputError(f"unknown signal {k!r}; known: {', '.join(SIGNALS)}")
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"noise of {k} must be a finite number >= 0, got {v}")
        self.rng: np.random.Generator = np.random.default_rng(self.seed)

    def measure(self, readings: Mapping[str, ArrayLike]) -> dict[str, float | FloatArray]:
        """Noisy copy of ``readings`` (dict signal -> value or array)."""
        out: dict[str, float | FloatArray] = {}
        for k, value in readings.items():
            v = np.asarray(value, float)
            s = self.noise.get(k, 0.0)
            noisy = v + s * self.rng.standard_normal(v.shape) if s > 0 else v.copy()
            out[k] = float(noisy) if noisy.ndim == 0 else noisy
        return out
