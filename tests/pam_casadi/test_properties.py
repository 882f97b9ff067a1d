"""Property test over random valve sequences (50 by default, 250 more under -m slow)."""
import numpy as np
import pytest

from pam_casadi import Simulator, ValveSchedule, initial_state
from pam_casadi.metrics import peaks_of_deviation
from pam_casadi.muscle import muscle_volume  # noqa: F401  (documents where V comes from)
from pam_casadi.steady import settle
from pam_casadi.volume import volume


def random_schedule(rng):
    n = int(rng.integers(1, 7))
    t = np.r_[0.0, np.sort(rng.uniform(0.02, 1.2, n - 1))] if n > 1 else np.array([0.0])
    t = np.unique(np.round(t, 3))
    v1, v2 = rng.integers(-1, 2, len(t)), rng.integers(-1, 2, len(t))
    t_hold = t[-1] + rng.uniform(0.05, 0.4)
    return ValveSchedule(np.r_[t, t_hold], np.r_[v1, 0], np.r_[v2, 0])


def check_one(seed, params, sim):
    rng = np.random.default_rng(seed)
    sched = random_schedule(rng)
    x0 = initial_state(params, *rng.uniform(150, 600, 2))
    tr = sim.simulate(sched, sched.last_switch() + 2.5, x0, params)
    assert np.all(np.isfinite(tr.x)), f"seed {seed}: NaN"
    pa, ps, n = params["p_atm_pa"], params["p_supply_pa"], params["polytropic_n"]
    vc = params.volume_coefficients()
    vd = params["dead_volume_m3"]
    for i, k in ((2, tr.y["k1"]), (3, tr.y["k2"])):
        v = volume(k, vc) + vd
        # Air content P V^n grows only while filling below supply and falls only while
        # exhausting above atmosphere, so atm V_min^n <= P V^n <= supply V_max^n. The
        # pressure itself may leave [atm, supply] when a closed muscle is stretched or
        # let contract (compression, expansion): that is physics, not a bug.
        c = tr.x[i] * v ** n
        c0 = x0[i] * v[0] ** n
        assert np.all(c <= max(ps * v.max() ** n, c0) * (1 + 1e-6)), f"seed {seed}"
        assert np.all(c >= min(pa * v.min() ** n, c0) * (1 - 1e-6)), f"seed {seed}"
        open_ = (tr.valve1 if i == 2 else tr.valve2) != 0
        if open_.any():
            # while its valve is open a muscle stays within the port pressures, up to
            # what the volume change around it can add
            assert np.all(tr.x[i][open_] <= ps * (v.max() / v.min()) ** n)
    # once both valves hold, the oscillation decays towards the settled angle
    hold = tr.t_s >= sched.last_switch()
    rest = settle(tr.x[:, np.flatnonzero(hold)[0]], params)
    _, peaks = peaks_of_deviation(tr.t_s[hold], tr.x[0][hold], rest[0])
    # below 1e-5 rad the integrator's absolute tolerance (1e-6) blurs the peaks
    peaks = peaks[peaks > 1e-5]
    assert np.all(np.diff(peaks) < 0), f"seed {seed}: peaks {peaks}"
    assert abs(tr.x[0, -1] - rest[0]) < max(abs(tr.x[0][hold] - rest[0]).max(), 1e-9)


@pytest.fixture(scope="module")
def sim():
    return Simulator("cvodes", dt_out=2e-3)


@pytest.mark.parametrize("seed", range(50))
def test_random_valve_sequences(seed, params, sim):
    check_one(seed, params, sim)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(50, 300))
def test_random_valve_sequences_many(seed, params, sim):
    check_one(seed, params, sim)
