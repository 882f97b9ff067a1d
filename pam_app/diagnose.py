"""``pam diagnose``: read a trace file or steady table, diagnose it
(:func:`identification.diagnosis.diagnose`: baseline, where, which, how far), write the
JSON, report and plots.

Nothing about the data's origin reaches the diagnosis but the file's columns.
"""
from __future__ import annotations

import csv
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from identification.diagnosis import DiagnosisSettings
from identification.diagnosis import diagnose as run_diagnosis
from identification.diagnosis.candidates import parse_candidates
from identification.diagnosis.cases import default_trace_holdout
from pam_casadi.data import load_pressure_series, load_steady_table, load_traces
from pam_casadi.errors import DataError, InputError, PamError
from pam_casadi.experiment import experiments_from_traces
from pam_casadi.io import check_writable, write_text_safely
from pam_casadi.model import ActuatorModel

from ._types import Echo, Record

if TYPE_CHECKING:
    from identification.heat_exchange import Series
    from pam_casadi.params import ParameterSet

_log = logging.getLogger(__name__)


def data_kind(path: Path | str) -> str:
    """``"traces"``, ``"steady"``, or a measured muscle table (``"force_map"``,
    ``"pulses"``, ``"series"``) from the CSV header."""
    try:
        with open(path, newline="") as f:
            for row in csv.reader(f):
                if any(c.strip() for c in row):
                    header = {c.strip() for c in row}
                    break
            else:
                raise DataError(path, "file is empty")
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(path, f"cannot read file: {e}") from None
    if {"experiment", "t_s"} <= header:
        return "traces"
    if "t_open_s" in header:
        return "steady"
    if {"rest_length_m", "p_before_kpa"} <= header:
        return "pulses"
    if {"rest_length_m", "t_s", "pressure_kpa"} <= header and header & {"pulse_ms", "inlet_cmd"}:
        return "series"
    if {"rest_length_m", "pressure_kpa", "force_n"} <= header:
        return "force_map"
    raise DataError(path, "not a trace file (columns experiment, t_s, valve1, valve2, "
                    "signals), a steady-state table (t_open_s, ...), a force map "
                    "(rest_length_m, contraction, pressure_kpa, force_n), a pulse table "
                    "(..., p_before_kpa, p_after_kpa) or a pressure series (..., t_s, "
                    "pulse_ms or inlet_cmd, pressure_kpa)", row=0)


def _holdout(spec: str | None, kind: str, names: Sequence[str], n_rows: int,
             path: Path | str) -> list[str] | list[int]:
    if kind == "traces":
        if len(names) < 2:
            raise DataError(path, f"has {len(names)} experiment(s): a diagnosis needs at "
                            "least two, to hold whole experiments out")
        if spec is None:
            return default_trace_holdout(names)
        hold = [s.strip() for s in spec.split(",") if s.strip()]
        return hold
    if n_rows < 3:
        raise DataError(path, f"has {n_rows} row(s): a diagnosis needs at least three")
    if spec is None:
        return list(range(1, n_rows, 2))  # even rows (1-based): T0 = 0.2, 0.4, ... s
    rows = []
    for tok in (s.strip() for s in spec.split(",") if s.strip()):
        if tok in ("even", "odd"):
            rows += list(range(1 if tok == "even" else 0, n_rows, 2))
        elif tok.isdigit() and 1 <= int(tok) <= n_rows:
            rows.append(int(tok) - 1)
        else:
            raise DataError(path, f"--holdout: '{tok}' is not a row number 1-{n_rows}, "
                            "'even' or 'odd'")
    return sorted(set(rows))


def _plots_dir(path: Path | str | None, force: bool) -> Path | None:
    if path is None:
        return None
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise PamError(f"{p}: exists and is not a folder")
    p.mkdir(parents=True, exist_ok=True)
    for name in PLOT_FILES:
        check_writable(p / name, force)
    return p


PLOT_FILES = ["localization.png", "ranking.png", "responses.png"]


def _series_holdout(spec: str | None, series: Sequence[Series],
                    path: Path | str) -> list[str] | None:
    """``--holdout`` for pressure series: ``L0=<m>``, ``k=<fraction>`` or ``test=<n>``
    (comma-separated, all must hold), or None for the default."""
    if spec is None:
        return None
    keys = {"L0": lambda s: s.rest_length_m, "k": lambda s: s.contraction,
            "test": lambda s: s.test}
    conds = []
    for tok in (t.strip() for t in spec.split(",") if t.strip()):
        name, _, value = tok.partition("=")
        try:
            conds.append((keys[name.strip()], float(value)))
        except (KeyError, ValueError):
            raise DataError(path, f"--holdout: '{tok}' is not L0=<m>, k=<fraction> or "
                            "test=<n>") from None
    hold = [s.label for s in series
            if all(abs(float(f(s)) - v) <= 1e-9 + 1e-6 * abs(v) for f, v in conds)]
    if not hold:
        raise DataError(path, f"--holdout {spec}: no series matches")
    return hold


def _data(data_path: Path | str, kind: str, holdout: str | None) -> dict[str, Any]:
    """Experiments, table or series of the file, and the held-out part."""
    if kind == "series":
        from identification.heat_exchange import prepare
        data = load_pressure_series(data_path)
        series = prepare(data, data_path)
        if len(series) < 2:
            raise DataError(data_path, f"has {len(series)} series that can be fitted: a "
                            "diagnosis needs at least two, to hold whole series out")
        return {"series": (data, series),
                "holdout": _series_holdout(holdout, series, data_path)}
    if kind == "traces":
        experiments = experiments_from_traces(load_traces(data_path))
        return {"experiments": experiments,
                "holdout": _holdout(holdout, kind, [e.name for e in experiments], 0,
                                    data_path)}
    table = load_steady_table(data_path, allow_missing=True)
    return {"steady": table,
            "holdout": _holdout(holdout, kind, [], len(table["t_open_s"]), data_path)}


