"""The controller's estimator and prediction parts of the C export (``pam export-c --mpc``).

:mod:`mpc.export_c` writes the controller step; this module gives it what the default
robust controller of :class:`mpc.Controller` adds to the RTI:

* the extended Kalman filter of :class:`mpc.estimator.ExtendedKalmanFilter` (augmented
  state ``z = [theta, omega, p1, p2, T_L, s1, s2]``): the generated segment function
  ``pam_mpc_ekf_seg(z, w, h) -> (z_next, A)`` (RK4 of the filter's model over ``h`` with its
  Jacobian) and ``pam_mpc_meas(y) -> x`` (the readings as a state,
  :func:`pam_casadi.measurement.state_from_readings`), and ``pam_mpc_ekf.c``
  (``mpc/templates``), the covariance algebra written out in C over 7 x 7 arrays, the same
  sequence of operations as :meth:`~mpc.estimator.ExtendedKalmanFilter.predict` and
  :meth:`~mpc.estimator.ExtendedKalmanFilter.correct`;
* ``pam_mpc_advance(x, w, d, h) -> x_next``: the OCP's dynamics with disturbances over
  ``h`` seconds (:attr:`mpc.disturbance.DisturbanceModel.advance`), for the prediction
  through the valve delay (:meth:`mpc.Controller.predict_arrival`) and the predictive hold
  (:meth:`mpc.Controller.hold_predicted`, ``N`` calls with both valves holding).

A sample of the filter spans at most two valve segments (the valve delay,
:class:`pam_casadi.measurement.ValveLine`); ``z`` and ``A`` over two segments are the
composition of two segment calls, ``A = A_b A_a`` (the chain rule of
:attr:`~mpc.disturbance.DisturbanceModel.interval`, which differentiates the composition).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.measurement import state_from_readings

from .disturbance import DisturbanceModel
from .estimator import Z_SCALE, EkfSettings, ExtendedKalmanFilter

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet

    from .ocp import OcpDescription


def ekf_functions(ekf: ExtendedKalmanFilter) -> list[ca.Function]:
    """The generated parts of the filter: ``pam_mpc_ekf_seg`` and ``pam_mpc_meas``.

    Parameters
    ----------
    ekf : ExtendedKalmanFilter

    Returns
    -------
    list of casadi.Function
        ``pam_mpc_ekf_seg(z[7], w[6], h) -> (z_next[7], A[7x7])``: one classical RK4 step
        of the relaxed smooth model with ``d = z[4:]`` over ``h`` [s], ``A = dz_next/dz``
        dense column-major (the ``d`` rows the identity: random walks); ``pam_mpc_ekf.c``
        makes the filter's ``substeps`` of them per valve segment (one function of all of
        them would need four times the work memory);
        ``pam_mpc_meas(y[3]) -> x[4]``: readings [deg, kPa, kPa gauge] as a state (speed 0).
    """
    dm = DisturbanceModel(ekf.params, 1)   # one RK4 step: the C makes the filter's substeps
    nd = dm.n_d
    z, w, h = ca.SX.sym("z", 4 + nd), ca.SX.sym("w", 6), ca.SX.sym("h")
    xn = dm.advance(z[:4], w, z[4:], h)
    # reverse mode: 4 adjoint sweeps (the disturbance rows are the identity)
    rows = [ca.gradient(xn[i], z).T for i in range(4)]
    a = ca.vertcat(*rows, ca.horzcat(ca.SX.zeros(nd, 4), ca.SX.eye(nd)))
    seg = ca.Function("pam_mpc_ekf_seg", [z, w, h], [ca.vertcat(xn, z[4:]), ca.densify(a)],
                      {"cse": True})
    y = ca.SX.sym("y", 3)
    meas = ca.Function("pam_mpc_meas", [y], [state_from_readings(y[0], y[1], y[2], ekf.params)],
                       {"cse": True})
    return [seg, meas]


def advance_function(problem: OcpDescription) -> ca.Function:
    """``pam_mpc_advance(x[4], w[6], d[3], h) -> x_next[4]``: the OCP's model with
    disturbances (``problem.disturbances.advance``), RK4 over ``h`` [s]."""
    x, w = ca.SX.sym("x", 4), ca.SX.sym("w", 6)
    d, h = ca.SX.sym("d", problem.disturbances.n_d), ca.SX.sym("h")
    return ca.Function("pam_mpc_advance", [x, w, d, h],
                       [problem.disturbances.advance(x, w, d, h)], {"cse": True})


def make_filter(params: ParameterSet, dt: float,
                settings: EkfSettings | None = None) -> ExtendedKalmanFilter:
    """The filter the export carries: :class:`ExtendedKalmanFilter` of ``params``, its
    settings (default :class:`EkfSettings` at sample period ``dt``, as ``pam mpc``)."""
    s = settings or EkfSettings(dt=dt)
    if abs(s.dt - dt) > 1e-15:
        raise ValueError(f"the filter's dt ({s.dt}) must be the controller's ({dt})")
    return ExtendedKalmanFilter(params, s)


def _c(values: ArrayLike) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.asarray(values, float).ravel()) + "}"


def ekf_defines(ekf: ExtendedKalmanFilter) -> str:
    """The filter's constants as ``#define`` lines of ``pam_mpc.h`` (scaled as the Python
    filter keeps them: the covariance is of ``z / Z_SCALE``)."""
    s = ekf.settings
    sd0 = np.array([np.radians(s.noise_deg), np.radians(s.p0_omega_deg_s), 1e3 * s.noise_kpa,
                    1e3 * s.noise_kpa, s.p0_torque_nm, s.p0_flow_scale, s.p0_flow_scale])
    lo, hi = s.flow_scale_bounds
    lines = [
        "/* the extended Kalman filter (mpc/estimator.py, ExtendedKalmanFilter): augmented state",
        " * z = [theta rad, omega rad/s, p1 Pa, p2 Pa, T_L N m, s1, s2], covariance of z / "
        "ZSCALE */",
        f"#define PAM_MPC_EKF_ZSCALE {_c(Z_SCALE)}",
        f"#define PAM_MPC_EKF_Q {_c(np.diag(ekf.Q))}          /* per sample, scaled, diagonal */",
        f"#define PAM_MPC_EKF_R {_c(np.diag(ekf.R))}          "
        "/* readings' variances [deg2, kPa2] */",
        f"#define PAM_MPC_EKF_P0 {_c((sd0 / Z_SCALE) ** 2)}    /* initial, scaled, diagonal */",
        f"#define PAM_MPC_EKF_H {_c(ekf._h.ravel(order='F'))}  /* y = H z + Y0, 3 x 7 */",
        f"#define PAM_MPC_EKF_Y0 {_c(ekf._y0)}",
        f"#define PAM_MPC_EKF_FLOW_LO {lo!r}",
        f"#define PAM_MPC_EKF_FLOW_HI {hi!r}",
        f"#define PAM_MPC_EKF_NOISE_DEG {s.noise_deg!r}",
        f"#define PAM_MPC_EKF_NOISE_KPA {s.noise_kpa!r}",
        f"#define PAM_MPC_EKF_SUBSTEPS {int(s.substeps)}  /* RK4 steps per valve segment */",
    ]
    return "\n".join(lines) + "\n"
