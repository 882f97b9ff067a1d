import logging

import pytest

from pam_casadi import progress as progress_mod
from pam_casadi.progress import progress, shows_bar


@pytest.fixture
def log():
    logger = logging.getLogger("pam_casadi.test_progress")
    logger.setLevel(logging.INFO)
    return logger


def test_off_a_terminal_progress_is_a_record_per_tenth(log, caplog, monkeypatch):
    monkeypatch.setattr(progress_mod, "_on_terminal", lambda: False)
    assert not shows_bar(log)
    with caplog.at_level(logging.INFO, logger=log.name):
        assert list(progress(range(20), desc="fits", logger=log, unit="fit")) == list(range(20))
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [f"fits: {k}/20 fit" for k in range(2, 21, 2)]


def test_short_or_unsized_loops_log_every_item(log, caplog, monkeypatch):
    monkeypatch.setattr(progress_mod, "_on_terminal", lambda: False)
    with caplog.at_level(logging.INFO, logger=log.name):
        assert list(progress(iter("abc"), desc="rows", logger=log)) == ["a", "b", "c"]
    assert [r.getMessage() for r in caplog.records] == [f"rows: {k}/? it" for k in (1, 2, 3)]


def test_nothing_shows_below_info(log, caplog, monkeypatch):
    monkeypatch.setattr(progress_mod, "_on_terminal", lambda: True)
    log.setLevel(logging.WARNING)
    assert not shows_bar(log)
    with caplog.at_level(logging.WARNING, logger=log.name):
        assert list(progress(range(3), logger=log)) == [0, 1, 2]
    assert not caplog.records


def test_on_a_terminal_a_bar_on_standard_error(log, capsys, monkeypatch):
    monkeypatch.setattr(progress_mod, "_on_terminal", lambda: True)
    assert shows_bar(log)
    assert list(progress(range(5), total=5, desc="days", logger=log)) == list(range(5))
    err = capsys.readouterr().err
    assert "days:" in err and "0/5" in err  # drawn (and cleared: leave=False)
