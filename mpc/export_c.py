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
import re

import casadi as ca
import numpy as np

from pam_casadi.actuator import build_model, code_to_weights
from pam_casadi.errors import PamError
from pam_casadi.export import _doc_header, generate_c, model_functions, output_folder
from pam_casadi.measurement import state_from_readings
from pam_casadi.params import NAMES
from pam_casadi.simulate import rk4_step_function

from .estimator import EstimatorSettings
from .export_c_ekf import EKF_RUNTIME, advance_function, ekf_defines, ekf_functions, make_filter
from .ocp import OcpSettings
from .rounding import RoundingSettings
from .rti import H0, M, RtiOCP

GEN = "pam_mpc_gen"
#: The largest valve delay the C controller takes at run time (pam_mpc_set_delay) unless the
#: exported set's is larger [s]: 2.5 samples at 50 Hz (the robust benchmark's plants: up to 20 ms).
DELAY_MAX_S = 0.05


STATE_ROWS = (0, 2, 3)   # the bounded states: theta, p1, p2 (omega is free)


def stage_functions(rti):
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


def switching_hessian(rti):
    """The constant part of the QP Hessian: ``2 J_sw' J_sw + 1e-8 I`` (block variables)."""
    jsw = rti._switching_jac @ rti._e4
    return 2.0 * jsw.T @ jsw + 1e-8 * np.eye(jsw.shape[1])


def condensing_layout(rti):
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


def estimate_function(params, settings=None):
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


def controller_parts(params, settings=None, rounding=None, estimator=None, ekf=None):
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


def _c_array(values):
    return "{" + ", ".join(repr(float(v)) for v in np.asarray(values, float).ravel()) + "}"


def _sizes(rti, funcs, fest, uses_w=True):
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


def _int_array(values):
    return "{" + ", ".join(str(int(v)) for v in np.asarray(values).ravel()) + "}"


def _data_header(rti):
    """``pam_mpc_data.h``: the constants of the condensing (included by pam_mpc.c only)."""
    ncol, goff = condensing_layout(rti)
    pr = rti.problem
    lo = [pr.x_lo[i] for i in STATE_ROWS]
    hi = [pr.x_hi[i] for i in STATE_ROWS]
    return f"""/* pam_mpc_data.h: constants of pam_mpc.c (generated by `pam export-c --mpc`) */
static const int OWNER[PAM_MPC_N] = {_int_array(rti._owner)};
static const int NCOL[PAM_MPC_N] = {_int_array(ncol)};
static const int GOFF[PAM_MPC_N] = {_int_array(goff)};
static const int STATE_ROW[3] = {_int_array(STATE_ROWS)};
static const double X_LO[3] = {_c_array(lo)};
static const double X_HI[3] = {_c_array(hi)};
/* 2 J_sw' J_sw + 1e-8 I, column-major (the constant part of the Hessian) */
static const double H_SW[PAM_MPC_NV * PAM_MPC_NV] = {_c_array(switching_hessian(rti))};
"""


