import json

import numpy as np
import pytest

from pam_app.calibrate import calibrate
from pam_casadi.errors import DataError
from pam_casadi.params import (
    NAMES,
    REQUIRED_JSON_KEYS,
    SPECS,
    default_parameters,
    gear_radius_from_table4,
    load_parameters,
    parameters_from_json_dict,
    symbols,
)
from pam_casadi.paths import data_file


def test_every_parameter_documented():
    assert len(NAMES) == len(set(NAMES))
    for s in SPECS:
        assert s.unit and s.description and s.source, s.name


def test_symbolic_vector_matches_table():
    p, named = symbols()
    assert p.numel() == len(NAMES) and list(named) == NAMES


def test_json_round_trip(params, tmp_path):
    d = params.to_dict()
    for key in REQUIRED_JSON_KEYS:
        assert key in d
    assert d["force_poly"]["k_unit"] == "fraction" and d["force_poly"]["p_unit"] == "kPa"
    assert d["p_supply_kpa"] == pytest.approx(600.0)  # gauge, like every file pressure
    path = tmp_path / "p.json"
    params.save(path)
    back = load_parameters(path)
    np.testing.assert_array_equal(back.vector(), params.vector())
    with pytest.raises(Exception, match="exists"):
        params.save(path)


def test_files_without_the_line_inlet_index_keep_the_valves(params):
    """A file from before ``supply_line_index_m`` existed: its line inlet keeps the valves'
    subsonic index, as it had (within the inlet index's range)."""
    d = json.loads(params.replace(subsonic_index_m=1.25).to_json())
    d.pop("supply_line_index_m")
    assert parameters_from_json_dict(d, "old.json")["supply_line_index_m"] == 1.25
    d["subsonic_index_m"] = 1.9
    assert parameters_from_json_dict(d, "old.json")["supply_line_index_m"] == 1.5
    d["supply_line_index_m"] = 0.8
    assert parameters_from_json_dict(d, "new.json")["supply_line_index_m"] == 0.8
    d["supply_line_index_m"] = 1.8
    with pytest.raises(DataError, match="supply_line_index_m"):
        parameters_from_json_dict(d, "bad.json")


def test_gear_radius_from_table4(table4):
    theta = np.radians(table4["theta_final_deg"])
    dk = table4["k2_final_percent"] / 100 - 0.108
    r = gear_radius_from_table4()
    assert np.sqrt(np.mean((dk - r * theta / 0.25) ** 2)) < 0.001  # within the 0.1 % rounding
    assert 0.02 < r < 0.04


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.pop("r_m"), "missing key"),
    (lambda d: d.update(J_kgm2="heavy"), "J_kgm2"),
    (lambda d: d.update(J_kgm2=-1.0), "J_kgm2"),
    (lambda d: d.update(volume_poly_m3=[1, 2]), "volume_poly_m3"),
    (lambda d: d["force_poly"]["coefficients"].pop("a32"), "a32"),
    (lambda d: d.update(b_critical=1.5), "b_critical"),
])
def test_bad_parameter_files(params, mutate, message):
    d = json.loads(params.to_json())
    mutate(d)
    with pytest.raises(DataError, match=message):
        parameters_from_json_dict(d, "bad.json")


def test_unreadable_json(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text("{ not json")
    with pytest.raises(DataError, match=r"broken.json: not valid JSON.*line 1"):
        load_parameters(p)
    with pytest.raises(DataError, match="cannot read"):
        load_parameters(tmp_path / "absent.json")


@pytest.mark.slow
def test_stored_calibration_is_reproducible():
    # data/calibration.json is what `pam calibrate` computes, not a typed-in number
    stored = json.loads(data_file("calibration.json").read_text())
    fresh = calibrate()
    assert fresh["quantity"] == stored["quantity"] == "C_m3_per_s_pa"
    for k, v in stored["values"].items():
        assert fresh["values"][k] == pytest.approx(v, rel=1e-4)
    # the rejected candidate really is worse on the fitted column
    cands = fresh["candidates"]
    assert cands["C_m3_per_s_pa"]["rmse"]["p2_final_kpa"] < \
        cands["dead_volume_m3"]["rmse"]["p2_final_kpa"]
    cal = default_parameters()
    assert cal["C_m3_per_s_pa"] == stored["values"]["C_m3_per_s_pa"]
    assert default_parameters("datasheet")["C_m3_per_s_pa"] == 2.6167e-9
