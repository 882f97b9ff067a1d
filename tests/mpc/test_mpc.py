"""MPC: convex hull, rounding limits and bounds, closed loop, single-pulse inverse, bad input."""
import json

import numpy as np
import pytest

from mpc import LoopSettings, OcpSettings, Reference, run_closed_loop, single_pulse
from mpc.rounding import (
    cia_milp,
    codes_of,
    count_switches,
    integral_error,
    round_schedule,
    sum_up_rounding,
    weights_of,
)
from pam_app.cli import main
from pam_casadi import initial_state
from pam_casadi.errors import PamError
from pam_casadi.schedule import ValveSchedule
from pam_casadi.steady import steady_after_schedule


def test_relaxed_solution_in_convex_hull(ocp, params):
    sol = ocp.solve(initial_state(params), -10.0)
    assert sol.success, sol.status
    w = sol.w
    assert np.all(w >= -1e-8) and np.all(w <= 1 + 1e-8)
    np.testing.assert_allclose(w[:3].sum(0), 1.0, atol=1e-6)
    np.testing.assert_allclose(w[3:].sum(0), 1.0, atol=1e-6)
    # the OCP's predicted states follow its own dynamics
    np.testing.assert_allclose(ocp.simulate(initial_state(params), w), sol.x, rtol=1e-5,
                               atol=1e-6)
    assert sol.theta_deg[-1] < -5


def test_sum_up_rounding_bound(rng):
    # SUR bound for three modes: max integral error <= (1/2 + 1/3) dt
    dt = 0.02
    for _ in range(20):
        a = rng.dirichlet(np.ones(3), 40).T
        b = sum_up_rounding(a, dt)
        assert np.all(b.sum(0) == 1)
        assert integral_error(a, b, dt) <= (0.5 + 1 / 3) * dt + 1e-12
        b2, eta = cia_milp(a, dt)
        assert eta <= integral_error(a, b, dt) + 1e-9  # the MILP optimum is at least as good
        assert integral_error(a, b2, dt) == pytest.approx(eta, abs=1e-9)


def _runs(b):
    """Lengths of the runs of equal mode in a one-hot schedule (3 x N)."""
    modes = np.argmax(b, axis=0)
    return np.diff(np.flatnonzero(np.r_[True, modes[1:] != modes[:-1], True]))


def test_cia_switch_and_dwell_limits(rng):
    a = rng.dirichlet(np.ones(3), 20).T
    free, _ = cia_milp(a, 0.02)
    # the limits bind: without them the schedule switches more and has short inner runs
    assert count_switches(free) > 3 and np.min(_runs(free)[1:-1]) < 3
    b, eta = cia_milp(a, 0.02, max_switches=3, min_dwell=3)
    assert np.all(b.sum(0) == 1)
    assert 1 <= count_switches(b) <= 3
    runs = _runs(b)
    assert runs.size >= 3 and np.all(runs[1:-1] >= 3)  # inner runs last >= dwell
    assert eta >= integral_error(a, free, 0.02) - 1e-9  # limits cannot improve the optimum


def test_codes_weights_round_trip():
    c1, c2 = np.array([1, 0, -1, 1]), np.array([-1, -1, 0, 1])
    a, b = codes_of(weights_of(c1, c2))
    np.testing.assert_array_equal(a, c1)
    np.testing.assert_array_equal(b, c2)


def test_rounded_schedule_cost_close_to_relaxed(ocp, params):
    x0 = initial_state(params)
    sol = ocp.solve(x0, -10.0)
    w_int, rep = round_schedule(sol.w, ocp.s.dt, "cia")
    j_int, _ = ocp.cost(x0, -10.0, w_int)
    assert sol.cost <= j_int <= 1.1 * sol.cost
    assert rep["valve1"]["integral_error_s"] <= ocp.s.dt


@pytest.mark.parametrize("scheme", ["rti", pytest.param("nlp", marks=pytest.mark.slow)])
def test_closed_loop_reaches_target(params, scheme):
    ref = Reference.steps_of([-12.0], 1.5)
    res = run_closed_loop(params, params, ref, OcpSettings(), LoopSettings(seed=1),
                          scheme=scheme)
    step = res.steps[0]
    assert step["steady_error_deg"] < 0.5 and step["settling_time_s"] is not None
    assert res.fallbacks["count"] == 0
    assert set(res.log["valve1"]) <= {-1, 0, 1} and set(res.log["valve2"]) <= {-1, 0, 1}
    assert res.switches["valve1"] + res.switches["valve2"] >= 1

@pytest.mark.slow

