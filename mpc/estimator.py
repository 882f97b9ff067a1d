"""State estimate of the closed loop from the angle and pressure readings.

The angle and both pressures are measured (:func:`pam_casadi.measurement.state_from_readings`
takes the sensor offsets of the controller's model off); the speed is not. It is the
controller model's one-step prediction, corrected by the angle innovation:

    omega_k = omega_pred,k + L (theta_meas,k - theta_pred,k) / dt,

with ``x_pred,k = F(x_est,k-1, w(u_k-1))`` (RK4 with ``substeps`` steps of the relaxed
smooth model, the OCP's discretisation) and ``L`` the speed gain. At the first sample
(no prediction yet) the speed is 0 (the plant starts at rest).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeAlias

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.errors import PamError
from pam_casadi.measurement import Actuation, ValveLine, pressure_reading_kpa, state_from_readings
from pam_casadi.simulate import rk4_step_function

from ._types import FloatArray, Segment
from .disturbance import DisturbanceModel, acting_segments
from .ocp import params_of
from .pulse import ValveCommand, as_command, send_command

if TYPE_CHECKING:
    from pam_casadi.model import ActuatorModel
    from pam_casadi.params import ParameterSet


@dataclass
class EstimatorSettings:
    """Tuning of :class:`Estimator`.

    Attributes
    ----------
    dt : float
        Sample period [s] (the control interval).
    speed_gain : float
        Correction gain ``L`` [-] of the speed by the angle innovation (0: pure prediction,
        1: the innovation taken in full over one sample).
    substeps : int
        RK4 steps of the one-step prediction.
    """

    dt: float = 0.02
    speed_gain: float = 0.5
    substeps: int = 2

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> EstimatorSettings:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise PamError(f"the estimator's sample period must be > 0 s, got {self.dt}")
        if not (np.isfinite(self.speed_gain) and 0 <= self.speed_gain <= 2):
            raise PamError(f"speed_gain must be within [0, 2], got {self.speed_gain}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise PamError(f"substeps must be a whole number >= 1, got {self.substeps}")
        return self


class Estimator:
    """Angle and pressures measured, speed from prediction plus angle innovation.

    Parameters
    ----------
    model : ActuatorModel or ParameterSet
        The controller's model (its parameters, sensor offsets included).
    settings : EstimatorSettings, optional

    Examples
    --------
    >>> est = Estimator(model, EstimatorSettings(dt=0.02))      # doctest: +SKIP
    >>> x_hat = est.make_step(sim.reset(x0))                    # doctest: +SKIP
    >>> x_hat = est.make_step(sim.make_step(u), u)              # doctest: +SKIP
    """

    params: ParameterSet
    settings: EstimatorSettings
    _step: ca.Function
    _pv: FloatArray

    def __init__(self, model: ActuatorModel | ParameterSet,
                 settings: EstimatorSettings | None = None) -> None:
        self.params = params_of(model)
        self.settings = (settings or EstimatorSettings()).validate()
        self._step = rk4_step_function(self.settings.substeps, smooth=True, relaxed=True)
        self._pv = self.params.vector()
        self.reset()

    #: what :func:`make_estimator` calls it
    kind: str = "none"
    #: no disturbance estimate: the controller predicts with its model's own values
    disturbance: dict[str, float] | None = None

    def reset(self) -> None:
        """Forget the previous estimate (the next speed is 0)."""
        self.x: FloatArray | None = None

    def predict(self, x: ArrayLike, codes: ValveCommand | Sequence[float]) -> FloatArray:
        """The one-step prediction ``F(x, w(codes))`` [SI] over ``dt`` (a
        :class:`mpc.pulse.ValveCommand` by its modes' shares of the interval)."""
        w = as_command(codes).weights(self.settings.dt)
        return np.array(self._step(np.asarray(x, float), w, self._pv,
                                   self.settings.dt)).ravel()

    def make_step(self, readings: Mapping[str, float],
                  applied: ValveCommand | Sequence[float] | None = None) -> FloatArray:
        """State estimate [rad, rad/s, Pa, Pa] from this sample's ``readings``.

        Parameters
        ----------
        readings : dict
            ``theta_deg`` [deg], ``p1_kpa``, ``p2_kpa`` [kPa, sensor readings].
        applied : (int, int) or mpc.pulse.ValveCommand, optional
            The valve command sent since the previous sample (None at the first sample).
        """
        meas = state_from_readings(readings["theta_deg"], readings["p1_kpa"],
                                   readings["p2_kpa"], self.params)
        if self.x is None or applied is None:
            omega = 0.0
        else:
            x_pred = self.predict(self.x, applied)
            omega = x_pred[1] + self.settings.speed_gain * (meas[0] - x_pred[0]) / self.settings.dt
        self.x = np.array([meas[0], omega, meas[2], meas[3]])
        return self.x.copy()


@dataclass
class EkfSettings:
    """Tuning of :class:`ExtendedKalmanFilter` (and of :class:`MovingHorizonEstimator`).

    The process noise is white with the given intensities: over a sample of ``dt`` seconds
    the covariance grows by ``Q = diag(q_i^2 dt)``; the disturbances are random walks.

    Attributes
    ----------
    dt : float
        Sample period [s].
    substeps : int
        RK4 steps per prediction segment.
    noise_deg, noise_kpa : float
        Standard deviation of the angle [deg] and pressure [kPa] readings the filter assumes.
    q_theta_deg : float
        Process noise of the angle [deg/sqrt(s)].
    q_omega_deg_s : float
        Process noise of the speed [(deg/s)/sqrt(s)]: unmodelled torque.
    q_pressure_kpa : float
        Process noise of each pressure [kPa/sqrt(s)]: unmodelled flow.
    q_torque_nm : float
        Random-walk intensity of the load-torque disturbance [N m/sqrt(s)]. With 0.15 the
        estimate follows a load change within about a second while its noise stays near
        0.05 N m: disturbances of a horizontal arm (loads, friction) change slowly.
    q_flow_scale : float
        Random-walk intensity of each valve's flow scale [1/sqrt(s)]; 0.05 likewise (a
        conductance drifts over days, not within a second: the estimate's noise, not its
        speed, limits the offset-free loop).
    p0_omega_deg_s, p0_torque_nm, p0_flow_scale : float
        Initial standard deviations of speed [deg/s], load torque [N m], flow scale [-]
        (angle and pressures start at their reading's noise).
    flow_scale_bounds : tuple
        The flow-scale estimates are kept within these bounds [-].
    """

    dt: float = 0.02
    substeps: int = 4
    noise_deg: float = 0.05
    noise_kpa: float = 1.0
    q_theta_deg: float = 0.02
    q_omega_deg_s: float = 2.0
    q_pressure_kpa: float = 1.0
    q_torque_nm: float = 0.15
    q_flow_scale: float = 0.05
    p0_omega_deg_s: float = 5.0
    p0_torque_nm: float = 3.0
    p0_flow_scale: float = 0.3
    flow_scale_bounds: tuple = (0.3, 3.0)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> EkfSettings:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise PamError(f"the estimator's sample period must be > 0 s, got {self.dt}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise PamError(f"substeps must be a whole number >= 1, got {self.substeps}")
        for name in ("noise_deg", "noise_kpa", "q_theta_deg", "q_omega_deg_s", "q_pressure_kpa",
                     "q_torque_nm", "q_flow_scale", "p0_omega_deg_s", "p0_torque_nm",
                     "p0_flow_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise PamError(f"EKF setting {name} must be a finite number > 0, got {v}")
        lo, hi = self.flow_scale_bounds
        if not 0 < lo < 1 < hi:
            raise PamError(f"flow_scale_bounds must satisfy 0 < lo < 1 < hi, got {lo, hi}")
        return self


#: Mode weights of both valves holding.
HOLD_W = (0.0, 1.0, 0.0, 0.0, 1.0, 0.0)

#: Scaling of the augmented state z = [theta, omega, p1, p2, T_L, s1, s2] inside the
#: filters (rad, rad/s, Pa, Pa, N m, -, -): the covariance is kept in z / Z_SCALE.
Z_SCALE = np.array([np.radians(1.0), np.radians(10.0), 1e3, 1e3, 1.0, 0.1, 0.1])


class ExtendedKalmanFilter:
    r"""Extended Kalman filter of the actuator with disturbance states (offset-free MPC).

    Augmented state ``z = [theta, omega, p1, p2, T_L, s1, s2]`` (:mod:`mpc.disturbance`),
    measured ``y = [theta_deg, p1_kpa, p2_kpa]`` (the sensor edge,
    :func:`pam_casadi.measurement.pressure_reading_kpa`: linear, ``y = H z + y_0``); the speed
    and the disturbances are estimated. Each sample (time ``t_k = k dt``):

    .. math::

        z^-_k = f(z_{k-1}, \text{valves acting over } [t_{k-1}, t_k]),\quad
        P^-_k = A P_{k-1} A^T + Q,\\
        e_k = y_k - H z^-_k - y_0,\quad S_k = H P^-_k H^T + R,\quad
        K_k = P^-_k H^T S_k^{-1},\\
        z_k = z^-_k + K_k e_k,\quad P_k = (I - K_k H) P^-_k (I - K_k H)^T + K_k R K_k^T,

    with ``f`` and ``A = df/dz`` from one CasADi function of the model
    (:attr:`mpc.disturbance.DisturbanceModel.interval`); the valves acting are those of the
    commands sent, through the valve delay of the model (:class:`ValveLine`).

    Parameters
    ----------
    model : ActuatorModel or ParameterSet
        The controller's model (its ``valve_delay_s`` and sensor offsets included).
    settings : EkfSettings, optional

    Attributes
    ----------
    x : numpy.ndarray
        The state estimate [rad, rad/s, Pa, Pa].
    disturbance : dict
        The disturbance estimates by name (:data:`mpc.disturbance.DISTURBANCE_NAMES`).
    innovations : list of numpy.ndarray
        The normalised innovations ``S_k^{-1/2} e_k`` (3 each; white if the filter is
        consistent).
    """

    params: ParameterSet
    settings: EkfSettings
    model: DisturbanceModel
    _h: FloatArray
    _y0: FloatArray
    R: FloatArray
    Q: FloatArray
    _k: int
    line: ValveLine

    kind: str = "ekf"

    def __init__(self, model: ActuatorModel | ParameterSet,
                 settings: EkfSettings | None = None) -> None:
        self.params = params_of(model)
        self.settings = (settings or EkfSettings()).validate()
        self.model = DisturbanceModel(self.params, self.settings.substeps)
        s = self.settings
        self._h = np.zeros((3, 7))
        self._h[0, 0], self._h[1, 2], self._h[2, 3] = np.degrees(1.0), 1e-3, 1e-3
        # y = H z + y0: the sensor edge is affine in the state (a reading is
        # pressure_reading_kpa(p)), so its offset y0 is the reading of p = 0
        self._y0 = np.array([0.0] + [pressure_reading_kpa(0.0, self.params, m) for m in (1, 2)])
        self.R = np.diag([s.noise_deg ** 2, s.noise_kpa ** 2, s.noise_kpa ** 2])
        q = np.array([np.radians(s.q_theta_deg), np.radians(s.q_omega_deg_s),
                      1e3 * s.q_pressure_kpa, 1e3 * s.q_pressure_kpa, s.q_torque_nm,
                      s.q_flow_scale, s.q_flow_scale])
        self.Q = np.diag((q / Z_SCALE) ** 2 * s.dt)        # scaled
        self.reset()

    def reset(self) -> None:
        """Forget the estimate and the commands sent."""
        self.z: FloatArray | None = None
        self.P: FloatArray | None = None
        self._k = 0
        self.prior: tuple[FloatArray, FloatArray] | None = None
        self.last_segments: list[Segment] = []
        self.line = ValveLine(Actuation.of(self.params))
        self.innovations: list[FloatArray] = []
        self.history: list[tuple[FloatArray, FloatArray]] = []

    @property
    def x(self) -> FloatArray | None:
        return None if self.z is None else self.z[:4].copy()

    @property
    def disturbance(self) -> dict[str, float] | None:
        return None if self.z is None else self.model.named(self.z[4:])

    def _initial(self, y: FloatArray) -> None:
        s = self.settings
        x0 = state_from_readings(y[0], y[1], y[2], self.params)
        self.z = np.r_[x0, self.model.nominal]
        sd = np.array([np.radians(s.noise_deg), np.radians(s.p0_omega_deg_s), 1e3 * s.noise_kpa,
                       1e3 * s.noise_kpa, s.p0_torque_nm, s.p0_flow_scale, s.p0_flow_scale])
        self.P = np.diag((sd / Z_SCALE) ** 2)

    def predict(self, applied: ValveCommand | Sequence[float]) -> tuple[FloatArray, FloatArray]:
        """Prior ``(z^-, P^-)`` of this sample after the command ``applied`` of the previous
        one (scaled covariance), the valves acting as the delay makes them."""
        dt = self.settings.dt
        t0 = (self._k - 1) * dt
        send_command(self.line, t0, applied, dt)
        segs = acting_segments(self.line, t0, t0 + dt)
        z, p = self._state()
        z_pred, a = self.model.sample(z, segs, dt)
        a_s = a * Z_SCALE[None, :] / Z_SCALE[:, None]
        self.last_segments = segs
        return z_pred, a_s @ p @ a_s.T + self.Q

    def correct(self, z_pred: FloatArray, p_pred: FloatArray,
                y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Posterior ``(z, P)`` from the prior and readings ``y`` [deg, kPa, kPa]; records
        the normalised innovation."""
        hs = self._h * Z_SCALE[None, :]
        e = y - self._h @ z_pred - self._y0
        s_cov = hs @ p_pred @ hs.T + self.R
        gain = np.linalg.solve(s_cov, hs @ p_pred).T
        ikh = np.eye(7) - gain @ hs
        p_new = ikh @ p_pred @ ikh.T + gain @ self.R @ gain.T
        z = z_pred + Z_SCALE * (gain @ e)
        lo, hi = self.settings.flow_scale_bounds
        z[5:] = np.clip(z[5:], lo, hi)
        self.innovations.append(np.asarray(np.linalg.solve(np.linalg.cholesky(s_cov), e), float))
        return z, 0.5 * (p_new + p_new.T)

    def make_step(self, readings: Mapping[str, float],
                  applied: ValveCommand | Sequence[float] | None = None) -> FloatArray:
        """State estimate [rad, rad/s, Pa, Pa]: arguments as :meth:`Estimator.make_step`
        (``applied`` None after the first sample means both valves were held); the
        disturbances are in :attr:`disturbance`."""
        y = np.array([readings["theta_deg"], readings["p1_kpa"], readings["p2_kpa"]], float)
        if self.z is None:
            self._initial(y)
        else:
            z_pred, p_pred = self.predict((0, 0) if applied is None else applied)
            self.prior = (z_pred, p_pred)
            if np.all(np.isfinite(z_pred)):
                self.z, self.P = self.correct(z_pred, p_pred, y)
            else:  # the prediction failed: restart from the readings, keep the disturbances
                d = self.z[4:].copy()
                self._initial(y)
                self.z[4:] = d
        self._k += 1
        z, p = self._state()
        self.history.append((z.copy(), p.copy()))
        return z[:4].copy()

    def _state(self) -> tuple[FloatArray, FloatArray]:
        """``(z, P)`` once the first readings came (:meth:`make_step`)."""
        if self.z is None or self.P is None:
            raise PamError("the filter has no estimate before its first readings")
        return self.z, self.P


def innovation_whiteness(innovations: ArrayLike, lags: int = 20) -> dict[str, Any]:
    """Ljung-Box portmanteau statistic of each channel of a normalised innovation sequence.

    ``Q = n (n + 2) sum_{k=1}^{m} rho_k^2 / (n - k)`` with ``rho_k`` the sample
    autocorrelation at lag ``k`` and ``m = lags``; for a white sequence ``Q`` is
    chi-squared with ``m`` degrees of freedom.

    Returns
    -------
    dict
        ``rho`` (channels x lags), ``band`` (the 95 % band ``1.96 / sqrt(n)``), ``q`` and
        ``p_value`` per channel.
    """
    from scipy.stats import chi2
    e = np.asarray(innovations, float)
    n = e.shape[0]
    e = e - e.mean(axis=0)
    var = np.sum(e ** 2, axis=0)
    rho = np.array([[np.sum(e[k:, c] * e[:-k, c]) / var[c] for k in range(1, lags + 1)]
                    for c in range(e.shape[1])])
    q = n * (n + 2) * np.sum(rho ** 2 / (n - np.arange(1, lags + 1)), axis=1)
    return {"rho": rho, "band": 1.96 / np.sqrt(n), "q": q, "p_value": chi2.sf(q, lags)}


#: The estimators :func:`make_estimator` builds.
ESTIMATORS = ("ekf", "mhe", "none")
#: Any of them (each has ``kind``, ``reset``, ``make_step``, ``disturbance``).
AnyEstimator: TypeAlias = "Estimator | ExtendedKalmanFilter | MovingHorizonEstimator"


def make_estimator(kind: str, model: ActuatorModel | ParameterSet, dt: float = 0.02,
                   substeps: int = 2, speed_gain: float = 0.5) -> AnyEstimator:
    """The closed loop's estimator by name.

    Parameters
    ----------
    kind : {"ekf", "mhe", "none"}
        :class:`ExtendedKalmanFilter` (default tuning), :class:`MovingHorizonEstimator`,
        or the speed-only :class:`Estimator` (no disturbance estimate).
    model : ActuatorModel or ParameterSet
    dt : float
        Sample period [s].
    substeps : int
        RK4 steps of the ``none`` estimator's prediction (the OCP's).
    speed_gain : float
        Speed correction gain of the ``none`` estimator.
    """
    if kind == "ekf":
        return ExtendedKalmanFilter(model, EkfSettings(dt=dt))
    if kind == "mhe":
        return MovingHorizonEstimator(model, MheSettings(dt=dt))
    if kind == "none":
        return Estimator(model, EstimatorSettings(dt, speed_gain, substeps))
    raise PamError(f"unknown estimator {kind!r}; choose one of {', '.join(ESTIMATORS)}")


@dataclass
class MheSettings(EkfSettings):
    """Tuning of :class:`MovingHorizonEstimator`: the fields of :class:`EkfSettings` (the
    same noise model, and the EKF that updates the arrival cost) and

    Attributes
    ----------
    window : int
        Samples in the estimation window (``N``; the window holds ``N + 1`` readings).
    max_iter : int
        IPOPT iteration limit per sample.
    """

    window: int = 10
    max_iter: int = 30

    def validate(self) -> MheSettings:
        super().validate()
        if int(self.window) != self.window or self.window < 1:
            raise PamError(f"the MHE window must be a whole number >= 1, got {self.window}")
        if self.max_iter < 1:
            raise PamError(f"max_iter must be >= 1, got {self.max_iter}")
        return self


class MovingHorizonEstimator:
    r"""Moving-horizon estimator of the augmented state of :class:`ExtendedKalmanFilter`.

    Over the last ``N + 1`` samples ``j = k-N .. k`` it solves (CasADi, IPOPT; the same
    model function :attr:`mpc.disturbance.DisturbanceModel.interval`, scaled states)

    .. math::

        \min_{z_{k-N..k}} \lVert z_{k-N} - \bar z_{k-N} \rVert^2_{\bar P^{-1}}
        + \sum_{j=k-N}^{k} \lVert y_j - H z_j - y_0 \rVert^2_{R^{-1}}
        + \sum_{j=k-N}^{k-1} \lVert z_{j+1} - f(z_j, \text{valves}_j) \rVert^2_{Q^{-1}}

    with the arrival cost ``(z_bar, P_bar)`` the EKF's prior at the window's first sample
    (the EKF runs alongside: the standard EKF update of the arrival cost), flow scales
    within their bounds. Until the window is full the EKF's estimate is returned. A failed
    solve returns the EKF's estimate too (counted in :attr:`failures`).

    Parameters
    ----------
    model : ActuatorModel or ParameterSet
    settings : MheSettings, optional
    """

    settings: MheSettings
    ekf: ExtendedKalmanFilter
    params: ParameterSet
    _solver: ca.Function
    _lbx: FloatArray
    _ubx: FloatArray
    failures: int

    kind: str = "mhe"

    def __init__(self, model: ActuatorModel | ParameterSet,
                 settings: MheSettings | None = None) -> None:
        self.settings = (settings or MheSettings()).validate()
        self.ekf = ExtendedKalmanFilter(model, self.settings)
        self.params = self.ekf.params
        self._build()
        self.reset()

    def _build(self) -> None:
        """The window's least-squares NLP (parameters: arrival, readings, valve segments)."""
        n, ekf = int(self.settings.window), self.ekf
        sc = ca.DM(Z_SCALE)
        zs = ca.MX.sym("zs", 7, n + 1)
        z_bar, l_arr = ca.MX.sym("z_bar", 7), ca.MX.sym("L_arr", 7, 7)
        ys = ca.MX.sym("y", 3, n + 1)
        wa, wb, ha, hb = (ca.MX.sym("w_a", 6, n), ca.MX.sym("w_b", 6, n), ca.MX.sym("h_a", 1, n),
                          ca.MX.sym("h_b", 1, n))
        z = zs * ca.repmat(sc, 1, n + 1)
        z_next = ekf.model.interval.map(n)(z[:, :n], wa, wb, ha, hb)[0]
        r_inv = ca.DM(np.diag(1.0 / np.sqrt(np.diag(ekf.R))))
        q_inv = ca.DM(np.diag(1.0 / np.sqrt(np.diag(ekf.Q))))
        res_y = ca.mtimes(r_inv, ys - ca.mtimes(ca.DM(ekf._h), z) - ca.repmat(ca.DM(ekf._y0), 1,
                                                                                n + 1))
        res_w = ca.mtimes(q_inv, zs[:, 1:] - z_next / ca.repmat(sc, 1, n))
        cost = (ca.sumsqr(ca.mtimes(l_arr, zs[:, 0] - z_bar)) + ca.sumsqr(res_y)
                + ca.sumsqr(res_w))
        p = ca.vertcat(z_bar, ca.vec(l_arr), ca.vec(ys), ca.vec(wa), ca.vec(wb), ca.vec(ha),
                       ca.vec(hb))
        opts: dict[str, Any] = {
            "expand": True, "print_time": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": self.settings.max_iter,
                      "tol": 1e-8, "hessian_approximation": "exact"}}
        nlp: dict[str, Any] = {"x": ca.vec(zs), "p": p, "f": cost}
        self._solver = ca.nlpsol("pam_mhe", "ipopt", nlp, opts)
        lo, hi = self.settings.flow_scale_bounds
        lbz = np.full(7, -np.inf)
        ubz = np.full(7, np.inf)
        lbz[2:4] = 1e3 / Z_SCALE[2:4]                      # absolute pressures > 1 kPa
        lbz[5:], ubz[5:] = lo / Z_SCALE[5:], hi / Z_SCALE[5:]
        self._lbx, self._ubx = np.tile(lbz, n + 1), np.tile(ubz, n + 1)

    def reset(self) -> None:
        """Forget the window, the estimate and the EKF's state."""
        self.ekf.reset()
        self._y: list[list[float]] = []
        self._segs: list[list[Segment]] = []
        self._priors: list[tuple[FloatArray, FloatArray]] = []
        self.z: FloatArray | None = None
        self.failures = 0
        self._warm: FloatArray | None = None

    @property
    def x(self) -> FloatArray | None:
        return None if self.z is None else self.z[:4].copy()

    @property
    def disturbance(self) -> dict[str, float] | None:
        return None if self.z is None else self.ekf.model.named(self.z[4:])

    @property
    def innovations(self) -> list[FloatArray]:
        return self.ekf.innovations

    def _window_parameters(self) -> FloatArray:
        n, dt = int(self.settings.window), self.settings.dt
        z_bar, p_bar = self._priors[0]
        l_arr = np.linalg.cholesky(np.linalg.inv(p_bar)).T
        segs = []
        for seg in self._segs:
            sg: list[Segment] = list(seg) or [(np.array(HOLD_W), dt)]
            if len(sg) > 2:   # openings within the sample: their modes' shares of it
                sg = [(np.asarray(sum(w * h for w, h in sg) / dt, float), dt)]
            segs.append(sg if len(sg) == 2 else sg + [(sg[0][0], 0.0)])
        wa = np.array([s[0][0] for s in segs]).T
        wb = np.array([s[1][0] for s in segs]).T
        ha = np.array([[s[0][1] for s in segs]])
        hb = np.array([[s[1][1] for s in segs]])
        assert wa.shape == (6, n)
        return np.concatenate([z_bar / Z_SCALE, l_arr.ravel(order="F"),
                               np.array(self._y).T.ravel(order="F"), wa.ravel(order="F"),
                               wb.ravel(order="F"), ha.ravel(), hb.ravel()])

    def make_step(self, readings: Mapping[str, float],
                  applied: ValveCommand | Sequence[float] | None = None) -> FloatArray:
        """State estimate [rad, rad/s, Pa, Pa]; arguments as
        :meth:`ExtendedKalmanFilter.make_step`."""
        n = int(self.settings.window)
        first = self.ekf.z is None
        self.ekf.make_step(readings, applied)
        self._y.append([readings["theta_deg"], readings["p1_kpa"], readings["p2_kpa"]])
        z_ekf, p_ekf = self.ekf._state()
        if first:
            self._priors.append((z_ekf.copy(), p_ekf.copy()))
        else:
            self._segs.append(self.ekf.last_segments)
            assert self.ekf.prior is not None  # set by every step after the first
            self._priors.append(self.ekf.prior)
        self._y, self._segs, self._priors = self._y[-(n + 1):], self._segs[-n:], \
            self._priors[-(n + 1):]
        if len(self._y) < n + 1:
            self.z = z_ekf.copy()
            return self.z[:4].copy()
        x0 = (self._warm if self._warm is not None else
              np.concatenate([z / Z_SCALE for z, _ in self.ekf.history[-(n + 1):]]))
        sol = self._solver(x0=x0, p=self._window_parameters(), lbx=self._lbx, ubx=self._ubx)
        zs = np.array(sol["x"]).reshape(n + 1, 7)
        if self._solver.stats().get("success", False) and np.all(np.isfinite(zs)):
            z = zs[-1] * Z_SCALE
            self._warm = np.r_[zs[1:].ravel(), zs[-1]]
        else:
            self.failures += 1
            z, self._warm = z_ekf.copy(), None
        self.z = z
        return z[:4].copy()
