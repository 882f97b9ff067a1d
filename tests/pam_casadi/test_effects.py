"""Unmodelled effects: each changes the plant the way its physics says; bad names refused."""
import numpy as np
import pytest

from pam_app.cli import main
from pam_app.synth import experiment_set, synthesize
from pam_casadi import Simulator, ValveSchedule, initial_state
from pam_casadi.data import load_steady_table, load_traces
from pam_casadi.effects import EFFECTS, PlantEffects, parse_effect
from pam_casadi.errors import PamError


def run(params, effects, sched, duration=1.5):
    plant = PlantEffects(effects).apply_to(params)
    return Simulator("cvodes", dt_out=1e-2).simulate(sched, duration, initial_state(plant), plant)


def test_effects_off_by_default(params):
    assert PlantEffects({}).apply_to(params) is params
    for name in ("friction_nm", "leak_C_m3_per_s_pa", "supply_droop_pa", "dead_volume_m3",
                 "k0_offset", "force_scale_per_mpa"):
        assert params[name] == 0.0
    assert params["polytropic_n"] == 1.0 and params["force_scale"] == 1.0


def test_leak_empties_a_holding_muscle(params):
    hold = ValveSchedule([0.0], [0], [0])
    base = run(params, {}, hold, 0.5)
    leak = run(params, {"leakage": [1e-11]}, hold, 0.5)
    assert base.y["p1_kpa"][-1] == pytest.approx(548.0, abs=1e-6)
    # choked leak (p_atm / p < b): dP/dt = p_atm C_leak P / V(k0), nearly constant here
    p = params["p_atm_pa"] + 548e3
    v = np.polyval(params.volume_coefficients(), params["k0"])
    expected = params["p_atm_pa"] * 1e-11 * p / v * 0.5 / 1e3
    assert 548.0 - leak.y["p1_kpa"][-1] == pytest.approx(expected, rel=0.02)
    assert leak.y["p2_kpa"][-1] == pytest.approx(leak.y["p1_kpa"][-1], abs=1e-6)


def test_friction_opposes_motion(params, model, rng):
    fric = PlantEffects({"coulomb_friction": [1.0]}).apply_to(params)
    for _ in range(10):
        x = initial_state(params, *rng.uniform(200, 600, 2), rng.uniform(-30, 0))
        x[1] = rng.normal(scale=2)
        a = float(model.ode(x, [0, 0], params.vector())[1])
        b = float(model.ode(x, [0, 0], fric.vector())[1])
        torque = 1.0 * np.tanh(x[1] / params["friction_speed_rad_s"])
        assert (a - b) * params["J_kgm2"] == pytest.approx(torque, rel=1e-9)
        assert (b - a) * x[1] <= 0


def test_supply_droop_slows_filling(params):
    sched = ValveSchedule.pulse(0.5, muscle=1, mode="fill")
    x0 = initial_state(params, 300.0, 548.0)
    plain = Simulator("cvodes", dt_out=1e-2).simulate(sched, 0.3, x0, params)
    plant = PlantEffects({"supply_droop": [50.0]}).apply_to(params)
    droop = Simulator("cvodes", dt_out=1e-2).simulate(sched, 0.3, x0, plant)
    assert droop.y["p1_kpa"][-1] < plain.y["p1_kpa"][-1] - 1.0


def test_delay_and_sensor_offset_in_synth(params):
    exps = {"e": (ValveSchedule.pulse(0.3), 0.6)}
    clean = synthesize(params, PlantEffects({}), exps, 1e-3, 0, 0, 0)
    shifted = synthesize(params, PlantEffects({"valve_delay": [0.02], "sensor_offset": [3, -2]}),
                         exps, 1e-3, 0, 0, 0)
    np.testing.assert_array_equal(clean["valve2"], shifted["valve2"])  # commands as sent
    i = int(np.flatnonzero(np.isclose(clean["t_s"], 0.3))[0])
    j = int(np.flatnonzero(np.isclose(clean["t_s"], 0.32))[0])
    assert shifted["p2_kpa"][j] + 2 == pytest.approx(clean["p2_kpa"][i], abs=0.05)
    assert shifted["p1_kpa"][0] == pytest.approx(clean["p1_kpa"][0] + 3)


def test_parse_effect_errors():
    assert parse_effect("dead_volume=5e-5") == ("dead_volume", [5e-5])
    assert parse_effect("force_scale=0.9,0.1") == ("force_scale", [0.9, 0.1])
    for bad, msg in (("nope=1", "unknown effect"), ("dead_volume", "NAME=VALUE"),
                     ("dead_volume=a", "not a number"), ("dead_volume=1,2", "1 to 1")):
        with pytest.raises(PamError, match=msg):
            parse_effect(bad)
    assert set(EFFECTS) >= {"dead_volume", "valve_delay", "coulomb_friction", "hysteresis",
                            "polytropic", "leakage", "mounting_asymmetry", "force_scale",
                            "supply_droop", "sensor_offset"}


def test_every_value_given_sets_its_parameter():
    """Effects with three values set all three (each value's unit factor is applied)."""
    assert EFFECTS["stribeck_friction"].changes([1.0, 0.5, 0.02]) == {
        "friction_nm": 1.0, "friction_breakaway_nm": 0.5, "friction_speed_rad_s": 0.02}
    assert EFFECTS["supply_line"].changes([30.0, 0.4, 1.0]) == pytest.approx({
        "supply_line_droop_pa": 3e4, "supply_line_volume_m3": 4e-4,
        "supply_line_index_m": 1.0})
    assert set(EFFECTS["supply_line"].changes([30.0, 0.4])) == {
        "supply_line_droop_pa", "supply_line_volume_m3"}    # the index keeps its 0.5


