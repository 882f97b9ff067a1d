"""The valve controller as plain C: one sample of the closed loop, no Python, no malloc.

``export_mpc_c(out_dir, params, settings)`` (``pam export-c --mpc``) writes a folder that
builds with any C99 compiler and libm only:

* ``pam_mpc_gen.c/.h`` (CasADi code generation, SX, small work arrays): the stage terms
  of :func:`stage_functions` (RK4 step with its Jacobians, tracking and terminal residuals,
  air-term gradients, the switching gradient), ``pam_mpc_advance`` (the model with
  disturbances over any interval), the filter's RK4 step with its Jacobian and
  ``pam_mpc_estimate``, the state estimate of the ``none`` estimator;
* ``pam_mpc_ekf.c``: the extended Kalman filter's covariance algebra;
* ``pam_mpc.c/.h``, ``pam_mpc_data.h`` (written here): ``pam_mpc_init``,
  ``pam_mpc_step``; the condensing; the dense QP solver; sum-up rounding with memory; the
  deadband with its exit band; the cold-start retry and the fallback to holding; all
  memory in one struct (under 64 kB for the default 25-interval horizon);
* ``pam_model.c/.h``: the plant (the ``pam export-c`` dynamics, ``pam_step`` RK4, and the
  sensor outputs ``pam_outputs``) for ``example_mpc.c``, the closed loop on the -10, -25,
  -5 deg steps (2 s each, 50 Hz), noise from a fixed-seed PRNG written in the example;
* ``Makefile`` (honours CC and CFLAGS).

The hand-written C, the headers and the Makefile are package data in ``mpc/templates``
(:func:`template`); the two headers are :class:`string.Template` texts whose ``${name}``
fields (sizes, settings, constants) :func:`fill` replaces.

One implementation of the QP
----------------------------
The QP is :meth:`mpc.rti.RtiOCP.condensed_qp`'s: the per-interval terms are the same
:class:`mpc.ocp.OcpDescription` expressions (dynamics ``step_d``, residuals, air term,
bounds), generated as SX functions; the condensing is hand-written C over static arrays
sized by the horizon and the move blocking, the same recursion as :func:`mpc.rti.condense`
in the block variables (``G_k = A_k G_{k-1} + B_k E_k``; only the nonzero columns, those
of blocks up to ``owner[k]``, are touched), the Gauss-Newton Hessian and gradient summed
residual by residual (``h += 2 J_k' J_k``, ``g += 2 J_k' r_k``, ``J_k = dr_k/dx G_{k-1}``)
plus the constant switching Hessian (:func:`switching_hessian`). Only the theta, p1, p2
rows of the ``G_k`` are kept (the state bounds' rows; :func:`condensing_layout`), no
dense constraint matrix. The tests require the C QP to equal ``condensed_qp`` to 1e-9
(scaled) and the C step to give the Python RTI step's solution to 1e-6 over 200 random
cases. The Python closed loop keeps its numpy assembly and qpOASES, so ``pam mpc`` is
unchanged.

The QP solver, and why
----------------------
The QP has ``4 nb`` (36) variables with box bounds, ``2 nb`` (18) fill + exhaust rows
and ``3 N`` (75) linearised angle and pressure bounds, dense Hessian (the Gauss-Newton
``2 J'J``, positive definite through the switching term). CasADi can code-generate
``qrqp`` (and ``ipqp``) as part of the Function, but both refactorise a sparse KKT system
of size ``nv + nc`` (129) at every iteration, a few ms per sample here, beyond the 0.3 ms
target; OSQP's and qpOASES's C sources would be vendored code to carry (and ADMM needs
polishing to reach 1e-6). The QP is small and dense, so ``pam_mpc.c`` contains a dense
primal-dual interior-point method (Mehrotra predictor-corrector, Cholesky of the
``nv x nv`` reduced system, fixed variables eliminated): about 150 lines, no
dependency, its iteration count bounded (``PAM_MPC_QP_MAX_ITER``), so the worst case
time is bounded too. It first solves without the state-bound rows (they are almost never
active: the angle bounds are +-60 deg, the pressure bounds outside what the valves can
reach) and, while the solution violates some of them, again with the violated ones added
(at most ``PAM_MPC_NXROW`` of the 150 sides, 5 passes; beyond that the QP counts as
failed); a solution of the smaller problem feasible for the larger one is its optimum
(convex QP), so this is the same QP. A QP that does not converge, or any non-finite
number, is a failure: the controller retries from a cold start and then holds, as
:class:`mpc.Controller` does.

The controller it is
------------------
By default (``estimator="ekf"``) the step is :class:`mpc.Controller`'s with the default
:class:`mpc.ExtendedKalmanFilter` of ``pam mpc``: the filter of the angle, speed, pressures,
load torque and both valves' flow scales (``pam_mpc_ekf.c``, :mod:`mpc.export_c_ekf`), the
estimated disturbances in the QP (offset-free), the state predicted through the valve
delay with the commands in flight (``valve_delay_s`` of the exported set; the last
commands kept in a ring buffer), the predictive hold (both valves held while the held
arm is predicted to stay within ``hold_band_deg``), fill and exhaust of one valve
cancelled before sum-up rounding. ``estimator="none"`` gives the controller of
``pam mpc --estimator none`` (speed-only estimate, angle-and-speed deadband). The tests
require the C filter to equal the Python one (1e-9), the whole C step to give the Python
filter + controller's valve codes sample by sample on a plant unlike the model with a
13 ms delay, and the C closed loop to reproduce ``run_closed_loop``.

Not done (see the README section "Running the controller on hardware"): the MHE, reference
preview (the reference is held over the horizon), parameters at run time (they are baked
in at export).
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from string import Template
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pam_casadi.actuator import build_model, code_to_weights
from pam_casadi.errors import PamError
from pam_casadi.export import _doc_header, generate_c, model_functions, output_folder
from pam_casadi.measurement import state_from_readings
from pam_casadi.params import NAMES
from pam_casadi.simulate import rk4_step_function

from ._types import FloatArray
from .estimator import EkfSettings, EstimatorSettings, ExtendedKalmanFilter
from .export_c_ekf import advance_function, ekf_defines, ekf_functions, make_filter
from .ocp import OcpSettings
from .rounding import RoundingSettings
from .rti import H0, M, RtiOCP

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet

GEN = "pam_mpc_gen"
#: The largest valve delay the C controller takes at run time (pam_mpc_set_delay) unless the
#: exported set's is larger [s]: 2.5 samples at 50 Hz (the robust benchmark's plants: up to 20 ms).
DELAY_MAX_S = 0.05


STATE_ROWS = (0, 2, 3)   # the bounded states: theta, p1, p2 (omega is free)

#: The package folder of the C sources, headers and Makefile the export writes.
TEMPLATES = "templates"


def template(name: str) -> str:
    """The text of one file of ``mpc/templates`` (package data, read with
    :mod:`importlib.resources`, so an installed package finds it too).

    Raises
    ------
    FileNotFoundError
        If the package lacks the file (a broken installation).
    """
    path = resources.files("mpc").joinpath(TEMPLATES).joinpath(name)
    if not path.is_file():
        raise FileNotFoundError(f"template {name} missing from the mpc package; reinstall "
                                "pam-casadi")
    return path.read_text(encoding="utf-8")


def fill(name: str, **values: str) -> str:
    """The template ``name`` with its ``${key}`` placeholders replaced by ``values``
    (:class:`string.Template`: ``$`` fields do not clash with C's braces); a placeholder
    without a value raises :class:`KeyError`."""
    return Template(template(name)).substitute(values)


def stage_functions(rti: RtiOCP) -> list[ca.Function]:
    """The stage terms of one real-time iteration as small CasADi SX Functions.

    The condensing itself (``G_k = A_k G_{k-1} + B_k E_k``, the Gauss-Newton Hessian
    ``2 J'J`` and gradient, the bounds) is the hand-written C of ``pam_mpc.c``; these are
    the :class:`mpc.ocp.OcpDescription` terms it evaluates per interval, the same
    expressions as :class:`~mpc.rti.RtiOCP`'s (tests: the C QP equals ``condensed_qp``).

    Parameters
    ----------
    rti : RtiOCP

    Returns
    -------
    list of casadi.Function
        ``pam_mpc_stage(x, u, d) -> (x_next, A, B)`` (RK4 of ``step_d`` with its Jacobians,
        reverse mode, common subexpressions eliminated), ``pam_mpc_terms(x, u, ref, d) ->
        (r, dr/dx, da/dx, da/du)`` (tracking residual, air-term gradients),
        ``pam_mpc_terminal(x, ref) -> (r_N, dr_N/dx)``, ``pam_mpc_sw_grad(u_bar[4N],
        w_prev[6]) -> 2 J_sw' r_sw`` (the switching residual's gradient term in the block
        variables; its Hessian, a constant, is ``H_SW`` of :func:`switching_hessian`). All
        outputs dense, column-major; inputs as :meth:`RtiOCP.condensed_qp` (``ref`` deg).
    """
    pr, n = rti.problem, rti.s.n
    x, u, ref_s = ca.SX.sym("x", 4), ca.SX.sym("u", 4), ca.SX.sym("ref")
    d = ca.SX.sym("d", pr.disturbances.n_d)
    w = ca.mtimes(ca.DM(M), u) + ca.DM(H0)
    xn = pr.step_d(x, w, d)
    # reverse mode: 4 adjoint sweeps instead of 8 forward ones (40 % fewer operations)
    jac = ca.horzcat(*[ca.gradient(xn[i], ca.vertcat(x, u)) for i in range(4)]).T
    dense = ca.densify
    stage = ca.Function("pam_mpc_stage", [x, u, d], [xn, dense(jac[:, :4]), dense(jac[:, 4:])],
                        {"cse": True})
    rs, air = pr.stage_residual(x, ref_s), pr.air_d(x, w, d)
    terms = ca.Function("pam_mpc_terms", [x, u, ref_s, d],
                        [dense(rs), dense(ca.jacobian(rs, x)), dense(ca.jacobian(air, x)),
                         dense(ca.jacobian(air, u))], {"cse": True})
    rt = pr.terminal_residual(x, ref_s)
    term = ca.Function("pam_mpc_terminal", [x, ref_s], [dense(rt), dense(ca.jacobian(rt, x))],
                       {"cse": True})
    u_s, w_prev = ca.SX.sym("u_bar", 4 * n), ca.SX.sym("w_prev", 6)
    jsw = rti._switching_jac @ rti._e4
    g_sw = ca.mtimes(ca.sparsify(ca.DM(2.0 * jsw.T)), rti._switching(u_s, w_prev))
    sw = ca.Function("pam_mpc_sw_grad", [u_s, w_prev], [dense(g_sw)], {"cse": True})
    return [stage, terms, term, sw]


def switching_hessian(rti: RtiOCP) -> FloatArray:
    """The constant part of the QP Hessian: ``2 J_sw' J_sw + 1e-8 I`` (block variables)."""
    jsw = rti._switching_jac @ rti._e4
    return 2.0 * jsw.T @ jsw + 1e-8 * np.eye(jsw.shape[1])


def condensing_layout(rti: RtiOCP) -> tuple[NDArray[np.int_], NDArray[np.int_]]:
    """Where the C keeps the state-bound rows of the condensing matrices.

    ``G_k`` (``dx_{k+1}/du``, 4 x 4nb) is zero beyond the columns of block ``owner[k]``;
    ``pam_mpc.c`` stores its rows theta, p1, p2 (``STATE_ROWS``) compactly, 3 x
    ``ncol[k]`` column-major from offset ``goff[k]``.

    Returns
    -------
    ncol, goff : numpy.ndarray of int
        Nonzero columns and offsets per interval; ``goff[-1] + 3 ncol[-1]`` doubles in all.
    """
    ncol = 4 * (np.asarray(rti._owner) + 1)
    goff = np.r_[0, np.cumsum(3 * ncol)[:-1]]
    return ncol, goff


def estimate_function(params: ParameterSet,
                      settings: EstimatorSettings | None = None) -> ca.Function:
    """The default ``none`` estimator (:class:`mpc.estimator.Estimator`) of one sample.

    Returns
    -------
    casadi.Function
        ``(y[3], x_prev[4], codes[2]) -> (x_first[4], x_hat[4])``: ``y`` the readings
        ``[theta deg, p1 kPa, p2 kPa]`` (gauge, as the sensors read,
        :func:`pam_casadi.measurement.state_from_readings`), ``x_first`` the estimate at the
        first sample (speed 0), ``x_hat`` the estimate after the sample in which ``codes``
        acted from ``x_prev``: ``omega = omega_pred + L (theta_meas - theta_pred) / dt``.
    """
    s = (settings or EstimatorSettings()).validate()
    y, xp, c = ca.SX.sym("y", 3), ca.SX.sym("x_prev", 4), ca.SX.sym("codes", 2)
    meas = state_from_readings(y[0], y[1], y[2], params)
    w = ca.vertcat(*code_to_weights(c[0]), *code_to_weights(c[1]))
    x_pred = rk4_step_function(s.substeps, smooth=True, relaxed=True)(
        xp, w, ca.DM(params.vector()), s.dt)
    omega = x_pred[1] + s.speed_gain * (meas[0] - x_pred[0]) / s.dt
    return ca.Function("pam_mpc_estimate", [y, xp, c],
                       [meas, ca.vertcat(meas[0], omega, meas[2], meas[3])],
                       ["y", "x_prev", "codes"], ["x_first", "x_hat"])


def controller_parts(params: ParameterSet, settings: OcpSettings | None = None,
                     rounding: RoundingSettings | None = None,
                     estimator: EstimatorSettings | None = None,
                     ekf: ExtendedKalmanFilter | None = None
                     ) -> tuple[RtiOCP, list[ca.Function], ca.Function]:
    """What the export is made of: the :class:`RtiOCP`, the generated Functions (the stage
    terms of :func:`stage_functions`, ``pam_mpc_advance``, the filter's parts of
    :func:`mpc.export_c_ekf.ekf_functions` with an ``ekf``) and the ``none`` estimate
    Function."""
    settings = (settings or OcpSettings()).validate()
    est = estimator or EstimatorSettings(settings.dt, 0.5, settings.substeps)
    if abs(est.dt - settings.dt) > 1e-15:
        raise PamError(f"the estimator's dt ({est.dt}) must be the OCP's ({settings.dt})")
    rti = RtiOCP(params, settings)
    funcs = stage_functions(rti) + [advance_function(rti.problem)]
    if ekf is not None:
        funcs += ekf_functions(ekf)
    return rti, funcs, estimate_function(params, est)


def _c_array(values: ArrayLike) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.asarray(values, float).ravel()) + "}"


