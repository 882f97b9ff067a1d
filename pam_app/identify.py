"""``pam identify`` / ``pam predict``: data in, held-out split, fit, report, files out."""
from __future__ import annotations

import logging
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from identification import FitSettings, IdentifySettings, TraceData
from identification import identify as fit_model
from identification.datasets import STEADY_SIGMA, TRACE_SIGMA, TRACE_SIGNALS
from identification.problem import resolve_free
from identification.report import match_reference, steady_plot, trace_plot
from pam_casadi.data import STEADY_COLUMNS, TRACE_COLUMNS, load_steady_table, load_traces, write_csv
from pam_casadi.errors import DataError, PamError, SolverError
from pam_casadi.experiment import experiments_from_traces
from pam_casadi.io import check_writable, write_text_safely
from pam_casadi.model import ActuatorModel
from pam_casadi.paths import data_file

from ._types import Echo, Record

if TYPE_CHECKING:
    from identification import Identification
    from identification.force_map import ForceMapResult
    from pam_casadi.experiment import Experiment
    from pam_casadi.params import ParameterSet

FloatArray: TypeAlias = NDArray[np.float64]
#: A table as :mod:`pam_casadi.data` reads it: column name -> values (``_header``: the
#: file's columns in its order).
Columns: TypeAlias = dict[str, Any]

_log = logging.getLogger(__name__)


def parse_holdout(spec: str | None, steady_path: Path | str | None = None, n_rows: int = 0,
                  trace_path: Path | str | None = None,
                  experiments: Sequence[str] = ()) -> tuple[NDArray[np.int_], list[str]]:
    """Held-out steady rows (0-based) and trace experiments from a ``--holdout`` string.

    ``None``: the default, even rows of a steady table (T0 = 0.2, 0.4, ... for Table 3)
    and no experiment. ``"none"``: nothing held out. Otherwise a comma list of 1-based row
    numbers or ranges (``11-15``), the words ``even``/``odd`` (rows), and experiment names.
    """
    if spec is None:
        return np.arange(1, n_rows, 2), []
    rows, exps = set(), []
    for tok in (t.strip() for t in spec.split(",")):
        if not tok or tok == "none":
            continue
        if tok in ("even", "odd"):
            rows |= set(range(1 if tok == "even" else 0, n_rows, 2))
        elif tok.isdigit() or (tok.count("-") == 1 and all(x.strip().isdigit()
                                                           for x in tok.split("-"))):
            a, _, z = tok.partition("-")
            first, last = int(a), int(z or a)
            if not steady_path:
                raise PamError(f"--holdout names row(s) {tok}, but no --steady table is given")
            if first > last:
                raise PamError(f"--holdout range {tok}: the first row is after the last")
            for k in (first, last):
                if not 1 <= k <= n_rows:
                    raise DataError(steady_path, f"--holdout names row {k}, which does not "
                                    f"exist (the table has rows 1-{n_rows})")
            rows |= set(range(first - 1, last))
        else:
            if tok not in experiments:
                where = trace_path or "--traces"
                raise DataError(where, f"--holdout names experiment '{tok}', which is not in "
                                f"the file (experiments: {', '.join(experiments) or 'none'})")
            exps.append(tok)
    return np.array(sorted(rows), int), exps


def _parse_sigma(spec: str | None) -> dict[str, float]:
    out = {}
    for tok in filter(None, (t.strip() for t in (spec or "").split(","))):
        if "=" not in tok:
            raise PamError(f"--sigma entries look like name=value, got '{tok}'")
        k, v = tok.split("=", 1)
        if k not in STEADY_SIGMA and k not in TRACE_SIGMA:
            raise PamError(f"--sigma: unknown column '{k}'; known: "
                           f"{', '.join(list(STEADY_SIGMA) + list(TRACE_SIGMA))}")
        try:
            out[k] = float(v)
        except ValueError:
            raise PamError(f"--sigma: '{v}' is not a number") from None
        if not out[k] > 0:
            raise PamError(f"--sigma: {k} must be positive")
    return out


def _settings(force_poly: str, sigma: str | None, steady_weight: float, traces_weight: float,
              n_starts: int, seed: int, max_nfev: int, decimate: int, method: str,
              ms_interval: float, kfold: int | None) -> IdentifySettings:
    fit_settings = FitSettings(n_starts=n_starts, seed=seed, max_nfev=max_nfev, method=method,
                               ms_interval=ms_interval)
    try:
        return IdentifySettings(fit_settings, force_poly, _parse_sigma(sigma), steady_weight,
                                traces_weight, decimate, kfold).validate()
    except ValueError as e:
        raise PamError(str(e)) from None


