"""Identification: recovery, held-out independence, identifiability, real Table 3."""
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from identification import FreeParameters, SteadyData, TraceData, fit, resolve_free
from identification.datasets import keep_residual_graphs
from identification.report import bounds_hit, steady_scores
from identification.synthetic import paper_experiments, synthetic_steady_table, synthetic_traces
from pam_casadi import default_parameters
from pam_casadi.errors import SolverError

TRUE_CHANGES = dict(C_m3_per_s_pa=1.4e-9, K_S_N=800.0, dead_volume_m3=3e-5, r_m=0.030)


@pytest.fixture(scope="module")
def synthetic_table(params):
    return synthetic_steady_table(params.replace(**TRUE_CHANGES), seed=7)


def test_recovers_known_parameters_from_steady_states(params, synthetic_table):
    free = list(TRUE_CHANGES)
    res = fit([SteadyData(synthetic_table, np.arange(15))], params, free, n_starts=2,
              seed=1)
    assert res.n_at_best == 2
    for name, true in TRUE_CHANGES.items():
        ci = res.uncertainty["parameters"][name]["ci95"]
        assert ci[0] <= true <= ci[1], (name, true, ci)
        assert res.params[name] == pytest.approx(true, rel=0.1)

@pytest.mark.slow

def test_recovers_R_from_traces(params):
    true = params.replace(R_m2s=0.0009, C_m3_per_s_pa=1.35e-9, K_S_N=900.0, force_scale=1.05)
    traces = synthetic_traces(true, paper_experiments(), seed=1)
    start = params.replace(R_m2s=0.0006, C_m3_per_s_pa=1.2e-9, K_S_N=1100.0)  # perturbed
    res = fit([TraceData.from_traces(traces)], start,
              ["R_m2s", "C_m3_per_s_pa", "K_S_N", "force_scale"], n_starts=1)
    for name in ("R_m2s", "C_m3_per_s_pa", "K_S_N", "force_scale"):
        ci = res.uncertainty["parameters"][name]["ci95"]
        assert ci[0] <= true[name] <= ci[1], (name, true[name], ci)
    assert res.uncertainty["undetermined"] == []

@pytest.mark.slow

def test_steady_states_do_not_determine_R(params, synthetic_table):
    res = fit([SteadyData(synthetic_table, np.arange(15))], params,
              ["R_m2s", "C_m3_per_s_pa", "K_S_N"], n_starts=1)
    assert "R_m2s" in res.uncertainty["undetermined"]
    assert res.uncertainty["parameters"]["R_m2s"]["ci95"] is None
    assert "C_m3_per_s_pa" not in res.uncertainty["undetermined"]


def test_held_out_rows_are_unused(params, synthetic_table):
    train = np.arange(0, 15, 2)
    changed = {k: v.copy() for k, v in synthetic_table.items()}
    changed["theta_final_deg"][1::2] += 5.0     # wreck every held-out row
    changed["p2_final_kpa"][1::2] = np.nan
    free = ["C_m3_per_s_pa", "K_S_N"]
    a = fit([SteadyData(synthetic_table, train)], params, free, n_starts=1)
    b = fit([SteadyData(changed, train)], params, free, n_starts=1)
    np.testing.assert_array_equal(a.params.vector(), b.params.vector())


def test_missing_cells_are_missing_not_zero(params):
    t = synthetic_steady_table(params.replace(C_m3_per_s_pa=1.4e-9), seed=3)
    t["p1_final_kpa"][:] = np.nan
    res = fit([SteadyData(t, np.arange(15))], params, ["C_m3_per_s_pa"], n_starts=1)
    assert all(lab[2] != "p1_final_kpa" for lab in res.labels)
    assert res.params["C_m3_per_s_pa"] == pytest.approx(1.4e-9, rel=0.05)

@pytest.mark.slow

def test_real_table3_odd_rows_fit_even_rows_held_out(params, table3, table4):
    odd, even = np.arange(0, 15, 2), np.arange(1, 15, 2)
    res = fit([SteadyData(table3, odd)], params, resolve_free(), n_starts=1)
    held, _ = steady_scores(table3, res.params, even, table4)
    m = held["model"]
    # the targets; the paper's own model: 1.9 deg, 32.5, 5.4 kPa, 0.60 %
    assert m["theta_final_deg"] <= 0.5 and m["p1_final_kpa"] <= 2.0
    assert m["p2_final_kpa"] <= 2.0 and m["k2_final_percent"] <= 0.15
    assert held["reference"]["p1_final_kpa"] == pytest.approx(32.5, abs=0.1)
    assert "R_m2s" in res.uncertainty["undetermined"]

@pytest.mark.slow

def test_rows_not_predicted_are_named_in_the_scores(params, table3):
    """Scores over rows a model cannot settle name those rows and are over the others."""
    from pam_casadi.metrics import rmse
    from pam_casadi.steady import predict_steady_table
    unstable = params.replace(K_S_N=-6000.0)      # rows 4-15 have no torque balance
    rows = np.arange(0, 15, 2)
    sc, _ = steady_scores(table3, unstable, rows)
    assert sc["not_predicted"] == [5, 7, 9, 11, 13, 15] and set(sc["why"]) == {
        "5", "7", "9", "11", "13", "15"}
    settled = {c: np.asarray(v)[[0, 2]] for c, v in table3.items()}
    pred = predict_steady_table(settled, unstable)
    assert sc["model"]["theta_final_deg"] == pytest.approx(
        rmse(pred["theta_final_deg"], settled["theta_final_deg"]), rel=1e-9)
    assert steady_scores(table3, params, rows)[0]["not_predicted"] == []
    # the reference is scored on the same rows as the model
    shifted = {c: np.asarray(table3[c], float) + np.arange(15) for c in table3
               if c.endswith(("_kpa", "_percent", "_deg"))}
    ref = steady_scores(table3, unstable, rows, shifted)[0]["reference"]
    assert ref["theta_final_deg"] == pytest.approx(np.sqrt((0 ** 2 + 2 ** 2) / 2))