def _sizes(rti: RtiOCP, funcs: Sequence[ca.Function], fest: ca.Function,
           uses_w: bool = True) -> dict[str, int]:
    n, nb = rti.s.n, len(rti.blocks)
    fs = [*funcs, fest]
    ncol, goff = condensing_layout(rti)
    return {"N": n, "NB": nb, "NV": 4 * nb, "NC": 2 * nb + 3 * n, "NSUM": 2 * nb,
            "NR": funcs[1].size1_out(0), "NRT": funcs[2].size1_out(0),  # stage_functions' order
            "NGS": int(goff[-1] + 3 * ncol[-1]),
            "SZ_ARG": max(f.sz_arg() for f in fs), "SZ_RES": max(f.sz_res() for f in fs),
            "SZ_IW": max(max(f.sz_iw() for f in fs), 1),
            # CasADi's SX code keeps intermediates in locals (the stack), not in w
            "SZ_W": max(max(f.sz_w() for f in fs), 1) if uses_w else 1}


def _int_array(values: ArrayLike) -> str:
    return "{" + ", ".join(str(int(v)) for v in np.asarray(values).ravel()) + "}"


def _data_header(rti: RtiOCP) -> str:
    """``pam_mpc_data.h``: the constants of the condensing (included by pam_mpc.c only)."""
    ncol, goff = condensing_layout(rti)
    pr = rti.problem
    lo = [pr.x_lo[i] for i in STATE_ROWS]
    hi = [pr.x_hi[i] for i in STATE_ROWS]
    return fill("pam_mpc_data.h.in", OWNER=_int_array(rti._owner), NCOL=_int_array(ncol),
                GOFF=_int_array(goff), STATE_ROW=_int_array(STATE_ROWS), X_LO=_c_array(lo),
                X_HI=_c_array(hi), H_SW=_c_array(switching_hessian(rti)))


