"""Static force hysteresis: the hysteresis states driven by the muscle's pressure
(:func:`pam_casadi.actuator.hysteresis_rate` with ``hysteresis_pressure_driven = 1``).

Checked against the Dahl model's closed form for a monotone pressure change, written here:
``dz/dp = (H - z sign(dp)) / w`` gives ``z = sign(dp) H + (z0 - sign(dp) H) exp(-|dp| / w)``;
and for the reversal shape ``beta = 0.5``: after a reversal at ``z = -H`` the force rises
elastically, ``z = -H + H dp / w``, until it crosses 0 (``dp = w``), then loads as Dahl's,
``z = H (1 - exp(-(dp - w) / w))``.
"""
import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pam_casadi import default_parameters
from pam_casadi.actuator import _P_DOT_SMOOTH as P_DOT_SMOOTH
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


@pytest.mark.parametrize("beta, slope", [(1.0, 2.0), (0.5, 1.0), (0.25, 0.5)])
def test_the_reversal_shape_sets_the_slope_after_a_reversal_only(branch, beta, slope):
    """Right after a reversal (z = -H, pressure rising) the slope is ``(1 + (2 beta - 1))
    H / w``; while loading (z = H / 2, rising) it is ``H / (2 w)`` whatever beta."""
    pv = branch.replace(hysteresis_beta=beta).vector()
    rate = 1e5
    assert float(RATE(-H, 0.0, rate, pv)) == pytest.approx(slope * H / W * rate, rel=1e-6,
                                                           abs=1e-6)
    assert float(RATE(H / 2, 0.0, rate, pv)) == pytest.approx(0.5 * H / W * rate, rel=1e-6)


@pytest.mark.parametrize("dp", [0.5 * W, W, 2.5 * W])
def test_half_beta_rises_elastically_after_a_reversal_then_loads(branch, dp):
    prm = branch.replace(hysteresis_beta=0.5)
    rate = 1e5
    z = _run(prm, -H, rate, dp / rate)
    expected = -H + H * dp / W if dp <= W else H * (1 - np.exp(-(dp - W) / W))
    assert z == pytest.approx(expected, rel=1e-4, abs=1e-3)


@pytest.mark.parametrize("beta", [pytest.param(0.25, marks=pytest.mark.slow), 0.5,
                                  pytest.param(1.0, marks=pytest.mark.slow)])
@pytest.mark.parametrize("speed", [1e5, 300.0])
def test_the_branch_force_never_leaves_its_amplitude(branch, beta, speed):
    """Over random pressure reversals |z| stays within H for every reversal shape in the
    parameter's range; at pressure rates under the smooth |dp/dt|'s scale (1 kPa/s) the
    smoothing lets it creep, at most to Dahl's ``H / tanh(rate / scale)``, and no shape
    runs away."""
    pv = branch.replace(hysteresis_beta=beta).vector()
    rng = np.random.default_rng(3)
    z = 0.0
    for _ in range(30):
        rate = rng.choice([-1, 1]) * speed
        sol = solve_ivp(lambda t, y, rate=rate: [float(RATE(y[0], 0.0, rate, pv))],
                        (0, rng.uniform(0.02, 1.0) * 1e5 / speed), [z], rtol=1e-9,
                        atol=1e-9)
        z = sol.y[0, -1]
        assert np.max(np.abs(sol.y[0])) <= H / np.tanh(speed / P_DOT_SMOOTH) * (1 + 1e-6)