def test_non_convergence_is_reported(params, synthetic_table):
    with pytest.raises(SolverError, match=r"did not converge.*start 1: status 0"):
        fit([SteadyData(synthetic_table, np.arange(15))], params, ["C_m3_per_s_pa", "K_S_N"],
            n_starts=1, max_nfev=1)


def test_too_few_data(params, synthetic_table):
    with pytest.raises(SolverError, match="cannot determine"):
        fit([SteadyData(synthetic_table, np.arange(1))], params, resolve_free())

@pytest.mark.slow

def test_multiple_shooting_agrees_with_single_shooting(params):
    true = params.replace(C_m3_per_s_pa=1.35e-9, K_S_N=900.0)
    traces = synthetic_traces(true, paper_experiments((0.5,), ()), decimate=200, seed=4)
    start = params.replace(C_m3_per_s_pa=0.9e-9, K_S_N=400.0)
    data = [TraceData.from_traces(traces)]
    free = ["C_m3_per_s_pa", "K_S_N"]
    ms = fit(data, start, free, method="multiple", ms_interval=0.25)
    ss = fit(data, start, free, n_starts=1)
    assert ms.extra["multiple_shooting"]["status"] == "Solve_Succeeded"
    for n in free:
        assert ms.params[n] == pytest.approx(ss.params[n], rel=1e-5)
        assert ms.params[n] == pytest.approx(true[n], rel=0.02)



def test_kept_residual_graphs_serve_every_free_set_of_a_size(params):
    traces = synthetic_traces(params, paper_experiments((0.5,), ()), decimate=200, seed=4)
    data = TraceData.from_traces(traces)
    sets = [FreeParameters(["C_m3_per_s_pa", "K_S_N"], params),
            FreeParameters(["R_m2s", "dead_volume_m3"], params, {"dead_volume_m3": 5e-5})]
    z, zn = np.array([1.05, 0.95]), np.array([0.1, -0.2, 0.3])

    def direct(pb):  # the graph of this free set alone
        zs, zns = ca.MX.sym("z", 2), ca.MX.sym("zn", 3)
        r, _ = data.residual(pb.full_vector(zs), None, zns, 0.0)
        f = ca.Function("f", [zs, zns], [r, ca.jacobian(r, ca.vertcat(zs, zns))])
        return [np.array(v) for v in f(z, zn)]

    def shared(pb):
        rf, jf, _ = data.residual_functions(pb)
        return [rf(z, zn)[:, None], np.hstack(jf(z, zn))]

    with keep_residual_graphs():
        kept = [shared(pb) for pb in sets]
        assert data._residual_graphs(2, 0.0) is data._residual_graphs(2, 0.0)
    assert data._residual_graphs(2, 0.0) is not data._residual_graphs(2, 0.0)
    for pb, values in zip(sets, kept):  # the same numbers, to the last bit
        for a, b in zip(direct(pb), values):
            np.testing.assert_array_equal(a, b)
        fixed, sel = pb.affine()
        np.testing.assert_array_equal(pb.full_vector(z), fixed + sel @ z)


def _linear_result(value, optimum, name="dead_volume_m3", scale=1e-5):
    """A fit result of the linear residual ``r = J (z - z*)`` at ``z = value / scale``
    (the solver stopped there), one free parameter and one nuisance column."""
    jac = np.array([[1.0, 0.3], [0.5, -1.0], [2.0, 0.2]])
    z = np.array([value / scale, 0.0])
    r = jac @ (z - np.array([optimum / scale, 0.0]))
    return SimpleNamespace(free=[name], params=default_parameters().replace(**{name: value}),
                           residual=r, extra={"jacobian": jac, "scales": np.array([scale])})


def test_a_parameter_pressed_against_its_bound_is_flagged_one_near_it_is_not():
    """On a bound = near it and held there (the Gauss-Newton step points out): a small
    dead volume at an interior optimum is a result; the same value with the unconstrained
    optimum below zero is a failure of the structure; far inside nothing is flagged."""
    assert bounds_hit(_linear_result(1e-6, -4e-6)) == [("dead_volume_m3", "lower", 0.0)]
    assert bounds_hit(_linear_result(1e-6, 1e-6)) == []
    assert bounds_hit(_linear_result(3e-5, -4e-6)) == []
    top = _linear_result(1.9998, 2.5, "force_scale", 1.0)
    assert bounds_hit(top) == [("force_scale", "upper", 2.0)]
    # without a Jacobian nearness alone decides
    bare = SimpleNamespace(**{**vars(_linear_result(1e-6, 1e-6)), "extra": {}})
    assert bounds_hit(bare) == [("dead_volume_m3", "lower", 0.0)]
    # a direction the data do not see takes no step: a parameter drifted onto its bound
    # along it is not held there
    blind = SimpleNamespace(**{**vars(_linear_result(1e-6, -4e-6)),
                               "extra": {"jacobian": np.array([[1e-9, 1.0], [0.0, 2.0]]),
                                         "scales": np.array([1e-5])},
                               "residual": np.array([1e-9 * 0.5, 0.0])})
    assert bounds_hit(blind) == []
