"""Validation report of a fit: train and held-out RMSE, the paper's model, uncertainty."""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from pam_casadi import plots
from pam_casadi.params import ParameterSet
from pam_casadi.steady import STEADY_OUTPUTS, predict_steady_rows

from ._typing import Columns, FloatArray, IntArray
from .datasets import TRACE_SIGNALS, TraceData, rmse_or_none

if TYPE_CHECKING:
    from .fit import FitResult

UNITS = {"p1_final_kpa": "kPa", "p2_final_kpa": "kPa", "k2_final_percent": "%",
         "theta_final_deg": "deg", "theta_deg": "deg", "p1_kpa": "kPa", "p2_kpa": "kPa",
         "force1_n": "N", "force2_n": "N"}





def steady_scores(table: Columns, params: ParameterSet, rows: ArrayLike,
                  reference: Columns | None = None,
                  prediction: tuple[Columns, Mapping[int, str]] | None = None
                  ) -> tuple[dict[str, Any], Columns]:
    """RMSE per final-value column over ``rows`` for the fitted model (and a reference
    table); rows the fitted model cannot predict (its solver fails there) are named
    (``not_predicted``, 1-based, with ``why``) and left out of both RMSEs, so the two
    compare the same rows. ``prediction``: the ``(table, failed rows)`` of
    :func:`pam_casadi.steady.predict_steady_rows` for ``params``, if already at hand."""
    pred, failed = prediction if prediction is not None else predict_steady_rows(table,
                                                                                 params)
    rows = np.asarray(rows, int)
    kept = np.array([r for r in rows if int(r) not in failed], int)
    lost = [int(r) for r in rows if int(r) in failed]
    out: dict[str, Any] = {"rows": [int(r) + 1 for r in rows], "model": {}, "reference": {},
           "not_predicted": [r + 1 for r in lost],
           "why": {str(r + 1): failed[r] for r in lost}}
    for c in STEADY_OUTPUTS:
        out["model"][c] = rmse_or_none(pred[c][kept], table[c][kept]) if len(kept) else None
        if reference is not None and len(kept):
            out["reference"][c] = rmse_or_none(reference[c][kept], table[c][kept])
    return out, pred


def match_reference(table: Columns, reference: Columns) -> dict[str, FloatArray]:
    """Reference rows aligned with ``table`` by opening time (NaN where none matches)."""
    out = {c: np.full(len(table["t_open_s"]), np.nan) for c in STEADY_OUTPUTS}
    for i, t in enumerate(table["t_open_s"]):
        j = np.flatnonzero(np.abs(reference["t_open_s"] - t) < 1e-9)
        if j.size:
            for c in STEADY_OUTPUTS:
                out[c][i] = reference[c][j[0]]
    return out


def trace_scores(data: TraceData, params: ParameterSet,
                 dx0: Mapping[str, ArrayLike] | None = None
                 ) -> tuple[dict[str, Any], dict[str, dict[str, FloatArray]]]:
    """RMSE per signal (after the first sample); ``dx0``: fitted initial-state offsets."""
    pred = data.predictions(params, dx0)
    out: dict[str, dict[str, float | None]] = {}
    for e in data.experiments:
        out[e.name] = {c: rmse_or_none(pred[e.name][c][1:], e.signal(c)[1:])
                       for c in TRACE_SIGNALS}
    pooled: dict[str, float | None] = {}
    for c in TRACE_SIGNALS:
        a = [pred[e.name][c][1:] for e in data.experiments]
        b = [e.signal(c)[1:] for e in data.experiments]
        pooled[c] = rmse_or_none(np.concatenate(a), np.concatenate(b)) if a else None
    return {"per_experiment": out, "pooled": pooled}, pred


#: how near a bound (relative to the bound's span or magnitude) a fitted value counts as
#: on it: the trust-region solver stays strictly inside its bounds and stops there about
#: 1e-4 of the span short of a bound it presses against (the diagnosis uses the same)
BOUND_REL = 1e-3


