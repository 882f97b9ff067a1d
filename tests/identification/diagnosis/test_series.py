"""Isometric pressure series through the one diagnosis pipeline: the same stages, rule and
JSON as traces and tables, scored on each plateau's level and on the shape within it."""
import json

import numpy as np
import pytest

from identification.diagnosis import DiagnosisSettings, diagnose
from identification.diagnosis.cases import default_series_holdout
from identification.heat_exchange import prepare
from identification.pulses import RIG_SENSOR_OFFSET_KPA
from identification.series_data import cell_components
from pam_app.cli import main
from pam_casadi.data import load_pressure_series
from pam_casadi.model import ActuatorModel
from pam_casadi.paths import data_file


def test_cell_components_split_the_squares(rng):
    """Level and shape of plateaus are orthogonal parts of the residuals: their squares add
    up to the residuals' (NaN left out), a constant offset per plateau is all level."""
    r = rng.normal(size=30)
    r[[3, 17]] = np.nan
    seg = np.repeat([0, 1, 2], 10)
    parts = cell_components("p", r, seg)
    level, within = parts["p: plateau level"], parts["p: within plateau"]
    assert np.nansum(level ** 2) + np.nansum(within ** 2) == pytest.approx(np.nansum(r ** 2))
    offset = cell_components("p", np.repeat([1.0, -2.0, 3.0], 10), seg)
    assert np.allclose(offset["p: within plateau"], 0.0)
    assert offset["p: plateau level"] ** 2 @ np.ones(3) == pytest.approx(10 * (1 + 4 + 9))
    assert list(cell_components("p", r)) == ["p"]


def test_default_holdout_keeps_every_protocol_in_training(synthetic_series):
    _, path = synthetic_series
    series = prepare(load_pressure_series(path))
    hold = default_series_holdout(series)
    assert hold == [s.label for s in series if s.rest_length_m == 0.3]
    one = [s for s in series if s.rest_length_m == 0.2]
    assert default_series_holdout(one) == [one[-1].label]


def _diagnose(path, **kw):
    data = load_pressure_series(path)
    rep = diagnose(ActuatorModel(), series=(data, prepare(data)), source=str(path),
                   settings=DiagnosisSettings(jobs=2, **kw))
    return rep.to_dict()


@pytest.mark.slow
def test_series_plants_answered_by_the_pipeline(independent_series_plants):
    """Separately written plants (mass and energy of the air, their own leak law): the heat
    exchange is named with its time constant inside its interval, an isothermal plant gets
    no effect, and a leak, whose plateaus fall too, is not taken for heat exchange."""
    res = _diagnose(independent_series_plants["thermal"])
    assert res["kind"] == "series" and res["verdict"] == "thermal"
    assert res["selected"] == ["thermal"]
    tau = res["ranking"][0]["params"]["heat_time_s"]
    assert tau["value"] == pytest.approx(0.5, rel=0.05)
    assert tau["ci95"][0] < 0.5 < tau["ci95"][1]
    assert res["how_far"]["improvement"] > 1.5
    assert res["ranking"][0]["cv_best_cell"] == "pressure_kpa: within plateau"
    assert res["scope"]["not_tested"]["coulomb_friction"].startswith("the muscle is clamped")
    assert res["timing"]["total_s"] > 0 and res["baseline"]["holdout_rmse"]["pressure_kpa"]
    iso = _diagnose(independent_series_plants["isothermal"])
    assert iso["verdict"] == "none"
    leak = _diagnose(independent_series_plants["leak"])
    assert leak["verdict"] == "leakage" and "thermal" not in leak["selected"]


@pytest.mark.slow
def test_measured_series_name_the_heat_exchange(tmp_path):
    """The rig's raw series (measured, built-in), one rest length held out: thermal is
    selected on the shape within the plateaus (the pulse's heat relaxing), its time
    constant determined and inside the range the all-series fit of
    :mod:`identification.heat_exchange` gives (0.41 s, README); what remains is the
    plateau level (the rise per pulse): the rig's own pulse-to-pulse scatter of the rise
    (read off the data, 14x the pressure channel's count) holds most of it."""
    out = tmp_path / "d.json"
    assert main(["diagnose", str(data_file("festo20_series.csv")), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["kind"] == "series" and res["verdict"] == "thermal"
    th = res["ranking"][0]
    tau = th["params"]["heat_time_s"]
    assert 0.2 < tau["value"] < 1.5 and tau["ci95"][0] > 0.1
    assert th["holdout_improvement_per_cell"]["pressure_kpa: within plateau"] > 1.25
    assert th["cv_ci95"][0] > 1.0
    nf = res["noise_floor"]
    assert nf["signals"]["pressure_kpa"]["phase"] == "plateau level"
    split = nf["layers"]["pressure_kpa"]
    reading, pulse, repeat = split["layers"]
    assert repeat["floor"] is None     # tests 5 and 8 differ in pulse width: no repeats
    assert pulse["floor"] > 10 * reading["floor"] and nf["source"] == pulse["name"]
    assert 1.0 < split["ratio"] < 1.2 and not nf["remains"]
    assert pulse["share"] > 0.75 and split["structure_share"] < 0.25
    assert res["headline"].startswith("The baseline's held-out error lies most in "
                                      "pressure_kpa, plateau level")
    # the rig's one sensor reads muscle 1: the sensor-offset candidate frees its offset
    # only (muscle 2's, which no reading depends on, stays where it started)
    offset = next(r for r in res["ranking"] if r["effect"] == "sensor_offset")
    assert offset["params"]["p2_sensor_offset_pa"]["value"] == 0.0
    assert offset["params"]["p1_sensor_offset_pa"]["value"] != RIG_SENSOR_OFFSET_KPA * 1e3


@pytest.mark.slow
@pytest.mark.parametrize("l0", ["0.120", "0.228"])
def test_measured_series_of_one_rest_length(tmp_path, l0):
    """One rest length of the rig's series alone (one series of the largest contraction and
    the last test held out): thermal again, its time constant determined. The shortest
    muscle (9.8 cm) alone gives none: its three training series' cross-validation puts
    the thermal model's gain in the plateau levels, the held-out series in the shape
    within the plateaus (x1.26), and the rule asks both of one cell."""
    rows = [r for r in data_file("festo20_series.csv").read_text().splitlines()[1:]
            if r.split(",")[0] == l0]
    path = tmp_path / "one.csv"
    path.write_text(data_file("festo20_series.csv").read_text().splitlines()[0] + "\n"
                    + "\n".join(rows) + "\n")
    res = _diagnose(path)
    assert res["verdict"] == "thermal"
    tau = res["ranking"][0]["params"]["heat_time_s"]
    assert tau["determined"] and tau["ci95"][0] > 0.02
