"""Fast, direct tests of the identification pieces: settings, data sets and the sensor
edge, the object API, the uncertainty analysis."""
import casadi as ca
import numpy as np
import pytest

from identification import (
    FitSettings,
    Identification,
    IdentifySettings,
    SteadyData,
    TraceData,
    fit,
    identify,
)
from identification.uncertainty import analyze
from pam_casadi.experiment import Experiment
from pam_casadi.experiments import paper_pulses
from pam_casadi.model import ActuatorModel
from pam_casadi.params import NAMES
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import Simulator


def test_fit_settings_are_checked_when_made():
    with pytest.raises(ValueError, match="n_starts"):
        FitSettings(n_starts=0)
    with pytest.raises(ValueError, match="method"):
        FitSettings().replace(method="triple")
    assert FitSettings().replace(max_nfev=7).max_nfev == 7
    with pytest.raises(ValueError, match="decimate"):
        IdentifySettings(decimate=0)
    with pytest.raises(ValueError, match="sigma"):
        IdentifySettings(sigma={"theta_deg": -1.0})


def test_steady_columns_choose_the_fitted_cells(table3):
    data = SteadyData(table3, np.arange(15), columns=("p2_final_kpa",))
    assert np.isnan(data.measured()[:, [0, 2, 3]]).all()
    with pytest.raises(ValueError, match="columns"):
        SteadyData(table3, np.arange(15), columns=("p3_final_kpa",))


def test_one_column_fit_leaves_the_others_out(params, table3):
    res = fit([SteadyData(table3, np.arange(15), columns=("theta_final_deg",))], params,
              ["K_S_N"], n_starts=1)
    assert {lab[2] for lab in res.labels} == {"theta_final_deg"} and len(res.labels) == 15
    assert res.uncertainty["parameters"]["K_S_N"]["determined"]


def test_initial_state_through_the_sensor_edge(params):
    prm = params.replace(p1_sensor_offset_pa=2e3, p2_sensor_offset_pa=-1e3)
    t = np.arange(5) * 0.01
    e = Experiment("e", ValveSchedule.pulse(0.02), 0.04, t,
                   {"theta_deg": np.full(5, 1.0), "p1_kpa": np.full(5, 500.0),
                    "p2_kpa": np.r_[np.nan, np.full(4, 400.0)]})
    data = TraceData([e])
    pa = prm["p_atm_pa"]
    x0 = data.initial_state(e, prm.vector())
    # p1 is a reading (its offset is taken off); p2's first sample is missing: the set-up
    # pressure (548 kPa, a true value) is used
    np.testing.assert_allclose(x0, [np.radians(1.0), 0.0, pa + 500e3 - 2e3, pa + 548e3])
    p = ca.MX.sym("p", len(NAMES))
    f = ca.Function("x0", [p], [data.initial_state(e, p, [1.0, 2.0, 0.0])])
    shifted = np.array(f(prm.vector())).ravel()
    np.testing.assert_allclose(shifted, [np.radians(1.1), 0.0, pa + 502e3 - 2e3, pa + 548e3])


@pytest.fixture(scope="module")
def simulated(params):
    """Two noiseless paper pulses of a plant with another conductance (Simulator-made)."""
    true = params.replace(C_m3_per_s_pa=1.3e-9)
    sim = Simulator("cvodes", dt_out=0.01)
    out = []
    for name, (sched, duration) in paper_pulses((0.3, 0.8), 1.5).items():
        out.append(sim.simulate(sched, duration, params=true).to_experiment(name))
    return true, out


def test_identify_recovers_a_parameter_from_experiments(params, simulated):
    true, exps = simulated
    settings = IdentifySettings(FitSettings(n_starts=1), force_poly="none")
    res = identify(ActuatorModel(params), exps, ["C_m3_per_s_pa"], settings,
                   holdout=[exps[1].name])
    assert isinstance(res, Identification)
    assert res.params["C_m3_per_s_pa"] == pytest.approx(1.3e-9, rel=1e-4)
    assert res.holdout_rmse()["p2_kpa"] < 0.05  # kPa, noiseless
    assert res.holdout_rmse("steady") is None
    frame = res.to_frame()
    assert list(frame.columns) == ["parameter", "value", "std_error", "ci95_low", "ci95_high",
                                   "determined"]
    row = frame.iloc[0]
    assert len(frame) == 1 and row["parameter"] == "C_m3_per_s_pa" and row["determined"]
    assert row["ci95_low"] < row["value"] < row["ci95_high"]
    assert row["std_error"] < 1e-4 * 1.3e-9  # noiseless data
    rec = res.to_dict()
    assert rec["free"] == ["C_m3_per_s_pa"] and rec["method"] == "single"
    assert rec["data"]["trace_holdout_experiments"] == [exps[1].name]
    assert "C_m3_per_s_pa" in res.report()


def test_uncertainty_of_a_linear_model():
    """y = a + b x with known noise: the Gauss-Newton intervals are the textbook ones."""
    rng = np.random.default_rng(0)
    x = np.linspace(0, 1, 40)
    jac = np.column_stack([np.ones_like(x), x])
    resid = 0.1 * rng.standard_normal(x.size)
    out = analyze(jac, resid, ["a", "b"], np.array([1.0, 1.0]), np.array([2.0, 3.0]))
    s2 = resid @ resid / 38
    std = np.sqrt(s2 * np.diag(np.linalg.inv(jac.T @ jac)))
    for name, s in zip("ab", std):
        assert out["parameters"][name]["std_error"] == pytest.approx(s, rel=1e-9)
    assert out["undetermined"] == []
    # a column that changes nothing is reported as not determined
    out = analyze(np.column_stack([jac, np.zeros_like(x)]), resid, ["a", "b", "c"],
                  np.ones(3), np.ones(3))
    assert out["undetermined"] == ["c"] and out["parameters"]["c"]["ci95"] is None