def _header(params, rti, sizes, rounding, est, ekf=None):
    """The text of ``pam_mpc.h`` (long: it is one template, the documented header with the
    sizes, the settings and the memory struct filled in)."""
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
    return f"""/* pam_mpc.h: the valve controller of the PAM actuator, one sample per call
 * (generated by `pam export-c --mpc`; C99, no dynamic memory, libm only).
 *
 *   pam_mpc_mem mem;                  all the controller's static memory; the generated
 *                                     functions keep their intermediates on the stack
 *                                     (about 11 kB at gcc -O2: benchmarks/bench_mpc_c.py)
 *   pam_mpc_init(&mem);               once, before the first sample (also to restart)
 *   every {s.dt:g} s:
 *     y[0] = angle [deg], y[1] = p1, y[2] = p2 [kPa gauge, as the sensors read]
 *     status = pam_mpc_step(&mem, y, theta_ref_deg, u);
 *     u[0], u[1]: valve 1 (muscle 1), valve 2 (muscle 2): +1 fill, 0 hold, -1 exhaust
 *
 * One call = {est_text}
 * one real-time iteration of the relaxed OCP (horizon {s.horizon_s:g} s = {s.n} intervals, move
 * blocking into {z['NB']} blocks, condensed Gauss-Newton QP of {z['NV']} variables and
 * {z['NC']} rows condensed in place, dense interior-point solver) from the state predicted
 * through the valve delay ({delay:g} s) with the commands in flight,
 * {hold_text}
 * and the fallback to holding when the QP fails
 * (after one retry from a cold start). The reference is held over the horizon.
 * Return value of pam_mpc_step: PAM_MPC_OK, PAM_MPC_DEADBAND (both valves held near the
 * target), PAM_MPC_RETRIED (the warm QP failed, the cold one did not), PAM_MPC_FALLBACK
 * (QP failed: both valves hold), PAM_MPC_BAD_INPUT (a reading not finite: both hold,
 * the estimate kept, or with the filter its prediction).
 * Model: the parameter set exported (see PAM_MPC_PARAMS); timings and sizes: README.
 */
#ifndef PAM_MPC_H
#define PAM_MPC_H
#include "{GEN}.h"

#define PAM_MPC_DT {s.dt!r}
#define PAM_MPC_N {z['N']}
#define PAM_MPC_NB {z['NB']}
#define PAM_MPC_NV {z['NV']}
#define PAM_MPC_NC {z['NC']}
#define PAM_MPC_NSUM {z['NSUM']}
#define PAM_MPC_NR {z['NR']}
#define PAM_MPC_NRT {z['NRT']}
#define PAM_MPC_NGS {z['NGS']}
#define PAM_MPC_NXROW 16
#define PAM_MPC_NCON (2 * PAM_MPC_NV + PAM_MPC_NSUM + PAM_MPC_NXROW)
#define PAM_MPC_SZ_ARG {z['SZ_ARG']}
#define PAM_MPC_SZ_RES {z['SZ_RES']}
#define PAM_MPC_SZ_IW {z['SZ_IW']}
#define PAM_MPC_SZ_W {z['SZ_W']}
#define PAM_MPC_QP_MAX_ITER 60
#define PAM_MPC_DEADBAND_DEG {rounding.deadband_deg!r}
#define PAM_MPC_DEADBAND_EXIT_DEG {rounding.deadband_exit_deg!r}
#define PAM_MPC_DEADBAND_SPEED_DEG_S {rounding.deadband_speed_deg_s!r}
#define PAM_MPC_HOLD_BAND_DEG {rounding.hold_band_deg!r}
#define PAM_MPC_PREDICTIVE_HOLD {int(rounding.predictive_hold)}
#define PAM_MPC_CANCEL_OPPOSED {int(rounding.cancel_opposed)}
/* the estimator: 1 the extended Kalman filter with disturbance states, 0 the speed-only
 * estimate (mpc/estimator.py, Estimator) */
#define PAM_MPC_EKF {int(ekf is not None)}
/* the valve delay [s]: commands act PAM_MPC_DELAY_S after they are sent (the exported
 * set's; pam_mpc_set_delay changes it, up to PAM_MPC_DELAY_MAX_S); the last PAM_MPC_LINE
 * commands are kept (the valve line); at most PAM_MPC_MAXSEG valve segments per
 * prediction through the delay */
#define PAM_MPC_DELAY_S {delay!r}
#define PAM_MPC_DELAY_MAX_S {delay_max!r}
#define PAM_MPC_LINE {line}
#define PAM_MPC_MAXSEG {maxseg}
{ekf_defines_text}/* the disturbances' nominal values: load torque [N m], valve flow scales [-] */
#define PAM_MPC_D_INIT {_c_array(rti.problem.disturbances.nominal)}
#define PAM_MPC_ND {rti.problem.disturbances.n_d}

enum {{ PAM_MPC_OK = 0, PAM_MPC_DEADBAND = 1, PAM_MPC_RETRIED = 2, PAM_MPC_FALLBACK = 3,
       PAM_MPC_BAD_INPUT = 4 }};

typedef struct {{
  /* controller state carried between samples */
  double x_est[4];            /* last estimate [rad, rad/s, Pa abs, Pa abs] */
  int has_est;
  double codes[2];            /* valve codes sent at the last sample */
  double u_warm[4 * PAM_MPC_N];  /* shifted previous relaxed inputs (fill1, exh1, fill2, exh2) */
  int has_warm;
  double w_prev[6];           /* mode weights of the last codes */
  double sur[6];              /* sum-up rounding memory [s] */
  double held_for;            /* target the deadband holds for (hysteresis) */
  int holding;
  double d[PAM_MPC_ND];       /* disturbances of the prediction: the estimate, or nominal */
  long n_sent;                /* commands sent (= samples) */
  double delay_s;             /* the valve delay the prediction and the filter use [s] */
  signed char line[2 * PAM_MPC_LINE];  /* the last commands sent (ring buffer) */
  /* the filter (PAM_MPC_EKF): z = [theta, omega, p1, p2, T_L, s1, s2], covariance of
   * z / ZSCALE (column-major), their prior, work */
  double ekf_z[7], ekf_p[49], ekf_zp[7], ekf_pp[49], ekf_tmp[49];
  /* records (read freely) */
  long n_steps, n_fallbacks, n_deadband_holds, n_cold_retries;
  long n_full_qp;             /* QPs that needed the state-bound rows */
  int qp_iterations;          /* interior-point iterations of the last QP (both passes) */
  double u_sol[4 * PAM_MPC_N];   /* the last relaxed solution (inputs per interval) */
  /* QP data of the condensing (hand-written, pam_mpc.c; column-major) */
  double h[PAM_MPC_NV * (PAM_MPC_NV + 1) / 2];  /* Hessian, lower triangle packed by columns */
  double g[PAM_MPC_NV], lbx[PAM_MPC_NV], ubx[PAM_MPC_NV];
  double ub_sum[PAM_MPC_NSUM];   /* fill + exhaust <= ub_sum, per block and valve */
  double gk[4 * PAM_MPC_NV];     /* G_k = dx_(k+1)/du of the interval being condensed */
  double gs[PAM_MPC_NGS];        /* rows theta, p1, p2 of every G_k (nonzero columns) */
  double lbs[3 * PAM_MPC_N], ubs[3 * PAM_MPC_N];  /* their bounds (theta, p1, p2 major) */
  double x_bar[4 * PAM_MPC_N];
  int xrow[PAM_MPC_NXROW];       /* state-bound rows taken into the QP: 2 row + side */
  int n_xrow;
  /* interior-point work */
  double k[PAM_MPC_NV * PAM_MPC_NV], du[PAM_MPC_NV], rd[PAM_MPC_NV], rhs[PAM_MPC_NV];
  double dx[PAM_MPC_NV], dxa[PAM_MPC_NV];
  double s[PAM_MPC_NCON], z[PAM_MPC_NCON], rp[PAM_MPC_NCON], ds[PAM_MPC_NCON];
  double dz[PAM_MPC_NCON], dsa[PAM_MPC_NCON], dza[PAM_MPC_NCON], bnd[PAM_MPC_NCON];
  int con_row[PAM_MPC_NCON];  /* < 0: box of variable -1-row; < NSUM: sum row; else G row */
  double con_scale[PAM_MPC_NCON];  /* sign and scaling of each one-sided constraint */
  signed char fixed[PAM_MPC_NV];
  int nz_idx[PAM_MPC_NV];
  /* CasADi work of the generated functions */
  const casadi_real* arg[PAM_MPC_SZ_ARG];
  casadi_real* res[PAM_MPC_SZ_RES];
  casadi_int iw[PAM_MPC_SZ_IW];
  casadi_real w[PAM_MPC_SZ_W];
}} pam_mpc_mem;

/* Reset the controller (memory, warm start, estimate, records). */
void pam_mpc_init(pam_mpc_mem* mem);
/* One sample: readings y[3] (deg, kPa, kPa), held reference [deg] -> valve codes u[2]. */
int pam_mpc_step(pam_mpc_mem* mem, const double y[3], double reference_deg, double u[2]);
/* The controller part alone, from a state estimate x[4] [rad, rad/s, Pa abs, Pa abs] and
 * disturbance estimates d[PAM_MPC_ND] (load torque [N m], flow scales of valves 1, 2 [-];
 * d = NULL: the model's own and the speed-and-angle deadband instead of the predictive
 * hold, as mpc.Controller.make_step without a disturbance). */
int pam_mpc_control_d(pam_mpc_mem* mem, const double x[4], const double* d,
                      double reference_deg, double u[2]);
/* pam_mpc_control_d(mem, x, NULL, reference_deg, u) */
int pam_mpc_control(pam_mpc_mem* mem, const double x[4], double reference_deg, double u[2]);
/* The filter's update with readings y[3] (NULL: the prior only); z, P in mem->ekf_z, ekf_p.
 * 1 if the prediction failed (the estimate restarts from the readings). */
int pam_mpc_ekf_update(pam_mpc_mem* mem, const double* y);
/* Tell the controller that the valves were commanded u[2] at this sample instead of by
 * pam_mpc_step (a manual override, an interlock): the filter and the delay line use it. */
void pam_mpc_sent(pam_mpc_mem* mem, const double u[2]);
/* The filter's state z[7] and scaled covariance p[49] (column-major; see PAM_MPC_EKF_ZSCALE). */
void pam_mpc_filter_state(const pam_mpc_mem* mem, double z[7], double p[49]);
/* The valve delay [s] (commands act that long after they are sent; measured on the rig):
 * 0 if accepted, 1 if outside [0, PAM_MPC_DELAY_MAX_S] (the delay is then unchanged). */
int pam_mpc_set_delay(pam_mpc_mem* mem, double delay_s);
/* The disturbances pam_mpc_rti and pam_mpc_qp_data predict with (NULL: nominal). */
void pam_mpc_set_disturbance(pam_mpc_mem* mem, const double* d);
/* What the valves do over [t0, t1] (s since the first sample) after the commands sent:
 * up to PAM_MPC_MAXSEG segments of mode weights w[6] and length h [s]; their number. */
int pam_mpc_segments(const pam_mpc_mem* mem, double t0, double t1, double w[][6], double* h);
/* One real-time iteration from x[4] with previous weights w_prev[6] at the inputs u_bar
 * (4 x N column-major, NULL: all valves holding); u_new: the relaxed solution (4 x N).
 * Returns 0 on success. */
int pam_mpc_rti(pam_mpc_mem* mem, const double x[4], double reference_deg,
                const double w_prev[6], const double* u_bar, double* u_new);
/* The condensed QP at u_bar (NULL: holding), as pam_mpc_rti builds it; 0 on success. */
int pam_mpc_qp_data(pam_mpc_mem* mem, const double x[4], double reference_deg,
                    const double w_prev[6], const double* u_bar);
/* That QP written out dense (the arguments of mpc/rti.py's conic; for tests and tools):
 * h[NV x NV], g[NV], a[NC x NV], lba, uba[NC], lbx, ubx[NV] */
void pam_mpc_qp_dense(const pam_mpc_mem* mem, double* h, double* g, double* a, double* lba,
                      double* uba, double* lbx, double* ubx);
/* sizeof(pam_mpc_mem) [bytes] */
long pam_mpc_mem_size(void);
#endif
"""