def _reference(table: Columns) -> Columns | None:
    """The paper's model (Table 4) aligned with ``table``, or None if it is unavailable."""
    try:
        return match_reference(table, load_steady_table(data_file("table4_paper_model.csv")))
    except (DataError, FileNotFoundError):
        return None


def identify(nominal: ParameterSet, steady: Path | str | None = None,
             traces: Path | str | None = None, free: Sequence[str] | None = None,
             force_poly: str | None = None, holdout: str | None = None, kfold: int | None = None,
             sigma: str | None = None, steady_weight: float = 1.0, traces_weight: float = 1.0,
             n_starts: int = 5, seed: int = 0, max_nfev: int = 60, decimate: int = 1,
             out: Path | str | None = None, report: Path | str | None = None,
             plot: Path | str | None = None, force: bool = False, echo: Echo = print,
             method: str = "single", ms_interval: float = 0.1,
             select: bool = False) -> tuple[ParameterSet, Record]:
    """Fit, validate on held-out data, write the parameter JSON and report.

    The file job around :func:`identification.identify`: the keywords are those of
    ``pam identify`` (see ``pam identify --help``).

    Returns
    -------
    (ParameterSet, dict)
        The fitted parameters and the identification record stored in the JSON.

    Long on purpose: the keyword adapter between the CLI's options and the object API
    (files in, settings built, outputs written); no logic of its own.
    """
    for path in (out, report, plot):
        if path:
            check_writable(path, force)
    if steady is None and traces is None:
        steady = str(data_file("table3_measured.csv"))
    if force_poly is None:
        # a measured law keeps its shape: the actuator's data determine at most a scale
        # (an explicit force_poly, "correction" included, is the user's choice)
        force_poly = "scale" if nominal["force_law_braid"] > 0.5 else "correction"
    settings = _settings(force_poly, sigma, steady_weight, traces_weight, n_starts, seed,
                         max_nfev, decimate, method, ms_interval, kfold)
    resolve_free(free, force_poly)  # names checked before any file is read
    table = load_steady_table(steady, allow_missing=True) if steady else None
    experiments = experiments_from_traces(load_traces(traces)) if traces else []
    n_rows = len(table["t_open_s"]) if table else 0
    hold_rows, hold_exps = parse_holdout(holdout, steady, n_rows, traces,
                                         [e.name for e in experiments])
    if table is not None and len(hold_rows) >= n_rows:
        raise PamError(f"{steady}: every row is held out; nothing left to fit")
    if experiments and len(set(hold_exps)) >= len(experiments):
        raise PamError(f"{traces}: every experiment is held out; nothing left to fit")
    if method == "multiple" and not experiments:
        raise PamError("--method multiple needs --traces (steady rows are single intervals)")
    selection = None
    if select:
        if table is None:
            raise PamError("--select needs a --steady table (its rows make the folds)")
        if free is not None:
            raise PamError("give --select or --free, not both (--select chooses the free set)")
        from identification.select import select_free_set
        _log.info("Model selection: every candidate free set on every fold ...")
        selection = select_free_set(ActuatorModel(nominal), table, settings)
        echo(selection.report())
        free = selection.free
    result = fit_model(ActuatorModel(nominal), experiments, free, settings, steady=table,
                       holdout=hold_exps, holdout_rows=hold_rows,
                       reference=_reference(table) if table is not None else None)
    extrapolation = None
    if table is not None and n_rows >= 8:
        extrapolation = _extrapolation_check(nominal, experiments, free, settings, table,
                                             echo)
    if plot:
        _plot(result, table, plot)
    record = result.to_dict()
    if extrapolation is not None:
        record["extrapolation"] = extrapolation
    if selection is not None:
        record["selection"] = selection.to_dict()
    record["data"] = {"steady": str(steady) if steady else None,
                      "traces": str(traces) if traces else None, **record["data"]}
    params = result.params
    params.meta = {"identification": record}
    text = result.report()
    if extrapolation is not None:
        text += _extrapolation_text(extrapolation)
    if selection is not None:
        text += "\n" + selection.report()
    echo("")
    echo(text)
    _write_outputs(params, text, out, report, force, echo)
    return params, record


def _write_outputs(params: ParameterSet, text: str, out: Path | str | None,
                   report: Path | str | None, force: bool, echo: Echo) -> None:
    """The fitted parameter file and the Markdown report (each refused if it exists)."""
    if out:
        params.save(out, force=force)
        echo(f"wrote {out}")
    if report:
        write_text_safely(report, text, force=force)
        echo(f"wrote {report}")


