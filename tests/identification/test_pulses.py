"""pam identify / predict --pulses: rig constants from the rise per inlet pulse."""
import csv

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from identification.pulses import (
    RIG_SENSOR_OFFSET_KPA,
    fit_pulses,
    refit_pulses,
    repeatability_kpa,
    usable_rows,
    volume_coefficients,
)
from pam_app.cli import main
from pam_app.identify import parse_holdout
from pam_casadi.data import load_pulses
from pam_casadi.errors import DataError
from pam_casadi.paths import data_file

PA = 101325.0


def _independent_rise(p_before_read, k, l0, ms, c, p_sup, v_dead, t_lost, b=0.433, m=0.5):
    """Isothermal fill through an ISO 6358 orifice (subsonic index m), written here apart
    from the model."""
    coeffs = volume_coefficients("geometric", l0, 0.44)
    vol = np.polyval(coeffs, k) + v_dead

    def rhs(_, y):
        r = y[0] / p_sup
        phi = 1.0 if r <= b else max(1 - ((r - b) / (1 - b)) ** 2, 0.0) ** m
        return [PA * c * p_sup * phi / vol]
    p0 = PA + (p_before_read - RIG_SENSOR_OFFSET_KPA) * 1e3
    sol = solve_ivp(rhs, (0, ms / 1e3 - t_lost), [p0], rtol=1e-10, atol=1e-6)
    return (sol.y[0, -1] - PA) / 1e3 + RIG_SENSOR_OFFSET_KPA


@pytest.mark.parametrize("m", [0.5, 1.1])
def test_recovers_known_rig_constants(m):
    rng = np.random.default_rng(3)
    true = dict(c=5e-9, p_sup=PA + 6.1e5, v_dead=2.5e-5, t_lost=1.5e-3, m=m)
    rows = []
    for l0, k in ((0.12, 0.0), (0.12, 0.1), (0.23, 0.05), (0.4, 0.0), (0.4, 0.15)):
        for ms in (5.0, 10.0):
            for pb in rng.uniform(100, 560, 6):
                rows.append((l0, k, ms, pb, _independent_rise(pb, k, l0, ms, **true)))
    data = {n: np.array([r[i] for r in rows]) for i, n in enumerate(
        ["rest_length_m", "contraction", "pulse_ms", "p_before_kpa", "p_after_kpa"])}
    pf = fit_pulses(data, np.arange(len(rows)), "geometric+dead", None,
                    "iso6358-1" if m == 0.5 else "iso6358-2")
    if m != 0.5:
        assert pf.values["subsonic_index_m"] == pytest.approx(m, rel=0.02)
    assert pf.values["C_m3_per_s_pa"] == pytest.approx(true["c"], rel=0.01)
    assert pf.values["p_supply_pa"] == pytest.approx(true["p_sup"], rel=0.002)
    assert pf.values["dead_volume_m3"] == pytest.approx(true["v_dead"], rel=0.03)
    assert pf.values["t_lost_s"] == pytest.approx(true["t_lost"], abs=1e-4)
    assert pf.rmse_kpa < 0.05 and not pf.on_bound


