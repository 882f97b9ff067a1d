"""Synthetic measurements from known parameters, with seeded sensor noise.

Traces are simulated at the paper's 0.1 ms sampling (CVODES output grid) and decimated;
noise is white and Gaussian with the given standard deviations (defaults: encoder
quantisation of 2500 pulses/rev ~ 0.05 deg, pressure sensors 0.5 % of 600 kPa ~ 3 kPa would
be the datasheet worst case; 1 kPa is used as a typical value).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from pam_casadi import experiments
from pam_casadi.actuator import initial_state
from pam_casadi.experiment import Experiment
from pam_casadi.measurement import Sensors
from pam_casadi.params import ParameterSet
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import Simulator
from pam_casadi.steady import predict_steady_table

from ._typing import FloatArray

TRACE_NOISE = {"theta_deg": 0.05, "p1_kpa": 1.0, "p2_kpa": 1.0, "force1_n": 5.0,
               "force2_n": 5.0}
STEADY_NOISE = {"p1_final_kpa": 0.5, "p2_final_kpa": 0.5, "k2_final_percent": 0.05,
                "theta_final_deg": 0.05}


def paper_experiments(t_opens: Sequence[float] = (0.3, 0.7, 1.1),
                      fills: Sequence[tuple[float, float]] = ((0.76, 0.28),),
                      duration: float = 2.5) -> dict[str, tuple[ValveSchedule, float]]:
    """Named valve schedules: exhaust pulses, and deflate-then-fill (Figs. 17-18), as
    defined once in :mod:`pam_casadi.experiments`."""
    return {**experiments.paper_pulses(t_opens, duration), **experiments.fills(fills)}


def synthetic_experiments(params: ParameterSet,
                          experiments: Mapping[str, tuple[ValveSchedule, float]],
                          dt_sim: float = 1e-4, decimate: int = 50,
                          noise: Mapping[str, float] | None = None,
                          seed: int = 0) -> list[Experiment]:
    """Noisy :class:`~pam_casadi.experiment.Experiment` objects of simulations.

    Each ``{name: (schedule, duration)}`` is simulated from the set-up state
    (:class:`~pam_casadi.simulate.Simulator`, CVODES), decimated, and read through
    :class:`~pam_casadi.measurement.Sensors` (one seeded noise stream). The initial state
    is left unknown (``x0 = None``), as for measured data.
    """
    sensors = Sensors(dict(TRACE_NOISE if noise is None else noise), seed)
    sim = Simulator("cvodes", dt_out=dt_sim)
    out = []
    for name, (sched, duration) in experiments.items():
        exp = sim.simulate(sched, duration, initial_state(params), params).to_experiment(name)
        exp = exp.decimated(decimate)
        exp.signals = {k: np.asarray(v, float) for k, v in sensors.measure(exp.signals).items()}
        exp.x0 = None
        out.append(exp)
    return out


def synthetic_traces(params: ParameterSet, experiments: Mapping[str, tuple[ValveSchedule, float]],
                     dt_sim: float = 1e-4, decimate: int = 50,
                     noise: Mapping[str, float] | None = None,
                     seed: int = 0) -> dict[str, dict[str, FloatArray]]:
    """Trace dict (as :func:`pam_casadi.data.load_traces` returns) of
    :func:`synthetic_experiments`."""
    exps = synthetic_experiments(params, experiments, dt_sim, decimate, noise, seed)
    return {e.name: {k: np.asarray(v) for k, v in e.columns().items() if k != "experiment"}
            for e in exps}


def synthetic_steady_table(params: ParameterSet, t_open: ArrayLike | None = None,
                           noise: Mapping[str, float] | None = None, seed: int = 0,
                           p_initial_kpa: float = 548.0) -> dict[str, FloatArray]:
    """Steady-state table of noisy settled values for exhausts of muscle 2."""
    noise = dict(STEADY_NOISE if noise is None else noise)
    rng = np.random.default_rng(seed)
    t_open = np.round(np.arange(0.1, 1.55, 0.1), 10) if t_open is None else np.asarray(t_open)
    n = len(t_open)
    table = {"t_open_s": t_open, "p1_initial_kpa": np.full(n, p_initial_kpa),
             "p2_initial_kpa": np.full(n, p_initial_kpa)}
    for c in STEADY_NOISE:
        table[c] = np.zeros(n)
    pred = predict_steady_table(table, params)
    for c, s in noise.items():
        table[c] = pred[c] + s * rng.standard_normal(n)
    return table
