"""Command-line smoke tests and bad-input cases (exit status 2, clear message, no overwrite)."""
import csv
import json
import re
import subprocess
import sys

import pytest

from pam_app.cli import main
from pam_casadi.data import TRACE_COLUMNS, load_traces
from pam_casadi.paths import data_file


def run(args, capsys):
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_console_script_help():
    res = subprocess.run([sys.executable, "-m", "pam_app.cli", "simulate", "--help"],
                         capture_output=True, text=True)
    assert res.returncode == 0 and "--valve-file" in res.stdout


def test_params_json(capsys):
    rc, out, _ = run(["params", "--json"], capsys)
    d = json.loads(out)
    assert rc == 0 and d["l0_m"] == 0.25 and len(d["force_poly"]["coefficients"]) == 21
    rc, out, _ = run(["params"], capsys)
    assert rc == 0 and "C_m3_per_s_pa" in out
    # the columns line up whatever the names' lengths: each value ends at one column
    ends = {re.match(r"(\S+)\s+(\S+)", ln).end(2) for ln in out.splitlines()}
    assert len(ends) == 1, ends


def test_simulate_writes_trace_and_plot(tmp_path, capsys):
    csv, png = tmp_path / "t.csv", tmp_path / "t.png"
    rc, out, _ = run(["simulate", "--t-open", "0.3", "--csv", str(csv), "--plot", str(png)], capsys)
    assert rc == 0 and "theta_deg=" in out
    assert csv.read_text().splitlines()[0] == ",".join(TRACE_COLUMNS)
    tr = load_traces(csv)["sim"]
    assert tr["theta_deg"][-1] < -5 and png.stat().st_size > 1000
    # existing outputs are not overwritten without --force
    before = csv.read_text()
    rc, _, err = run(["simulate", "--csv", str(csv)], capsys)
    assert rc == 2 and "exists" in err and csv.read_text() == before
    rc, _, _ = run(["simulate", "--csv", str(csv), "--force"], capsys)
    assert rc == 0


def test_simulate_valve_file_replays_pulse(tmp_path, capsys):
    vf = tmp_path / "v.csv"
    vf.write_text("t_s,valve1,valve2\n0,0,-1\n0.5,0,0\n")
    rc1, out1, _ = run(["simulate", "--valve-file", str(vf)], capsys)
    rc2, out2, _ = run(["simulate", "--t-open", "0.5"], capsys)
    assert rc1 == rc2 == 0 and out1 == out2


def test_simulate_with_params_file(tmp_path, capsys):
    p = tmp_path / "p.json"
    rc, out, _ = run(["params", "--json"], capsys)
    d = json.loads(out)
    d["C_m3_per_s_pa"] *= 2
    p.write_text(json.dumps(d))
    _, slow, _ = run(["simulate"], capsys)
    rc, fast, _ = run(["simulate", "--params", str(p)], capsys)
    assert rc == 0 and slow != fast


@pytest.mark.parametrize("content, fragment", [
    (None, "file not found"),
    ("t_s,valve\n0,0\n", "missing column"),
    ("t_s,valve1,valve2\n0,0,nan\n", "row 1, column 'valve2'"),
    ("t_s,valve1,valve2\n0.5,0,-1\n0.1,0,0\n", "row 2, column 't_s'"),
    ("t_s,valve1,valve2\n0,0,3\n", "row 1, column 'valve2'"),
])
def test_simulate_bad_valve_file(tmp_path, capsys, content, fragment):
    vf = tmp_path / "v.csv"
    if content is not None:
        vf.write_text(content)
    out = tmp_path / "o.csv"
    rc, _, err = run(["simulate", "--valve-file", str(vf), "--csv", str(out)], capsys)
    assert rc == 2 and fragment in err and "Traceback" not in err and not out.exists()


def test_bad_params_json(tmp_path, capsys):
    p = tmp_path / "p.json"
    p.write_text("{\"l0_m\": 0.25,}")
    rc, _, err = run(["simulate", "--params", str(p)], capsys)
    assert rc == 2 and "not valid JSON" in err and "p.json" in err


@pytest.mark.slow
def test_reproduce(tmp_path, capsys):
    out = tmp_path / "rep"
    rc, text, _ = run(["reproduce", "--out", str(out)], capsys)
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    # the figures printed are the ones computed: overshoot of our model for each paper T0
    for t, fig in summary["overshoot_percent"].items():
        assert f"T0 = {t} s: plant {fig['plant']} %" in text
        assert f"ours {fig['ours']:.1f} %" in text
    # the paper's trend: a shorter pulse overshoots more (15.4 % at 0.1 s, 1.5 % at 0.3 s)
    ov = summary["overshoot_percent"]
    assert ov["0.1"]["ours"] > ov["0.3"]["ours"] > 0
    # steady states close to the paper's own model (Table 4), which the calibration targets
    rm = summary["steady"]["rmse_ours_vs_table4"]
    assert rm["theta_final_deg"] < 1.0 and rm["p2_final_kpa"] < 5.0
    assert f"{rm['theta_final_deg']:13.2f}" in text
    assert len(list(out.glob("*.png"))) >= 10
    # a later run may replace what this one wrote, but not a folder holding anything else
    (out / "notes.txt").write_text("mine")
    rc, _, err = run(["reproduce", "--out", str(out)], capsys)
    assert rc == 2 and "did not write" in err and (out / "notes.txt").read_text() == "mine"


def test_predict_leaves_rows_it_cannot_predict_blank(tmp_path, capsys):
    """pam predict --steady: rows the parameters cannot settle are named on stderr with the
    reason and left blank in the output; the others are predicted (exit 0)."""
    from pam_casadi import default_parameters
    pfile = tmp_path / "unstable.json"
    default_parameters().replace(K_S_N=-6000.0).save(pfile)
    out = tmp_path / "pred.csv"
    rc, _, err = run(["predict", "--params", str(pfile), "--steady",
                      str(data_file("table3_measured.csv")), "--out", str(out)], capsys)
    assert rc == 0 and "not predicted" in err and "[4, 5," in err
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 15
    assert all(r["theta_final_deg"] != "" for r in rows[:3])
    assert all(r["theta_final_deg"] == "" for r in rows[3:])
