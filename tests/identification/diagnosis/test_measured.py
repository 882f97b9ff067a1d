"""pam diagnose on measured muscle tables: force map and pulse table (pressure series go
through the one pipeline: ``test_series.py``)."""
import json

import pytest

from identification.diagnosis.measured import _verdict, force_map_scatter_n
from pam_app.cli import main
from pam_app.diagnose import data_kind
from pam_casadi.data import load_force_map
from pam_casadi.paths import data_file


def test_rule_on_rest_lengths():
    base = {"pooled": 10.0, "folds": [10, 10, 10, 10], "on_bound": []}
    rows, verdict = _verdict(base, {
        "good": {"pooled": 5.0, "folds": [5, 5, 5, 6], "on_bound": []},
        "small": {"pooled": 9.5, "folds": [9, 9, 9, 9], "on_bound": []},
        "one_length": {"pooled": 4.0, "folds": [1, 11, 11, 11], "on_bound": []},
        "bound": {"pooled": 3.0, "folds": [3, 3, 3, 3], "on_bound": ["C_m3_per_s_pa"]}})
    assert verdict == "good"
    why = {r["candidate"]: r["why_not"] for r in rows}
    assert "x1.05" in why["small"][0] and "1 of 4" in why["one_length"][0]
    assert "C_m3_per_s_pa" in why["bound"][0]


def test_force_map_scatter_is_the_spread_between_tests():
    data = {"rest_length_m": [0.2] * 6, "contraction": [0.0] * 6, "test": [1, 1, 1, 2, 2, 2],
            "pressure_kpa": [100, 200, 300, 100, 200, 300], "force_n": [10, 20, 30, 14, 24, 34]}
    import numpy as np
    data = {k: np.array(v, float) for k, v in data.items()}
    # each test 2 N from the two-test mean, 4 N from the other test: sqrt(16 / 2) = 2.83 N
    assert force_map_scatter_n(data) == pytest.approx(np.sqrt(8.0))


def test_pulse_table_floor_with_repeats(tmp_path):
    """A repeat of the rig's test 4 (the same rises with 1 kPa more scatter and 1.5 kPa
    higher) makes the between-test layer: it sits above the pulse-to-pulse layer by about
    the drift (1.5 kPa between the two tests, 1.06 kPa for one)."""
    import numpy as np

    from identification.diagnosis.measured import pulse_floor_layers
    from pam_casadi.data import load_pulses
    d = load_pulses(data_file("festo20_pulses.csv"))
    four = np.flatnonzero(d["test"] == 4)
    rng = np.random.default_rng(7)
    rep = {k: np.concatenate([v, v[four]]) for k, v in d.items() if k != "_header"}
    n = four.size
    rep["test"][-n:] = 3
    rep["p_after_kpa"][-n:] += 1.5 + rng.normal(0, 1.0, n)
    alone = dict(pulse_floor_layers(d))
    layers = pulse_floor_layers(rep)
    (_, reading), (_, pulse), (_, between) = layers
    assert alone["drift between repeated tests of one protocol"] is None
    assert pulse > reading and between is not None
    drift = np.sqrt(between ** 2 - pulse ** 2)
    assert drift == pytest.approx(1.5 / np.sqrt(2), rel=0.1)


def test_data_kinds():
    assert data_kind(data_file("festo20_plateaus.csv")) == "force_map"
    assert data_kind(data_file("festo20_pulses.csv")) == "pulses"
    assert data_kind(data_file("festo20_series.csv")) == "series"
    assert data_kind(data_file("table3_measured.csv")) == "steady"


