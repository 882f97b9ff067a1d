"""``pam diagnose``: baseline, where, which, how far (the steps of the module docstrings).

1. *baseline*: the nominal model refitted (:data:`.cases.BASELINE_FREE`) on the training
   part; whole experiments (trace files) or rows (steady tables) are held out.
2. *where*: :mod:`.localize`.
3. *which*: :mod:`.rank` (refit per candidate in parallel, forward selection) and
   :mod:`.sindy` (sparse regression of the residual rates).
4. *how far*: held-out RMSE before and after the selected effects, their parameters with
   95 % intervals, plots.

Nothing about the data's origin reaches the diagnosis but the file's columns.
"""
import csv
import json
import os
import time
from pathlib import Path

import numpy as np

from pam_casadi.data import load_steady_table, load_traces
from pam_casadi.errors import DataError, PamError
from pam_casadi.io import check_writable, write_text_safely

from identification.diagnosis import localize, report, sindy
from identification.diagnosis.candidates import CANDIDATES, applicable, parse_candidates
from identification.diagnosis.cases import BASELINE_FREE, SteadyCase, TraceCase, default_trace_holdout
from identification.diagnosis.rank import Model, effect_parameters, forward_selection


def data_kind(path):
    """``"traces"`` or ``"steady"`` from the CSV header."""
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
    raise DataError(path, "neither a trace file (columns experiment, t_s, valve1, valve2, "
                    "signals) nor a steady-state table (t_open_s, ...)", row=0)


def _holdout(spec, kind, names, n_rows, path):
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


def _plots_dir(path, force):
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


