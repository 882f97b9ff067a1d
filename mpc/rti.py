"""Real-time iteration: one Gauss-Newton SQP step per sample on a condensed QP.

Same problem as :class:`mpc.ocp.RelaxedOCP` (same model, cost and bounds), written with four
inputs per interval ``u = [fill1, exhaust1, fill2, exhaust2]`` (hold = 1 - fill - exhaust).
Each sample:

1. simulate the controller model along the shifted previous inputs ``u_bar`` and get the
   stage Jacobians ``A_k = dF/dx``, ``B_k = dF/du`` in one CasADi ``mapaccum`` call;
2. condense: ``dx_k = sum_{j<k} G_{k,j} du_j`` with ``G_{k+1,j} = A_k G_{k,j}``,
   ``G_{j+1,j} = B_j`` (the initial state is measured, so ``dx_0 = 0``);
3. Gauss-Newton: the tracking, terminal and switching terms are residuals ``r0 + J du``, the
   air term a linear cost; solve ``min 1/2 du' (J'J) du + (J'r0 + c)' du`` subject to
   ``0 <= u_bar + du <= 1``, ``fill + exhaust <= 1`` and the angle and pressure bounds
   (linear in ``du`` through ``G``), with qpOASES (dense, small: 4N variables);
4. take the full step. A QP failure is reported as such (the controller then holds).

Move blocking (``blocks``, default 5 single intervals then blocks of 5) keeps the QP at 36
variables for the 25-interval horizon: the input of interval k is that of its block. The
first intervals, the ones the controller applies, stay free.
"""
import time

import casadi as ca
import numpy as np

from pam_casadi.actuator import build_model
from pam_casadi.simulate import rk4_step_function

from .ocp import HOLD, OcpSettings, OcpSolution

# w (6) = M u (4) + h, per valve [fill, hold, exhaust] = [f, 1 - f - e, e]
_M1 = np.array([[1.0, 0.0], [-1.0, -1.0], [0.0, 1.0]])
M = np.zeros((6, 4))
M[:3, :2] = _M1
M[3:, 2:] = _M1
H0 = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])


def u_of_w(w):
    w = np.asarray(w, float)
    return w[[0, 2, 3, 5]] if w.ndim == 1 else w[[0, 2, 3, 5], :]


