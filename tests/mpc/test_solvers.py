"""The relaxed OCP's solvers against each other: RTI condensing against the same QP written
sparse, Gauss-Newton SQP against IPOPT, bonmin against enumeration."""
import itertools

import casadi as ca
import numpy as np
import pytest

from mpc import OcpSettings, RelaxedOCP, RtiOCP, solve_gauss_newton, solve_minlp
from mpc.ocp import HOLD
from mpc.rounding import weights_of
from mpc.rti import H0, M
from pam_casadi import initial_state
from pam_casadi.errors import PamError


def sparse_gauss_newton_qp(problem, x_init, ref, w_prev, u_bar):
    """The Gauss-Newton QP of ``problem`` at ``u_bar`` in the states *and* inputs, written
    directly from the description's functions (its own Jacobians, no condensing).

    Variables ``dx_1..dx_N``, ``du_0..du_{N-1}``; ``dx_{k+1} = A_k dx_k + B_k du_k``; cost
    ``sum ||r(x_bar + dx, u_bar + du)||^2`` (residuals affine in ``x``, ``w``) plus the air
    term to first order; bounds on ``u_bar + du``, fill + exhaust and the states.
    """
    n = problem.s.n
    w_bar = M @ u_bar + H0[:, None]
    x_bar = problem.simulate(x_init, w_bar)                  # 4 x N+1
    xs, ws = ca.SX.sym("x", 4), ca.SX.sym("w", 6)
    jac_f = ca.Function("step_jac", [xs, ws], [ca.jacobian(problem.step(xs, ws), xs),
                                          ca.jacobian(problem.step(xs, ws), ws)])
    air = problem.air(xs, ws)
    grad_air = ca.Function("grad_air", [xs, ws], [ca.jacobian(air, xs), ca.jacobian(air, ws)])
    dx = ca.SX.sym("dx", 4, n + 1)
    du = ca.SX.sym("du", 4, n)
    cons, lbg, ubg = [dx[:, 0]], [0.0] * 4, [0.0] * 4
    f = 0
    for k in range(n):
        a, b = (np.array(v) for v in jac_f(x_bar[:, k], w_bar[:, k]))
        cons.append(dx[:, k + 1] - a @ dx[:, k] - (b @ M) @ du[:, k])
        lbg += [0.0] * 4
        ubg += [0.0] * 4
        w_new = ca.mtimes(M, u_bar[:, k] + du[:, k]) + H0
        w_before = w_prev if k == 0 else ca.mtimes(M, u_bar[:, k - 1] + du[:, k - 1]) + H0
        f += ca.sumsqr(problem.stage_residual(x_bar[:, k] + dx[:, k], ref[k]))
        f += ca.sumsqr(problem.switch_residual(w_new, w_before))
        ga_x, ga_w = (np.array(v) for v in grad_air(x_bar[:, k], w_bar[:, k]))
        f += ca.mtimes(ga_x, dx[:, k]) + ca.mtimes(ga_w @ M, du[:, k])
        u_new = u_bar[:, k] + du[:, k]
        cons += [u_new, u_new[0] + u_new[1], u_new[2] + u_new[3]]
        lbg += [0.0] * 4 + [-np.inf] * 2
        ubg += [1.0] * 4 + [1.0] * 2
        xk1 = x_bar[:, k + 1] + dx[:, k + 1]
        cons += [xk1[0], xk1[2], xk1[3]]
        lbg += list(problem.x_lo[[0, 2, 3]])
        ubg += list(problem.x_hi[[0, 2, 3]])
    f += ca.sumsqr(problem.terminal_residual(x_bar[:, n] + dx[:, n], ref[n]))
    z = ca.vertcat(ca.vec(dx), ca.vec(du))
    solver = ca.qpsol("sparse_gn", "qpoases", {"x": z, "f": f, "g": ca.vertcat(*cons)},
                      {"printLevel": "none", "error_on_fail": True})
    sol = np.array(solver(lbg=lbg, ubg=ubg)["x"]).ravel()
    return sol[:4 * (n + 1)].reshape(n + 1, 4).T, sol[4 * (n + 1):].reshape(n, 4).T, x_bar


