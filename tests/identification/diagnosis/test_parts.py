"""Pieces of the diagnosis: candidates, localisation, oscillation fit, sparse regression."""
import numpy as np
import pytest

from identification.diagnosis import localize
from identification.diagnosis.candidates import (
    CANDIDATES,
    PATH_DEPENDENT,
    applicable,
    parse_candidates,
)
from identification.diagnosis.cases import Evaluation
from identification.diagnosis.sindy import _stlsq
from pam_casadi.effects import EFFECTS
from pam_casadi.errors import PamError


def test_every_effect_is_a_candidate_with_its_parameters():
    assert set(CANDIDATES) == set(EFFECTS)
    for c in CANDIDATES.values():
        assert c.free and set(c.start) == set(c.free)
        assert not set(c.switch or {}) & set(c.free)


def test_effect_values_round_trip_through_the_effects_units(params):
    """A candidate's fitted values, in ``pam synth --effect`` units, set the same parameters
    again (the force hysteresis' width in kPa, the supply line's droop in kPa, volume in l)."""
    for name, values in [("force_hysteresis", [12.0, 7.5, 0.5]), ("supply_line", [20.0, 0.4, 0.8]),
                         ("hysteresis", [20.0, 0.003])]:
        prm = params.replace(**EFFECTS[name].changes(values))
        assert CANDIDATES[name].effect_values(prm) == pytest.approx(values, rel=1e-12), name


def test_parse_candidates():
    assert parse_candidates(None) == list(CANDIDATES)
    assert parse_candidates("leakage, dead_volume") == ["leakage", "dead_volume"]
    with pytest.raises(PamError, match="unknown effect.*bogus"):
        parse_candidates("leakage,bogus")


def test_steady_tables_leave_out_what_they_cannot_show():
    ok, skipped = applicable(list(CANDIDATES), "steady", ["p1_final_kpa", "theta_final_deg"])
    assert {"valve_delay", "coulomb_friction", "hysteresis", "leakage",
            "supply_droop", "thermal", "damping_asymmetry", "force_hysteresis",
            "supply_line", "stribeck_friction"} == set(skipped)
    assert "passive_elasticity" in ok  # the bladder acts in every rest state
    # simulated rest states: the path-dependent effects act on the table too
    ok, skipped = applicable(list(CANDIDATES), "steady", ["p1_final_kpa", "theta_final_deg"],
                             rest="simulated")
    assert set(PATH_DEPENDENT) <= set(ok) and not set(PATH_DEPENDENT) & set(skipped)
    assert "valve_delay" in skipped and "thermal" in skipped
    ok, skipped = applicable(list(CANDIDATES), "traces", ["theta_deg"])
    assert list(skipped) == ["sensor_offset"]


def test_oscillation_fit_recovers_frequency_and_damping():
    t = np.arange(0, 2.5, 0.01)
    rng = np.random.default_rng(0)
    f, zeta = 3.0, 0.15
    wn = 2 * np.pi * f / np.sqrt(1 - zeta ** 2)
    y = 5 + np.where(t > 0.5, 2 * np.exp(-zeta * wn * (t - 0.5))
                     * np.cos(2 * np.pi * f * (t - 0.5)), 0)
    out = localize.oscillation(t, y + 0.02 * rng.standard_normal(t.size), 0.5)
    assert out["frequency_hz"] == pytest.approx(f, rel=0.03)
    assert out["damping_ratio"] == pytest.approx(zeta, rel=0.1)
    assert localize.oscillation(t, 5 + 0.02 * rng.standard_normal(t.size), 0.5) is None


def _cell(resid_p1, resid_th):
    t = np.arange(1, 201) * 0.01
    v = np.where(t < 0.5, -1, 0)
    th = np.where(t < 0.5, -20 * t / 0.5, -20.0)
    return {"name": "e", "t_s": t, "valve1": np.zeros(t.size, int), "valve2": v,
            "last_switch": 0.5, "resid": {"p1_kpa": resid_p1, "theta_deg": resid_th},
            "meas": {"theta_deg": th, "p1_kpa": np.full(t.size, 500.0),
                     "p2_kpa": np.full(t.size, 100.0)}, "pred": {}}


def test_localization_shares(params):
    t = np.arange(1, 201) * 0.01
    r_p1 = np.where(t < 0.5, 3.0, 0.0)   # the error sits in p1 while the valve is open
    cell = _cell(r_p1, np.full(t.size, 0.1))
    ev = Evaluation({}, 0.0, 0, [cell])
    loc, reg = localize.localize_traces(ev, params)
    assert sum(d["share"] for d in loc) == pytest.approx(1.0)
    assert (loc[0]["signal"], loc[0]["phase"]) == ("p1_kpa", "valve open")
    assert loc[0]["share"] > 0.9
    assert reg[0]["signal"] == "p1_kpa" and "400" in reg[0]["region"]
    words = localize.describe(loc, reg)
    assert "p1_kpa" in words and "valve open" in words


def test_stlsq_finds_the_sparse_terms():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((500, 6))
    b = 2.0 * a[:, 1] - 0.5 * a[:, 4] + 0.01 * rng.standard_normal(500)
    coef, r2 = _stlsq(a, b, 0.05)
    assert np.flatnonzero(coef).tolist() == [1, 4]
    assert coef[1] == pytest.approx(2.0, rel=0.01) and r2 > 0.99
