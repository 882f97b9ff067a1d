"""The supply-line variant: the line's pressure a state, fed through an ISO 6358 inlet and
drawn by the filling valves (:func:`pam_casadi.actuator.line_rate`). Checked against the
inlet's defining balance, the conservation of air between line and muscle, and the inlet's
small-sag law (an orifice's flow grows with the square root of the sag, a laminar one's
with the sag)."""
import numpy as np
import pytest

from pam_casadi import ActuatorModel, Simulator, default_parameters
from pam_casadi.actuator import initial_state, line_inlet_conductance, variant_flags
from pam_casadi.schedule import ValveSchedule
from pam_casadi.valve import flow_numeric

DROOP, VOLUME = 3e4, 5e-4


@pytest.fixture(scope="module")
def prm():
    return default_parameters().replace(supply_line_droop_pa=DROOP,
                                        supply_line_volume_m3=VOLUME)


@pytest.fixture(scope="module")
def model(prm):
    return ActuatorModel(prm, line=True)


def test_states_of_the_variants():
    assert ActuatorModel(line=True).n_x == 7
    assert ActuatorModel(line=True, thermal=True).n_x == 9
    assert ActuatorModel(line=True).state_names[-1] == "line_rel_pa"
    assert [variant_flags(n) for n in (4, 6, 7, 8, 9)] == [
        (False, False, False), (True, False, False), (True, False, True),
        (True, True, False), (True, True, True)]


def _state(prm, p1_kpa, line_rel, theta_deg=0.0):
    x = initial_state(prm, p1_kpa, 548.0, theta_deg, 7)
    x[6] = line_rel
    return x


def test_one_choked_valve_settles_the_line_its_droop_below_the_source(prm, model):
    """The inlet is defined by ``C_L P_s phi(1 - d/P_s) = C (P_s - d)``: with one filling
    valve choked (muscle near the atmosphere) the line's rate vanishes at a sag of d, and
    it falls at any smaller sag."""
    ps, c = prm["p_supply_pa"], prm["C_m3_per_s_pa"]
    cl = c_line(prm)
    assert float(line_inlet_conductance(prm)) == pytest.approx(cl, rel=1e-12)
    q_in = flow_numeric(ps, ps - DROOP, cl, prm["b_critical"], m=prm["supply_line_index_m"])
    assert q_in == pytest.approx(c * (ps - DROOP), rel=1e-12)
    settled = model.rhs(_state(prm, 5.0, -DROOP), [1, 0])
    assert settled[6] == pytest.approx(0.0, abs=1e-6 * prm["p_atm_pa"] * c * ps / VOLUME)
    assert model.rhs(_state(prm, 5.0, -0.5 * DROOP), [1, 0])[6] < 0


@pytest.mark.parametrize("p1_kpa,line_rel", [(200.0, -1.2e4), (450.0, -5e3), (20.0, -2.5e4)])
def test_the_air_the_muscle_gains_is_what_the_line_gives(prm, model, p1_kpa, line_rel):
    """Isothermal, arm at rest (dV/dt = 0): ``V_L dP_L/dt + V_1 dP_1/dt = p_a q_in``, the
    inlet's normal flow from the source (written here from its definition)."""
    ps = prm["p_supply_pa"]
    x = _state(prm, p1_kpa, line_rel)
    dx = model.rhs(x, [1, 0])
    cl = c_line(prm)
    q_in = flow_numeric(ps, ps + line_rel, cl, prm["b_critical"], m=prm["supply_line_index_m"])
    from pam_casadi.muscle import muscle_volume
    v1 = float(muscle_volume(prm["k0"], prm))
    assert VOLUME * dx[6] + v1 * dx[2] == pytest.approx(prm["p_atm_pa"] * q_in, rel=1e-9)


def c_line(prm):
    ps, d = prm["p_supply_pa"], prm["supply_line_droop_pa"]
    phi = flow_numeric(ps, ps - d, 1.0, prm["b_critical"], m=prm["supply_line_index_m"]) / ps
    return prm["C_m3_per_s_pa"] * (ps - d) / (ps * phi)


def test_line_sags_while_filling_and_recovers_after(prm):
    x0 = initial_state(prm, 100.0, 548.0, 0.0, 7)
    tr = Simulator("cvodes", dt_out=1e-3, line=True).simulate(
        ValveSchedule.pulse(0.4, muscle=1, mode="fill"), 1.2, x0, prm)
    line = tr.x[6]
    assert line[0] == 0.0
    assert -DROOP < line[:400].min() < -0.3 * DROOP     # sags, never beyond the choked droop
    assert abs(line[-1]) < 1e-3 * DROOP                  # refilled from the source
    # a bigger line sags less over the same pulse
    big = Simulator("cvodes", dt_out=1e-3, line=True).simulate(
        ValveSchedule.pulse(0.4, muscle=1, mode="fill"), 1.2, x0,
        prm.replace(supply_line_volume_m3=4 * VOLUME)).x[6]
    assert big.min() > line.min()


def test_no_filling_no_sag(prm):
    x0 = initial_state(prm, 548.0, 548.0, 0.0, 7)
    tr = Simulator("cvodes", dt_out=1e-3, line=True).simulate(ValveSchedule.pulse(0.5), 1.0,
                                                                x0, prm)
    assert np.all(tr.x[6] == 0.0)
    nominal = Simulator("cvodes", dt_out=1e-3).simulate(ValveSchedule.pulse(0.5), 1.0,
                                                        x0[:4], prm)
    assert np.allclose(tr.x[:4], nominal.x, rtol=1e-6, atol=1e-3)


@pytest.mark.parametrize("index", [0.5, 1.0])
def test_the_inlet_index_sets_how_the_refill_grows_with_the_sag(prm, index):
    """Near the source ``phi ~ (2 s / (1 - b))^m`` with ``s = 1 - P_L / P_s``: doubling a
    small sag multiplies the line's refill by ``2^m`` (0.5: an orifice, sqrt 2; 1: a
    laminar line or a regulator's linear droop, 2), while the settled sag of one choked
    valve stays the droop whatever the index."""
    p = prm.replace(supply_line_index_m=index)
    model = ActuatorModel(p, line=True)
    v_l, pa = p["supply_line_volume_m3"], p["p_atm_pa"]

    def refill(sag):  # valves closed: the line's rate is its inlet's flow alone
        return model.rhs(_state(p, 548.0, -sag), [0, 0])[6] * v_l / pa

    small = 2e3   # 0.3 % of the source: well inside the subsonic range, above r_lam
    assert refill(2 * small) / refill(small) == pytest.approx(2 ** index, rel=0.02)
    settled = model.rhs(_state(p, 5.0, -DROOP), [1, 0])[6]
    assert settled == pytest.approx(0.0, abs=1e-6 * pa * p["C_m3_per_s_pa"]
                                    * p["p_supply_pa"] / v_l)
