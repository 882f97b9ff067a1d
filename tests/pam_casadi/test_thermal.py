"""The thermal variant: each muscle's air temperature a state, heat exchange with the walls
(:func:`pam_casadi.muscle.thermal_rates`). Checked against closed forms of the ideal gas
written here, not taken from the model."""
import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pam_casadi import ActuatorModel, Simulator, default_parameters
from pam_casadi.muscle import GAMMA_AIR, closed_hold, muscle_volume, thermal_rates
from pam_casadi.params import symbols
from pam_casadi.schedule import ValveSchedule

PA = 101325.0


def _rates_function():
    """``(p, temp_rel, k, k_dot, q, p_vec) -> (dp/dt, dtemp_rel/dt)`` with one flow ``q``
    entering at the wall's temperature when positive."""
    p, prm = symbols()
    pa, tr, k, kd, q = (ca.SX.sym(n) for n in ("pa", "tr", "k", "kd", "q"))
    dp, dt = thermal_rates(pa, tr, k, kd, [(q, prm["T1_K"])], prm)
    vol = muscle_volume(k, prm)
    return (ca.Function("r", [pa, tr, k, kd, q, p], [dp, dt]),
            ca.Function("v", [k, p], [vol]))


RATES, VOLUME = _rates_function()


def _integrate(prm, x0, k, k_dot, q, t_end):
    pv = prm.vector()

    def rhs(t, y):
        dp, dt = RATES(y[0], y[1], k + k_dot * t, k_dot, q, pv)
        return [float(dp), float(dt)]
    sol = solve_ivp(rhs, (0, t_end), x0, rtol=1e-11, atol=[1e-6, 1e-12])
    return sol.y[:, -1]


def test_closed_rigid_muscle_cools_at_constant_density():
    """No flow, constant volume: P / T stays constant (ideal gas, fixed mass) and T
    relaxes to the wall's with the time constant tau."""
    prm = default_parameters().replace(heat_time_s=0.3)
    p_end, tr_end = _integrate(prm, [5e5, 0.2], 0.1, 0.0, 0.0, 0.6)
    assert tr_end == pytest.approx(0.2 * np.exp(-0.6 / 0.3), rel=1e-6)
    assert p_end / (1 + tr_end) == pytest.approx(5e5 / 1.2, rel=1e-9)


def test_adiabatic_fill_follows_the_energy_balance():
    """Slow heat exchange, constant volume, inflow at the wall's temperature T_w:
    ``m cv T = m0 cv T0 + cp T_w dm`` (first law), ``P = m R T / V``."""
    prm = default_parameters().replace(heat_time_s=100.0)
    k, q, t_end = 0.1, 2e-4, 0.05  # normal flow [m3/s] for 50 ms
    tw, t0 = prm["T1_K"], prm["T0_K"]
    v = float(VOLUME(k, prm.vector()))
    p_start, tr0 = 3e5, 0.0
    m0 = p_start * v / tw            # m R [J/K], at T_w
    dm = PA * q * t_end / t0         # R dm
    p_end, tr_end = _integrate(prm, [p_start, tr0], k, 0.0, q, t_end)
    # the heat lost over 50 ms at tau = 100 s is below 1e-3 of the temperature rise
    temp = (m0 * tw + GAMMA_AIR * tw * dm) / (m0 + dm)
    assert tw * (1 + tr_end) == pytest.approx(temp, rel=1e-3)
    assert p_end == pytest.approx((m0 + dm) * temp / v, rel=1e-3)


def test_adiabatic_compression_keeps_p_v_gamma():
    prm = default_parameters().replace(heat_time_s=1e4)
    pv = prm.vector()
    k0, k_dot, t_end = 0.05, 0.5, 0.2
    p_end, _ = _integrate(prm, [4e5, 0.0], k0, k_dot, 0.0, t_end)
    v0, v1 = float(VOLUME(k0, pv)), float(VOLUME(k0 + k_dot * t_end, pv))
    assert p_end * v1 ** GAMMA_AIR == pytest.approx(4e5 * v0 ** GAMMA_AIR, rel=1e-4)


