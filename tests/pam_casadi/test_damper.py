"""The damper law: eq. (5) by default, quadratic and asymmetric terms only remove energy."""
import casadi as ca
import numpy as np
import pytest

from pam_casadi import muscle
from pam_casadi.params import default_parameters


def _fd(k_dot, p_abs, params):
    return float(muscle.damper_force(ca.DM(k_dot), ca.DM(p_abs), params.values))


@pytest.mark.parametrize("k_dot", [-0.5, -0.01, 0.0, 0.02, 0.4])
def test_default_is_eq5(k_dot):
    prm = default_parameters("calibrated")
    assert prm["R_quad_m2s2"] == 0.0 and prm["R_exhaust_factor"] == 0.0
    p = 6.5e5
    assert _fd(k_dot, p, prm) == pytest.approx(-prm["R_m2s"] * p * k_dot, rel=1e-12, abs=1e-12)


def test_quadratic_term_grows_with_speed_squared_and_opposes_motion():
    prm = default_parameters("calibrated").replace(R_m2s=0.0, R_quad_m2s2=1e-3)
    p = 5e5
    f1, f2 = _fd(0.1, p, prm), _fd(0.2, p, prm)
    assert f1 < 0 and f2 < 0
    # |k_dot| k_dot: doubling the speed quadruples the force (smooth |.| at 1e-3 1/s)
    assert f2 / f1 == pytest.approx(4.0, rel=1e-3)
    assert _fd(-0.2, p, prm) == pytest.approx(-f2, rel=1e-12)


def test_exhaust_factor_acts_only_while_extending():
    base = default_parameters("calibrated")
    asym = base.replace(R_exhaust_factor=1.5)
    p = 4e5
    assert _fd(0.3, p, asym) == pytest.approx(_fd(0.3, p, base), rel=1e-12)
    assert _fd(-0.3, p, asym) == pytest.approx(2.5 * _fd(-0.3, p, base), rel=1e-12)


@pytest.mark.parametrize("kw", [{"R_quad_m2s2": 0.05}, {"R_exhaust_factor": 3.0},
                                {"R_exhaust_factor": -0.9}])
def test_damper_never_adds_energy(kw):
    prm = default_parameters("calibrated").replace(**kw)
    for k_dot in np.linspace(-1, 1, 41):
        assert _fd(k_dot, 3e5, prm) * k_dot <= 0.0


def test_json_round_trip_keeps_the_damper_law():
    from pam_casadi.params import parameters_from_json_dict
    prm = default_parameters("calibrated").replace(R_quad_m2s2=2e-3, R_exhaust_factor=0.4)
    back = parameters_from_json_dict(prm.to_dict())
    assert back["R_quad_m2s2"] == 2e-3 and back["R_exhaust_factor"] == 0.4
    # an older file without the keys means eq. (5)
    d = prm.to_dict()
    del d["R_quad_m2s2"], d["R_exhaust_factor"]
    old = parameters_from_json_dict(d)
    assert old["R_quad_m2s2"] == 0.0 and old["R_exhaust_factor"] == 0.0
