import casadi as ca
import numpy as np
import pytest

from pam_casadi import build_model, initial_state
from pam_casadi.actuator import code_to_weights


def test_code_weights_exact():
    for u, expected in ((-1, [0, 0, 1]), (0, [0, 1, 0]), (1, [1, 0, 0])):
        assert code_to_weights(u) == expected


def test_zero_net_torque_and_rest_in_initial_state(model, params):
    x0 = initial_state(params)
    dx = np.array(model.ode(x0, [0, 0], params.vector())).ravel()
    np.testing.assert_array_equal(dx, 0.0)
    y = np.array(model.outputs(x0, params.vector())).ravel()
    assert y[3] == pytest.approx(y[4])  # F1 == F2


def test_signs_match_table3(model, params):
    # exhausting muscle 2 drops p2, accelerates the arm to negative theta
    x0 = initial_state(params)
    x = np.array(model.ode(x0, [0, -1], params.vector())).ravel()
    assert x[3] < 0 and x[2] == 0
    x_moving = x0 + np.array([np.radians(-5), 0, 0, -100e3])
    dx = np.array(model.ode(x_moving, [0, 0], params.vector())).ravel()
    assert dx[1] < 0  # still driven towards negative angles
    y = np.array(model.outputs(x_moving, params.vector())).ravel()
    assert y[5] > params["k0"] > y[6]  # muscle 1 contracts, muscle 2 extends


def test_relaxed_equals_integer_at_vertices(model, params, rng):
    pv = params.vector()
    for _ in range(20):
        x = initial_state(params, *rng.uniform(0, 600, 2), rng.uniform(-30, 30))
        x[1] = rng.normal()
        u = rng.integers(-1, 2, 2)
        w = np.r_[code_to_weights(u[0]), code_to_weights(u[1])]
        np.testing.assert_array_equal(np.array(model.ode(x, u, pv)),
                                      np.array(model.ode_relaxed(x, w, pv)))


def test_damper_only_dissipates(model, params, rng):
    # while both muscles are taut the omega-dependent part of the torque is
    # -R (P1 + P2) r^2 omega / l0 (hand formula); a slack muscle (a muscle only pulls)
    # carries no damper force; either way the damper's power is never positive
    pv = params.vector()
    r, l0, big_r = params["r_m"], params["l0_m"], params["R_m2s"]
    taut = 0
    for _ in range(50):
        x = initial_state(params, *rng.uniform(0, 600, 2), rng.uniform(-40, 40))
        omega = rng.normal(scale=3)
        moving, still = x.copy(), x.copy()
        moving[1] = omega
        acc = lambda s: float(model.ode(s, [0, 0], pv)[1]) * params["J_kgm2"]  # noqa: E731
        t_damp = acc(moving) - acc(still)
        forces = [np.array(model.outputs(s, pv)).ravel()[3:5] for s in (moving, still)]
        if np.all(np.concatenate(forces) > 0):
            taut += 1
            assert t_damp == pytest.approx(-big_r * (x[2] + x[3]) * r ** 2 * omega / l0,
                                           rel=1e-9)
        assert t_damp * omega <= 1e-12
    assert taut >= 10  # the hand formula was checked on a fair share of the states


def test_closed_valves_conserve_air(model, params, rng):
    pv = params.vector()
    x, u = ca.SX.sym("x", 4), ca.DM([0, 0])
    c = model.air_content(x, pv)
    dc = ca.Function("dc", [x], [ca.jtimes(c, x, model.ode(x, u, pv))])
    for _ in range(20):
        xs = initial_state(params, *rng.uniform(0, 600, 2), rng.uniform(-40, 40))
        xs[1] = rng.normal(scale=3)
        rate = np.array(dc(xs)).ravel()
        scale = np.array(model.air_content(xs, pv)).ravel()
        np.testing.assert_allclose(rate / scale, 0.0, atol=1e-12)


def test_smooth_model_close_to_hard(params):
    hard, smooth = build_model(False), build_model(True)
    x = initial_state(params)
    x[1] = 1.0
    a = np.array(hard.ode(x, [0, -1], params.vector())).ravel()
    b = np.array(smooth.ode(x, [0, -1], params.vector())).ravel()
    np.testing.assert_allclose(a, b, rtol=1e-6)  # far from the limits they coincide
