"""Valve openings shorter than the control interval: the command, its rounding, and that
the plant, the controller's valve line and the EKF all see the same edges."""
import numpy as np
import pytest

from mpc import RoundingSettings
from mpc.controller import Controller
from mpc.disturbance import DisturbanceModel, weights
from mpc.estimator import EkfSettings, ExtendedKalmanFilter
from mpc.loop import SimulatedPlant
from mpc.pulse import PulseRounding, ValveCommand, as_command, send_command
from pam_casadi.errors import PamError
from pam_casadi.measurement import Actuation, ValveLine
from pam_casadi.model import ActuatorModel
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import Simulator

DT = 0.02


def test_edges_of_a_pulse_pair():
    cmd = ValveCommand((1, -1), (0.006, 0.011), (0.0, 0.009))
    assert cmd.edges(DT) == [(0.0, (1, 0)), (0.006, (0, 0)), (0.009, (0, -1))]
    segs = cmd.segments(DT)
    assert sum(h for _, h in segs) == pytest.approx(DT, abs=1e-15)
    w = cmd.weights(DT)
    # valve 1 fills 6 of 20 ms, valve 2 exhausts the last 11 ms
    np.testing.assert_allclose(w, [0.3, 0.7, 0.0, 0.0, 0.45, 0.55], atol=1e-12)


def test_a_pair_of_codes_is_a_whole_interval():
    cmd = as_command((1, 0))
    assert cmd.edges(DT) == [(0.0, (1, 0))]
    np.testing.assert_array_equal(cmd.weights(DT), weights((1, 0)))


def test_rounding_opens_for_the_weights_share_of_the_interval():
    r = PulseRounding(DT, 0.001, 0.002)
    cmd = r.make_step([0.3, 0.7, 0.0, 0.0, 0.4, 0.6])
    assert cmd.codes == (1, -1)
    np.testing.assert_allclose(cmd.on_s, (0.006, 0.012), atol=1e-12)
    # neither valve was open before: the openings end with the interval
    np.testing.assert_allclose(cmd.start_s, (0.014, 0.008), atol=1e-12)


def test_rounding_memory_fires_short_openings_later():
    """0.5 ms of fill a sample is below the 2 ms shortest opening: it accumulates and is
    sent as one opening once 2 ms are due; no opening time is lost on average."""
    r = PulseRounding(DT, 0.001, 0.002)
    w = [0.025, 0.975, 0.0, 0.0, 1.0, 0.0]
    on = []
    for _ in range(12):
        cmd = r.make_step(w)
        on.append(0.0 if cmd.codes[0] == 0 else cmd.on_s[0])
    assert on[:2] == [0.0, 0.0] and max(on) >= 0.002
    assert sum(on) == pytest.approx(12 * 0.025 * DT, abs=0.001)


def test_a_train_of_openings_merges_across_interval_boundaries():
    r = PulseRounding(DT, 0.001, 0.002)
    line = ValveLine(Actuation(0.0))
    for k in range(6):
        send_command(line, k * DT, r.make_step([0.5, 0.5, 0.0, 0.0, 1.0, 0.0]), DT)
    c = line.commands().valve1
    edges = int(np.sum(np.diff(c) != 0))
    # three openings of 20 ms each (10 ms either side of a boundary): 6 edges (or fewer),
    # not the 12 of six separate 10 ms openings
    assert edges <= 6
    # and a weight of one keeps the valve open over the whole interval
    assert PulseRounding(DT, 0.001, 0.002).make_step([1, 0, 0, 0, 1, 0]).edges(DT) == \
        [(0.0, (1, 0))]


def test_rounding_settings_check_the_resolution():
    with pytest.raises(PamError):
        PulseRounding(DT, 0.03)
    with pytest.raises(PamError):
        RoundingSettings(pulse_resolution_s=-1.0)


@pytest.mark.parametrize("delay", [0.0, 0.013])
def test_stepped_plant_honours_an_opening_within_the_interval(params, delay):
    """Stepping the plant with a command of two edges gives the state of the whole-run
    simulation of the same schedule (edges at 0 and 7 ms, through the valve delay)."""
    p = params.replace(valve_delay_s=delay)
    plant = SimulatedPlant(p, DT)
    plant.reset()
    cmd = ValveCommand((-1, 1), (0.007, np.inf))
    for _ in range(3):
        plant.step(cmd, DT)
    t = np.r_[[k * DT + o for k in range(3) for o in (0.0, 0.007)], 3 * DT]
    v1 = np.r_[[c for _ in range(3) for c in (-1, 0)], 0]
    v2 = np.r_[[1] * 6, 0]
    tr = Simulator(model=ActuatorModel(p), dt_out=0.001).simulate(ValveSchedule(t, v1, v2), 3 * DT)
    np.testing.assert_allclose(plant.sim.x, tr.x[:, -1], rtol=1e-5, atol=1e-6)
    # a whole-interval exhaust of valve 1 would move the arm differently
    whole = SimulatedPlant(p, DT)
    whole.reset()
    for _ in range(3):
        whole.step((-1, 1), DT)
    assert abs(whole.sim.x[0] - plant.sim.x[0]) > 1e-3


