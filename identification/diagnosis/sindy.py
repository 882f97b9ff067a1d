"""Sparse regression (SINDy-style) of the model's residual rates on candidate features.

From measured traces (Savitzky-Golay smoothed, differentiated) the residual torque and
pressure rates of a parameter set are::

    tau_res = J (theta'' - f_omega(x, u, p)),      dp_i,res = p_i' - f_pi(x, u, p)

with ``x`` the measured state (omega from the smoothed angle). Samples near a valve switch
are left out (differentiating across the jump smears it). Each residual is regressed on a
library of features by sequentially thresholded least squares (STLSQ, Brunton et al.
2016) on standardised columns: terms whose standardised coefficient stays below
``threshold`` are dropped and the rest refitted. A residual the library explains well
(R^2 above ``flag_r2``) *after* the selected effects are in flags structure that the
candidate effects do not cover.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from pam_casadi.actuator import build_model, contraction_rates
from pam_casadi.experiment import Experiment, experiments_from_traces
from pam_casadi.measurement import Actuation, pressure_from_reading_pa
from pam_casadi.params import ParameterSet

from .._typing import Columns, FloatArray

#: feature -> the effects (or model terms) it points to
HINTS = {
    "1": "a constant torque: mounting_asymmetry or a load torque",
    "theta": "a stiffness error: force_scale, K_S or mounting_asymmetry",
    "omega": "viscous damping (the damper R)",
    "tanh(omega/0.05)": "dry friction: coulomb_friction or hysteresis",
    "p1-p2": "a pressure-proportional force error: force_scale",
    "theta*(p1+p2)": "a pressure-dependent stiffness: force_scale",
    "dp_model": "the whole pressure rate scaled: dead_volume, polytropic or C",
    "hold*p": "pressure decay while holding: leakage",
    "fill": "filling flow short of the model's: supply_droop",
    "exhaust*p": "exhaust flow error: C or valve_delay",
    "kdot*p": "the volume-change term: polytropic",
    "1 (pressure)": "a constant pressure drift",
}


def _stlsq(a: FloatArray, b: FloatArray, threshold: float = 0.1, iters: int = 10
           ) -> tuple[FloatArray, float]:
    """Sequentially thresholded least squares of ``b`` on the columns of ``a``: the
    coefficients and R^2."""
    scale = a.std(axis=0)
    scale[scale == 0] = 1.0
    an = a / scale
    bs = b.std() or 1.0
    coef, *_ = np.linalg.lstsq(an, b / bs, rcond=None)
    for _ in range(iters):
        small = np.abs(coef) < threshold
        coef[small] = 0.0
        big = ~small
        if not big.any():
            break
        coef[big], *_ = np.linalg.lstsq(an[:, big], b / bs, rcond=None)
    coef = coef * bs / scale
    pred = a @ coef
    ss = float(np.sum((b - b.mean()) ** 2)) or 1.0
    return coef, 1.0 - float(np.sum((b - pred) ** 2)) / ss


def _uniform_step(e: Experiment) -> float | None:
    """Sample step of an experiment with angle and both pressures on a uniform grid of at
    least 100 samples, else None."""
    if not all(e.mask(c).all() for c in ("theta_deg", "p1_kpa", "p2_kpa")):
        return None
    t = e.t_s
    if t.size < 100:
        return None
    dt = float(np.median(np.diff(t)))
    return dt if np.ptp(np.diff(t)) <= 1e-6 * max(dt, 1e-9) else None


def _experiment_rates(e: Experiment, params: ParameterSet, model: Any, dt: float,
                      guard_s: float, window_theta_s: float, window_p_s: float
                      ) -> dict[str, FloatArray]:
    """Smoothed state, residual rates and features of one experiment (samples kept)."""
    t, pa = e.t_s, params["p_atm_pa"]
    wt = max(5, int(round(window_theta_s / dt)) | 1)
    w = max(5, int(round(window_p_s / dt)) | 1)
    theta = np.radians(e.signal("theta_deg"))
    th, om, al = (savgol_filter(theta, wt, 3, deriv=k, delta=dt) for k in range(3))
    # through the sensor edge: absolute pressures behind the smoothed readings
    p_abs = [pressure_from_reading_pa(savgol_filter(e.signal(f"p{i}_kpa"), w, 3), params, i)
             for i in (1, 2)]
    dp1, dp2 = (savgol_filter(e.signal(f"p{i}_kpa"), w, 3, deriv=1, delta=dt) * 1e3
                for i in (1, 2))
    # through the actuation edge: what the valves did at each sample
    actuation = Actuation.of(params)
    u1, u2 = (np.asarray(v, float) for v in actuation.applied_codes(e.schedule, t))
    x = np.vstack([th, om, p_abs[0], p_abs[1]])
    f = np.array(model.ode.map(t.size)(x, np.vstack([u1, u2]),
                                       np.tile(params.vector()[:, None], (1, t.size))))
    sw = actuation.applied(e.schedule).t_s
    keep = np.min(np.abs(t[:, None] - sw[None, :]), axis=1) > guard_s
    keep &= (t > t[0] + guard_s) & (t < t[-1] - guard_s)
    p1, p2 = p_abs[0] - pa, p_abs[1] - pa
    vals = {"tau": params["J_kgm2"] * (al - f[1]), "dp1": dp1 - f[2], "dp2": dp2 - f[3],
            "theta": th, "omega": om, "p1": p1, "p2": p2, "u1": u1, "u2": u2,
            "kdot": contraction_rates(om, params)[1], "dp1_model": f[2], "dp2_model": f[3]}
    return {k: v[keep] for k, v in vals.items()}


def residual_rates(experiments: Iterable[Experiment] | dict[str, Columns],
                   params: ParameterSet, guard_s: float = 0.04, window_theta_s: float = 0.08,
                   window_p_s: float = 0.04) -> dict[str, FloatArray] | None:
    """Stacked features and residual rates of all experiments with angle and pressures.

    ``experiments``: :class:`~pam_casadi.experiment.Experiment` objects (or the
    ``{name: columns}`` of :func:`pam_casadi.data.load_traces`). The smoothing windows
    (cubic Savitzky-Golay) are long enough that the differentiated sensor noise does not
    swamp the residuals, short against the arm's oscillation period (about 0.3 s) and the
    pressure transients. Pressures enter through the sensor edge, valve codes through the
    actuation edge (:mod:`pam_casadi.measurement`).
    """
    exps = (experiments_from_traces(experiments) if isinstance(experiments, dict)
            else experiments)
    model = build_model()
    parts = []
    for e in exps:
        dt = _uniform_step(e)
        if dt is not None:
            parts.append(_experiment_rates(e, params, model, dt, guard_s, window_theta_s,
                                           window_p_s))
    if not parts:
        return None
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _library(r: Mapping[str, FloatArray]
             ) -> tuple[dict[str, FloatArray], list[dict[str, FloatArray]]]:
    """The torque library and each muscle's pressure-rate library (feature -> column)."""
    mpa = 1e-6
    torque = {"1": np.ones_like(r["theta"]), "theta": r["theta"], "omega": r["omega"],
              "tanh(omega/0.05)": np.tanh(r["omega"] / 0.05),
              "p1-p2": (r["p1"] - r["p2"]) * mpa,
              "theta*(p1+p2)": r["theta"] * (r["p1"] + r["p2"]) * mpa}
    press = []
    for i, sign in ((1, -1), (2, 1)):
        p, u = r[f"p{i}"], r[f"u{i}"]
        press.append({"1 (pressure)": np.ones_like(p), "dp_model": r[f"dp{i}_model"],
                      "hold*p": (u == 0) * p * mpa, "fill": (u > 0) * 1.0,
                      "exhaust*p": (u < 0) * p * mpa, "kdot*p": sign * r["kdot"] * p * mpa})
    return torque, press


