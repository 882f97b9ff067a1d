"""Synthetic plant data: the model with unmodelled effects switched on, plus sensor noise.

Experiments: the paper's exhaust pulses (T0 = 0.1 ... 1.5 s), fill pulses after a deflation
(the paper's Figs. 17-18), and seeded random valve sequences. Output: the trace CSV columns
of ``pam simulate`` and, on request, a steady-state table (exhaust pulses, settled).
"""
import numpy as np

from .actuator import initial_state
from .schedule import ValveSchedule
from .simulate import Simulator
from .steady import steady_after_schedule


def experiment_set(kind="paper", n_random=5, seed=0, duration=2.5):
    """Named ``(schedule, duration)`` pairs.

    ``kind``: ``paper`` (the 15 exhaust pulses), ``fills`` (the two deflate-then-fill
    tests), ``random`` (``n_random`` seeded sequences), ``all``, or ``mix``: ten
    experiments for a diagnosis, five exhaust pulses (T0 = 0.1, 0.4, 0.7, 1.0, 1.3 s),
    both fills and three random sequences.
    """
    exps = {}
    if kind == "mix":
        exps.update({k: v for k, v in experiment_set("paper", duration=duration).items()
                     if k in ("exhaust_0.1", "exhaust_0.4", "exhaust_0.7", "exhaust_1",
                              "exhaust_1.3")})
        exps.update(experiment_set("fills", duration=duration))
        exps.update(experiment_set("random", 3, seed, duration))
        return exps
    if kind in ("paper", "all"):
        for t in np.round(np.arange(0.1, 1.55, 0.1), 10):
            exps[f"exhaust_{t:g}"] = (ValveSchedule.pulse(float(t)), duration)
    if kind in ("fills", "all"):
        for t_def, t_inf in ((0.76, 0.28), (0.92, 0.16)):
            exps[f"deflate_{t_def:g}_fill_{t_inf:g}"] = (
                ValveSchedule([0.0, t_def, 1.5, 1.5 + t_inf], [0, 0, 0, 0], [-1, 0, 1, 0]),
                1.5 + t_inf + 1.5)
    if kind in ("random", "all"):
        rng = np.random.default_rng(seed)
        for i in range(n_random):
            n = int(rng.integers(2, 6))
            t = np.r_[0.0, np.sort(rng.uniform(0.05, 1.2, n - 1))]
            t = np.unique(np.round(t, 2))
            v1, v2 = rng.integers(-1, 2, t.size), rng.integers(-1, 2, t.size)
            t_hold = round(float(t[-1] + rng.uniform(0.1, 0.4)), 2)
            exps[f"random_{i + 1}"] = (ValveSchedule(np.r_[t, t_hold], np.r_[v1, 0],
                                                     np.r_[v2, 0]), t_hold + 1.5)
    if not exps:
        raise ValueError("kind must be paper, fills, random, all or mix")
    return exps


def synthesize(params, effects, experiments, dt=1e-3, noise_deg=0.05, noise_kpa=1.0,
               noise_n=5.0, seed=0, progress=print):
    """Simulate each experiment on the plant; return trace columns (commands as sent)."""
    plant = effects.apply_to(params)
    rng = np.random.default_rng(seed)
    sim = Simulator("cvodes", dt_out=dt, hysteresis=effects.needs_hysteresis_states)
    cols = {c: [] for c in ("experiment", "t_s", "valve1", "valve2", "theta_deg", "p1_kpa",
                            "p2_kpa", "force1_n", "force2_n")}
    for i, (name, (sched, duration)) in enumerate(experiments.items()):
        # valve delay and sensor offsets are parameters of the plant: the trace holds the
        # commands as sent and the pressures as the sensors read them
        tr = sim.simulate(sched, duration, initial_state(plant), plant)
        v1, v2 = tr.valve1, tr.valve2
        n = len(tr.t_s)
        cols["experiment"] += [name] * n
        cols["t_s"] += list(tr.t_s)
        cols["valve1"] += list(v1)
        cols["valve2"] += list(v2)
        cols["theta_deg"] += list(tr.y["theta_deg"] + noise_deg * rng.standard_normal(n))
        cols["p1_kpa"] += list(tr.y["p1_kpa"] + noise_kpa * rng.standard_normal(n))
        cols["p2_kpa"] += list(tr.y["p2_kpa"] + noise_kpa * rng.standard_normal(n))
        cols["force1_n"] += list(tr.y["force1_n"] + noise_n * rng.standard_normal(n))
        cols["force2_n"] += list(tr.y["force2_n"] + noise_n * rng.standard_normal(n))
        if progress:
            progress(f"  [{i + 1}/{len(experiments)}] {name}: {n} samples")
    return {k: (np.array(v, dtype=object) if k == "experiment" else np.array(v))
            for k, v in cols.items()}


def synthesize_steady(params, effects, t_open=None, noise_deg=0.05, noise_kpa=1.0, seed=0):
    """Steady-state table of the plant's exhaust pulses (settled values, noisy)."""
    if effects.needs_hysteresis_states:
        from .errors import PamError
        raise PamError("a steady-state table of a plant with hysteresis is not available: "
                       "its rest angle depends on the path (write traces instead)")
    plant = effects.apply_to(params)
    off1, off2 = plant["p1_sensor_offset_pa"] / 1e3, plant["p2_sensor_offset_pa"] / 1e3
    rng = np.random.default_rng(seed + 1)
    t_open = np.round(np.arange(0.1, 1.55, 0.1), 10) if t_open is None else np.asarray(t_open)
    rows = {c: [] for c in ("t_open_s", "p1_initial_kpa", "p2_initial_kpa", "p1_final_kpa",
                            "p2_final_kpa", "k2_final_percent", "theta_final_deg")}
    x0 = initial_state(plant)
    for t in t_open:
        # a delayed pulse starts late but lasts as long; the readings carry the offsets
        r = steady_after_schedule(ValveSchedule.pulse(float(t)), plant, x0)
        rows["t_open_s"].append(float(t))
        rows["p1_initial_kpa"].append(548.0 + off1)
        rows["p2_initial_kpa"].append(548.0 + off2)
        rows["p1_final_kpa"].append(r["p1_final_kpa"] + noise_kpa * rng.standard_normal())
        rows["p2_final_kpa"].append(r["p2_final_kpa"] + noise_kpa * rng.standard_normal())
        rows["k2_final_percent"].append(r["k2_final_percent"])
        rows["theta_final_deg"].append(r["theta_final_deg"] + noise_deg * rng.standard_normal())
    return {k: np.array(v) for k, v in rows.items()}
