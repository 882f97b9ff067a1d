"""MPC: convex hull, rounding limits and bounds, closed loop, single-pulse inverse, bad input."""
import json

import numpy as np
import pytest

from mpc.controller import LoopSettings, Reference, run_closed_loop
from mpc.ocp import OcpSettings, RelaxedOCP
from mpc.rounding import (cia_milp, codes_of, count_switches, integral_error, round_schedule,
                          sum_up_rounding, weights_of)
from mpc.schedule import single_pulse
from pam_casadi import initial_state
from pam_app.cli import main
from pam_casadi.errors import PamError
from pam_casadi.schedule import ValveSchedule
from pam_casadi.steady import steady_after_schedule


@pytest.fixture(scope="module")
def ocp(params):
    return RelaxedOCP(params, OcpSettings(horizon_s=0.3))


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


def test_cia_switch_and_dwell_limits(rng):
    a = rng.dirichlet(np.ones(3), 20).T
    b, _ = cia_milp(a, 0.02, max_switches=3, min_dwell=3)
    assert count_switches(b) <= 3
    modes = np.argmax(b, axis=0)
    runs = np.diff(np.flatnonzero(np.r_[True, modes[1:] != modes[:-1], True]))
    assert np.all(runs[1:-1] >= 3) if runs.size > 2 else True  # inner runs last >= dwell
    if runs.size > 1:
        assert runs[-1] >= 1 and runs[0] >= 1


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


@pytest.mark.parametrize("scheme", ["rti", "nlp"])
def test_closed_loop_reaches_target(params, scheme):
    ref = Reference.steps_of([-12.0], 1.5)
    res, log = run_closed_loop(params, params, ref, OcpSettings(), LoopSettings(seed=1),
                               progress=None, scheme=scheme)
    step = res["steps"][0]
    assert step["steady_error_deg"] < 0.5 and step["settling_time_s"] is not None
    assert res["fallbacks"]["count"] == 0
    assert set(log["valve1"]) <= {-1, 0, 1} and set(log["valve2"]) <= {-1, 0, 1}


def test_solver_failure_falls_back_to_hold(params, monkeypatch):
    from mpc import ocp as ocp_mod
    from mpc.ocp import OcpSolution

    def failing(self, x_init, ref, w_prev=None, warm=None):
        n = self.s.n
        return OcpSolution(np.full((4, n + 1), np.nan), np.full((6, n), np.nan), np.inf,
                           "Maximum_Iterations_Exceeded", False, 0, 0.0)

    monkeypatch.setattr(ocp_mod.RelaxedOCP, "solve", failing)
    res, log = run_closed_loop(params, params, Reference.steps_of([-10.0], 0.2),
                               OcpSettings(), LoopSettings(), progress=None, scheme="nlp")
    assert res["fallbacks"]["count"] == 10
    assert res["fallbacks"]["events"][0]["reason"] == "Maximum_Iterations_Exceeded"
    assert set(log["valve1"]) == {0} and set(log["valve2"]) == {0}


def test_single_pulse_inverts_the_model_mapping(params, table3):
    for t_open in (0.3, 0.8, 1.3):
        theta = steady_after_schedule(ValveSchedule.pulse(t_open), params)["theta_final_deg"]
        back = single_pulse(params, theta, table3)
        assert back["t_open_s"] == pytest.approx(t_open, abs=1e-4)
        assert back["measured_within_range"]
    with pytest.raises(PamError, match="unreachable"):
        single_pulse(params, -85.0)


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
    assert main(["schedule", "--target-deg", "-85", "--single-pulse"]) == 2
    assert "unreachable" in capsys.readouterr().err
    assert main(["schedule"]) == 2
    assert "--target-deg is required" in capsys.readouterr().err
    assert main(["schedule", "--target-deg", "-5", "--horizon", "0.01"]) == 2
    assert "control" in capsys.readouterr().err


def test_mpc_cli_outputs(tmp_path, capsys):
    js, csv = tmp_path / "m.json", tmp_path / "m.csv"
    assert main(["mpc", "--reference", "-6", "--dwell", "0.6", "--scheme", "rti", "--json",
                 str(js), "--csv", str(csv)]) == 0
    d = json.loads(js.read_text())
    for key in ("tracking_rmse_deg", "steps", "switches", "air_nl", "solve_time_ms",
                "fallbacks"):
        assert key in d
    assert set(d["solve_time_ms"]) == {"median", "p95", "max"}
    assert csv.read_text().splitlines()[0].startswith("experiment,t_s,valve1,valve2")
    assert main(["mpc", "--reference", "a,b"]) == 2