class RtiOCP:
    """Drop-in for :class:`~mpc.ocp.RelaxedOCP` in the closed loop: one SQP step per call."""

    def __init__(self, params, settings=None, blocks=None):
        self.params = params
        self.s = (settings or OcpSettings()).validate()
        n, dt = self.s.n, self.s.dt
        if blocks is None:
            first = min(5, n)
            rest = n - first
            blocks = [1] * first + [5] * (rest // 5) + ([rest % 5] if rest % 5 else [])
        if sum(blocks) != n or min(blocks) < 1:
            raise ValueError(f"blocks {blocks} must be positive and sum to N = {n}")
        self.blocks = list(blocks)
        nb = len(blocks)
        owner = np.repeat(np.arange(nb), blocks)          # block of each interval
        e = np.zeros((n, nb))
        e[np.arange(n), owner] = 1.0
        self._owner = owner
        self._e4 = np.kron(e, np.eye(4))                  # (4n x 4nb)
        model = build_model(smooth=True)
        step = rk4_step_function(self.s.substeps, smooth=True, relaxed=True)
        pv = ca.DM(params.vector())
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u", 4)
        w = ca.mtimes(ca.DM(M), u) + ca.DM(H0)
        xn = step(x, w, pv, dt)
        q = model.supply_flow(x, ca.DM([1, 0, 0, 0, 0, 0]), pv)  # fill flow of muscle 1
        q2 = model.supply_flow(x, ca.DM([0, 0, 0, 1, 0, 0]), pv)
        stage = ca.Function("rti_stage", [x, u],
                            [xn, ca.jacobian(xn, x), ca.jacobian(xn, u), ca.vertcat(q, q2)])
        self._chain = stage.mapaccum("rti_chain", n, [0], [0])
        self._step = step
        self._pv = params.vector()
        pa = params["p_atm_pa"]
        self._th_lo, self._th_hi = np.radians(self.s.theta_bounds_deg)
        self._p_lo, self._p_hi = (pa + 1e3 * v for v in self.s.p_bounds_kpa)
        nv, nc = 4 * nb, 2 * nb + 3 * n
        self._qp = ca.conic("rti_qp", "qpoases",
                            {"h": ca.Sparsity.dense(nv, nv), "a": ca.Sparsity.dense(nc, nv)},
                            {"printLevel": "none", "error_on_fail": False, "sparse": False})
        self._u = None

    # -- interface shared with RelaxedOCP ---------------------------------------------------
    def reference(self, theta_ref_deg):
        return np.broadcast_to(np.asarray(theta_ref_deg, float), (self.s.n + 1,)).copy()

    def simulate(self, x_init, w):
        xs = [np.asarray(x_init, float)]
        for k in range(np.asarray(w).shape[1]):
            xs.append(np.array(self._step(xs[-1], np.asarray(w)[:, k], self._pv,
                                          self.s.dt)).ravel())
        return np.array(xs).T

    def shift(self, solution):
        u = solution.raw["u"]
        return {"u": np.c_[u[:, 1:], u[:, -1:]]}

    def solve(self, x_init, theta_ref_deg, w_prev=HOLD, warm=None):
        t0 = time.perf_counter()
        s, n, dt = self.s, self.s.n, self.s.dt
        deg = 180.0 / np.pi
        ref = self.reference(theta_ref_deg)
        u_bar = np.zeros((4, n)) if warm is None else np.asarray(warm["u"], float)
        x_init = np.asarray(x_init, float)
        xs, a_all, b_all, q_all = (np.array(v) for v in self._chain(x_init, u_bar))
        if not np.all(np.isfinite(xs)):
            return self._fail("linearisation not finite", t0)
        a = a_all.reshape(4, n, 4).transpose(1, 0, 2)   # [k] 4 x 4
        b = b_all.reshape(4, n, 4).transpose(1, 0, 2)   # [k] 4 x 4
        # condensing: G[k] (4 x 4n) maps du to dx_{k+1}
        g = np.zeros((n, 4, 4 * n))
        g[0, :, 0:4] = b[0]
        for k in range(1, n):
            g[k] = a[k] @ g[k - 1]
            g[k, :, 4 * k:4 * k + 4] = b[k]
        th_bar = xs[0]                                    # theta at k = 1..n
        # residuals r = r0 + J du
        rows_j, rows_r = [], []
        wk = np.sqrt(dt * s.q_theta) * deg
        rows_j.append(wk * g[:-1, 0, :])
        rows_r.append(wk * th_bar[:-1] - np.sqrt(dt * s.q_theta) * ref[1:n])
        wt = np.sqrt(s.q_theta_terminal) * deg
        rows_j.append(wt * g[-1:, 0, :])
        rows_r.append(np.array([wt * th_bar[-1] - np.sqrt(s.q_theta_terminal) * ref[n]]))
        wo = np.sqrt(s.q_omega_terminal) * 10 * deg / 10.0
        rows_j.append(wo * g[-1:, 1, :])
        rows_r.append(np.array([wo * xs[1, -1]]))
        ws = np.sqrt(s.r_switch)
        sw_j = np.zeros((6 * n, 4 * n))
        sw_r = np.zeros(6 * n)
        for k in range(n):
            sw_j[6 * k:6 * k + 6, 4 * k:4 * k + 4] = ws * M
            if k == 0:
                sw_r[0:6] = ws * (M @ u_bar[:, 0] + H0 - w_prev)
            else:
                sw_j[6 * k:6 * k + 6, 4 * k - 4:4 * k] = -ws * M
                sw_r[6 * k:6 * k + 6] = ws * (M @ (u_bar[:, k] - u_bar[:, k - 1]))
        rows_j.append(sw_j)
        rows_r.append(sw_r)
        jac = np.vstack(rows_j)
        r0 = np.concatenate(rows_r)
        # air: linear in u at the linearisation point (fill weights times the fill flows)
        x_k = np.c_[x_init, xs[:, :-1]]
        q_k = np.c_[np.array(self._fill_flows(x_k))]
        c = np.zeros(4 * n)
        c[0::4] = s.r_air * 1e3 * dt * q_k[0]
        c[2::4] = s.r_air * 1e3 * dt * q_k[1]
        e4 = self._e4
        nb = len(self.blocks)
        jb = jac @ e4
        hess = jb.T @ jb + 1e-8 * np.eye(4 * nb)
        grad = jb.T @ r0 + e4.T @ c
        # constraints, per block: every interval of a block must satisfy them
        ub = u_bar.T.ravel()
        lbx = np.full(4 * nb, -np.inf)
        ubx = np.full(4 * nb, np.inf)
        sums = np.zeros(2 * nb) + np.inf
        for k in range(n):
            bk = self._owner[k]
            lbx[4 * bk:4 * bk + 4] = np.maximum(lbx[4 * bk:4 * bk + 4], -u_bar[:, k])
            ubx[4 * bk:4 * bk + 4] = np.minimum(ubx[4 * bk:4 * bk + 4], 1.0 - u_bar[:, k])
            sums[2 * bk] = min(sums[2 * bk], 1.0 - u_bar[0, k] - u_bar[1, k])
            sums[2 * bk + 1] = min(sums[2 * bk + 1], 1.0 - u_bar[2, k] - u_bar[3, k])
        a_rows, lba, uba = [], [], []
        sel = np.zeros((2 * nb, 4 * nb))
        for bk in range(nb):
            sel[2 * bk, 4 * bk] = sel[2 * bk, 4 * bk + 1] = 1.0
            sel[2 * bk + 1, 4 * bk + 2] = sel[2 * bk + 1, 4 * bk + 3] = 1.0
        a_rows.append(sel)
        lba.append(np.full(2 * nb, -np.inf))
        uba.append(sums)
        for i, (lo, hi) in ((0, (self._th_lo, self._th_hi)), (2, (self._p_lo, self._p_hi)),
                            (3, (self._p_lo, self._p_hi))):
            a_rows.append(g[:, i, :] @ e4)
            lba.append(lo - xs[i])
            uba.append(hi - xs[i])
        amat = np.vstack(a_rows)
        lba, uba = np.concatenate(lba), np.concatenate(uba)
        # a state bound that is already violated at the linearisation point is relaxed to it
        lba = np.minimum(lba, 0.0)
        uba = np.maximum(uba, 0.0)
        sol = self._qp(h=hess, g=grad, a=amat, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        st = self._qp.stats()
        du = e4 @ np.array(sol["x"]).ravel()
        if not st.get("success", False) or not np.all(np.isfinite(du)):
            return self._fail(f"QP (qpOASES) failed: {st.get('return_status', '?')}", t0)
        u_new = np.clip(ub + du, 0.0, 1.0).reshape(n, 4).T
        w_new = M @ u_new + H0[:, None]
        x_pred = np.c_[x_init, xs + np.einsum("kij,j->ik", g, du)]
        cost = 0.5 * float(np.sum((r0 + jac @ du) ** 2)) + float(c @ du)
        return OcpSolution(x_pred, np.clip(w_new, 0, 1), cost, "rti step", True, 1,
                           time.perf_counter() - t0, {"u": u_new})

    def _fill_flows(self, xk):
        if not hasattr(self, "_flows"):
            model = build_model(smooth=True)
            x = ca.SX.sym("x", 4)
            pv = ca.DM(self._pv)
            f = ca.Function("fill_flows", [x], [ca.vertcat(
                model.supply_flow(x, ca.DM([1, 0, 0, 0, 0, 0]), pv),
                model.supply_flow(x, ca.DM([0, 0, 0, 1, 0, 0]), pv))])
            self._flows = f.map(self.s.n)
        return self._flows(xk)

    def _fail(self, reason, t0):
        n = self.s.n
        return OcpSolution(np.full((4, n + 1), np.nan), np.full((6, n), np.nan), np.inf,
                           reason, False, 0, time.perf_counter() - t0, {})


def solve_gauss_newton(ocp, x_init, theta_ref_deg, max_iter=30, tol=1e-6, w_prev=HOLD):
    """The relaxed OCP solved to convergence by Gauss-Newton SQP: RTI steps repeated.

    ``ocp`` is an :class:`RtiOCP` built with ``blocks=[1] * N`` (every interval free), so it
    is the same problem as :class:`~mpc.ocp.RelaxedOCP`; full steps, stopping when the input
    update is below ``tol``. Returns the :class:`~mpc.ocp.OcpSolution` of the last step
    (its ``status`` says whether it converged) with the number of iterations.
    """
    t0 = time.perf_counter()
    warm, sol = None, None
    for it in range(1, max_iter + 1):
        sol = ocp.solve(x_init, theta_ref_deg, w_prev, warm)
        if not sol.success:
            break
        u_new = sol.raw["u"]
        step = np.max(np.abs(u_new - warm["u"])) if warm is not None else np.inf
        warm = {"u": u_new}
        if step < tol:
            sol.status, sol.iterations = "converged", it
            break
    else:
        sol.status, sol.iterations = f"not converged after {max_iter} Gauss-Newton steps", max_iter
    sol.success = sol.success and sol.status == "converged"
    sol.solve_time_s = time.perf_counter() - t0
    return sol
