import casadi as ca
import numpy as np
import pytest

from pam_casadi import valve

C, B = 2.6167e-9, 0.433


def q(p_up, p_down, t_up=293.15):
    return valve.flow_numeric(p_up, p_down, C, B, 293.15, t_up)


def test_choked_flow_by_hand():
    # ratio 101.325/649.325 = 0.156 < b: q = C p_up sqrt(T0/T1)
    assert q(649325.0, 101325.0) == pytest.approx(C * 649325.0, rel=1e-12)
    assert q(649325.0, 101325.0, t_up=313.15) == pytest.approx(
        C * 649325.0 * np.sqrt(293.15 / 313.15), rel=1e-12)


def test_subsonic_flow_by_hand():
    p_up, r = 7e5, 0.7
    expected = C * p_up * np.sqrt(1 - ((r - B) / (1 - B)) ** 2)
    assert q(p_up, r * p_up) == pytest.approx(expected, rel=1e-12)


def test_continuous_at_critical_ratio_and_laminar_start():
    p_up = 5e5
    for r0 in (B, valve.LAMINAR_RATIO):
        lo, hi = q(p_up, (r0 - 1e-9) * p_up), q(p_up, (r0 + 1e-9) * p_up)
        assert hi == pytest.approx(lo, rel=1e-5)
    assert q(p_up, p_up) == 0.0


def test_flow_decreases_with_downstream_pressure():
    r = np.linspace(0, 1, 2001)
    flows = q(np.full_like(r, 5e5), r * 5e5)
    assert np.all(np.diff(flows) <= 1e-12)


def test_derivative_finite_at_equal_pressures_and_antisymmetric():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    f = valve.signed_flow(a, b, C, B, 293.15, 293.15)
    jac = ca.Function("j", [a, b], [ca.jacobian(f, ca.vertcat(a, b))])
    fun = ca.Function("f", [a, b], [f])
    for p in (1.2e5, 5e5, 7e5):
        for d in (0.0, 1.0, -1.0, 50.0, -50.0):
            j = np.array(jac(p + d, p)).ravel()
            assert np.all(np.isfinite(j))
        assert float(fun(p + 100, p)) == pytest.approx(-float(fun(p, p + 100)), rel=1e-12)
    # slope through zero is continuous (same from both sides)
    left = float(jac(5e5 - 1e-3, 5e5)[0])
    right = float(jac(5e5 + 1e-3, 5e5)[0])
    assert left == pytest.approx(right, rel=1e-4)
