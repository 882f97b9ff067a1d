"""Which subsystem carries a steady table's gap (identification.diagnosis.subsystem)."""
import json

import numpy as np
import pytest

from identification import static_balance as sb
from identification.diagnosis import subsystem as ss
from pam_casadi.muscle import muscle_volume
from pam_casadi.steady import predict_steady_table


@pytest.fixture(scope="module")
def geometry_fitted(params, table3):
    """The calibrated set with its geometry and mounting spring fitted to Table 3's ten
    shortest openings at their measured pressures, as ``benchmarks/extrapolation_laws.py``
    does (its "datasheet surface" line)."""
    return sb.fit_balance(params, table3, range(10), range(10, 15)).params


def test_rows_the_model_made_balance_everywhere(params, table3):
    """At rest states simulated by the model itself both residuals vanish (to the
    rootfinder's tolerance) and no row carries a gap."""
    sim = predict_steady_table(table3, params)
    res = ss.rest_state_balance(sim, params)
    assert len(res["rows"]) == 15
    assert max(abs(r["torque_nm"]) for r in res["rows"]) < 1e-6
    assert max(abs(v) for r in res["rows"] for v in r["pressure_kpa"].values()) < 1e-6
    assert {r["subsystem"] for r in res["rows"]} == {"neither"}
    assert res["ranges"] == [res["ranges"][0]] and res["ranges"][0]["rows"] == [1, 15]
    assert "holds within noise" in res["sentence"]
    json.dumps(res)


def test_a_wrong_force_law_is_the_mechanics(params, table3):
    """A plant whose muscles pull 1/0.9 times what the model's force law says: the torque
    the model leaves at the plant's rest states is positive (muscle 1, at the higher
    pressure, loses more), linear in the scale's error (the scale multiplies the surface,
    eq. (3)), grows with the opening, and where it leaves its interval the rows go to
    mechanics, none to the air: given the plant's angle, the air finds the pressures."""
    plant = params.replace(force_scale=1.0)
    sim = predict_steady_table(table3, plant)
    res = ss.rest_state_balance(sim, plant.replace(force_scale=0.9))
    t = np.array([r["torque_nm"] for r in res["rows"]])
    assert np.all(t > 0) and np.all(np.diff(t) > 0)
    twice = ss.rest_state_balance(sim, plant.replace(force_scale=0.8), rows=[14])
    assert twice["rows"][0]["torque_nm"] == pytest.approx(2 * t[14], rel=1e-6)
    verdicts = [r["subsystem"] for r in res["rows"]]
    assert verdicts[4:] == ["mechanics"] * 11
    assert set(verdicts[:4]) == {"neither"}  # 0.04-0.13 N m, inside +-0.16 N m
    assert res["sentence"].startswith("Rows 5-15: a torque of 0.16 to 0.48 N m")
    # all of it within the joint friction the overshoots allow: named so
    assert "(within the 0.52 N m friction allowance): mechanics (or joint friction), not " \
        "air" in res["sentence"]
    stronger = ss.rest_state_balance(sim, plant.replace(force_scale=0.9), friction_nm=0.3)
    assert "(above the 0.30 N m friction allowance from row 10): mechanics, not air" \
        in stronger["sentence"]
    # the force law is not in the air's residual where the valve stays shut (to the
    # integrator's tolerance along a different path: reltol 1e-8 of 650 kPa)
    assert max(abs(r["pressure_kpa"]["p1"]) for r in res["rows"]) < 1e-3


@pytest.mark.parametrize("change", [{"C_m3_per_s_pa": 0.7}, {"dead_volume_m3": None}],
                         ids=["valve_conductance", "dead_volume"])
def test_an_air_side_change_is_the_air(params, table3, change):
    """A plant with a smaller valve conductance, or a dead volume the model lacks: the
    force law balances the plant's rest states exactly, the pressures at the measured
    angle miss, and no row is put on the mechanics."""
    name = next(iter(change))
    value = 2e-5 if name == "dead_volume_m3" else change[name] * params[name]
    plant = params.replace(**{name: value})
    sim = predict_steady_table(table3, plant)
    res = ss.rest_state_balance(sim, params)
    assert max(abs(r["torque_nm"]) for r in res["rows"]) < 1e-6
    verdicts = [r["subsystem"] for r in res["rows"]]
    assert "mechanics" not in verdicts and "both" not in verdicts
    assert verdicts.count("air") >= 12
    assert "air, not mechanics" in res["sentence"]


