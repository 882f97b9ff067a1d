"""The data's noise floors in layers: repeats of one protocol, and the split of a held-out
mean square among the layers."""
import numpy as np
import pytest

from identification.diagnosis.noise_floor import (
    floor_layers,
    replicate_scatter,
    steady_replicate_floor,
    trace_replicate_floor,
)
from pam_casadi.experiment import Experiment
from pam_casadi.schedule import ValveSchedule


def test_replicate_drift_of_smooth_curves():
    """Two repeats of one protocol, the same curve 2 kPa apart with scatter about it: the
    smooth curves' comparison gives the drift alone (sqrt(2): one test's standard
    deviation about the protocol's mean, 2 kPa between two tests), the raw comparison
    the drift and the scatter together."""
    rng = np.random.default_rng(3)
    x = np.tile(np.linspace(100, 600, 200), 2)
    test = np.repeat([1, 2], 200)
    y = 30 - 0.04 * x + 2.0 * (test == 2) + rng.normal(0, 1.0, x.size)
    drift = replicate_scatter(x, y, [("a",)] * x.size, test, degree=2)
    assert drift == pytest.approx(np.sqrt(2), rel=0.05)
    both = replicate_scatter(x, y, [("a",)] * x.size, test)
    assert both > drift
    # one test per protocol: nothing to compare
    assert replicate_scatter(x, y, list(zip(test)), test, degree=2) is None


def test_floor_layers_split_the_mean_square():
    out = floor_layers(5.0, [("reading", 1.0), ("pulse", 3.0), ("drift", None),
                             ("between tests", 4.0)])
    shares = [r["share"] for r in out["layers"]]
    assert shares[0] == pytest.approx(1 / 25) and shares[1] == pytest.approx(8 / 25)
    assert shares[2] is None and shares[3] == pytest.approx(7 / 25)
    assert out["structure_share"] == pytest.approx(9 / 25)
    assert out["floor"] == 4.0 and out["source"] == "between tests"
    assert out["ratio"] == pytest.approx(1.25)
    # a layer below the one before it adds nothing (the floor is cumulative)
    low = floor_layers(5.0, [("a", 3.0), ("b", 2.0)])
    assert low["layers"][1]["share"] == 0.0 and low["floor"] == 3.0


def test_repeated_experiments_of_one_schedule():
    """Three experiments, two of them repeats of one schedule 0.4 deg apart with 0.1 deg
    noise: the scatter between the repeats is one repeat's deviation from their mean,
    sqrt(0.1^2 + 0.4^2 / 2); the third experiment (another schedule) has no repeat."""
    rng = np.random.default_rng(11)
    t = np.linspace(0, 2, 2001)
    one = ValveSchedule([0.0, 0.5], [1, 0], [-1, 0])
    other = ValveSchedule([0.0, 0.7], [1, -1], [0, 1])

    def exp(name, sched, offset):
        theta = -10 * np.tanh(t) + offset + rng.normal(0, 0.1, t.size)
        return Experiment(name, sched, 2.0, t, {"theta_deg": theta})
    exps = [exp("a", one, 0.0), exp("b", one, 0.4), exp("c", other, 0.0)]
    got = trace_replicate_floor(exps, ["theta_deg", "p1_kpa"])
    assert got["theta_deg"] == pytest.approx(np.sqrt(0.1 ** 2 + 0.4 ** 2 / 2), rel=0.03)
    assert got["p1_kpa"] is None
    assert trace_replicate_floor(exps[1:], ["theta_deg"])["theta_deg"] is None


def test_repeated_rows_of_a_steady_table():
    table = {"t_open_s": np.array([0.1, 0.2, 0.2, 0.3, 0.3, 0.3]),
             "theta_final_deg": np.array([-2.0, -5.0, -5.6, -8.0, -8.3, -7.7])}
    got = steady_replicate_floor(table, ["theta_final_deg"])["theta_final_deg"]
    # each repeat's deviation from the mean of the others, times sqrt((n - 1) / n)
    dev2 = [0.6 ** 2 * 0.5] * 2 + [d ** 2 * 2 / 3 for d in (0.0, -0.45, 0.45)]
    assert got == pytest.approx(np.sqrt(np.mean(dev2)))
    assert steady_replicate_floor({"t_open_s": np.array([0.1, 0.2]),
                                   "theta_final_deg": np.array([1.0, 2.0])},
                                  ["theta_final_deg"])["theta_final_deg"] is None
