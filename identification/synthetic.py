"""Synthetic measurements from known parameters, with seeded sensor noise.

Traces are simulated at the paper's 0.1 ms sampling (CVODES output grid) and decimated;
noise is white and Gaussian with the given standard deviations (defaults: encoder
quantisation of 2500 pulses/rev ~ 0.05 deg, pressure sensors 0.5 % of 600 kPa ~ 3 kPa would
be the datasheet worst case; 1 kPa is used as a typical value).
"""
import numpy as np

from pam_casadi import experiments
from pam_casadi.actuator import initial_state
from pam_casadi.simulate import Simulator
from pam_casadi.steady import predict_steady_table

TRACE_NOISE = {"theta_deg": 0.05, "p1_kpa": 1.0, "p2_kpa": 1.0, "force1_n": 5.0,
               "force2_n": 5.0}
STEADY_NOISE = {"p1_final_kpa": 0.5, "p2_final_kpa": 0.5, "k2_final_percent": 0.05,
                "theta_final_deg": 0.05}


def paper_experiments(t_opens=(0.3, 0.7, 1.1), fills=((0.76, 0.28),), duration=2.5):
    """Named valve schedules: exhaust pulses, and deflate-then-fill (Figs. 17-18), as
    defined once in :mod:`pam_casadi.experiments`."""
    return {**experiments.paper_pulses(t_opens, duration), **experiments.fills(fills)}


def synthetic_traces(params, experiments, dt_sim=1e-4, decimate=50, noise=None, seed=0):
    """Trace dict (as :func:`pam_casadi.data.load_traces` returns) of noisy simulations."""
    noise = dict(TRACE_NOISE if noise is None else noise)
    rng = np.random.default_rng(seed)
    sim = Simulator("cvodes", dt_out=dt_sim)
    out = {}
    for name, (sched, duration) in experiments.items():
        tr = sim.simulate(sched, duration, initial_state(params), params)
        idx = np.arange(0, len(tr.t_s), decimate)
        d = {"t_s": tr.t_s[idx], "valve1": tr.valve1[idx].astype(float),
             "valve2": tr.valve2[idx].astype(float)}
        for c in ("theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n"):
            d[c] = tr.y[c][idx] + noise.get(c, 0.0) * rng.standard_normal(idx.size)
        out[name] = d
    return out


def synthetic_steady_table(params, t_open=None, noise=None, seed=0, p_initial_kpa=548.0):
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
