import casadi as ca
import numpy as np
import pytest

from pam_casadi import force
from pam_casadi.data import load_datasheet
from pam_casadi.params import force_fit
from pam_casadi.paths import data_file


def test_exponents_follow_eq3_order():
    assert force.COEFFICIENT_NAMES[:6] == ["a00", "a10", "a01", "a20", "a11", "a02"]
    assert force.COEFFICIENT_NAMES[-1] == "a05" and len(force.EXPONENTS) == 21
    assert all(i + j <= 5 for i, j in force.EXPONENTS)


def test_fit_recovers_a_known_polynomial(rng):
    # points generated from known coefficients are fitted back exactly (scaling undone)
    true = rng.normal(size=21) / np.array([0.25 ** i * 600.0 ** j for i, j in force.EXPONENTS])
    k = rng.uniform(-0.04, 0.25, 80)
    p = rng.uniform(0, 620, 80)
    f = force.polynomial(k, p, true)
    fit = force.fit_polynomial(k, p, f)
    np.testing.assert_allclose(fit.coefficients, true, rtol=1e-6, atol=0)
    assert fit.sse < 1e-12 and fit.r_square == pytest.approx(1.0)


def test_fit_statistics_on_datasheet():
    ds = load_datasheet(data_file("festo_20mm_datasheet_points.csv"))
    fit = force_fit()
    resid = ds["force_n"] - force.polynomial(ds["contraction"], ds["pressure_kpa"],
                                             fit.coefficients)
    n = len(resid)
    # statistics recomputed by hand from the residuals
    assert fit.n_points == n == 64
    assert fit.sse == pytest.approx(resid @ resid, rel=1e-9)
    sst = np.sum((ds["force_n"] - ds["force_n"].mean()) ** 2)
    assert fit.r_square == pytest.approx(1 - fit.sse / sst)
    assert fit.adj_r_square == pytest.approx(1 - (1 - fit.r_square) * (n - 1) / (n - 21))
    assert fit.rmse == pytest.approx(np.sqrt(fit.sse / (n - 21)))
    # at least as good as the paper's Table 1 fit (R^2 0.9918, RMSE 44.4 N)
    assert fit.r_square > 0.9918 and fit.rmse < 44.4


def test_initial_force_close_to_paper(params):
    f0 = force.polynomial(0.108, 548.0, params.force_coefficients())
    # paper Table 2: F0 = 695.8 N; the datasheet digitisation differs from the paper's
    # (64 points against about 284), so allow 5 %.
    assert f0 == pytest.approx(695.8, rel=0.05)


def test_hard_and_smooth_limits():
    x = ca.SX.sym("x")
    hard = ca.Function("h", [x], [force.hard_limit(x, 0.0, 1200.0)])
    smooth = ca.Function("s", [x], [force.smooth_limit(x, 0.0, 1200.0, width=5.0)])
    grad = ca.Function("g", [x], [ca.jacobian(force.smooth_limit(x, 0.0, 1200.0, 5.0), x)])
    z = np.linspace(-300, 1500, 3601)
    h, s, g = (np.array(f(z)).ravel() for f in (hard, smooth, grad))
    np.testing.assert_array_equal(h, np.clip(z, 0, 1200))
    assert np.max(np.abs(s - h)) <= 5.0 * np.log(2) + 1e-9
    assert np.all((s >= -1e-9) & (s <= 1200 + 1e-9))
    far = (z > 100) & (z < 1100)
    np.testing.assert_allclose(s[far], z[far], atol=1e-6)
    assert np.all(g >= 0) and np.all(np.abs(np.diff(g)) < 0.05)  # slope continuous
