"""Valve flow, ISO 6358, eq. (6) of the paper with its subsonic ratio corrected.

Normal (reference-condition) volume flow from the upstream to the downstream port:

    q = C p_up sqrt(T0 / T_up) phi(r),   r = p_down / p_up,
    phi(r) = 1                                     for r <= b      (choked),
    phi(r) = [1 - ((r - b) / (1 - b))^2]^m         for b < r       (subsonic),

with the subsonic index ``m = 0.5`` of ISO 6358-1 and the paper (``subsonic_index_m``;
ISO 6358-2:2013 measures it per component: a valve with tubing and fittings in series
loses flow faster near ``r = 1``, ``m > 0.5``).

The paper prints the subsonic ratio as (P2 - b)/(P1 - b); the standard form above is used.
``phi`` has an infinite slope at ``r -> 1``, which breaks Newton iterations and
integrator Jacobians. Above ``r_lam`` (default 0.999) it is replaced by the quadratic in
``s = 1 - r`` that matches ``phi`` and its slope at ``r_lam`` and vanishes at ``r = 1``
(the "laminar" region that Simscape and others use). The flow is then linear in the
pressure difference near zero, so :func:`signed_flow` is continuously differentiable
through ``p_a = p_b`` and flow reverses when the pressures cross.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._typing import Expr, FloatArray

LAMINAR_RATIO = 0.999


def _index_factor(a: Expr, m: Expr) -> Expr:
    """``a^(m - 1/2)``, so that ``sqrt(a) a^(m - 1/2) = a^m`` is bit for bit ``sqrt(a)`` at
    ``m = 1/2`` (``x^0 = 1`` exactly) and its derivative by ``m`` is finite at ``a = 0``."""
    return ca.fmax(a, 1e-300) ** (m - 0.5)


def _laminar_coefficients(b: Expr, r_lam: float, m: Expr = 0.5) -> tuple[Expr, Expr]:
    """Coefficients ``A, B`` of ``phi = A s + B s^2`` on ``s = 1 - r in [0, 1 - r_lam]``."""
    x = (r_lam - b) / (1 - b)
    a = 1 - x ** 2
    phi_l = ca.sqrt(a) * _index_factor(a, m)
    # |d phi / d r| at r_lam: 2 m x a^(m - 1) / (1 - b), written so that m = 1/2 is exact
    slope = x / ((1 - b) * ca.sqrt(a)) * (2 * m) * _index_factor(a, m)
    s_l = 1 - r_lam
    big_b = (slope * s_l - phi_l) / s_l ** 2
    big_a = (2 * phi_l - slope * s_l) / s_l
    return big_a, big_b


def flow_function(ratio: Expr, b: Expr, r_lam: float = LAMINAR_RATIO, m: Expr = 0.5) -> Expr:
    """Dimensionless flow function ``phi(r)`` of ISO 6358 with the laminar end region.

    Parameters
    ----------
    ratio : float or casadi.SX
        ``p_down / p_up``, in [0, 1].
    b : float or casadi.SX
        Critical pressure ratio [-].
    r_lam : float
        Start of the laminar region [-].
    m : float or casadi.SX
        Subsonic index [-] (0.5: ISO 6358-1, the paper's eq. (6)).
    """
    x = (ratio - b) / (1 - b)
    a = ca.fmax(1 - x ** 2, 0)
    subsonic = ca.sqrt(a) * _index_factor(a, m)
    big_a, big_b = _laminar_coefficients(b, r_lam, m)
    s = 1 - ratio
    laminar = big_a * s + big_b * s ** 2
    return ca.if_else(ratio <= b, 1.0, ca.if_else(ratio <= r_lam, subsonic, laminar))


def flow(p_up: Expr, p_down: Expr, conductance: Expr, b: Expr, t0_k: Expr, t_up_k: Expr,
         r_lam: float = LAMINAR_RATIO, m: Expr = 0.5) -> Expr:
    """Normal volume flow through the valve from ``p_up`` to ``p_down``, eq. (6) [m3/s].

    Parameters
    ----------
    p_up, p_down : float or casadi.SX
        Absolute upstream and downstream pressure [Pa], ``p_up >= p_down``.
    conductance : float or casadi.SX
        Sonic conductance C [m3/(s Pa)].
    b : float or casadi.SX
        Critical pressure ratio [-].
    t0_k, t_up_k : float or casadi.SX
        Reference and upstream temperature [K].
    m : float or casadi.SX
        Subsonic index [-].
    """
    return p_up * conductance * ca.sqrt(t0_k / t_up_k) * flow_function(p_down / p_up, b, r_lam,
                                                                         m)


def signed_flow(p_from: Expr, p_to: Expr, conductance: Expr, b: Expr, t0_k: Expr,
                t_up_k: Expr, r_lam: float = LAMINAR_RATIO, m: Expr = 0.5) -> Expr:
    """Normal volume flow from port ``p_from`` to port ``p_to`` [m3/s], negative if reversed.

    Eq. (6) applied with the higher pressure as upstream; antisymmetric in its ports.
    """
    hi = ca.fmax(p_from, p_to)
    lo = ca.fmin(p_from, p_to)
    q = flow(hi, lo, conductance, b, t0_k, t_up_k, r_lam, m)
    return ca.if_else(p_from >= p_to, q, -q)


def flow_numeric(p_up: ArrayLike, p_down: ArrayLike, conductance: float, b: float,
                 t0_k: float = 293.15, t_up_k: float = 293.15, r_lam: float = LAMINAR_RATIO,
                 m: float = 0.5) -> float | FloatArray:
    """:func:`flow` evaluated for numbers, returning a float or numpy array."""
    p_up_s, p_down_s = ca.SX.sym("pu"), ca.SX.sym("pd")
    fun = ca.Function("q", [p_up_s, p_down_s],
                      [flow(p_up_s, p_down_s, conductance, b, t0_k, t_up_k, r_lam, m)])
    out = np.array(fun(np.atleast_1d(p_up).astype(float)[None, :] * np.ones(1),
                       np.atleast_1d(p_down).astype(float)[None, :])).ravel()
    return out if np.ndim(p_up) or np.ndim(p_down) else float(out[0])
