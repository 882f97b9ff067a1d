"""The speed benchmark's open-loop limit and one closed-loop step (slow: about a minute)."""
import numpy as np
import pytest

from benchmarks import bench_mpc_speed as bench
from mpc import LoopSettings, Reference, RoundingSettings, SimulatedPlant

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def step(params):
    """The -10 deg step from the set-up with openings of part of the interval, and the
    open-loop times from the same state."""
    plant = SimulatedPlant(params, bench.DT, LoopSettings().sensors())
    ref = Reference.steps_of([-10.0], 1.5)
    run = bench.closed_loop(params, plant, ref, RoundingSettings.valve_timing("pulse"), 0,
                            lambda p=plant: np.array(p.sim.x))
    x0 = np.asarray(run["steps"][0]["x0"])
    ol = bench.open_loop_times(params, bench.model_replay(params), x0, -10.0, (1.0, 0.5))
    return run["steps"][0], ol


def test_open_loop_limit_is_a_schedule_that_stays(step, params):
    _, ol = step
    t1, t05 = ol[1.0][0], ol[0.5][0]
    assert t1 is not None and t05 is not None and t1 <= t05
    # the schedule one interval shorter does not stay within the band: the bisection's
    # answer is the shortest
    x0 = np.asarray(step[0]["x0"])
    n = int(round(t05 / bench.DT)) - 1
    codes = bench.rounded_schedule(params, x0[:4], -10.0, n)
    t, th = bench.model_replay(params)(x0, *codes)
    assert np.max(np.abs(th[t >= n * bench.DT - 1e-9] + 10.0)) > 0.5


def test_pulse_controller_settles_near_the_open_loop_limit(step):
    st, ol = step
    f, c = bench.TARGETS["nominal_0.5"]
    assert st["settle_s"][0.5] is not None
    assert st["settle_s"][0.5] <= f * ol[0.5][0] + c
    assert st["overshoot_deg"] <= bench.TARGETS["overshoot_deg"]
    assert st["steady_error_deg"] <= bench.TARGETS["nominal_steady_deg"]
