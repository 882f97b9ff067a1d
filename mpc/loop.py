"""Closed-loop MPC against a plant simulator that is not the controller's model.

Every ``dt`` (default 20 ms, 50 Hz) the loop is

    y_k = plant readings (noisy),  (x_hat_k, d_hat_k) = estimator(y_k, u_{k-1}),
    u_k = Controller(x_hat_k, ref, d_hat_k),  plant.make_step(u_k, dt),

with the estimator chosen by :func:`mpc.estimator.make_estimator` (``ekf``, the default,
``mhe`` or ``none``: the speed-only observer),
with the plant a stepped :class:`pam_casadi.simulate.Simulator` of the plant's
:class:`~pam_casadi.model.ActuatorModel` (CVODES, its sensors adding the noise, its valve
line honouring the plant's valve delay: a command still in flight keeps acting across
the sample boundary). :func:`loop_metrics` turns the logged trace into the figures of merit.
"""
from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.actuator import code_to_weights
from pam_casadi.errors import PamError
from pam_casadi.measurement import Sensors
from pam_casadi.metrics import rmse
from pam_casadi.model import ActuatorModel
from pam_casadi.params import ParameterSet
from pam_casadi.results import JsonResult, data_frame
from pam_casadi.simulate import Simulator

from ._types import FloatArray
from .controller import Controller, Reference
from .disturbance import DISTURBANCE_NAMES, true_disturbance
from .estimator import ESTIMATORS, AnyEstimator, make_estimator
from .ocp import OcpSettings
from .pulse import Readings, ValveCommand, step_plant
from .rounding import RoundingSettings

if TYPE_CHECKING:
    import pandas

_log = logging.getLogger(__name__)

#: the logged columns (the trace CSV's, less the experiment name)
LOG_COLUMNS = ("t_s", "valve1", "valve2", "theta_deg", "p1_kpa", "p2_kpa", "force1_n",
               "force2_n")
_READINGS = LOG_COLUMNS[3:]