def test_ekf_predicts_through_the_edges(params):
    """The filter's prior after a pulse command is the model propagated over the edges'
    segments (three here), and its chained Jacobian matches finite differences."""
    dm = DisturbanceModel(params)
    z = np.r_[np.radians(-5.0), 0.1, params["p_atm_pa"] + 5.2e5, params["p_atm_pa"] + 4.1e5,
              dm.nominal]
    cmd = ValveCommand((1, -1), (0.004, 0.009), (0.0, 0.0))
    segs = [(weights(c), h) for c, h in cmd.segments(DT)]
    assert len(segs) == 3
    zn, a = dm.sample(z, segs, DT)
    np.testing.assert_allclose(zn[:4], dm.propagate(z[:4], segs), rtol=1e-12, atol=1e-9)
    scale = np.array([1e-3, 1e-3, 10.0, 10.0, 1e-3, 1e-4, 1e-4])
    for i in (0, 2, 5):
        dz = np.zeros(7)
        dz[i] = scale[i]
        fd = (dm.sample(z + dz, segs, DT)[0] - dm.sample(z - dz, segs, DT)[0]) / (2 * dz[i])
        np.testing.assert_allclose(a[:, i], fd, rtol=1e-4, atol=1e-7 * np.abs(fd).max())
    ekf = ExtendedKalmanFilter(params, EkfSettings(dt=DT))
    y = {"theta_deg": -5.0, "p1_kpa": 520.0, "p2_kpa": 410.0}
    ekf.make_step(y)
    z0 = ekf.z.copy()
    ekf.make_step(y, cmd)
    z_pulse = ekf.prior[0].copy()
    np.testing.assert_allclose(z_pulse, ekf.model.sample(z0, segs, DT)[0], rtol=1e-10)


def test_controller_sends_partial_openings_near_the_target(params):
    """Near the target the controller opens a valve for part of the interval; its own
    valve line (the delay prediction) records the closing edge within the interval."""
    ctrl = Controller(params, rounding=RoundingSettings(pulse_resolution_s=0.001,
                                                        predictive_hold=False,
                                                        deadband_deg=0.0))
    x = ActuatorModel(params).rest_state(-9.0) if hasattr(ActuatorModel, "rest_state") \
        else None
    if x is None:
        from pam_casadi.steady import rest_state_at
        x = rest_state_at(-9.0, params)
    partial = 0
    for _ in range(5):
        ctrl.make_step(x, -10.0)
        cmd = ctrl.command
        partial += any(c != 0 and np.isfinite(o) for c, o in zip(cmd.codes, cmd.on_s))
    assert partial >= 1
    sent = ctrl.line.commands()
    off_grid = np.abs(sent.t_s / DT - np.round(sent.t_s / DT)) > 1e-6
    assert np.any(off_grid)


def test_a_closed_valve_pauses_and_the_memory_makes_the_next_opening_longer():
    """With a 60 ms pause, a valve asked for 4 ms of fill every sample stays closed at
    least 60 ms after each closing and then opens for the time accumulated meanwhile."""
    w = [0.2, 0.8, 0.0, 0.0, 1.0, 0.0]
    openings = {}
    for pause in (0.0, 0.06):
        r = PulseRounding(DT, 0.001, 0.002, pause)
        line = ValveLine(Actuation(0.0))
        sent = 0.0
        for k in range(24):
            cmd = r.make_step(w)
            send_command(line, k * DT, cmd, DT)
            sent += cmd.weights(DT)[0] * DT
        c = line.commands()
        t, v = c.t_s, c.valve1
        rises = t[1:][(v[1:] == 1) & (v[:-1] == 0)]
        falls = t[1:][(v[1:] == 0) & (v[:-1] == 1)]
        openings[pause] = rises.size + (v[0] == 1)
        if pause:
            gaps = [r_ - falls[falls < r_][-1] for r_ in rises if np.any(falls < r_)]
            assert min(gaps) >= pause - 1e-9
        # no opening time is lost: what is not sent stays in the memory (at most dt)
        assert sent + r.memory[0] == pytest.approx(24 * 0.2 * DT, abs=0.0011)
    assert openings[0.06] < openings[0.0]
    # a hold sent without rounding counts as closed time
    r = PulseRounding(DT, 0.001, 0.002, 0.04)
    r.make_step([0.2, 0.8, 0.0, 0.0, 1.0, 0.0])
    r.reset()
    r.reset()
    assert r.make_step([0.2, 0.8, 0.0, 0.0, 1.0, 0.0]).codes[0] == 1
