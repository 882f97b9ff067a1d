"""``pam fleet`` and ``pam synth-fleet``: manifest checks, skip logic, trend test, report
from stored results (fast); two whole fleets on Dask, a LocalCluster and a real scheduler
with two worker processes on 127.0.0.1, against the synthetic truth (slow)."""
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pam_app.cli import main
from pam_app.fleet import _effect_sizes, input_hash, load_manifest, plan, result_path, run_task
from pam_app.fleet_report import FIRST, change_point, trend_test
from pam_casadi import default_parameters
from pam_casadi.errors import DataError

ROOT = Path(__file__).resolve().parents[2]


def _manifest(tmp_path, text, files=("a.csv", "p.json")):
    for f in files:
        (tmp_path / f).write_text("x")
    m = tmp_path / "m.csv"
    m.write_text(text)
    return m


@pytest.mark.parametrize("text, where, fragment", [
    ("actuator,date\nA,2026-01-01\n", "row 0", "missing column(s) ['data']"),
    ("actuator,date,data,colour\nA,2026-01-01,a.csv,red\n", "row 0", "unknown column"),
    ("actuator,date,data\nA,01/02/2026,a.csv\n", "row 1, column 'date'", "not a date"),
    ("actuator,date,data\n,2026-01-01,a.csv\n", "row 1, column 'actuator'", "empty"),
    ("actuator,date,data\nA,2026-01-01,nope.csv\n", "row 1, column 'data'", "not found"),
    ("actuator,date,data,params\nA,2026-01-01,a.csv,q.json\n", "row 1, column 'params'",
     "not found"),
    ("actuator,date,data\nA,2026-01-01,a.csv\nA,2026-01-01,a.csv\n", "row 2, column 'date'",
     "listed twice"),
    ("actuator,date,data\n", "m.csv", "no data rows"),
])
def test_bad_manifest_names_file_row_and_column(tmp_path, text, where, fragment):
    m = _manifest(tmp_path, text)
    with pytest.raises(DataError) as e:
        load_manifest(m)
    assert str(m) in str(e.value) and where in str(e.value) and fragment in str(e.value)


def test_manifest_paths_are_relative_to_the_manifest(tmp_path, capsys):
    sub = tmp_path / "logs"
    sub.mkdir()
    m = _manifest(sub, "actuator,date,data,params\nA 1,2026-01-01,a.csv,\n"
                  "B,2026-01-02,a.csv,p.json\n")
    rows = load_manifest(m)
    assert rows[0].data == sub / "a.csv" and rows[0].params is None
    assert rows[1].params == sub / "p.json" and rows[0].key == "A_1__2026-01-01"
    # the CLI: a bad manifest is exit status 2 with the message
    (sub / "bad.csv").write_text("actuator,date,data\nA,2026-13-01,a.csv\n")
    assert main(["fleet", str(sub / "bad.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "row 1, column 'date'" in capsys.readouterr().err


def test_rerun_skips_only_unchanged_ok_rows(tmp_path):
    m = _manifest(tmp_path, "actuator,date,data,params\nA,2026-01-01,a.csv,p.json\n"
                  "A,2026-01-02,b.csv,\n", files=("a.csv", "b.csv", "p.json"))
    rows = load_manifest(m)
    out = tmp_path / "out"
    todo, done = plan(rows, out, "identify", None, version="v1")
    assert len(todo) == 2 and not done
    for row, task in todo:  # as if both had finished
        p = result_path(out, row)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"status": "ok", "hash": task["hash"]}))
    assert len(plan(rows, out, "identify", None, version="v1")[1]) == 2
    assert len(plan(rows, out, "identify", ["k0"], version="v1")[0]) == 2   # free set
    assert len(plan(rows, out, "diagnose", None, version="v1")[0]) == 2     # job
    assert len(plan(rows, out, "identify", None, version="v2")[0]) == 2     # code
    (tmp_path / "p.json").write_text("y")                                   # params bytes
    todo, done = plan(rows, out, "identify", None, version="v1")
    assert [r.line for r, _ in todo] == [1] and [r.line for r, _ in done] == [2]
    (tmp_path / "b.csv").write_text("changed")                              # data bytes
    assert len(plan(rows, out, "identify", None, version="v1")[0]) == 2
    # a failed result is redone even with the same hash
    h = input_hash(b"changed", default_parameters().to_json().encode(), "identify", None, "v1")
    assert plan(rows, out, "identify", None, version="v1")[0][1][1]["hash"] == h
    result_path(out, rows[1]).write_text(json.dumps({"status": "failed", "hash": h}))
    assert len(plan(rows, out, "identify", None, version="v1")[0]) == 2


