"""pam identify / pam predict: round trip and bad input."""
import json

import numpy as np
import pytest

from identification.synthetic import paper_experiments, synthetic_traces
from pam_app.cli import main
from pam_casadi.data import STEADY_COLUMNS, TRACE_COLUMNS, load_steady_table, load_traces, write_csv
from pam_casadi.paths import data_file


def write_traces(path, traces, columns=TRACE_COLUMNS):
    """Write a dict of synthetic traces as a trace CSV with the given columns."""
    cols = {c: [] for c in columns}
    for name, tr in traces.items():
        cols["experiment"] += [name] * len(tr["t_s"])
        for c in columns[1:]:
            cols[c] += list(tr[c])
    write_csv(path, columns, {k: np.array(v, dtype=object) if k == "experiment"
                              else np.array(v, float) for k, v in cols.items()})


def run(args, capsys):
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.slow
def test_identify_then_predict_round_trip(tmp_path, capsys):
    out = tmp_path / "fit.json"
    rc, text, _ = run(["identify", "--out", str(out), "--starts", "2"], capsys)
    assert rc == 0 and "held-out RMSE" in text and "not determined by these data" in text
    d = json.loads(out.read_text())
    ident = d["identification"]
    assert ident["data"]["steady_holdout_rows"] == [2, 4, 6, 8, 10, 12, 14]
    assert "R_m2s" in ident["uncertainty"]["undetermined"]
    assert (tmp_path / "fit.md").exists() and (tmp_path / "fit.png").exists()
    pred = tmp_path / "pred.csv"
    rc, _, _ = run(["predict", "--params", str(out), "--steady",
                    str(data_file("table3_measured.csv")), "--out", str(pred)], capsys)
    assert rc == 0
    p = load_steady_table(pred)
    t3 = load_steady_table(data_file("table3_measured.csv"))
    even = np.arange(1, 15, 2)
    rmse = np.sqrt(np.mean((p["theta_final_deg"][even] - t3["theta_final_deg"][even]) ** 2))
    held = ident["scores"]["steady"]["holdout"]["model"]["theta_final_deg"]
    assert rmse == pytest.approx(held, rel=1e-6)
    # outputs are not overwritten without --force
    before = out.read_text()
    rc, _, err = run(["identify", "--out", str(out)], capsys)
    assert rc == 2 and "exists" in err and out.read_text() == before


def test_identify_and_predict_traces(tmp_path, capsys, params):
    traces = synthetic_traces(params.replace(C_m3_per_s_pa=1.3e-9),
                              paper_experiments((0.3, 0.9), ()), decimate=100, seed=2)
    path = tmp_path / "tr.csv"
    write_traces(path, traces)
    out = tmp_path / "fit.json"
    rc, text, err = run(["identify", "--traces", str(path), "--free", "C_m3_per_s_pa",
                         "--force-poly", "none", "--holdout", "exhaust_0.9", "--starts", "1",
                         "--kfold", "2", "--out", str(out)], capsys)
    assert rc == 0, err
    kf = json.loads(out.read_text())["identification"]["scores"]["traces"]["kfold"]
    assert len(kf["folds"]) == 2 and kf["mean_holdout_rmse"]["p2_kpa"] < 3
    fitted = json.loads(out.read_text())["C_m3_per_s_pa"]
    assert fitted == pytest.approx(1.3e-9, rel=0.01)
    pred = tmp_path / "pred.csv"
    rc, _, _ = run(["predict", "--params", str(out), "--traces", str(path), "--out", str(pred)],
                   capsys)
    got = load_traces(pred)
    assert rc == 0 and list(got) == list(traces)
    assert np.max(np.abs(got["exhaust_0.9"]["p2_kpa"] - traces["exhaust_0.9"]["p2_kpa"])) < 6


HEADER = ",".join(STEADY_COLUMNS) + "\n"