def bounds_hit(result: FitResult, rel: float = BOUND_REL) -> list[tuple[str, str, float]]:
    """``(name, "lower"/"upper", bound)`` of each fitted parameter on a bound of the
    parameter table.

    On a bound: within ``rel`` of the bound's span or value, and held there: the
    Gauss-Newton step from the optimum, ``-J^+ r`` (the fit's own Jacobian and residual,
    every free and nuisance column together; the pseudo-inverse cut at the
    identifiability check's 1e-3 relative singular value, so a direction the data do not
    see takes no step), would carry it past the bound: the data ask for more than the
    bound allows. A value near a bound at an interior optimum (a small dead volume, a
    small leak: the step stops short of the bound) is a result, not a failure. Without the
    Jacobian (a result built elsewhere) nearness alone decides.
    """
    from pam_casadi.params import SPEC_BY_NAME
    extra = getattr(result, "extra", None) or {}
    jac, scales = extra.get("jacobian"), extra.get("scales")
    step = None
    if jac is not None and len(result.residual) == np.shape(jac)[0]:
        step = -np.linalg.pinv(np.asarray(jac), rcond=1e-3) @ np.asarray(result.residual)
        # in the parameters' units where the fit's scales are known (p = scale z, scale >
        # 0); else only the step's sign is used
        step = step[:len(result.free)] * (np.asarray(scales) if scales is not None else 1e300)
    out: list[tuple[str, str, float]] = []
    for i, n in enumerate(result.free):
        v = result.params[n]
        lo, hi = SPEC_BY_NAME[n].bounds
        tol = rel * max(abs(lo) if np.isfinite(lo) else 0, abs(hi) if np.isfinite(hi) else 0,
                        (hi - lo) if np.isfinite(hi - lo) else 0, 1e-300)
        if np.isfinite(lo) and v <= lo + tol and (step is None or v + step[i] < lo):
            out.append((n, "lower", lo))
        elif np.isfinite(hi) and v >= hi - tol and (step is None or v + step[i] > hi):
            out.append((n, "upper", hi))
    return out


def _rmse_cell(x: float | None) -> str:
    """A table cell of an RMSE: ``-`` where there is none."""
    return "-" if x is None or not np.isfinite(x) else f"{x:.3f}"


def format_report(result: FitResult, scores: Mapping[str, Any], title: str = "pam identify"
                  ) -> str:
    """Markdown text of the fit and its validation."""
    lines = [f"# {title}", ""]
    s = result.to_dict()
    lines.append(f"Free parameters: {', '.join(result.free)}. Cost (weighted SSE) "
                 f"{result.cost:.6g} over {result.uncertainty['n_residuals']} residuals; "
                 f"{result.n_at_best} of {s['n_starts']} starts reached the best optimum; "
                 f"{s['time_s']:.2f} s.")
    lines += ["", "| parameter | value | std error | 95 % interval |", "| --- | --- | --- | --- |"]
    for n, v in result.uncertainty["parameters"].items():
        if v["determined"]:
            lines.append(f"| {n} | {v['value']:.6g} | {v['std_error']:.3g} | "
                         f"[{v['ci95'][0]:.6g}, {v['ci95'][1]:.6g}] |")
        else:
            lines.append(f"| {n} | (last iterate {v['value']:.4g}) | not determined by these "
                         "data | - |")
    hits = bounds_hit(result)
    if hits:
        lines += ["", "**Failure of the model structure**: the fit put " + ", ".join(
            f"{n} on its {side} bound {b:g}" for n, side, b in hits) + ". The data ask for "
            "more than this parameter can give; its value and the fit built on it are not a "
            "result (free a different set, or change the model)."]
    und = result.uncertainty["undetermined"]
    sv = result.uncertainty["singular_values_relative"]
    lines += ["", "Identifiability: relative singular values of the scaled Jacobian "
              + ", ".join(f"{x:.2e}" for x in sv)
              + f" (threshold {result.uncertainty['rel_tol']:g})."]
    lines.append("Not determined by these data: " + (", ".join(und) if und else "none") + ".")
    corr = np.array(result.uncertainty["correlation"])
    strong = [(result.free[i], result.free[j], corr[i, j]) for i in range(len(result.free))
              for j in range(i) if abs(corr[i, j]) > 0.95
              and result.free[i] not in und and result.free[j] not in und]
    if strong:
        lines.append("Strongly correlated (|rho| > 0.95): " + ", ".join(
            f"{a}/{b} {r:+.3f}" for a, b, r in strong) + ".")
    for key in ("steady", "traces"):
        if key not in scores:
            continue
        sc = scores[key]
        lines += ["", f"## {key}", ""]
        if key == "steady":
            lines += ["| column | train RMSE | held-out RMSE | paper model, held-out rows |",
                      "| --- | --- | --- | --- |"]
            for c in STEADY_OUTPUTS:
                tr, ho = sc["train"]["model"].get(c), sc["holdout"]["model"].get(c)
                ref = sc["holdout"]["reference"].get(c)
                lines.append(f"| {c} [{UNITS[c]}] | {_rmse_cell(tr)} | {_rmse_cell(ho)} | "
                             f"{_rmse_cell(ref)} |")
            lines.append(f"\nTrain rows {sc['train']['rows']}, held-out rows "
                         f"{sc['holdout']['rows']} (1-based).")
            why = {**sc["train"].get("why", {}), **sc["holdout"].get("why", {})}
            if why:
                lines.append("\n" + not_predicted_text(why))
        else:
            lines += ["| signal | train RMSE | held-out RMSE |", "| --- | --- | --- |"]
            for c in TRACE_SIGNALS:
                tr = sc["train"]["pooled"].get(c)
                ho = sc["holdout"]["pooled"].get(c) if sc["holdout"] else None
                lines.append(f"| {c} [{UNITS[c]}] | {_trace_cell(tr)} | {_trace_cell(ho)} |")
    return "\n".join(lines) + "\n"


