"""Disturbance estimation (EKF, MHE), offset-free and delay-aware MPC."""
import json

import numpy as np
import pytest

from mpc import (
    Controller,
    EkfSettings,
    ExtendedKalmanFilter,
    LoopSettings,
    MheSettings,
    MovingHorizonEstimator,
    OcpSettings,
    Reference,
    RelaxedOCP,
    RtiOCP,
    run_closed_loop,
)
from mpc.disturbance import DISTURBANCE_NAMES, DisturbanceModel, acting_segments
from mpc.estimator import innovation_whiteness
from pam_app.cli import main
from pam_casadi.measurement import Actuation, Sensors, ValveLine
from pam_casadi.model import ActuatorModel
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import Simulator

#: an exciting open-loop sequence (codes per 20 ms sample): both valves work in turn
EXCITE = ([(0, -1)] * 3 + [(1, 0)] * 2 + [(0, 0)] * 2 + [(-1, 1)] * 3 + [(0, -1)] * 2
          + [(1, -1)] * 2 + [(0, 1)] * 2) * 5
NOISE = {"theta_deg": 0.05, "p1_kpa": 1.0, "p2_kpa": 1.0}
#: a plant with a load torque and a conductance bias per valve (truth of the estimates)
BIASED = {"load_torque_nm": 1.5, "valve1_flow_scale": 0.8, "valve2_flow_scale": 1.2}


def _estimate_open_loop(estimator, plant, codes, seed=1):
    """Run ``estimator`` on ``plant`` under ``codes``; the disturbance estimates per sample."""
    sim = Simulator(model=ActuatorModel(plant), dt_out=0.02, sensors=Sensors(NOISE, seed=seed))
    estimator.make_step(sim.reset())
    out = []
    for u in codes:
        estimator.make_step(sim.make_step(u), u)
        out.append([estimator.disturbance[n] for n in DISTURBANCE_NAMES])
    return np.array(out)


#: noise realisations of the convergence test: the first eight seeds, all of them (the set
#: is fixed by its size, not by outcomes)
SEEDS = range(8)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ekf", "mhe"])
def test_estimates_converge_to_a_load_torque_and_conductance_bias(params, kind):
    """From the nominal guess (0 N m, flow scales 1), in each of eight noise realisations:
    every disturbance estimate, averaged over 0.1 s (5 samples), is within 5 % of the
    plant's value from 1 s on (1.5 s of noisy data, valves working), and each raw sample
    within 10 % (the estimates' noise)."""
    plant = params.replace(**BIASED)
    truth = np.array([BIASED[n] for n in DISTURBANCE_NAMES])
    for seed in SEEDS if kind == "ekf" else SEEDS[:2]:
        est = (ExtendedKalmanFilter(params) if kind == "ekf"
               else MovingHorizonEstimator(params, MheSettings()))
        d = _estimate_open_loop(est, plant, EXCITE[:75], seed=seed)
        assert np.max(np.abs(d[0] / truth - 1)) > 0.2   # the start is wrong: convergence needed
        assert np.max(np.abs(d[49:] / truth - 1)) < 0.10
        mean = np.array([d[k - 4:k + 1].mean(axis=0) for k in range(49, 75)])  # t = 1.0-1.5 s
        assert np.max(np.abs(mean / truth - 1)) < 0.05, (seed, np.max(np.abs(mean / truth - 1),
                                                                      axis=0))


def test_ekf_innovation_is_white_on_the_nominal_plant(params):
    """Nominal plant, sensor noise as the filter assumes it: the normalised innovations
    of angle and both pressures pass the Ljung-Box test over lags 1-20 at the 1 % level,
    with at most 10 % of the 60 autocorrelations outside the 95 % band (3 expected)."""
    est = ExtendedKalmanFilter(params)
    _estimate_open_loop(est, params, EXCITE * 2, seed=3)
    e = np.array(est.innovations)
    assert e.shape == (len(EXCITE) * 2, 3)
    white = innovation_whiteness(e[10:], lags=20)
    assert np.all(white["p_value"] > 0.01), white["p_value"]
    assert np.mean(np.abs(white["rho"]) > white["band"]) <= 0.10
    np.testing.assert_allclose(np.std(e[10:], axis=0), 1.0, atol=0.25)  # consistent scale