def test_table3_long_openings_leave_a_torque_no_air_explains(geometry_fitted, table3):
    """Table 3 with the geometry fitted on its ten shortest openings: rows 11-15 leave a
    significant negative torque (the model's muscle 1 out-pulls muscle 2 at the plant's
    rest state), growing with the opening, beyond the joint friction. The
    independent computations: ``static_balance.torque_left`` (the extrapolation
    benchmark's column, -0.69 to -2.06 N m for this law) and the rest angle the force
    law alone gives at the measured pressures, beyond the measured one on the side the
    torque drives the arm."""
    res = ss.rest_state_balance(table3, geometry_fitted)
    long = res["rows"][10:]
    t = np.array([r["torque_nm"] for r in long])
    assert np.allclose(t, sb.torque_left(geometry_fitted, table3, range(10, 15)),
                       rtol=1e-9, atol=1e-12)
    assert np.all(t < 0) and np.all(np.diff(t) < 0)
    assert -2.3 < t.min() < -1.8 and -0.9 < t.max() < -0.5
    assert all(r["torque_significant"] for r in long)
    assert all(r["subsystem"] in ("mechanics", "both") for r in long)
    assert all(r["beyond_friction"] for r in long)
    theta_rest, _ = sb.rest_angles(geometry_fitted, table3, range(10, 15))
    assert np.all(theta_rest < table3["theta_final_deg"][10:])
    # the short openings the geometry was fitted on balance within friction
    assert max(abs(r["torque_nm"]) for r in res["rows"][:10]) < ss.FRICTION_ALLOWANCE_NM
    assert res["sentence"].startswith("Rows 10-15: a torque of -0.28 to -2.1 N m")
    assert "(above the 0.52 N m friction allowance from row 11)" in res["sentence"]


def test_table3_closed_muscle_tests_the_volume_law_alone(params, table3):
    """Muscle 1's valve stays shut in Table 3: its air residual at the measured angle is
    Boyle's law on the volume law alone, written out here in numpy
    (``P1_0 V1(k0) = P1 V1(k1(theta_m))``, readings through the sensor offset). On the
    real table it leaves its interval from row 2 on with the model's dead volume of 0,
    the measured p1 above the model's (its volume grows too much with contraction); a
    dead volume of 40 cm3 closes it on every row."""
    res = ss.rest_state_balance(table3, params)
    def vol(k):
        return float(muscle_volume(k, params))
    k1 = params["k0"] - params["r_m"] * np.radians(table3["theta_final_deg"]) \
        / params["l0_m"]
    ratio = np.array([vol(params["k0"]) / vol(k) for k in k1])
    p0 = params["p_atm_pa"] + 1e3 * table3["p1_initial_kpa"] - params["p1_sensor_offset_pa"]
    p_m = params["p_atm_pa"] + 1e3 * table3["p1_final_kpa"] - params["p1_sensor_offset_pa"]
    boyle = (p0 * ratio - p_m) / 1e3
    got = np.array([r["pressure_kpa"]["p1"] for r in res["rows"]])
    assert np.allclose(got, boyle, atol=1e-3)
    assert all(r["pressure_significant"]["p1"] for r in res["rows"][1:])
    assert np.all(got[1:] < 0)
    dead = ss.rest_state_balance(table3, params.replace(dead_volume_m3=4e-5))
    assert not any(r["pressure_significant"]["p1"] for r in dead["rows"])


def test_the_interval_scales_with_the_noise(params, table3):
    """Twice every reading's sigma: twice every half-width (the residuals are linear in
    the readings' errors)."""
    base = ss.rest_state_balance(table3, params, rows=[0, 7, 14])
    sig = {k: 2 * v for k, v in base["sigma"].items()}
    wide = ss.rest_state_balance(table3, params, rows=[0, 7, 14], sigma=sig)
    for a, b in zip(base["rows"], wide["rows"]):
        assert b["torque_ci95"][1] == pytest.approx(2 * a["torque_ci95"][1], rel=1e-2)
        for m in ("p1", "p2"):
            assert b["pressure_ci95"][m][1] == pytest.approx(2 * a["pressure_ci95"][m][1],
                                                             rel=1e-2)
        assert b["torque_nm"] == pytest.approx(a["torque_nm"], rel=1e-12)
    assert [r["row"] for r in base["rows"]] == [1, 8, 15]


def test_a_missing_reading_is_unknown_and_json_null(params, table3):
    """A row without its angle is not assessed; its numbers are JSON nulls."""
    t = {c: np.array(v, float).copy() for c, v in table3.items()}
    t["theta_final_deg"][2] = np.nan
    res = ss.rest_state_balance(t, params, rows=[1, 2])
    assert [r["subsystem"] for r in res["rows"]][1] == "unknown"
    assert res["rows"][1]["torque_nm"] is None
    assert "row 3 not assessed" in res["sentence"]
    json.loads(json.dumps(res))


def test_the_law_family_and_markdown(params, table3):
    """Other force laws' torques at the same states, and the report's table."""
    family = [("weaker", params.replace(force_scale=0.8)), ("same", params)]
    sim = predict_steady_table(table3, params)
    res = ss.rest_state_balance(sim, params, rows=range(3), law_family=family)
    assert res["n_laws"] == 2
    assert res["rows"][0]["laws"]["same"] == pytest.approx(0.0, abs=1e-6)
    assert res["rows"][2]["laws"]["weaker"] > 0.15
    lines = ss.markdown_lines(res)
    assert lines[0] == res["sentence"]
    assert sum(line.startswith("| 1 |") for line in lines) == 1


def test_bad_arguments_are_named(params, table3):
    with pytest.raises(ValueError, match="sigma"):
        ss.rest_state_balance(table3, params, sigma={"theta_final_deg": -1.0})
    with pytest.raises(ValueError, match="friction_nm"):
        ss.rest_state_balance(table3, params, friction_nm=np.nan)