RUNTIME = r'''/* pam_mpc.c: the controller step (see pam_mpc.h).
 * Mirrors mpc/controller.py (Controller.make_step, scheme "rti"), mpc/rti.py
 * (RtiOCP.condensed_qp and solve) and mpc/rounding.py (SumUpRounding): the QP is
 * condensed here from the stage functions of pam_mpc_gen.c and solved by the dense
 * interior-point method below. No dynamic memory: everything lives in pam_mpc_mem. */
#include <math.h>
#include <string.h>
#ifdef PAM_MPC_TRACE
#include <stdio.h>
#endif
#include "pam_mpc.h"

#define NV PAM_MPC_NV
#define NC PAM_MPC_NC
#define N PAM_MPC_N
#define BIG 1e20

#define NSUM PAM_MPC_NSUM
/* (i, j), i >= j, of the packed lower triangle (columns one after the other) */
#define HIDX(i, j) ((j) * NV - (j) * ((j) - 1) / 2 + (i) - (j))
#include "pam_mpc_data.h"
static const double D_NOM[PAM_MPC_ND] = PAM_MPC_D_INIT;
static const double PI = 3.14159265358979323846;
static const double ZERO[4 * N] = {0.0};  /* u_bar = NULL: all valves holding */
static const double HOLD[6] = {0.0, 1.0, 0.0, 0.0, 1.0, 0.0};

long pam_mpc_mem_size(void) { return (long)sizeof(pam_mpc_mem); }

static void weights_of(const double codes[2], double w[6]) {
  int v;
  for (v = 0; v < 2; ++v) {
    double c = codes[v];
    w[3 * v] = c * (c + 1) / 2;
    w[3 * v + 1] = 1 - c * c;
    w[3 * v + 2] = c * (c - 1) / 2;
  }
}

void pam_mpc_init(pam_mpc_mem* mem) {
  memset(mem, 0, sizeof *mem);
  weights_of(mem->codes, mem->w_prev);
  memcpy(mem->d, D_NOM, sizeof mem->d);
  mem->delay_s = PAM_MPC_DELAY_S;
}

int pam_mpc_set_delay(pam_mpc_mem* m, double delay_s) {
  if (!(delay_s >= 0 && delay_s <= PAM_MPC_DELAY_MAX_S)) return 1;
  m->delay_s = delay_s;
  return 0;
}

/* Cholesky of the n x n column-major k in place (lower); 0 on success */
static int chol(double* k, int n) {
  int i, j, l;
  for (j = 0; j < n; ++j) {
    double d = k[j + n * j];
    for (l = 0; l < j; ++l) d -= k[j + n * l] * k[j + n * l];
    if (!(d > 0)) return 1;
    d = sqrt(d);
    k[j + n * j] = d;
    for (i = j + 1; i < n; ++i) {
      double v = k[i + n * j];
      for (l = 0; l < j; ++l) v -= k[i + n * l] * k[j + n * l];
      k[i + n * j] = v / d;
    }
  }
  return 0;
}

static void chol_solve(const double* k, int n, double* b) {
  int i, l;
  for (i = 0; i < n; ++i) {
    double v = b[i];
    for (l = 0; l < i; ++l) v -= k[i + n * l] * b[l];
    b[i] = v / k[i + n * i];
  }
  for (i = n - 1; i >= 0; --i) {
    double v = b[i];
    for (l = i + 1; l < n; ++l) v -= k[l + n * i] * b[l];
    b[i] = v / k[i + n * i];
  }
}

/* The QP's general rows (mpc/rti.py's "a", never stored dense): row r < NSUM is
 * fill + exhaust of block r / 2, valve r % 2 (variables 2r, 2r + 1); row NSUM + q is row
 * STATE_ROW[q / N] of G_(q % N), its first NCOL[q % N] columns kept in gs. */
static const double* g_row(const pam_mpc_mem* m, int r, int* n) {
  int q = r - NSUM, k = q % N;
  *n = NCOL[k];
  return m->gs + GOFF[k] + q / N;  /* stride 3 */
}

static double row_dot(const pam_mpc_mem* m, int r, const double* x) {
  const double* c;
  double v = 0;
  int j, n;
  if (r < NSUM) return x[2 * r] + x[2 * r + 1];
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) v += c[3 * j] * x[j];
  return v;
}

static void row_axpy(const pam_mpc_mem* m, int r, double t, double* y) {
  const double* c;
  int j, n;
  if (r < NSUM) {
    y[2 * r] += t;
    y[2 * r + 1] += t;
    return;
  }
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) y[j] += t * c[3 * j];
}

/* k += t c c' (lower triangle only) */
static void row_outer(pam_mpc_mem* m, int r, double t) {
  const double* c;
  int i, j, n;
  if (r < NSUM) {
    m->k[2 * r + NV * 2 * r] += t;
    m->k[2 * r + 1 + NV * 2 * r] += t;
    m->k[2 * r + 1 + NV * (2 * r + 1)] += t;
    return;
  }
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) {
    double tj = t * c[3 * j];
    if (tj == 0.0) continue;
    for (i = j; i < n; ++i) m->k[i + NV * j] += tj * c[3 * i];
  }
}

static double row_max(const pam_mpc_mem* m, int r) {
  const double* c;
  double v = 1.0;
  int j, n;
  if (r < NSUM) return 1.0;
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) if (fabs(c[3 * j]) > v) v = fabs(c[3 * j]);
  return v;
}

/* value of constraint i at x: sign * (row or variable) */
static double con_value(const pam_mpc_mem* m, int i, const double* x) {
  int r = m->con_row[i];
  if (r < 0) return m->con_scale[i] * x[-1 - r];
  return m->con_scale[i] * row_dot(m, r, x);
}

/* the step (dx, ds, dz) for the complementarity right-hand side rc (in ds on entry) */
static void ip_direction(pam_mpc_mem* m, int nc, double* dx, double* ds, double* dz) {
  int i, j;
  for (j = 0; j < NV; ++j) m->rhs[j] = m->fixed[j] ? 0.0 : -m->rd[j];
  for (i = 0; i < nc; ++i) {  /* rhs += C' S^-1 (rc - Z rp) */
    double t = (ds[i] - m->z[i] * m->rp[i]) / m->s[i] * m->con_scale[i];
    int r = m->con_row[i];
    if (r < 0) { m->rhs[-1 - r] += t; continue; }
    row_axpy(m, r, t, m->rhs);
  }
  for (j = 0; j < NV; ++j) if (m->fixed[j]) m->rhs[j] = 0.0;
  memcpy(dx, m->rhs, sizeof(double) * NV);
  chol_solve(m->k, NV, dx);
  for (i = 0; i < nc; ++i) {
    double rc = ds[i];
    ds[i] = con_value(m, i, dx) + m->rp[i];
    dz[i] = (rc - m->z[i] * ds[i]) / m->s[i];
  }
}

static double max_step(int nc, const double* v, const double* dv) {
  double a = 1.0;
  int i;
  for (i = 0; i < nc; ++i) if (dv[i] < 0 && -v[i] / dv[i] < a) a = -v[i] / dv[i];
  return a;
}

/* k = h + C' (Z/S) C + shift I, fixed variables eliminated (lower triangle) */
static int build_k(pam_mpc_mem* m, int nc, double shift) {
  int i, j, l;
  for (j = 0; j < NV; ++j)  /* the lower triangle: all that chol reads */
    for (i = j; i < NV; ++i) m->k[i + NV * j] = m->h[HIDX(i, j)];
  for (j = 0; j < NV; ++j) m->k[j * (NV + 1)] += shift;
  for (i = 0; i < nc; ++i) {
    int r = m->con_row[i];
    double t = m->z[i] / m->s[i] * m->con_scale[i] * m->con_scale[i];
    if (r < 0) { m->k[(-1 - r) * (NV + 1)] += t; continue; }
    row_outer(m, r, t);
  }
  for (j = 0; j < NV; ++j) {
    if (!m->fixed[j]) continue;
    for (l = 0; l < NV; ++l) m->k[j + NV * l] = m->k[l + NV * j] = 0.0;
    m->k[j * (NV + 1)] = 1.0;
  }
  return 0;
}

/* min 1/2 du'h du + g'du, lbx <= du <= ubx, the fill + exhaust rows and the first nxrow
 * state-bound sides of xrow; primal-dual interior point (Mehrotra). 0 on success, du in
 * m->du. */
static int qp_solve(pam_mpc_mem* m, int nxrow) {
  int i, j, l, it, nc = 0, stalled;
  double gmax = 0;
  for (j = 0; j < NV; ++j) {
    m->fixed[j] = m->ubx[j] - m->lbx[j] < 1e-12;
    m->du[j] = m->fixed[j] ? m->lbx[j] : 0.0;
    if (!(fabs(m->g[j]) <= gmax)) gmax = fabs(m->g[j]);
    if (m->fixed[j]) continue;
    if (m->lbx[j] > -BIG) { m->con_row[nc] = -1 - j; m->con_scale[nc] = 1; m->bnd[nc++] = m->lbx[j]; }
    if (m->ubx[j] < BIG) { m->con_row[nc] = -1 - j; m->con_scale[nc] = -1; m->bnd[nc++] = -m->ubx[j]; }
  }
  if (!isfinite(gmax)) return 2;
  for (i = 0; i < NSUM; ++i) {  /* fill + exhaust <= ub_sum */
    m->con_row[nc] = i; m->con_scale[nc] = -1; m->bnd[nc++] = -m->ub_sum[i];
  }
  for (i = 0; i < nxrow; ++i) {  /* the state-bound sides taken in, scaled to a largest
                                    coefficient of 1 (pressure rows: Pa) */
    int r = m->xrow[i] / 2, q = r - NSUM;
    double sc = row_max(m, r);
    m->con_row[nc] = r;
    if (m->xrow[i] % 2 == 0) { m->con_scale[nc] = 1 / sc; m->bnd[nc++] = m->lbs[q] / sc; }
    else { m->con_scale[nc] = -1 / sc; m->bnd[nc++] = -m->ubs[q] / sc; }
  }
  for (i = 0; i < nc; ++i) {
    double r = con_value(m, i, m->du) - m->bnd[i];
    m->s[i] = r > 0.1 ? r : 0.1;
    m->z[i] = 1.0;
  }
  double mu_prev = BIG;
  for (it = 0; it < PAM_MPC_QP_MAX_ITER; ++it) {
    double mu = 0, res_d = 0, res_p = 0, a_aff, mu_aff = 0, sigma, alpha;
    /* residuals: rd = h du + g - C'z, rp = C du - b - s */
    for (j = 0; j < NV; ++j) {
      double v = m->g[j];
      for (l = 0; l < NV; ++l) v += m->h[l >= j ? HIDX(l, j) : HIDX(j, l)] * m->du[l];
      m->rd[j] = v;
    }
    for (i = 0; i < nc; ++i) {
      int r = m->con_row[i];
      double t = m->con_scale[i] * m->z[i];
      m->rp[i] = con_value(m, i, m->du) - m->bnd[i] - m->s[i];
      if (fabs(m->rp[i]) > res_p) res_p = fabs(m->rp[i]);
      mu += m->s[i] * m->z[i];
      if (r < 0) { m->rd[-1 - r] -= t; continue; }
      row_axpy(m, r, -t, m->rd);
    }
    for (j = 0; j < NV; ++j) if (!m->fixed[j] && fabs(m->rd[j]) > res_d) res_d = fabs(m->rd[j]);
    mu = nc > 0 ? mu / nc : 0.0;
    m->qp_iterations = it;
#ifdef PAM_MPC_TRACE
    fprintf(stderr, "it %d nc %d res_d %.3e res_p %.3e mu %.3e\n", it, nc, res_d, res_p, mu);
#endif
    if (!(res_d <= 1e-10 * (1.0 + gmax)) || !(res_p <= 1e-10) || !(mu <= 1e-14)) {
      if (!isfinite(res_d + res_p + mu)) return 2;
    } else {
      return 0;
    }
    build_k(m, nc, 0.0);
    if (chol(m->k, NV)) {
      /* rounding in the large z/s terms near the end (cancellation in the rows' outer
       * products): shift the diagonal by a little of its largest entry and retry; if that
       * fails too, accept an iterate that is already accurate to 1e-8 */
      double dmax = 0, shift;
      int tries;
      build_k(m, nc, 0.0);
      for (j = 0; j < NV; ++j) if (m->k[j * (NV + 1)] > dmax) dmax = m->k[j * (NV + 1)];
      for (tries = 0, shift = 1e-14 * dmax; tries < 3; ++tries, shift *= 1e3)
        if (!build_k(m, nc, shift) && !chol(m->k, NV)) break;
      if (tries == 3)
        return res_d <= 1e-8 * (1.0 + gmax) && res_p <= 1e-8 && mu <= 1e-10 ? 0 : 3;
    }
    /* predictor */
    for (i = 0; i < nc; ++i) m->dsa[i] = -m->s[i] * m->z[i];
    ip_direction(m, nc, m->dxa, m->dsa, m->dza);
    a_aff = max_step(nc, m->s, m->dsa);
    {
      double az = max_step(nc, m->z, m->dza);
      if (az < a_aff) a_aff = az;
    }
    for (i = 0; i < nc; ++i) mu_aff += (m->s[i] + a_aff * m->dsa[i]) * (m->z[i] + a_aff * m->dza[i]);
    mu_aff /= nc > 0 ? nc : 1;
    sigma = mu > 0 ? pow(mu_aff / mu, 3) : 0.0;
    /* Mehrotra's corrector can cycle on degenerate QPs (seen: mu alternating near 1e-3
     * with converged residuals); after a step that did not halve mu, take the first-order
     * centred step instead (sigma >= 0.3), which makes steady progress */
    stalled = mu > 0.5 * mu_prev;
    mu_prev = mu;
    if (stalled && sigma < 0.3) sigma = 0.3;
    /* corrector */
    for (i = 0; i < nc; ++i)
      m->ds[i] = -m->s[i] * m->z[i] - (stalled ? 0.0 : m->dsa[i] * m->dza[i]) + sigma * mu;
    ip_direction(m, nc, m->dx, m->ds, m->dz);
    alpha = max_step(nc, m->s, m->ds);
    {
      double az = max_step(nc, m->z, m->dz);
      if (az < alpha) alpha = az;
    }
    alpha = alpha < 1.0 ? 0.995 * alpha : 1.0;
    for (j = 0; j < NV; ++j) m->du[j] += alpha * m->dx[j];
    for (i = 0; i < nc; ++i) {
      m->s[i] += alpha * m->ds[i];
      m->z[i] += alpha * m->dz[i];
    }
  }
  return 1;
}

/* h += s c c' over the first n variables (lower triangle), g += s r c */
static void add_residual(pam_mpc_mem* m, const double* c, int n, double r, double s) {
  int i, j;
  for (j = 0; j < n; ++j) {
    double sj = s * c[j];
    m->g[j] += sj * r;
    if (sj == 0.0) continue;
    for (i = j; i < n; ++i) m->h[HIDX(i, j)] += sj * c[i];
  }
}

/* the Gauss-Newton terms of residuals r[nr] with Jacobian dr (nr x 4) at x_k: J = dr G */
static void add_residuals(pam_mpc_mem* m, const double* r, const double* dr, int nr, int n) {
  double c[NV];
  int q, i, j;
  for (q = 0; q < nr; ++q) {
    for (j = 0; j < n; ++j) {
      double v = 0;
      for (i = 0; i < 4; ++i) v += dr[q + nr * i] * m->gk[i + 4 * j];
      c[j] = v;
    }
    add_residual(m, c, n, r[q], 2.0);
  }
}

static int call(int (*f)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int),
                pam_mpc_mem* m, const double* a0, const double* a1, const double* a2,
                const double* a3, double* r0, double* r1, double* r2, double* r3) {
  m->arg[0] = a0; m->arg[1] = a1; m->arg[2] = a2; m->arg[3] = a3;
  m->res[0] = r0; m->res[1] = r1; m->res[2] = r2; m->res[3] = r3;
  return f(m->arg, m->res, m->iw, m->w, 0);
}

/* One interval of the condensing: the cost terms at x_k (G_(k-1) in gk), then x_(k+1)
 * and G_k = A_k G_(k-1) + B_k E_k in gk, its state rows into gs. Returns 0 on success. */
static int condense_interval(pam_mpc_mem* m, int k, double* x, const double* uk,
                             const double* ref) {
  double r[PAM_MPC_NR], dr[4 * PAM_MPC_NR], dax[4], dau[4], xn[4], a[16], b[16], col[4];
  int n = k > 0 ? NCOL[k - 1] : 0, o = OWNER[k], i, j, l;
  if (call(pam_mpc_terms, m, x, uk, ref, m->d, r, dr, dax, dau)) return 1;
  add_residuals(m, r, dr, PAM_MPC_NR, n);
  for (j = 0; j < n; ++j)
    for (i = 0; i < 4; ++i) m->g[j] += dax[i] * m->gk[i + 4 * j];
  for (i = 0; i < 4; ++i) m->g[4 * o + i] += dau[i];
  if (call(pam_mpc_stage, m, x, uk, m->d, 0, xn, a, b, 0)) return 1;
  for (j = 0; j < n; ++j) {
    for (i = 0; i < 4; ++i) {
      double v = 0;
      for (l = 0; l < 4; ++l) v += a[i + 4 * l] * m->gk[l + 4 * j];
      col[i] = v;
    }
    memcpy(m->gk + 4 * j, col, sizeof col);
  }
  for (j = 0; j < 4; ++j)
    for (i = 0; i < 4; ++i) m->gk[i + 4 * (4 * o + j)] += b[i + 4 * j];
  for (j = 0; j < NCOL[k]; ++j)
    for (i = 0; i < 3; ++i) m->gs[GOFF[k] + i + 3 * j] = m->gk[STATE_ROW[i] + 4 * j];
  for (i = 0; i < 4; ++i) {
    if (!isfinite(xn[i])) return 1;
    x[i] = m->x_bar[4 * k + i] = xn[i];
  }
  return 0;
}

/* the bounds of the QP: inputs in [0, 1] and fill + exhaust <= 1 for every interval of a
 * block, the state bounds along x_bar (a bound violated there relaxed to it) */
static void qp_bounds(pam_mpc_mem* m, const double* u_bar) {
  int k, i;
  for (i = 0; i < NV; ++i) { m->lbx[i] = -INFINITY; m->ubx[i] = INFINITY; }
  for (i = 0; i < NSUM; ++i) m->ub_sum[i] = INFINITY;
  for (k = 0; k < N; ++k) {
    const double* u = u_bar + 4 * k;
    int o = OWNER[k];
    for (i = 0; i < 4; ++i) {
      if (-u[i] > m->lbx[4 * o + i]) m->lbx[4 * o + i] = -u[i];
      if (1 - u[i] < m->ubx[4 * o + i]) m->ubx[4 * o + i] = 1 - u[i];
    }
    for (i = 0; i < 2; ++i) {
      double v = 1 - u[2 * i] - u[2 * i + 1];
      if (v < m->ub_sum[2 * o + i]) m->ub_sum[2 * o + i] = v;
    }
    for (i = 0; i < 3; ++i) {
      double lo = X_LO[i] - m->x_bar[4 * k + STATE_ROW[i]];
      double hi = X_HI[i] - m->x_bar[4 * k + STATE_ROW[i]];
      m->lbs[i * N + k] = lo < 0 ? lo : 0;
      m->ubs[i * N + k] = hi > 0 ? hi : 0;
    }
  }
  for (i = 0; i < NSUM; ++i) if (m->ub_sum[i] < 0) m->ub_sum[i] = 0;
}

int pam_mpc_qp_data(pam_mpc_mem* m, const double x0[4], double reference_deg,
                    const double w_prev[6], const double* u_bar) {
  double x[4], r[PAM_MPC_NRT], dr[4 * PAM_MPC_NRT], gsw[NV];
  int k, i, j;
  if (!u_bar) u_bar = ZERO;
  memset(m->h, 0, sizeof m->h);
  memset(m->g, 0, sizeof m->g);
  memset(m->gk, 0, sizeof m->gk);
  memcpy(x, x0, sizeof x);
  for (k = 0; k < N; ++k)
    if (condense_interval(m, k, x, u_bar + 4 * k, &reference_deg)) return 4;
  if (call(pam_mpc_terminal, m, x, &reference_deg, 0, 0, r, dr, 0, 0)) return 4;
  add_residuals(m, r, dr, PAM_MPC_NRT, NCOL[N - 1]);
  if (call(pam_mpc_sw_grad, m, u_bar, w_prev, 0, 0, gsw, 0, 0, 0)) return 4;
  for (j = 0; j < NV; ++j) {
    m->g[j] += gsw[j];
    for (i = j; i < NV; ++i) {
      m->h[HIDX(i, j)] += H_SW[i + NV * j];
    }
  }
  qp_bounds(m, u_bar);
  return 0;
}

void pam_mpc_qp_dense(const pam_mpc_mem* m, double* h, double* g, double* a, double* lba,
                      double* uba, double* lbx, double* ubx) {
  double e[NV];
  int r, j;
  for (j = 0; j < NV; ++j)
    for (r = j; r < NV; ++r) h[r + NV * j] = h[j + NV * r] = m->h[HIDX(r, j)];
  memcpy(g, m->g, sizeof m->g);
  memcpy(lbx, m->lbx, sizeof m->lbx);
  memcpy(ubx, m->ubx, sizeof m->ubx);
  for (r = 0; r < NC; ++r) {
    for (j = 0; j < NV; ++j) {
      memset(e, 0, sizeof e);
      e[j] = 1.0;
      a[r + NC * j] = row_dot(m, r, e);
    }
    lba[r] = r < NSUM ? -INFINITY : m->lbs[r - NSUM];
    uba[r] = r < NSUM ? m->ub_sum[r] : m->ubs[r - NSUM];
  }
}

/* the state-bound sides the solution du violates, taken into xrow; -1 when full */
static int add_violated(pam_mpc_mem* m) {
  int r, added = 0;
  for (r = NSUM; r < NC; ++r) {
    double v = row_dot(m, r, m->du), tol = 1e-9 * row_max(m, r);
    int side = v < m->lbs[r - NSUM] - tol ? 0 : (v > m->ubs[r - NSUM] + tol ? 1 : -1), i;
    if (side < 0) continue;
    for (i = 0; i < m->n_xrow; ++i) if (m->xrow[i] == 2 * r + side) break;
    if (i < m->n_xrow) continue;  /* taken in already: the solver's tolerance */
    if (m->n_xrow == PAM_MPC_NXROW) return -1;
    m->xrow[m->n_xrow++] = 2 * r + side;
    added++;
  }
  return added;
}

int pam_mpc_rti(pam_mpc_mem* m, const double x[4], double reference_deg,
                const double w_prev[6], const double* u_bar, double* u_new) {
  int k, i, rc, pass, its = 0;
  if (!u_bar) u_bar = ZERO;
  if (pam_mpc_qp_data(m, x, reference_deg, w_prev, u_bar)) return 4;
  /* the state-bound rows only where the solution without them violates one: a solution
   * of the smaller QP feasible for the whole one is its optimum (convex) */
  m->n_xrow = 0;
  for (pass = 0;; ++pass) {
    rc = qp_solve(m, m->n_xrow);
    its += m->qp_iterations;
    if (rc) break;
    rc = add_violated(m);
    if (rc == 0) break;
    if (rc < 0 || pass == 4) { rc = 7; break; }
    if (pass == 0) m->n_full_qp++;
  }
  m->qp_iterations = its;
  if (rc) return rc;
  for (k = 0; k < N; ++k)
    for (i = 0; i < 4; ++i) {
      double v = u_bar[4 * k + i] + m->du[4 * OWNER[k] + i];
      if (!isfinite(v)) return 6;
      u_new[4 * k + i] = v < 0 ? 0 : (v > 1 ? 1 : v);
    }
  return 0;
}

/* the first interval's mode weights of a relaxed solution, clipped to [0, 1] */
static void first_weights(const double* u, double w[6]) {
  int v;
  for (v = 0; v < 2; ++v) {
    double f = u[2 * v], e = u[2 * v + 1], h = 1 - f - e;
    w[3 * v] = f;
    w[3 * v + 1] = h < 0 ? 0 : (h > 1 ? 1 : h);
    w[3 * v + 2] = e;
  }
}

static int in_deadband(pam_mpc_mem* m, const double x[4], double ref) {
  double band = PAM_MPC_DEADBAND_DEG;
  int inside;
  if (m->holding && m->held_for == ref && PAM_MPC_DEADBAND_EXIT_DEG > band)
    band = PAM_MPC_DEADBAND_EXIT_DEG;
  inside = PAM_MPC_DEADBAND_DEG > 0 && fabs(x[0] * 180.0 / PI - ref) < band &&
           fabs(x[1] * 180.0 / PI) < PAM_MPC_DEADBAND_SPEED_DEG_S;
  m->holding = inside;
  m->held_for = ref;
  return inside;
}

static int advance(pam_mpc_mem* m, const double x[4], const double w[6], const double* d,
                   double h, double xn[4]) {
  m->arg[0] = x; m->arg[1] = w; m->arg[2] = d; m->arg[3] = &h;
  m->res[0] = xn;
  return pam_mpc_advance(m->arg, m->res, m->iw, m->w, 0);
}

/* Whether holding both valves from x keeps the predicted angle within the hold band of
 * ref over the horizon (Controller.hold_predicted): PAM_MPC_HOLD_BAND_DEG, or the exit
 * band while already holding for the same target. */
static int hold_predicted(pam_mpc_mem* m, const double x[4], double ref) {
  double band = PAM_MPC_HOLD_BAND_DEG, xs[4], xn[4];
  int inside = PAM_MPC_HOLD_BAND_DEG > 0, k;
  if (m->holding && m->held_for == ref && PAM_MPC_DEADBAND_EXIT_DEG > band)
    band = PAM_MPC_DEADBAND_EXIT_DEG;
  memcpy(xs, x, sizeof xs);
  for (k = 0; inside && k <= N; ++k) {
    double th = xs[0] * (180.0 / PI);
    if (!isfinite(th) || !(fabs(th - ref) < band)) inside = 0;
    if (inside && k < N) {
      if (advance(m, xs, HOLD, m->d, PAM_MPC_DT, xn)) inside = 0;
      memcpy(xs, xn, sizeof xs);
    }
  }
  m->holding = inside;
  m->held_for = ref;
  return inside;
}

int pam_mpc_segments(const pam_mpc_mem* m, double t0, double t1, double w[][6], double* h) {
  double cur[2] = {0.0, 0.0}, te = t1 - t0, start = 0.0;
  int n = 0;
  long j = m->n_sent - PAM_MPC_LINE;
  if (te <= 1e-12) return 0;
  for (j = j < 0 ? 0 : j; j < m->n_sent; ++j) {
    double ta = j * PAM_MPC_DT + m->delay_s;
    const signed char* c = m->line + 2 * (j % PAM_MPC_LINE);
    if (ta <= t0 + 1e-12) {
      cur[0] = c[0];
      cur[1] = c[1];
    } else if (ta < t1 - 1e-12) {
      if (ta - t0 - start > 1e-12 && n < PAM_MPC_MAXSEG) {
        weights_of(cur, w[n]);
        h[n++] = ta - t0 - start;
      }
      start = ta - t0;
      cur[0] = c[0];
      cur[1] = c[1];
    }
  }
  if (te - start > 1e-12 && n < PAM_MPC_MAXSEG) {
    weights_of(cur, w[n]);
    h[n++] = te - start;
  }
  return n;
}

/* The state when this sample's command starts acting (Controller.predict_arrival): x
 * propagated over the valve delay through the commands in flight; x if not finite. */
static void predict_arrival(pam_mpc_mem* m, const double x[4], double xa[4]) {
  double seg_w[PAM_MPC_MAXSEG][6], seg_h[PAM_MPC_MAXSEG], xn[4], t_k = m->n_sent * PAM_MPC_DT;
  int ns, s, i, ok = 1;
  memcpy(xa, x, sizeof(double) * 4);
  if (!(m->delay_s > 0)) return;
  ns = pam_mpc_segments(m, t_k, t_k + m->delay_s, seg_w, seg_h);
  for (s = 0; s < ns && ok; ++s) {
    ok = !advance(m, xa, seg_w[s], m->d, seg_h[s], xn);
    memcpy(xa, xn, sizeof xn);
  }
  for (i = 0; i < 4; ++i) ok = ok && isfinite(xa[i]);
  if (!ok) memcpy(xa, x, sizeof(double) * 4);
}

static void shift_warm(pam_mpc_mem* m) {
  memmove(m->u_warm, m->u_sol + 4, sizeof(double) * 4 * (N - 1));
  memcpy(m->u_warm + 4 * (N - 1), m->u_sol + 4 * (N - 1), sizeof(double) * 4);
  m->has_warm = 1;
}

/* fill and exhaust of a valve at once: the common part moved to hold (cancel_opposed) */
static void cancel_opposed(double w[6]) {
  int v;
  for (v = 0; v < 6; v += 3) {
    double c = w[v] < w[v + 2] ? w[v] : w[v + 2];
    w[v] -= c;
    w[v + 2] -= c;
    w[v + 1] += 2 * c;
  }
}

/* record the command sent at this sample (the valve line of the delay) */
static void send(pam_mpc_mem* m, const double u[2]) {
  m->codes[0] = u[0];
  m->codes[1] = u[1];
  weights_of(m->codes, m->w_prev);
  m->line[2 * (m->n_sent % PAM_MPC_LINE)] = (signed char)u[0];
  m->line[2 * (m->n_sent % PAM_MPC_LINE) + 1] = (signed char)u[1];
  m->n_sent++;
  m->n_steps++;
}

void pam_mpc_sent(pam_mpc_mem* m, const double u[2]) { send(m, u); }

void pam_mpc_filter_state(const pam_mpc_mem* m, double z[7], double p[49]) {
  memcpy(z, m->ekf_z, sizeof m->ekf_z);
  memcpy(p, m->ekf_p, sizeof m->ekf_p);
}

void pam_mpc_set_disturbance(pam_mpc_mem* m, const double* d) {
  memcpy(m->d, d ? d : D_NOM, sizeof m->d);
}

int pam_mpc_control_d(pam_mpc_mem* m, const double x_est[4], const double* d,
                      double reference_deg, double u[2]) {
  static const double CODES[3] = {1.0, 0.0, -1.0};
  int rc, status = PAM_MPC_OK, v, predictive = PAM_MPC_PREDICTIVE_HOLD && d != 0;
  double w[6], x[4];
  u[0] = u[1] = 0.0;
  pam_mpc_set_disturbance(m, d);
  predict_arrival(m, x_est, x);
  if (predictive && hold_predicted(m, x, reference_deg)) {
    m->has_warm = 0;   /* the plan is to hold: no QP needed */
    memset(m->sur, 0, sizeof m->sur);
    m->n_deadband_holds++;
    send(m, u);
    return PAM_MPC_DEADBAND;
  }
  rc = pam_mpc_rti(m, x, reference_deg, m->w_prev, m->has_warm ? m->u_warm : 0, m->u_sol);
  if (rc && m->has_warm) {
    rc = pam_mpc_rti(m, x, reference_deg, m->w_prev, 0, m->u_sol);
    if (!rc) {
      m->n_cold_retries++;
      status = PAM_MPC_RETRIED;
    }
  }
  if (rc) {
    m->n_fallbacks++;
    m->has_warm = 0;
    memset(m->sur, 0, sizeof m->sur);
    status = PAM_MPC_FALLBACK;
  } else if (!predictive && in_deadband(m, x, reference_deg)) {
    shift_warm(m);
    memset(m->sur, 0, sizeof m->sur);
    m->n_deadband_holds++;
    status = PAM_MPC_DEADBAND;
  } else {
    first_weights(m->u_sol, w);
    if (predictive && PAM_MPC_CANCEL_OPPOSED) cancel_opposed(w);
    for (v = 0; v < 2; ++v) {  /* sum-up rounding: acc += a dt, m = argmax, acc_m -= dt */
      double* acc = m->sur + 3 * v;
      int i, best = 0;
      for (i = 0; i < 3; ++i) acc[i] += w[3 * v + i] * PAM_MPC_DT;
      for (i = 1; i < 3; ++i) if (acc[i] > acc[best]) best = i;
      acc[best] -= PAM_MPC_DT;
      u[v] = CODES[best];
    }
    shift_warm(m);
  }
  send(m, u);
  return status;
}

int pam_mpc_control(pam_mpc_mem* m, const double x[4], double reference_deg, double u[2]) {
  return pam_mpc_control_d(m, x, 0, reference_deg, u);
}

int pam_mpc_step(pam_mpc_mem* m, const double y[3], double reference_deg, double u[2]) {
  if (!isfinite(y[0]) || !isfinite(y[1]) || !isfinite(y[2]) || !isfinite(reference_deg)) {
    u[0] = u[1] = 0.0;
#if PAM_MPC_EKF
    if (m->has_est) pam_mpc_ekf_update(m, 0);   /* the prior: no readings to correct it */
#endif
    send(m, u);
    m->n_fallbacks++;
    return PAM_MPC_BAD_INPUT;
  }
#if PAM_MPC_EKF
  pam_mpc_ekf_update(m, y);
  memcpy(m->x_est, m->ekf_z, sizeof m->x_est);
  return pam_mpc_control_d(m, m->x_est, m->ekf_z + 4, reference_deg, u);
#else
  {
    double x_first[4], x_hat[4];
    m->arg[0] = y;
    m->arg[1] = m->x_est;
    m->arg[2] = m->codes;
    m->res[0] = x_first;
    m->res[1] = x_hat;
    if (pam_mpc_estimate(m->arg, m->res, m->iw, m->w, 0)) return PAM_MPC_BAD_INPUT;
    memcpy(m->x_est, m->has_est ? x_hat : x_first, sizeof m->x_est);
    m->has_est = 1;
    return pam_mpc_control_d(m, m->x_est, 0, reference_deg, u);
  }
#endif
}
'''

