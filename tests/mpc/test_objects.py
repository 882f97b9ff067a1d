"""The do-mpc-style objects: Estimator, Controller, SumUpRounding, settings; the delayed plant
of the closed loop."""
import json

import numpy as np
import pytest

from mpc import (
    Controller,
    Estimator,
    EstimatorSettings,
    LoopSettings,
    OcpSettings,
    Reference,
    RoundingSettings,
    SumUpRounding,
    run_closed_loop,
    sum_up_rounding,
)
from mpc.ocp import OcpSolution
from pam_casadi.errors import PamError
from pam_casadi.model import ActuatorModel
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import Simulator

CODES_SEQ = [(0, -1)] * 6 + [(1, 0)] * 4 + [(0, 0)] * 3 + [(-1, 1)] * 5 + [(0, -1)] * 4


@pytest.fixture(scope="module")
def model(params):
    return ActuatorModel(params)


def test_sum_up_rounding_object_is_sum_up_rounding_over_samples(rng):
    # sample by sample with the memory carried = sum-up rounding of the whole sequence
    w = np.vstack([rng.dirichlet(np.ones(3), 30).T, rng.dirichlet(np.ones(3), 30).T])
    sur = SumUpRounding(0.02)
    codes = np.array([sur.make_step(w[:, k]) for k in range(30)]).T
    whole = [np.array([1, 0, -1])[np.argmax(sum_up_rounding(w[3 * v:3 * v + 3], 0.02), axis=0)]
             for v in range(2)]
    np.testing.assert_array_equal(codes, np.array(whole))
    assert len(set(codes[0])) == 3  # all three modes used: a non-trivial sequence
    sur.reset()
    assert np.all(sur.memory == 0)


def test_estimator_converges_to_the_true_speed(model):
    """Noise-free plant (the controller's own parameters): after a wrong start the speed
    estimate follows the plant's speed."""
    sim = Simulator(model=model, dt_out=0.02)
    est = Estimator(model, EstimatorSettings(dt=0.02, speed_gain=0.5))
    y = sim.reset()
    x_hat = est.make_step(y)
    est.x[1] = 3.0  # a wrong speed [rad/s]: the estimate must forget it
    errors, speeds, u = [], [], None
    for u in CODES_SEQ:
        y = sim.make_step(u)
        x_hat = est.make_step(y, u)
        errors.append(abs(x_hat[1] - sim.x[1]))
        speeds.append(abs(sim.x[1]))
        np.testing.assert_allclose(x_hat[[0, 2, 3]], sim.x[[0, 2, 3]], rtol=1e-12, atol=1e-9)
    assert errors[0] > 0.3  # the wrong start (3 rad/s off) shows
    assert max(speeds) > 0.5  # the plant moves
    assert max(errors[8:]) < 0.02 * max(speeds)  # within 2 % of the largest speed


def test_controller_make_step_returns_valve_codes(model):
    ctrl = Controller(model, OcpSettings(), RoundingSettings(), scheme="rti")
    sim = Simulator(model=model, dt_out=0.02)
    est = Estimator(model)
    y, u, seen = sim.reset(), None, set()
    for _ in range(25):
        u = ctrl.make_step(est.make_step(y, u), -10.0)
        assert isinstance(u, tuple) and set(u) <= {-1, 0, 1}
        assert all(type(c) is int for c in u)
        seen.add(u)
        y = sim.make_step(u)
    assert len(seen) >= 2 and ctrl.fallbacks == []
    assert np.degrees(sim.x[0]) < -5.0  # it drives towards the target
    assert len(ctrl.solve_times_s) == 25


def _failing(status, finite):
    def solve(self, x_init, ref, w_prev=None, warm=None, disturbance=None):
        n = self.s.n
        w = np.full((6, n), np.nan if not finite else 0.5)
        return OcpSolution(np.zeros((4, n + 1)), w, 1.0, status, finite, 1, 0.0, {"u": None})
    return solve


@pytest.mark.parametrize("finite", [False, True])
def test_controller_holds_on_a_failed_or_non_finite_solve(model, monkeypatch, finite):
    from mpc.rti import RtiOCP
    ctrl = Controller(model, OcpSettings(horizon_s=0.1), scheme="rti")
    ctrl.rounder.memory[:] = 0.3
    if finite:  # "success" but NaN weights: never applied
        def solve(self, x_init, ref, w_prev=None, warm=None, disturbance=None):
            n = self.s.n
            return OcpSolution(np.zeros((4, n + 1)), np.full((6, n), np.nan), 1.0, "odd",
                               True, 1, 0.0, {})
    else:
        solve = _failing("QP failed", False)
    monkeypatch.setattr(RtiOCP, "solve", solve)
    x = model.initial_state()
    assert ctrl.make_step(x, -10.0, t=0.4) == (0, 0)
    assert ctrl.fallbacks == [{"t_s": 0.4, "reason": "odd" if finite else "QP failed"}]
    assert ctrl.warm is None and np.all(ctrl.rounder.memory == 0)
    np.testing.assert_array_equal(ctrl.w_prev, [0, 1, 0, 0, 1, 0])


