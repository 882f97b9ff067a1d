"""Fast, direct tests of the diagnosis: the object API on Table 3, the significance test on
known numbers, the sparse regression's edges on a simulated experiment."""
import logging
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats
from threadpoolctl import threadpool_info

from identification.diagnosis import DiagnosisSettings, diagnose, rank
from identification.diagnosis.cases import Evaluation
from identification.diagnosis.rank import Model, compare
from pam_casadi.model import ActuatorModel


def test_table3_object_api(params, table3, caplog, monkeypatch):
    threads = []  # BLAS threads while each candidate is fitted

    def fit_task(*args, **kwargs):
        threads.extend(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
        return fit_task_of_rank(*args, **kwargs)

    fit_task_of_rank = rank._fit_task
    monkeypatch.setattr(rank, "_fit_task", fit_task)
    with caplog.at_level(logging.INFO, logger="identification"):
        rep = diagnose(ActuatorModel(params), steady=table3,
                       settings=DiagnosisSettings(effects=["force_scale", "dead_volume"],
                                                  jobs=1))
    # the stages and the selection rounds are logged; the nested fits only at DEBUG
    assert "round 1 [" in caplog.text and "baseline: fitted" in caplog.text
    assert not any(r.name == "identification.fit" for r in caplog.records)
    assert threads and set(threads) == {1}
    assert rep.verdict == "dead_volume" and rep.result["ranking"][0]["significant"]
    hf = rep.to_dict()["how_far"]
    assert hf["holdout_rmse_after"]["p1_final_kpa"] < hf["holdout_rmse_before"]["p1_final_kpa"] / 3
    assert rep.to_dict()["split"]["holdout"] == [2, 4, 6, 8, 10, 12, 14]
    assert "**Verdict: dead_volume**" in rep.markdown()
    with pytest.raises(ValueError, match="max_effects"):
        DiagnosisSettings(max_effects=0)
    with pytest.raises(ValueError, match="rest_tolerances"):
        DiagnosisSettings(rest_tolerances=(1e-7, 0.0))


def test_simulated_rests_take_the_ranking_settings(table3):
    """A table's simulated rest states are fitted with the ranking's stop and their own
    CVODES tolerances (the reference settings: the tight ones); on the torque balance the
    fits keep the tight stop."""
    from identification.diagnosis._diagnose import _case
    from identification.diagnosis.cases import REFERENCE_FIT_TOL, REST_RANKING_TOLERANCES
    from pam_casadi.steady import REST_TOLERANCES
    case, _ = _case(None, table3, None, "t3", DiagnosisSettings(), None)
    assert case.data.rest == "simulated" and case.tolerances == REST_RANKING_TOLERANCES
    assert case.data.tolerances == REST_RANKING_TOLERANCES
    assert case.fit_settings.tol == DiagnosisSettings().fit_tol
    ref, _ = _case(None, table3, None, "t3", DiagnosisSettings.reference(), None)
    assert ref.data.tolerances == REST_TOLERANCES
    bal, _ = _case(None, table3, None, "t3", DiagnosisSettings(table_rest="balance"), None)
    assert bal.data.rest == "balance" and bal.fit_settings.tol == REFERENCE_FIT_TOL


def _model(params, sse, n_train, k_free, hold_sse, n_hold, status=1, effects=(), unit_sse=None,
           cells=None):
    """A fitted model of known numbers; ``unit_sse``: its cross-validated sum of squares
    per unit (10 residuals each, one signal); ``cells``: cell -> per-unit sums of squares
    (default the signal as its one cell)."""
    fit = SimpleNamespace(cost=sse, params=params, status=status,
                          uncertainty={"parameters": {}})
    ev = Evaluation({"p1_final_kpa": float(np.sqrt(hold_sse / n_hold))}, hold_sse, n_hold, [])
    m = Model(list(effects), ["k0"] * k_free, fit, ev, n_train, 0)
    per_unit = {u: (float(v), 10) for u, v in enumerate(unit_sse)}
    by_cell = ({c: {u: (float(v), 5) for u, v in enumerate(vals)} for c, vals in cells.items()}
               if cells else {"p1_final_kpa": per_unit})
    m._cv = (per_unit, {"p1_final_kpa": per_unit}, by_cell)
    return m


def test_compare_on_known_numbers(params, rng):
    """The experiment-level rule: every one of 10 units 4x better (RMS ratio 2) is
    significant; the same gain on a bound, unconverged, or within the spread of what is
    already explained is not; a consistent 5 % gain is below the practical threshold; a
    gain on some units and a loss on others is inside the bootstrap interval."""
    base_sse = 40.0 * (1 + 0.2 * rng.random(10))
    base = _model(params, 100.0, 50, 3, 40.0, 10, unit_sse=base_sse)
    cand = _model(params.replace(dead_volume_m3=5e-5), 50.0, 50, 4, 10.0, 10,
                  effects=["dead_volume"], unit_sse=base_sse / 4)
    s = compare(base, cand, "dead_volume")
    assert s["train_delta_bic"] == pytest.approx(np.log(50) - 50 * np.log(2))
    assert s["lr_p_value"] == pytest.approx(stats.f.sf(46.0, 1, 46))
    assert s["holdout_delta_bic"] == pytest.approx(np.log(10) - 10 * np.log(4))
    assert s["cv_ratio"] == pytest.approx(2.0) and s["cv_units_improved"] == 10
    assert s["improvement"] == pytest.approx(2.0) and s["significant"]
    assert s["values"] == [5e-5] and s["added_parameters"] == 1
    assert not compare(base, cand, "dead_volume", explained_sd=1.0)["significant"]
    edge = _model(params.replace(dead_volume_m3=2e-3), 50.0, 50, 4, 10.0, 10,
                  unit_sse=base_sse / 4)
    assert compare(base, edge, "dead_volume")["at_bound"] == ["dead_volume_m3"]
    assert not compare(base, edge, "dead_volume")["significant"]
    stuck = _model(params.replace(dead_volume_m3=5e-5), 50.0, 50, 4, 10.0, 10, status=0,
                   unit_sse=base_sse / 4)
    assert not compare(base, stuck, "dead_volume")["significant"]
    small = _model(params.replace(dead_volume_m3=5e-5), 95.0, 50, 4, 36.0, 10,
                   unit_sse=base_sse / 1.05 ** 2)
    r = compare(base, small, "dead_volume")
    assert r["rule"]["interval_above_1"] and not r["rule"]["practical"]
    mixed = _model(params.replace(dead_volume_m3=5e-5), 90.0, 50, 4, 30.0, 10,
                   unit_sse=base_sse * np.r_[[0.3] * 3, [1.4] * 7])
    r = compare(base, mixed, "dead_volume")
    assert r["cv_ci95"][0] < 1.0 and not r["significant"]


def _held_out(level, shape, n=4):
    """Held-out units of one signal on two plateaus of 6 readings: each plateau at
    ``level`` with a zero-mean shape of amplitude ``shape``."""
    seg = np.repeat([0, 1], 6)
    r = level + shape * np.tile([1.0, -1.0], 6)
    return [{"name": f"h{i}", "resid": {"p": r.copy()}, "segments": {"p": seg}}
            for i in range(n)]


def test_compare_judges_the_part_of_a_signal_an_effect_acts_on(params, rng):
    """Two parts of one signal (a plateau's level and the shape within it): a candidate
    that cuts the shape 2x while leaving the level, whose error dominates, as it is fails
    on the whole (pooled ratio ~1.05) and is significant on the part it acts on, the
    held-out units confirming it there; one that also makes the level worse beyond that
    part's interval is not."""
    level = 36.0 * (1 + 0.2 * rng.random(10))
    shape = 4.0 * (1 + 0.2 * rng.random(10))
    base = _model(params, 100.0, 50, 3, 40.0, 10, unit_sse=level + shape,
                  cells={"p: plateau level": level, "p: within plateau": shape})
    base.eval.cells = _held_out(3.0, 1.0)
    cand = _model(params.replace(dead_volume_m3=5e-5), 95.0, 50, 4, 37.0, 10,
                  effects=["dead_volume"], unit_sse=level + shape / 4,
                  cells={"p: plateau level": level, "p: within plateau": shape / 4})
    cand.eval.cells = _held_out(3.0, 0.5)
    s = compare(base, cand, "dead_volume")
    assert s["cv_best_part"] == "p: within plateau"
    assert s["cv_ratio_per_cell"]["p: within plateau"] == pytest.approx(2.0)
    assert s["holdout_improvement_per_cell"]["p: within plateau"] == pytest.approx(2.0)
    assert not s["rule"]["practical"] and s["rule"]["part_practical"]
    assert s["significant"] and s["route"] == "part of a signal"
    bad = _model(params.replace(dead_volume_m3=5e-5), 95.0, 50, 4, 37.0, 10,
                 effects=["dead_volume"], unit_sse=level * 1.3 + shape / 4,
                 cells={"p: plateau level": level * 1.3, "p: within plateau": shape / 4})
    bad.eval.cells = _held_out(3.0, 0.5)
    r = compare(base, bad, "dead_volume")
    assert r["parts_worse"] == ["p: plateau level"] and not r["significant"]
