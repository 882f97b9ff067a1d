"""Bad input to ``pam diagnose``: clear messages, exit status 2, nothing overwritten (fast);
whole diagnoses through the CLI: Table 3, a table and traces of synthetic plants (marked
``diagnosis``)."""
import json

import pytest

from pam_app.cli import main
from pam_app.synth import experiment_set, synthesize
from pam_casadi.data import TRACE_COLUMNS, write_csv
from pam_casadi.effects import PlantEffects
from pam_casadi.paths import data_file


@pytest.fixture(scope="module")
def small_traces(tmp_path_factory, params):
    exps = dict(list(experiment_set("mix", seed=2).items())[:4])
    cols = synthesize(params, PlantEffects({"dead_volume": [6e-5]}), exps, dt=5e-3, seed=2)
    path = tmp_path_factory.mktemp("diag") / "traces.csv"
    write_csv(path, TRACE_COLUMNS, cols)
    return path, cols


def test_unknown_effect_names(small_traces, tmp_path, capsys):
    out = tmp_path / "d.json"
    assert main(["diagnose", str(small_traces[0]), "--effects", "dead_volume,bogus",
                 "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "dead_volume" in err and "Traceback" not in err
    assert not out.exists()


def test_one_experiment_cannot_be_held_out(small_traces, tmp_path, capsys):
    path, cols = small_traces
    one = cols["experiment"] == cols["experiment"][0]
    single = tmp_path / "one.csv"
    write_csv(single, TRACE_COLUMNS, {k: v[one] for k, v in cols.items()})
    assert main(["diagnose", str(single), "--json", str(tmp_path / "d.json")]) == 2
    err = capsys.readouterr().err
    assert "one.csv" in err and "at least two" in err


def test_existing_output_is_kept(small_traces, tmp_path, capsys):
    out = tmp_path / "d.json"
    out.write_text("mine")
    assert main(["diagnose", str(small_traces[0]), "--json", str(out)]) == 2
    assert out.read_text() == "mine"
    assert "--force" in capsys.readouterr().err


@pytest.mark.diagnosis
def test_no_pressure_columns_reduce_the_scope(small_traces, tmp_path):
    path, cols = small_traces
    keep = [c for c in TRACE_COLUMNS if c not in ("p1_kpa", "p2_kpa")]
    nop = tmp_path / "angle_only.csv"
    write_csv(nop, keep, {k: cols[k] for k in keep})
    assert "p1_kpa" not in nop.read_text().splitlines()[0]
    out = tmp_path / "d.json"
    assert main(["diagnose", str(nop), "--effects", "dead_volume,sensor_offset,"
                 "coulomb_friction", "--json", str(out), "--jobs", "1"]) == 0
    res = json.loads(out.read_text())
    assert "sensor_offset" in res["scope"]["not_tested"]
    assert any("no pressure" in n for n in res["scope"]["notes"])
    assert res["baseline"]["holdout_rmse"]["p1_kpa"] is None
    # only the testable candidates are ranked, on the signals there are
    assert {r["effect"] for r in res["ranking"]} == {"dead_volume", "coulomb_friction"}
    assert all(r["holdout_rmse"]["p1_kpa"] is None for r in res["ranking"])
    # the finding from the angle alone: the plant's dead volume is ranked first, with strong
    # training evidence, and friction is not; but its refit uses up its evaluations, so
    # it is not significant and no verdict is given
    first, other = res["ranking"]
    assert first["effect"] == "dead_volume" and first["train_delta_bic"] < -10
    assert first["lr_p_value"] < 1e-3 and first["improvement"] > other["improvement"]
    assert not first["converged"] and not first["significant"]
    assert not other["significant"] and other["train_delta_bic"] > 0
    assert res["verdict"] == "none" and res["how_far"] is None


@pytest.mark.diagnosis
def test_table3_runs_and_reports(tmp_path):
    out, rep, plots = tmp_path / "t3.json", tmp_path / "t3.md", tmp_path / "plots"
    assert main(["diagnose", str(data_file("table3_measured.csv")), "--json", str(out),
                 "--report", str(rep), "--plots", str(plots)]) == 0
    res = json.loads(out.read_text())
    assert res["data"]["kind"] == "steady"
    assert res["split"]["holdout"] == [2, 4, 6, 8, 10, 12, 14]
    # rest states simulated (the default): the path-dependent effects are tested too,
    # and none is significant: friction and hysteresis do not carry the long openings' gap
    assert set(res["scope"]["not_tested"]) == {"valve_delay", "leakage", "supply_droop",
                                               "thermal", "damping_asymmetry", "supply_line"}
    assert "held for 2 s" in " ".join(res["scope"]["notes"])
    tried = {r["effect"]: r for r in res["ranking"]}
    for name in ("coulomb_friction", "stribeck_friction", "hysteresis", "force_hysteresis"):
        assert not tried[name]["significant"]
    # the paper's p1 error grows with the opening time; the selected effect must explain
    # most of it on rows it was not fitted to
    trend = next(t for t in res["trend"] if t["model"] == "baseline"
                 and t["signal"] == "p1_final_kpa")
    assert abs(trend["correlation"]) > 0.9
    assert res["verdict"] != "none" and res["ranking"][0]["significant"]
    before = res["how_far"]["holdout_rmse_before"]["p1_final_kpa"]
    assert res["how_far"]["holdout_rmse_after"]["p1_final_kpa"] < before / 3
    assert "Verdict" in rep.read_text()
    assert sorted(p.name for p in plots.iterdir()) == ["localization.png", "ranking.png",
                                                       "responses.png"]


@pytest.mark.diagnosis
def test_steady_table_with_a_withheld_dead_volume(params, tmp_path):
    """A dead volume acts on the air, not on the path: the fast torque-balance rest states
    find it (the simulated ones are tested on Table 3 and the friction table)."""
    from pam_app.synth import synthesize_steady
    from pam_casadi.data import STEADY_COLUMNS
    table = synthesize_steady(params, PlantEffects({"dead_volume": [6e-5]}), noise_deg=0.02,
                              noise_kpa=0.5, seed=4)
    path = tmp_path / "table.csv"
    write_csv(path, STEADY_COLUMNS, table)
    out = tmp_path / "d.json"
    assert main(["diagnose", str(path), "--json", str(out), "--table-rest", "balance"]) == 0
    res = json.loads(out.read_text())
    assert res["verdict"] == "dead_volume"
    assert res["how_far"]["values"]["dead_volume"][0] == pytest.approx(6e-5, rel=0.3)
    assert res["ranking"][0]["improvement"] >= 3


@pytest.fixture(scope="module")
def friction_table(params, tmp_path_factory):
    """Exhaust pulses of the separately written plant with Stribeck joint friction
    (sliding 1.5 N m, static 2.5 N m, its sign 0.01 rad/s wide, a little viscous
    friction): its arm sticks 0.8-1.9 deg short of the torque balance."""
    import numpy as np

    from benchmarks.independent_plant import IndependentPlant, write_rest_table
    plant = IndependentPlant(params.to_dict(), {"stribeck_friction": {
        "coulomb_nm": 1.5, "static_nm": 2.5, "stribeck_speed_rad_s": 0.1,
        "viscous_nm_s": 0.05}})
    path = tmp_path_factory.mktemp("friction") / "table.csv"
    write_rest_table(path, plant, np.round(np.arange(0.1, 1.55, 0.1), 2), seed=5)
    return path


@pytest.mark.diagnosis
def test_friction_on_a_table_is_found_on_simulated_rest_states(friction_table, tmp_path):
    """With each row's experiment simulated to its reading (the default), the joint
    friction is named
    (Stribeck: the library's Coulomb law alone creeps to the balance), its smooth sign's
    width and its static level within 15 % of the plant's, the held-out error cut 4x and
    nothing left above the floor; on the frictionless torque balance the friction
    candidates are not tested and other effects absorb the gap (a sensor offset then the
    mounting): what a table diagnosed without the path says."""
    out = tmp_path / "d.json"
    assert main(["diagnose", str(friction_table), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["verdict"] == "stribeck_friction" and res["selected"] == ["stribeck_friction"]
    first = res["ranking"][0]
    assert first["improvement"] > 4
    par = first["params"]
    assert par["friction_speed_rad_s"]["ci95"][0] < 0.01 < par["friction_speed_rad_s"]["ci95"][1]
    static = par["friction_nm"]["value"] + par["friction_breakaway_nm"]["value"]
    assert static == pytest.approx(2.5, rel=0.15)
    assert not res["noise_floor"]["remains"]
    assert "coulomb_friction" not in res["scope"]["not_tested"]
    bal = tmp_path / "b.json"
    assert main(["diagnose", str(friction_table), "--json", str(bal),
                 "--table-rest", "balance"]) == 0
    res = json.loads(bal.read_text())
    assert {"coulomb_friction", "stribeck_friction"} <= set(res["scope"]["not_tested"])
    assert "stribeck_friction" not in res["selected"]


def test_table_rest_is_refused_for_traces(tmp_path, capsys):
    """--table-rest names how a steady table's rest states are found: on traces it is bad
    input (exit 2), and nothing is written."""
    out = tmp_path / "d.json"
    path = tmp_path / "tr.csv"
    path.write_text(",".join(TRACE_COLUMNS) + "\n")
    assert main(["diagnose", str(path), "--json", str(out), "--table-rest", "balance"]) == 2
    assert "--table-rest applies to steady-state tables" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.diagnosis
def test_clean_table_of_the_separate_plant_gives_none(params, tmp_path):
    """The same plant without friction, its rows' rest states simulated: nothing named."""
    import numpy as np

    from benchmarks.independent_plant import IndependentPlant, write_rest_table
    path = tmp_path / "clean.csv"
    write_rest_table(path, IndependentPlant(params.to_dict()),
                     np.round(np.arange(0.1, 1.55, 0.1), 2), seed=5)
    out = tmp_path / "d.json"
    assert main(["diagnose", str(path), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["verdict"] == "none" and not res["noise_floor"]["remains"]
