"""``pam synth-fleet``: a synthetic fleet of actuators, one short log a day, some degrading.

Each actuator has its own nominal parameters (a seeded spread around the calibrated set:
damping R, initial contraction k0, valve conductance C, spring K_S, a little joint friction
and tube volume), written as its commissioning parameter file. Every day it logs a short
session (two exhaust pulses, one deflate-then-fill, one random valve sequence; 5 ms
samples, sensor noise 0.02 deg / 0.5 kPa / 2 N) simulated by :func:`pam_app.synth.synthesize`
on the plant of that day. Some actuators degrade (:data:`DRIFTS`): leakage growing linearly
from a day on, friction rising, or a step in dead volume after a tube change. The truth
(which actuator drifts in what, from when, and every day's true values) goes to
``truth.json``; the manifest to ``manifest.csv``.
"""
from __future__ import annotations

import datetime
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pam_casadi.data import TRACE_COLUMNS, write_csv
from pam_casadi.effects import PlantEffects
from pam_casadi.errors import PamError
from pam_casadi.experiments import fills, paper_pulses, random_sequences
from pam_casadi.io import write_text_safely
from pam_casadi.params import default_parameters
from pam_casadi.progress import progress

from ._types import Echo
from .synth import synthesize

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet
    from pam_casadi.schedule import ValveSchedule

_log = logging.getLogger(__name__)

#: The degradations a synthetic actuator may suffer: kind -> (parameter, description).
DRIFTS = {"leakage": ("leak_C_m3_per_s_pa", "leak conductance growing linearly from a day on"),
          "friction": ("friction_nm", "joint friction rising linearly from a day on"),
          "tube_change": ("dead_volume_m3", "dead volume stepping up after a tube change")}
START_DATE = datetime.date(2026, 3, 2)
NOISE = {"noise_deg": 0.02, "noise_kpa": 0.5, "noise_n": 2.0}
SAMPLE_S = 5e-3


def daily_log(seed: int) -> dict[str, tuple[ValveSchedule, float]]:
    """One day's session: ``{name: (schedule, duration)}`` (the experiments' one
    definitions in :mod:`pam_casadi.experiments`)."""
    return {**paper_pulses((0.3, 0.9), duration=2.0), **fills(((0.76, 0.28),)),
            **random_sequences(1, seed=seed)}


def _nominal(base: ParameterSet, rng: np.random.Generator) -> ParameterSet:
    """An actuator's own parameters: a seeded spread around ``base``."""
    return base.replace(
        R_m2s=base["R_m2s"] * (1 + 0.10 * rng.standard_normal()),
        k0=base["k0"] * (1 + 0.02 * rng.standard_normal()),
        C_m3_per_s_pa=base["C_m3_per_s_pa"] * (1 + 0.05 * rng.standard_normal()),
        K_S_N=base["K_S_N"] * (1 + 0.05 * rng.standard_normal()),
        friction_nm=float(rng.uniform(0.05, 0.2)),
        dead_volume_m3=float(rng.uniform(1e-5, 3e-5)))


