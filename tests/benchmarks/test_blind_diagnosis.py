"""Blind diagnoses on the independent plants (issue 12): the twelve seeded cases of
benchmarks/blind_cases.py, simulated by the separately written plant and diagnosed with
the default settings. What these tests hold the diagnosis to (the README's table gives
every case against the issue's full targets, which it does not all meet yet):

* a magnitude the library reports for an effect whose form is comparable with the
  plant's lies within 25 % of the plant's key magnitude;
* the plant with no effect: nothing selected, and nothing left above the noise floor;
* the plant with the air's heat exchange (thermal; outside the library until its
  ``thermal`` candidate): thermal selected, nothing else;
* no case selects more than one effect that its plant does not have (a regression guard
  at today's level, where Stribeck friction is also taken for hysteresis; the issue asks
  for none).
"""
import pytest

from benchmarks.blind_cases import build_cases
from benchmarks.blind_diagnosis import MAGNITUDE_TOL, run_case
from pam_casadi import default_parameters

pytestmark = pytest.mark.diagnosis


@pytest.fixture(scope="module")
def outcomes():
    params = default_parameters()
    pj = params.to_json_dict()
    return {c["name"]: run_case(c, params, pj)[1] for c in build_cases(pj)}


def test_magnitudes_of_comparable_effects(outcomes):
    mags = [m for chk in outcomes.values() for m in chk["magnitudes"]]
    assert len(mags) >= 6, outcomes   # most cases selected their comparable effect
    for m in mags:
        assert m["rel_error"] <= MAGNITUDE_TOL, m


def test_no_effect_plant(outcomes):
    chk = next(v for k, v in outcomes.items() if k.endswith("_none"))
    assert chk["selected"] == [] and not chk["unexplained"]


def test_thermal_plant_selects_thermal_alone(outcomes):
    found = [(name, chk) for name, chk in outcomes.items() if name.endswith("_thermal")]
    assert found
    for name, chk in found:
        assert chk["selected"] == ["thermal"], (name, chk)


def test_at_most_one_false_effect(outcomes):
    for name, chk in outcomes.items():
        false = [s for s in chk["selected"] if s not in chk["expected"]]
        assert len(false) <= 1, (name, chk)