def extrapolation_rows(t_open: ArrayLike) -> NDArray[np.int_]:
    """0-based rows of the longer openings held out by the extrapolation check: the
    longest third (Table 3: the 5 longest of 15)."""
    order = np.argsort(np.asarray(t_open, float), kind="stable")
    n_fit = int(round(2 * len(order) / 3))
    return np.sort(order[n_fit:])


def _extrapolation_check(nominal: ParameterSet, experiments: Sequence[Experiment],
                         free: Sequence[str] | None, settings: IdentifySettings, table: Columns,
                         echo: Echo) -> Record:
    """Fit the shorter openings only, predict the longer: held-out RMSE and bounds hit."""
    from identification.report import bounds_hit
    held = extrapolation_rows(table["t_open_s"])
    _log.info("\nExtrapolation check: fitting the %d shortest openings, predicting the %d "
              "longest ...", len(table["t_open_s"]) - len(held), len(held))
    res = fit_model(ActuatorModel(nominal), experiments, free, settings, steady=table,
                    holdout_rows=held, reference=_reference(table), log_level=logging.DEBUG)
    sc = res.scores["steady"]["holdout"]
    return {"holdout_rows": [int(r) + 1 for r in held], "rmse": sc["model"],
            "reference_rmse": sc["reference"], "not_predicted": sc["not_predicted"],
            "why": sc["why"],
            "on_bound": [{"parameter": n, "side": s, "bound": b}
                         for n, s, b in bounds_hit(res.fit)],
            "values": {n: res.params[n] for n in res.free},
            "at_measured_pressures": _at_measured_pressures(res, table, held)}


def _at_measured_pressures(res: Identification, table: Columns, rows: ArrayLike) -> Record | None:
    """Where the extrapolation fit's force law, geometry and K_S alone put the held-out
    rows: their rest angles at the plant's measured final pressures
    (:mod:`identification.static_balance`), against the plant's and the full model's."""
    from identification.static_balance import rest_angles
    from pam_casadi.metrics import rmse
    rows = np.asarray(rows, int)
    try:
        theta, k2 = rest_angles(res.params, table, rows)
    except (RuntimeError, ValueError):  # a diagnostic line: never the fit's failure
        return None
    assert res.steady_prediction is not None  # a fit with a steady table predicts it
    sim = np.asarray(res.steady_prediction["theta_final_deg"], float)[rows]
    ok = np.isfinite(theta) & np.isfinite(sim)  # the rows both predict: one comparison

    def clean(v: float) -> float | None:
        return None if not np.isfinite(v) else float(v)

    return {"rows": [int(r) + 1 for r in rows[ok]],
            "theta_final_deg": clean(rmse(theta[ok], table["theta_final_deg"][rows[ok]])),
            "k2_final_percent": clean(rmse(k2[ok], table["k2_final_percent"][rows[ok]])),
            "model_theta_final_deg": clean(rmse(sim[ok], table["theta_final_deg"][rows[ok]])),
            "theta_vs_model_deg": clean(rmse(theta[ok], sim[ok])),
            "no_rest": [int(r) + 1 for r, v in zip(rows, theta) if not np.isfinite(v)]}


def _extrapolation_text(ex: Mapping[str, Any]) -> str:
    def f(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}"

    lines = ["", "## extrapolation: fitted on the shorter openings, predicting the longer", "",
             f"Held-out rows {ex['holdout_rows']} (1-based).", "",
             "| column | held-out RMSE | paper model, same rows |", "| --- | --- | --- |"]
    for c, v in ex["rmse"].items():
        lines.append(f"| {c} | {f(v)} | {f(ex['reference_rmse'].get(c))} |")
    if ex.get("why"):
        from identification.report import not_predicted_text
        lines.append("\n" + not_predicted_text(ex["why"]))
    mp = ex.get("at_measured_pressures")
    if mp and mp["theta_final_deg"] is not None:
        lines.append(
            f"\nAt the plant's measured final pressures (the force law, geometry and K_S "
            f"alone, no valve or volume law) the same fit puts rows {mp['rows']}' rest "
            f"angle {f(mp['theta_final_deg'])} deg RMSE from the plant's (k2 "
            f"{f(mp['k2_final_percent'])} %; the full simulation "
            f"{f(mp['model_theta_final_deg'])} deg, at its own predicted pressures, "
            f"{f(mp['theta_vs_model_deg'])} deg from the balance's)"
            + (f"; no rest angle at the measured pressures on rows {mp['no_rest']}"
               if mp["no_rest"] else "") + ".")
    if ex["on_bound"]:
        lines.append("\n**Failure of the model structure** in this fit: " + ", ".join(
            f"{b['parameter']} on its {b['side']} bound {b['bound']:g}" for b in ex["on_bound"])
            + ".")
    return "\n".join(lines) + "\n"


