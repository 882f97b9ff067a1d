"""``pam identify`` / ``pam predict``: data in, held-out split, fit, report, files out."""

import numpy as np

from pam_casadi.data import STEADY_COLUMNS, TRACE_COLUMNS, load_steady_table, load_traces, \
    write_csv
from pam_casadi.errors import DataError, PamError
from pam_casadi.io import check_writable, write_text_safely
from pam_casadi.paths import data_file

from pam_casadi.experiment import experiments_from_traces
from pam_casadi.model import ActuatorModel

from identification import FitSettings, IdentifySettings, TraceData, identify as fit_model
from identification.datasets import STEADY_SIGMA, TRACE_SIGMA, TRACE_SIGNALS
from identification.problem import resolve_free
from identification.report import match_reference, steady_plot, trace_plot


def parse_holdout(spec, steady_path=None, n_rows=0, trace_path=None, experiments=()):
    """Held-out steady rows (0-based) and trace experiments from a ``--holdout`` string.

    ``None``: the default, even rows of a steady table (T0 = 0.2, 0.4, ... for Table 3)
    and no experiment. ``"none"``: nothing held out. Otherwise a comma list of 1-based row
    numbers, the words ``even``/``odd`` (rows), and experiment names.
    """
    if spec is None:
        return np.arange(1, n_rows, 2), []
    rows, exps = set(), []
    for tok in (t.strip() for t in spec.split(",")):
        if not tok or tok == "none":
            continue
        if tok in ("even", "odd"):
            rows |= set(range(1 if tok == "even" else 0, n_rows, 2))
        elif tok.isdigit():
            k = int(tok)
            if not steady_path:
                raise PamError(f"--holdout names row {k}, but no --steady table is given")
            if not 1 <= k <= n_rows:
                raise DataError(steady_path, f"--holdout names row {k}, which does not exist "
                                f"(the table has rows 1-{n_rows})")
            rows.add(k - 1)
        else:
            if tok not in experiments:
                where = trace_path or "--traces"
                raise DataError(where, f"--holdout names experiment '{tok}', which is not in "
                                f"the file (experiments: {', '.join(experiments) or 'none'})")
            exps.append(tok)
    return np.array(sorted(rows), int), exps


def _parse_sigma(spec):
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


def _settings(force_poly, sigma, steady_weight, traces_weight, n_starts, seed, max_nfev,
              decimate, method, ms_interval, kfold):
    fit_settings = FitSettings(n_starts=n_starts, seed=seed, max_nfev=max_nfev, method=method,
                               ms_interval=ms_interval)
    try:
        return IdentifySettings(fit_settings, force_poly, _parse_sigma(sigma), steady_weight,
                                traces_weight, decimate, kfold).validate()
    except ValueError as e:
        raise PamError(str(e)) from None


def _reference(table):
    """The paper's model (Table 4) aligned with ``table``, or None if it is unavailable."""
    try:
        return match_reference(table, load_steady_table(data_file("table4_paper_model.csv")))
    except (DataError, FileNotFoundError):
        return None


def identify(nominal, steady=None, traces=None, free=None, force_poly="correction",
             holdout=None, kfold=None, sigma=None, steady_weight=1.0, traces_weight=1.0,
             n_starts=5, seed=0, max_nfev=60, decimate=1, out=None, report=None, plot=None,
             force=False, echo=print, method="single", ms_interval=0.1):
    """Fit, validate on held-out data, write the parameter JSON and report.

    The file job around :func:`identification.identify`: the keywords are those of
    ``pam identify`` (see ``pam identify --help``).

    Returns
    -------
    (ParameterSet, dict)
        The fitted parameters and the identification record stored in the JSON.
    """
    for path in (out, report, plot):
        if path:
            check_writable(path, force)
    if steady is None and traces is None:
        steady = str(data_file("table3_measured.csv"))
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
    result = fit_model(ActuatorModel(nominal), experiments, free, settings, steady=table,
                       holdout=hold_exps, holdout_rows=hold_rows,
                       reference=_reference(table) if table is not None else None,
                       progress=echo)
    if plot:
        _plot(result, table, plot)
    record = result.to_json()
    record["data"] = {"steady": str(steady) if steady else None,
                      "traces": str(traces) if traces else None, **record["data"]}
    params = result.params
    params.meta = {"identification": record}
    text = result.report()
    echo("")
    echo(text)
    if out:
        params.save(out, force=force)
        echo(f"wrote {out}")
    if report:
        write_text_safely(report, text, force=force)
        echo(f"wrote {report}")
    return params, record


def _plot(result, table, path):
    if table is not None:
        steady_plot(table, result.steady_prediction, result.train_rows, result.holdout_rows,
                    path)
    else:
        trace_plot(result.datasets[-1], result.held, result.params, path,
                   result.fit.extra.get("x0_offsets"))


def predict(params, steady=None, traces=None, out=None, force=False):
    """Predicted final values (steady) or traces (same columns as the input) to ``out``."""
    if (steady is None) == (traces is None):
        raise PamError("give exactly one of --steady TABLE.csv or --traces TRACES.csv")
    check_writable(out, force)
    if steady:
        from pam_casadi.steady import predict_steady_table
        table = load_steady_table(steady, allow_missing=True)
        pred = predict_steady_table(table, params)
        write_csv(out, STEADY_COLUMNS, pred, force=force)
        return pred
    trace_dict = load_traces(traces)
    td = TraceData.from_traces(trace_dict)
    pred = td.predictions(params)
    cols = {c: [] for c in TRACE_COLUMNS}
    for e in td.experiments:
        n = len(e.t_s)
        cols["experiment"] += [e.name] * n
        cols["t_s"] += list(e.t_s)
        v1, v2 = e.schedule.codes_at(e.t_s)
        cols["valve1"] += list(v1)
        cols["valve2"] += list(v2)
        for c in TRACE_SIGNALS:
            cols[c] += list(pred[e.name][c])
    write_csv(out, TRACE_COLUMNS, {k: np.array(v, dtype=object) if k == "experiment"
                                   else np.array(v) for k, v in cols.items()}, force=force)
    return pred
