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
    assert set(res["scope"]["not_tested"]) == {"valve_delay", "coulomb_friction",
                                               "hysteresis", "leakage", "supply_droop",
                                               "thermal", "damping_asymmetry",
                                               "force_hysteresis", "supply_line",
                                               "stribeck_friction"}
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
    from pam_app.synth import synthesize_steady
    from pam_casadi.data import STEADY_COLUMNS
    table = synthesize_steady(params, PlantEffects({"dead_volume": [6e-5]}), noise_deg=0.02,
                              noise_kpa=0.5, seed=4)
    path = tmp_path / "table.csv"
    write_csv(path, STEADY_COLUMNS, table)
    out = tmp_path / "d.json"
    assert main(["diagnose", str(path), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["verdict"] == "dead_volume"
    assert res["how_far"]["values"]["dead_volume"][0] == pytest.approx(6e-5, rel=0.3)
    assert res["ranking"][0]["improvement"] >= 3
