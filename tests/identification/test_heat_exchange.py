"""pam identify --series: the air's heat exchange from raw pressure series of inlet pulses."""
import pytest

from identification import heat_exchange as hx
from pam_app.cli import main
from pam_casadi.data import load_pressure_series
from pam_casadi.errors import DataError
from pam_casadi.params import load_parameters
from pam_casadi.paths import data_file


def test_heat_exchange_time_recovered_from_an_independent_plant(synthetic_series):
    tau, path = synthetic_series
    data = load_pressure_series(path)
    series = hx.prepare(data)
    th = hx.fit_series(data, series, "thermal")
    iso = hx.fit_series(data, series, "isothermal")
    assert th.values["heat_time_s"] == pytest.approx(tau, rel=0.05)
    assert th.values["subsonic_index_m"] == pytest.approx(0.9, rel=0.03)
    assert th.values["C_m3_per_s_pa"] == pytest.approx(6e-9, rel=0.03)
    assert th.values["dead_volume_m3"] == pytest.approx(3e-5, rel=0.05)
    assert abs(th.values["t_lost_s"]) < 2e-4
    assert not th.on_bound
    assert th.rmse_kpa < 0.5 < iso.rmse_kpa   # the noise is 0.3 kPa
    drops = hx.drop_scores(data, series, th)
    assert drops["correlation"] > 0.9
    assert hx.drop_scores(data, series, iso)["correlation"] == 0.0


@pytest.mark.slow
def test_cli_series_writes_the_thermal_constants(synthetic_series, tmp_path, capsys):
    _, path = synthetic_series
    out = tmp_path / "rig.json"
    assert main(["identify", "--series", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "held out by rest length" in text and "| thermal |" in text
    prm = load_parameters(out)
    assert prm["heat_time_s"] == pytest.approx(0.6, rel=0.05)
    assert (tmp_path / "rig.png").exists() and (tmp_path / "rig.md").exists()


def test_series_file_errors_name_row_and_column(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("rest_length_m,contraction,t_s,pulse_ms,pressure_kpa\n"
                   "0.2,0.0,0.0,10,120\n0.2,0.0,0.5,0,140\n0.2,0.0,0.4,0,141\n")
    with pytest.raises(DataError, match="row 3.*t_s|t_s.*row 3"):
        load_pressure_series(bad)
    bad.write_text("rest_length_m,contraction,t_s,pulse_ms,pressure_kpa\n0.2,0.0,0.0,-1,120\n")
    with pytest.raises(DataError, match="pulse_ms"):
        load_pressure_series(bad)
    assert main(["identify", "--series", str(bad)]) == 2


@pytest.mark.slow
def test_measured_plateaus_fall_as_the_thermal_model_says():
    """On the rig's raw series (measured, built-in): the pressure falls between pulses
    (2.3 kPa per plateau on average), which the isothermal model cannot show; the thermal
    model predicts the fall (correlation > 0.7) and the held-out readings better, with its
    time constant inside its range."""
    data = load_pressure_series(data_file("festo20_series.csv"))
    res = hx.refit_series(data)
    th, iso = res["drops"]["thermal"], res["drops"]["isothermal"]
    assert th["measured_mean_kpa"] > 1.0
    assert th["correlation"] > 0.7 and iso["correlation"] == 0.0
    assert th["rmse_kpa"] < iso["rmse_kpa"]
    assert res["held_out"]["thermal"]["pooled"] < res["held_out"]["isothermal"]["pooled"]
    fit = res["fits"]["thermal"]
    assert not fit.on_bound and 0.05 < fit.values["heat_time_s"] < 5.0