MEASURED_LOADERS = {"force_map": "load_force_map", "pulses": "load_pulses"}


def _diagnose_measured(kind: str, data_path: Path | str, nominal: ParameterSet,
                       json_out: Path | str | None, report_out: Path | str | None, force: bool,
                       echo: Echo | None, **unused: Any) -> Record:
    """A measured muscle table: its candidate structures, each rest length held out
    (:mod:`identification.diagnosis.measured`)."""
    import pam_casadi.data as data_mod
    from identification.diagnosis.measured import diagnose_measured, markdown
    given = [f"--{k}" for k, v in unused.items() if v]
    if given:
        raise PamError(f"{', '.join(given)} do(es) not apply to a {kind.replace('_', ' ')}: "
                       "its candidates and hold-out (by rest length) are fixed")
    data = getattr(data_mod, MEASURED_LOADERS[kind])(data_path)
    measured = {"pulses": "p_after_kpa", "force_map": "force_n"}[kind]
    if not np.isfinite(data[measured]).any():
        raise DataError(data_path, f"column {measured} has no value: nothing measured to "
                        "diagnose against", column=measured)
    _check_measured(kind, data, data_path)
    echo = echo or (lambda *a: None)
    _log.info("diagnosing %s as a %s (each rest length held out in turn) ...", data_path,
              {"pulses": "pulse table", "force_map": "force map"}[kind])
    result = diagnose_measured(kind, data, nominal)
    text = markdown(result, str(data_path))
    echo(text)
    if json_out:
        write_text_safely(json_out, json.dumps(result, indent=1, default=float) + "\n",
                          force=force)
        echo(f"  wrote {json_out}")
    if report_out:
        write_text_safely(report_out, text, force=force)
        echo(f"  wrote {report_out}")
    return result


def _check_measured(kind: str, data: Record, data_path: Path | str) -> None:
    """What a measured table's diagnosis needs, as a :class:`DataError` naming the file
    and column: pulses from a plateau the rig's constants can be fitted on (a pulse table),
    and at least two rest lengths among them (each is held out in turn)."""
    l0 = np.asarray(data["rest_length_m"], float)
    rows = np.arange(len(l0))
    need = 0
    if kind == "pulses":
        from identification.pulses import (
            FLOW_FORMS,
            MIN_P_BEFORE_KPA,
            VOLUME_LAWS,
            pulses_needed,
            usable_rows,
        )
        rows = usable_rows(data)
        need = max(pulses_needed(law, form) for law in VOLUME_LAWS for form in FLOW_FORMS)
        used = (f"pulse(s) from a plateau of at least {MIN_P_BEFORE_KPA:g} kPa with a rise "
                "(columns p_before_kpa, p_after_kpa)")
        if len(rows) < need:
            raise DataError(data_path, f"{len(rows)} {used}: fitting every volume law and "
                            f"flow form needs at least {need}", column="p_before_kpa")
    lengths = np.unique(l0[rows])
    if len(lengths) < 2:
        raise DataError(data_path, f"one rest length ({lengths[0]:g} m) in the rows used: "
                        "each rest length is held out in turn, so at least two are needed",
                        column="rest_length_m")
    for x in lengths:
        train = int(np.sum(l0[rows] != x))
        if train < need:
            raise DataError(data_path, f"with the rest length {x:g} m held out, {train} "
                            f"{used} remain to fit on; every volume law and flow form "
                            f"needs at least {need}", column="rest_length_m")


def diagnose(data_path: Path | str, nominal: ParameterSet, effects: str | None = None,
             holdout: str | None = None, json_out: Path | str | None = None,
             report_out: Path | str | None = None, plots: Path | str | None = None,
             jobs: int | None = None, decimate: int = 10, free: list[str] | None = None,
             force: bool = False, echo: Echo | None = print, max_effects: int = 3,
             table_rest: str | None = None) -> Record:
    """Run the diagnosis of a data file; write the JSON (and report, plots); return the
    result dict. The file job around :func:`identification.diagnosis.diagnose`
    (``table_rest``: :attr:`~identification.diagnosis.DiagnosisSettings.table_rest`, for
    steady tables only; None: its default)."""
    for p in (json_out, report_out):
        if p:
            check_writable(p, force)
    kind = data_kind(data_path)
    if table_rest is not None and kind != "steady":
        raise InputError(f"{data_path}: --table-rest applies to steady-state tables; this "
                         f"file holds {kind.replace('_', ' ')} data")
    if kind in MEASURED_LOADERS:
        return _diagnose_measured(kind, data_path, nominal, json_out, report_out, force, echo,
                                  effects=effects, holdout=holdout, free=free)
    settings = DiagnosisSettings(parse_candidates(effects), free, jobs, max_effects, decimate,
                                 table_rest=table_rest or "simulated")
    data = _data(data_path, kind, holdout)
    plot_dir = _plots_dir(plots, force)
    try:
        settings.validate()
    except ValueError as e:
        raise PamError(str(e)) from None
    rep = run_diagnosis(ActuatorModel(nominal), settings=settings, source=str(data_path),
                        **data)
    result = rep.to_dict()
    echo = echo or (lambda *a: None)
    if plot_dir is not None:
        rep.write_plots(plot_dir)
        echo(f"  wrote plots to {plot_dir}")
    if json_out:
        write_text_safely(json_out, json.dumps(result, indent=1) + "\n", force=force)
        echo(f"  wrote {json_out}")
    if report_out:
        write_text_safely(report_out, rep.markdown(), force=force)
        echo(f"  wrote {report_out}")
    return result