def _exhaust_pulse(params, thermal, t_open=0.2, t_end=1.0):
    model = ActuatorModel(params, thermal=thermal)
    sim = Simulator(model=model, dt_out=1e-3)
    return sim.simulate(ValveSchedule.pulse(t_open), t_end)


def test_fast_heat_exchange_is_the_isothermal_model():
    prm = default_parameters().replace(heat_time_s=0.005)
    iso = _exhaust_pulse(prm, False)
    th = _exhaust_pulse(prm, True)
    assert th.x.shape[0] == 8 and np.max(np.abs(th.x[6:])) < 5e-3
    assert np.max(np.abs(th.y["theta_deg"] - iso.y["theta_deg"])) < 0.1
    assert np.max(np.abs(th.y["p2_kpa"] - iso.y["p2_kpa"])) < 2.0


def test_exhausted_muscle_cools_then_its_pressure_recovers():
    """The paper's remark: after a fast exhaust the pressure rises again at rest (the
    expanded air re-warms at constant volume); the isothermal model has no such rise."""
    prm = default_parameters().replace(heat_time_s=0.3)
    th = _exhaust_pulse(prm, True, t_open=0.1, t_end=2.0)
    iso = _exhaust_pulse(prm, False, t_open=0.1, t_end=2.0)
    t = th.t_s
    i_close = np.searchsorted(t, 0.1)
    # cooled, but less than an adiabatic expansion through the same pressure drop would
    adiabatic = (th.x[3][i_close] / th.x[3][0]) ** ((GAMMA_AIR - 1) / GAMMA_AIR) - 1
    assert adiabatic < th.x[7][i_close] < -0.01, (adiabatic, th.x[7][i_close])
    assert abs(th.x[7][-1]) < 0.01                        # back near the wall's temperature
    # from the valve closing to the end, muscle 2's pressure rises by more than the
    # isothermal model's (whose rise is the arm's motion alone) by about what re-warming
    # at constant volume gives, P |T - T_w| / T (the arm still moves: within a factor 1.5)
    rise_th = th.y["p2_kpa"][-1] - th.y["p2_kpa"][i_close]
    rise_iso = iso.y["p2_kpa"][-1] - iso.y["p2_kpa"][i_close]
    rewarm_kpa = th.x[3][i_close] * -th.x[7][i_close] / (1 + th.x[7][i_close]) / 1e3
    assert rewarm_kpa / 1.5 < rise_th - rise_iso < 1.5 * rewarm_kpa, (rise_th, rise_iso,
                                                                       rewarm_kpa)


def test_thermal_state_names_and_padding():
    m = ActuatorModel(thermal=True)
    assert m.n_x == 8 and m.hysteresis
    assert m.state_names[-2:] == ["temp1_rel", "temp2_rel"]
    x0 = m.initial_state()
    assert x0.shape == (8,) and np.all(x0[4:] == 0)


@pytest.mark.parametrize("tau,temp_rel,dt", [(0.4, 0.08, 0.3), (0.04, -0.05, 0.1),
                                             (2.0, 0.2, 0.02)])
def test_closed_hold_is_the_solution_of_the_rates(tau, temp_rel, dt):
    """With the valve closed, no leak and the muscle at rest, :func:`closed_hold` is the
    solution of :func:`thermal_rates` integrated to 1e-11 here."""
    prm = default_parameters().replace(heat_time_s=tau)
    end = _integrate(prm, [PA + 3e5, temp_rel], 0.1, 0.0, 0.0, dt)
    p, tr = closed_hold(PA + 3e5, temp_rel, dt, prm)
    assert float(p) == pytest.approx(end[0], rel=1e-9)
    assert float(tr) == pytest.approx(end[1], abs=1e-10)
