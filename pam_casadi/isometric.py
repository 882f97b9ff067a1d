"""The isometric force of one muscle as a CasADi function: what a force-map rig measures.

A muscle of rest length ``l0_m`` clamped at contraction ``k`` with gauge pressure ``p``
pulls with the model's static force law (:func:`pam_casadi.muscle.isometric_force`:
the law the parameter vector selects, limited, scaled, never negative), without the
actuator's mounting spring ``K_S``. Built from the parameter vector, so fits can free any
of the law's parameters.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._typing import FloatArray
from .muscle import isometric_force
from .params import ParameterSet, symbols

_FUNCTIONS: dict[bool, ca.Function] = {}


def force_map_function(smooth: bool = False) -> ca.Function:
    """CasADi ``(k, p_kpa, l0_m, branch, p) -> F`` [N]: the muscle's static force at rest
    length ``l0_m``, limited as in the model and never negative, without the actuator's
    mounting spring ``K_S`` (an isometric test has no initial contraction); ``branch`` +1
    inflate, -1 exhaust, 0 unknown (:func:`pam_casadi.muscle.isometric_force`). Cached per
    flag."""
    if smooth not in _FUNCTIONS:
        p, prm = symbols()
        k, pk, l0, br = (ca.SX.sym(n) for n in ("k", "p_kpa", "l0", "branch"))
        _FUNCTIONS[smooth] = ca.Function("pam_force_map", [k, pk, l0, br, p],
                                         [isometric_force(k, pk, l0, prm, smooth, br)])
    return _FUNCTIONS[smooth]


def evaluate(params: ParameterSet, k: ArrayLike, p_kpa: ArrayLike, l0_m: ArrayLike,
             smooth: bool = False, branch: ArrayLike = 0.0) -> FloatArray:
    """:func:`force_map_function` at points (arrays) for a parameter set [N]."""
    k = np.atleast_1d(np.asarray(k, float))
    f = force_map_function(smooth).map(k.size)
    out = f(k, np.broadcast_to(p_kpa, k.shape).astype(float),
            np.broadcast_to(l0_m, k.shape).astype(float),
            np.broadcast_to(branch, k.shape).astype(float),
            ca.repmat(ca.DM(params.vector()), 1, k.size))
    return np.array(out).ravel()