def test_force_map_diagnosis(tmp_path, capsys):
    out = tmp_path / "d.json"
    assert main(["diagnose", str(data_file("festo20_plateaus.csv")), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    # the rig's muscles need the bladder's own stiffness on top of the braid law
    assert res["verdict"] == "braid+bladder"
    rank = {r["candidate"]: r for r in res["ranking"]}
    braid, bladder = rank["braid"], rank["braid+bladder"]
    assert braid["gain"] >= 2 and braid["lengths_improved"] == braid["n_lengths"]
    assert bladder["holdout_rmse"] < braid["holdout_rmse"] / 1.1
    fit = res["fitted"]["braid+bladder"]
    e = fit["bladder_stiffness_n"]
    # E = pi D0 t G: a 0.5-2 mm wall of 0.3-2 MPa rubber gives 9-250 N
    assert 9 < e["value"] < 250 and not e["on_bound"] and e["std_error"] < 0.2 * e["value"]
    # with the bladder in, the braid's contraction gain moves towards the ideal braid's 1
    assert abs(fit["braid_mu"]["value"] - 1) < abs(res["fitted"]["braid+branch"]["braid_mu"]
                                                    ["value"] - 1)
    # a constant branch difference: the measured one changes sign with the contraction
    assert not rank["braid+branch"]["accepted"]
    bd = res["branch_difference_mean_n"]
    assert bd["k = 0"] < 0 < bd["k > 0"]
    floor = res["noise_floor"]
    assert floor["floor"] == pytest.approx(force_map_scatter_n(load_force_map(
        data_file("festo20_plateaus.csv"))))
    assert floor["remains"]  # the law is far above the repeatability of the tests
    assert "Verdict: braid+bladder" in capsys.readouterr().out


def test_options_of_trace_diagnosis_refused_for_measured_tables(tmp_path):
    assert main(["diagnose", str(data_file("festo20_plateaus.csv")), "--json",
                 str(tmp_path / "d.json"), "--effects", "thermal"]) == 2
    assert not (tmp_path / "d.json").exists()


@pytest.mark.slow
def test_pulse_diagnosis_on_the_rig(tmp_path):
    """The paper's structure (geometric volume, no dead volume, eq. (6)) against the other
    volume laws and flow forms on the rig's pulses: a dead volume and the ISO 6358-2 flow
    form are needed. What remains is judged against the rig's own pulse-to-pulse scatter,
    not the pressure channel's count: the verdict's held-out error lies 10-30 % above that
    scatter (about 30 % of its mean square is structure), and nine times the count."""
    out = tmp_path / "d.json"
    assert main(["diagnose", str(data_file("festo20_pulses.csv")), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["verdict"].endswith("+dead, iso6358-2")
    nf = res["noise_floor"]
    reading, pulse, drift = nf["layers"]
    assert drift["floor"] is None          # tests 4 and 8 differ in pulse width: no repeats
    assert nf["source"] == pulse["name"] and pulse["floor"] > 5 * reading["floor"]
    assert 1.1 < nf["ratio"] < 1.3 and not nf["remains"]
    assert 0.15 < nf["share_above_floor"] < 0.35 and reading["share"] < 0.02


def _rows(name, keep):
    """The built-in file's header and its rows for which ``keep(row dict)`` holds."""
    import csv
    with open(data_file(name), newline="") as f:
        rows = list(csv.DictReader(f))
    return list(rows[0]), [r for r in rows if keep(r)]


def _write(path, header, rows):
    import csv
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, header)
        w.writeheader()
        w.writerows(rows)
    return path


@pytest.mark.parametrize("name,keep,column,words", [
    ("festo20_pulses.csv", lambda r: r["rest_length_m"] == "0.098", "rest_length_m",
     "one rest length (0.098 m)"),
    ("festo20_plateaus.csv", lambda r: r["rest_length_m"] == "0.098", "rest_length_m",
     "one rest length (0.098 m)"),
    ("festo20_pulses.csv", lambda r: float(r["p_before_kpa"]) < 100, "p_before_kpa",
     "0 pulse(s) from a plateau of at least 100 kPa"),
    ("festo20_pulses.csv", lambda r: r["rest_length_m"] == "0.397" or (
        r["rest_length_m"] == "0.228" and float(r["p_before_kpa"]) < 130), "rest_length_m",
     "with the rest length 0.397 m held out, 7 pulse(s)")])
def test_tables_the_hold_out_cannot_use_are_named(name, keep, column, words, tmp_path,
                                                    capsys):
    """A pulse table or force map with one rest length, no pulse from a plateau the rig's
    constants can be fitted on, or too few of them with a rest length held out: exit 2,
    the file and the column named, nothing written."""
    header, rows = _rows(name, keep)
    path = _write(tmp_path / "t.csv", header, rows)
    out = tmp_path / "d.json"
    assert main(["diagnose", str(path), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"t.csv, column '{column}'" in err and words in err, err
    assert not out.exists()
