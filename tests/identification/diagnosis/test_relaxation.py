"""The sign test of heat exchange against a leak (:mod:`identification.diagnosis.relaxation`):
on the separately written series plants emptied by outlet openings, on the rig's measured
raw series (built-in subset), and through ``pam diagnose`` on the rig's raw command format."""
import json

import numpy as np
import pytest

from identification.diagnosis.relaxation import PHASES, relaxation_summary, relaxations
from pam_app.cli import main
from pam_casadi.data import load_pressure_series
from pam_casadi.paths import data_file

P_ATM_KPA = 101.325


@pytest.mark.parametrize("plant, reading", [("thermal", "heat exchange"),
                                            ("leak", "leak to atmosphere")])
def test_sign_of_the_closed_intervals_tells_heat_from_a_leak(exhausted_series_plants, plant,
                                                              reading):
    res = relaxation_summary(load_pressure_series(exhausted_series_plants[plant]), P_ATM_KPA)
    assert res["reading"] == reading
    fill, empty = (res["phases"][p] for p in PHASES)
    assert fill["n_series"] == empty["n_series"] == 6
    assert fill["median_percent"] < 0
    assert (empty["median_percent"] > 0) == (plant == "thermal")


def test_isothermal_tight_muscle_decides_nothing(exhausted_series_plants):
    """No heat exchange and no leak: the closed intervals hold their pressure to within
    the readings' noise (0.3 kPa), so no sign is claimed."""
    res = relaxation_summary(load_pressure_series(exhausted_series_plants["isothermal"]),
                             P_ATM_KPA)
    assert res["reading"] == "not decided"
    assert all(abs(v["median_percent"]) < 0.1 for v in res["phases"].values())


def test_thermal_plant_change_matches_its_own_relaxation(exhausted_series_plants):
    """Each interval's change is read from the readings alone: its size is what the
    plant's exponential relaxation leaves between the interval's ends."""
    rel = relaxations(load_pressure_series(exhausted_series_plants["thermal"]), P_ATM_KPA)
    after_fill = [r for r in rel if r["phase"] == PHASES[0]]
    assert after_fill and all(0.2 < r["window_s"] < 0.45 for r in after_fill)
    assert all(abs(r["step_kpa"]) >= 1.5 for r in rel)


def test_measured_exhaust_phase_recovers(tmp_path):
    """The rig's raw series (measured: whole tests 5 and 8 of the unkinked 9.8 and 39.7 cm
    muscles): after inlet pulses the pressure falls, after outlet openings it recovers by
    about 1 % of the absolute pressure (the source README's median, 1.0 % above 300 kPa),
    each sign decided over the four tests."""
    res = relaxation_summary(load_pressure_series(data_file("festo20_timeseries.csv")),
                             P_ATM_KPA)
    assert res["reading"] == "heat exchange"
    fill, empty = (res["phases"][p] for p in PHASES)
    assert fill["ci95_percent"][1] < 0 < empty["ci95_percent"][0]
    assert 0.5 < empty["median_percent"] < 1.5
    assert -1.0 < fill["median_percent"] < -0.2


def test_raw_command_format_reads_the_openings():
    """Inlet runs of two and three 5 ms samples are one 10 ms command at two phases of the
    grid (tests 5), one and two samples 5 ms (test 8); the outlet's each."""
    data = load_pressure_series(data_file("festo20_timeseries.csv"))
    for _, _, test, rows in data["_series"]:
        pm, em = data["pulse_ms"][rows], data["exhaust_ms"][rows]
        assert np.allclose(pm[pm > 0], 10.0 if test == 5 else 5.0)
        assert np.ptp(em[em > 0]) < 1e-6 and (em > 0).sum() > 40


@pytest.mark.slow
def test_diagnose_reads_the_rig_raw_format(tmp_path, exhausted_series_plants):
    """``pam diagnose`` on the raw command format: the inflation phase is fitted (thermal
    on the thermal plant, leakage on the leaking one), the exhaust phase read by the sign
    test, which agrees with the selection on both."""
    for plant, effect, reading in (("thermal", "thermal", "heat exchange"),
                                   ("leak", "leakage", "leak to atmosphere")):
        out = tmp_path / f"{plant}.json"
        assert main(["diagnose", str(exhausted_series_plants[plant]), "--json",
                     str(out)]) == 0
        res = json.loads(out.read_text())
        assert res["kind"] == "series" and res["verdict"] == effect
        assert res["relaxation"]["reading"] == reading and res["relaxation"]["agrees"]
        assert any("exhaust phase" in n for n in res["scope"]["notes"])


@pytest.mark.slow
def test_measured_raw_tests_report_what_the_fit_leaves_out(tmp_path):
    """The built-in raw tests (two muscles, the longer held out): the inflation phase alone
    selects nothing, the exhaust phase says heat exchange, and the verdict's caveat and the
    headline say that the selection does not carry it."""
    out = tmp_path / "raw.json"
    assert main(["diagnose", str(data_file("festo20_timeseries.csv")), "--json",
                 str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["kind"] == "series" and res["verdict"] == "none"
    assert res["relaxation"]["reading"] == "heat exchange"
    assert res["relaxation"]["agrees"] is False
    assert "says heat exchange" in res["verdict_caveat"]
    assert res["headline"].endswith("say heat exchange.")
