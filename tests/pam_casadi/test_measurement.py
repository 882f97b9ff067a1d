"""The actuation and sensor edges: both directions agree, delays continue commands."""
import casadi as ca
import numpy as np
import pytest

from pam_casadi.measurement import (
    Actuation,
    Sensors,
    ValveLine,
    named,
    pressure_from_reading_pa,
    pressure_reading_kpa,
    state_from_readings,
)
from pam_casadi.schedule import ValveSchedule


def test_pressure_reading_round_trip(params):
    prm = params.replace(p1_sensor_offset_pa=7e3, p2_sensor_offset_pa=-4e3)
    p_abs = prm["p_atm_pa"] + 350e3
    r1, r2 = pressure_reading_kpa(p_abs, prm, 1), pressure_reading_kpa(p_abs, prm, 2)
    assert r1 == pytest.approx(357.0) and r2 == pytest.approx(346.0)
    assert pressure_from_reading_pa(r1, prm, 1) == pytest.approx(p_abs)
    assert pressure_from_reading_pa(r2, prm, 2) == pytest.approx(p_abs)


def test_state_from_readings_symbolic_equals_numeric(params):
    prm = params.replace(p1_sensor_offset_pa=5e3, p2_sensor_offset_pa=2e3)
    x_num = state_from_readings(-3.0, 540.0, 530.0, prm, from_sensors=(True, False))
    p = ca.MX.sym("p", len(prm.vector()))
    x_sym = state_from_readings(-3.0, 540.0, 530.0, named(p), from_sensors=(True, False))
    got = np.array(ca.Function("f", [p], [x_sym])(prm.vector())).ravel()
    assert np.allclose(got, x_num, rtol=0, atol=1e-9)
    # a reading has its offset taken off, a set-up value does not
    assert x_num[2] == pytest.approx(prm["p_atm_pa"] + 535e3)
    assert x_num[3] == pytest.approx(prm["p_atm_pa"] + 530e3)
    assert x_num[0] == pytest.approx(np.radians(-3.0))


def test_actuation_delays_every_command():
    sched = ValveSchedule([0.0, 0.3], [0, 0], [-1, 0])
    v1, v2 = Actuation(0.02).applied_codes(sched, [0.01, 0.03, 0.31, 0.33])
    assert list(v2) == [0, -1, -1, 0] and list(v1) == [0, 0, 0, 0]
    with pytest.raises(ValueError):
        Actuation(-0.01)


def test_valve_line_continues_the_previous_command_across_intervals():
    line = ValveLine(Actuation(0.015))
    line.send(0.0, (0, -1))
    first = line.applied_over(0.0, 0.02)
    assert list(first.t_s) == pytest.approx([0.0, 0.015]) and list(first.valve2) == [0, -1]
    line.send(0.02, (1, 0))
    second = line.applied_over(0.02, 0.04)
    # the exhaust still acts for 15 ms of the new interval (not a hold), then the fill
    assert list(second.t_s) == pytest.approx([0.0, 0.015])
    assert list(second.valve2) == [-1, 0] and list(second.valve1) == [0, 1]
    # the whole command history replays to the same valves as Actuation.applied
    whole = Actuation(0.015).applied(line.commands())
    for t in (0.005, 0.016, 0.03, 0.036):
        i = 0 if t < 0.02 else 1
        piece = [first, second][i]
        assert tuple(c[0] for c in piece.codes_at(t - 0.02 * i)) == \
            tuple(c[0] for c in whole.codes_at(t))


def test_sensors_noise_is_seeded_and_sized():
    a = Sensors({"theta_deg": 0.1, "p1_kpa": 2.0}, seed=3).measure(
        {"theta_deg": np.zeros(20000), "p1_kpa": np.zeros(20000), "p2_kpa": np.zeros(20000)})
    b = Sensors({"theta_deg": 0.1, "p1_kpa": 2.0}, seed=3).measure({"theta_deg": np.zeros(20000)})
    assert np.array_equal(a["theta_deg"], b["theta_deg"])
    assert np.std(a["theta_deg"]) == pytest.approx(0.1, rel=0.03)
    assert np.std(a["p1_kpa"]) == pytest.approx(2.0, rel=0.03)
    assert np.all(a["p2_kpa"] == 0)  # no noise given: exact
    with pytest.raises(ValueError):
        Sensors({"theta_deg": -1})
    with pytest.raises(ValueError):
        Sensors({"speed": 1})
