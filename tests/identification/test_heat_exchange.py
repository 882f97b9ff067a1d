"""pam identify --series: the air's heat exchange from raw pressure series of inlet pulses."""
import csv

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from identification import heat_exchange as hx
from identification.pulses import RIG_SENSOR_OFFSET_KPA, volume_coefficients
from pam_app.cli import main
from pam_casadi.data import load_pressure_series
from pam_casadi.errors import DataError
from pam_casadi.params import load_parameters
from pam_casadi.paths import data_file

PA, T0 = 101325.0, 293.15


def _independent_series(l0, k, tau, n_pulses=22, ms=10.0, c=6e-9, p_sup=PA + 6.2e5,
                        v_dead=3e-5, b=0.433, m=0.9, gamma=1.4, dt_read=0.04, seed=0):
    """Readings of a rigid muscle filled by inlet pulses every 0.5 s, written here apart
    from the model: states R m and R m T (mass and internal energy), ideal gas,
    ``Q = m c_v (T_w - T) / tau``, ISO 6358 inflow at the wall's temperature."""
    vol = np.polyval(volume_coefficients(hx.VOLUME_LAW, l0, 0.44), k) + v_dead
    rng = np.random.default_rng(seed)

    def rhs(open_):
        def f(_, y):
            rm, rmt = y
            temp = rmt / rm
            p = rmt / vol
            r = p / p_sup
            phi = 1.0 if r <= b else max(1 - ((r - b) / (1 - b)) ** 2, 0.0) ** m
            q = c * p_sup * phi if open_ else 0.0
            drm = PA * q / T0
            return [drm, gamma * T0 * drm + rm * (T0 - temp) / tau]
        return f
    p0 = PA + 1.2e5
    y = [p0 * vol / T0, p0 * vol]
    rows = []
    for i in range(n_pulses):
        tc = 0.5 * i
        rows.append((tc, ms, (y[1] / vol - PA) / 1e3 + RIG_SENSOR_OFFSET_KPA))
        for a, b_, on in ((tc, tc + 0.015, False), (tc + 0.015, tc + 0.015 + ms / 1e3, True),
                          (tc + 0.015 + ms / 1e3, tc + 0.5, False)):
            t_read = [t for t in np.arange(tc + dt_read, tc + 0.5 - 1e-9, dt_read) if a < t < b_]
            sol = solve_ivp(rhs(on), (a, b_), y, t_eval=t_read + [b_], rtol=1e-10,
                            atol=[1e-9, 1e-6])
            for t, e in zip(sol.t[:-1], sol.y[1][:-1]):
                rows.append((t, 0.0, (e / vol - PA) / 1e3 + RIG_SENSOR_OFFSET_KPA
                             + rng.normal(0, 0.3)))
            y = list(sol.y[:, -1])  # the state at the segment's end, b_
    return rows


def _write(path, series):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rest_length_m", "contraction", "test", "t_s", "pulse_ms", "pressure_kpa"])
        for (l0, k, test), rows in series.items():
            for t, pm, p in rows:
                w.writerow([l0, k, test, f"{t:.4f}", pm, f"{p:.4f}"])
    return path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    tau = 0.6
    # two pulse widths on each muscle, as on the rig: they separate C from the lost opening
    series = {(0.2, 0.0, 1): _independent_series(0.2, 0.0, tau, seed=1),
              (0.2, 0.0, 2): _independent_series(0.2, 0.0, tau, n_pulses=40, ms=5.0, seed=2),
              (0.3, 0.05, 1): _independent_series(0.3, 0.05, tau, seed=3)}
    path = _write(tmp_path_factory.mktemp("hx") / "series.csv", series)
    return tau, load_pressure_series(path), path


def test_heat_exchange_time_recovered_from_an_independent_plant(synthetic):
    tau, data, _ = synthetic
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


def test_cli_series_writes_the_thermal_constants(synthetic, tmp_path, capsys):
    _, _, path = synthetic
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
