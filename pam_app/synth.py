"""Synthetic plant data: the model with unmodelled effects switched on, plus sensor noise.

Experiments: the paper's exhaust pulses (T0 = 0.1 ... 1.5 s), fill pulses after a deflation
(the paper's Figs. 17-18), and seeded random valve sequences. Output: the trace CSV columns
of ``pam simulate`` and, on request, a steady-state table (exhaust pulses, settled).
"""
import numpy as np

from pam_casadi.actuator import initial_state
from pam_casadi.data import STEADY_COLUMNS, TRACE_COLUMNS, write_csv
from pam_casadi.effects import PlantEffects, parse_effect
from pam_casadi.errors import PamError
from pam_casadi.io import check_writable
from pam_casadi.experiment import columns_of
from pam_casadi.experiments import exhaust_pulse, experiment_set  # noqa: F401 (re-exported)
from pam_casadi.measurement import Sensors, pressure_reading_kpa
from pam_casadi.simulate import Simulator
from pam_casadi.steady import steady_after_schedule


def synthesize(params, effects, experiments, dt=1e-3, noise_deg=0.05, noise_kpa=1.0,
               noise_n=5.0, seed=0, progress=print):
    """Simulate each experiment on the plant; return trace columns (commands as sent).

    The valve delay and the sensor offsets are parameters of the plant: the actuation and
    sensor edges (:mod:`pam_casadi.measurement`) apply them, so the columns hold the
    commands as sent and the pressures as the sensors read them, with seeded noise.
    """
    plant = effects.apply_to(params)
    sensors = Sensors({"theta_deg": noise_deg, "p1_kpa": noise_kpa, "p2_kpa": noise_kpa,
                       "force1_n": noise_n, "force2_n": noise_n}, seed)
    sim = Simulator("cvodes", dt_out=dt, hysteresis=effects.needs_hysteresis_states,
                    thermal=effects.needs_thermal_states, line=effects.needs_line_states)
    runs = []
    for i, (name, (sched, duration)) in enumerate(experiments.items()):
        exp = sim.simulate(sched, duration, initial_state(plant), plant).to_experiment(name)
        exp.signals = sensors.measure(exp.signals)
        runs.append(exp)
        if progress:
            progress(f"  [{i + 1}/{len(experiments)}] {name}: {exp.t_s.size} samples")
    return columns_of(runs)


def _refuse_steady(effects, advice):
    """A steady table of a plant with hysteresis (path-dependent rest angle) or with the
    air's heat exchange (the steady solver is isothermal) is refused."""
    if effects.needs_hysteresis_states:
        raise PamError("a steady-state table of a plant with hysteresis is not available: "
                       f"its rest angle depends on the path ({advice})")
    if effects.needs_thermal_states:
        raise PamError("a steady-state table of a plant with the thermal effect is not "
                       f"available: the steady-state solver is isothermal ({advice})")


def synthesize_steady(params, effects, t_open=None, noise_deg=0.05, noise_kpa=1.0, seed=0):
    """Steady-state table of the plant's exhaust pulses (settled values, noisy).

    Initial and final pressures are what the plant's sensors read (offsets included).
    """
    _refuse_steady(effects, "write traces instead")
    plant = effects.apply_to(params)
    rng = np.random.default_rng(seed + 1)
    t_open = np.round(np.arange(0.1, 1.55, 0.1), 10) if t_open is None else np.asarray(t_open)
    rows = {c: [] for c in ("t_open_s", "p1_initial_kpa", "p2_initial_kpa", "p1_final_kpa",
                            "p2_final_kpa", "k2_final_percent", "theta_final_deg")}
    x0 = initial_state(plant)
    for t in t_open:
        # a delayed pulse starts late but lasts as long
        r = steady_after_schedule(exhaust_pulse(float(t))[0], plant, x0)
        rows["t_open_s"].append(float(t))
        rows["p1_initial_kpa"].append(float(pressure_reading_kpa(x0[2], plant, 1)))
        rows["p2_initial_kpa"].append(float(pressure_reading_kpa(x0[3], plant, 2)))
        rows["p1_final_kpa"].append(r["p1_final_kpa"] + noise_kpa * rng.standard_normal())
        rows["p2_final_kpa"].append(r["p2_final_kpa"] + noise_kpa * rng.standard_normal())
        rows["k2_final_percent"].append(r["k2_final_percent"])
        rows["theta_final_deg"].append(r["theta_final_deg"] + noise_deg * rng.standard_normal())
    return {k: np.array(v) for k, v in rows.items()}


def read_effects(effects_json=None, specs=()):
    """Effects from a JSON file ``{"NAME": value or [values]}`` and ``NAME=V[,V]`` specs
    (later ones win); each checked against its physical range.

    Returns
    -------
    PlantEffects
    """
    import json
    values = {}
    if effects_json:
        try:
            with open(effects_json) as f:
                d = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            raise PamError(f"{effects_json}: cannot read effects JSON: {e}") from None
        if not isinstance(d, dict):
            raise PamError(f"{effects_json}: expected an object NAME: value or [values]")
        for k, v in d.items():
            vals = v if isinstance(v, list) else [v]
            name, vv = parse_effect(f"{k}=" + ",".join(str(x) for x in vals))
            values[name] = vv
    for spec in specs or []:
        name, vv = parse_effect(spec)
        values[name] = vv
    return PlantEffects(values)


def synth_command(params, effects, kind, out, steady=None, n_random=5, duration=2.5, dt=1e-3,
                  noise_deg=0.05, noise_kpa=1.0, noise_n=5.0, seed=0, force=False,
                  echo=print):
    """``pam synth``: write the plant's traces (and a steady table) with the given effects."""
    for path in (out, steady):
        if path:
            check_writable(path, force)
    if steady:
        _refuse_steady(effects, "write traces only")
    exps = experiment_set(kind, n_random, seed, duration)
    echo(f"synthesising {len(exps)} experiments with effects "
         f"{effects.values if effects.values else 'none'} (seed {seed}) ...")
    cols = synthesize(params, effects, exps, dt, noise_deg, noise_kpa, noise_n, seed,
                      progress=echo)
    write_csv(out, TRACE_COLUMNS, cols, force=force)
    echo(f"wrote {out}")
    if steady:
        table = synthesize_steady(params, effects, None, noise_deg, noise_kpa, seed)
        write_csv(steady, STEADY_COLUMNS, table, force=force)
        echo(f"wrote {steady}")