def test_controller_retries_a_failed_warm_solve_from_a_cold_start(model, monkeypatch):
    from mpc.rti import RtiOCP
    ctrl = Controller(model, OcpSettings(horizon_s=0.1), scheme="rti")
    x = model.initial_state()
    ctrl.make_step(x, -10.0)
    assert ctrl.warm is not None
    real = RtiOCP.solve

    def warm_fails(self, x_init, ref, w_prev=None, warm=None, disturbance=None):
        if warm is not None:
            return _failing("warm failed", False)(self, x_init, ref)
        return real(self, x_init, ref, w_prev, warm, disturbance)

    monkeypatch.setattr(RtiOCP, "solve", warm_fails)
    u = ctrl.make_step(x, -10.0)
    assert ctrl.cold_start_retries == 1 and ctrl.fallbacks == []
    assert u != (0, 0)  # the cold solve acts: far from the target, a valve opens


def test_deadband_holds_near_a_constant_target(model):
    ctrl = Controller(model, OcpSettings(horizon_s=0.1), RoundingSettings(deadband_deg=0.5))
    x = model.initial_state(theta_deg=-10.2)
    assert ctrl.make_step(x, -10.0) == (0, 0) and ctrl.deadband_holds == 1
    off = Controller(model, OcpSettings(horizon_s=0.1), RoundingSettings(deadband_deg=0.0))
    assert not off.in_deadband(x, np.full(6, -10.0))
    assert not ctrl.in_deadband(x, np.r_[np.full(5, -10.0), -12.0])  # not a constant target


@pytest.mark.parametrize("bad, match", [
    (lambda: OcpSettings(dt=0.0), "control interval"),
    (lambda: OcpSettings(substeps=0), "substeps"),
    (lambda: OcpSettings(r_air=-1.0), "r_air"),
    (lambda: RoundingSettings(method="cia"), "sur"),
    (lambda: RoundingSettings(deadband_deg=float("nan")), "deadband_deg"),
    (lambda: EstimatorSettings(speed_gain=-0.1), "speed_gain"),
    (lambda: LoopSettings(noise_kpa=-1.0), "noise_kpa"),
])
def test_settings_are_validated_when_made(bad, match):
    with pytest.raises(PamError, match=match):
        bad()


def test_controller_refuses_an_unknown_scheme(model):
    with pytest.raises(PamError, match="scheme"):
        Controller(model, scheme="ddp")


def test_closed_loop_plant_continues_the_previous_command_under_a_valve_delay(params):
    """With a 15 ms valve delay, the closed loop's plant must be the plant of its own
    command sequence: each command acts from 15 ms after it is sent until 15 ms after the
    next, across the sample boundaries (the old loop restarted a fresh schedule every
    interval, which held both valves for the first 15 ms of each)."""
    plant = params.replace(valve_delay_s=0.015)
    res = run_closed_loop(params, plant, Reference.steps_of([-10.0], 0.5), OcpSettings(),
                          LoopSettings(noise_deg=0.0, noise_kpa=0.0),
                          scheme="rti")
    log = {k: np.asarray(v) for k, v in res.log.items()}
    t, v1, v2 = log["t_s"], log["valve1"], log["valve2"]
    assert np.sum(v1[:-1] != 0) + np.sum(v2[:-1] != 0) >= 5  # the valves do work
    whole = Simulator("cvodes", dt_out=0.02).simulate(
        ValveSchedule.from_samples(t, v1, v2), t[-1], None, plant)
    np.testing.assert_allclose(whole.t_s, t, atol=1e-12)
    np.testing.assert_allclose(log["theta_deg"], whole.y["theta_deg"], atol=1e-4)
    np.testing.assert_allclose(log["p1_kpa"], whole.y["p1_kpa"], atol=1e-3)
    np.testing.assert_allclose(log["p2_kpa"], whole.y["p2_kpa"], atol=1e-3)


def test_closed_loop_result_serialises(params):
    res = run_closed_loop(params, params, Reference.steps_of([-5.0], 0.2), OcpSettings(),
                          LoopSettings(), scheme="rti")
    d = json.loads(res.to_json())
    assert d == json.loads(json.dumps(res.to_dict(), default=float))
    assert "log" not in d and d["steps"][0]["target_deg"] == -5.0
    frame = res.to_frame()
    assert list(frame.columns) == ["t_s", "valve1", "valve2", "theta_deg", "p1_kpa", "p2_kpa",
                                   "force1_n", "force2_n"]
    assert len(frame) == 11  # 10 samples and the final state
    np.testing.assert_array_equal(frame["theta_deg"].to_numpy(), res.log["theta_deg"])
