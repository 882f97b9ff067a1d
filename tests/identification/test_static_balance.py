"""The rest angle at measured pressures (identification.static_balance)."""
import numpy as np
import pytest

from identification import static_balance as sb
from pam_casadi.data import load_force_map
from pam_casadi.paths import data_file
from pam_casadi.steady import predict_steady_table


def test_rest_angles_at_simulated_pressures_are_the_simulated_rest_angles(params, table3):
    """At the pressures a full simulation settles at (valves, volume, air dynamics), the
    static balance puts the arm where the simulation did."""
    sim = predict_steady_table(table3, params)
    theta, k2 = sb.rest_angles(params, sim)
    assert np.max(np.abs(theta - sim["theta_final_deg"])) < 1e-6
    assert np.max(np.abs(k2 - sim["k2_final_percent"])) < 1e-6
    # and at the simulated rest states the static torque is nil; moved off them it is not
    assert np.max(np.abs(sb.torque_left(params, sim))) < 1e-6
    off = {**sim, "theta_final_deg": sim["theta_final_deg"] - 1.0}
    assert np.all(sb.torque_left(params, off) > 0.05)  # muscle 2 stretched pulls back


def test_fit_balance_recovers_the_geometry_and_predicts_rows_not_fitted(params, table3):
    """Rows simulated with known k0, r, mounting offset and K_S: fitted on the ten
    shortest openings from a perturbed start, the values come back and the five longest
    are predicted."""
    truth = params.replace(k0=0.115, r_m=0.033, k0_offset=-0.008, K_S_N=800.0)
    sim = predict_steady_table(table3, truth)
    start = params.replace(k0=0.108, r_m=0.029, k0_offset=0.0, K_S_N=1100.0)
    fit = sb.fit_balance(start, sim, range(10), range(10, 15))
    for name in sb.GEOMETRY_FREE:
        assert fit.values[name] == pytest.approx(truth[name], rel=1e-4, abs=1e-6)
    assert fit.test_rmse["theta_final_deg"] < 1e-3
    assert not fit.on_bound


@pytest.mark.slow
def test_no_law_measured_on_real_muscles_extrapolates_table3(table3):
    """Table 3 at its measured pressures: every force law that agrees with the rig's
    muscles (and the datasheet surface) fits the ten shortest openings' rest angles
    within 0.3 deg, none predicts the five longest within the 0.5 deg the fidelity issue
    asks, and the laws disagree there by several degrees: the fitted rows do not decide
    the law where the long openings take the muscles."""
    fm = load_force_map(data_file("festo20_plateaus.csv"))
    fits = sb.law_spread(table3, fm, range(10), range(10, 15))
    assert len(fits) == 6
    train = [f.train_rmse["theta_final_deg"] for f in fits]
    test = [f.test_rmse["theta_final_deg"] for f in fits]
    assert max(train) < 0.3
    assert min(test) > 0.5
    assert max(test) - min(test) > 2.0

@pytest.mark.slow

def test_identify_reports_the_extrapolation_at_the_measured_pressures(params, table3,
                                                                         tmp_path):
    """``pam identify``'s extrapolation check gives the held-out rows' rest angles at the
    table's own pressures: on rows the model itself made, balance and simulation agree."""
    from pam_app.identify import identify
    from pam_casadi.data import STEADY_COLUMNS, write_csv
    truth = params.replace(K_S_N=900.0, C_m3_per_s_pa=1.4e-9)
    sim = predict_steady_table(table3, truth)
    path = tmp_path / "sim.csv"
    write_csv(path, STEADY_COLUMNS, sim)
    _, record = identify(params, steady=path, free=["K_S_N", "C_m3_per_s_pa"], n_starts=1,
                         echo=lambda *a: None)
    mp = record["extrapolation"]["at_measured_pressures"]
    assert mp["rows"] == [11, 12, 13, 14, 15] and not mp["no_rest"]
    assert mp["theta_vs_model_deg"] < 1e-4
    assert mp["theta_final_deg"] < 1e-3
    assert mp["model_theta_final_deg"] < 1e-3


def test_rows_without_a_pressure_or_a_balance_have_no_rest_angle(params, table3):
    """A missing pressure, and a load no angle within 90 deg balances, give NaN."""
    t = {c: np.array(v, float).copy() for c, v in table3.items()}
    t["p2_final_kpa"][0] = np.nan
    theta, k2 = sb.rest_angles(params, t, [0, 1])
    assert np.isnan(theta[0]) and np.isnan(k2[0]) and np.isfinite(theta[1])
    theta, _ = sb.rest_angles(params.replace(load_torque_nm=1e4), t, [1])
    assert np.isnan(theta).all()