def diagnose(data_path, nominal, effects=None, holdout=None, json_out=None, report_out=None,
             plots=None, jobs=None, decimate=10, free=None, force=False, echo=print,
             max_effects=3):
    """Run the diagnosis; write the JSON (and report, plots); return the result dict."""
    t_begin = time.perf_counter()
    echo = echo or (lambda *a: None)
    for p in (json_out, report_out):
        if p:
            check_writable(p, force)
    names = parse_candidates(effects)
    kind = data_kind(data_path)
    notes = []
    if kind == "traces":
        traces = load_traces(data_path)
        hold = _holdout(holdout, kind, list(traces), 0, data_path)
        case = TraceCase(traces, nominal, hold, str(data_path), decimate)
    else:
        table = load_steady_table(data_path, allow_missing=True)
        n_rows = len(table["t_open_s"])
        hold = _holdout(holdout, kind, [], n_rows, data_path)
        case = SteadyCase(table, hold, str(data_path))
        notes.append("steady-state table: only settled final values, so only effects that "
                     "change where the arm comes to rest can be told apart")
    plot_dir = _plots_dir(plots, force)
    signals = case.signals()
    if not any(s.startswith("p") for s in signals):
        notes.append("no pressure is measured: the diagnosis uses "
                     + ", ".join(signals) + " only, and cannot test sensor offsets")
    cands, skipped = applicable(names, kind, signals)
    if not cands:
        raise PamError("no candidate effect can be tested on these data: "
                       + "; ".join(f"{k}: {v}" for k, v in skipped.items()))
    base_free = list(free) if free else list(BASELINE_FREE[kind])
    clash = [n for c in cands for n in CANDIDATES[c].free if n in base_free]
    if clash:
        raise PamError(f"--free frees effect parameter(s) {sorted(set(clash))}: the baseline "
                       "must leave every candidate's parameters off")
    echo(f"pam diagnose: {data_path} ({kind}); held out: {case.split()['holdout']}")
    echo(f"  baseline: fitting {', '.join(base_free)} ...")
    t0 = time.perf_counter()
    res = case.fit_model(base_free, nominal, max_nfev=80)
    ev = case.evaluate(res.params)
    n_nuis = 3 * len(case.train_names) if kind == "traces" else 0
    baseline = Model([], base_free, res, ev, case.n_train, n_nuis)
    t_base = time.perf_counter() - t0
    echo(f"  baseline: held-out weighted RMS {ev.rms:.3g} ({t_base:.1f} s)")

    # -- where ---------------------------------------------------------------------------
    trend = []
    if kind == "traces":
        loc, regions = localize.localize_traces(ev, baseline.params)
        osc = localize.oscillation_summary(ev)
    else:
        loc, regions = localize.localize_steady(ev)
        osc = None
        for s in ("p1_final_kpa", "theta_final_deg"):
            tr = localize.error_trend_with_opening_time(ev, s)
            if tr:
                trend.append({"model": "baseline", **tr})
    where = localize.describe(loc, regions, osc, trend[0] if trend else None)
    echo("  where: " + where)

    # -- which ---------------------------------------------------------------------------
    t0 = time.perf_counter()
    echo(f"  which: {len(cands)} candidates on {jobs or os.cpu_count()} process(es): "
         + ", ".join(cands))
    sel = forward_selection(case, baseline, cands, jobs, max_effects, echo)
    t_rank = time.perf_counter() - t0
    final = sel["final"]
    verdict = sel["selected"][0] if sel["selected"] else "none"
    sparse = None
    if kind == "traces":
        sparse = {"baseline": sindy.sparse_regression(case.raw, baseline.params)}
        if sel["selected"] and not final.hysteresis:
            after = sindy.sparse_regression(case.raw, final.params)
            sparse["after_selected"] = after
            sparse["unexplained"] = sindy.flag_unexplained(after)
        elif sel["selected"]:
            sparse["unexplained"] = []
            sparse["note"] = ("not repeated after the selection: the hysteresis states are "
                              "not measured")
        else:
            sparse["unexplained"] = sindy.flag_unexplained(sparse["baseline"])

    caveat = None
    if sparse and sparse.get("unexplained"):
        caveat = ("the sparse regression still explains "
                  + "; ".join(f"{u['target']} (R^2 {u['r2']:.2f}: {', '.join(u['terms'])})"
                              for u in sparse["unexplained"])
                  + (" after the selected effects" if sel["selected"] else "")
                  + ": structure the candidates do not cover, so the verdict may stand in "
                  "for an effect outside the library")
        echo("  caveat: " + caveat)

    # -- how far -------------------------------------------------------------------------
    how_far = None
    if sel["selected"]:
        pnames = [n for e in sel["selected"] for n in CANDIDATES[e].free]
        how_far = {"effects": sel["selected"],
                   "holdout_rmse_before": baseline.eval.rmse,
                   "holdout_rmse_after": final.eval.rmse,
                   "improvement": baseline.eval.rms / final.eval.rms,
                   "parameters": effect_parameters(final.fit, pnames),
                   "values": {e: [float(v) for v in CANDIDATES[e].effect_values(final.params)]
                              for e in sel["selected"]}}
        if kind == "steady":
            for s in ("p1_final_kpa", "theta_final_deg"):
                tr = localize.error_trend_with_opening_time(final.eval, s)
                if tr:
                    trend.append({"model": "with " + ", ".join(sel["selected"]), **tr})
    result = {
        "data": {"path": str(data_path), "kind": kind, "signals": signals},
        "split": case.split(),
        "scope": {"candidates": cands, "not_tested": skipped, "notes": notes},
        "baseline": {"free": base_free, "holdout_rmse": baseline.eval.rmse,
                     "holdout_rms_weighted": baseline.eval.rms,
                     "train_rms_weighted": float(np.sqrt(baseline.sse / baseline.n_train)),
                     "converged": res.status != 0,
                     "params": effect_parameters(baseline.fit, base_free)},
        "localization": loc, "regions": regions, "oscillation": osc, "where": where,
        "trend": trend,
        "ranking": sel["ranking"], "rounds": sel["rounds"], "selected": sel["selected"],
        "failed": sel["failed"], "verdict": verdict, "verdict_caveat": caveat,
        "how_far": how_far,
        "sparse_regression": sparse,
        "criteria": {"significant": "training BIC at least 10 lower, F test p < 0.001, "
                     "held-out BIC lower, no parameter on a bound of its range, "
                     "fit converged",
                     "improvement": "baseline held-out weighted RMS / candidate's "
                     "(relative to the model it extends)"},
        "timing": {"baseline_s": t_base, "ranking_s": t_rank},
    }
    result["timing"]["total_s"] = time.perf_counter() - t_begin
    result = report.jsonable(result)
    echo(f"  verdict: {verdict}" + (f" (then {', '.join(sel['selected'][1:])})"
                                   if len(sel["selected"]) > 1 else ""))
    if plot_dir is not None:
        report.localization_plot(result, plot_dir / "localization.png")
        report.ranking_plot(result, plot_dir / "ranking.png")
        report.response_plot(baseline.eval, final.eval if sel["selected"] else None,
                             "with " + ", ".join(sel["selected"]),
                             plot_dir / "responses.png", kind)
        echo(f"  wrote plots to {plot_dir}")
    if json_out:
        write_text_safely(json_out, json.dumps(result, indent=1) + "\n", force=force)
        echo(f"  wrote {json_out}")
    if report_out:
        write_text_safely(report_out, report.markdown(result), force=force)
        echo(f"  wrote {report_out}")
    return result
