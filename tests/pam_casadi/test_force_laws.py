"""The selectable static force law and the pull-only muscle."""
import json

import casadi as ca
import numpy as np
import pytest

from pam_casadi import build_model, default_parameters, force_laws, isometric
from pam_casadi.actuator import initial_state
from pam_casadi.errors import DataError
from pam_casadi.muscle import PULL_ONLY_WIDTH_N, pull_only
from pam_casadi.params import parameters_from_json_dict


def test_ideal_braid_at_rest_is_chou_hannaford():
    # independent formula: F(0, p) = p (pi D0^2 / 4)(3 cos^2 a0 - 1) / sin^2 a0
    a0, p = 0.44, 4e5
    expected = p * np.pi * 0.02 ** 2 / 4 * (3 * np.cos(a0) ** 2 - 1) / np.sin(a0) ** 2
    got = force_laws.braid_force(0.0, p, 0.25, a0, 1.0, 0.0, 0.0, 0.0, 0.0)
    assert got == pytest.approx(expected, rel=1e-12)
    # zero force at the ideal free contraction 1 - 1 / (sqrt(3) cos a0)
    k_max = 1 - 1 / (np.sqrt(3) * np.cos(a0))
    assert force_laws.braid_force(k_max, p, 0.25, a0, 1.0, 0.0, 0.0, 0.0, 0.0) == \
        pytest.approx(0.0, abs=1e-9)


def test_parameter_file_carries_the_law():
    meas = default_parameters("measured")
    d = json.loads(meas.to_json())
    assert d["force_law"] == "braid"
    back = parameters_from_json_dict(d)
    np.testing.assert_array_equal(back.vector(), meas.vector())
    assert force_laws.law_name(back) == "braid"
    d["force_law"] = "spline"
    with pytest.raises(DataError, match="force_law"):
        parameters_from_json_dict(d)
    d.pop("force_law")  # an old file without the key means eq. (3)
    assert force_laws.law_name(parameters_from_json_dict(d)) == "polynomial"


def test_model_uses_the_law_the_file_says():
    model = build_model()
    for preset in ("datasheet", "measured"):
        prm = default_parameters(preset).replace(K_S_N=0.0)
        x = initial_state(prm, 400.0, 400.0, 0.0)
        y = np.array(model.outputs(x, prm.vector())).ravel()
        k = prm["k0"]
        iso = isometric.evaluate(prm, [k], [400.0], [prm["l0_m"]])[0]
        assert y[3] == pytest.approx(iso, rel=1e-9)
    f_ds = isometric.evaluate(default_parameters("datasheet"), [0.108], [548.0], [0.25])[0]
    f_me = isometric.evaluate(default_parameters("measured"), [0.108], [548.0], [0.25])[0]
    assert abs(f_ds - f_me) > 50  # the measured muscles are weaker than the datasheet


def test_hard_tension_never_negative_in_simulation(rng):
    # a slack muscle: low pressure, stretched the other way, K_S pulling it below zero
    model = build_model()
    prm = default_parameters().replace(K_S_N=5000.0)
    pv = prm.vector()
    lowest = np.inf
    for _ in range(200):
        x = initial_state(prm, *rng.uniform(0, 100, 2), rng.uniform(-40, 40))
        x[1] = rng.normal(scale=5)
        y = np.array(model.outputs(x, pv)).ravel()
        lowest = min(lowest, y[3], y[4])
    assert lowest == 0.0  # some states are slack, and none pushes


def test_smooth_pull_only_is_smooth_and_close():
    f = ca.SX.sym("f")
    g = ca.Function("g", [f], [pull_only(f, smooth=True), ca.jacobian(pull_only(f, True), f)])
    vals, slopes = zip(*[(float(a), float(b)) for a, b in (g(x) for x in
                                                          np.linspace(-100, 100, 401))])
    assert min(vals) > 0
    assert np.all(np.diff(slopes) >= -1e-12)  # convex, slope from 0 to 1 without a jump
    assert float(g(0.0)[0]) == pytest.approx(PULL_ONLY_WIDTH_N * np.log(2), rel=1e-12)
    assert float(g(300.0)[0]) == pytest.approx(300.0, abs=1e-9)
    smooth_model = build_model(smooth=True)
    prm = default_parameters().replace(K_S_N=5000.0)
    x = initial_state(prm, 0.0, 0.0, -40.0)
    y = np.array(smooth_model.outputs(x, prm.vector())).ravel()
    assert min(y[3], y[4]) > 0


def test_measured_start_keeps_both_muscles_taut_on_table3():
    """The start of ``pam identify --start measured``: every Table 3 row settles with a
    finite sensitivity (the measured preset's datasheet conductance empties muscle 2 below
    the braid threshold on the long openings, which leaves the rest angle undetermined)."""
    import numpy as np

    from pam_casadi.data import load_steady_table
    from pam_casadi.params import measured_start_parameters
    from pam_casadi.paths import data_file
    from pam_casadi.steady import steady_inputs, steady_row_jacobian
    t = load_steady_table(data_file("table3_measured.csv"))
    prm = measured_start_parameters()
    assert prm["force_law_braid"] == 1.0
    y0, u, tt = steady_inputs(t["t_open_s"], t["p1_initial_kpa"], t["p2_initial_kpa"])
    jac = steady_row_jacobian()
    for i in range(tt.shape[1]):
        j = np.array(jac(y0[:, i], u[:, i], tt[0, i], prm.vector()))
        assert np.all(np.isfinite(j))


def test_hysteresis_variant_only_pulls(params):
    """The hysteresis force is taken off before the pull-only floor: a slack muscle with a
    hysteresis force left over still carries no negative tension."""
    model = build_model(False, True)
    pa = params["p_atm_pa"]
    # muscle 1 nearly empty and extended, its hysteresis force pulling it below zero
    x = np.array([np.radians(20.0), 0.0, pa + 5e3, pa + 500e3, 300.0, 0.0])
    y = np.array(model.outputs(x, params.replace(hysteresis_n=300.0).vector())).ravel()
    assert y[3] == 0.0 and y[4] > 0.0
    x[4] = 0.0
    y0 = np.array(model.outputs(x, params.vector())).ravel()
    assert y0[3] >= 0.0