def _header(params: ParameterSet, rti: RtiOCP, sizes: Mapping[str, int], rounding: RoundingSettings,
            est: EstimatorSettings, ekf: ExtendedKalmanFilter | None = None) -> str:
    """The text of ``pam_mpc.h``: the template ``pam_mpc.h.in`` (the documented header and
    the memory struct) with the sizes and the settings filled in."""
    s = rti.s
    z = sizes
    delay = float(params["valve_delay_s"])
    delay_max = max(delay, DELAY_MAX_S)
    n_delay = int(np.ceil(delay_max / s.dt - 1e-9))
    line, maxseg = n_delay + 3, n_delay + 2
    if ekf is None:
        est_text = (f"the state estimate (angle and pressures as measured, sensor offsets "
                    f"taken off;\n * speed = one-step model prediction + {est.speed_gain:g} * "
                    "angle innovation / dt),")
        hold_text = (f"sum-up rounding of the first interval with memory, the hold deadband\n * "
                     f"({rounding.deadband_deg:g} deg, exit {rounding.deadband_exit_deg:g} deg, "
                     f"speed below {rounding.deadband_speed_deg_s:g} deg/s)")
        ekf_defines_text = ""
    else:
        est_text = ("the extended Kalman filter (angle, speed, pressures, load torque,\n * both "
                    "valves' flow scales; pam_mpc_ekf.c), the estimated disturbances\n * in the "
                    "prediction (offset-free),")
        hold_text = (f"the predictive hold (both valves held while the held arm is predicted\n * "
                     f"to stay within {rounding.hold_band_deg:g} deg of the target, "
                     f"{rounding.deadband_exit_deg:g} deg once holding),\n * fill and exhaust of "
                     "one valve cancelled, sum-up rounding of the first interval with memory")
        ekf_defines_text = ekf_defines(ekf)
    d = rti.problem.disturbances
    return fill("pam_mpc.h.in", **{k: str(v) for k, v in z.items()}, GEN=GEN,
                dt_g=f"{s.dt:g}", DT=repr(s.dt), horizon_g=f"{s.horizon_s:g}", n=str(s.n),
                est_text=est_text, hold_text=hold_text, ekf_defines=ekf_defines_text,
                delay_g=f"{delay:g}", DELAY_S=repr(delay), DELAY_MAX_S=repr(delay_max),
                LINE=str(line), MAXSEG=str(maxseg),
                DEADBAND_DEG=repr(rounding.deadband_deg),
                DEADBAND_EXIT_DEG=repr(rounding.deadband_exit_deg),
                DEADBAND_SPEED_DEG_S=repr(rounding.deadband_speed_deg_s),
                HOLD_BAND_DEG=repr(rounding.hold_band_deg),
                PREDICTIVE_HOLD=str(int(rounding.predictive_hold)),
                CANCEL_OPPOSED=str(int(rounding.cancel_opposed)), EKF=str(int(ekf is not None)),
                D_INIT=_c_array(d.nominal), ND=str(d.n_d))





