"""Static muscle force F(k, p): the paper's fifth-order two-variable polynomial, eq. (3).

The polynomial is ``F = sum_{i+j<=5} a_ij k^i p^j`` with ``k`` the contraction as a fraction
and ``p`` the gauge pressure in kPa (the datasheet's units). It is fitted by linear least
squares to the FESTO datasheet points. For conditioning the fit is done in the scaled
variables ``k / K_SCALE`` and ``p / P_SCALE`` (both then lie in about [-0.2, 1]), and the
coefficients are mapped back exactly: ``a_ij = c_ij / (K_SCALE^i P_SCALE^j)``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._typing import Expr, FloatArray

#: Exponent pairs (i, j) of eq. (3), in the paper's order a00, a10, a01, a20, a11, a02, ...
EXPONENTS = [(d - j, j) for d in range(6) for j in range(d + 1)]
#: Coefficient names in the same order: "a00", "a10", "a01", ...
COEFFICIENT_NAMES = [f"a{i}{j}" for i, j in EXPONENTS]
K_SCALE = 0.25   # [-], the largest datasheet contraction
P_SCALE = 600.0  # [kPa], the largest regular datasheet pressure


def design_matrix(k: ArrayLike, p_kpa: ArrayLike, k_scale: float = 1.0,
                  p_scale: float = 1.0) -> FloatArray:
    """Monomials of eq. (3) evaluated at the points, one column per coefficient.

    Parameters
    ----------
    k : array_like
        Contraction [-] (fraction).
    p_kpa : array_like
        Gauge pressure [kPa].
    k_scale, p_scale : float
        The monomials are of ``k / k_scale`` and ``p_kpa / p_scale``.
    """
    ks = np.asarray(k, float) / k_scale
    ps = np.asarray(p_kpa, float) / p_scale
    return np.column_stack([ks ** i * ps ** j for i, j in EXPONENTS])


def polynomial(k: Expr, p_kpa: Expr, coefficients: Sequence[Expr]) -> Expr:
    """Evaluate eq. (3), ``F = sum a_ij k^i p^j`` [N], numerically or symbolically.

    Parameters
    ----------
    k : float, numpy array or casadi.SX
        Contraction [-].
    p_kpa : float, numpy array or casadi.SX
        Gauge pressure [kPa].
    coefficients : sequence
        The 21 coefficients in :data:`COEFFICIENT_NAMES` order (k fraction, p kPa).
    """
    # Nested Horner form, sum_i k^i (sum_j a_ij p^j): 20 multiplications and additions,
    # which keeps the SX graph (and every integrator step) small.
    by_i: dict[int, dict[int, Expr]] = {}
    for (i, j), a in zip(EXPONENTS, coefficients):
        by_i.setdefault(i, {})[j] = a
    total: Expr = 0
    for i in sorted(by_i, reverse=True):
        inner: Expr = 0
        for j in range(max(by_i[i]), -1, -1):
            inner = inner * p_kpa + by_i[i].get(j, 0)
        total = total * k + inner
    return total


def hard_limit(force: Expr, f_min: Expr, f_max: Expr) -> Expr:
    """Clip the polynomial output to ``[f_min, f_max]`` [N], as the paper's simulation does."""
    return ca.fmin(ca.fmax(force, f_min), f_max)


def smooth_limit(force: Expr, f_min: Expr, f_max: Expr, width: float = 5.0) -> Expr:
    """Smooth clip to ``[f_min, f_max]`` for gradient-based use.

    ``f_min + s*softplus((F - f_min)/s)`` followed by the mirrored form for the upper
    bound, with ``s = width`` [N]. It is infinitely differentiable, lies within about
    ``s*ln 2`` of the hard limit at the corners and matches it away from them.
    """
    def softplus(z: Expr) -> Expr:
        # log(1 + exp(z)) written so that it neither overflows nor loses precision.
        return ca.fmax(z, 0) + ca.log1p(ca.exp(-ca.fabs(z)))

    lower = f_min + width * softplus((force - f_min) / width)
    return f_max - width * softplus((f_max - lower) / width)


@dataclass
class ForceFit:
    """Result of fitting eq. (3) to datasheet points.

    Attributes
    ----------
    coefficients : numpy.ndarray
        21 coefficients, k fraction and p in kPa gauge.
    sse, r_square, adj_r_square, rmse : float
        Goodness of fit as MATLAB's fit reports it (RMSE = sqrt(SSE / (n - 21))) [N^2, -, -, N].
    n_points : int
        Number of datasheet points used.
    """

    coefficients: FloatArray
    sse: float
    r_square: float
    adj_r_square: float
    rmse: float
    n_points: int


def fit_polynomial(k: ArrayLike, p_kpa: ArrayLike, force_n: ArrayLike) -> ForceFit:
    """Least-squares fit of eq. (3) to points (k, p, F), in scaled variables.

    Parameters
    ----------
    k : array_like
        Contraction [-].
    p_kpa : array_like
        Gauge pressure [kPa].
    force_n : array_like
        Measured force [N].

    Returns
    -------
    ForceFit
    """
    force_n = np.asarray(force_n, float)
    a_scaled = design_matrix(k, p_kpa, K_SCALE, P_SCALE)
    c, *_ = np.linalg.lstsq(a_scaled, force_n, rcond=None)
    scale = np.array([K_SCALE ** i * P_SCALE ** j for i, j in EXPONENTS])
    coefficients = c / scale
    resid = force_n - a_scaled @ c
    n, m = len(force_n), len(EXPONENTS)
    sse = float(resid @ resid)
    sst = float(((force_n - force_n.mean()) ** 2).sum())
    r2 = 1.0 - sse / sst
    adj = 1.0 - (1.0 - r2) * (n - 1) / (n - m)
    rmse = float(np.sqrt(sse / (n - m)))
    return ForceFit(coefficients, sse, r2, adj, rmse, n)