def _plot(result: Identification, table: Columns | None, path: Path | str) -> None:
    if table is not None:
        assert result.steady_prediction is not None  # a fit with a steady table predicts it
        steady_plot(table, result.steady_prediction, result.train_rows, result.holdout_rows,
                    path)
    else:
        traces = result.datasets[-1]
        assert isinstance(traces, TraceData)  # without a table the data are traces
        trace_plot(traces, result.held, result.params, path,
                   result.fit.extra.get("x0_offsets"))


def predict(params: ParameterSet, steady: Path | str | None = None,
            traces: Path | str | None = None, out: Path | str | None = None,
            force: bool = False) -> Columns:
    """Predicted final values (steady) or traces (same columns as the input) to ``out``."""
    if (steady is None) == (traces is None):
        raise PamError("give exactly one of --steady TABLE.csv or --traces TRACES.csv")
    if out is None:
        raise PamError("give the output file (--out CSV)")
    check_writable(out, force)
    if steady:
        from pam_casadi.steady import predict_steady_rows
        table = load_steady_table(steady, allow_missing=True)
        pred, failed = predict_steady_rows(table, params)
        reasons = "; ".join(sorted(set(failed.values())))
        if len(failed) == len(table["t_open_s"]):
            raise SolverError(f"steady-state prediction failed on every row: {reasons}")
        if failed:
            print(f"pam predict: rows {sorted(r + 1 for r in failed)} of {steady} (1-based) "
                  f"not predicted with these parameters: {reasons}; their final values are "
                  "left blank", file=sys.stderr)
        write_csv(out, STEADY_COLUMNS, pred, force=force)
        return pred
    assert traces is not None  # exactly one of steady, traces
    trace_dict = load_traces(traces)
    td = TraceData.from_traces(trace_dict)
    by_experiment = td.predictions(params)
    cols: dict[str, list[Any]] = {c: [] for c in TRACE_COLUMNS}
    for e in td.experiments:
        n = len(e.t_s)
        cols["experiment"] += [e.name] * n
        cols["t_s"] += list(e.t_s)
        v1, v2 = e.schedule.codes_at(e.t_s)
        cols["valve1"] += list(v1)
        cols["valve2"] += list(v2)
        for c in TRACE_SIGNALS:
            cols[c] += list(by_experiment[e.name][c])
    write_csv(out, TRACE_COLUMNS, {k: np.array(v, dtype=object) if k == "experiment"
                                   else np.array(v) for k, v in cols.items()}, force=force)
    return by_experiment


# -- measured muscle data: force maps and inlet pulses ------------------------------------

def _with_columns(data: Columns, header: Sequence[str], column: str, values: ArrayLike) -> Columns:
    out = {c: data[c] for c in header}
    out[column] = np.asarray(values, float)
    return out


def identify_force_map(nominal: ParameterSet, path: Path | str, holdout: str | None = "length",
                       law: str = "braid", out: Path | str | None = None,
                       report: Path | str | None = None, plot: Path | str | None = None,
                       force: bool = False,
                       echo: Echo = print) -> tuple[ParameterSet, ForceMapResult]:
    """``pam identify --force-map CSV``: refit both static force laws, validate by held-out
    rest lengths (or contractions), write the parameter file carrying ``law``."""
    from identification.force_map import force_map_plot, refit_force_map
    from pam_casadi.data import load_force_map
    for p in (out, report, plot):
        if p:
            check_writable(p, force)
    data = load_force_map(path)
    res = refit_force_map(data, nominal, holdout or "length", law)
    text = res.report()
    echo(text)
    params = res.params
    params.meta = {"identification": {"force_map": str(path), **res.to_dict()}}
    if plot:
        from identification.force_map import datasheet_law
        force_map_plot(data, {"datasheet": datasheet_law(),
                              "polynomial": res.fits["polynomial"].params,
                              "braid": res.fits["braid"].params}, plot)
        echo(f"wrote {plot}")
    _write_outputs(params, text, out, report, force, echo)
    return params, res