EXAMPLE = r'''/* example_mpc: the exported controller in closed loop on the exported plant.
 *
 * Plant: pam_step of pam_model.c (RK4, dt = 0.1 ms, the model with its smooth-free force
 * limit, the same parameters as the controller), readings by pam_outputs plus Gaussian
 * noise from the fixed-seed PRNG below (0.05 deg, 1 kPa by default, like `pam mpc`).
 * Reference: -10, -25, -5 deg, 2 s each; the controller runs every PAM_MPC_DT s.
 *
 *   example_mpc [--noise-deg S] [--noise-kpa S] [--seed N] [--trace FILE.csv]
 *               [--plant NAME=VALUE ...] [--delay S]
 *
 * --plant sets a parameter of the plant only (names and units: pam_model.h), to try the
 * controller on a plant unlike its model, e.g. --plant load_torque_nm=0.5
 * --plant C_m3_per_s_pa=3e-8 --plant valve_delay_s=0.01 (the plant's valves act
 * valve_delay_s after each command, to the plant's 0.1 ms step); --delay the valve delay
 * the controller is told (pam_mpc_set_delay; default the exported set's).
 *
 * Prints per reference step: target_deg=... steady_error_deg=... switches=...
 * (steady error: |mean(theta) - target| over the step's last quarter, noise-free angle;
 * switches: valve code changes of both valves within the step), then
 * switches_valve1=... switches_valve2=... fallbacks=... deadband_holds=...
 * then the wall-clock step times, and last: median_step_us=... max_step_us=... ram_bytes=...
 * (the step's thread CPU time, CLOCK_THREAD_CPUTIME_ID: time the OS gives other processes
 * is not counted; ram_bytes = sizeof(pam_mpc_mem), all the controller's static memory;
 * the stack comes on top).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "pam_mpc.h"
#include "pam_model.h"

#define N_TARGETS 3
#define DWELL_S 2.0
#define PLANT_DT 1e-4

static uint64_t rng_state;
static double rng_uniform(void) { /* xorshift64*, 53-bit uniform in (0, 1) */
  rng_state ^= rng_state >> 12;
  rng_state ^= rng_state << 25;
  rng_state ^= rng_state >> 27;
  return ((rng_state * 2685821657736338717ULL >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}
static double rng_normal(void) { /* Box-Muller */
  double a = rng_uniform(), b = rng_uniform();
  return sqrt(-2.0 * log(a)) * cos(2.0 * 3.14159265358979323846 * b);
}
static double now_s(clockid_t clock) {
  struct timespec ts;
  clock_gettime(clock, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
static int cmp(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

static pam_mpc_mem mem;  /* static: the controller's whole memory */

int main(int argc, char** argv) {
  const double targets[N_TARGETS] = {-10.0, -25.0, -5.0};
  double noise_deg = 0.05, noise_kpa = 1.0;
  const char* trace = NULL;
  double x[PAM_NX] = PAM_X0_INIT, xn[PAM_NX], p[PAM_NP] = PAM_PARAMS_INIT, out[7];
  double u[2], y[3], dt_plant = PLANT_DT;
  const int per_step = (int)lround(DWELL_S / PAM_MPC_DT), n_sub = (int)lround(PAM_MPC_DT / PLANT_DT);
  int n_samples = N_TARGETS * per_step, k, j, i, sw1 = 0, sw2 = 0;
  double *times, *wall, *theta, *c1, *c2;
  const casadi_real* arg[8];
  casadi_real* res[4];
  static casadi_int iw[64];
  static casadi_real w[4096];
  FILE* ft = NULL;
  casadi_int n_arg, n_res, n_iw, n_w;
  static const char* const names[PAM_NP] = PAM_PARAM_NAMES;
  double delay = 0.0, ua[2], ctrl_delay = -1.0;
  int q_delay = -1;
  rng_state = 0x9E3779B97F4A7C15ULL;
  for (i = 1; i < argc; ++i) {
    if (!strcmp(argv[i], "--noise-deg") && i + 1 < argc) noise_deg = atof(argv[++i]);
    else if (!strcmp(argv[i], "--noise-kpa") && i + 1 < argc) noise_kpa = atof(argv[++i]);
    else if (!strcmp(argv[i], "--seed") && i + 1 < argc) rng_state += 0x2545F4914F6CDD1DULL * (uint64_t)atol(argv[++i]);
    else if (!strcmp(argv[i], "--trace") && i + 1 < argc) trace = argv[++i];
    else if (!strcmp(argv[i], "--delay") && i + 1 < argc) ctrl_delay = atof(argv[++i]);
    else if (!strcmp(argv[i], "--plant") && i + 1 < argc) {
      const char* arg_i = argv[++i];
      const char* eq = strchr(arg_i, '=');
      int q, found = -1;
      for (q = 0; eq && q < PAM_NP; ++q)
        if ((size_t)(eq - arg_i) == strlen(names[q]) && !strncmp(arg_i, names[q], eq - arg_i)) found = q;
      if (found < 0) { fprintf(stderr, "--plant %s: not NAME=VALUE of a parameter in pam_model.h\n", arg_i); return 2; }
      p[found] = atof(eq + 1);
    }
    else { fprintf(stderr, "usage: %s [--noise-deg S] [--noise-kpa S] [--seed N] [--trace FILE] [--plant NAME=VALUE] [--delay S]\n", argv[0]); return 2; }
  }
  for (i = 0; i < PAM_NP; ++i) if (!strcmp(names[i], "valve_delay_s")) q_delay = i;
  if (q_delay >= 0) delay = p[q_delay];
  pam_step_work(&n_arg, &n_res, &n_iw, &n_w);
  if (n_iw > 64 || n_w > 4096) { fprintf(stderr, "plant work too large\n"); return 1; }
  pam_outputs_work(&n_arg, &n_res, &n_iw, &n_w);
  if (n_iw > 64 || n_w > 4096) { fprintf(stderr, "plant work too large\n"); return 1; }
  times = malloc(sizeof(double) * n_samples);   /* the example's log, not the controller */
  wall = malloc(sizeof(double) * n_samples);
  theta = malloc(sizeof(double) * n_samples);
  c1 = malloc(sizeof(double) * n_samples);
  c2 = malloc(sizeof(double) * n_samples);
  if (trace && !(ft = fopen(trace, "w"))) { fprintf(stderr, "cannot write %s\n", trace); return 1; }
  if (ft) fprintf(ft, "t_s,valve1,valve2,theta_deg,p1_kpa,p2_kpa,status,step_us,qp_iter\n");
  pam_mpc_init(&mem);
  if (ctrl_delay >= 0 && pam_mpc_set_delay(&mem, ctrl_delay)) {
    fprintf(stderr, "--delay %g: outside [0, %g] s\n", ctrl_delay, PAM_MPC_DELAY_MAX_S);
    return 2;
  }
  for (k = 0; k < n_samples; ++k) {
    double t0, tw, ref = targets[k / per_step];
    int status;
    arg[0] = x; arg[1] = p; res[0] = out;
    pam_outputs(arg, res, iw, w, 0);
    y[0] = out[0] + noise_deg * rng_normal();
    y[1] = out[1] + noise_kpa * rng_normal();
    y[2] = out[2] + noise_kpa * rng_normal();
    t0 = now_s(CLOCK_THREAD_CPUTIME_ID);
    tw = now_s(CLOCK_MONOTONIC);
    status = pam_mpc_step(&mem, y, ref, u);
    wall[k] = 1e6 * (now_s(CLOCK_MONOTONIC) - tw);
    times[k] = 1e6 * (now_s(CLOCK_THREAD_CPUTIME_ID) - t0);
    theta[k] = out[0];
    c1[k] = u[0];
    c2[k] = u[1];
    if (ft) fprintf(ft, "%.4f,%d,%d,%.10f,%.10f,%.10f,%d,%.2f,%d\n", k * PAM_MPC_DT, (int)u[0],
                    (int)u[1], out[0], out[1], out[2], status, times[k], mem.qp_iterations);
    for (j = 0; j < n_sub; ++j) { /* the plant over one sample, the valves delay commands */
      long c = (long)floor((k * PAM_MPC_DT + (j + 0.5) * PLANT_DT - delay) / PAM_MPC_DT);
      ua[0] = c < 0 ? 0.0 : c1[c];
      ua[1] = c < 0 ? 0.0 : c2[c];
      arg[0] = x; arg[1] = ua; arg[2] = p; arg[3] = &dt_plant; res[0] = xn;
      if (pam_step(arg, res, iw, w, 0)) { fprintf(stderr, "pam_step failed\n"); return 1; }
      memcpy(x, xn, sizeof x);
    }
  }
  for (i = 0; i < N_TARGETS; ++i) {
    int a = i * per_step, b = a + per_step, tail = a + (3 * per_step + 3) / 4, sw = 0;
    double mean = 0;
    for (k = tail; k < b; ++k) mean += theta[k];
    mean /= (b - tail);
    for (k = (a > 0 ? a : 1); k < b; ++k) {
      sw += (c1[k] != c1[k - 1]) + (c2[k] != c2[k - 1]);
      sw1 += c1[k] != c1[k - 1];
      sw2 += c2[k] != c2[k - 1];
    }
    printf("target_deg=%.3f steady_error_deg=%.6f switches=%d\n", targets[i],
           fabs(mean - targets[i]), sw);
  }
  printf("switches_valve1=%d switches_valve2=%d fallbacks=%ld deadband_holds=%ld "
         "full_qps=%ld cold_retries=%ld\n", sw1, sw2, mem.n_fallbacks, mem.n_deadband_holds,
         mem.n_full_qp, mem.n_cold_retries);
  qsort(wall, n_samples, sizeof(double), cmp);
  printf("wall_clock: median_step_us=%.2f max_step_us=%.2f\n",
         0.5 * (wall[(n_samples - 1) / 2] + wall[n_samples / 2]), wall[n_samples - 1]);
  qsort(times, n_samples, sizeof(double), cmp);
  printf("median_step_us=%.2f max_step_us=%.2f ram_bytes=%ld\n",
         0.5 * (times[(n_samples - 1) / 2] + times[n_samples / 2]), times[n_samples - 1],
         pam_mpc_mem_size());
  if (ft) fclose(ft);
  free(times); free(wall); free(theta); free(c1); free(c2);
  return 0;
}
'''

