"""Significance on whole experiments: cross-validated error, bootstrap, whiteness.

Thousands of autocorrelated samples per experiment make tests on samples (BIC, F) accept
almost anything: the unit of evidence is the experiment. For a least-squares fit with
weighted residuals ``r`` (``n``) and Jacobian ``J`` (``n x p``) at the optimum, the model
refitted without unit ``i`` (an experiment, or a row of a steady table) is one
Gauss-Newton step away::

    delta_i = -(J_-i' J_-i)^+ J_-i' r_-i          (rows of i and columns only i has removed)
    r_i^cv  = (I - P_i) (r_i + J_i delta_i)

where ``P_i`` projects on the columns that belong to unit ``i`` alone (its initial-state
offsets: refitted on its own data, as on a held-out experiment). ``sum(r_i^cv ** 2)`` is
the unit's leave-one-out error; held-out units contribute their actual error. Effects
are then compared unit by unit (:func:`paired_improvement`): the mean improvement of the
per-unit error, its standard error, and an experiment-level bootstrap interval.

Residual whiteness (:func:`whiteness`): the lag-1 autocorrelation of each signal's
residuals within each unit, pooled; near 0 for white residuals, near 1 where a model
error, not noise, dominates.
"""
from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from .._typing import FloatArray

#: a unit of evidence: an experiment's name, a table's row, a series' label
U = TypeVar("U", bound=Hashable)

#: singular values of the rest's Jacobian below this share of its largest are cut in the
#: leave-one-out step (a fit may ask for the identifiability check's 1e-3 instead, see
#: :attr:`identification.diagnosis.cases.SeriesCase.LOO_RCOND`)
LOO_RCOND = 1e-12
#: bootstrap resamples of the units (fixed seed: the interval is reproducible)
N_BOOTSTRAP = 2000
BOOTSTRAP_SEED = 12


def leave_one_out(jac: ArrayLike, resid: ArrayLike, units: Sequence[U],
                  own_columns: Mapping[U, Sequence[int]] | None = None,
                  rcond: float | None = None) -> dict[U, FloatArray]:
    """Approximate leave-one-unit-out residuals of a least-squares fit.

    Parameters
    ----------
    jac : numpy.ndarray
        ``n x p`` Jacobian of the weighted residuals at the optimum.
    resid : numpy.ndarray
        ``n`` weighted residuals at the optimum.
    units : sequence
        The unit of each residual (experiment name or row).
    own_columns : dict, optional
        Unit -> indices of the columns that belong to that unit alone (its nuisance
        parameters).
    rcond : float, optional
        Singular values of the remaining units' Jacobian below ``rcond`` times the largest
        are cut (default :data:`LOO_RCOND`): a direction only the left-out unit determines
        is then not moved.

    Returns
    -------
    dict
        Unit -> its leave-one-out residuals (``r_i^cv``, one per row of the unit, in
        order; NaN where the residual or its Jacobian row is not finite).
    """
    jac, resid = np.asarray(jac, float), np.asarray(resid, float)
    unit_of = np.asarray(units, dtype=object)
    own = own_columns or {}
    ok = np.isfinite(resid) & np.all(np.isfinite(jac), axis=1)
    out: dict[U, FloatArray] = {}
    for u in dict.fromkeys(unit_of.tolist()):
        rows = (unit_of == u) & ok
        rest = ~(unit_of == u) & ok
        cols_own = np.asarray(own.get(u, []), int)
        keep = np.setdiff1d(np.arange(jac.shape[1]), cols_own)
        j_rest, r_rest = jac[np.ix_(rest, keep)], resid[rest]
        delta = -np.linalg.lstsq(j_rest, r_rest, rcond=rcond or LOO_RCOND)[0]
        r_i = resid[rows] + jac[np.ix_(rows, keep)] @ delta
        if cols_own.size:
            j_own = jac[np.ix_(rows, cols_own)]
            r_i = r_i - j_own @ np.linalg.lstsq(j_own, r_i, rcond=1e-12)[0]
        full = np.full(int(np.sum(unit_of == u)), np.nan)
        full[ok[unit_of == u]] = r_i
        out[u] = full
    return out


def unit_errors(residuals: Mapping[U, ArrayLike]) -> dict[U, tuple[float, int]]:
    """Per unit: ``(sum of squares, count)`` of a dict unit -> residual array."""
    return {u: (float(np.nansum(np.asarray(r) ** 2)), int(np.isfinite(r).sum()))
            for u, r in residuals.items()}


def pooled_rms(errors: Mapping[U, tuple[float, int]], units: Iterable[U] | None = None
               ) -> float:
    """RMS over the units' residuals from :func:`unit_errors`."""
    chosen = list(errors) if units is None else list(units)
    sse = sum(errors[u][0] for u in chosen)
    n = sum(errors[u][1] for u in chosen)
    return float(np.sqrt(sse / max(n, 1)))


def paired_improvement(before: Mapping[U, tuple[float, int]],
                       after: Mapping[U, tuple[float, int]], seed: int = BOOTSTRAP_SEED,
                       n_boot: int = N_BOOTSTRAP) -> dict[str, Any]:
    """How much a model lowers the cross-validated error, unit by unit.

    Parameters
    ----------
    before, after : dict
        :func:`unit_errors` of the model extended and of the extension (the same units).

    Returns
    -------
    dict
        ``units``; ``mean``, ``std_error``: mean and standard error over the units of the
        drop of the mean squared residual per unit, ``d_u = sse_u / n_u`` before minus
        after; ``ratio``: pooled CV RMS before / after; ``ci95_ratio``: the
        experiment-level bootstrap interval of that ratio (units resampled with
        replacement) and ``log_ratio_sd`` the bootstrap standard deviation of its log;
        ``wins``: units improved. Units without a residual on either side (a cell
        the data leave empty) carry nothing and are left out.
    """
    units = [u for u in before if u in after and (before[u][1] or after[u][1])]
    d = np.array([before[u][0] / max(before[u][1], 1) - after[u][0] / max(after[u][1], 1)
                  for u in units])
    sb = np.array([before[u][0] for u in units])
    sa = np.array([after[u][0] for u in units])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(units), (n_boot, len(units)))
    ratios = np.sqrt(sb[idx].sum(axis=1) / np.maximum(sa[idx].sum(axis=1), 1e-300))
    return {"units": len(units), "mean": float(d.mean()),
            "log_ratio_sd": float(np.std(np.log(ratios))),
            "std_error": float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else np.inf,
            "ratio": float(np.sqrt(sb.sum() / max(sa.sum(), 1e-300))),
            "ci95_ratio": [float(np.percentile(ratios, 2.5)),
                           float(np.percentile(ratios, 97.5))],
            "wins": int(np.sum(d > 0))}


def whiteness(cells: Iterable[Mapping[str, Any]]) -> dict[str, float | None]:
    """Pooled lag-1 autocorrelation of each signal's residuals within each unit.

    Parameters
    ----------
    cells : list of dict
        Units with ``resid`` (signal -> residual array), as the held-out evaluation's.

    Returns
    -------
    dict
        Signal -> lag-1 autocorrelation (None with fewer than 3 samples per unit).
    """
    num: dict[str, float] = {}
    den: dict[str, float] = {}
    for cell in cells:
        for s, r in cell["resid"].items():
            r = np.asarray(r, float)
            r = r[np.isfinite(r)]
            if r.size < 3:
                continue
            r = r - r.mean()
            num[s] = num.get(s, 0.0) + float(r[1:] @ r[:-1])
            den[s] = den.get(s, 0.0) + float(r @ r)
    return {s: (num[s] / den[s] if den[s] > 0 else None) for s in num}
