"""Synthetic plant data: the model with unmodelled effects switched on, plus sensor noise.

Experiments: the paper's exhaust pulses (T0 = 0.1 ... 1.5 s), fill pulses after a deflation
(the paper's Figs. 17-18), and seeded random valve sequences. Output: the trace CSV columns
of ``pam simulate`` and, on request, a steady-state table (exhaust pulses, settled).
"""
from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from pam_casadi.actuator import initial_state
from pam_casadi.data import STEADY_COLUMNS, TRACE_COLUMNS, write_csv
from pam_casadi.effects import PlantEffects, parse_effect
from pam_casadi.errors import PamError
from pam_casadi.experiment import columns_of
from pam_casadi.experiments import exhaust_pulse, experiment_set
from pam_casadi.io import check_writable
from pam_casadi.measurement import Sensors, pressure_reading_kpa
from pam_casadi.simulate import Simulator
from pam_casadi.steady import steady_after_schedule

from ._types import Echo

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from pam_casadi.params import ParameterSet
    from pam_casadi.schedule import ValveSchedule

_log = logging.getLogger(__name__)


def synthesize(params: ParameterSet, effects: PlantEffects,
               experiments: Mapping[str, tuple[ValveSchedule, float]], dt: float = 1e-3,
               noise_deg: float = 0.05, noise_kpa: float = 1.0, noise_n: float = 5.0, seed: int = 0,
               log_level: int = logging.INFO) -> dict[str, Any]:
    """Simulate each experiment on the plant; return trace columns (commands as sent).

    The valve delay and the sensor offsets are parameters of the plant: the actuation and
    sensor edges (:mod:`pam_casadi.measurement`) apply them, so the columns hold the
    commands as sent and the pressures as the sensors read them, with seeded noise. Each
    experiment simulated is logged at ``log_level`` (``logging.DEBUG`` inside a larger job).
    """
    plant = effects.apply_to(params)
    sensors = Sensors({"theta_deg": noise_deg, "p1_kpa": noise_kpa, "p2_kpa": noise_kpa,
                       "force1_n": noise_n, "force2_n": noise_n}, seed)
    sim = Simulator("cvodes", dt_out=dt, hysteresis=effects.needs_hysteresis_states,
                    thermal=effects.needs_thermal_states, line=effects.needs_line_states)
    runs = []
    for i, (name, (sched, duration)) in enumerate(experiments.items()):
        exp = sim.simulate(sched, duration, initial_state(plant), plant).to_experiment(name)
        exp.signals = cast("dict[str, NDArray[np.float64]]", sensors.measure(exp.signals))
        runs.append(exp)
        _log.log(log_level, "  [%d/%d] %s: %d samples", i + 1, len(experiments), name,
                 exp.t_s.size)
    return columns_of(runs)


def _refuse_steady(effects: PlantEffects, advice: str) -> None:
    """A steady table of a plant with hysteresis (path-dependent rest angle) or with the
    air's heat exchange (the steady solver is isothermal) is refused."""
    if effects.needs_hysteresis_states:
        raise PamError("a steady-state table of a plant with hysteresis is not available: "
                       f"its rest angle depends on the path ({advice})")
    if effects.needs_thermal_states:
        raise PamError("a steady-state table of a plant with the thermal effect is not "
                       f"available: the steady-state solver is isothermal ({advice})")


def synthesize_steady(params: ParameterSet, effects: PlantEffects,
                      t_open: Sequence[float] | None = None, noise_deg: float = 0.05,
                      noise_kpa: float = 1.0, seed: int = 0) -> dict[str, Any]:
    """Steady-state table of the plant's exhaust pulses (settled values, noisy).

    Initial and final pressures are what the plant's sensors read (offsets included).
    """
    _refuse_steady(effects, "write traces instead")
    plant = effects.apply_to(params)
    rng = np.random.default_rng(seed + 1)
    times = np.round(np.arange(0.1, 1.55, 0.1), 10) if t_open is None else np.asarray(t_open)
    rows: dict[str, list[float]] = {
        c: [] for c in ("t_open_s", "p1_initial_kpa", "p2_initial_kpa", "p1_final_kpa",
                        "p2_final_kpa", "k2_final_percent", "theta_final_deg")}
    x0 = initial_state(plant)
    for t in times:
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


def read_effects(effects_json: Path | str | None = None,
                 specs: Sequence[str] | None = ()) -> PlantEffects:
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


def synth_command(params: ParameterSet, effects: PlantEffects, kind: str, out: Path | str,
                  steady: Path | str | None = None, n_random: int = 5, duration: float = 2.5,
                  dt: float = 1e-3, noise_deg: float = 0.05, noise_kpa: float = 1.0,
                  noise_n: float = 5.0, seed: int = 0, force: bool = False,
                  echo: Echo = print) -> None:
    """``pam synth``: write the plant's traces (and a steady table) with the given effects."""
    for path in (out, steady):
        if path:
            check_writable(path, force)
    if steady:
        _refuse_steady(effects, "write traces only")
    exps = experiment_set(kind, n_random, seed, duration)
    _log.info("synthesising %d experiments with effects %s (seed %s) ...", len(exps),
              effects.values if effects.values else "none", seed)
    cols = synthesize(params, effects, exps, dt, noise_deg, noise_kpa, noise_n, seed)
    write_csv(out, TRACE_COLUMNS, cols, force=force)
    echo(f"wrote {out}")
    if steady:
        table = synthesize_steady(params, effects, None, noise_deg, noise_kpa, seed)
        write_csv(steady, STEADY_COLUMNS, table, force=force)
        echo(f"wrote {steady}")
