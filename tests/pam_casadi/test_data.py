import numpy as np
import pytest

from pam_casadi.data import load_steady_table, load_traces, load_valve_file
from pam_casadi.errors import DataError

HEADER = "t_open_s,p1_initial_kpa,p2_initial_kpa,p1_final_kpa,p2_final_kpa,k2_final_percent," \
         "theta_final_deg\n"


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_steady_table_loads(table3):
    assert len(table3["t_open_s"]) == 15 and table3["theta_final_deg"][-1] == -35.2


@pytest.mark.parametrize("body, row, column", [
    ("0.1,548,548,540,nan,10,-2\n", 1, "p2_final_kpa"),
    ("0.1,548,548,540,500,10,-2\n0.2,548,548,540,abc,10,-2\n", 2, "p2_final_kpa"),
    ("0.1,548,548,540,600,10,-2\n", 1, "p2_final_kpa"),  # exhaust raised the pressure
    ("-0.1,548,548,540,500,10,-2\n", 1, "t_open_s"),
    ("0.1,548,548,540,500,10,\n", 1, "theta_final_deg"),
])
def test_steady_table_errors_name_row_and_column(tmp_path, body, row, column):
    p = write(tmp_path, "s.csv", HEADER + body)
    with pytest.raises(DataError) as e:
        load_steady_table(p)
    assert f"row {row}" in str(e.value) and f"column '{column}'" in str(e.value)
    assert "s.csv" in str(e.value)


def test_missing_cells_allowed_when_asked(tmp_path):
    p = write(tmp_path, "s.csv", HEADER + "0.1,548,548,,500,,-2\n")
    t = load_steady_table(p, allow_missing=True)
    assert t["p1_final_kpa"][0] != t["p1_final_kpa"][0]  # NaN = not measured


def test_wrong_header(tmp_path):
    p = write(tmp_path, "s.csv", HEADER.replace("theta_final_deg", "theta") + "0,1,1,1,1,1,1\n")
    with pytest.raises(DataError, match=r"missing column\(s\) \['theta_final_deg'\]"):
        load_steady_table(p)


@pytest.mark.parametrize("body, message", [
    ("t_s,valve1,valve2\n0,0,-1\n0.5,0,0\n0.5,1,0\n", r"row 3, column 't_s'.*does not increase"),
    ("t_s,valve1,valve2\n0,2,-1\n", r"row 1, column 'valve1'.*not -1"),
    ("t_s,valve1\n0,0\n", r"missing column"),
    ("t_s,valve1,valve2\n0,0\n", r"row 1: has 2 fields"),
])
def test_valve_file_errors(tmp_path, body, message):
    with pytest.raises(DataError, match=message):
        load_valve_file(write(tmp_path, "v.csv", body))


def test_trace_file(tmp_path):
    head = "experiment,t_s,valve1,valve2,theta_deg,p1_kpa,p2_kpa\n"
    ok = load_traces(write(tmp_path, "t.csv", head + "a,0,0,-1,0,548,548\na,0.1,0,0,-1,,500\n"))
    assert list(ok) == ["a"] and ok["a"]["p1_kpa"][1] != ok["a"]["p1_kpa"][1]
    with pytest.raises(DataError, match=r"row 2, column 't_s'"):
        load_traces(write(tmp_path, "t.csv", head + "a,0,0,-1,0,548,548\na,0,0,0,-1,5,500\n"))


RAW_HEADER = "rest_length_m,contraction,test,t_s,inlet_cmd,outlet_cmd,pressure_kpa\n"


def test_raw_series_commands_become_openings(tmp_path):
    """The rig's raw format: an opening lasts from the row where its command rises to the
    first row where it is 0 again; runs one sample apart are one commanded width."""
    from pam_casadi.data import load_pressure_series
    rows = []
    t = 0.0
    for run in (2, 3, 2):           # one 10 ms command at two phases of a 5 ms grid
        for i in range(40):
            rows.append(f"0.2,0,1,{t:.3f},{int(i < run)},{int(20 <= i < 29)},150")
            t += 0.005
    p = tmp_path / "raw.csv"
    p.write_text(RAW_HEADER + "\n".join(rows) + "\n")
    d = load_pressure_series(p)
    assert d["pulse_ms"][d["pulse_ms"] > 0] == pytest.approx([10.0, 10.0, 10.0])
    assert d["exhaust_ms"][d["exhaust_ms"] > 0] == pytest.approx([45.0] * 3)
    assert np.flatnonzero(d["pulse_ms"]).tolist() == [0, 40, 80]


def test_raw_series_bad_command_names_row_and_column(tmp_path):
    from pam_casadi.data import load_pressure_series
    p = tmp_path / "raw.csv"
    p.write_text(RAW_HEADER + "0.2,0,1,0.000,1,0,150\n0.2,0,1,0.005,0.5,0,150\n")
    with pytest.raises(DataError) as e:
        load_pressure_series(p)
    assert e.value.row == 2 and e.value.column == "inlet_cmd"


def test_raw_series_is_told_from_a_force_map(tmp_path):
    """A raw series with the force reading beside the pressure is a series, not a force map."""
    from pam_app.diagnose import data_kind
    p = tmp_path / "raw.csv"
    p.write_text(RAW_HEADER.replace("pressure_kpa", "pressure_kpa,force_n"))
    assert data_kind(p) == "series"
