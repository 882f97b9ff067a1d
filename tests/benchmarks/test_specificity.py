"""Specificity (benchmarks/bench_specificity.py): on clean plants of the independent
plant, R, k0, C and K_S 10-20 % from nominal, realistic noise, the diagnosis' verdict is
"none" (the target: in at least 95 % of the draws; the benchmark measures the share).

The slow tests diagnose the benchmark's first draws (its fixed seed): three fleet days
(about 50 s each on two shared cores) and one ten-experiment mix set (about 135 s); the
target makes "none" on each the expected outcome. The fast ones check the draw and the
interval.
"""
import numpy as np
import pytest

from benchmarks.bench_specificity import (
    MOVED,
    SHIFT,
    draw_plant,
    fleet_day,
    fleet_trends,
    run_draw,
    wilson,
)
from pam_casadi import default_parameters


def test_each_draw_moves_the_four_parameters_10_to_20_percent():
    nominal = default_parameters()
    signs = []
    for i in range(40):
        plant, shift = draw_plant(i, nominal)
        assert set(shift) == set(MOVED)
        for name, s in shift.items():
            assert SHIFT[0] <= abs(s) <= SHIFT[1]
            assert plant[name] == pytest.approx(nominal[name] * (1 + s), rel=1e-12)
            signs.append(np.sign(s))
    assert 0.3 < np.mean(np.array(signs) > 0) < 0.7   # both signs drawn


def test_wilson_interval_against_known_values():
    lo, hi = wilson(38, 40)          # 95 % of 40
    assert lo == pytest.approx(0.8346, abs=1e-3) and hi == pytest.approx(0.9862, abs=1e-3)
    lo, hi = wilson(40, 40)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.9124, abs=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("kind,draws", [("fleet", 3), ("mix", 1)])
def test_clean_plants_give_verdict_none(kind, draws):
    nominal = default_parameters()
    for i in range(draws):
        r = run_draw(i, kind, nominal, jobs=2)
        assert r["verdict"] == "none", (kind, i, r["selected"],
                                        [(s["effect"], s["cv_ratio"], s["rule"])
                                         for s in r["ranking"][:3]])


def test_fleet_trends_flag_a_drift_and_nothing_on_steady_days():
    """The fleet report's trend test on fleet-kind records: five steady days of one
    actuator (scatter within the standard errors) give no flag, a 5 %/day drift of R in
    another is flagged."""
    rng = np.random.default_rng(0)
    rows = []
    for a, drift in ((0, 0.0), (1, 0.05)):
        for d in range(5):
            i = 5 * a + d
            _, _, date = fleet_day(i)
            r = 7e-4 * (1 + drift * d) + 1e-6 * rng.standard_normal()
            pars = {"R_m2s": {"value": r, "std_error": 1e-6, "ci95": None, "determined": True},
                    "k0": {"value": 0.1 + 2e-5 * rng.standard_normal(), "std_error": 2e-5,
                           "ci95": None, "determined": True}}
            rows.append({"kind": "fleet", "actuator": a, "day": d, "date": date,
                         "fleet_parameters": pars})
    out = fleet_trends(rows)
    assert out["actuator_days"] == 10 and out["series_tested"] == 4
    assert [(f["actuator"], f["parameter"]) for f in out["flags"]] == [("A01", "R_m2s")]