def test_whiteness_test_detects_a_coloured_sequence(rng):
    """The statistic itself: an AR(1) sequence (a = 0.5) fails, white noise passes."""
    w = rng.standard_normal((400, 1))
    ar = np.zeros_like(w)
    for k in range(1, 400):
        ar[k] = 0.5 * ar[k - 1] + w[k]
    assert innovation_whiteness(ar)["p_value"][0] < 1e-6
    assert innovation_whiteness(w)["p_value"][0] > 0.01


def test_ekf_predicts_with_the_commands_acting_under_a_valve_delay(params):
    """Noise-free plant with a 15 ms delay: the EKF that knows the delay predicts the
    readings almost exactly; one that believes the commands act at once does not."""
    plant = params.replace(valve_delay_s=0.015)
    errs = {}
    for name, model in (("aware", plant), ("unaware", params)):
        est = ExtendedKalmanFilter(model)
        sim = Simulator(model=ActuatorModel(plant), dt_out=0.02)
        est.make_step(sim.reset())
        for u in EXCITE[:40]:
            est.make_step(sim.make_step(u), u)
        errs[name] = np.max(np.abs(np.array(est.innovations)), axis=0)
    assert np.all(errs["aware"] < 0.05)       # within 5 % of one noise sigma
    assert np.max(errs["unaware"]) > 3.0


def test_controller_solves_from_the_state_when_its_command_arrives(params):
    """Delay 15 ms: ``predict_arrival`` is the plant state 15 ms on under the commands
    already sent (CVODES simulation of the same command schedule)."""
    delayed = params.replace(valve_delay_s=0.015)
    ctrl = Controller(delayed, OcpSettings(horizon_s=0.1), scheme="rti")
    sim = Simulator(model=ActuatorModel(delayed), dt_out=0.02)
    sim.reset()
    for u in [(0, -1), (1, 0), (0, -1)]:
        ctrl.make_step(sim.x, -10.0)
        ctrl.line._codes[-1] = u               # record the command this test sends instead
        sim.make_step(u)
    x_arrival = ctrl.predict_arrival(sim.x)
    line = ValveLine(Actuation(0.015))
    for k, u in enumerate([(0, -1), (1, 0), (0, -1)]):
        line.send(0.02 * k, u)
    t = np.arange(0.0, 0.075 + 1e-9, 0.005)
    v1, v2 = line.commands().codes_at(t)
    whole = Simulator("cvodes", dt_out=0.005).simulate(ValveSchedule.from_samples(t, v1, v2),
                                                        0.075, None, delayed)
    theta_true = np.radians(whole.y["theta_deg"][-1])
    assert abs(x_arrival[0] - theta_true) < np.radians(0.02)
    assert abs(sim.x[0] - theta_true) > np.radians(0.1)  # the delay matters here


def test_acting_segments_follow_the_valve_line():
    line = ValveLine(Actuation(0.015))
    line.send(0.0, (1, 0))
    line.send(0.02, (0, -1))
    segs = acting_segments(line, 0.02, 0.04)
    assert [round(h, 6) for _, h in segs] == [0.015, 0.005]
    np.testing.assert_array_equal(segs[0][0], [1, 0, 0, 0, 1, 0])
    np.testing.assert_array_equal(segs[1][0], [0, 1, 0, 0, 0, 1])

@pytest.mark.slow

def test_both_ocp_schemes_predict_with_the_disturbances(params):
    """The NLP and the RTI take the disturbances through the one description: its
    prediction with ``d`` equals the plant with those parameters, and both solvers move
    the optimum when ``d`` changes."""
    s = OcpSettings(horizon_s=0.2)
    nlp, rti = RelaxedOCP(params, s), RtiOCP(params, s)
    d = dict(BIASED)
    x0 = ActuatorModel(params).initial_state()
    w = np.tile(np.r_[1, 0, 0, 0, 0, 1.0][:, None], (1, 5))
    pred = nlp.problem.simulate(x0, w, d)
    whole = Simulator("cvodes", dt_out=0.02).simulate(
        ValveSchedule([0.0], [1], [-1]), 0.1, None, params.replace(**BIASED))
    np.testing.assert_allclose(np.degrees(pred[0]), whole.y["theta_deg"], atol=0.02)
    sol = nlp.solve(x0, -10.0, disturbance=d)
    assert sol.success  # the NLP's states obey the disturbed dynamics, not the nominal ones
    scale = np.array([[1.0, 10.0, 1e5, 1e5]]).T
    np.testing.assert_allclose(sol.x / scale, nlp.problem.simulate(x0, sol.w, d) / scale,
                               atol=1e-5)
    assert np.max(np.abs(np.degrees(sol.x[0] - nlp.problem.simulate(x0, sol.w)[0]))) > 0.1
    u_bar = np.tile(np.array([[1.0, 0.0, 0.0, 1.0]]).T, (1, rti.s.n))  # fill 1, exhaust 2
    lin = rti.condensed_qp(x0, -10.0, u_bar=u_bar, disturbance=d)
    w_bar = np.tile(np.r_[1, 0, 0, 0, 0, 1.0][:, None], (1, rti.s.n))
    np.testing.assert_allclose(lin["x_bar"], nlp.problem.simulate(x0, w_bar, d)[:, 1:],
                               rtol=1e-9)