def sparse_regression(experiments: Iterable[Experiment] | dict[str, Columns],
                      params: ParameterSet, threshold: float = 0.1) -> dict[str, Any] | None:
    """STLSQ of the residual torque [N m] and pressure rates [Pa/s] (see module docstring).

    Returns
    -------
    dict or None
        ``targets``: name -> ``{"terms": [{feature, coefficient, hint}], "r2"}``; None when
        no experiment has angle and both pressures on a uniform grid.
    """
    r = residual_rates(experiments, params)
    if r is None or r["tau"].size < 20:
        return None
    torque, press = _library(r)
    out: dict[str, Any] = {}
    names = list(torque)
    coef, r2 = _stlsq(np.column_stack([torque[n] for n in names]), r["tau"], threshold)
    out["torque_nm"] = {"terms": [{"feature": n, "coefficient": float(c), "hint": HINTS[n]}
                                  for n, c in zip(names, coef) if c != 0], "r2": r2,
                        "rms": float(np.sqrt(np.mean(r["tau"] ** 2)))}
    # both muscles' pressure rates share one library (the effects act on both alike)
    names = list(press[0])
    a = np.vstack([np.column_stack([lib[n] for n in names]) for lib in press])
    b = np.r_[r["dp1"], r["dp2"]]
    coef, r2 = _stlsq(a, b, threshold)
    out["pressure_rate_pa_s"] = {"terms": [{"feature": n, "coefficient": float(c),
                                            "hint": HINTS[n]}
                                           for n, c in zip(names, coef) if c != 0], "r2": r2,
                                 "rms": float(np.sqrt(np.mean(b ** 2)))}
    return {"targets": out, "threshold": threshold, "n_samples": int(r["tau"].size)}


def flag_unexplained(after: Mapping[str, Any] | None, flag_r2: float = 0.3
                     ) -> list[dict[str, Any]]:
    """Residual structure left after the selected effects (targets with R^2 > flag_r2)."""
    if not after:
        return []
    return [{"target": k, "r2": v["r2"], "terms": [t["feature"] for t in v["terms"]]}
            for k, v in after["targets"].items() if v["r2"] > flag_r2 and v["terms"]]
