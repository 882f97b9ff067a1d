"""From relaxed mode weights to on/off schedules: sum-up rounding and CIA (MILP).

Combinatorial integral approximation (Sager; Jung, Reinelt & Sager): choose one-hot
integer weights ``b`` close to the relaxed ``a`` in the integrated sense,

    min_b  max_{k, m} | sum_{j <= k} (a_{m,j} - b_{m,j}) dt |,

which bounds the state deviation of the integer schedule from the relaxed one (the
dynamics are affine in the weights). Sum-up rounding solves it greedily with the bound
``(n_modes - 1) dt``-type guarantee; the MILP adds a maximum number of switches and a
minimum dwell time, solved with ``scipy.optimize.milp`` (HiGHS). Each valve is its own
three-mode problem: the valves' CIA constraints do not couple.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import Bounds, LinearConstraint, milp

from pam_casadi.errors import PamError, SolverError

from ._types import FloatArray

CODES = np.array([1, 0, -1])  # fill, hold, exhaust: the weight order of each valve


def split_valves(w: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """6 x N weights -> two 3 x N blocks (valve 1, valve 2)."""
    w = np.asarray(w, float)
    return w[:3], w[3:]


def codes_of(w: ArrayLike) -> tuple[NDArray[np.int_], NDArray[np.int_]]:
    """Valve codes (valve1, valve2 arrays) of one-hot weights (6 x N)."""
    w1, w2 = split_valves(w)
    return CODES[np.argmax(w1, axis=0)], CODES[np.argmax(w2, axis=0)]


def weights_of(codes1: ArrayLike, codes2: ArrayLike) -> FloatArray:
    """One-hot 6 x N weights of two code sequences."""
    def one(c: ArrayLike) -> FloatArray:
        c = np.asarray(c, int)
        out = np.zeros((3, c.size))
        out[np.searchsorted(-CODES, -c), np.arange(c.size)] = 1.0
        return out
    return np.vstack([one(codes1), one(codes2)])


def _sur_step(acc: FloatArray, a: ArrayLike, dt: float) -> int:
    """One sum-up rounding step: ``acc += a dt``, choose ``m = argmax acc``, ``acc_m -= dt``.

    ``acc`` (the memory ``sum_j (a_j - b_j) dt`` [s] of one valve) is updated in place;
    returns the chosen mode index.
    """
    acc += np.asarray(a, float) * dt
    m = int(np.argmax(acc))
    acc[m] -= dt
    return m


def sum_up_rounding(a: ArrayLike, dt: float = 1.0) -> FloatArray:
    """Sum-up rounding of one valve's relaxed weights ``a`` (3 x N) -> one-hot (3 x N)."""
    a = np.asarray(a, float)
    b = np.zeros_like(a)
    acc = np.zeros(a.shape[0])
    for k in range(a.shape[1]):
        b[_sur_step(acc, a[:, k], dt), k] = 1.0
    return b


