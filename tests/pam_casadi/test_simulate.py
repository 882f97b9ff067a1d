import numpy as np
import pytest

from benchmarks.scipy_reference import ReferenceModel
from pam_casadi import Simulator, ValveSchedule, initial_state


@pytest.fixture(scope="module")
def pulse_traces(params):
    sched = ValveSchedule.pulse(0.5)
    return {m: Simulator(m, dt_out=1e-3).simulate(sched, 2.0, params=params)
            for m in ("cvodes", "idas", "rk4")}


@pytest.mark.parametrize("other", ["idas", "rk4"])
def test_integrators_agree(pulse_traces, other):
    a, b = pulse_traces["cvodes"], pulse_traces[other]
    np.testing.assert_allclose(a.t_s, b.t_s, atol=1e-12)
    assert np.max(np.abs(a.y["theta_deg"] - b.y["theta_deg"])) < 1e-3
    for key in ("p1_kpa", "p2_kpa"):
        assert np.max(np.abs(a.y[key] - b.y[key])) < 1e-2


def test_rk4_fourth_order(params):
    # a smooth experiment (no valve switch, no limit reached): released from 10 deg with
    # closed valves; error against a very fine RK4 run halves h -> error / 16
    x0 = initial_state(params, theta_deg=10.0)
    sched = ValveSchedule([0.0], [0], [0])
    ref = Simulator("rk4", dt_out=0.02, rk4_dt=1.25e-5).simulate(sched, 0.2, x0, params).x[:, -1]
    errs = []
    for h in (2e-3, 1e-3, 5e-4):
        x = Simulator("rk4", dt_out=0.02, rk4_dt=h).simulate(sched, 0.2, x0, params).x[:, -1]
        errs.append(abs(x[0] - ref[0]))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 3.6) & (orders < 4.4)), orders


@pytest.mark.parametrize("sched", [
    ValveSchedule.pulse(0.3), ValveSchedule.pulse(1.2),
    ValveSchedule.pulse(0.4, muscle=1, mode="fill"),
    ValveSchedule([0.0, 0.6, 1.1, 1.3], [0, 1, -1, 0], [-1, 0, 1, 0]),
], ids=["exhaust0.3", "exhaust1.2", "fill1", "mixed"])
def test_matches_independent_scipy_model(params, sched):
    ref = ReferenceModel(params.to_dict())
    x0 = initial_state(params)
    tr = Simulator("cvodes", dt_out=1e-2).simulate(sched, 2.0, x0, params)
    xr = ref.simulate(sched.segments(2.0), x0, tr.t_s, rtol=1e-10, atol=1e-4)
    assert np.max(np.abs(np.degrees(xr[0] - tr.x[0]))) < 1e-3
    assert np.max(np.abs(xr[2:] - tr.x[2:])) < 10.0  # Pa, i.e. 0.01 kPa


def test_off_grid_switch_times(params):
    sched = ValveSchedule([0.0, 0.12345], [0, 0], [-1, 0])
    tr = Simulator("cvodes", dt_out=1e-3).simulate(sched, 0.3, params=params)
    assert 0.12345 in tr.t_s and np.all(np.diff(tr.t_s) > 0)
    fine = Simulator("cvodes", dt_out=5e-5).simulate(sched, 0.3, params=params)
    assert tr.x[3, -1] == pytest.approx(fine.x[3, -1], rel=1e-7)


def test_unknown_method():
    with pytest.raises(ValueError, match="unknown method"):
        Simulator("euler")