def test_cache_key_changes_with_every_input_of_a_result(tmp_path, monkeypatch):
    """Each of: a built-in table, calibration.json, force_law_measured.json, the built-in
    parameter set, the package version and the casadi/numpy/scipy versions invalidates a
    stored ok result; with none changed the row is skipped."""
    import shutil

    import casadi
    import numpy
    import scipy

    import pam_casadi
    import pam_casadi.params as params_mod
    from pam_casadi import paths
    data = tmp_path / "data"
    shutil.copytree(paths.data_dir(), data)
    monkeypatch.setattr(paths, "data_dir", lambda: data)
    m = _manifest(tmp_path, "actuator,date,data\nA,2026-01-01,a.csv\n", files=("a.csv",))
    rows = load_manifest(m)
    out = tmp_path / "out"

    def skipped():
        """Whether the row is skipped; its result is stored as ok with the current hash."""
        todo, done = plan(rows, out, "identify", None)
        for row, task in todo + done:
            p = result_path(out, row)
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(json.dumps({"status": "ok", "hash": task["hash"]}))
        return bool(done)

    assert not skipped() and skipped()           # stored once, then skipped
    for name in ("table4_paper_model.csv", "calibration.json", "force_law_measured.json"):
        with open(data / name, "a") as f:
            f.write("\n")
        assert not skipped(), name
        assert skipped(), name
    builtin = params_mod.default_parameters()
    changed = builtin.replace(K_S_N=builtin["K_S_N"] * 1.01)
    monkeypatch.setattr(params_mod, "default_parameters", lambda *a, **k: changed)
    assert not skipped() and skipped()           # the built-in parameter set
    for mod, attr in ((pam_casadi, "__version__"), (casadi, "__version__"),
                      (numpy, "__version__"), (scipy, "__version__")):
        monkeypatch.setattr(mod, attr, getattr(mod, attr) + ".post1")
        assert not skipped(), mod.__name__
        assert skipped(), mod.__name__


def test_a_failing_task_returns_its_error_naming_the_original_file(tmp_path):
    task = {"actuator": "A", "date": "2026-01-01", "row": 7, "job": "identify",
            "free": None, "hash": "h", "code_version": "v", "data_name": "/logs/a.csv",
            "data": b"experiment,t_s,valve1,valve2,theta_deg\ne,0,0,0,1\ne,0,0,0,2\n",
            "params_name": None, "params": None}
    rec = run_task(task)
    assert rec["status"] == "failed" and rec["row"] == 7
    assert "/logs/a.csv" in rec["error"] and "does not increase" in rec["error"]


def test_trend_test_recovers_a_known_slope():
    rng = np.random.default_rng(3)
    x = np.arange(10.0)
    se = np.full(10, 0.05)
    t = trend_test(x, 2 + 0.1 * x + se * rng.standard_normal(10), se, typical=2.0)
    lo, hi = t["slope_ci95"]
    assert lo < 0.1 < hi and hi - lo < 0.06 and t["flagged"] and t["p_value"] < 1e-4
    flat = trend_test(x, 2 + se * rng.standard_normal(10), se, typical=2.0)
    assert not flat["flagged"] and flat["slope_ci95"][0] < 0 < flat["slope_ci95"][1]
    # a step after day 4: found where it is, with its size
    y = 2 + 0.5 * (x >= 5) + se * rng.standard_normal(10)
    cp = change_point(x, y, se)
    assert cp["kind"] == "step" and cp["index"] == 5 and abs(cp["size"] - 0.5) < 0.1
    assert trend_test(x, y, se, 2.0)["change_point"]["clear"]
    # a scatter larger than the standard errors say widens the interval (Birge ratio)
    noisy = trend_test(x, 2 + 0.5 * rng.standard_normal(10), se, typical=2.0)
    assert noisy["birge"] > 3 and not noisy["flagged"]