def identify_pulses(nominal: ParameterSet, path: Path | str, law: str | None = None,
                    out: Path | str | None = None, report: Path | str | None = None,
                    force: bool = False, echo: Echo = print,
                    flow_form: str = "iso6358-1") -> tuple[ParameterSet, Record]:
    """``pam identify --pulses CSV``: the rig's inlet conductance, supply pressure, lost
    opening, volume law and valve flow form from the rise per pulse, held out by
    contraction and length."""
    from identification.pulses import format_report, refit_pulses
    from pam_casadi.data import load_pulses
    for p in (out, report):
        if p:
            check_writable(p, force)
    data = load_pulses(path)
    res = refit_pulses(data, nominal, law=law, flow_form=flow_form)
    text = format_report(res)
    echo(text)
    fit = res["fit"]
    params = fit.model.params
    params.meta = {"pulse_rig": fit.model.to_dict(),
                   "identification": {"pulses": str(path), "chosen": res["chosen"],
                                      "values": fit.values, "std_error": fit.std_error,
                                      "on_bound": fit.on_bound, "rmse_kpa": fit.rmse_kpa,
                                      "laws": {n: {b: r[b]["rmse_kpa"]
                                                   for b in ("contraction", "length")}
                                               for n, r in res["laws"].items()}}}
    _write_outputs(params, text, out, report, force, echo)
    return params, res


def identify_series(nominal: ParameterSet, path: Path | str, out: Path | str | None = None,
                    report: Path | str | None = None, plot: Path | str | None = None,
                    force: bool = False, echo: Echo = print) -> tuple[ParameterSet, Record]:
    """``pam identify --series CSV``: the air's heat exchange from raw pressure series
    (isothermal and thermal model, all series and each rest length held out); the file
    written carries the thermal fit's rig constants and ``heat_time_s``."""
    from identification.heat_exchange import format_report, refit_series, series_plot
    from pam_casadi.data import load_pressure_series
    for p in (out, report, plot):
        if p:
            check_writable(p, force)
    data = load_pressure_series(path)
    _log.info("fitting the isothermal and the thermal model to %s (5 fits each) ...", path)
    res = refit_series(data, nominal)
    text = format_report(res)
    echo(text)
    fit = res["fits"]["thermal"]
    params = nominal.replace(**{n: v for n, v in fit.values.items() if n != "t_lost_s"})
    params.meta = {"pulse_rig": {"volume_law": "reference+dead", "t_lost_s":
                                 fit.values["t_lost_s"], "flow_form": "iso6358-2"},
                   "identification": {"series": str(path), "values": fit.values,
                                      "std_error": fit.std_error, "on_bound": fit.on_bound,
                                      "rmse_kpa": {m: f.rmse_kpa for m, f in res["fits"].items()},
                                      "held_out_pooled_kpa": {m: h["pooled"] for m, h in
                                                              res["held_out"].items()},
                                      "plateau_fall": res["drops"]}}
    if plot:
        series_plot(data, res["series"], res["fits"], plot)
        echo(f"wrote {plot}")
    _write_outputs(params, text, out, report, force, echo)
    return params, res


def predict_force_map(params: ParameterSet, path: Path | str, out: Path | str,
                      force: bool = False) -> FloatArray:
    """The input's columns in its order, ``force_n`` = the model's static force."""
    from identification.force_map import predict as predict_force
    from pam_casadi.data import load_force_map
    check_writable(out, force)
    data = load_force_map(path)
    f = predict_force(params, data)
    write_csv(out, data["_header"], _with_columns(data, data["_header"], "force_n", f),
              force=force)
    return f


def predict_pulses(params: ParameterSet, path: Path | str, out: Path | str,
                   force: bool = False) -> FloatArray:
    """The input's columns in its order, ``p_after_kpa`` = the model's pressure after each
    pulse. The rig's volume law and lost opening come from the file's ``pulse_rig`` entry
    (written by ``pam identify --pulses``; default: geometric law, no lost opening)."""
    from identification.pulses import PulseModel
    from pam_casadi.data import load_pulses
    check_writable(out, force)
    data = load_pulses(path)
    rig = params.meta.get("pulse_rig", {}) if isinstance(params.meta, dict) else {}
    model = PulseModel(params, rig.get("volume_law", "geometric"), float(rig.get("t_lost_s", 0.0)),
                       float(rig.get("alpha0_rad", params["braid_alpha0_rad"])),
                       rig.get("flow_form", "iso6358-1"))
    pa = model.predict(data)
    write_csv(out, data["_header"], _with_columns(data, data["_header"], "p_after_kpa", pa),
              force=force)
    return pa
