"""``pam identify`` / ``pam predict``: data in, held-out split, fit, report, files out."""

import numpy as np

from pam_casadi.data import STEADY_COLUMNS, TRACE_COLUMNS, load_steady_table, load_traces, \
    write_csv
from pam_casadi.errors import DataError, PamError
from pam_casadi.io import check_writable, write_text_safely
from pam_casadi.paths import data_file

from identification.datasets import STEADY_SIGMA, TRACE_SIGMA, TRACE_SIGNALS, SteadyData, TraceData
from identification.fit import fit
from identification.problem import resolve_free
from identification.report import (format_report, match_reference, steady_plot, steady_scores,
                     trace_plot, trace_scores)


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


def identify(nominal, steady=None, traces=None, free=None, force_poly="correction",
             holdout=None, kfold=None, sigma=None, steady_weight=1.0, traces_weight=1.0,
             n_starts=5, seed=0, max_nfev=60, decimate=1, out=None, report=None, plot=None,
             force=False, echo=print, method="single", ms_interval=0.1):
    """Fit, validate on held-out data, write the parameter JSON and report.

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
    sig = _parse_sigma(sigma)
    free_names = resolve_free(free, force_poly)
    table = load_steady_table(steady, allow_missing=True) if steady else None
    trace_dict = load_traces(traces) if traces else {}
    n_rows = len(table["t_open_s"]) if table else 0
    hold_rows, hold_exps = parse_holdout(holdout, steady, n_rows, traces, list(trace_dict))
    train_rows = np.setdiff1d(np.arange(n_rows), hold_rows)
    datasets, held = [], {}
    if table is not None:
        if train_rows.size == 0:
            raise PamError(f"{steady}: every row is held out; nothing left to fit")
        sd = SteadyData(table, train_rows, {**STEADY_SIGMA, **{k: v for k, v in sig.items()
                                                               if k in STEADY_SIGMA}},
                        steady_weight)
        datasets.append(sd)
    if trace_dict:
        td_all = TraceData.from_traces(trace_dict, nominal, traces, decimate)
        td_all.sigma.update({k: v for k, v in sig.items() if k in TRACE_SIGMA})
        td_all.weight = traces_weight
        train_exps = [n for n in td_all.names() if n not in hold_exps]
        if not train_exps:
            raise PamError(f"{traces}: every experiment is held out; nothing left to fit")
        datasets.append(td_all.subset(train_exps))
        held["traces"] = td_all.subset(hold_exps) if hold_exps else None
    n_val = len(train_rows)
    echo(f"Fitting {len(free_names)} parameters ({', '.join(free_names)}) to "
         + (f"{n_val} steady rows" if table is not None else "")
         + (" and " if table is not None and trace_dict else "")
         + (f"{len(datasets[-1].experiments)} trace experiments" if trace_dict else "")
         + f", {n_starts} start(s) ...")
    if method == "multiple" and not trace_dict:
        raise PamError("--method multiple needs --traces (steady rows are single intervals)")
    result = fit(datasets, nominal, free_names, n_starts=n_starts, seed=seed,
                 max_nfev=max_nfev, progress=echo, method=method, ms_interval=ms_interval)
    scores = {}
    if table is not None:
        ref = None
        try:
            ref = match_reference(table, load_steady_table(data_file("table4_paper_model.csv")))
        except (DataError, FileNotFoundError):
            pass
        tr_sc, pred = steady_scores(table, result.params, train_rows, ref)
        ho_sc, _ = steady_scores(table, result.params, hold_rows, ref)
        scores["steady"] = {"train": tr_sc, "holdout": ho_sc}
        if plot:
            steady_plot(table, pred, train_rows, hold_rows, plot)
    if trace_dict:
        dx0 = result.extra.get("x0_offsets")
        tr_sc, _ = trace_scores(datasets[-1], result.params, dx0)
        ho = held.get("traces")
        ho_sc = trace_scores(ho, result.params)[0] if ho is not None else None
        scores["traces"] = {"train": tr_sc, "holdout": ho_sc,
                            "holdout_experiments": hold_exps}
        if kfold:
            scores["traces"]["kfold"] = _kfold(td_all, nominal, free_names, kfold, seed,
                                               max_nfev, echo)
        if plot and table is None:
            trace_plot(datasets[-1], ho, result.params, plot, dx0)
    record = {"free": free_names, "force_poly": force_poly, "method": method,
              "data": {"steady": str(steady) if steady else None,
                       "traces": str(traces) if traces else None,
                       "steady_train_rows": [int(r) + 1 for r in train_rows],
                       "steady_holdout_rows": [int(r) + 1 for r in hold_rows],
                       "trace_holdout_experiments": hold_exps,
                       "sigma": {**(datasets[0].sigma if datasets else {})},
                       "weights": {"steady": steady_weight, "traces": traces_weight}},
              "fit": result.summary(), "uncertainty": result.uncertainty, "scores": scores}
    params = result.params
    params.meta = {"identification": record}
    text = format_report(result, scores)
    echo("")
    echo(text)
    if out:
        params.save(out, force=force)
        echo(f"wrote {out}")
    if report:
        write_text_safely(report, text, force=force)
        echo(f"wrote {report}")
    return params, record


def _kfold(td, nominal, free, k, seed, max_nfev, echo):
    names = td.names()
    if k < 2 or k > len(names):
        raise PamError(f"--kfold {k}: needs 2 <= K <= number of experiments ({len(names)})")
    folds = [names[i::k] for i in range(k)]
    out = []
    for i, fold in enumerate(folds):
        echo(f"  fold {i + 1}/{k}: holding out {', '.join(fold)}")
        train = td.subset([n for n in names if n not in fold])
        res = fit([train], nominal, free, n_starts=1, seed=seed, max_nfev=max_nfev,
                  progress=None)
        out.append({"holdout": fold, "rmse": trace_scores(td.subset(fold), res.params)[0]["pooled"]})
    mean = {c: float(np.mean([f["rmse"][c] for f in out if f["rmse"][c] is not None]))
            if any(f["rmse"][c] is not None for f in out) else None for c in TRACE_SIGNALS}
    return {"folds": out, "mean_holdout_rmse": mean}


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
    td = TraceData.from_traces(trace_dict, params, traces)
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
