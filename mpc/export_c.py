"""The valve controller as plain C: one sample of the closed loop, no Python, no malloc.

``export_mpc_c(out_dir, params, settings)`` (``pam export-c --mpc``) writes a folder that
builds with any C99 compiler and libm only:

* ``pam_mpc_gen.c/.h`` (CasADi code generation): ``pam_mpc_qp``, the condensed
  Gauss-Newton QP of one real-time iteration, and ``pam_mpc_estimate``, the state estimate
  of the default ``none`` estimator;
* ``pam_mpc.c/.h`` (written here, fixed text): ``pam_mpc_init``, ``pam_mpc_step``; the
  dense QP solver; sum-up rounding with memory; the deadband with its exit band; the
  cold-start retry and the fallback to holding; all memory in one struct;
* ``pam_model.c/.h``: the plant (the ``pam export-c`` dynamics, ``pam_step`` RK4, and the
  sensor outputs ``pam_outputs``) for ``example_mpc.c``, the closed loop on the -10, -25,
  -5 deg steps (2 s each, 50 Hz), noise from a fixed-seed PRNG written in the example;
* ``Makefile`` (honours CC and CFLAGS).

One implementation of the QP
----------------------------
:func:`qp_function` builds the QP of :meth:`mpc.rti.RtiOCP.condensed_qp` as one CasADi
``Function`` ``(x0, ref, w_prev, u_bar, d) -> (h, g, a, lba, uba, lbx, ubx, x_bar)``
from the same :class:`mpc.ocp.OcpDescription` terms (dynamics ``step_d``, residuals,
air term, bounds), the same move blocking and the same switching Jacobian as
:class:`~mpc.rti.RtiOCP`; the tests require it to equal ``condensed_qp`` to rounding
(1e-12) and the C step to give the Python RTI step's solution to 1e-6. The Python
closed loop itself keeps its numpy assembly and qpOASES, so ``pam mpc`` is unchanged.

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
reach) and, only if that solution violates one of them, again with all rows; a solution
of the smaller problem feasible for the larger one is its optimum (convex QP), so this is
the same QP. A QP that does not converge, or any non-finite number, is a failure: the
controller retries from a cold start and then holds, as :class:`mpc.Controller` does.

What the C step does not do (see the README section "Running the controller on
hardware"): no EKF or MHE (the default ``none`` estimator only: angle and pressures as
measured, the speed from the one-step prediction plus the angle innovation), no valve
delay compensation (refused if the parameters hold ``valve_delay_s > 0``), held references
only (no preview).
"""
from pathlib import Path

import casadi as ca
import numpy as np

from pam_casadi.actuator import build_model, code_to_weights
from pam_casadi.errors import PamError
from pam_casadi.export import _doc_header, generate_c, model_functions
from pam_casadi.measurement import state_from_readings
from pam_casadi.simulate import rk4_step_function

from .estimator import EstimatorSettings
from .ocp import OcpSettings
from .rounding import RoundingSettings
from .rti import H0, M, RtiOCP

GEN = "pam_mpc_gen"