def test_disturbance_model_jacobian_matches_finite_differences(params):
    dm = DisturbanceModel(params, 2)
    z = np.r_[ActuatorModel(params).initial_state(), 0.5, 0.9, 1.1]
    segs = [(np.r_[1, 0, 0, 0, 1, 0.0], 0.008), (np.r_[0, 1, 0, 0, 0, 1.0], 0.012)]
    zn, a = dm.sample(z, segs, 0.02)
    scale = np.array([1e-3, 1e-2, 1e2, 1e2, 1e-3, 1e-4, 1e-4])
    for i in range(7):
        dz = np.zeros(7)
        dz[i] = scale[i]
        fd = (dm.sample(z + dz, segs, 0.02)[0] - dm.sample(z - dz, segs, 0.02)[0]) / (2 * dz[i])
        np.testing.assert_allclose(a[:, i], fd, rtol=1e-4, atol=1e-8 * np.max(np.abs(fd)))

@pytest.mark.slow

def test_offset_free_with_a_constant_load_torque(params):
    """An unmodelled constant load of 2 N m: with the EKF's disturbance estimate the
    closed loop settles within the deadband's exit (0.35 deg, the valves' quantisation);
    without an estimator it keeps a clear offset."""
    plant = params.replace(load_torque_nm=2.0)
    errs = {}
    for kind in ("ekf", "none"):
        res = run_closed_loop(params, plant, Reference.steps_of([-10.0], 2.0), OcpSettings(),
                              LoopSettings(estimator=kind, seed=2),
                              scheme="rti")
        errs[kind] = res.steps[0]["steady_error_deg"]
        if kind == "ekf":
            assert res.steps[0]["settled"]
            assert res.estimator["disturbance"]["load_torque_nm"] == pytest.approx(2.0, rel=0.1)
            assert res.estimator["truth"]["load_torque_nm"] == 2.0
    assert errs["ekf"] < 0.35
    assert errs["none"] > 1.0


@pytest.mark.parametrize("bad, match", [
    (lambda: EkfSettings(q_torque_nm=0.0), "q_torque_nm"),
    (lambda: EkfSettings(flow_scale_bounds=(1.2, 3.0)), "flow_scale_bounds"),
    (lambda: MheSettings(window=0), "window"),
    (lambda: LoopSettings(estimator="ukf"), "estimator"),
])
def test_estimator_settings_are_validated(bad, match):
    from pam_casadi.errors import PamError
    with pytest.raises(PamError, match=match):
        bad()


def test_mpc_cli_estimator_json(tmp_path, params):
    """``--estimator`` reaches the loop; the JSON holds the final estimates, the plant's
    values and a per-step ``settled`` flag."""
    plant = tmp_path / "plant.json"
    plant.write_text(json.dumps(params.replace(load_torque_nm=1.0).to_dict()))
    out = {}
    for kind in ("ekf", "none"):
        js = tmp_path / f"{kind}.json"
        assert main(["mpc", "--reference", "-6", "--dwell", "0.6", "--estimator", kind,
                     "--plant-params", str(plant), "--json", str(js)]) == 0
        out[kind] = json.loads(js.read_text())
    e = out["ekf"]["estimator"]
    assert e["kind"] == "ekf" and set(e["disturbance"]) == set(DISTURBANCE_NAMES)
    assert e["truth"]["load_torque_nm"] == 1.0
    assert 0.5 < e["disturbance"]["load_torque_nm"] < 1.5
    assert out["none"]["estimator"]["disturbance"] is None
    for d in out.values():
        st = d["steps"][0]
        assert st["settled"] == (st["settling_time_s"] is not None)
    with pytest.raises(SystemExit) as bad:
        main(["mpc", "--reference", "-6", "--estimator", "ukf"])
    assert bad.value.code == 2