def _record(act, date, status="ok", k0=0.108, leak=0.0, se=1e-4):
    if status != "ok":
        return {"actuator": act, "date": date, "job": "identify", "status": "failed",
                "row": 9, "error": "somewhere.csv, row 3: bad"}
    return {"actuator": act, "date": date, "job": "identify", "status": "ok", "verdict": "",
            "parameters": {"k0": {"value": k0, "std_error": se, "ci95": [k0 - 2 * se,
                                                                        k0 + 2 * se],
                                  "determined": True},
                           "leak_C_m3_per_s_pa": {"value": leak, "std_error": 1e-14,
                                                  "ci95": [leak - 2e-14, leak + 2e-14],
                                                  "determined": True}},
            "holdout_rmse": {"theta_deg": 0.02, "p1_kpa": 0.5},
            "effects": {"leakage": leak}}


def test_effect_sizes_name_the_fitted_effect_in_its_units():
    """Each fitted effect's key magnitude, in its units; effects sharing a first parameter
    told apart (what drives the hysteresis states; which friction law is fitted)."""
    p = default_parameters().replace(hysteresis_n=12.0, hysteresis_p_width_pa=9e3,
                                     supply_droop_pa=4e3, friction_nm=0.7)
    assert _effect_sizes(p, ["hysteresis_n", "supply_droop_pa"]) == {
        "hysteresis": 12.0, "supply_droop": 4.0}
    branch = p.replace(hysteresis_pressure_driven=1.0)
    assert _effect_sizes(branch, ["hysteresis_n", "hysteresis_p_width_pa"]) == {
        "force_hysteresis": 12.0}
    assert _effect_sizes(p, ["friction_nm"]) == {"coulomb_friction": 0.7}
    assert _effect_sizes(p, ["friction_nm", "friction_breakaway_nm"]) == {
        "stribeck_friction": 0.7}
    assert _effect_sizes(p, ["k0"]) == {}


