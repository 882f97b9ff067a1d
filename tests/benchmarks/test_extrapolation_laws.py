"""benchmarks/extrapolation_laws.py runs on the built-in data and writes its plot."""
import pytest

from benchmarks.extrapolation_laws import main

pytestmark = pytest.mark.slow


def test_extrapolation_laws_prints_every_law_and_the_k2_floor(tmp_path, capsys):
    main(["--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert (tmp_path / "extrapolation_laws.png").stat().st_size > 0
    assert text.count("| braid law without L0") == 12  # four laws, three tables
    assert "k2 against the plant's own angle" in text
