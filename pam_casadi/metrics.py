"""Figures of merit: RMSE (the one definition), overshoot and oscillation peaks."""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ._typing import FloatArray, IntArray

#: the final-value columns of a steady-state table
STEADY_FINAL_COLUMNS = ["p1_final_kpa", "p2_final_kpa", "k2_final_percent", "theta_final_deg"]


def rmse(a: ArrayLike, b: ArrayLike) -> float:
    """Root-mean-square difference of two arrays over the cells where both are finite.

    Returns NaN when no cell is finite in both (nothing to compare).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean((a[ok] - b[ok]) ** 2))) if ok.any() else float("nan")


def rmse_by_column(pred: Mapping[str, ArrayLike], table: Mapping[str, ArrayLike],
                   rows: Sequence[int] | IntArray | None = None,
                   columns: Sequence[str] = STEADY_FINAL_COLUMNS) -> dict[str, float]:
    """RMSE per column between two tables (dicts of arrays), NaN cells skipped.

    Parameters
    ----------
    rows : array_like of int, optional
        0-based rows to compare (default all).
    """
    out = {}
    for c in columns:
        a, b = np.asarray(pred[c], float), np.asarray(table[c], float)
        if rows is not None:
            a, b = a[rows], b[rows]
        out[c] = rmse(a, b)
    return out


def overshoot_percent(t_s: ArrayLike, theta_deg: ArrayLike, theta_final_deg: float,
                      t_after: float = 0.0) -> float:
    """Largest excursion beyond the final angle, in % of the final deflection.

    ``100 (max |theta| - |theta_final|) / |theta_final|`` over ``t >= t_after``. This is
    how the paper's "amplitude reduction" of the position responses is read here (it is
    largest for the shortest pulse, as the paper's 15.4 % at T0 = 0.1 s and 1.5 % at
    0.3 s are); the paper does not define the term.
    """
    t_s, th = np.asarray(t_s), np.asarray(theta_deg)
    sel = t_s >= t_after
    sign = np.sign(theta_final_deg) or 1.0
    peak = np.max(sign * th[sel])
    return float(100.0 * (peak - abs(theta_final_deg)) / abs(theta_final_deg))


def peaks_of_deviation(t_s: ArrayLike, signal: ArrayLike,
                       final: float) -> tuple[FloatArray, FloatArray]:
    """Successive local maxima of ``|signal - final|`` (times and values)."""
    d = np.abs(np.asarray(signal) - final)
    idx = np.flatnonzero((d[1:-1] > d[:-2]) & (d[1:-1] >= d[2:])) + 1
    return np.asarray(t_s)[idx], d[idx]
