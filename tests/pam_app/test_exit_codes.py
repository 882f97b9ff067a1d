"""The exit status says what went wrong: 2 bad input (naming file, row and column), 3 a
solver that did not converge, 1 a bug (one line; the traceback with --debug)."""
from importlib.metadata import version

import pytest

import pam_app.cli as cli
from pam_app.cli import EPILOG, main
from pam_casadi.paths import data_file


def _run(args, capsys):
    rc = main(args)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_bad_file_is_2_naming_file_row_and_column(tmp_path, capsys):
    text = data_file("table4_paper_model.csv").read_text().splitlines()
    head, rows = text[0].split(","), [r.split(",") for r in text[1:]]
    rows[2][head.index("p2_final_kpa")] = "abc"
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join([text[0]] + [",".join(r) for r in rows]) + "\n")
    rc, _, err = _run(["calibrate", "--table", str(bad)], capsys)
    assert rc == 2
    assert err.strip() == (f"pam: error: {bad}, row 3, column 'p2_final_kpa': 'abc' is not a "
                           "number")


def test_bad_argument_reaching_the_library_is_2(capsys):
    # the simulator refuses the period (an InputError, a ValueError too): bad input, not a bug
    rc, _, err = _run(["simulate", "--method", "rk4", "--dt", "0.00015"], capsys)
    assert rc == 2 and "whole multiple" in err and "internal error" not in err


def test_fit_that_does_not_converge_is_3(tmp_path, capsys):
    out = tmp_path / "fit.json"
    rc, _, err = _run(["identify", "--steady", str(data_file("table4_paper_model.csv")),
                       "--max-nfev", "1", "--starts", "1", "--free", "C_m3_per_s_pa,K_S_N",
                       "--out", str(out)], capsys)
    assert rc == 3, err
    assert "did not converge" in err and "Traceback" not in err and not out.exists()


@pytest.mark.parametrize("exc", [ValueError("a bug"), KeyError("k0"), ZeroDivisionError("x")])
def test_a_bug_is_1_with_one_line_and_the_traceback_with_debug(monkeypatch, capsys, exc):
    def broken(args):
        raise exc
    monkeypatch.setattr(cli, "cmd_params", broken)
    rc, _, err = _run(["params"], capsys)
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"pam: internal error: {type(exc).__name__}")
    assert "--debug" in lines[0]
    for argv in (["--debug", "params"], ["params", "--debug"]):
        rc, _, err = _run(argv, capsys)
        assert rc == 1
        assert "Traceback (most recent call last)" in err and "in broken" in err
        assert err.strip().splitlines()[-1].startswith("pam: internal error:")


def test_debug_keeps_the_status_of_a_bad_input(tmp_path, capsys):
    rc, _, err = _run(["--debug", "calibrate", "--table", str(tmp_path / "none.csv")], capsys)
    assert rc == 2 and "Traceback" in err and "none.csv" in err.strip().splitlines()[-1]


def test_version_is_the_installed_metadata(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"pam {version('pam-casadi')}"


def test_help_documents_the_exit_codes():
    for code in ("0  success", "1  internal error", "2  bad input", "3  a solver failed"):
        assert code in EPILOG
    text = cli.build_parser().format_help()
    assert "Exit status:" in text and "--debug" in text and "--version" in text
