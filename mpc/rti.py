"""Real-time iteration: one Gauss-Newton SQP step per sample on a condensed QP.

The problem is the :class:`mpc.ocp.OcpDescription` that :class:`mpc.ocp.RelaxedOCP` solves
as an NLP (same dynamics, residuals, air term, bounds and reference check), written with
four inputs per interval ``u = [fill1, exhaust1, fill2, exhaust2]`` (hold = 1 - fill -
exhaust, ``w = M u + h``). Each sample:

1. simulate the controller model along the shifted previous inputs ``u_bar`` and get the
   stage Jacobians ``A_k = dF/dx``, ``B_k = dF/du`` in one CasADi ``mapaccum`` call;
2. condense: ``dx_k = sum_{j<k} G_{k,j} du_j`` with ``G_{k+1,j} = A_k G_{k,j}``,
   ``G_{j+1,j} = B_j`` (the initial state is measured, so ``dx_0 = 0``);
3. Gauss-Newton: the tracking, terminal and switching residuals of the description are
   linearised by CasADi, ``r ~ r0 + J du`` (``J = dr/dx G + dr/du``), the air term to first
   order, ``a ~ a0 + c' du`` (``c = da/du + G' da/dx``); the QP

       min  du' (J'J) du + (2 J'r0 + c)' du      (the cost J to second order, GN Hessian)

   subject to ``0 <= u_bar + du <= 1``, ``fill + exhaust <= 1`` and the angle and pressure
   bounds (linear in ``du`` through ``G``) is solved with qpOASES (dense, 4N variables);
4. take the full step. A QP failure is reported as such (the controller then holds).

Move blocking (``blocks``, default 5 single intervals then blocks of 5) keeps the QP at 36
variables for the 25-interval horizon: the input of interval k is that of its block. The
first intervals, the ones the controller applies, stay free.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._types import Disturbance, FloatArray, Warm
from .ocp import HOLD, OcpDescription, OcpSettings, OcpSolution, params_of

if TYPE_CHECKING:
    from pam_casadi.model import ActuatorModel
    from pam_casadi.params import ParameterSet

# w (6) = M u (4) + h, per valve [fill, hold, exhaust] = [f, 1 - f - e, e]
_M1 = np.array([[1.0, 0.0], [-1.0, -1.0], [0.0, 1.0]])
M = np.zeros((6, 4))
M[:3, :2] = _M1
M[3:, 2:] = _M1
H0 = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])


class RtiOCP:
    """Drop-in for :class:`~mpc.ocp.RelaxedOCP` in the closed loop: one SQP step per call.

    Parameters
    ----------
    params : ParameterSet or ActuatorModel
        The controller's model.
    settings : OcpSettings
    blocks : list of int, optional
        Move blocking: the number of intervals in each block (sum N).
    """

    problem: OcpDescription
    params: ParameterSet
    s: OcpSettings
    blocks: list[int]
    _owner: NDArray[np.int_]
    _e4: FloatArray
    _qp: ca.Function
    _chain: ca.Function
    _stage_terms: ca.Function
    _terminal: ca.Function
    _switching: ca.Function
    _switching_jac: FloatArray

    def __init__(self, params: ActuatorModel | ParameterSet, settings: OcpSettings | None = None,
                 blocks: Sequence[int] | None = None) -> None:
        self.problem = OcpDescription(params_of(params), settings)
        self.params, self.s = self.problem.params, self.problem.s
        n = self.s.n
        self.blocks = _default_blocks(n) if blocks is None else list(blocks)
        if sum(self.blocks) != n or min(self.blocks) < 1:
            raise ValueError(f"blocks {self.blocks} must be positive and sum to N = {n}")
        nb = len(self.blocks)
        self._owner = np.repeat(np.arange(nb), self.blocks)   # block of each interval
        e = np.zeros((n, nb))
        e[np.arange(n), self._owner] = 1.0
        self._e4 = np.asarray(np.kron(e, np.eye(4)), float)  # (4n x 4nb)
        self._build_functions()
        nv, nc = 4 * nb, 2 * nb + 3 * n
        self._qp = ca.conic("rti_qp", "qpoases",
                            {"h": ca.Sparsity.dense(nv, nv), "a": ca.Sparsity.dense(nc, nv)},
                            {"printLevel": "none", "error_on_fail": False, "sparse": False})

    def _build_functions(self) -> None:
        """The description's terms and their Jacobians as CasADi functions of ``(x, u)``."""
        pr, n = self.problem, self.s.n
        x, u, ref = ca.SX.sym("x", 4), ca.SX.sym("u", 4), ca.SX.sym("ref")
        d = ca.SX.sym("d", pr.disturbances.n_d)
        w = ca.mtimes(ca.DM(M), u) + ca.DM(H0)
        xn = pr.step_d(x, w, d)
        stage = ca.Function("rti_stage", [x, u, d],
                            [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])
        self._chain = stage.mapaccum("rti_chain", n, [0], [0])
        rs, air = pr.stage_residual(x, ref), pr.air_d(x, w, d)
        self._stage_terms = ca.Function(
            "rti_stage_terms", [x, u, ref, d],
            [rs, ca.jacobian(rs, x), air, ca.jacobian(air, x), ca.jacobian(air, u)]).map(n)
        rt = pr.terminal_residual(x, ref)
        self._terminal = ca.Function("rti_terminal", [x, ref], [rt, ca.jacobian(rt, x)])
        us, w_prev = ca.SX.sym("U", 4, n), ca.SX.sym("w_prev", 6)
        ws = ca.mtimes(ca.DM(M), us) + ca.repmat(ca.DM(H0), 1, n)
        rw = ca.vertcat(*[pr.switch_residual(ws[:, k], w_prev if k == 0 else ws[:, k - 1])
                          for k in range(n)])
        u_flat = ca.vec(us)
        self._switching = ca.Function("rti_switching", [u_flat, w_prev], [rw])
        # the switching residual is linear in u: its Jacobian is a constant, taken once
        d_rw = ca.jacobian(rw, u_flat)
        assert not ca.depends_on(d_rw, ca.vertcat(u_flat, w_prev))
        self._switching_jac = np.array(ca.Function("rti_switching_jac", [], [d_rw])()["o0"])

    # -- interface shared with RelaxedOCP ---------------------------------------------------
    def reference(self, theta_ref_deg: float | ArrayLike) -> FloatArray:
        """See :meth:`mpc.ocp.OcpDescription.reference`."""
        return self.problem.reference(theta_ref_deg)

    def simulate(self, x_init: ArrayLike, w: ArrayLike,
                 disturbance: Disturbance = None) -> FloatArray:
        """See :meth:`mpc.ocp.OcpDescription.simulate`."""
        return self.problem.simulate(x_init, w, disturbance)

    def shift(self, solution: OcpSolution) -> Warm:
        """Warm start for the next sample: drop the first interval, repeat the last one."""
        u = solution.raw["u"]
        return {"u": np.c_[u[:, 1:], u[:, -1:]]}

    def condensed_qp(self, x_init: ArrayLike, theta_ref_deg: float | ArrayLike,
                     w_prev: ArrayLike = HOLD, u_bar: ArrayLike | None = None,
                     disturbance: Disturbance = None) -> dict[str, Any] | None:
        """The Gauss-Newton QP in ``du`` at the linearisation point ``u_bar`` (4 x N), with
        the disturbances ``disturbance`` (default the model's own) in the dynamics.

        Returns
        -------
        dict or None
            ``qp`` (the ``conic`` arguments h, g, a, lba, uba, lbx, ubx over the block
            variables), ``jac``, ``r0`` (residuals), ``c`` (air gradient), ``air0``, ``g``
            (the condensing matrices, N x 4 x 4N: ``dx_{k+1} = g[k] du``), ``x_bar``
            (4 x N states at k = 1..N), ``u_bar``; None if the linearisation is not finite.
        """
        n = self.s.n
        ref = self.reference(theta_ref_deg)
        u_bar = np.zeros((4, n)) if u_bar is None else np.asarray(u_bar, float)
        x_init = np.asarray(x_init, float)
        dv = np.tile(self.problem.disturbances.of(disturbance)[:, None], (1, n))
        xs, a_all, b_all = (np.array(v) for v in self._chain(x_init, u_bar, dv))
        if not np.all(np.isfinite(xs)):
            return None
        g = condense(a_all.reshape(4, n, 4).transpose(1, 0, 2),
                     b_all.reshape(4, n, 4).transpose(1, 0, 2))
        jac, r0, c, air0 = self._linearised_cost(x_init, xs, u_bar, ref, w_prev, g, dv)
        e4 = self._e4
        jb = jac @ e4
        qp = {"h": 2.0 * jb.T @ jb + 1e-8 * np.eye(e4.shape[1]), "g": 2.0 * jb.T @ r0 + e4.T @ c,
              **self._constraints(xs, u_bar, g)}
        return {"qp": qp, "jac": jac, "r0": r0, "c": c, "air0": air0, "g": g, "x_bar": xs,
                "u_bar": u_bar}

    def _linearised_cost(self, x_init: FloatArray, xs: FloatArray, u_bar: FloatArray,
                         ref: FloatArray, w_prev: ArrayLike, g: FloatArray,
                         dv: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """Residuals ``r0`` and their condensed Jacobian ``J`` (tracking k = 0..N-1,
        terminal, switching, in that order), the air term ``a0`` and its condensed gradient
        ``c``, all from the description's expressions (CasADi Jacobians)."""
        n = self.s.n
        x_k = np.c_[x_init, xs[:, :-1]]                    # states at k = 0..N-1
        rs, drs, air, dair_x, dair_u = (np.array(v) for v in
                                        self._stage_terms(x_k, u_bar, ref[:n], dv))
        gx = np.r_[np.zeros((1, 4, 4 * n)), g[:-1]]        # dx_k / du, k = 0..N-1
        rt, drt = (np.array(v) for v in self._terminal(xs[:, -1], ref[n]))
        rw = np.array(self._switching(u_bar.ravel(order="F"), np.asarray(w_prev, float)))
        jac = np.vstack([np.einsum("ki,kij->kj", drs.reshape(n, 4), gx), drt @ g[-1],
                         self._switching_jac])
        r0 = np.r_[rs.ravel(), rt.ravel(), rw.ravel()]
        c = dair_u.reshape(n, 4).ravel() + np.einsum("ki,kij->j", dair_x.reshape(n, 4), gx)
        return jac, r0, c, float(np.sum(air))

    def _constraints(self, xs: FloatArray, u_bar: FloatArray,
                     g: FloatArray) -> dict[str, FloatArray]:
        """Bounds of the QP in the block variables: inputs in [0, 1], fill + exhaust <= 1
        per valve, and the description's state bounds linearised through ``g`` (a bound
        already violated at the linearisation point is relaxed to it)."""
        n, nb, e4 = self.s.n, len(self.blocks), self._e4
        lbx = np.full(4 * nb, -np.inf)
        ubx = np.full(4 * nb, np.inf)
        sums = np.full(2 * nb, np.inf)
        for k in range(n):  # every interval of a block must satisfy them
            bk = self._owner[k]
            lbx[4 * bk:4 * bk + 4] = np.maximum(lbx[4 * bk:4 * bk + 4], -u_bar[:, k])
            ubx[4 * bk:4 * bk + 4] = np.minimum(ubx[4 * bk:4 * bk + 4], 1.0 - u_bar[:, k])
            sums[2 * bk] = min(sums[2 * bk], 1.0 - u_bar[0, k] - u_bar[1, k])
            sums[2 * bk + 1] = min(sums[2 * bk + 1], 1.0 - u_bar[2, k] - u_bar[3, k])
        sel = np.kron(np.eye(2 * nb), [[1.0, 1.0]])      # fill + exhaust of each valve
        rows, lba, uba = [sel], [np.full(2 * nb, -np.inf)], [sums]
        x_lo, x_hi = self.problem.x_lo, self.problem.x_hi
        for i in (0, 2, 3):                               # theta, p1, p2 (omega is free)
            rows.append(g[:, i, :] @ e4)
            lba.append(x_lo[i] - xs[i])
            uba.append(x_hi[i] - xs[i])
        return {"a": np.vstack(rows), "lba": np.minimum(np.concatenate(lba), 0.0),
                "uba": np.maximum(np.concatenate(uba), 0.0), "lbx": lbx, "ubx": ubx}

    def solve(self, x_init: ArrayLike, theta_ref_deg: float | ArrayLike, w_prev: ArrayLike = HOLD,
              warm: Warm | None = None, disturbance: Disturbance = None) -> OcpSolution:
        """One real-time iteration from state ``x_init`` (SI): the QP of
        :meth:`condensed_qp` at the warm start's inputs (default all valves holding), full
        step, with the disturbances ``disturbance`` (default the model's own). Returns an
        :class:`~mpc.ocp.OcpSolution` (predicted states linearised)."""
        t0 = time.perf_counter()
        n = self.s.n
        lin = self.condensed_qp(x_init, theta_ref_deg, w_prev,
                                None if warm is None else warm["u"], disturbance)
        if lin is None:
            return self._fail("linearisation not finite", t0)
        sol = self._qp(**lin["qp"])
        st = self._qp.stats()
        du = self._e4 @ np.array(sol["x"]).ravel()
        if not st.get("success", False) or not np.all(np.isfinite(du)):
            return self._fail(f"QP (qpOASES) failed: {st.get('return_status', '?')}", t0)
        u_new = np.clip(lin["u_bar"].ravel(order="F") + du, 0.0, 1.0).reshape(n, 4).T
        w_new = M @ u_new + H0[:, None]
        x_pred = np.c_[np.asarray(x_init, float), lin["x_bar"] + np.einsum("kij,j->ik",
                                                                          lin["g"], du)]
        cost = float(np.sum((lin["r0"] + lin["jac"] @ du) ** 2)) + lin["air0"] + lin["c"] @ du
        return OcpSolution(x_pred, np.clip(w_new, 0, 1), cost, "rti step", True, 1,
                           time.perf_counter() - t0, {"u": u_new, "du": du})

    def _fail(self, reason: str, t0: float) -> OcpSolution:
        n = self.s.n
        return OcpSolution(np.full((4, n + 1), np.nan), np.full((6, n), np.nan), np.inf,
                           reason, False, 0, time.perf_counter() - t0, {})


def _default_blocks(n: int) -> list[int]:
    """Move blocking: 5 single intervals, then blocks of 5 (the rest in a last block)."""
    first = min(5, n)
    rest = n - first
    return [1] * first + [5] * (rest // 5) + ([rest % 5] if rest % 5 else [])


def condense(a: FloatArray, b: FloatArray) -> FloatArray:
    """Condensing matrices of ``dx_{k+1} = A_k dx_k + B_k du_k`` with ``dx_0 = 0``.

    Parameters
    ----------
    a, b : numpy.ndarray
        ``A_k`` and ``B_k`` stacked (N x 4 x 4 each).

    Returns
    -------
    numpy.ndarray
        ``G`` (N x 4 x 4N) with ``dx_{k+1} = G[k] du``: ``G[k] = A_k G[k-1]`` plus ``B_k``
        in the columns of ``du_k``.
    """
    n = a.shape[0]
    g = np.zeros((n, 4, 4 * n))
    g[0, :, 0:4] = b[0]
    for k in range(1, n):
        g[k] = a[k] @ g[k - 1]
        g[k, :, 4 * k:4 * k + 4] = b[k]
    return g


def solve_gauss_newton(ocp: RtiOCP, x_init: ArrayLike, theta_ref_deg: float | ArrayLike,
                       max_iter: int = 30, tol: float = 1e-6, w_prev: ArrayLike = HOLD,
                       disturbance: Disturbance = None) -> OcpSolution:
    """The relaxed OCP solved to convergence by Gauss-Newton SQP: RTI steps repeated.

    ``ocp`` is an :class:`RtiOCP` built with ``blocks=[1] * N`` (every interval free), so it
    is the same problem as :class:`~mpc.ocp.RelaxedOCP`; full steps, stopping when the input
    update is below ``tol``. Returns the :class:`~mpc.ocp.OcpSolution` of the last step
    (its ``status`` says whether it converged) with the number of iterations.
    """
    t0 = time.perf_counter()
    warm: Warm | None = None
    sol: OcpSolution | None = None
    for it in range(1, max_iter + 1):
        sol = ocp.solve(x_init, theta_ref_deg, w_prev, warm, disturbance)
        if not sol.success:
            break
        u_new = sol.raw["u"]
        step = np.max(np.abs(u_new - warm["u"])) if warm is not None else np.inf
        warm = {"u": u_new}
        if step < tol:
            sol.status, sol.iterations = "converged", it
            break
    else:
        if sol is None:
            raise ValueError(f"max_iter must be at least 1, got {max_iter}")
        sol.status, sol.iterations = f"not converged after {max_iter} Gauss-Newton steps", max_iter
    assert sol is not None  # set by the first iteration
    sol.success = sol.success and sol.status == "converged"
    sol.solve_time_s = time.perf_counter() - t0
    return sol
