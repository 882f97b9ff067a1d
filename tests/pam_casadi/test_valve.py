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


def _q_m(p_up, p_down, m):
    return valve.flow_numeric(p_up, p_down, C, B, 293.15, 293.15, m=m)


@pytest.mark.parametrize("r", [0.5, 0.7, 0.9, 0.99])
def test_subsonic_index_by_hand(r):
    """ISO 6358-2's subsonic index m: phi = [1 - ((r - b) / (1 - b))^2]^m."""
    p_up = 6e5
    for m in (0.3, 0.5, 1.25):
        expected = C * p_up * (1 - ((r - B) / (1 - B)) ** 2) ** m
        assert _q_m(p_up, r * p_up, m) == pytest.approx(expected, rel=1e-12)


def test_subsonic_index_half_is_iso6358_1_bit_for_bit():
    r = np.linspace(0.0, 1.0, 4001)
    np.testing.assert_array_equal(_q_m(np.full_like(r, 5e5), r * 5e5, 0.5),
                                  q(np.full_like(r, 5e5), r * 5e5))


def test_larger_index_loses_flow_near_equal_pressures_only():
    p_up = 5e5
    assert _q_m(p_up, 0.2 * p_up, 1.2) == q(p_up, 0.2 * p_up)  # choked: no change
    for r in (0.6, 0.8, 0.95):
        assert _q_m(p_up, r * p_up, 1.2) < q(p_up, r * p_up)
    for m in (0.3, 1.2):  # continuous at b and at the laminar start, monotone
        for r0 in (B, valve.LAMINAR_RATIO):
            lo, hi = _q_m(p_up, (r0 - 1e-9) * p_up, m), _q_m(p_up, (r0 + 1e-9) * p_up, m)
            assert hi == pytest.approx(lo, rel=1e-5)
        rr = np.linspace(0, 1, 2001)
        assert np.all(np.diff(_q_m(np.full_like(rr, p_up), rr * p_up, m)) <= 1e-12)


def test_derivative_by_subsonic_index_finite_everywhere():
    a, m = ca.SX.sym("a"), ca.SX.sym("m")
    f = valve.signed_flow(a, 5e5, C, B, 293.15, 293.15, m=m)
    dm = ca.Function("d", [a, m], [ca.jacobian(f, m)])
    for p in (1e5, 3e5, 4.99e5, 5e5, 5.0001e5, 8e5):
        for mv in (0.5, 1.2):
            assert np.isfinite(float(dm(p, mv)))
    # by finite differences in the subsonic region
    h = 1e-6
    fn = ca.Function("f", [a, m], [f])
    fd = (float(fn(8e5, 1.2 + h)) - float(fn(8e5, 1.2 - h))) / (2 * h)
    assert float(dm(8e5, 1.2)) == pytest.approx(fd, rel=1e-5)