MAKEFILE = """# Builds pam_mpc.o (the controller: pam_mpc.c, pam_mpc_ekf.c and pam_mpc_gen.c in one
# relocatable object, for a firmware build), libpam_mpc.so (the same, for tests and tools)
# and example_mpc (closed loop on the exported plant pam_model.c). Honours CC and CFLAGS:
#   make CC=arm-none-eabi-gcc CFLAGS="-O2 -mcpu=cortex-m7" pam_mpc.o
CC ?= cc
LD ?= ld
CFLAGS ?= -O2
ALL_CFLAGS = $(CFLAGS) -std=c99 -fPIC
CTRL = pam_mpc_step.o pam_mpc_ekf.o pam_mpc_gen.o

all: libpam_mpc.so example_mpc pam_mpc.o

pam_mpc_step.o: pam_mpc.c pam_mpc.h pam_mpc_data.h pam_mpc_gen.h
\t$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc.c

pam_mpc_ekf.o: pam_mpc_ekf.c pam_mpc.h pam_mpc_gen.h
\t$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc_ekf.c

pam_mpc_gen.o: pam_mpc_gen.c pam_mpc_gen.h
\t$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc_gen.c

pam_model.o: pam_model.c pam_model.h
\t$(CC) $(ALL_CFLAGS) -c -o $@ pam_model.c

pam_mpc.o: $(CTRL)
\t$(LD) -r -o $@ $(CTRL)

libpam_mpc.so: $(CTRL)
\t$(CC) $(ALL_CFLAGS) -shared -o $@ $(CTRL) -lm

example_mpc: example_mpc.c pam_mpc.h pam_model.h $(CTRL) pam_model.o
\t$(CC) $(ALL_CFLAGS) -D_POSIX_C_SOURCE=199309L -o $@ example_mpc.c $(CTRL) pam_model.o -lm

clean:
\trm -f libpam_mpc.so example_mpc *.o

.PHONY: all clean
"""

