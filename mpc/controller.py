"""The MPC controller object and the angle reference.

Each sample (:meth:`Controller.make_step`): solve the relaxed OCP from the state
estimate, warm-started from the shifted previous solution (a failed warm solve is retried
once from a cold start), round the first interval by sum-up rounding with the memory
carried between samples (:class:`mpc.rounding.SumUpRounding`), or hold both valves inside
the deadband around a constant target. If the solver fails, or returns anything not
finite, both valves hold and the fallback is recorded; no NaN or out-of-range code is ever
returned.

Delay-aware: with a valve delay ``tau`` (``valve_delay_s`` of the controller's model) a
command sent at ``t_k`` acts over ``[t_k + tau, t_{k+1} + tau]``, so the OCP is solved from
the predicted state at ``t_k + tau``: the estimate propagated through the commands already
sent and not yet acting (the :class:`pam_casadi.measurement.ValveLine` of the sent
commands, the model with the estimated disturbances). Offset-free: the estimated
disturbances (:mod:`mpc.disturbance`) are parameters of each solve.

Hold decision: without a disturbance estimate (the ``none`` estimator) both valves hold
while the angle error and speed are inside the deadband (:meth:`Controller.in_deadband`);
with one (EKF, MHE) the hold is decided on the model's prediction of the held arm
(:meth:`Controller.hold_predicted`, ``RoundingSettings.predictive_hold``): the held arm
rings (closed chambers are a spring) and the smallest correction is a whole valve sample,
so the controller holds while the held arm is predicted to stay within half that quantum
of the target, and solves the OCP only when it is not.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.errors import PamError
from pam_casadi.measurement import Actuation, ValveLine

from ._types import Disturbance, FloatArray, Warm
from .disturbance import acting_segments
from .ocp import HOLD, OcpDescription, OcpSettings, OcpSolution, RelaxedOCP
from .pulse import PulseRounding, ValveCommand, send_command
from .rounding import RoundingSettings, SumUpRounding

if TYPE_CHECKING:
    from pam_casadi.model import ActuatorModel
    from pam_casadi.params import ParameterSet

    from .rti import RtiOCP


@dataclass
class Reference:
    """Angle reference theta_ref(t) [deg]: steps with a dwell, or a sampled trajectory."""

    t_s: FloatArray
    theta_deg: FloatArray
    steps: list[tuple[float, float, float]] = field(default_factory=list)  # (start, end, target)

    @classmethod
    def steps_of(cls, targets: Sequence[float], dwell: float) -> Reference:
        if dwell <= 0 or not targets:
            raise PamError("a step reference needs targets and a positive dwell")
        t = np.arange(len(targets)) * dwell
        steps = [(float(a), float(a + dwell), float(v)) for a, v in zip(t, targets)]
        return cls(np.r_[t, t[-1] + dwell], np.r_[targets, targets[-1]], steps)

    @classmethod
    def from_csv(cls, path: str | Path) -> Reference:
        import csv

        from pam_casadi.errors import DataError
        try:
            rows = list(csv.DictReader(open(path, newline="")))
        except OSError as e:
            raise DataError(path, f"cannot read: {e.strerror}") from None
        if not rows or set(rows[0]) != {"t_s", "theta_deg"}:
            raise DataError(path, "expected columns t_s,theta_deg", row=0)
        t, th = [], []
        for i, r in enumerate(rows, start=1):
            for c in ("t_s", "theta_deg"):
                try:
                    v = float(r[c])
                except ValueError:
                    raise DataError(path, f"'{r[c]}' is not a number", row=i, column=c) from None
                if not np.isfinite(v):
                    raise DataError(path, "not a finite number", row=i, column=c)
            t.append(float(r["t_s"]))
            th.append(float(r["theta_deg"]))
        if np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 2
            raise DataError(path, "time does not increase", row=i, column="t_s")
        return cls(np.array(t), np.array(th))

    @property
    def duration(self) -> float:
        """End of the reference [s]."""
        return float(self.t_s[-1])

    def horizon(self, t: float, n: int, dt: float, preview: bool = False) -> FloatArray:
        """The reference over a horizon of ``n`` intervals of ``dt`` from ``t`` [deg]:
        sampled ahead with ``preview``, else the current target held."""
        if preview:
            return self(t + np.arange(n + 1) * dt)
        return np.full(n + 1, float(self(t)))

    def __call__(self, t: ArrayLike) -> FloatArray:
        """theta_ref at times ``t`` [s] -> [deg] (steps hold, samples are interpolated)."""
        t = np.asarray(t, float)
        if self.steps:
            idx = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 1)
            return self.theta_deg[idx]
        return np.interp(t, self.t_s, self.theta_deg)


SCHEMES = ("nlp", "rti")


class Controller:
    """Model predictive control of the two valves, sample by sample (do-mpc style).

    Parameters
    ----------
    model : ActuatorModel or ParameterSet
        The controller's model.
    settings : OcpSettings, optional
        The relaxed OCP.
    rounding : RoundingSettings, optional
        Rounding and deadband.
    scheme : {"rti", "nlp"}
        One real-time iteration per sample (:class:`mpc.rti.RtiOCP`) or a full NLP solve
        (:class:`mpc.ocp.RelaxedOCP`).

    Attributes
    ----------
    fallbacks : list of dict
        ``{"t_s", "reason"}`` of each sample at which the solver failed (both valves held).
    deadband_holds, cold_start_retries : int
        Samples held in the deadband; failed warm solves that a cold start rescued.
    solve_times_s : list of float
        Wall time of each :meth:`make_step` [s] (solves and rounding).
    command : mpc.pulse.ValveCommand
        The last command sent: its codes (what :meth:`make_step` returns) and, with
        ``RoundingSettings.pulse_resolution_s`` > 0, how long each valve opens.
    delay_s : float
        The valve delay the prediction accounts for [s] (the model's ``valve_delay_s``).
    """

    settings: OcpSettings
    rounding: RoundingSettings
    scheme: str
    delay_s: float
    deadband_holds: int
    cold_start_retries: int
    line: ValveLine
    _k: int
    command: ValveCommand
    _hold_fn: ca.Function

    def __init__(self, model: ActuatorModel | ParameterSet, settings: OcpSettings | None = None,
                 rounding: RoundingSettings | None = None, scheme: str = "rti") -> None:
        self.settings = (settings or OcpSettings()).validate()
        self.rounding = (rounding or RoundingSettings()).validate()
        if scheme not in SCHEMES:
            raise PamError(f"unknown scheme {scheme!r}: 'nlp' or 'rti'")
        self.scheme = scheme
        self.ocp: RelaxedOCP | RtiOCP
        if scheme == "nlp":
            self.ocp = RelaxedOCP(model, self.settings)
        else:
            from .rti import RtiOCP
            self.ocp = RtiOCP(model, self.settings)
        r = self.rounding
        self.rounder: PulseRounding | SumUpRounding = (
            PulseRounding(self.settings.dt, r.pulse_resolution_s, r.min_pulse_s, r.min_pause_s)
            if r.pulse_resolution_s > 0 else SumUpRounding(self.settings.dt))
        self.delay_s = float(self.ocp.params["valve_delay_s"])
        self._hold_fn = _hold_prediction_function(self.ocp.problem, self.settings.n)
        self.reset()

    def reset(self) -> None:
        """Forget the warm start, the rounding memory and the records."""
        self.warm: Warm | None = None
        self.w_prev: FloatArray = HOLD.copy()
        self.rounder.reset()
        self.fallbacks: list[dict[str, object]] = []
        self.solve_times_s: list[float] = []
        self.deadband_holds = self.cold_start_retries = 0
        self.solution: OcpSolution | None = None
        self.line, self._k = ValveLine(Actuation(self.delay_s)), 0
        self.command = ValveCommand((0, 0))
        self._held_for: float | None = None  # the target the deadband holds for (hysteresis)

    def _solve(self, x: FloatArray, ref: FloatArray, d: FloatArray) -> OcpSolution:
        """The OCP from the warm start, retried once from a cold start on failure."""
        sol = self.ocp.solve(x, ref, self.w_prev, self.warm, d)
        if not _usable(sol) and self.warm is not None:
            retried = self.ocp.solve(x, ref, self.w_prev, None, d)
            if _usable(retried):
                self.cold_start_retries += 1
                return retried
        return sol

    def in_deadband(self, x: FloatArray, ref: FloatArray) -> bool:
        """Whether state ``x`` is inside the deadband of a constant reference ``ref``: the
        angle error below ``deadband_deg``, or below ``deadband_exit_deg`` while already
        holding for the same target (hysteresis), and the speed below its limit."""
        r = self.rounding
        band = (max(r.deadband_exit_deg, r.deadband_deg) if self._held_for == ref[0]
                else r.deadband_deg)
        inside = (r.deadband_deg > 0 and abs(np.degrees(x[0]) - ref[0]) < band
                  and abs(np.degrees(x[1])) < r.deadband_speed_deg_s and np.all(ref == ref[0]))
        self._held_for = ref[0] if inside else None
        return bool(inside)

    def hold_prediction(self, x: ArrayLike, disturbance: Disturbance = None,
                        w_first: ArrayLike = HOLD) -> FloatArray:
        """Angles [deg] at the horizon's N+1 points with both valves held from ``x`` [SI]
        (the OCP's discretisation, disturbances ``disturbance``, default nominal), after a
        first interval with the mode weights ``w_first`` (6; default both held)."""
        d = self.ocp.problem.disturbances.of(disturbance)
        return np.degrees(np.array(self._hold_fn(np.asarray(x, float), d,
                                                 np.asarray(w_first, float))).ravel())

    def hold_predicted(self, x: ArrayLike, ref: FloatArray,
                       disturbance: Disturbance = None) -> bool:
        """Whether holding both valves from ``x`` keeps the predicted angle within the hold
        band of a constant reference ``ref`` over the whole horizon: ``hold_band_deg``, or
        ``deadband_exit_deg`` while already holding for the same target (hysteresis); see
        ``RoundingSettings.predictive_hold``."""
        r = self.rounding
        band = (max(r.deadband_exit_deg, r.hold_band_deg) if self._held_for == ref[0]
                else r.hold_band_deg)
        inside = bool(r.hold_band_deg > 0 and np.all(ref == ref[0]))
        if inside:
            th = self.hold_prediction(x, disturbance)
            inside = bool(np.all(np.isfinite(th)) and np.max(np.abs(th - ref[0])) < band)
        self._held_for = ref[0] if inside else None
        return inside

    def predict_arrival(self, x: ArrayLike, disturbance: Disturbance = None) -> FloatArray:
        """The state when this sample's command starts acting [SI]: ``x`` propagated over
        the valve delay through the commands sent before and still in flight (``x`` itself
        without a delay, or if the propagation is not finite)."""
        if self.delay_s <= 0:
            return np.asarray(x, float)
        t_k = self._k * self.settings.dt
        segs = acting_segments(self.line, t_k, t_k + self.delay_s)
        x_a = self.ocp.problem.disturbances.propagate(x, segs, disturbance)
        return x_a if np.all(np.isfinite(x_a)) else np.asarray(x, float)

    def make_step(self, x: ArrayLike, reference: float | ArrayLike, t: float | None = None,
                  disturbance: Disturbance = None) -> tuple[int, int]:
        """Valve codes for this sample.

        Parameters
        ----------
        x : array_like
            State estimate [rad, rad/s, Pa, Pa] (e.g. :meth:`mpc.Estimator.make_step`).
        reference : float or array_like
            theta_ref [deg], held or over the horizon's N+1 points.
        t : float, optional
            Time [s], for the fallback record (the controller counts its samples itself).
        disturbance : dict or array_like, optional
            Estimated disturbances (:attr:`mpc.ExtendedKalmanFilter.disturbance`); default
            the model's own values.

        Returns
        -------
        (int, int)
            Codes of valve 1 and valve 2 in {-1, 0, +1} sent at the interval's start
            (with openings shorter than the interval, :attr:`command` says for how long).
        """
        t0 = time.perf_counter()
        d = self.ocp.problem.disturbances.of(disturbance)
        x = self.predict_arrival(x, d)
        ref = self.ocp.reference(reference)
        codes = ValveCommand((0, 0))
        predictive = self.rounding.predictive_hold and disturbance is not None
        if predictive and self.hold_predicted(x, ref, d):
            self.solution, self.warm = None, None   # the plan is to hold: no solve needed
            self.rounder.reset()
            self.deadband_holds += 1
            return self._send(codes, t0)
        sol = self._solve(x, ref, d)
        self.solution = sol
        if not _usable(sol):
            self.fallbacks.append({"t_s": t, "reason": sol.status})
            self.warm = None
            self.rounder.reset()
        elif not predictive and self.in_deadband(x, ref):
            self.warm = self.ocp.shift(sol)
            self.rounder.reset()
            self.deadband_holds += 1
        else:
            w0 = (cancel_opposed(sol.w[:, 0]) if predictive and self.rounding.cancel_opposed
                  else sol.w[:, 0])
            step = self.rounder.make_step(w0)
            codes = step if isinstance(step, ValveCommand) else ValveCommand(step)
            self.warm = self.ocp.shift(sol)
        return self._send(codes, t0)

    def _send(self, command: ValveCommand, t0: float) -> tuple[int, int]:
        """Record the time and the command sent; the codes."""
        self.solve_times_s.append(time.perf_counter() - t0)
        dt = self.settings.dt
        self.command = command
        self.w_prev = command.weights(dt)
        send_command(self.line, self._k * dt, command, dt)
        self._k += 1
        return command.codes


def cancel_opposed(w: ArrayLike) -> FloatArray:
    """Relaxed weights ``w`` (6: fill, hold, exhaust of each valve) with the part common
    to fill and exhaust of a valve moved to hold: ``m = min(fill, exhaust)``, ``fill -= m``,
    ``exhaust -= m``, ``hold += 2 m`` (see ``RoundingSettings.cancel_opposed``)."""
    w = np.array(w, float)
    for v in (0, 3):
        m = min(w[v], w[v + 2])
        w[v] -= m
        w[v + 2] -= m
        w[v + 1] += 2 * m
    return w


def _hold_prediction_function(problem: OcpDescription, n: int) -> ca.Function:
    """``(x[4], d[3], w_first[6]) -> theta[N+1]`` [rad]: the OCP's dynamics
    (``problem.step_d``) with weights ``w_first`` over the first interval and both valves
    held after it, unrolled over ``n`` intervals (built once; :meth:`Controller.hold_prediction`
    uses ``w_first`` = hold)."""
    x, d, w0 = ca.SX.sym("x", 4), ca.SX.sym("d", problem.disturbances.n_d), ca.SX.sym("w0", 6)
    hold = ca.DM(HOLD)
    xs, th = x, [x[0]]
    for k in range(n):
        xs = problem.step_d(xs, w0 if k == 0 else hold, d)
        th.append(xs[0])
    return ca.Function("pam_hold_prediction", [x, d, w0], [ca.vertcat(*th)],
                       ["x", "d", "w_first"], ["theta"])


def _usable(sol: OcpSolution) -> bool:
    """A solve the controller may act on: converged, first interval finite."""
    return bool(sol.success) and bool(np.all(np.isfinite(sol.w[:, 0])))