def qp_function(rti):
    """The condensed Gauss-Newton QP of one real-time iteration as a CasADi Function.

    Parameters
    ----------
    rti : RtiOCP

    Returns
    -------
    casadi.Function
        ``(x0[4], ref[N+1] deg, w_prev[6], u_bar[4 x N], d[n_d]) -> (h[nv x nv], g[nv],
        a[nc x nv], lba[nc], uba[nc], lbx[nv], ubx[nv], x_bar[4 x N])``, all dense, the
        ``conic`` arguments of :meth:`RtiOCP.condensed_qp` (``qp``) over the block
        variables (``nv = 4 nb``, ``nc = 2 nb + 3 N``) and the states along ``u_bar``.
    """
    pr, n = rti.problem, rti.s.n
    nb = len(rti.blocks)
    nv = 4 * nb
    owner = rti._owner
    x, u, ref_s = ca.SX.sym("x", 4), ca.SX.sym("u", 4), ca.SX.sym("ref")
    d = ca.SX.sym("d", pr.disturbances.n_d)
    w = ca.mtimes(ca.DM(M), u) + ca.DM(H0)
    xn = pr.step_d(x, w, d)
    # the stage Jacobian by reverse mode (4 adjoint sweeps instead of 8 forward ones: 40 %
    # fewer operations), common subexpressions eliminated; the same derivatives as
    # RtiOCP's to rounding (test_qp_function_is_the_condensed_qp)
    jac = ca.horzcat(*[ca.gradient(xn[i], ca.vertcat(x, u)) for i in range(4)]).T
    stage = ca.Function("pam_mpc_stage", [x, u, d], [xn, jac[:, :4], jac[:, 4:]],
                        {"cse": True})
    chain = stage.mapaccum("pam_mpc_chain", n, [0], [0])
    rs, air = pr.stage_residual(x, ref_s), pr.air_d(x, w, d)
    terms = ca.Function("pam_mpc_stage_terms", [x, u, ref_s, d],
                        [rs, ca.jacobian(rs, x), ca.jacobian(air, x),
                         ca.jacobian(air, u)]).map(n)
    rt = pr.terminal_residual(x, ref_s)
    term = ca.Function("pam_mpc_terminal", [x, ref_s], [rt, ca.jacobian(rt, x)])

    x0, ref, w_prev = ca.MX.sym("x0", 4), ca.MX.sym("ref", n + 1), ca.MX.sym("w_prev", 6)
    u_bar, dd = ca.MX.sym("u_bar", 4, n), ca.MX.sym("d", pr.disturbances.n_d)
    d_n = ca.repmat(dd, 1, n)
    xs, a_all, b_all = chain(x0, u_bar, d_n)
    # condensing in the block variables: G_k = dx_{k+1}/du_b = A_k G_{k-1} + B_k E_k
    g_rows = []
    for k in range(n):
        o = owner[k]
        bk = ca.horzcat(ca.MX(4, 4 * o), b_all[:, 4 * k:4 * k + 4], ca.MX(4, nv - 4 * o - 4))
        g_rows.append(bk if k == 0 else ca.mtimes(a_all[:, 4 * k:4 * k + 4], g_rows[-1]) + bk)
    rs_all, drs, dax, dau = terms(ca.horzcat(x0, xs[:, :-1]), u_bar, ref[:n].T, d_n)
    jrows, cx = [ca.MX(1, nv)], ca.MX(1, nv)       # dx_0 = 0: the first row is zero
    for k in range(1, n):
        jrows.append(ca.mtimes(drs[:, 4 * k:4 * k + 4], g_rows[k - 1]))
        cx = cx + ca.mtimes(dax[:, 4 * k:4 * k + 4], g_rows[k - 1])
    rt0, drt = term(xs[:, -1], ref[n])
    jrows.append(ca.mtimes(drt, g_rows[-1]))
    jv, r0v = ca.vertcat(*jrows), ca.vertcat(rs_all.T, rt0)
    # the switching residuals are linear in u: constant Jacobian (sparse constants)
    jsw = rti._switching_jac @ rti._e4
    rw = rti._switching(ca.vec(u_bar), w_prev)
    h_const = ca.sparsify(ca.DM(2.0 * jsw.T @ jsw + 1e-8 * np.eye(nv)))
    h = 2.0 * ca.mtimes(jv.T, jv) + h_const
    g = (2.0 * ca.mtimes(jv.T, r0v) + ca.mtimes(ca.sparsify(ca.DM(2.0 * jsw.T)), rw)
         + ca.mtimes(ca.sparsify(ca.DM(rti._e4.T)), ca.vec(dau)) + cx.T)
    lbx, ubx, sums = [], [], []
    for b in range(nb):          # every interval of a block must satisfy them
        ks = np.flatnonzero(owner == b)
        lo, hi = -u_bar[:, ks[0]], 1 - u_bar[:, ks[0]]
        s1, s2 = 1 - u_bar[0, ks[0]] - u_bar[1, ks[0]], 1 - u_bar[2, ks[0]] - u_bar[3, ks[0]]
        for k in ks[1:]:
            lo, hi = ca.fmax(lo, -u_bar[:, k]), ca.fmin(hi, 1 - u_bar[:, k])
            s1 = ca.fmin(s1, 1 - u_bar[0, k] - u_bar[1, k])
            s2 = ca.fmin(s2, 1 - u_bar[2, k] - u_bar[3, k])
        lbx.append(lo)
        ubx.append(hi)
        sums += [s1, s2]
    sel = ca.sparsify(ca.DM(np.kron(np.eye(2 * nb), [[1.0, 1.0]])))
    a_mat = ca.vertcat(sel, *[ca.vertcat(*[g_rows[k][i, :] for k in range(n)])
                              for i in (0, 2, 3)])
    x_lo, x_hi = pr.x_lo, pr.x_hi
    lba = ca.vertcat(ca.DM.ones(2 * nb) * -np.inf,
                     *[ca.fmin(x_lo[i] - xs[i, :].T, 0) for i in (0, 2, 3)])
    uba = ca.vertcat(ca.fmax(ca.vertcat(*sums), 0),
                     *[ca.fmax(x_hi[i] - xs[i, :].T, 0) for i in (0, 2, 3)])
    return ca.Function("pam_mpc_qp", [x0, ref, w_prev, u_bar, dd],
                       [ca.densify(h), ca.densify(g), ca.densify(a_mat), lba, uba,
                        ca.vertcat(*lbx), ca.vertcat(*ubx), xs],
                       ["x0", "ref", "w_prev", "u_bar", "d"],
                       ["h", "g", "a", "lba", "uba", "lbx", "ubx", "x_bar"])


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


