"""Resolve what the paper leaves inconsistent: effective flow quantity and K_S, from Table 4.

1. With the datasheet conductance an exhaust empties the muscle several times faster than
   Table 4 shows. One effective quantity is fitted to Table 4's p2 column: either the
   conductance ``C_m3_per_s_pa`` or a dead volume ``dead_volume_m3`` per muscle. Both are
   tried; the one with the smaller p2 RMSE is kept (and its p1 RMSE is reported, since the
   p1 column is a check neither was fitted to).
2. The paper's undefined constant K_S is read as a linear spring in each muscle,
   ``F_S = F(k, P) + K_S (k0 - k)``, fitted to Table 4's angle column.

The two one-parameter fits are coupled (the angle changes the volumes, the pressure the
forces); they are alternated until neither changes (a fixed point in which each
quantity is the least-squares fit to its own column, as the issue asks).
"""
from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from identification import FitSettings, SteadyData, fit
from pam_casadi.data import load_steady_table
from pam_casadi.metrics import rmse_by_column
from pam_casadi.params import datasheet_parameters
from pam_casadi.paths import data_file
from pam_casadi.steady import predict_steady_table

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet

    from .identify import Columns

_log = logging.getLogger(__name__)

CANDIDATES = {
    # name: (initial value, bounds)
    "C_m3_per_s_pa": (1e-9, (1e-11, 1e-8)),
    "dead_volume_m3": (3e-4, (0.0, 5e-3)),
}
#: the one-parameter fits: tight tolerances, so the alternation's fixed point is exact
SETTINGS = FitSettings(n_starts=1, tol=1e-12, max_nfev=200)


def _fit_scalar(params: ParameterSet, name: str, column: str, table: Columns, x0: float,
                bounds: tuple[float, float]) -> float:
    """``name`` fitted to ``column`` of ``table`` alone (:func:`identification.fit` with
    one free parameter), from ``x0``; ``bounds`` are checked on the result."""
    data = SteadyData(table, np.arange(len(table["t_open_s"])), columns=(column,))
    res = fit([data], params.replace(**{name: x0}), [name], SETTINGS, log_level=logging.DEBUG,
              scales={name: x0 if x0 > 0 else 1.0})
    value = float(res.params[name])
    if not bounds[0] <= value <= bounds[1]:
        raise RuntimeError(f"fit of {name} to {column} left its range {bounds}: {value:.6g}")
    return value


def _alternate(base: ParameterSet, name: str, q0: float, bounds: tuple[float, float],
               table: Columns, max_rounds: int) -> dict[str, Any]:
    """Alternate the fits of ``name`` (to p2) and K_S (to theta) to their fixed point."""
    q, ks = q0, 0.0
    for rnd in range(max_rounds):
        q_new = _fit_scalar(base.replace(K_S_N=ks), name, "p2_final_kpa", table,
                            q if q > 0 else q0, bounds)
        ks_new = _fit_scalar(base.replace(**{name: q_new}), "K_S_N", "theta_final_deg",
                             table, ks if ks > 0 else 1000.0, (0.0, 1e5))
        done = abs(q_new - q) <= 1e-7 * abs(q_new) and abs(ks_new - ks) <= 1e-7 * abs(ks_new)
        q, ks = q_new, ks_new
        _log.info("  [%s] round %d: %s = %.6g, K_S_N = %.6g", name, rnd + 1, name, q, ks)
        if done:
            break
    pr = predict_steady_table(table, base.replace(**{name: q, "K_S_N": ks}))
    return {"values": {name: q, "K_S_N": ks}, "rmse": rmse_by_column(pr, table),
            "rounds": rnd + 1}


def calibrate(table: Columns | None = None,
              candidates: Mapping[str, tuple[float, tuple[float, float]]] = CANDIDATES,
              max_rounds: int = 30) -> dict[str, Any]:
    """Fit each candidate flow quantity (to p2) and K_S (to theta); pick the best candidate.

    Each one-parameter fit is :func:`identification.fit` on one column of the table
    (:attr:`identification.SteadyData.columns`), starting from the datasheet parameters;
    each round is an INFO record of this module's logger.

    Returns
    -------
    dict
        ``quantity``, ``values`` (the fitted parameters), ``rmse`` per column for the
        chosen candidate, and ``candidates`` (each one's values and RMSEs).
    """
    table = table if table is not None else load_steady_table(data_file("table4_paper_model.csv"))
    base = datasheet_parameters()
    report = {name: _alternate(base, name, q0, bounds, table, max_rounds)
              for name, (q0, bounds) in candidates.items()}
    best = min(report, key=lambda n: report[n]["rmse"]["p2_final_kpa"])
    return {"quantity": best, "values": report[best]["values"], "rmse": report[best]["rmse"],
            "candidates": report,
            "note": "written by `pam calibrate`: effective flow quantity fitted to Table 4 p2, "
                    "K_S fitted to Table 4 theta (alternating one-parameter fits)"}


def write_calibration(result: Mapping[str, Any], path: Path | str | None = None,
                      force: bool = False) -> Path:
    from pam_casadi.io import write_text_safely
    from pam_casadi.paths import data_dir
    path = path or data_dir() / "calibration.json"
    return write_text_safely(path, json.dumps(result, indent=2) + "\n", force=force)