def test_condensed_qp_equals_the_sparse_qp(params, rng):
    rti = RtiOCP(params, OcpSettings(horizon_s=0.1), blocks=[1] * 5)
    x0 = initial_state(params)
    u_bar = rng.uniform(0.0, 0.4, (4, 5))  # a generic linearisation point, inside the bounds
    w_prev = np.r_[1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    ref = rti.reference(-10.0)
    lin = rti.condensed_qp(x0, ref, w_prev, u_bar)
    du_c = np.array(rti._qp(**lin["qp"])["x"]).ravel()
    assert rti._qp.stats()["success"]
    dx_s, du_s, x_bar = sparse_gauss_newton_qp(rti.problem, x0, ref, w_prev, u_bar)
    # the same linearisation point and the same step, in inputs and in states
    np.testing.assert_allclose(lin["x_bar"], x_bar[:, 1:], rtol=1e-10, atol=1e-6)
    np.testing.assert_allclose(du_c.reshape(5, 4).T, du_s, atol=1e-6)
    np.testing.assert_allclose(np.einsum("kij,j->ik", lin["g"], du_c) / [[1], [10], [1e5], [1e5]],
                               dx_s[:, 1:] / [[1], [10], [1e5], [1e5]], atol=1e-6)
    assert np.max(np.abs(du_c)) > 0.1  # a real step, not a trivial zero


@pytest.fixture(scope="module")
def accurate(params):
    s = OcpSettings(horizon_s=0.3, tol=1e-10)
    return RelaxedOCP(params, s), RtiOCP(params, s, blocks=[1] * s.n)


def test_gauss_newton_sqp_reaches_the_ipopt_optimum(accurate, params):
    ocp, gn_ocp = accurate
    x0 = initial_state(params)
    ip = ocp.solve(x0, -10.0)
    gn = solve_gauss_newton(gn_ocp, x0, -10.0, max_iter=100, tol=1e-9)
    assert ip.success and gn.success, (ip.status, gn.status)
    # same optimum: the weights within 1e-4, the cost within 1e-6 (relative); one cost,
    # so GN's own value of it agrees with the NLP's at its schedule
    np.testing.assert_allclose(gn.w, ip.w, atol=1e-4)
    j_gn, x_gn = ocp.cost(x0, -10.0, gn.w)
    assert j_gn == pytest.approx(ip.cost, rel=1e-6)
    assert gn.cost == pytest.approx(j_gn, rel=1e-8)
    np.testing.assert_allclose(gn.x, x_gn, rtol=1e-6, atol=1e-6)
    assert gn.iterations > 1


def test_both_schemes_refuse_a_nan_reference(accurate, params):
    for ocp in accurate:
        with pytest.raises(PamError, match="NaN"):
            ocp.solve(initial_state(params), np.r_[-10.0, np.nan, np.zeros(14)])

@pytest.mark.slow

def test_bonmin_finds_the_enumerated_optimum(params):
    ocp = RelaxedOCP(params, OcpSettings(horizon_s=0.06))  # 3 intervals: 9^3 schedules
    x0 = initial_state(params)
    costs = {c: ocp.cost(x0, -3.0, weights_of(c[:3], c[3:]))[0]
             for c in itertools.product([-1, 0, 1], repeat=6)}
    best = min(costs, key=costs.get)
    runner_up = sorted(costs.values())[1]
    assert runner_up - costs[best] > 0.1  # a unique optimum (an independent computation)
    m = solve_minlp(ocp, x0, -3.0, time_limit=60.0)
    assert m["success"], m["status"]
    np.testing.assert_array_equal(m["w"], weights_of(best[:3], best[3:]))
    assert m["cost"] == pytest.approx(costs[best], rel=1e-9)
    assert ocp.solve(x0, -3.0, HOLD).cost <= costs[best] + 1e-9  # the relaxation bounds it
