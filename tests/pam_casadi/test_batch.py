"""``simulate_batch``: the one model's RK4 over many experiments in one call."""
import numpy as np
import pytest

from pam_casadi.batch import simulate_batch
from pam_casadi.experiments import exhaust_pulse, random_sequences
from pam_casadi.simulate import Simulator


@pytest.fixture(scope="module")
def cases(params):
    scheds = [s for s, _ in random_sequences(3, seed=5).values()] + [exhaust_pulse(0.4)[0]]
    plist = [params, params.replace(R_m2s=9e-4, K_S_N=900.0),
             params.replace(C_m3_per_s_pa=1.4e-9), params.replace(valve_delay_s=0.02)]
    return scheds, plist


@pytest.mark.parametrize("jit", [False, True])
def test_batch_is_the_simulators_rk4_experiment_by_experiment(cases, jit):
    scheds, plist = cases
    dt = 5e-3
    res = simulate_batch(scheds, plist, 1.0, dt, jit=jit)
    assert res.x.shape == (4, 4, 201) and res.y["theta_deg"].shape == (4, 201)
    sim = Simulator("rk4", dt_out=dt, rk4_dt=dt)
    for k, (s, p) in enumerate(zip(scheds, plist)):
        tr = sim.simulate(s, 1.0, None, p)
        np.testing.assert_allclose(res.x[k], tr.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(res.y["p1_kpa"][k], tr.y["p1_kpa"], rtol=1e-9, atol=1e-9)
    # the experiments differ (own schedules and parameters), not one copied N times
    assert np.ptp(res.x[:, 0, -1]) > 1e-3


def test_batch_rk4_at_5ms_is_within_sensor_noise_of_tight_cvodes(cases):
    scheds, plist = cases
    res = simulate_batch(scheds[:3], plist[:3], 1.0, 5e-3, jit=False)
    sim = Simulator("cvodes", dt_out=5e-3, reltol=1e-10, abstol=1e-8)
    for k in range(3):
        ref = sim.simulate(scheds[k], 1.0, None, plist[k]).x
        assert np.max(np.abs(np.degrees(res.x[k, 0] - ref[0]))) < 1e-3      # deg
        assert np.max(np.abs(res.x[k, 2:] - ref[2:])) < 50.0                 # Pa


def test_batch_refuses_mismatched_inputs(cases):
    scheds, plist = cases
    with pytest.raises(ValueError, match="parameter sets"):
        simulate_batch(scheds, plist[:2], 1.0, 5e-3, jit=False)
    with pytest.raises(ValueError, match="dt"):
        simulate_batch(scheds, plist, 1.0, 0.0, jit=False)
    with pytest.raises(ValueError, match="at least one"):
        simulate_batch([], plist, 1.0, 5e-3, jit=False)