FILES = ("pam_mpc.h", "pam_mpc_data.h", "pam_mpc.c", "pam_mpc_ekf.c", f"{GEN}.h", f"{GEN}.c", "pam_model.h",
         "pam_model.c", "example_mpc.c", "Makefile")


ESTIMATORS = ("ekf", "none")


def export_mpc_c(out_dir, params, settings=None, rounding=None, force=False, estimator="ekf",
                 ekf_settings=None):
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
    (out / "pam_mpc.c").write_text(RUNTIME)
    (out / "pam_mpc_ekf.c").write_text(EKF_RUNTIME if ekf is not None else NO_EKF)
    outputs = build_model().outputs
    plant = [f for f in model_functions(params) if f.name() == "pam_step"] + [outputs]
    src, hdr = generate_c(plant, "pam_model")
    note = ("/* pam_model.h: the plant of example_mpc.c, pam_step (RK4) and pam_outputs(x, p) ->\n"
            " * [theta deg, p1 kPa, p2 kPa (sensor readings, gauge), force1, force2 N, k1, k2]\n"
            " * of `pam export-c` (only these two functions here). */\n")
    names = "#define PAM_PARAM_NAMES {" + ", ".join(f'"{n}"' for n in NAMES) + "}\n"
    (out / "pam_model.h").write_text(note + _doc_header(params, False, 1) + names + hdr)
    (out / "pam_model.c").write_text(src)
    (out / "example_mpc.c").write_text(EXAMPLE)
    (out / "Makefile").write_text(MAKEFILE)
    return [out / f for f in FILES]


NO_EKF = """/* pam_mpc_ekf.c: exported with the speed-only estimate (no filter). */
#include "pam_mpc.h"
int pam_mpc_ekf_update(pam_mpc_mem* mem, const double* y) { (void)mem; (void)y; return 1; }
"""