def test_report_is_rebuilt_from_stored_results_alone(tmp_path, capsys):
    res = tmp_path / "results"
    res.mkdir()
    for a in ("A", "B", "C"):
        for d in range(5):
            leak = 3e-12 * max(0, d - 1) if a == "B" else 0.0
            rec = _record(a, f"2026-01-0{d + 1}", leak=leak,
                          k0=0.108 + 1e-5 * np.sin(d + ord(a)))
            (res / f"{a}__{rec['date']}.json").write_text(json.dumps(rec))
    (res / "C__2026-01-09.json").write_text(json.dumps(_record("C", "2026-01-09", "failed")))
    assert main(["fleet", "--report", str(tmp_path)]) == 0
    with open(tmp_path / "fleet.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:5] == FIRST == ["actuator", "date", "job", "status", "verdict"]
    assert {"k0_ci95_low", "holdout_rmse_p1_kpa", "effect_leakage", "error"} <= set(rows[0])
    assert [r["status"] for r in rows].count("failed") == 1 and len(rows) == 16
    an = json.loads((tmp_path / "trends.json").read_text())
    flagged = {(a, p) for a, ps in an["trends"].items() for p, t in ps.items() if t["flagged"]}
    assert flagged == {("B", "leak_C_m3_per_s_pa")}
    assert an["ranking"][0]["actuator"] == "B"
    cp = an["trends"]["B"]["leak_C_m3_per_s_pa"]["change_point"]
    assert cp["kind"] == "hinge" and cp["date"] == "2026-01-02"
    md = (tmp_path / "fleet.md").read_text()
    assert "row 9" in md and "plots/k0.png" in md and (tmp_path / "plots" / "k0.png").is_file()


# -- the whole fleet on Dask (slow) ---------------------------------------------------------
def _flagged(out):
    an = json.loads((Path(out) / "trends.json").read_text())
    return {(a, p) for a, ps in an["trends"].items() for p, t in ps.items() if t["flagged"]}


def _numbers(out):
    with open(Path(out) / "fleet.csv") as f:
        rows = list(csv.DictReader(f))
    cols = [c for c in rows[0] if c not in FIRST and c != "error"]
    return [(r["actuator"], r["date"], r["status"]) for r in rows], np.array(
        [[float(r[c]) if r[c] else np.nan for c in cols] for r in rows])


@pytest.fixture(scope="module")
def local_fleet(tmp_path_factory):
    """A 6 x 5 synthetic fleet identified on a LocalCluster of two workers."""
    base = tmp_path_factory.mktemp("fleet")
    assert main(["synth-fleet", "--out", str(base / "synth"), "--actuators", "6", "--days",
                 "5", "--seed", "0"]) == 0
    t0 = time.perf_counter()
    rc = main(["fleet", str(base / "synth" / "manifest.csv"), "--out", str(base / "local"),
               "--workers", "2"])
    assert rc == 0
    return base, time.perf_counter() - t0


@pytest.mark.slow
def test_local_cluster_finds_the_injected_drifts_and_skips_on_rerun(local_fleet, capsys,
                                                                   monkeypatch):
    base, _ = local_fleet
    truth = json.loads((base / "synth" / "truth.json").read_text())
    injected = {(a, d["parameter"]) for a, r in truth["actuators"].items() for d in r["drifts"]}
    assert len(injected) == 3 and _flagged(base / "local") == injected
    an = json.loads((base / "local" / "trends.json").read_text())
    top = {r["actuator"] for r in an["ranking"][:3]}
    assert top == {a for a, _ in injected}
    for a, r in truth["actuators"].items():  # the change is dated where it was injected
        for d in r["drifts"]:
            cp = an["trends"][a][d["parameter"]]["change_point"]
            assert cp["clear"] and abs(cp["at_day"] - d["from_day"]) <= 1
    # a rerun with the same code skips every row (the code version as recorded: the
    # working tree may change under a long test)
    recorded = {json.loads(f.read_text())["code_version"]
                for f in (base / "local" / "results").glob("*.json")}
    assert len(recorded) == 1
    monkeypatch.setattr("pam_app.fleet.code_version", lambda: recorded.pop())
    capsys.readouterr()
    assert main(["fleet", str(base / "synth" / "manifest.csv"), "--out",
                 str(base / "local"), "--workers", "2"]) == 0
    assert "30 skipped" in capsys.readouterr().out


def _start(cmd, log):
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.slow
def test_real_scheduler_and_two_workers_give_the_same_numbers(local_fleet, tmp_path):
    base, _ = local_fleet
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    dask = [sys.executable, "-m", "dask"]
    procs = [_start(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                            "--no-dashboard", "--scheduler-file", str(sched_file)], log)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "dask.log").read_text()
            time.sleep(0.2)
        time.sleep(0.5)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(_start(dask + ["worker", address, "--nworkers", "1", "--nthreads",
                                        "1", "--no-dashboard", "--host", "127.0.0.1"], log))
        from dask.distributed import Client
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
        # one actuator's days (beside the full manifest: its data paths are relative)
        lines = (base / "synth" / "manifest.csv").read_text().splitlines()
        first = lines[1].split(",")[0]
        one = base / "synth" / "manifest_one.csv"
        one.write_text("\n".join([lines[0]] + [ln for ln in lines[1:]
                                               if ln.split(",")[0] == first]) + "\n")
        out = tmp_path / "remote"
        assert main(["fleet", str(one), "--out", str(out), "--scheduler", address]) == 0
        ids_a, a = _numbers(base / "local")
        ids_b, b = _numbers(out)
        mine = [i for i, row in enumerate(ids_a) if row[0] == first]
        assert len(mine) == 5 and ids_b == [ids_a[i] for i in mine]
        np.testing.assert_allclose(b, a[mine], rtol=1e-9, atol=0, equal_nan=True)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        log.close()