@pytest.mark.parametrize("body, args, fragment, status", [
    (HEADER.replace("theta_final_deg", "theta") + "0.1,548,548,540,500,10,-2\n", [],
     "unknown column(s) ['theta']", 2),
    (HEADER + "0.1,548,548,540,500,10,nan\n0.2,548,548,530,450,9,-4\n", [],
     "row 1, column 'theta_final_deg'", 2),
    (HEADER + "0.1,548,548,540,600,10,-2\n0.2,548,548,530,450,9,-4\n", [],
     "row 1, column 'p2_final_kpa'", 2),
    (HEADER + "0.1,548,548,540,500,10,-2\n0.2,548,548,530,450,9,-4\n", ["--holdout", "7"],
     "row 7, which does not exist", 2),
    (None, ["--max-nfev", "1", "--starts", "1", "--holdout", "none"],
     "did not converge", 3),  # a solver that did not converge, not bad input
])
def test_identify_bad_input(tmp_path, capsys, body, args, fragment, status):
    path = tmp_path / "t.csv"
    if body is None:
        path = data_file("table3_measured.csv")
    else:
        path.write_text(body)
    out = tmp_path / "o.json"
    rc, _, err = run(["identify", "--steady", str(path), "--out", str(out)] + args, capsys)
    assert rc == status and fragment in err and "Traceback" not in err
    assert not out.exists()


def test_unknown_free_parameter(tmp_path, capsys):
    rc, _, err = run(["identify", "--free", "C,K_S", "--out", str(tmp_path / "o.json")], capsys)
    assert rc == 2 and "unknown parameter name" in err

@pytest.mark.slow

def test_missing_columns_are_missing(tmp_path, capsys, params):
    """A steady table without k2 and p1 columns, and traces without p1, still fit."""
    t3 = load_steady_table(data_file("table3_measured.csv"))
    cols = ["t_open_s", "p1_initial_kpa", "p2_initial_kpa", "p2_final_kpa", "theta_final_deg"]
    path = tmp_path / "partial.csv"
    write_csv(path, cols, t3)
    out = tmp_path / "fit.json"
    rc, text, err = run(["identify", "--steady", str(path), "--free", "C_m3_per_s_pa,K_S_N",
                         "--force-poly", "none", "--starts", "1", "--out", str(out)], capsys)
    assert rc == 0, err
    sc = json.loads(out.read_text())["identification"]["scores"]["steady"]["train"]["model"]
    assert sc["k2_final_percent"] is None and sc["theta_final_deg"] is not None
    traces = synthetic_traces(params.replace(C_m3_per_s_pa=1.3e-9),
                              paper_experiments((0.4,), ()), decimate=100, seed=5)
    tpath = tmp_path / "tr.csv"
    write_traces(tpath, traces, ["experiment", "t_s", "valve1", "valve2", "theta_deg",
                                 "p2_kpa"])
    rc, _, err = run(["identify", "--traces", str(tpath), "--free", "C_m3_per_s_pa",
                      "--force-poly", "none", "--holdout", "none", "--starts", "1",
                      "--out", str(tmp_path / "t.json")], capsys)
    assert rc == 0, err
    assert json.loads((tmp_path / "t.json").read_text())["C_m3_per_s_pa"] == \
        pytest.approx(1.3e-9, rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("extra, slope", [([], False), (["--force-poly", "correction"], True)])
def test_measured_law_frees_its_scale_and_the_slope_only_when_asked(tmp_path, capsys,
                                                                    extra, slope):
    """A braid law keeps its shape: by default only its scale is freed; an explicit
    ``--force-poly correction`` adds the scale's pressure slope."""
    out = tmp_path / "m.json"
    rc, _, err = run(["identify", "--start", "measured", "--free", "K_S_N", "--starts", "1",
                      "--holdout", "none", "--out", str(out)] + extra, capsys)
    assert rc == 0, err
    free = json.loads(out.read_text())["identification"]["free"]
    assert "force_scale" in free and ("force_scale_per_mpa" in free) == slope