@dataclass
class RoundingSettings:
    """How the controller turns relaxed mode weights into valve codes.

    Attributes
    ----------
    method : {"sur"}
        Sum-up rounding of the first interval with the memory carried between samples
        (:class:`SumUpRounding`); the only method for the closed loop.
    deadband_deg : float
        Within this angle error [deg] of a constant target (and below
        ``deadband_speed_deg_s``) both valves hold: the relaxed optimum stays slightly
        fractional near the target, and rounding it makes on/off valves chatter (0 switches
        the deadband off).
    deadband_speed_deg_s : float
        Speed [deg/s] below which the deadband applies.
    deadband_exit_deg : float
        Hysteresis of the deadband: once holding, the valves stay held until the angle
        error exceeds this [deg] (or the speed its limit, or the target changes); the larger
        of it and ``deadband_deg`` is used. With an estimator that predicts through the
        valve delay and the estimated disturbances, the predicted error of a held arm
        wanders by a few tenths of a degree with the estimates' noise; without hysteresis
        the valves chatter on it.
    predictive_hold : bool
        With a disturbance estimate (an estimator other than ``none``), decide the hold
        on the model's prediction of the held arm instead of the instantaneous error and
        speed: hold while the angle predicted over the horizon with both valves held (from
        the state at the command's arrival, with the estimated disturbances) stays within
        ``hold_band_deg`` of a constant target (``deadband_exit_deg`` once holding). The
        held arm is a lightly damped oscillator (the closed chambers' stiffness): a check
        of the instantaneous speed holds it at the turning point of a swing and lets the
        swing grow into a limit cycle; the prediction sees the swing. A held sample needs
        no OCP solve (the next solve starts from the all-hold plan).
    hold_band_deg : float
        Entry band of the predictive hold [deg]: half the valves' quantum. The smallest
        correction is one sample of one valve (20 ms); on the nominal model at the
        co-contraction of the steps it moves the arm's rest angle by 0.2-0.55 deg
        (fill 0.2-0.27, exhaust 0.42-0.59), so an error below about half of that cannot be
        reduced by any pulse: correcting it overshoots to the other side and the loop
        limit-cycles on the quantum.
    cancel_opposed : bool
        With the predictive hold: before sum-up rounding, move the part of a valve's
        relaxed weights common to fill and exhaust to hold (``m = min(fill, exhaust)``).
        The relaxed OCP mixes fill and exhaust of one valve to emulate a proportional
        valve; rounded sample by sample that mix becomes direct fill-exhaust reversals of
        an on/off valve (two switches and a quantum of air each, whose effects largely
        cancel): on the tuning plants they were 60-75 % of all switches. Cancelling keeps
        the net direction of the valve's action and the larger part of it (it is not
        flow-exact: fill and exhaust flows differ).
    pulse_resolution_s : float
        Time resolution [s] of a valve opening shorter than the control interval
        (:class:`mpc.pulse.PulseRounding`: the relaxed weight of a mode is the share of
        the interval the valve opens for, from the interval's start); 0 (default) rounds
        whole intervals by sum-up rounding.
    min_pulse_s : float
        Shortest opening sent with ``pulse_resolution_s`` > 0 [s].
    min_pause_s : float
        With ``pulse_resolution_s`` > 0: shortest time a valve stays closed after closing
        [s] (:class:`mpc.pulse.PulseRounding` ``min_off_s``).
    """

    method: str = "sur"
    deadband_deg: float = 0.15
    deadband_speed_deg_s: float = 2.0
    deadband_exit_deg: float = 0.35
    predictive_hold: bool = True
    hold_band_deg: float = 0.25
    cancel_opposed: bool = True
    pulse_resolution_s: float = 0.0
    min_pulse_s: float = 0.002
    min_pause_s: float = 0.0

    @classmethod
    def valve_timing(cls, kind: str = "interval") -> RoundingSettings:
        """The settings of a valve timing: ``interval`` (the defaults: each opening lasts
        whole control intervals) or ``pulse`` (openings of part of the interval at 1 ms
        resolution, 5 ms shortest, a valve closed for at least 100 ms after it closed;
        the predictive hold's bands unchanged)."""
        if kind == "interval":
            return cls()
        if kind == "pulse":
            return cls(pulse_resolution_s=0.001, min_pulse_s=0.005, min_pause_s=0.1)
        raise PamError(f"unknown valve timing {kind!r}: 'interval' or 'pulse'")

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> RoundingSettings:
        if self.method != "sur":
            raise PamError(f"closed-loop rounding must be 'sur', got {self.method!r}")
        for name in ("deadband_deg", "deadband_speed_deg_s", "deadband_exit_deg",
                     "hold_band_deg", "pulse_resolution_s", "min_pulse_s",
                     "min_pause_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise PamError(f"{name} must be a finite number >= 0, got {v}")
        return self


class SumUpRounding:
    """Sum-up rounding sample by sample, the memory carried from one sample to the next.

    At each sample the first interval's relaxed weights ``a`` of each valve are added to
    its memory, the mode with the largest accumulated weight is applied and ``dt`` taken
    off it (:func:`sum_up_rounding` over the samples, one column at a time):

        acc <- acc + a dt,   m = argmax acc,   acc_m <- acc_m - dt.

    Parameters
    ----------
    dt : float
        Control interval [s].
    """

    dt: float
    memory: FloatArray

    def __init__(self, dt: float) -> None:
        self.dt = float(dt)
        self.memory = np.zeros(6)

    def reset(self) -> None:
        """Forget the memory (after a hold that was not a rounding decision)."""
        self.memory = np.zeros(6)

    def make_step(self, w_first: ArrayLike) -> tuple[int, int]:
        """Codes ``(valve1, valve2)`` for the first interval's weights ``w_first`` (6)."""
        w = np.asarray(w_first, float).ravel()
        codes = []
        for v in range(2):
            acc = self.memory[3 * v:3 * v + 3]          # a view: updated in place
            codes.append(int(CODES[_sur_step(acc, w[3 * v:3 * v + 3], self.dt)]))
        return codes[0], codes[1]


def integral_error(a: ArrayLike, b: ArrayLike, dt: float = 1.0) -> float:
    """``max_{k,m} |sum_{j<=k} (a - b) dt|`` of one valve."""
    return float(np.max(np.abs(np.cumsum((np.asarray(a) - np.asarray(b)) * dt, axis=1))))


def count_switches(b: ArrayLike) -> int:
    """Number of changes of mode in a one-hot schedule (3 x N)."""
    m = np.argmax(np.asarray(b), axis=0)
    return int(np.sum(m[1:] != m[:-1]))


def cia_milp(a: ArrayLike, dt: float = 1.0, max_switches: int | None = None, min_dwell: int = 1,
             previous: int | None = None, time_limit: float = 10.0) -> tuple[FloatArray, float]:
    """CIA of one valve's weights as a MILP with switch and dwell limits.

    (One function of about 90 lines on purpose: it writes the MILP's variables and its
    constraint families, one-hot, integral error, switch indicators, switch limit, dwell,
    side by side, so that it reads as the formulation.)

    Parameters
    ----------
    a : array (3 x N)
        Relaxed weights.
    max_switches : int or None
        Largest number of mode changes over the horizon.
    min_dwell : int
        Minimum number of intervals a mode, once entered, is kept (the last run may be cut
        by the horizon's end).
    previous : int or None
        Index of the mode applied just before the horizon (counts a switch at k = 0).

    Returns
    -------
    (b, eta)
        One-hot schedule (3 x N) and the achieved integral error.
    """
    a = np.asarray(a, float)
    nm, n = a.shape
    nb = nm * n
    scale_dt, dt = dt, 1.0  # solved in units of intervals: better conditioned for HiGHS
    # variables: b (nm*n, binary, index m*n + k), s (nm*n switch indicators), eta
    nv = 2 * nb + 1
    eta = nv - 1

    def bi(m: int, k: int) -> int:
        return m * n + k

    def si(m: int, k: int) -> int:
        return nb + m * n + k

    rows: list[FloatArray] = []
    lo: list[float] = []
    hi: list[float] = []

    def add(coefs: Sequence[tuple[int, float]], lb: float, ub: float) -> None:
        row = np.zeros(nv)
        for i, c in coefs:
            row[i] += c
        rows.append(row)
        lo.append(lb)
        hi.append(ub)

    for k in range(n):
        add([(bi(m, k), 1.0) for m in range(nm)], 1.0, 1.0)
    cum = np.cumsum(a * dt, axis=1)
    for m in range(nm):
        for k in range(n):
            coefs = [(bi(m, j), dt) for j in range(k + 1)]
            add(coefs + [(eta, 1.0)], cum[m, k], np.inf)     # cum_a - cum_b <= eta
            add(coefs + [(eta, -1.0)], -np.inf, cum[m, k])   # cum_b - cum_a <= eta
    for m in range(nm):
        for k in range(n):
            prev_b = None if k > 0 else (1.0 if previous == m else 0.0 if previous is not None
                                         else None)
            if k == 0 and prev_b is None:
                add([(si(m, 0), 1.0)], 0.0, 0.0)
                continue
            if prev_b is not None:   # k == 0 with a previous mode
                add([(si(m, 0), 1.0), (bi(m, 0), -1.0)], -prev_b, np.inf)
                add([(si(m, 0), 1.0), (bi(m, 0), 1.0)], prev_b, np.inf)
            else:
                add([(si(m, k), 1.0), (bi(m, k), -1.0), (bi(m, k - 1), 1.0)], 0.0, np.inf)
                add([(si(m, k), 1.0), (bi(m, k), 1.0), (bi(m, k - 1), -1.0)], 0.0, np.inf)
    if max_switches is not None:
        add([(si(m, k), 1.0) for m in range(nm) for k in range(n)], 0.0, 2.0 * max_switches)
    if min_dwell > 1:
        for m in range(nm):
            for k in range(1, n):
                # entering mode m at k: b[m,k] - b[m,k-1] = 1 forces b[m,k+i] = 1
                for i in range(1, min_dwell):
                    if k + i < n:
                        add([(bi(m, k + i), 1.0), (bi(m, k), -1.0), (bi(m, k - 1), 1.0)],
                            0.0, np.inf)
    c = np.zeros(nv)
    c[eta] = 1.0
    integrality = np.r_[np.ones(nb), np.zeros(nb), 0]
    eta_max = np.inf
    if max_switches is None and min_dwell <= 1 and previous is None:
        # sum-up rounding is feasible here, so its error bounds the optimum: a cut that
        # spares the branch and bound most of its tree
        eta_max = integral_error(a, sum_up_rounding(a, 1.0), 1.0) + 1e-9
    bounds = Bounds(np.zeros(nv), np.r_[np.ones(2 * nb), eta_max])
    res = milp(c, constraints=LinearConstraint(np.array(rows), lo, hi),
               integrality=integrality, bounds=bounds,
               options={"time_limit": time_limit, "disp": False})
    if res.x is None:
        raise SolverError(f"CIA MILP found no schedule (HiGHS status {res.status}: "
                          f"{res.message}; max_switches={max_switches}, min_dwell={min_dwell})")
    b = np.round(res.x[:nb].reshape(nm, n))
    return b, integral_error(a, b, scale_dt)


def round_schedule(w: ArrayLike, dt: float, method: str = "cia", max_switches: int | None = None,
                   min_dwell: int = 1, previous_codes: Sequence[int] | None = None
                   ) -> tuple[FloatArray, dict[str, Any]]:
    """Round both valves' relaxed weights (6 x N) -> one-hot (6 x N) and a report."""
    out, report = [], {}
    for v, a in enumerate(split_valves(w)):
        prev = None
        if previous_codes is not None:
            prev = int(np.flatnonzero(CODES == previous_codes[v])[0])
        if method == "sur":
            b = sum_up_rounding(a, dt)
            eta = integral_error(a, b, dt)
        elif method == "cia":
            b, eta = cia_milp(a, dt, max_switches, min_dwell, prev)
        else:
            raise ValueError("method must be 'sur' or 'cia'")
        out.append(b)
        report[f"valve{v + 1}"] = {"integral_error_s": eta, "switches": count_switches(b)}
    return np.vstack(out), report