def controller_parts(params, settings=None, rounding=None, estimator=None):
    """What the export is made of: the :class:`RtiOCP`, the QP and estimate Functions."""
    settings = (settings or OcpSettings()).validate()
    est = estimator or EstimatorSettings(settings.dt, 0.5, settings.substeps)
    if abs(est.dt - settings.dt) > 1e-15:
        raise PamError(f"the estimator's dt ({est.dt}) must be the OCP's ({settings.dt})")
    rti = RtiOCP(params, settings)
    return rti, qp_function(rti), estimate_function(params, est)


def _c_array(values):
    return "{" + ", ".join(repr(float(v)) for v in np.asarray(values, float).ravel()) + "}"


def _sizes(rti, fqp, fest):
    n, nb = rti.s.n, len(rti.blocks)
    return {"N": n, "NB": nb, "NV": 4 * nb, "NC": 2 * nb + 3 * n, "NSUM": 2 * nb,
            "SZ_ARG": max(fqp.sz_arg(), fest.sz_arg()), "SZ_RES": max(fqp.sz_res(), fest.sz_res()),
            "SZ_IW": max(fqp.sz_iw(), fest.sz_iw(), 1), "SZ_W": max(fqp.sz_w(), fest.sz_w(), 1)}


def _header(params, rti, sizes, rounding, est):
    s = rti.s
    z = sizes
    owner = ", ".join(str(int(v)) for v in rti._owner)
    return f"""/* pam_mpc.h: the valve controller of the PAM actuator, one sample per call
 * (generated by `pam export-c --mpc`; C99, no dynamic memory, libm only).
 *
 *   pam_mpc_mem mem;                  all the controller's memory ({{sizeof(pam_mpc_mem)}})
 *   pam_mpc_init(&mem);               once, before the first sample (also to restart)
 *   every {s.dt:g} s:
 *     y[0] = angle [deg], y[1] = p1, y[2] = p2 [kPa gauge, as the sensors read]
 *     status = pam_mpc_step(&mem, y, theta_ref_deg, u);
 *     u[0], u[1]: valve 1 (muscle 1), valve 2 (muscle 2): +1 fill, 0 hold, -1 exhaust
 *
 * One call = the state estimate (angle and pressures as measured, sensor offsets taken
 * off; speed = one-step model prediction + {est.speed_gain:g} * angle innovation / dt), one
 * real-time iteration of the relaxed OCP (horizon {s.horizon_s:g} s = {s.n} intervals, move
 * blocking into {z['NB']} blocks, condensed Gauss-Newton QP of {z['NV']} variables and
 * {z['NC']} rows, dense interior-point solver), sum-up rounding of the first interval with
 * memory, the hold deadband ({rounding.deadband_deg:g} deg, exit {rounding.deadband_exit_deg:g} deg,
 * speed below {rounding.deadband_speed_deg_s:g} deg/s) and the fallback to holding when the QP fails
 * (after one retry from a cold start). The reference is held over the horizon.
 * Return value of pam_mpc_step: PAM_MPC_OK, PAM_MPC_DEADBAND (both valves held near the
 * target), PAM_MPC_RETRIED (the warm QP failed, the cold one did not), PAM_MPC_FALLBACK
 * (QP failed: both valves hold), PAM_MPC_BAD_INPUT (a reading not finite: both hold,
 * estimate kept).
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
#define PAM_MPC_NCON (2 * PAM_MPC_NV + 2 * PAM_MPC_NC)
#define PAM_MPC_SZ_ARG {z['SZ_ARG']}
#define PAM_MPC_SZ_RES {z['SZ_RES']}
#define PAM_MPC_SZ_IW {z['SZ_IW']}
#define PAM_MPC_SZ_W {z['SZ_W']}
#define PAM_MPC_QP_MAX_ITER 60
#define PAM_MPC_DEADBAND_DEG {rounding.deadband_deg!r}
#define PAM_MPC_DEADBAND_EXIT_DEG {rounding.deadband_exit_deg!r}
#define PAM_MPC_DEADBAND_SPEED_DEG_S {rounding.deadband_speed_deg_s!r}
/* the block of each interval (move blocking) */
#define PAM_MPC_OWNER_INIT {{{owner}}}
/* the disturbances the prediction uses: load torque [N m], valve flow scales [-] */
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
  /* records (read freely) */
  long n_steps, n_fallbacks, n_deadband_holds, n_cold_retries;
  long n_full_qp;             /* QPs that needed the state-bound rows */
  int qp_iterations;          /* interior-point iterations of the last QP (both passes) */
  double u_sol[4 * PAM_MPC_N];   /* the last relaxed solution (inputs per interval) */
  /* QP data: outputs of pam_mpc_qp (column-major) */
  double h[PAM_MPC_NV * PAM_MPC_NV], g[PAM_MPC_NV], a[PAM_MPC_NC * PAM_MPC_NV];
  double lba[PAM_MPC_NC], uba[PAM_MPC_NC], lbx[PAM_MPC_NV], ubx[PAM_MPC_NV];
  double x_bar[4 * PAM_MPC_N];
  /* interior-point work */
  double k[PAM_MPC_NV * PAM_MPC_NV], du[PAM_MPC_NV], rd[PAM_MPC_NV], rhs[PAM_MPC_NV];
  double dx[PAM_MPC_NV], dxa[PAM_MPC_NV];
  double s[PAM_MPC_NCON], z[PAM_MPC_NCON], rp[PAM_MPC_NCON], ds[PAM_MPC_NCON];
  double dz[PAM_MPC_NCON], dsa[PAM_MPC_NCON], dza[PAM_MPC_NCON], bnd[PAM_MPC_NCON];
  int con_row[PAM_MPC_NCON];  /* >= 0: row of a; < 0: box bound of variable -1-row */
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
/* The controller part alone, from a state estimate x[4] [rad, rad/s, Pa abs, Pa abs]. */
int pam_mpc_control(pam_mpc_mem* mem, const double x[4], double reference_deg, double u[2]);
/* One real-time iteration from x[4] with previous weights w_prev[6] at the inputs u_bar
 * (4 x N column-major, NULL: all valves holding); u_new: the relaxed solution (4 x N).
 * Returns 0 on success. */
int pam_mpc_rti(pam_mpc_mem* mem, const double x[4], double reference_deg,
                const double w_prev[6], const double* u_bar, double* u_new);
/* sizeof(pam_mpc_mem) [bytes] */
long pam_mpc_mem_size(void);
#endif
"""