@dataclass
class LoopSettings:
    """Closed-loop settings.

    Attributes
    ----------
    noise_deg, noise_kpa : float
        Standard deviations of the angle [deg] and pressure [kPa] measurement noise.
    seed : int
        Seed of the noise (draws per sample: theta, p1, p2).
    settle_band_deg : float
        Band [deg] for the settling time of each step.
    speed_gain : float
        Correction gain of the speed estimate (:class:`mpc.estimator.EstimatorSettings`).
    preview : bool
        Let the OCP see future reference changes (default: the current target is held
        over the horizon, so a step is not anticipated).
    estimator : {"ekf", "mhe", "none"}
        The state and disturbance estimator (:func:`mpc.estimator.make_estimator`).
        Default ``ekf``: offset-free on a mismatched plant; with its disturbance estimate
        the controller decides holds on the predicted held arm and cancels opposed
        fill/exhaust weights before rounding (``RoundingSettings.predictive_hold``,
        ``cancel_opposed``), which removes the limit cycle the EKF's clean estimate used
        to fall into on the nominal plant. ``none`` keeps the instantaneous deadband.
    """

    noise_deg: float = 0.05
    noise_kpa: float = 1.0
    seed: int = 0
    settle_band_deg: float = 0.5
    speed_gain: float = 0.5
    preview: bool = False
    estimator: str = "ekf"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> LoopSettings:
        if self.estimator not in ESTIMATORS:
            raise PamError(f"unknown estimator {self.estimator!r}; choose one of "
                           f"{', '.join(ESTIMATORS)}")
        for name in ("noise_deg", "noise_kpa", "settle_band_deg"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise PamError(f"{name} must be a finite number >= 0, got {v}")
        return self

    def sensors(self) -> Sensors:
        """The plant's sensor noise (angle and both pressures)."""
        return Sensors({"theta_deg": self.noise_deg, "p1_kpa": self.noise_kpa,
                        "p2_kpa": self.noise_kpa}, seed=self.seed)


@dataclass
class ClosedLoopResult(JsonResult):
    """What a closed-loop run gives.

    Attributes
    ----------
    tracking_rmse_deg : float
        RMSE of theta against the reference over all samples [deg].
    steps : list of dict
        Per reference step: ``target_deg``, ``steady_error_deg`` (mean over the last
        quarter of the step), ``settling_time_s`` (None if never settled), ``settled``
        (whether theta is inside the settle band from some sample to the step's end).
    switches : dict
        Valve code changes per valve.
    air_nl : float
        Air drawn from the supply [normal litres].
    solve_time_ms : dict
        Median, 95th percentile and maximum of the controller's time per sample [ms].
    fallbacks : dict
        ``count`` and the ``events`` (time, reason) of failed solves.
    deadband_holds, cold_start_retries : int
    settings : dict
    estimator : dict
        ``kind``; ``disturbance``, the final disturbance estimates by name (None for
        ``none``); ``truth``, the plant's values where known
        (:func:`mpc.disturbance.true_disturbance`).
    log : dict
        The plant trace, :data:`LOG_COLUMNS` (one row per sample and the final state).
    estimates : dict
        ``t_s`` and the disturbance estimates per sample (empty for ``none``).
    solve_times_s : list of float
        The controller's wall time of each sample [s] (:attr:`mpc.Controller.solve_times_s`).
    edges : dict
        Every valve code sent, ``t_s``, ``valve1``, ``valve2`` (the sample starts and, with
        openings shorter than the interval, the closing edges within the samples).
    """

    tracking_rmse_deg: float
    steps: list[dict[str, Any]]
    switches: dict[str, int]
    air_nl: float
    solve_time_ms: dict[str, float]
    fallbacks: dict[str, Any]
    deadband_holds: int
    cold_start_retries: int
    settings: dict[str, Any]
    estimator: dict[str, Any] = field(default_factory=dict)
    log: dict[str, list[float]] = field(default_factory=dict, repr=False)
    estimates: dict[str, list[float]] = field(default_factory=dict, repr=False)
    solve_times_s: list[float] = field(default_factory=list, repr=False)
    edges: dict[str, list[float]] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """The figures of merit as a dict (the ``pam mpc --json`` keys)."""
        d = asdict(self)
        for key in ("log", "estimates", "edges"):
            d.pop(key)
        return d

    def to_frame(self) -> pandas.DataFrame:
        """The plant trace, one row per control interval and the final state (needs pandas,
        the ``pandas`` extra): ``t_s``, ``valve1``, ``valve2``, ``theta_deg``, ``p1_kpa``,
        ``p2_kpa``, ``force1_n``, ``force2_n`` (the arrays are :attr:`log`)."""
        return data_frame({k: np.asarray(v) for k, v in self.log.items()})


class Plant(Protocol):
    """What :func:`run_closed_loop` needs of a plant (:class:`SimulatedPlant`'s members)."""

    air_m3: float

    @property
    def params(self) -> ParameterSet | None:
        """The plant's parameters (None where unknown)."""

    def reset(self, x0: ArrayLike | None = None) -> Readings:
        """Start at ``x0``; the readings."""

    def clean_readings(self) -> Readings:
        """The noise-free readings now."""

    def step(self, u: ValveCommand | Sequence[float], dt: float) -> Readings:
        """Send ``u``, advance ``dt`` [s]; the readings."""


class SimulatedPlant:
    """The closed loop's plant: a stepped :class:`~pam_casadi.simulate.Simulator` of the
    plant's model (CVODES, its sensors adding the noise, its valve line honouring the valve
    delay), with the air drawn from the supply integrated by the trapezoid rule.

    Any object with the same members can stand in for it in :func:`run_closed_loop`
    (e.g. a separately written plant).

    Attributes
    ----------
    params : ParameterSet or None
        The plant's parameters (None where unknown: no truth for the estimates).
    air_m3 : float
        Air drawn from the supply so far [m3, normal].
    """

    model: ActuatorModel
    params: ParameterSet
    sim: Simulator
    air_m3: float

    def __init__(self, plant: ActuatorModel | ParameterSet, dt: float,
                 sensors: Sensors | None = None) -> None:
        self.model = plant if isinstance(plant, ActuatorModel) else ActuatorModel(plant)
        self.params = self.model.params
        self.sim = Simulator(model=self.model, dt_out=dt, sensors=sensors)
        self.air_m3 = 0.0

    def reset(self, x0: ArrayLike | None = None) -> Readings:
        """Start at state ``x0`` (default the set-up); the noisy readings."""
        self.air_m3 = 0.0
        return self.sim.reset(x0)

    def clean_readings(self) -> Readings:
        """The noise-free readings now (for the log)."""
        return self.sim.readings(noisy=False)

    def step(self, u: ValveCommand | Sequence[float], dt: float) -> Readings:
        """Send ``u`` (codes, or a :class:`mpc.pulse.ValveCommand` opening a valve for
        part of the interval), advance ``dt`` [s]; the noisy readings at the end."""
        return step_plant(self._segment, u, dt)

    def _segment(self, codes: tuple[int, int], h: float) -> Readings:
        """Send ``codes``, advance ``h`` [s]; the air of the segment by the trapezoid rule."""
        flow, pv = self.model.functions.supply_flow, self.model.p
        w = np.r_[code_to_weights(codes[0]), code_to_weights(codes[1])]
        q0 = float(flow(self.sim.x, w, pv))
        y = self.sim.make_step(codes, h)
        self.air_m3 += 0.5 * (q0 + float(flow(self.sim.x, w, pv))) * h
        return y


def _record(log: dict[str, list[float]], t: float, codes: Sequence[float],
            readings: Mapping[str, float]) -> None:
    log["t_s"].append(t)
    log["valve1"].append(codes[0])
    log["valve2"].append(codes[1])
    for key in _READINGS:
        log[key].append(float(readings[key]))


def run_closed_loop(ctrl_params: ActuatorModel | ParameterSet,
                    plant_params: ActuatorModel | ParameterSet | Plant, reference: Reference,
                    ocp_settings: OcpSettings | None = None, loop: LoopSettings | None = None,
                    x0: ArrayLike | None = None, scheme: str = "rti",
                    rounding: RoundingSettings | None = None,
                    estimator: AnyEstimator | None = None) -> ClosedLoopResult:
    """Simulate the closed loop.

    Parameters
    ----------
    ctrl_params : ParameterSet or ActuatorModel
        The controller's model.
    plant_params : ParameterSet, ActuatorModel or plant object
        The plant: its parameters (simulated by :class:`SimulatedPlant`), or an object with
        the members of :class:`SimulatedPlant`.
    reference : mpc.controller.Reference
    ocp_settings : OcpSettings, optional
    loop : LoopSettings, optional
    x0 : array_like, optional
        Plant state at t = 0 (default the set-up state).
    scheme : {"rti", "nlp"}
        One real-time iteration per interval (the default, as ``pam mpc`` and the C
        controller) or the full relaxed NLP solved to convergence.
    rounding : RoundingSettings, optional
    estimator : object, optional
        An estimator with ``make_step(readings, applied)``, ``kind`` and ``disturbance``
        (e.g. an :class:`mpc.ExtendedKalmanFilter` with its own settings); default
        :func:`mpc.estimator.make_estimator` of ``loop.estimator``.

    Returns
    -------
    ClosedLoopResult

    Every 50 samples an INFO record of this module's logger gives the time, the angle, the
    reference and the last solve time.

    Long on purpose: most of it is this docstring and the one loop of estimator,
    controller and plant; the metrics are :func:`loop_metrics`.
    """
    s = (ocp_settings or OcpSettings()).validate()
    loop = (loop or LoopSettings()).validate()
    model = ctrl_params if isinstance(ctrl_params, ActuatorModel) else ActuatorModel(ctrl_params)
    plant: Plant = (SimulatedPlant(plant_params, s.dt, loop.sensors())
                    if isinstance(plant_params, (ActuatorModel, ParameterSet)) else plant_params)
    ctrl = Controller(model, s, rounding or RoundingSettings(), scheme)
    est = estimator or make_estimator(loop.estimator, model, s.dt, s.substeps, loop.speed_gain)
    est.reset()
    y = plant.reset(x0)
    log: dict[str, list[float]] = {k: [] for k in LOG_COLUMNS}
    estimates: dict[str, list[float]] = ({k: [] for k in ("t_s",) + DISTURBANCE_NAMES}
                                         if est.kind != "none" else {})
    n_steps = int(round(reference.duration / s.dt))
    u: ValveCommand | None = None
    for k in range(n_steps):
        t = k * s.dt
        x_hat = est.make_step(y, u)
        _record_estimate(estimates, t, est.disturbance)
        ref = reference.horizon(t, s.n, s.dt, loop.preview)
        ctrl.make_step(x_hat, ref, t, est.disturbance)
        u = ctrl.command
        _record(log, t, u.codes, plant.clean_readings())
        y = plant.step(u, s.dt)
        if (k + 1) % 50 == 0:
            _log.info("  t = %5.2f s: theta %7.2f deg, ref %7.2f, solve %.1f ms", t + s.dt,
                      log["theta_deg"][-1], ref[0], 1e3 * ctrl.solve_times_s[-1])
    _record(log, n_steps * s.dt, (0, 0), plant.clean_readings())
    metrics = loop_metrics(log, reference, loop.settle_band_deg)
    sent = ctrl.line.commands()
    edges = {"t_s": sent.t_s.tolist(), "valve1": sent.valve1.tolist(),
             "valve2": sent.valve2.tolist()}
    metrics["switches"] = {v: int(np.sum(np.diff(edges[v]) != 0)) for v in ("valve1", "valve2")}
    ms = 1e3 * np.array(ctrl.solve_times_s)
    truth = (true_disturbance(model.params, plant.params) if plant.params is not None
             else None)
    return ClosedLoopResult(
        **metrics, air_nl=1e3 * plant.air_m3,
        solve_time_ms={"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                       "max": float(np.max(ms))},
        fallbacks={"count": len(ctrl.fallbacks), "events": ctrl.fallbacks},
        deadband_holds=ctrl.deadband_holds, cold_start_retries=ctrl.cold_start_retries,
        settings={"dt": s.dt, "horizon_s": s.horizon_s, "solver": s.solver, "scheme": scheme,
                  "noise_deg": loop.noise_deg, "noise_kpa": loop.noise_kpa, "seed": loop.seed,
                  "estimator": est.kind, "valve_delay_s": ctrl.delay_s},
        estimator={"kind": est.kind, "disturbance": est.disturbance, "truth": truth},
        log=log, estimates=estimates, solve_times_s=list(ctrl.solve_times_s), edges=edges)


def _record_estimate(estimates: dict[str, list[float]], t: float,
                     disturbance: Mapping[str, float] | None) -> None:
    if disturbance is None or not estimates:
        return
    estimates["t_s"].append(t)
    for name in DISTURBANCE_NAMES:
        estimates[name].append(disturbance[name])


def step_metrics(t: FloatArray, theta: FloatArray, a: float, b: float, target: float,
                 band: float) -> dict[str, Any]:
    """Steady error and settling time of one reference step over ``[a, b)``.

    The steady error is ``|mean(theta) - target|`` over the last quarter of the step [deg];
    the settling time [s after ``a``] is the first sample from which theta stays within
    ``band`` of the target (0 if always inside, None if outside at the step's last sample);
    ``settled`` says whether it is not None.
    """
    sel = (t >= a - 1e-9) & (t < b - 1e-9)
    seg_t, seg = t[sel], theta[sel]
    tail = seg[seg_t >= a + 0.75 * (b - a)]
    outside = np.flatnonzero(np.abs(seg - target) > band)
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] == seg.size - 1:
        settle = None
    else:
        settle = float(seg_t[outside[-1] + 1] - a)
    return {"target_deg": target,
            "steady_error_deg": float(abs(np.mean(tail) - target)) if tail.size else None,
            "settling_time_s": settle, "settled": settle is not None}


def loop_metrics(log: Mapping[str, Sequence[float]], reference: Reference,
                 settle_band_deg: float = 0.5) -> dict[str, Any]:
    """Tracking RMSE [deg], per-step steady error and settling time, valve switches of a
    closed-loop log (the last row, the final state, has no command of its own; the
    switches counted at the sample starts: :func:`run_closed_loop` counts every edge sent)."""
    th, tt = np.asarray(log["theta_deg"], float), np.asarray(log["t_s"], float)
    steps = [step_metrics(tt, th, a, b, target, settle_band_deg) for a, b, target in
             (reference.steps or [(0.0, reference.duration, float(reference(0)))])]
    v1, v2 = np.asarray(log["valve1"]), np.asarray(log["valve2"])
    return {"tracking_rmse_deg": rmse(th[:-1], reference(tt[:-1])), "steps": steps,
            "switches": {"valve1": int(np.sum(v1[1:-1] != v1[:-2])),
                         "valve2": int(np.sum(v2[1:-1] != v2[:-2]))}}
