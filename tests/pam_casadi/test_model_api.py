"""The object API of the model layer: ActuatorModel, Simulator.make_step, Experiment."""
import numpy as np
import pytest

from pam_casadi import experiments
from pam_casadi.experiment import Experiment, columns_of, experiments_from_traces
from pam_casadi.measurement import Sensors
from pam_casadi.model import ActuatorModel
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import Simulator


@pytest.fixture(scope="module")
def model():
    return ActuatorModel()


def test_model_object_wraps_the_one_model(model):
    x0 = model.initial_state()
    y = model.outputs(x0)
    assert y["p1_kpa"] == pytest.approx(548.0) and y["theta_deg"] == 0.0
    dx = model.rhs(x0, (0, -1))
    assert dx[3] < 0 and dx[2] == pytest.approx(0.0)   # exhausting muscle 2 only
    m2 = model.with_params(J_kgm2=2 * model.params["J_kgm2"])
    assert m2.params["J_kgm2"] == 2 * model.params["J_kgm2"] and model.params is not m2.params
    assert model.variant(hysteresis=True).n_x == 6


def test_make_step_matches_a_whole_simulation_with_delay(model):
    """Stepping the plant command by command gives the whole-schedule simulation, also with
    a valve delay that straddles the step boundaries (a command in flight continues)."""
    plant = model.with_params(valve_delay_s=0.015)
    codes = [(0, -1)] * 4 + [(1, 0)] * 3 + [(0, 0)] * 3
    sim = Simulator(model=plant, dt_out=0.02)
    sim.reset()
    for c in codes:
        y = sim.make_step(c)
    t = np.arange(len(codes)) * 0.02
    sched = ValveSchedule.from_samples(t, [c[0] for c in codes], [c[1] for c in codes])
    whole = Simulator("cvodes", dt_out=0.02).simulate(sched, 0.2, None, plant.params)
    assert sim.t == pytest.approx(0.2)
    assert np.allclose(sim.x, whole.x[:, -1], rtol=1e-5, atol=1e-3)
    assert y["theta_deg"] == pytest.approx(whole.y["theta_deg"][-1], abs=1e-4)
    # the old bug: a fresh schedule per step inserts a hold for the delay at each step
    fresh = Simulator("cvodes", dt_out=0.02)
    x = plant.initial_state()
    for c in codes:
        x = fresh.simulate(ValveSchedule([0.0], [c[0]], [c[1]]), 0.02, x, plant.params).x[:, -1]
    assert abs(np.degrees(x[0]) - whole.y["theta_deg"][-1]) > 0.05


def test_make_step_readings_carry_sensor_noise(model):
    sim = Simulator(model=model, dt_out=0.02, sensors=Sensors({"theta_deg": 0.5}, seed=1))
    y0 = sim.reset()
    assert y0["theta_deg"] != 0.0 and y0["p1_kpa"] == pytest.approx(548.0)
    with pytest.raises(ValueError):
        sim.make_step((2, 0))


def test_trace_becomes_fit_data(model):
    sched, duration = experiments.exhaust_pulse(0.3, 1.0)
    tr = Simulator("cvodes", dt_out=0.01).simulate(sched, duration, None, model.params)
    exp = tr.to_experiment("exhaust_0.3")
    assert exp.measured_signals() == ["theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n"]
    assert np.allclose(exp.initial_state(model.params), tr.x[:, 0])
    back = experiments_from_traces({"exhaust_0.3": {k: np.asarray(v) for k, v in
                                                    exp.columns().items() if k != "experiment"}})
    assert np.array_equal(back[0].schedule.t_s, sched.t_s)
    assert np.allclose(back[0].signal("theta_deg"), tr.y["theta_deg"])
    cols = columns_of([exp, exp.decimated(10)])
    assert len(cols["t_s"]) == tr.t_s.size + exp.decimated(10).t_s.size


def test_experiment_initial_state_from_readings_and_setup(params):
    prm = params.replace(p1_sensor_offset_pa=10e3)
    e = Experiment("e", ValveSchedule([0.0], [0], [0]), 1.0, [0.0, 0.5],
                   {"theta_deg": [1.0, 1.0], "p1_kpa": [560.0, 560.0]})
    x0 = e.initial_state(prm)
    assert x0[2] == pytest.approx(prm["p_atm_pa"] + 550e3)   # reading minus offset
    assert x0[3] == pytest.approx(prm["p_atm_pa"] + 548e3)   # unmeasured: the set-up
    assert not e.mask("p2_kpa").any() and e.mask("p1_kpa").all()
    with pytest.raises(ValueError):
        Experiment("bad", ValveSchedule([0.0], [0], [0]), 1.0, [0.0], {"speed": [1.0]})


def test_each_paper_experiment_is_defined_once():
    s = experiments.experiment_set("all", n_random=2)
    assert len(s) == 15 + 2 + 2
    fill, duration = s["deflate_0.76_fill_0.28"]
    assert list(fill.t_s) == [0.0, 0.76, experiments.FILL_START_S, experiments.FILL_START_S + 0.28]
    assert duration == pytest.approx(experiments.FILL_START_S + 0.28 + experiments.FILL_SETTLE_S)
    mix = experiments.experiment_set("mix", seed=4)
    assert list(mix)[:5] == ["exhaust_0.1", "exhaust_0.4", "exhaust_0.7", "exhaust_1",
                             "exhaust_1.3"] and len(mix) == 10
    with pytest.raises(ValueError):
        experiments.experiment_set("nope")


def test_simulator_takes_the_model_by_keyword_only(model):
    from pam_casadi.errors import InputError
    with pytest.raises(InputError, match=r"Simulator\(model=\.\.\.\)"):
        Simulator(model)
    sim = Simulator(model=model.variant(thermal=True), dt_out=0.01)
    assert sim.actuator is not None and sim.model.n_x == 8 and sim.method == "cvodes"