RUNTIME = r'''/* pam_mpc.c: the controller step around the generated QP (see pam_mpc.h).
 * Mirrors mpc/controller.py (Controller.make_step, scheme "rti"), mpc/rti.py
 * (RtiOCP.solve) and mpc/rounding.py (SumUpRounding); the QP is pam_mpc_qp of
 * pam_mpc_gen.c, solved by the dense interior-point method below. */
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

static const int OWNER[N] = PAM_MPC_OWNER_INIT;
static const double D_NOM[PAM_MPC_ND] = PAM_MPC_D_INIT;
static const double PI = 3.14159265358979323846;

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

/* value of constraint i at x: sign * (row of a or variable) */
static double con_value(const pam_mpc_mem* m, int i, const double* x) {
  int r = m->con_row[i], j;
  double v = 0;
  if (r < 0) return m->con_scale[i] * x[-1 - r];
  for (j = 0; j < NV; ++j) v += m->a[r + NC * j] * x[j];
  return m->con_scale[i] * v;
}

/* the step (dx, ds, dz) for the complementarity right-hand side rc (in ds on entry) */
static void ip_direction(pam_mpc_mem* m, int nc, double* dx, double* ds, double* dz) {
  int i, j;
  for (j = 0; j < NV; ++j) m->rhs[j] = m->fixed[j] ? 0.0 : -m->rd[j];
  for (i = 0; i < nc; ++i) {  /* rhs += C' S^-1 (rc - Z rp) */
    double t = (ds[i] - m->z[i] * m->rp[i]) / m->s[i] * m->con_scale[i];
    int r = m->con_row[i];
    if (r < 0) { m->rhs[-1 - r] += t; continue; }
    for (j = 0; j < NV; ++j) m->rhs[j] += m->a[r + NC * j] * t;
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

/* k = h + C' (Z/S) C + shift I, fixed variables eliminated */
static int build_k(pam_mpc_mem* m, int nc, double shift) {
  int i, j, l;
  memcpy(m->k, m->h, sizeof(double) * NV * NV);
  for (j = 0; j < NV; ++j) m->k[j * (NV + 1)] += shift;
  for (i = 0; i < nc; ++i) {
    int r = m->con_row[i], nnz = 0, p, q;
    double t = m->z[i] / m->s[i] * m->con_scale[i] * m->con_scale[i];
    if (r < 0) { m->k[(-1 - r) * (NV + 1)] += t; continue; }
    for (j = 0; j < NV; ++j) if (m->a[r + NC * j] != 0.0) m->nz_idx[nnz++] = j;
    for (p = 0; p < nnz; ++p)
      for (q = 0; q < nnz; ++q)
        m->k[m->nz_idx[p] + NV * m->nz_idx[q]] +=
            t * m->a[r + NC * m->nz_idx[p]] * m->a[r + NC * m->nz_idx[q]];
  }
  for (j = 0; j < NV; ++j) {
    if (!m->fixed[j]) continue;
    for (l = 0; l < NV; ++l) m->k[j + NV * l] = m->k[l + NV * j] = 0.0;
    m->k[j * (NV + 1)] = 1.0;
  }
  return 0;
}

/* min 1/2 du'h du + g'du, lbx <= du <= ubx, lba <= a du <= uba over the first nrows rows
 * of a; primal-dual interior point (Mehrotra). 0 on success, du in m->du. */
static int qp_solve(pam_mpc_mem* m, int nrows) {
  int i, j, l, it, nc = 0;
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
  for (i = 0; i < nrows; ++i) {
    double sc = 1.0;  /* rows scaled to a largest coefficient of 1 (pressure rows: Pa) */
    for (j = 0; j < NV; ++j) if (fabs(m->a[i + NC * j]) > sc) sc = fabs(m->a[i + NC * j]);
    if (m->lba[i] > -BIG) { m->con_row[nc] = i; m->con_scale[nc] = 1 / sc; m->bnd[nc++] = m->lba[i] / sc; }
    if (m->uba[i] < BIG) { m->con_row[nc] = i; m->con_scale[nc] = -1 / sc; m->bnd[nc++] = -m->uba[i] / sc; }
  }
  for (i = 0; i < nc; ++i) {
    double r = con_value(m, i, m->du) - m->bnd[i];
    m->s[i] = r > 0.1 ? r : 0.1;
    m->z[i] = 1.0;
  }
  for (it = 0; it < PAM_MPC_QP_MAX_ITER; ++it) {
    double mu = 0, res_d = 0, res_p = 0, a_aff, mu_aff = 0, sigma, alpha;
    /* residuals: rd = h du + g - C'z, rp = C du - b - s */
    for (j = 0; j < NV; ++j) {
      double v = m->g[j];
      for (l = 0; l < NV; ++l) v += m->h[j + NV * l] * m->du[l];
      m->rd[j] = v;
    }
    for (i = 0; i < nc; ++i) {
      int r = m->con_row[i];
      double t = m->con_scale[i] * m->z[i];
      m->rp[i] = con_value(m, i, m->du) - m->bnd[i] - m->s[i];
      if (fabs(m->rp[i]) > res_p) res_p = fabs(m->rp[i]);
      mu += m->s[i] * m->z[i];
      if (r < 0) { m->rd[-1 - r] -= t; continue; }
      for (j = 0; j < NV; ++j) m->rd[j] -= m->a[r + NC * j] * t;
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
    /* corrector */
    for (i = 0; i < nc; ++i)
      m->ds[i] = -m->s[i] * m->z[i] - m->dsa[i] * m->dza[i] + sigma * mu;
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

int pam_mpc_rti(pam_mpc_mem* m, const double x[4], double reference_deg,
                const double w_prev[6], const double* u_bar, double* u_new) {
  double ref[N + 1], zero[4 * N];
  int k, i, rc;
  for (k = 0; k <= N; ++k) ref[k] = reference_deg;
  if (!u_bar) {
    memset(zero, 0, sizeof zero);
    u_bar = zero;
  }
  m->arg[0] = x;
  m->arg[1] = ref;
  m->arg[2] = w_prev;
  m->arg[3] = u_bar;
  m->arg[4] = D_NOM;
  m->res[0] = m->h;
  m->res[1] = m->g;
  m->res[2] = m->a;
  m->res[3] = m->lba;
  m->res[4] = m->uba;
  m->res[5] = m->lbx;
  m->res[6] = m->ubx;
  m->res[7] = m->x_bar;
  if (pam_mpc_qp(m->arg, m->res, m->iw, m->w, 0)) return 4;
  for (i = 0; i < 4 * N; ++i) if (!isfinite(m->x_bar[i])) return 5;
  /* the state-bound rows only if the solution without them violates one */
  rc = qp_solve(m, PAM_MPC_NSUM);
  if (rc == 0) {
    for (i = PAM_MPC_NSUM; i < NC; ++i) {
      double v = 0;
      int j;
      for (j = 0; j < NV; ++j) v += m->a[i + NC * j] * m->du[j];
      double tol = 1e-9;
      for (j = 0; j < NV; ++j) if (fabs(m->a[i + NC * j]) * 1e-9 > tol) tol = fabs(m->a[i + NC * j]) * 1e-9;
      if (v < m->lba[i] - tol || v > m->uba[i] + tol) break;
    }
    if (i < NC) {
      int it1 = m->qp_iterations;
      m->n_full_qp++;
      rc = qp_solve(m, NC);
      m->qp_iterations += it1;
    }
  }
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

static void shift_warm(pam_mpc_mem* m) {
  memmove(m->u_warm, m->u_sol + 4, sizeof(double) * 4 * (N - 1));
  memcpy(m->u_warm + 4 * (N - 1), m->u_sol + 4 * (N - 1), sizeof(double) * 4);
  m->has_warm = 1;
}

int pam_mpc_control(pam_mpc_mem* m, const double x[4], double reference_deg, double u[2]) {
  static const double CODES[3] = {1.0, 0.0, -1.0};
  int rc, status = PAM_MPC_OK, v;
  double w[6];
  u[0] = u[1] = 0.0;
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
  } else if (in_deadband(m, x, reference_deg)) {
    shift_warm(m);
    memset(m->sur, 0, sizeof m->sur);
    m->n_deadband_holds++;
    status = PAM_MPC_DEADBAND;
  } else {
    first_weights(m->u_sol, w);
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
  m->codes[0] = u[0];
  m->codes[1] = u[1];
  weights_of(m->codes, m->w_prev);
  m->n_steps++;
  return status;
}

int pam_mpc_step(pam_mpc_mem* m, const double y[3], double reference_deg, double u[2]) {
  double x_first[4], x_hat[4];
  if (!isfinite(y[0]) || !isfinite(y[1]) || !isfinite(y[2]) || !isfinite(reference_deg)) {
    u[0] = u[1] = 0.0;
    m->codes[0] = m->codes[1] = 0.0;
    weights_of(m->codes, m->w_prev);
    m->n_fallbacks++;
    return PAM_MPC_BAD_INPUT;
  }
  m->arg[0] = y;
  m->arg[1] = m->x_est;
  m->arg[2] = m->codes;
  m->res[0] = x_first;
  m->res[1] = x_hat;
  if (pam_mpc_estimate(m->arg, m->res, m->iw, m->w, 0)) return PAM_MPC_BAD_INPUT;
  memcpy(m->x_est, m->has_est ? x_hat : x_first, sizeof m->x_est);
  m->has_est = 1;
  return pam_mpc_control(m, m->x_est, reference_deg, u);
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
 *
 * Prints per reference step: target_deg=... steady_error_deg=... switches=...
 * (steady error: |mean(theta) - target| over the step's last quarter, noise-free angle;
 * switches: valve code changes of both valves within the step), then
 * switches_valve1=... switches_valve2=... fallbacks=... deadband_holds=...
 * then the wall-clock step times, and last: median_step_us=... max_step_us=... ram_bytes=...
 * (the step's thread CPU time, CLOCK_THREAD_CPUTIME_ID: time the OS gives other processes
 * is not counted; ram_bytes = sizeof(pam_mpc_mem), all the controller's memory).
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
  rng_state = 0x9E3779B97F4A7C15ULL;
  for (i = 1; i < argc; ++i) {
    if (!strcmp(argv[i], "--noise-deg") && i + 1 < argc) noise_deg = atof(argv[++i]);
    else if (!strcmp(argv[i], "--noise-kpa") && i + 1 < argc) noise_kpa = atof(argv[++i]);
    else if (!strcmp(argv[i], "--seed") && i + 1 < argc) rng_state += 0x2545F4914F6CDD1DULL * (uint64_t)atol(argv[++i]);
    else if (!strcmp(argv[i], "--trace") && i + 1 < argc) trace = argv[++i];
    else { fprintf(stderr, "usage: %s [--noise-deg S] [--noise-kpa S] [--seed N] [--trace FILE]\n", argv[0]); return 2; }
  }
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
    for (j = 0; j < n_sub; ++j) { /* the plant over one sample */
      arg[0] = x; arg[1] = u; arg[2] = p; arg[3] = &dt_plant; res[0] = xn;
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

MAKEFILE = """# Builds pam_mpc.o (the controller: pam_mpc.c + pam_mpc_gen.c in one relocatable
# object, for a firmware build), libpam_mpc.so (the same, for tests and tools) and
# example_mpc (closed loop on the exported plant pam_model.c). Honours CC and CFLAGS:
#   make CC=arm-none-eabi-gcc CFLAGS="-O2 -mcpu=cortex-m7" pam_mpc.o
CC ?= cc
LD ?= ld
CFLAGS ?= -O2
ALL_CFLAGS = $(CFLAGS) -std=c99 -fPIC

all: libpam_mpc.so example_mpc pam_mpc.o

pam_mpc_step.o: pam_mpc.c pam_mpc.h pam_mpc_gen.h
\t$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc.c

pam_mpc_gen.o: pam_mpc_gen.c pam_mpc_gen.h
\t$(CC) $(ALL_CFLAGS) -c -o $@ pam_mpc_gen.c

pam_model.o: pam_model.c pam_model.h
\t$(CC) $(ALL_CFLAGS) -c -o $@ pam_model.c

pam_mpc.o: pam_mpc_step.o pam_mpc_gen.o
\t$(LD) -r -o $@ pam_mpc_step.o pam_mpc_gen.o

libpam_mpc.so: pam_mpc_step.o pam_mpc_gen.o
\t$(CC) $(ALL_CFLAGS) -shared -o $@ pam_mpc_step.o pam_mpc_gen.o -lm

example_mpc: example_mpc.c pam_mpc.h pam_model.h pam_mpc_step.o pam_mpc_gen.o pam_model.o
\t$(CC) $(ALL_CFLAGS) -D_POSIX_C_SOURCE=199309L -o $@ example_mpc.c pam_mpc_step.o \\
\t\tpam_mpc_gen.o pam_model.o -lm

clean:
\trm -f libpam_mpc.so example_mpc *.o

.PHONY: all clean
"""

FILES = ("pam_mpc.h", "pam_mpc.c", f"{GEN}.h", f"{GEN}.c", "pam_model.h", "pam_model.c",
         "example_mpc.c", "Makefile")


def export_mpc_c(out_dir, params, settings=None, rounding=None, force=False):
    """Write the controller's C folder (see the module docstring).

    Parameters
    ----------
    out_dir : str or Path
        Refused if it exists and is not empty, unless ``force``.
    params : ParameterSet
        The controller's model (and the example's plant).
    settings : OcpSettings, optional
        Horizon, dt and weights of the OCP (those of ``pam mpc`` by default).
    rounding : RoundingSettings, optional
        The deadband.

    Returns
    -------
    list of Path
        The files written.
    """
    settings = (settings or OcpSettings()).validate()
    rounding = (rounding or RoundingSettings()).validate()
    if float(params["valve_delay_s"]) > 0:
        raise PamError(f"valve_delay_s = {params['valve_delay_s']} s: the C controller has no "
                       "delay compensation yet (export with valve_delay_s = 0)")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise PamError(f"{out}: exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not force:
        raise PamError(f"{out}: folder exists and is not empty; nothing written "
                       "(pass --force to replace its files)")
    est = EstimatorSettings(settings.dt, 0.5, settings.substeps)
    rti, fqp, fest = controller_parts(params, settings, rounding, est)
    sizes = _sizes(rti, fqp, fest)
    out.mkdir(parents=True, exist_ok=True)
    src, hdr = generate_c([fqp, fest], GEN)
    (out / f"{GEN}.c").write_text(src)
    (out / f"{GEN}.h").write_text(hdr)
    (out / "pam_mpc.h").write_text(_header(params, rti, sizes, rounding, est))
    (out / "pam_mpc.c").write_text(RUNTIME)
    outputs = build_model().outputs
    plant = [f for f in model_functions(params) if f.name() == "pam_step"] + [outputs]
    src, hdr = generate_c(plant, "pam_model")
    note = ("/* pam_model.h: the plant of example_mpc.c, pam_step (RK4) and pam_outputs(x, p) ->\n"
            " * [theta deg, p1 kPa, p2 kPa (sensor readings, gauge), force1, force2 N, k1, k2]\n"
            " * of `pam export-c` (only these two functions here). */\n")
    (out / "pam_model.h").write_text(note + _doc_header(params, False, 1) + hdr)
    (out / "pam_model.c").write_text(src)
    (out / "example_mpc.c").write_text(EXAMPLE)
    (out / "Makefile").write_text(MAKEFILE)
    return [out / f for f in FILES]