FILES = ("pam_mpc.h", "pam_mpc_data.h", "pam_mpc.c", "pam_mpc_ekf.c", f"{GEN}.h", f"{GEN}.c",
         "pam_model.h", "pam_model.c", "example_mpc.c", "Makefile")


ESTIMATORS = ("ekf", "none")


def export_mpc_c(out_dir: Path | str, params: ParameterSet, settings: OcpSettings | None = None,
                 rounding: RoundingSettings | None = None, force: bool = False,
                 estimator: str = "ekf", ekf_settings: EkfSettings | None = None) -> list[Path]:
    """Write the controller's C folder (see the module docstring).

    Parameters
    ----------
    out_dir : str or Path
        Refused if it exists and is not empty, unless ``force``.
    params : ParameterSet
        The controller's model (and the example's plant); its ``valve_delay_s`` is the delay
        the prediction accounts for.
    settings : OcpSettings, optional
        Horizon, dt and weights of the OCP (those of ``pam mpc`` by default).
    rounding : RoundingSettings, optional
        The deadband, the predictive hold and the cancellation of opposed weights.
    estimator : {"ekf", "none"}
        The controller of ``pam mpc`` (default): the extended Kalman filter with the
        disturbance states, the predictive hold; or that of ``pam mpc --estimator none``.
    ekf_settings : EkfSettings, optional
        The filter's tuning (default that of ``pam mpc``).

    Returns
    -------
    list of Path
        The files written.
    """
    settings = (settings or OcpSettings()).validate()
    rounding = (rounding or RoundingSettings()).validate()
    if estimator not in ESTIMATORS:
        raise PamError(f"unknown estimator {estimator!r} for the C controller; choose one of "
                       f"{', '.join(ESTIMATORS)}")
    out = output_folder(out_dir, force)
    est = EstimatorSettings(settings.dt, 0.5, settings.substeps)
    ekf = make_filter(params, settings.dt, ekf_settings) if estimator == "ekf" else None
    rti, funcs, fest = controller_parts(params, settings, rounding, est, ekf)
    out.mkdir(parents=True, exist_ok=True)
    src, hdr = generate_c([*funcs, fest], GEN)
    sizes = _sizes(rti, funcs, fest, re.search(r"(?<![A-Za-z0-9_])w\[", src) is not None)
    (out / f"{GEN}.c").write_text(src)
    (out / f"{GEN}.h").write_text(hdr)
    (out / "pam_mpc.h").write_text(_header(params, rti, sizes, rounding, est, ekf))
    (out / "pam_mpc_data.h").write_text(_data_header(rti))
    (out / "pam_mpc.c").write_text(template("pam_mpc.c"))
    (out / "pam_mpc_ekf.c").write_text(template("pam_mpc_ekf.c" if ekf is not None
                                                else "pam_mpc_ekf_none.c"))
    outputs = build_model().outputs
    plant = [f for f in model_functions(params) if f.name() == "pam_step"] + [outputs]
    src, hdr = generate_c(plant, "pam_model")
    note = ("/* pam_model.h: the plant of example_mpc.c, pam_step (RK4) and pam_outputs(x, p) ->\n"
            " * [theta deg, p1 kPa, p2 kPa (sensor readings, gauge), force1, force2 N, k1, k2]\n"
            " * of `pam export-c` (only these two functions here). */\n")
    names = "#define PAM_PARAM_NAMES {" + ", ".join(f'"{n}"' for n in NAMES) + "}\n"
    (out / "pam_model.h").write_text(note + _doc_header(params, False, 1) + names + hdr)
    (out / "pam_model.c").write_text(src)
    (out / "example_mpc.c").write_text(template("example_mpc.c"))
    (out / "Makefile").write_text(template("Makefile"))
    return [out / f for f in FILES]


