"""The force law alone on trial: rest angles of steady rows at their measured pressures.

A steady row records the pressures ``p1, p2`` the arm settled at. With the valves closed and
the arm at rest the model's static torque (:attr:`pam_casadi.actuator.ModelFunctions.
static_torque`, the one model's muscles and mounting) must vanish there::

    T(theta) = [F_S(k2(theta), P2) - F_S(k1(theta), P1)] r - T_L = 0,
    k1 = k0 - r theta / l0,   k2 = k0 + dk0 + r theta / l0.

Solved for ``theta`` at the *measured* pressures, this predicts the rest angle and ``k2``
from the force law, the geometry (``k0``, ``r``, the mounting offset ``dk0``) and the
mounting spring ``K_S`` only: the valve, the volume law and the air's dynamics, which set
the pressures in a full simulation, drop out. Fitting the geometry and the spring on some
rows and predicting others therefore tests whether a force law extrapolates, with nothing
else to absorb its error.

:func:`law_spread` does this for a family of force laws that all agree with measurements of
real muscles (the braid law fitted to every rest length of a force map and with each
length held out in turn) and the datasheet surface: laws the fitted rows cannot tell apart
but that disagree where the predicted rows take the muscles (on Table 3's long openings
muscle 2 below 180 kPa and 4.4 % contraction, muscle 1 beyond 18 %).

Joint friction is not part of the balance (the arm is taken to rest where the torque
vanishes, as :mod:`pam_casadi.steady` does).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq, least_squares

from pam_casadi.actuator import build_model, contractions
from pam_casadi.measurement import state_from_readings
from pam_casadi.metrics import rmse
from pam_casadi.params import (
    SPEC_BY_NAME,
    ParameterSet,
    default_parameters,
    measured_force_parameters,
)

from ._typing import Columns, FloatArray
from .datasets import STEADY_SIGMA
from .force_map import fit_law

#: Parameters the balance fits by default: the geometry and the mounting spring.
GEOMETRY_FREE = ("k0", "r_m", "k0_offset", "K_S_N")
#: Angles scanned for the first sign change of the torque [rad] (from 0 towards the side
#: the torque at 0 drives the arm).
_SCAN_RAD = np.radians(np.linspace(0.0, 90.0, 721))
#: A parameter closer than this share of its bounds' span to a bound is reported on it.
_BOUND_SHARE = 1e-3


def _torque_at(params: ParameterSet) -> tuple[Callable[[float, float, float], float],
                                              Callable[[FloatArray, float, float], FloatArray]]:
    """The static torque [N m] at one angle, and at an array of angles, of ``params``."""
    model = build_model()
    pv = np.asarray(params.vector(), float).ravel()
    scan = model.static_torque.map(len(_SCAN_RAD))

    def torque(theta: float, p1: float, p2: float) -> float:
        return float(model.static_torque(theta, p1, p2, pv))

    def torques(thetas: FloatArray, p1: float, p2: float) -> FloatArray:
        return np.asarray(scan(thetas[None, :], p1, p2, pv)).ravel()
    return torque, torques


def rest_angles(params: ParameterSet, table: Columns, rows: ArrayLike | None = None
                ) -> tuple[FloatArray, FloatArray]:
    """Rest angle [deg] and ``k2`` [%] of each row at its measured final pressures.

    Parameters
    ----------
    params : ParameterSet
    table : dict
        Steady-state columns (:func:`pam_casadi.data.load_steady_table`).
    rows : array_like of int, optional
        0-based rows (all by default).

    Returns
    -------
    theta_deg, k2_percent : numpy.ndarray
        NaN where the torque does not change sign within 90 deg of the start (both muscles
        slack, or one too weak to hold the arm anywhere) and where a pressure is missing.
    """
    rows = np.arange(len(table["theta_final_deg"])) if rows is None else np.asarray(rows, int)
    torque, torques = _torque_at(params)
    theta_out = np.full(rows.size, np.nan)
    for j, i in enumerate(rows):
        if not (np.isfinite(table["p1_final_kpa"][i]) and np.isfinite(table["p2_final_kpa"][i])):
            continue  # a missing pressure: no balance to solve
        x = state_from_readings(0.0, table["p1_final_kpa"][i], table["p2_final_kpa"][i],
                                params)
        p1, p2 = x[2], x[3]
        side = -1.0 if torque(0.0, p1, p2) < 0 else 1.0
        grid = side * _SCAN_RAD
        tq = torques(grid, p1, p2)
        change = np.nonzero(np.sign(tq[:-1]) != np.sign(tq[1:]))[0]
        if change.size:
            a, b = grid[change[0]], grid[change[0] + 1]
            theta_out[j] = brentq(torque, min(a, b), max(a, b), args=(p1, p2), xtol=1e-12)
    _, k2 = contractions(theta_out, {n: params[n] for n in ("k0", "k0_offset", "r_m", "l0_m")})
    return np.degrees(theta_out), 100.0 * np.asarray(k2)


def torque_left(params: ParameterSet, table: Columns, rows: ArrayLike | None = None
                ) -> FloatArray:
    """Static torque [N m] the model leaves at each row's measured angle *and* pressures
    (0 where the force law balances the plant's own rest state; negative: the model's
    muscle 1 out-pulls muscle 2 there and would carry the arm further towards negative
    angles). NaN where a reading is missing."""
    rows = np.arange(len(table["theta_final_deg"])) if rows is None else np.asarray(rows, int)
    torque, _ = _torque_at(params)
    out = np.full(rows.size, np.nan)
    for j, i in enumerate(rows):
        x = state_from_readings(table["theta_final_deg"][i], table["p1_final_kpa"][i],
                                table["p2_final_kpa"][i], params)
        if np.all(np.isfinite(x[:4])):
            out[j] = torque(x[0], x[2], x[3])
    return out


@dataclass
class BalanceFit:
    """The geometry and spring fitted to some rows' rest angles, and the prediction of
    the others.

    Attributes
    ----------
    label : str
        Which force law.
    params : ParameterSet
    values : dict
        Fitted parameters.
    on_bound : list of str
    train_rmse, test_rmse : dict
        ``theta_final_deg`` [deg] and ``k2_final_percent`` [%] over the fitted and the
        predicted rows.
    theta_deg : numpy.ndarray
        Rest angle of every row of the table as fitted [deg].
    """

    label: str
    params: ParameterSet
    values: dict[str, float]
    on_bound: list[str] = field(default_factory=list)
    train_rmse: dict[str, float] = field(default_factory=dict)
    test_rmse: dict[str, float] = field(default_factory=dict)
    theta_deg: FloatArray | None = None


def fit_balance(params: ParameterSet, table: Columns, train_rows: ArrayLike,
                test_rows: ArrayLike, free: Sequence[str] = GEOMETRY_FREE, label: str = "",
                sigma: Mapping[str, float] | None = None) -> BalanceFit:
    """Fit ``free`` to the rest angles and ``k2`` of ``train_rows`` at their measured
    pressures (weights 1/sigma, the steady fit's defaults), predict ``test_rows``.

    Returns
    -------
    BalanceFit
    """
    sigma = {**STEADY_SIGMA, **(sigma or {})}
    free = list(free)
    train_rows = np.asarray(train_rows, int)
    scale = np.array([params.scale_of(n) for n in free])
    lo = np.array([SPEC_BY_NAME[n].bounds[0] for n in free]) / scale
    hi = np.array([SPEC_BY_NAME[n].bounds[1] for n in free]) / scale
    nan_residual = 1e3  # a row without a rest angle: far worse than any fitted row

    def at(z: FloatArray | Sequence[float]) -> ParameterSet:
        return params.replace(**{n: float(v * s) for n, v, s in zip(free, z, scale)})

    def residual(z: FloatArray) -> FloatArray:
        th, k2 = rest_angles(at(z), table, train_rows)
        r = np.r_[(th - table["theta_final_deg"][train_rows]) / sigma["theta_final_deg"],
                  (k2 - table["k2_final_percent"][train_rows]) / sigma["k2_final_percent"]]
        return np.nan_to_num(r, nan=nan_residual)

    z0 = np.clip([params[n] / s for n, s in zip(free, scale)], lo, hi)
    sol = least_squares(residual, z0, bounds=(lo, hi), diff_step=1e-6, x_scale=1.0)
    fitted = at(sol.x)
    span = hi - lo
    on_bound = [n for n, z, a, b, s in zip(free, sol.x, lo, hi, span)
                if min(z - a, b - z) < _BOUND_SHARE * s]
    th, k2 = rest_angles(fitted, table)

    def scores(rows: ArrayLike) -> dict[str, float]:
        rows = np.asarray(rows, int)
        return {"theta_final_deg": rmse(th[rows], table["theta_final_deg"][rows]),
                "k2_final_percent": rmse(k2[rows], table["k2_final_percent"][rows])}
    return BalanceFit(label, fitted, {n: fitted[n] for n in free}, on_bound,
                      scores(train_rows), scores(test_rows), th)


def law_family(force_map: Columns, base: ParameterSet | None = None
               ) -> list[tuple[str, ParameterSet]]:
    """Force laws that all agree with a force map: the braid law fitted to every rest
    length and with each length held out in turn, as ``(label, ParameterSet)`` on the
    actuator quantities of ``base`` (default: the calibrated set's)."""
    base = base or default_parameters("calibrated")
    lengths = np.unique(force_map["rest_length_m"])
    every = np.arange(len(force_map["force_n"]))
    fits = [("braid law, every length", every)]
    fits += [(f"braid law without L0 = {100 * L:.1f} cm",
              np.nonzero(~np.isclose(force_map["rest_length_m"], L))[0]) for L in lengths]
    out = []
    for label, rows in fits:
        law = fit_law("braid", force_map, rows, default_parameters("datasheet"))
        out.append((label, measured_force_parameters(base).replace(**law.values)))
    return out


def law_spread(table: Columns, force_map: Columns, train_rows: ArrayLike, test_rows: ArrayLike,
               base: ParameterSet | None = None) -> list[BalanceFit]:
    """:func:`fit_balance` for the datasheet surface and every law of :func:`law_family`.

    Returns
    -------
    list of BalanceFit
    """
    base = base or default_parameters("calibrated")
    laws = [("datasheet surface (eq. (3))", base)] + law_family(force_map, base)
    return [fit_balance(p, table, train_rows, test_rows, label=label) for label, p in laws]