def _trace_cell(x: float | None) -> str:
    """A table cell of a trace RMSE: ``-`` where there is none."""
    return "-" if x is None else f"{x:.3f}"


def not_predicted_text(why: Mapping[str, str]) -> str:
    """The report's line for steady rows the fitted model cannot predict (``{1-based row
    (str): reason}``)."""
    rows = sorted(int(r) for r in why)
    reasons = "; ".join(sorted(set(why.values())))
    return (f"**Not predicted** with the fitted parameters: rows {rows} (1-based): {reasons}. "
            "The model fails on these rows (a failure of the model there, not a result); the "
            "RMSE is over the others.")


def steady_plot(table: Columns, pred: Columns, train: IntArray, holdout: IntArray,
                path: Path | str) -> Any:
    """Measured (fitted, held out) and predicted final values over the opening time."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(9, 7))
    for a, c in zip(ax.ravel(), STEADY_OUTPUTS):
        a.plot(table["t_open_s"], pred[c], "-", color="0.6", label="model")
        a.plot(table["t_open_s"][train], table[c][train], "o", label="measured, fitted")
        a.plot(table["t_open_s"][holdout], table[c][holdout], "s", mfc="none",
               label="measured, held out")
        a.set_xlabel("t_open [s]")
        a.set_ylabel(f"{c} [{UNITS[c]}]")
        a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("pam identify: measured vs predicted steady states")
    return plots._save(fig, path)


def trace_plot(data_train: TraceData, data_hold: TraceData | None, params: ParameterSet,
               path: Path | str, dx0: Mapping[str, ArrayLike] | None = None) -> Any:
    """Measured and predicted angle and pressures of up to six experiments."""
    import matplotlib.pyplot as plt
    exps = [(e, "fitted", data_train) for e in data_train.experiments] + \
        ([(e, "held out", data_hold) for e in data_hold.experiments] if data_hold else [])
    exps = exps[:6]
    fig, ax = plt.subplots(len(exps), 2, figsize=(10, 2.4 * len(exps)), squeeze=False)
    for row, (e, kind, src) in enumerate(exps):
        pred = src.subset([e.name]).predictions(params, dx0 if kind == "fitted" else None)[e.name]
        ax[row, 0].plot(e.t_s, e.signal("theta_deg"), "k.", ms=2)
        ax[row, 0].plot(e.t_s, pred["theta_deg"], "-")
        ax[row, 0].set_ylabel(f"{e.name} ({kind})\ntheta [deg]", fontsize=8)
        for c in ("p1_kpa", "p2_kpa"):
            ax[row, 1].plot(e.t_s, e.signal(c), "k.", ms=2)
            ax[row, 1].plot(e.t_s, pred[c], "-")
        ax[row, 1].set_ylabel("p [kPa]")
    for a in ax.ravel():
        a.grid(alpha=0.3)
    fig.suptitle("pam identify: measured (dots) vs predicted traces")
    return plots._save(fig, path)
