"""The global --verbose and --quiet flags: progress lines are log records on standard
output (INFO by default), results are printed whatever the level."""
import logging

import pytest

from pam_app.cli import LOGGERS, main

SCHEDULE = ["schedule", "--target-deg", "-10", "--horizon", "0.3"]


def _run(argv, capsys):
    status = main(argv)
    return status, capsys.readouterr()


def test_progress_lines_show_by_default(capsys):
    status, out = _run(SCHEDULE, capsys)
    assert status == 0
    assert "relaxed OCP (" in out.out and "rounding: integer cost" in out.out
    assert "schedule: 15 intervals of 20 ms" in out.out
    # the progress line comes before the result, as the command wrote them
    assert out.out.index("relaxed OCP (") < out.out.index("schedule: ")


@pytest.mark.parametrize("where", ["before", "after"])
def test_quiet_silences_the_progress_lines(where, capsys):
    argv = ["--quiet", *SCHEDULE] if where == "before" else [*SCHEDULE, "--quiet"]
    status, out = _run(argv, capsys)
    assert status == 0
    assert "relaxed OCP" not in out.out and "rounding: integer cost" not in out.out
    assert "schedule: 15 intervals of 20 ms" in out.out


def test_verbose_is_accepted_after_the_command(capsys):
    status, out = _run([*SCHEDULE, "--verbose"], capsys)
    assert status == 0 and "relaxed OCP (" in out.out


def test_verbose_and_quiet_together_are_bad_input(capsys):
    status, out = _run(["--verbose", "--quiet", *SCHEDULE], capsys)
    assert status == 2 and "--verbose or --quiet" in out.err


def test_the_loggers_are_left_as_they_were(capsys):
    before = {n: (logging.getLogger(n).level, list(logging.getLogger(n).handlers))
              for n in LOGGERS}
    assert main(["--quiet", "params"]) == 0
    capsys.readouterr()
    assert {n: (logging.getLogger(n).level, list(logging.getLogger(n).handlers))
            for n in LOGGERS} == before


def test_help_names_the_flags(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "--verbose" in text and "--quiet" in text


def test_a_long_loop_reports_through_progress_and_quiet_drops_it(tmp_path, capsys):
    argv = ["synth-fleet", "--actuators", "1", "--days", "3"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    text = capsys.readouterr().out
    assert "synthetic actuators: 1/1 actuator" in text and "  A01: 3 days" in text
    assert "wrote " in text
    assert main(["--quiet", *argv, "--out", str(tmp_path / "b")]) == 0
    text = capsys.readouterr().out
    assert "synthetic actuators" not in text and "A01: 3 days" not in text
    assert "wrote " in text
