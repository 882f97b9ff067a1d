import numpy as np
import pytest

from pam_casadi import Simulator, ValveSchedule, initial_state
from pam_casadi.metrics import rmse_by_column
from pam_casadi.steady import predict_steady_table, settle, steady_after_schedule


@pytest.mark.parametrize("t_open", [0.1, 0.7, 1.5])
def test_settle_equals_long_simulation(params, t_open):
    sched = ValveSchedule.pulse(t_open)
    tr = Simulator("cvodes", dt_out=1e-2).simulate(sched, t_open + 10.0, params=params)
    rest = steady_after_schedule(sched, params)
    assert tr.y["theta_deg"][-1] == pytest.approx(rest["theta_final_deg"], abs=1e-4)
    assert tr.y["p2_kpa"][-1] == pytest.approx(rest["p2_final_kpa"], abs=1e-3)


def test_settle_of_rest_state_is_itself(params):
    x0 = initial_state(params)
    np.testing.assert_allclose(settle(x0, params), x0, atol=1e-9)


def test_reproduces_paper_table4(params, table4):
    # The calibrated parameters (C fitted to p2, K_S to theta) must reproduce the paper's
    # own model. Tolerances: about 1 deg and 2 kPa (p2); p1 and k2 were not fitted
    # and depend on the volume law, which the paper does not give: within the spread of the
    # two volume laws (ours, derived from braid geometry, gives 11 kPa; the public
    # re-implementation's cubic about 5 kPa), and within the table's 0.1 % rounding x 2 for k2.
    pred = predict_steady_table(table4, params)
    rm = rmse_by_column(pred, table4)
    assert rm["theta_final_deg"] < 1.0
    assert rm["p2_final_kpa"] < 2.0
    assert rm["p1_final_kpa"] < 15.0
    assert rm["k2_final_percent"] < 0.2


def test_closer_to_the_plant_than_the_paper(params, table3, table4):
    pred = predict_steady_table(table4, params)
    ours, paper = rmse_by_column(pred, table3), rmse_by_column(table4, table3)
    assert ours["theta_final_deg"] < paper["theta_final_deg"] * 1.05
    assert ours["p1_final_kpa"] < paper["p1_final_kpa"]


def test_datasheet_conductance_empties_too_fast(datasheet_params, table4):
    # the datasheet C and the paper's tables disagree: with it the exhaust is far faster
    pred = predict_steady_table(table4, datasheet_params)
    i = int(np.argmin(np.abs(table4["t_open_s"] - 0.5)))
    assert pred["p2_final_kpa"][i] < 0.7 * table4["p2_final_kpa"][i]


def test_steady_needs_holding_valves(params):
    with pytest.raises(ValueError):
        steady_after_schedule(ValveSchedule([0.0], [0], [-1]), params)


def test_rows_the_solver_fails_on_are_named_not_fatal(params, table3):
    """A destabilising mounting spring leaves the longer openings without a stable balance
    (the arm runs away): those rows come back NaN and named with a reason, the others as the
    whole-table prediction of the rows that settle gives them; a table that settles is the
    plain prediction."""
    from pam_casadi.steady import predict_steady_rows
    unstable = params.replace(K_S_N=-6000.0)
    pred, failed = predict_steady_rows(table3, unstable)
    assert sorted(failed) == list(range(3, 15))
    assert all(isinstance(why, str) and why for why in failed.values())
    first = {c: np.asarray(v)[:3] for c, v in table3.items()}
    ok = predict_steady_table(first, unstable)
    for c in ("theta_final_deg", "p1_final_kpa", "p2_final_kpa", "k2_final_percent"):
        assert np.all(np.isnan(pred[c][3:]))
        assert pred[c][:3] == pytest.approx(ok[c], rel=1e-9, abs=1e-9)
    plain, none = predict_steady_rows(table3, params)
    assert none == {}
    assert plain["theta_final_deg"] == pytest.approx(
        predict_steady_table(table3, params)["theta_final_deg"], rel=1e-12)


def test_simulated_rest_without_friction_is_the_balance(params, table3):
    """The dynamics held 2 s after each valve closes come to the torque balance's rest
    state when nothing path-dependent acts (friction 0, hysteresis 0)."""
    bal = predict_steady_table(table3, params)
    sim = predict_steady_table(table3, params, rest="simulated")
    hyst = predict_steady_table(table3, params, rest="simulated", hysteresis=True)
    for pred in (sim, hyst):
        np.testing.assert_allclose(pred["theta_final_deg"], bal["theta_final_deg"], atol=0.02)
        for c in ("p1_final_kpa", "p2_final_kpa"):
            np.testing.assert_allclose(pred[c], bal[c], atol=0.1)
        np.testing.assert_allclose(pred["k2_final_percent"], bal["k2_final_percent"],
                                   atol=0.01)


def test_friction_holds_a_simulated_rest_short_of_the_balance(params, table3):
    """Joint friction stops the arm short of the balance of its air at the valve's closing
    on the side it came from (muscle 2 exhausted pulls it to negative angles: friction
    leaves it less negative), by more on the longer swings; a level the torque overcomes
    until the arm creeps to rest (the friction's smooth sign, 0.05 rad/s wide) leaves
    nothing 2 s after the valve closed."""
    def gap(level):
        rough = params.replace(friction_nm=level)
        sim = predict_steady_table(table3, rough, rest="simulated")
        return sim["theta_final_deg"] - predict_steady_table(table3, rough)["theta_final_deg"]
    held = gap(2.0)
    assert np.all(held > 0.1) and 0.3 < held.max() < 0.45 and held[-1] > 3 * held[0]
    assert np.abs(gap(0.5)).max() < 0.01


def test_unknown_rest_kind(params, table3):
    from pam_casadi.errors import InputError
    with pytest.raises(InputError, match="rest must be one of"):
        predict_steady_table(table3, params, rest="settled")