def _drift_plan(n: int, days: int, rng: np.random.Generator) -> dict[int, dict[str, Any]]:
    """Which actuators drift in what, from which day: up to three, one of each kind."""
    kinds = list(DRIFTS)[:max(0, min(3, n // 2))]
    who = rng.permutation(n)[:len(kinds)]
    plan = {}
    for i, kind in zip(who, kinds):
        onset = int(rng.integers(1, max(2, days - 2)))  # at least two days after it
        if kind == "leakage":
            total = float(rng.uniform(1.0e-11, 2.0e-11))  # at the last day
            plan[int(i)] = dict(kind=kind, onset=onset, per_day=total / (days - 1 - onset))
        elif kind == "friction":
            total = float(rng.uniform(0.4, 0.8))
            plan[int(i)] = dict(kind=kind, onset=onset, per_day=total / (days - 1 - onset))
        else:
            onset = max(2, min(onset, days - 2))  # two days either side of the change
            plan[int(i)] = dict(kind=kind, onset=onset, step=float(rng.uniform(4e-5, 8e-5)))
    return plan


def _value_on(nominal: ParameterSet, drift: Mapping[str, Any], day: int) -> float:
    """The drifting parameter's true value on ``day`` (0-based)."""
    name = DRIFTS[drift["kind"]][0]
    if drift["kind"] == "tube_change":
        return nominal[name] + (drift["step"] if day >= drift["onset"] else 0.0)
    return nominal[name] + drift["per_day"] * max(0, day - drift["onset"])


def synth_fleet(out: Path | str, n_actuators: int = 6, days: int = 5, seed: int = 0,
                force: bool = False, echo: Echo = print) -> dict[str, Any]:
    """Write ``out/manifest.csv``, ``out/truth.json``, ``out/params/*.json``, ``out/data/*.csv``.

    Returns
    -------
    dict
        The truth (as written to ``truth.json``).
    """
    if n_actuators < 1 or days < 3:
        raise PamError("a synthetic fleet needs at least 1 actuator and 3 days (a trend "
                       "needs three points)")
    out = Path(out)
    manifest = out / "manifest.csv"
    if out.exists() and any(out.iterdir()) and not force:
        raise PamError(f"{out}: exists and is not empty; not overwritten (pass --force)")
    rng = np.random.default_rng(seed)
    base = default_parameters()
    noms = [_nominal(base, rng) for _ in range(n_actuators)]
    drifts = _drift_plan(n_actuators, days, rng)
    truth: dict[str, Any] = {"seed": seed, "days": days, "start_date": START_DATE.isoformat(),
             "sample_s": SAMPLE_S, "noise": NOISE, "actuators": {}}
    lines = ["actuator,date,data,params"]
    for i, nom in progress(enumerate(noms), total=len(noms), desc="synthetic actuators",
                           logger=_log, unit="actuator"):
        name = f"A{i + 1:02d}"
        nom.save(out / "params" / f"{name}.json", force=True)
        d = drifts.get(i)
        rec: dict[str, Any] = {
            "nominal": {k: nom[k] for k in ("R_m2s", "k0", "C_m3_per_s_pa", "K_S_N",
                                            "friction_nm", "dead_volume_m3",
                                            "leak_C_m3_per_s_pa")},
            "drifts": [], "by_date": {}}
        if d:
            date0 = START_DATE + datetime.timedelta(days=d["onset"])
            rec["drifts"].append({"parameter": DRIFTS[d["kind"]][0], "kind": d["kind"],
                                  "description": DRIFTS[d["kind"]][1], "from_day": d["onset"],
                                  "from_date": date0.isoformat(),
                                  **{k: v for k, v in d.items() if k in ("per_day", "step")}})
        for day in range(days):
            date = START_DATE + datetime.timedelta(days=day)
            plant = nom.replace(**{DRIFTS[d["kind"]][0]: _value_on(nom, d, day)}) if d else nom
            rec["by_date"][date.isoformat()] = {k: plant[k] for k in rec["nominal"]}
            s = seed * 100003 + i * 1009 + day
            cols = synthesize(plant, PlantEffects({}), daily_log(s), dt=SAMPLE_S, seed=s,
                              log_level=logging.DEBUG, **NOISE)
            rel = f"data/{name}_{date.isoformat()}.csv"
            write_csv(out / rel, TRACE_COLUMNS, cols, force=True)
            lines.append(f"{name},{date.isoformat()},{rel},params/{name}.json")
        truth["actuators"][name] = rec
        _log.info("  %s: %d days%s", name, days,
                  f", {d['kind']} from day {d['onset']}" if d else "")
    write_text_safely(out / "truth.json", json.dumps(truth, indent=1) + "\n", force=True)
    write_text_safely(manifest, "\n".join(lines) + "\n", force=True)
    echo(f"wrote {manifest} ({n_actuators} actuators x {days} days) and {out / 'truth.json'}")
    return truth
