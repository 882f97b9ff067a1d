"""The paper's two overshoot figures: the viscous damper alone cannot
give their ratio; with the joint's dry friction a fit reaches both within 2 points, with
the friction in its physical range and the settled states nearly unchanged."""
import numpy as np
import pytest
from scipy.optimize import minimize

from benchmarks.damper_fit import PLANT, SCALES, overshoots, steady_rows
from pam_casadi import Simulator, default_parameters
from pam_casadi.data import load_steady_table
from pam_casadi.params import SPEC_BY_NAME
from pam_casadi.paths import data_file

pytestmark = pytest.mark.slow

TARGET_POINTS = 2.0  # the target: within 2 points of each plant figure


@pytest.fixture(scope="module")
def sim():
    return Simulator("cvodes", dt_out=1e-3)


def test_viscous_damping_alone_misses_one_figure(sim):
    # eq. (5) over a grid of R from a third to three times the calibrated value: both
    # overshoots fall together, so no R meets both figures (why friction is needed)
    base = default_parameters()
    for f in np.geomspace(1 / 3, 3, 15):
        ov = overshoots(base.replace(R_m2s=f * base["R_m2s"]), sim)
        assert max(abs(ov[t] - PLANT[t]) for t in PLANT) > TARGET_POINTS, (f, ov)


@pytest.fixture(scope="module")
def friction_fit(sim):
    base = default_parameters()
    free = ("R_m2s", "friction_nm")

    def params(z):
        return base.replace(**{n: zi * SCALES[n] for n, zi in zip(free, z)})

    def miss(z):
        if np.any(z <= 0):
            return 1e6
        ov = overshoots(params(z), sim)
        return sum((ov[t] - PLANT[t]) ** 2 for t in PLANT)

    z0 = np.array([base["R_m2s"] / SCALES["R_m2s"], 0.2 / SCALES["friction_nm"]])
    sol = minimize(miss, z0, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-3, "maxfev": 120})
    return base, params(sol.x)


def test_dry_friction_meets_both_figures(friction_fit, sim):
    _, fitted = friction_fit
    ov = overshoots(fitted, sim)
    for t, plant in PLANT.items():
        assert abs(ov[t] - plant) <= TARGET_POINTS, (t, ov[t], plant)
    for n in ("R_m2s", "friction_nm"):
        lo, hi = SPEC_BY_NAME[n].bounds
        assert lo + 1e-3 * (hi - lo) < fitted[n] < hi - 1e-3 * (hi - lo), (n, fitted[n])


def test_dry_friction_not_its_regularisation(friction_fit, sim):
    # a sharper sign (closer to true Coulomb friction) keeps both figures within target:
    # what acts is the dry friction, not the smooth sign's width
    _, fitted = friction_fit
    ov = overshoots(fitted.replace(friction_speed_rad_s=0.2 * fitted["friction_speed_rad_s"]),
                    sim)
    for t, plant in PLANT.items():
        assert abs(ov[t] - plant) <= TARGET_POINTS, (t, ov[t], plant)


def test_settled_rows_barely_move(friction_fit, sim):
    # the friction leaves Table 3's settled states within a fraction of their reading
    # resolution (0.1 deg, 0.1 %, 1 kPa): the steady rows cannot decide this fit
    base, fitted = friction_fit
    table = load_steady_table(data_file("table3_measured.csv"))
    a, b = steady_rows(table, base, sim), steady_rows(table, fitted, sim)
    assert np.max(np.abs(a["theta_final_deg"] - b["theta_final_deg"])) < 0.1
    assert np.max(np.abs(a["k2_final_percent"] - b["k2_final_percent"])) < 0.1
    for c in ("p1_final_kpa", "p2_final_kpa"):
        assert np.max(np.abs(a[c] - b[c])) < 1.0
