"""Experiment-level significance (identification.diagnosis.crossval) against explicit
refits: on a linear least-squares problem the one-step leave-one-out is exact."""
import numpy as np
import pytest

from identification.diagnosis.crossval import (
    leave_one_out,
    paired_improvement,
    unit_errors,
    whiteness,
)


def _problem(rng, n_units=6, n_per=40, p=3):
    """y = X theta + offset_unit + noise; columns: p shared, then one offset per unit."""
    units = np.repeat(np.arange(n_units), n_per)
    x = rng.normal(size=(units.size, p))
    offs = np.zeros((units.size, n_units))
    offs[np.arange(units.size), units] = 1.0
    jac = np.hstack([x, offs])
    y = x @ rng.normal(size=p) + rng.normal(size=n_units)[units] + 0.1 * rng.normal(size=units.size)
    z = np.linalg.lstsq(jac, y, rcond=None)[0]
    return jac, jac @ z - y, y, units, {u: [p + u] for u in range(n_units)}


def test_leave_one_out_equals_explicit_refits(rng):
    jac, resid, y, units, own = _problem(rng)
    loo = leave_one_out(jac, resid, units, own)
    p = 3
    for u in range(6):
        rest = units != u
        keep = [c for c in range(jac.shape[1]) if c != p + u]
        z = np.linalg.lstsq(jac[np.ix_(rest, keep)], y[rest], rcond=None)[0]
        shared = jac[units == u][:, :p] @ z[:p] - y[units == u]
        # the unit's own offset refitted on its own data
        expected = shared - shared.mean()
        np.testing.assert_allclose(loo[u], expected, atol=1e-10)


def test_leave_one_out_error_exceeds_the_fit_error(rng):
    jac, resid, _, units, own = _problem(rng)
    loo = unit_errors(leave_one_out(jac, resid, units, own))
    fit = unit_errors({u: resid[units == u] for u in range(6)})
    assert sum(v[0] for v in loo.values()) > sum(v[0] for v in fit.values())


def test_paired_improvement_sees_a_real_and_a_null_improvement(rng):
    before = {u: (100.0 * (1 + 0.1 * rng.random()), 100) for u in range(8)}
    better = {u: (v[0] / 4, v[1]) for u, v in before.items()}
    same = {u: (v[0] * (1 + 0.05 * rng.normal()), v[1]) for u, v in before.items()}
    real, null = paired_improvement(before, better), paired_improvement(before, same)
    assert real["ratio"] > 1.9 and real["ci95_ratio"][0] > 1.8 and real["wins"] == 8
    assert real["mean"] > 3 * real["std_error"]
    assert null["ci95_ratio"][0] < 1.0 < null["ci95_ratio"][1]


def test_paired_improvement_leaves_out_empty_units(rng):
    """A unit with no residuals (a cell the data leave empty) changes nothing and takes
    no logarithm of zero."""
    import warnings
    before = {u: (100.0 * (1 + 0.1 * rng.random()), 100) for u in range(8)}
    after = {u: (v[0] / (2 + rng.random()), v[1]) for u, v in before.items()}
    full = paired_improvement(before, after)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        empty = paired_improvement({**before, "none": (0.0, 0)}, {**after, "none": (0.0, 0)})
    assert empty == full


def test_whiteness_tells_noise_from_structure(rng):
    t = np.linspace(0, 1, 400)
    white = [{"resid": {"p1_kpa": rng.normal(size=400)}} for _ in range(3)]
    drift = [{"resid": {"p1_kpa": np.sin(6 * t) + 0.1 * rng.normal(size=400)}} for _ in range(3)]
    assert abs(whiteness(white)["p1_kpa"]) < 0.1
    assert whiteness(drift)["p1_kpa"] > 0.8


def test_noise_floor_from_high_frequency_content(rng):
    """The second-difference estimate finds white noise under a smooth signal with steps."""
    from identification.diagnosis.noise_floor import assess, second_difference_noise
    t = np.arange(0, 2.5, 2e-3)
    smooth = 20 * np.sin(2 * np.pi * 1.5 * t) + 50 * (t > 1.0)
    est = second_difference_noise(smooth + 0.5 * rng.normal(size=t.size))
    assert abs(est - 0.5) < 0.05
    verdict = assess({"p1_kpa": 0.55, "theta_deg": 0.2}, {"p1_kpa": est, "theta_deg": 0.05},
                     [{"signal": "theta_deg", "phase": "transient", "share": 0.7},
                      {"signal": "theta_deg", "phase": "settled", "share": 0.1}])
    assert verdict["remains"] and verdict["worst"] == "theta_deg"
    assert verdict["signals"]["theta_deg"]["phase"] == "transient"
    assert verdict["signals"]["p1_kpa"]["ratio"] < 1.2


def test_floor_rms_is_the_pooled_rms_at_the_floor(rng):
    """Residuals of known RMSE per signal, rescaled to their floors, pool to the RMS the
    function gives (computed here from the rescaled residuals themselves)."""
    from identification.diagnosis.cases import Evaluation
    from identification.diagnosis.noise_floor import floor_rms
    sigma = {"theta_deg": 0.1, "p1_kpa": 1.0}
    raw = {"theta_deg": [0.3 * rng.normal(size=300), 0.3 * rng.normal(size=200)],
           "p1_kpa": [2.0 * rng.normal(size=300), 2.0 * rng.normal(size=200)]}
    cells = [{"resid": {s: raw[s][i] / sigma[s] for s in raw}} for i in range(2)]
    rmse = {s: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for s, v in raw.items()}
    n = sum(v.size for c in cells for v in c["resid"].values())
    sse = sum(float(np.sum(v ** 2)) for c in cells for v in c["resid"].values())
    ev = Evaluation(rmse, sse, n, cells)
    floor = {"theta_deg": 0.02, "p1_kpa": 0.5}
    at_floor = np.concatenate([r * floor[s] / rmse[s] / sigma[s] for s in raw for r in raw[s]])
    assert floor_rms(ev, floor) == pytest.approx(np.sqrt(np.mean(at_floor ** 2)), rel=1e-12)
    # at the floor the theta residuals weigh (0.02 / 0.1)^2, the pressures (0.5 / 1)^2
    assert floor_rms(ev, floor) == pytest.approx(np.sqrt((0.2 ** 2 + 0.5 ** 2) / 2), rel=1e-12)
    assert ev.rms / floor_rms(ev, floor) > 1
    assert floor_rms(ev, {"theta_deg": 0.02}) is None  # a signal without a floor
    # a signal with no finite held-out residual (NaN RMSE) is left out, not a NaN result
    nan_cells = [{"resid": {**c["resid"], "p2_kpa": np.full(5, np.nan)}} for c in cells]
    ev_nan = Evaluation({**rmse, "p2_kpa": float("nan")}, sse, n, nan_cells)
    assert floor_rms(ev_nan, floor) == pytest.approx(floor_rms(ev, floor), rel=1e-12)
