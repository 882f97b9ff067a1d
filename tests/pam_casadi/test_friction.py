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
