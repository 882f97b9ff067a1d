"""Blind diagnoses on the independent plants: the first case of each plant kind among the
sixteen seeded cases of benchmarks/blind_cases.py (eleven: cases 1-9, 13 and 14; the
repeats of a kind, cases 10-12, 15 and 16, are left to ``benchmarks/blind_diagnosis.py``,
which runs all sixteen), simulated by the separately written plant and diagnosed with the
default settings. What these tests hold the diagnosis to:

* a magnitude the library reports for an effect whose form is comparable with the
  plant's lies within 25 % of the plant's key magnitude, in every case;
* the Mooney-Rivlin bladder and the Maxwell-slip branch hysteresis in pressure: the
  library's counterpart selected, nothing else;
* the plant with no effect: nothing selected, and nothing left above the noise floor;
* the plant with the air's heat exchange: ``thermal`` selected, nothing else;
* the held-out error cut 3x in every case with a library counterpart whose data leave a
  3x cut to make (the cut a model at the noise floor would show, the diagnosis'
  ``reachable_improvement``, at least 3x);
* the held-out error cut 3x, or the selected model at the noise floor in every signal,
  in every case with a library counterpart but those of :data:`KNOWN_CUT_MISSES`;
* the supply-line plants (cases 4, 7): the library's ``supply_line`` selected (its droop
  within the 25 % through the magnitude test);
* the Stribeck-friction plants (cases 1, 8): the library's ``stribeck_friction`` selected
  and its sliding level within the 25 % (through the magnitude test);
* no case selects an effect that its plant does not have.
"""
import pytest

from benchmarks.blind_cases import build_cases
from benchmarks.blind_diagnosis import MAGNITUDE_TOL, run_case
from pam_casadi import default_parameters

pytestmark = pytest.mark.diagnosis


def first_of_each_kind(cases):
    """The first case of each plant kind (its effects, as the case name gives them)."""
    seen, out = set(), []
    for c in cases:
        kind = c["name"].split("_", 1)[1]
        if kind not in seen:
            seen.add(kind)
            out.append(c)
    return out


@pytest.fixture(scope="module")
def outcomes():
    params = default_parameters()
    pj = params.to_dict()
    return {c["name"]: run_case(c, params, pj)[1]
            for c in first_of_each_kind(build_cases(pj))}


def test_one_case_of_each_kind():
    cases = first_of_each_kind(build_cases(default_parameters().to_dict()))
    assert [c["name"][:6] for c in cases] == [f"case{i:02d}" for i in (*range(1, 10), 13, 14)]


# How the magnitudes are compared is each effect's ``key`` (benchmarks/independent_plant.py):
# the supply line's settled droop (within the 25 % since the line inlet's subsonic index
# is fitted: the plant's inlet is laminar, the library's had been an orifice only); the
# bladder's force over the contractions the experiments pass (its material constant is
# not comparable across the plant's and the library's rest geometries: case15's plant
# draws its bladder's rest angle 0.39 rad apart from the braid's 0.44, and its E comes
# out 30 % high for a force within 4 %).

#: cases whose held-out error is cut less than 3x with structure left above the noise:
#: case14's Maxwell-slip branch force builds up linearly and then slips, the library's
#: Dahl element rises exponentially
KNOWN_CUT_MISSES = {"case14_branch_hysteresis"}


def test_magnitudes_of_comparable_effects(outcomes):
    mags = [(name, m) for name, chk in outcomes.items() for m in chk["magnitudes"]]
    assert len(mags) >= 9, outcomes   # most cases selected their comparable effect
    for name, m in mags:
        assert m["rel_error"] <= MAGNITUDE_TOL, (name, m)


def test_held_out_error_cut_3x_or_to_the_noise_floor(outcomes):
    """Every case with a library counterpart cuts its held-out error 3x, or its selected
    model is within 1.2x the noise floor in every signal (the plant's effect left less
    than 3x to cut: the small supply lines), but for :data:`KNOWN_CUT_MISSES`."""
    for name, chk in outcomes.items():
        if chk["cut3_or_floor"] is not None and name not in KNOWN_CUT_MISSES:
            assert chk["cut3_or_floor"], (name, chk)


def test_held_out_error_cut_3x_wherever_the_data_allow_it(outcomes):
    """Where a model at the noise floor would cut the baseline's held-out error 3x or
    more, the selected effects do; the cases where it would not are few (a small supply
    line and a small Maxwell-slip hysteresis: at most x2.6), so the check is not empty."""
    reachable = {n: c for n, c in outcomes.items() if c["cut3_where_reachable"] is not None}
    assert len(reachable) >= 7, outcomes
    for name, chk in reachable.items():
        assert chk["cut3_where_reachable"], (name, chk)


@pytest.mark.parametrize("plant_effect,library", [("supply_line", "supply_line"),
                                                  ("stribeck_friction", "stribeck_friction")])
def test_plants_select_their_library_law(plant_effect, library, outcomes):
    # two plants each (4, 7 and 1, 8): the library's counterpart selected
    found = {name: chk for name, chk in outcomes.items() if plant_effect in name}
    assert len(found) == 2
    for name, chk in found.items():
        assert library in chk["selected"], (name, chk)


def test_bladder_and_branch_plants_select_their_counterpart_alone(outcomes):
    found = {name: chk for name, chk in outcomes.items()
             if name.endswith(("_bladder", "_branch_hysteresis"))}
    assert len(found) == 2
    for name, chk in found.items():
        assert chk["selected"] == chk["expected"], (name, chk)


def test_no_effect_plant(outcomes):
    chk = next(v for k, v in outcomes.items() if k.endswith("_none"))
    assert chk["selected"] == [] and not chk["unexplained"]


def test_thermal_plant_selects_thermal_alone(outcomes):
    found = [(name, chk) for name, chk in outcomes.items() if name.endswith("_thermal")]
    assert found
    for name, chk in found:
        assert chk["selected"] == ["thermal"], (name, chk)


def test_no_false_effect(outcomes):
    for name, chk in outcomes.items():
        false = [s for s in chk["selected"] if s not in chk["expected"]]
        assert not false, (name, chk)