def test_solver_failure_falls_back_to_hold(params, monkeypatch):
    from mpc import ocp as ocp_mod
    from mpc.ocp import OcpSolution

    def failing(self, x_init, ref, w_prev=None, warm=None, disturbance=None):
        n = self.s.n
        return OcpSolution(np.full((4, n + 1), np.nan), np.full((6, n), np.nan), np.inf,
                           "Maximum_Iterations_Exceeded", False, 0, 0.0)

    monkeypatch.setattr(ocp_mod.RelaxedOCP, "solve", failing)
    res = run_closed_loop(params, params, Reference.steps_of([-10.0], 0.2),
                          OcpSettings(), LoopSettings(), scheme="nlp")
    assert res.fallbacks["count"] == 10
    assert res.fallbacks["events"][0]["reason"] == "Maximum_Iterations_Exceeded"
    assert [e["t_s"] for e in res.fallbacks["events"]] == pytest.approx(0.02 * np.arange(10))
    assert set(res.log["valve1"]) == {0} and set(res.log["valve2"]) == {0}


def test_single_pulse_inverts_the_model_mapping(params, table3):
    for t_open in (0.3, 0.8, 1.3):
        theta = steady_after_schedule(ValveSchedule.pulse(t_open), params)["theta_final_deg"]
        back = single_pulse(params, theta, table3)
        assert back["t_open_s"] == pytest.approx(t_open, abs=1e-4)
        assert back["measured_within_range"]
    with pytest.raises(PamError, match="unreachable"):
        single_pulse(params, -85.0)

@pytest.mark.slow

def test_schedule_cli_json_and_replay(tmp_path, capsys):
    js, vc = tmp_path / "s.json", tmp_path / "v.csv"
    assert main(["schedule", "--target-deg", "-8", "--horizon", "0.3", "--json", str(js),
                 "--valve-csv", str(vc)]) == 0
    d = json.loads(js.read_text())
    for key in ("t_s", "valve1", "valve2", "predicted", "cost", "status"):
        assert key in d
    assert set(d["valve1"]) <= {-1, 0, 1} and len(d["t_s"]) == 15
    capsys.readouterr()
    assert main(["simulate", "--valve-file", str(vc), "--duration", "0.3"]) == 0
    out = capsys.readouterr().out
    theta = float(out.split("theta_deg=")[1].split()[0])
    assert theta == pytest.approx(d["predicted"]["theta_deg"][-1], abs=0.05)


def test_schedule_cli_bad_input(tmp_path, capsys):
    # inside the arm's range, beyond one pulse's reach (3 s of exhaust settle near -44 deg)
    assert main(["schedule", "--target-deg", "-55", "--single-pulse"]) == 2
    assert "unreachable" in capsys.readouterr().err
    assert main(["schedule"]) == 2
    assert "--target-deg is required" in capsys.readouterr().err
    assert main(["schedule", "--target-deg", "-5", "--horizon", "0.01"]) == 2
    assert "control" in capsys.readouterr().err


def test_mpc_cli_outputs(tmp_path, capsys, params):
    js, csv = tmp_path / "m.json", tmp_path / "m.csv"
    assert main(["mpc", "--reference", "-6", "--dwell", "0.6", "--scheme", "rti", "--json",
                 str(js), "--csv", str(csv)]) == 0
    d = json.loads(js.read_text())
    # the same loop through the Python API gives the same figures (all but the timings)
    api = run_closed_loop(params, params, Reference.steps_of([-6.0], 0.6), OcpSettings(),
                          LoopSettings(), scheme="rti").to_dict()
    assert set(d) == set(api) >= {"tracking_rmse_deg", "steps", "switches", "air_nl",
                                  "solve_time_ms", "fallbacks", "deadband_holds",
                                  "cold_start_retries", "settings"}
    for key in ("tracking_rmse_deg", "air_nl"):
        assert d[key] == pytest.approx(api[key], rel=1e-9)
    assert d["steps"] == api["steps"] and d["switches"] == api["switches"]
    step = d["steps"][0]
    assert step["target_deg"] == -6.0 and step["steady_error_deg"] < 0.1  # 0.03 deg reached
    assert step["settled"] and step["settling_time_s"] <= 0.3             # 0.22 s reached
    # the step itself dominates the RMSE over its 0.6 s: 2.64 deg reached
    assert 2.0 < d["tracking_rmse_deg"] < 3.0 and d["air_nl"] > 0
    assert d["fallbacks"] == {"count": 0, "events": []}
    t = d["solve_time_ms"]
    assert set(t) == {"median", "p95", "max"} and 0 < t["median"] <= t["p95"] <= t["max"]
    assert d["settings"]["scheme"] == "rti" and d["settings"]["dt"] == 0.02
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("experiment,t_s,valve1,valve2")
    assert len(lines) == 1 + 31  # 30 samples of 20 ms and the final state
    assert main(["mpc", "--reference", "a,b"]) == 2
