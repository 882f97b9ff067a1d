"""Withheld-effect trials: synthetic plants whose effect the diagnosis is not told.

The effect library in a seeded random order (trial ``i`` gets ``EFFECT_ORDER[i]``: the first
round's ten effects in their order of seed 2026, then the second round's in an order of
seed 2027, the third's of seed 2028, the fourth's (the supply line) of seed 2029, the
fifth's (the Stribeck friction) of seed 2030, so that adding effects leaves every earlier
trial as it was), its
magnitude drawn by :func:`pam_casadi.effects.draw` from ``default_rng(100 + i)``, the ten
``mix`` experiments of ``pam synth`` at 2 ms with :data:`NOISE`. Used by the tests and by
``benchmarks/bench_diagnosis.py --sweep``, so both run the same trials.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pam_casadi.data import TRACE_COLUMNS, write_csv
from pam_casadi.effects import EFFECTS, PlantEffects, draw

from .synth import experiment_set, synthesize

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet

#: the effect library of the first round, whose trials (order and draws) stay as they were
FIRST_ROUND = ("coulomb_friction", "dead_volume", "force_scale", "hysteresis", "leakage",
               "mounting_asymmetry", "polytropic", "sensor_offset", "supply_droop",
               "valve_delay")
#: the second round's effects, whose trials stay likewise
SECOND_ROUND = ("damping_asymmetry", "thermal")
#: the third round's (the bladder and the static branch difference)
THIRD_ROUND = ("force_hysteresis", "passive_elasticity")
#: the fourth round's (the supply line) and the fifth's (the Stribeck friction)
FOURTH_ROUND = ("supply_line",)
FIFTH_ROUND = ("stribeck_friction",)
EFFECT_ORDER = ([str(e) for e in np.random.default_rng(2026).permutation(sorted(FIRST_ROUND))]
                + [str(e) for e in np.random.default_rng(2027).permutation(
                    sorted(SECOND_ROUND))]
                + [str(e) for e in np.random.default_rng(2028).permutation(
                    sorted(THIRD_ROUND))]
                + [str(e) for e in np.random.default_rng(2029).permutation(
                    sorted(FOURTH_ROUND))]
                + [str(e) for e in np.random.default_rng(2030).permutation(
                    sorted(FIFTH_ROUND))])
assert sorted(EFFECT_ORDER) == sorted(EFFECTS)

#: sensor noise of the trial plants (standard deviations): an encoder of 0.02 deg,
#: pressure transducers of 0.5 kPa (0.1 % of a 0-600 kPa range), force gauges of 2 N
NOISE = {"noise_deg": 0.02, "noise_kpa": 0.5, "noise_n": 2.0}


def trial_effect(i: int) -> tuple[str, list[float]]:
    """``(name, values)`` of trial ``i``."""
    name = EFFECT_ORDER[i]
    return name, draw(name, np.random.default_rng(100 + i))


def write_plant(path: Path | str, params: ParameterSet, effects: dict[str, list[float]],
                seed: int) -> Path | str:
    """Write the trace CSV of a plant with ``effects`` (name -> values); only the trace
    columns, so nothing but the data says what is in it."""
    exps = experiment_set("mix", seed=seed)
    cols = synthesize(params, PlantEffects(effects), exps, dt=2e-3, seed=seed,
                      log_level=logging.DEBUG, **NOISE)
    write_csv(path, TRACE_COLUMNS, cols)
    return path