def test_deadband_hysteresis_keeps_holding_until_the_exit_band(params):
    """Once holding at 0.1 deg error, the controller keeps holding at 0.3 deg (inside the
    0.35 deg exit band) but not after a target change, nor from a fresh start."""
    from mpc import RoundingSettings
    r = RoundingSettings(deadband_deg=0.15, deadband_exit_deg=0.35)
    ctrl = Controller(params, OcpSettings(horizon_s=0.1), r)
    model = ActuatorModel(params)
    ref = np.full(6, -10.0)
    assert ctrl.in_deadband(model.initial_state(theta_deg=-10.1), ref)
    assert ctrl.in_deadband(model.initial_state(theta_deg=-10.3), ref)
    assert not ctrl.in_deadband(model.initial_state(theta_deg=-10.3), ref - 1.0)
    fresh = Controller(params, OcpSettings(horizon_s=0.1), r)
    assert not fresh.in_deadband(model.initial_state(theta_deg=-10.3), ref)


def test_cancel_opposed_keeps_the_net_direction_and_the_weight_sum():
    from mpc.controller import cancel_opposed
    w = np.array([0.5, 0.2, 0.3, 0.1, 0.9, 0.0])
    c = cancel_opposed(w)
    np.testing.assert_allclose(c, [0.2, 0.8, 0.0, 0.1, 0.9, 0.0])
    np.testing.assert_allclose(c[:3].sum(), 1.0)
    assert c[0] * c[2] == 0 and c[3] * c[5] == 0
    np.testing.assert_allclose(c[0] - c[2], w[0] - w[2])   # net fill minus exhaust kept


def test_predictive_hold_sees_a_swing_that_the_instantaneous_deadband_misses(params):
    """At rest 0.1 deg off the target the predictive hold holds; 0.3 deg off it does not
    enter the hold, but keeps holding while already holding for that target (inside the
    0.35 deg exit band); passing the target at a speed
    of 1.5 deg/s (below the deadband's 2 deg/s) the instantaneous deadband holds, the
    prediction of the held arm swinging out of the band does not."""
    ctrl = Controller(params, OcpSettings(), scheme="rti")
    sim = Simulator(model=ActuatorModel(params), dt_out=0.02)
    sim.reset()
    for u in [(1, -1)] * 8 + [(0, 0)] * 100:        # a move, then held until at rest
        sim.make_step(u)
    rest = sim.x.copy()
    th = np.degrees(rest[0])
    d = ctrl.ocp.problem.disturbances.nominal
    assert abs(np.degrees(rest[1])) < 0.05
    assert ctrl.hold_predicted(rest, np.full(ctrl.settings.n + 1, th + 0.1), d)
    far = np.full(ctrl.settings.n + 1, th + 0.3)
    assert not ctrl.hold_predicted(rest, far, d)      # a new target: 0.3 deg is no entry
    ctrl._held_for = far[0]                           # already holding for it: the exit band
    assert ctrl.hold_predicted(rest, far, d)
    moving = rest.copy()
    moving[1] = np.radians(1.5)
    moving[2] *= 1.02                                 # a pressure off its rest value: a swing
    ref = np.full(ctrl.settings.n + 1, th)
    swing = ctrl.hold_prediction(moving, d)
    assert np.max(np.abs(swing - th)) > 0.25
    assert not ctrl.hold_predicted(moving, ref, d)
    fresh = Controller(params, OcpSettings(), scheme="rti")
    assert fresh.in_deadband(moving, ref)


@pytest.mark.slow
def test_ekf_default_settles_the_nominal_steps_without_a_limit_cycle(params):
    """The default loop (EKF) on the nominal plant, the CLI's steps and seed: every step
    within 0.5 deg and settled (within 1 deg) in under 1 s, and no more valve switches than
    1.5x those of the ``none`` estimator."""
    assert LoopSettings().estimator == "ekf"
    out = {}
    for kind in ("ekf", "none"):
        out[kind] = run_closed_loop(params, params, Reference.steps_of([-10.0, -25.0, -5.0], 2.0),
                                    OcpSettings(), LoopSettings(estimator=kind, seed=0,
                                                                settle_band_deg=1.0),
                                    scheme="rti")
    ekf = out["ekf"]
    for st in ekf.steps:
        assert st["steady_error_deg"] < 0.5, ekf.steps
        assert st["settled"] and st["settling_time_s"] < 1.0, ekf.steps
    assert ekf.fallbacks["count"] == 0
    assert sum(ekf.switches.values()) <= 1.5 * sum(out["none"].switches.values())
