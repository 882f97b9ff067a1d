"""The joint's friction (``pam_casadi.actuator.friction_torque``): Coulomb by default, the
Tustin-form Stribeck law with its excess, checked against the closed form written here."""
import math

import casadi as ca
import numpy as np
import pytest

from pam_casadi import default_parameters
from pam_casadi.actuator import friction_torque
from pam_casadi.measurement import named


def torque(params, omega):
    f = ca.Function("tf", [(p := ca.SX.sym("p", len(params.vector()))), (w := ca.SX.sym("w"))],
                    [friction_torque(w, named(p))])
    return np.array([float(f(params.vector(), o)) for o in np.atleast_1d(omega)])


def tustin(omega, t_c, t_b, w_s, w_f):
    return (t_c + t_b * math.exp(-abs(omega) / w_s)) * math.tanh(omega / w_f)


@pytest.fixture(scope="module")
def stribeck():
    return default_parameters().replace(friction_nm=1.2, friction_breakaway_nm=0.8,
                                        friction_stribeck_speed_rad_s=0.1,
                                        friction_speed_rad_s=0.01)


def test_default_is_coulomb_alone():
    p = default_parameters().replace(friction_nm=1.5)
    w = np.linspace(-2, 2, 41)
    assert p["friction_breakaway_nm"] == 0.0
    assert np.allclose(torque(p, w), 1.5 * np.tanh(w / p["friction_speed_rad_s"]),
                       rtol=0, atol=1e-12)


def test_matches_the_closed_form(stribeck):
    w = np.r_[-np.geomspace(3, 1e-3, 25), 0.0, np.geomspace(1e-3, 3, 25)]
    ref = [tustin(o, 1.2, 0.8, 0.1, 0.01) for o in w]
    assert np.allclose(torque(stribeck, w), ref, rtol=1e-12, atol=1e-12)


def test_static_above_sliding_and_odd(stribeck):
    # just past the presliding range the friction is near its static level T_c + T_b;
    # fast it falls to the sliding level T_c; it opposes the motion either way
    near_rest = torque(stribeck, 0.05)[0]
    fast = torque(stribeck, 2.0)[0]
    assert 1.2 + 0.8 * 0.55 < near_rest <= 2.0
    assert abs(fast - 1.2) < 1e-6
    w = np.geomspace(1e-4, 3, 30)
    assert np.allclose(torque(stribeck, -w), -torque(stribeck, w), atol=1e-12)
    assert np.all(torque(stribeck, w) * w > 0)  # dissipative: T_f omega >= 0


def test_steep_friction_takes_the_stiff_trace_integrator(stribeck):
    """A friction sign this steep (rate 1.75e3 /s) switches the trace maps to BDF; both
    integrators give the restarted simulator's trace and the same sensitivities."""
    from pam_casadi import Simulator, ValveSchedule
    from pam_casadi.actuator import friction_rate, initial_state
    from pam_casadi.params import NAMES
    from pam_casadi.simulate import STIFF_FRICTION_RATE, is_stiff, trace_function
    assert not is_stiff(default_parameters())
    assert float(friction_rate(stribeck)) == pytest.approx(2.0 / (0.01 * stribeck["J_kgm2"]))
    assert is_stiff(stribeck) and is_stiff(stribeck.vector())
    assert float(friction_rate(stribeck)) > STIFF_FRICTION_RATE
    sched = ValveSchedule([0.0, 0.2, 0.45, 0.7], [1, 0, -1, 0], [-1, 0, 1, 0])
    t = np.arange(0, 1.2001, 0.01)
    ref = Simulator("cvodes", dt_out=0.01, reltol=1e-10, abstol=1e-8).simulate(
        sched, 1.2, None, stribeck)
    assert np.ptp(ref.y["theta_deg"]) > 5.0   # the arm moves and sticks: friction acts
    p = ca.MX.sym("p", len(NAMES))
    cols = [NAMES.index(n) for n in ("friction_nm", "friction_breakaway_nm")]
    out = {}
    for stiff in (False, True):
        f = trace_function(sched, t, initial_state(stribeck), stiff=stiff)
        y = np.array(f(stribeck.vector()))
        # both reach 5e-6 deg and 2e-5 kPa at these tolerances (1e-9 / 1e-7)
        assert np.max(np.abs(y[0] - ref.y["theta_deg"])) < 2e-5
        assert np.max(np.abs(y[1] - ref.y["p1_kpa"])) < 1e-4
        jac = ca.Function("j", [p], [ca.jacobian(f(p), p)[:, cols]])
        out[stiff] = np.array(jac(stribeck.vector()))
    scale = np.max(np.abs(out[False]))
    assert np.max(np.abs(out[True] - out[False])) < 2e-6 * scale   # reaches 3.5e-7
