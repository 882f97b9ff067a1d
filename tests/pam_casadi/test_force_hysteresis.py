"""Static force hysteresis: the hysteresis states driven by the muscle's pressure
(:func:`pam_casadi.actuator.hysteresis_rate` with ``hysteresis_pressure_driven = 1``).

Checked against the Dahl model's closed form for a monotone pressure change, written here:
``dz/dp = (H - z sign(dp)) / w`` gives ``z = sign(dp) H + (z0 - sign(dp) H) exp(-|dp| / w)``.
"""
import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pam_casadi import default_parameters
from pam_casadi.actuator import hysteresis_rate
from pam_casadi.effects import EFFECTS, PlantEffects
from pam_casadi.params import symbols

H, W = 12.0, 2e4


def _rate():
    p, prm = symbols()
    z, kd, pd = ca.SX.sym("z"), ca.SX.sym("kd"), ca.SX.sym("pd")
    return ca.Function("zr", [z, kd, pd, p], [hysteresis_rate(z, kd, prm, pd)])


RATE = _rate()


@pytest.fixture(scope="module")
def branch():
    return default_parameters().replace(**EFFECTS["force_hysteresis"].changes([H]))


def _run(prm, z0, p_rate, t_end, k_rate=0.0):
    pv = prm.vector()
    sol = solve_ivp(lambda t, z: [float(RATE(z[0], k_rate, p_rate, pv))], (0, t_end), [z0],
                    rtol=1e-10, atol=1e-10)
    return sol.y[0, -1]


def test_the_effect_switches_the_states_to_the_pressure(branch):
    assert branch["hysteresis_pressure_driven"] == 1.0
    assert branch["hysteresis_n"] == H
    assert branch["hysteresis_p_width_pa"] == W
    assert PlantEffects({"force_hysteresis": [H]}).needs_hysteresis_states


def test_a_second_value_sets_the_build_up_width_in_kpa():
    """``force_hysteresis=H,w`` (N, kPa) sets the width; one value keeps the nominal one."""
    ch = EFFECTS["force_hysteresis"].changes([H, 7.5])
    assert ch["hysteresis_p_width_pa"] == 7.5e3 and ch["hysteresis_n"] == H
    assert "hysteresis_p_width_pa" not in EFFECTS["force_hysteresis"].changes([H])


@pytest.mark.parametrize("dp", [5e3, 2e4, 8e4])
def test_loading_and_unloading_follow_the_closed_form(branch, dp):
    rate = 1e5  # Pa/s, far above the smoothing scale of |dp/dt|
    up = _run(branch, 0.0, rate, dp / rate)
    assert up == pytest.approx(H * (1 - np.exp(-dp / W)), rel=1e-4)
    down = _run(branch, up, -rate, dp / rate)
    assert down == pytest.approx(-H + (up + H) * np.exp(-dp / W), rel=1e-4, abs=1e-6)


def test_holds_its_branch_at_fixed_pressure_and_contraction(branch):
    """The static part: once filled, the branch force stays while nothing moves, and the
    contraction does not drive it (an isometric test's plateaus keep their branch)."""
    z = _run(branch, 0.0, 1e5, 2.0)  # 200 kPa up: z at +H
    assert z == pytest.approx(H, rel=1e-3)
    assert _run(branch, z, 0.0, 10.0) == pytest.approx(z, rel=1e-12)
    assert _run(branch, z, 0.0, 1.0, k_rate=0.05) == pytest.approx(z, rel=1e-12)


def test_contraction_driven_by_default_ignores_the_pressure():
    nominal = default_parameters().replace(hysteresis_n=H)
    pv = nominal.vector()
    for z, kd in ((3.0, 0.02), (-5.0, -0.1)):
        assert float(RATE(z, kd, 3e5, pv)) == float(RATE(z, kd, 0.0, pv))
    assert _run(nominal, 0.0, 1e5, 2.0) == 0.0
