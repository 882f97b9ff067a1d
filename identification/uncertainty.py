"""Parameter uncertainty and identifiability from the Gauss-Newton Jacobian.

With residuals weighted by 1/sigma and parameters scaled to order one, the Jacobian ``J``
(m x n) gives the Gauss-Newton covariance ``cov = s^2 (J^T J)^-1`` with
``s^2 = |r|^2 / (m - n)`` (the residual variance, so intervals stay honest when the sigmas
are only nominal). Identifiability: the singular values of ``J``. A direction whose
singular value is below ``rel_tol`` times the largest changes the fit by less than
``rel_tol`` of the best-determined one; the parameters that load on such a direction are
reported as *not determined by these data*, and get no interval. So is a parameter whose
standard error exceeds ``rel_std_max`` times its typical magnitude (the scale the fit
uses): the data may move it, but they do not pin it down.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats


def analyze(jac: ArrayLike, resid: ArrayLike, names: Sequence[str], scale: ArrayLike,
            values: ArrayLike, rel_tol: float = 1e-3, loading: float = 0.3,
            rel_std_max: float = 0.5) -> dict[str, Any]:
    """Standard errors, correlations, 95 % intervals and the identifiability check.

    Parameters
    ----------
    jac : ndarray (m x n)
        Jacobian of the weighted residuals w.r.t. the scaled parameters.
    resid : ndarray (m,)
        Weighted residuals at the optimum.
    names : list of str
    scale : ndarray (n,)
        Scale of each parameter (p = scale * z).
    values : ndarray (n,)
        Fitted values (unscaled).

    Returns
    -------
    dict
        ``singular_values`` (relative), ``undetermined`` (names), ``parameters`` (name ->
        value, std_error, ci95 or None), ``correlation`` (n x n list), ``dof``, ``s2``.
    """
    jac, resid = np.asarray(jac, float), np.asarray(resid, float)
    scale, values = np.asarray(scale, float), np.asarray(values, float)
    m, n = jac.shape
    u, sv, vt = np.linalg.svd(jac, full_matrices=False)
    smax = sv[0] if sv.size and sv[0] > 0 else 1.0
    rel = sv / smax
    weak = rel < rel_tol
    undetermined: set[str] = set()
    for k in np.flatnonzero(weak):
        undetermined |= {names[int(i)] for i in np.flatnonzero(np.abs(vt[k]) > loading)}
    # parameters with no influence at all
    undetermined |= {names[i] for i in range(n) if np.linalg.norm(jac[:, i]) == 0}
    dof = max(m - n, 1)
    s2 = float(resid @ resid / dof)
    keep = ~weak
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    cov_z = s2 * inv
    std = np.sqrt(np.clip(np.diag(cov_z), 0, None)) * np.abs(scale)
    d = np.sqrt(np.clip(np.diag(cov_z), 1e-300, None))
    corr = cov_z / np.outer(d, d)
    undetermined |= {names[i] for i in range(n) if std[i] > rel_std_max * abs(scale[i])}
    tq = float(stats.t.ppf(0.975, dof))
    params: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(names):
        if name in undetermined:
            params[name] = {"value": float(values[i]), "std_error": None, "ci95": None,
                            "determined": False}
        else:
            params[name] = {"value": float(values[i]), "std_error": float(std[i]),
                            "ci95": [float(values[i] - tq * std[i]),
                                     float(values[i] + tq * std[i])],
                            "determined": True}
    return {"singular_values_relative": rel.tolist(), "rel_tol": rel_tol,
            "undetermined": sorted(undetermined), "parameters": params,
            "correlation": np.round(corr, 4).tolist(), "dof": dof, "s2": s2,
            "n_residuals": m}
