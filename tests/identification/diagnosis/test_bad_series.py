"""Bad pressure series and pulse tables reach the user as one message naming the file (and
row and column where there is one), exit 2, never a numpy or CasADi message."""
import pytest

from pam_app.cli import main

HEAD = "rest_length_m,contraction,test,t_s,pulse_ms,pressure_kpa\n"


def _series(rows):
    return HEAD + "".join(f"0.2,0.0,{test},{t:.3f},{ms},{p}\n" for test, t, ms, p in rows)


def _pulsed(test=1, n=4, reading=lambda i, t: 150 + 10 * i):
    rows = []
    for i in range(n):
        for j, dt in enumerate((0.0, 0.1, 0.2, 0.3, 0.4)):
            t = 0.5 * i + dt
            rows.append((test, t, 10 if j == 0 else 0, reading(i, t)))
    return rows


@pytest.mark.parametrize("text,words", [
    (_series(_pulsed()), "1 series"),                                      # one test
    (_series([(1, 0.1 * i, 0, 150) for i in range(20)]), "no series has an inlet"),
    (_series(_pulsed(reading=lambda i, t: "")), "no series has an inlet"),  # NaN readings
    (_series(_pulsed()[:3] + _pulsed()[1:2]), "row 4"),   # time backwards (4th data row)
])
def test_bad_series_named(tmp_path, capsys, text, words):
    path = tmp_path / "s.csv"
    path.write_text(text)
    assert main(["diagnose", str(path), "--json", str(tmp_path / "d.json")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and words in err
    assert "Traceback" not in err and "casadi" not in err.lower()
    assert not (tmp_path / "d.json").exists()


def test_pulse_table_without_a_plateau_named(tmp_path, capsys):
    path = tmp_path / "p.csv"
    path.write_text("rest_length_m,contraction,test,pulse_ms,p_before_kpa,p_after_kpa\n"
                    + "".join(f"0.2,0.0,1,10,{100 + i},\n" for i in range(6)))
    assert main(["diagnose", str(path), "--json", str(tmp_path / "d.json")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "p_after_kpa" in err and "Traceback" not in err