def test_synth_cli(tmp_path, capsys):
    out, steady = tmp_path / "t.csv", tmp_path / "s.csv"
    assert main(["synth", "--out", str(out), "--effect", "dead_volume=6e-5",
                 "--experiments", "fills", "--steady", str(steady), "--seed", "3"]) == 0
    traces = load_traces(out)
    assert set(traces) == set(experiment_set("fills"))
    table = load_steady_table(steady)
    assert len(table["t_open_s"]) == 15
    assert main(["synth", "--out", str(tmp_path / "h.csv"), "--effect", "hysteresis=20",
                 "--experiments", "fills"]) == 0
    assert main(["synth", "--out", str(tmp_path / "h2.csv"), "--effect", "hysteresis=20",
                 "--steady", str(tmp_path / "hs.csv")]) == 2
    assert "depends on the path" in capsys.readouterr().err
    assert not (tmp_path / "h2.csv").exists() and not (tmp_path / "hs.csv").exists()

@pytest.mark.slow

def test_trace_function_follows_the_valve_delay(params):
    """The delayed switches: trace_function agrees with the restarted integrator, and its
    derivative in the delay matches central finite differences."""
    import casadi as ca

    from pam_casadi.actuator import initial_state
    from pam_casadi.params import NAMES
    from pam_casadi.simulate import trace_function
    sched = ValveSchedule([0.0, 0.3, 0.62, 0.9], [0, 1, -1, 0], [-1, 0, 0, 0])
    t = np.arange(0, 1.5001, 0.01)
    d = 0.0137
    pd = params.replace(valve_delay_s=d)
    tr = Simulator("cvodes", dt_out=0.01, reltol=1e-10, abstol=1e-8).simulate(sched, 1.5,
                                                                              None, pd)
    f = trace_function(sched, t, initial_state(params), delay_ref=d)
    y = np.array(f(pd.vector()))
    assert np.max(np.abs(y[0] - tr.y["theta_deg"])) < 1e-4
    assert np.max(np.abs(y[1] - tr.y["p1_kpa"])) < 1e-3
    k = NAMES.index("valve_delay_s")
    p = ca.MX.sym("p", len(NAMES))
    jac = ca.Function("j", [p], [ca.jacobian(f(p), p)[:, k]])
    g = np.array(jac(pd.vector())).ravel()
    h = 1e-5
    fd = (np.array(f(pd.replace(valve_delay_s=d + h).vector())) -
          np.array(f(pd.replace(valve_delay_s=d - h).vector()))).ravel(order="F") / (2 * h)
    assert np.max(np.abs(g - fd)) < 1e-3 * np.max(np.abs(fd))


def test_sensor_offsets_are_in_the_outputs_only(params):
    sched = ValveSchedule.pulse(0.3)
    plain = Simulator("cvodes", dt_out=1e-2).simulate(sched, 1.0, params=params)
    off = Simulator("cvodes", dt_out=1e-2).simulate(
        sched, 1.0, params=params.replace(p1_sensor_offset_pa=4e3, p2_sensor_offset_pa=-3e3))
    np.testing.assert_allclose(off.y["p1_kpa"], plain.y["p1_kpa"] + 4, atol=1e-9)
    np.testing.assert_allclose(off.y["p2_kpa"], plain.y["p2_kpa"] - 3, atol=1e-9)
    np.testing.assert_allclose(off.x, plain.x)


@pytest.mark.slow
def test_hysteresis_variant(params):
    """H = 0: the 6-state variant is the 4-state model. H > 0: the hysteresis force is rate
    independent (the same contraction path at half the speed gives the same loop) and
    bounded by H."""
    from pam_casadi.actuator import build_model
    sched = ValveSchedule([0.0, 0.25, 0.6], [1, 0, 0], [-1, 1, 0])
    a = Simulator("cvodes", dt_out=1e-2).simulate(sched, 1.5, params=params)
    b = Simulator("cvodes", dt_out=1e-2, hysteresis=True).simulate(sched, 1.5, params=params)
    # the same trajectory up to the integrator's tolerance (1e-8 relative)
    np.testing.assert_allclose(b.x[:2], a.x[:2], atol=1e-5)
    np.testing.assert_allclose(b.x[2:4], a.x[2:4], rtol=1e-6)
    assert np.all(b.x[4:] == 0)
    h = 30.0
    c = Simulator("cvodes", dt_out=1e-2, hysteresis=True).simulate(
        sched, 1.5, params=params.replace(hysteresis_n=h))
    assert np.max(np.abs(c.x[4:])) <= h * (1 + 1e-6)
    assert np.max(np.abs(c.y["theta_deg"] - a.y["theta_deg"])) > 0.2
    # rate independence of the Dahl law: integrate dz/dk along k(t) and k(t/2)
    model = build_model(False, True)
    pv = params.replace(hysteresis_n=h).vector()
    import casadi as ca

    from pam_casadi.actuator import hysteresis_rate
    z, kd = ca.SX.sym("z"), ca.SX.sym("kd")
    from pam_casadi.params import symbols
    p, prm = symbols()
    rate = ca.Function("r", [z, kd, p], [hysteresis_rate(z, kd, prm)])
    loops = []
    for speed in (1.0, 0.5):
        zz, out, dt = 0.0, [], 1e-5
        n = int(round(0.4 / speed / dt))
        for i in range(n):
            tt = i * dt * speed
            kdot = speed * 0.05 * 2 * np.pi * 2.5 * np.cos(2 * np.pi * 2.5 * tt)
            zz += dt * float(rate(zz, kdot, pv))
            if i % int(round(0.01 / speed / dt)) == 0:
                out.append(zz)
        loops.append(np.array(out))
    assert model.n_x == 6
    np.testing.assert_allclose(loops[0], loops[1], atol=0.05 * h)