@pytest.mark.slow
def test_cli_pulses_identify_and_predict(tmp_path, capsys):
    with open(data_file("festo20_pulses.csv")) as fh:
        rows = list(csv.reader(fh))
    src = tmp_path / "pulses.csv"
    with open(src, "w", newline="") as fh:
        csv.writer(fh).writerows(rows[:1] + rows[1::4])
    out = tmp_path / "rig.json"
    assert main(["identify", "--pulses", str(src), "--volume-law", "geometric+dead",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "by rest length" in text and "geometric+dead" in text
    pred = tmp_path / "pred.csv"
    assert main(["predict", "--params", str(out), "--pulses", str(src), "--out",
                 str(pred)]) == 0
    got = load_pulses(pred)
    given = load_pulses(src)
    assert got["_header"] == given["_header"]
    np.testing.assert_array_equal(got["p_before_kpa"], given["p_before_kpa"])
    rise_err = (got["p_after_kpa"] - given["p_after_kpa"])
    assert np.sqrt(np.mean(rise_err ** 2)) < 10  # the fit predicts its own data
    from pam_casadi.params import load_parameters
    prm = load_parameters(out)
    supply_read = (prm["p_supply_pa"] - prm["p_atm_pa"]) / 1e3 + RIG_SENSOR_OFFSET_KPA
    below = given["p_before_kpa"] < supply_read
    assert below.sum() > 100
    # below supply an open inlet only fills (above it the flow reverses, as eq. (6) says)
    assert np.all(got["p_after_kpa"][below] > given["p_before_kpa"][below])


def test_pulse_file_errors_name_row_and_column(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("rest_length_m,contraction,pulse_ms,p_before_kpa,p_after_kpa\n"
                   "0.2,0.05,10,300,320\n0.2,0.05,-5,300,320\n")
    with pytest.raises(DataError, match="pulse_ms"):
        load_pulses(bad)


def test_holdout_row_ranges():
    rows, exps = parse_holdout("11-15", "t.csv", 15)
    assert list(rows) == [10, 11, 12, 13, 14] and exps == []
    rows, _ = parse_holdout("2,11-12", "t.csv", 15)
    assert list(rows) == [1, 10, 11]
    with pytest.raises(DataError, match="16"):
        parse_holdout("14-16", "t.csv", 15)


@pytest.mark.slow
def test_measured_pulses_need_the_measured_flow_form():
    """On the rig's pulses (measured, built-in), a rest length held out: the paper's flow
    form (m = 0.5) misses the rise by more than 4 kPa with every volume law; with the
    subsonic index fitted (ISO 6358-2) the chosen law is within 4 kPa, nothing on a bound,
    and m is far from 0.5 (the rig loses flow near supply faster than eq. (6))."""
    data = load_pulses(data_file("festo20_pulses.csv"))
    res = refit_pulses(data)
    iso1 = [r for r in res["laws"].values() if r["flow_form"] == "iso6358-1"]
    assert min(r["length"]["rmse_kpa"] for r in iso1) > 4.0
    chosen = res["laws"][res["chosen"]]
    assert chosen["flow_form"] == "iso6358-2"
    assert chosen["length"]["rmse_kpa"] < 4.0
    assert not res["fit"].on_bound
    m, se = res["fit"].values["subsonic_index_m"], res["fit"].std_error["subsonic_index_m"]
    assert m - 3 * se > 0.5
    assert res["n_rows"] == len(usable_rows(data))
    # no model of the rise beats the table's own scatter on a length it was not fitted to
    floor = res["repeatability_kpa"]
    assert len(floor) == 4
    for f in chosen["length"]["folds"]:
        assert f["rmse_kpa"] > floor[f["rest_length_m"]], (f, floor)


def _smooth_pulse_table(sigma, rng):
    """Pulses whose rise is a smooth curve of the pressure before per (test, contraction,
    width), plus white noise of deviation ``sigma[l0]`` [kPa]."""
    cols = {c: [] for c in ("rest_length_m", "contraction", "test", "pulse_ms",
                            "p_before_kpa", "p_after_kpa")}
    for l0, sd in sigma.items():
        for k in (0.0, 0.1):
            for test, ms in ((1, 10.0), (2, 5.0)):
                p = np.linspace(120, 600, 40)
                rise = (60 - 0.09 * p + 4e-5 * (p - 300) ** 2) * ms / 10 * (1 - k) / l0 ** 0.3
                for c, v in (("rest_length_m", l0), ("contraction", k), ("test", test),
                             ("pulse_ms", ms)):
                    cols[c] += [v] * p.size
                cols["p_before_kpa"] += list(p)
                cols["p_after_kpa"] += list(p + rise + rng.normal(0, sd, p.size))
    return {c: np.array(v, float) for c, v in cols.items()}


def test_repeatability_is_the_scatter_about_a_smooth_rise():
    """The estimate recovers the known noise per rest length, and none from a noiseless
    table."""
    sigma = {0.1: 4.0, 0.4: 1.5}
    data = _smooth_pulse_table(sigma, np.random.default_rng(7))
    got = repeatability_kpa(data, np.arange(data["p_before_kpa"].size))
    assert set(got) == set(sigma)
    for l0, sd in sigma.items():
        assert got[l0] == pytest.approx(sd, rel=0.15)
    clean = _smooth_pulse_table({0.1: 0.0, 0.4: 0.0}, np.random.default_rng(7))
    assert max(repeatability_kpa(clean, np.arange(clean["p_before_kpa"].size)).values()) < 1e-9
