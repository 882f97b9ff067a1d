"""The quickstart runs end to end and does what it says."""
import importlib.util
from pathlib import Path

import pytest

QUICKSTART = Path(__file__).resolve().parents[2] / "examples" / "quickstart.py"


def test_quickstart(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("quickstart", QUICKSTART)
    quickstart = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(quickstart)
    out = quickstart.main(tmp_path)
    text = capsys.readouterr().out
    for step in ("1. ", "2. ", "3. ", "4. "):
        assert step in text
    plant, fitted = out["plant"].params, out["identified"].params
    # the plant's damping and conductance are recovered from its noisy experiments
    assert fitted["R_m2s"] == pytest.approx(plant["R_m2s"], rel=0.05)
    assert fitted["C_m3_per_s_pa"] == pytest.approx(plant["C_m3_per_s_pa"], rel=0.02)
    # the loop on the identified model reaches its -10 deg target on the plant
    assert out["final_theta_deg"] == pytest.approx(-10.0, abs=0.5)
    assert any(str(f).endswith("pam_model.c") for f in out["c_files"])
