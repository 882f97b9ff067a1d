"""Where a steady table's gap lies: the mechanics or the air, row by row, with intervals.

At a rest state the two halves of the model meet at one point and can be tried apart. A
steady row reads the arm's rest angle ``theta_m`` and the muscles' pressures
``p1_m, p2_m`` once both valves hold.

*Mechanics* (force law, geometry, mounting spring, load): the static torque of
:mod:`identification.static_balance` at the row's *measured* angle and pressures,

    T_m = T(theta_m, P1_m, P2_m)
        = [F_S(k2(theta_m), P2_m) - F_S(k1(theta_m), P1_m)] r - T_L,
    k1 = k0 - r theta / l0,   k2 = k0 + dk0 + r theta / l0,

(``F_S`` the static tension, :func:`pam_casadi.muscle.static_force`: the scaled force law,
eq. (3) or the braid law, plus the mounting spring ``K_S``) must vanish (the arm is at
rest there). No air parameter enters it: valve, volume law,
dead volume and the air's dynamics cannot make it non-zero. A joint friction up to
``T_f`` holds the arm anywhere ``|T| <= T_f``, so a torque inside that allowance may be
friction rather than force law (both are mechanics).

*Air* (valve, volume law, dead volume, polytropic exponent, initial state): the model's
pneumatics fix each muscle's air content when the valves close, ``c_i = P_i V_i(k_i)^n``
(eq. (7) with the polytropic exponent), conserved from then on; the model's full steady
prediction (:func:`pam_casadi.steady.predict_steady_table`, state ``x_s``) carries it to
its own rest angle. The pressure residual at the *measured* angle,

    dP_i = c_i(x_s) / V_i(k_i(theta_m))^n - P_i,m,    i = 1, 2,

is what the pneumatics miss with the angle taken from the plant, not from the force law.
The force law enters it only through the arm's path while a valve is open (the volume,
and so the flow, along the way); the muscle whose valve stays closed (muscle 1 in
Table 3) carries its initial content to the measured angle and tests the volume law, the
geometry's contraction at that angle and the initial state alone.

For scale, the torque is also given as a muscle-2 pressure: ``-T_m / (dT/dp2)`` [kPa],
the change of ``p2`` at the measured angle that would balance it.

*Noise.* Each row's readings (``theta_m, p1_m, p2_m`` and the initial pressures the
prediction starts from) carry independent Gaussian errors of standard deviation
``sigma`` (default: the diagnosis' :data:`identification.datasets.STEADY_SIGMA`,
0.1 deg and 1 kPa, the initial pressures as the final ones). The table's rows are
averages of five runs (paper, sect. 4); its own scatter of the initial pressures over
the fifteen rows, each started from the same set-up, is 0.35 / 0.66 kPa (paper: 0.06 %
and 0.12 %; :func:`rest_state_balance` reports it from the table), below the assumed
1 kPa, and the encoder's step is 0.144 deg (2500 pulses / rev), its rounding error
0.04 deg: the default is a conservative reading noise (it is not divided by the square
root of the five runs either: the runs share the set-up's bias). Each residual is linearised in
its readings (exact CasADi derivatives for the torque and the pressures' dependence on
the angle, central differences of the prediction for the initial pressures) and the
95 % interval is ``+- 1.96 sqrt(sum_j (dr/dy_j sigma_j)^2)``: the interval of a
residual that is zero in truth. A residual outside it is *significant*. The intervals
are per row and per half (the angle's error enters both halves, which are judged
apart): of fifteen rows about one per half falls outside by chance, so the sentence
names a run of a single row less than twice outside its interval only as "marginally".
The sensors' 0.5 % calibration accuracy is a bias common to all rows, not noise: it is
the sensor offsets of the parameter set (an offset error shows in both halves).

*Verdict* per row: "mechanics" (torque significant, pressures not), "air" (a pressure
significant, torque not), "both", "neither" (within noise), "unknown" (a reading or the
prediction missing); contiguous rows with one verdict form a range. The sentence names
the runs of rows with a significant torque (their torque span, where it passes the
friction allowance, and, with a family of force laws, whether any carries them) and
the runs with a significant pressure (each muscle's span), the mechanics first when a
torque passes the friction allowance, the air first otherwise (a torque within it may be
the joint's friction: "mechanics (or joint friction)"), then the rows within noise.

In a diagnosis: ``rest_state_balance(table, report.final.params)`` (or
``report.baseline.params``) for a steady table; the result's ``sentence`` opens the
report, :func:`markdown_lines` gives its section.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache, partial
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.actuator import build_model, contractions
from pam_casadi.measurement import named, pressure_reading_kpa, state_from_readings
from pam_casadi.muscle import muscle_volume
from pam_casadi.params import ParameterSet, symbols
from pam_casadi.results import jsonable
from pam_casadi.steady import predict_steady_rows

from .._typing import Columns, FloatArray, IntArray
from ..datasets import STEADY_SIGMA

#: Joint friction the overshoot figures allow [N m]: the Coulomb friction fitted with the
#: viscous damper to the paper's two overshoot figures together with Table 3's steady rows
#: (``benchmarks/damper_fit.py``, 0.519 N m), rounded.
FRICTION_ALLOWANCE_NM = 0.52
#: Two-sided 95 % quantile of the standard normal.
Z95 = 1.959963984540054
#: Step of the central differences in the initial pressure readings [kPa].
_INITIAL_STEP_KPA = 1.0
#: The readings the residuals are linearised in, in the order of :func:`_torque_function`.
READINGS = ("theta_final_deg", "p1_final_kpa", "p2_final_kpa")
INITIAL = ("p1_initial_kpa", "p2_initial_kpa")
VERDICTS = ("mechanics", "air", "both", "neither", "unknown")


@lru_cache(maxsize=None)
def _torque_function() -> Any:
    """``(y[3] = theta deg, p1 kPa, p2 kPa readings; p) -> (T [N m], dT/dy [1 x 3])``."""
    model = build_model()
    y = ca.SX.sym("y", 3)
    p, _ = symbols()
    x = state_from_readings(y[0], y[1], y[2], named(p))
    t = model.static_torque(x[0], x[2], x[3], p)
    return ca.Function("torque_at_readings", [y, p], [t, ca.jacobian(t, y)])


@lru_cache(maxsize=None)
def _air_function() -> Any:
    """``(theta_m deg, x_s[3] = model rest readings theta deg, p1, p2 kPa; p) ->
    (pressure readings [kPa] at theta_m from the model's air content, d/dtheta_m)``."""
    model = build_model()
    th_m = ca.SX.sym("theta_m")
    ys = ca.SX.sym("ys", 3)
    p, prm = symbols()
    xs = state_from_readings(ys[0], ys[1], ys[2], named(p))
    content = model.air_content(xs, p)
    k1, k2 = contractions(th_m * np.pi / 180.0, prm)
    n = prm["polytropic_n"]
    pr = ca.vertcat(pressure_reading_kpa(content[0] / muscle_volume(k1, prm) ** n,
                                         prm, 1),
                    pressure_reading_kpa(content[1] / muscle_volume(k2, prm) ** n,
                                         prm, 2))
    return ca.Function("air_at_angle", [th_m, ys, p], [pr, ca.jacobian(pr, th_m)])


def _half_width(grad: ArrayLike, sig: FloatArray) -> float:
    """Half-width of the 95 % interval of a quantity linear in readings of std ``sig``."""
    return Z95 * float(np.sqrt(np.sum((np.asarray(grad, float) * sig) ** 2)))


def _sigma(sigma: Mapping[str, float] | None) -> dict[str, float]:
    """The readings' standard deviations: the steady fit's, changed by ``sigma``."""
    s = {**STEADY_SIGMA, **(sigma or {})}
    s.setdefault("p1_initial_kpa", s["p1_final_kpa"])
    s.setdefault("p2_initial_kpa", s["p2_final_kpa"])
    bad = [k for k in (*READINGS, *INITIAL) if not (np.isfinite(s[k]) and s[k] >= 0)]
    if bad:
        raise ValueError(f"sigma of {bad} must be finite and >= 0, got "
                         f"{[s[k] for k in bad]}")
    return s


def _torques(params: ParameterSet, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Torque and its gradient at readings ``y`` [n x 3] (NaN where a reading is)."""
    f = _torque_function()
    pv = np.asarray(params.vector(), float).ravel()
    ok = np.all(np.isfinite(y), axis=1)
    t, g = np.full(len(y), np.nan), np.full((len(y), 3), np.nan)
    if ok.any():
        tm, gm = f.map(int(ok.sum()))(y[ok].T, pv)
        t[ok] = np.asarray(tm).ravel()
        g[ok] = np.asarray(gm).reshape(-1, 3)  # the map puts the rows' 1 x 3 side by side
    return t, g


def _air(params: ParameterSet, table: Columns, rows: IntArray, theta_m: FloatArray, mode: str,
         muscle_no: int) -> tuple[FloatArray, FloatArray, FloatArray, Columns]:
    """Pressures [kPa] at the measured angles from the model's air, d/dtheta_m, d/d initial
    readings (central differences), and the model's full prediction of the rows."""
    sub = {c: np.asarray(v, float)[rows].copy() for c, v in table.items()}
    pred, _ = predict_steady_rows(sub, params, mode, muscle_no)
    f = _air_function()
    pv = np.asarray(params.vector(), float).ravel()

    def pressures(pr: Columns) -> tuple[FloatArray, FloatArray]:
        ys = np.c_[pr["theta_final_deg"], pr["p1_final_kpa"], pr["p2_final_kpa"]]
        out = np.full((len(rows), 2), np.nan)
        dth = np.full((len(rows), 2), np.nan)
        for j in range(len(rows)):
            if np.all(np.isfinite(ys[j])) and np.isfinite(theta_m[j]):
                a, b = f(theta_m[j], ys[j], pv)
                out[j], dth[j] = np.asarray(a).ravel(), np.asarray(b).ravel()
        return out, dth

    base, dth = pressures(pred)
    dinit = np.full((len(rows), 2, 2), np.nan)  # row, muscle, initial reading
    for k, col in enumerate(INITIAL):
        side: list[FloatArray] = []
        for s in (1.0, -1.0):
            moved = {**sub, col: sub[col] + s * _INITIAL_STEP_KPA}
            side.append(pressures(predict_steady_rows(moved, params, mode,
                                                      muscle_no)[0])[0])
        dinit[:, :, k] = (side[0] - side[1]) / (2 * _INITIAL_STEP_KPA)
    return base, dth, dinit, pred


def rest_state_balance(table: Columns, params: ParameterSet, rows: ArrayLike | None = None,
                       sigma: Mapping[str, float] | None = None,
                       law_family: Sequence[tuple[str, ParameterSet]] | None = None,
                       friction_nm: float = FRICTION_ALLOWANCE_NM, mode: str = "exhaust",
                       muscle: int = 2) -> dict[str, Any]:
    """Which subsystem carries each steady row's gap: the torque left at the measured rest
    state against the pressures the air gives at the measured angle (see the module).

    Parameters
    ----------
    table : dict
        Steady-state columns (:func:`pam_casadi.data.load_steady_table`): ``t_open_s``,
        the initial and final pressure readings [kPa gauge], ``k2_final_percent``,
        ``theta_final_deg`` [deg].
    params : ParameterSet
        The model on trial (a diagnosis' baseline or final parameter set). Its steady
        prediction starts each row from the row's initial readings and opens ``muscle``'s
        valve in ``mode`` for ``t_open_s``.
    rows : sequence of int, optional
        0-based rows (all by default); the output numbers them from 1.
    sigma : dict, optional
        Standard deviation of each reading's error, by column (``theta_final_deg`` [deg],
        ``p1_final_kpa``, ``p2_final_kpa``, ``p1_initial_kpa``, ``p2_initial_kpa`` [kPa]);
        missing ones from :data:`identification.datasets.STEADY_SIGMA`, the initial
        pressures as the final ones.
    law_family : list of (str, ParameterSet), optional
        Other force laws to try at the same rest states, as ``(label, params)``, e.g.
        ``[(f.label, f.params) for f in static_balance.law_spread(table, force_map,
        train, test)]`` (each law with its geometry fitted) or
        :func:`identification.static_balance.law_family`. Only their torque is evaluated.
    friction_nm : float
        Joint friction the arm may rest against [N m] (default
        :data:`FRICTION_ALLOWANCE_NM`): a torque within it is reported as such.
    mode : {"exhaust", "fill"}
    muscle : {1, 2}
        The table's experiment (:func:`pam_casadi.steady.predict_steady_table`; Table 3:
        muscle 2 exhausted).

    Returns
    -------
    dict
        JSON-serialisable (NaN as None):

        ``rows`` : list of dict, per row
            ``row`` (1-based), ``t_open_s`` and the readings ``theta_final_deg``,
            ``p1_final_kpa``, ``p2_final_kpa``; ``torque_nm`` (T_m), ``torque_ci95`` (the
            95 % interval of a true zero, ``[-h, h]``), ``torque_significant``,
            ``beyond_friction`` (``|T_m| > friction_nm``), ``torque_as_p2_kpa``
            (``-T_m / (dT/dp2)``); ``pressure_kpa``: ``{"p1", "p2"}`` the air's pressure
            residual at the measured angle, ``pressure_ci95``: ``{"p1", "p2"}``
            intervals, ``pressure_significant``; ``prediction_residual``: the full steady
            prediction minus the readings (``theta_deg``, ``p1_kpa``, ``p2_kpa``);
            ``k2_at_angle_percent``: the model's ``k2`` at the measured angle minus
            ``k2_final_percent`` (the geometry's check; not in the verdict);
            ``laws`` (with ``law_family``): label -> torque [N m]; ``subsystem``: one
            of :data:`VERDICTS`.
        ``ranges`` : list of dict
            Contiguous rows with one verdict: ``rows`` ([first, last], 1-based),
            ``subsystem``, ``t_open_s`` and the readings (the regime) [first, last],
            ``torque_nm`` [smallest, largest
            in magnitude], ``pressure_kpa`` (largest air residual's magnitude, either
            muscle), ``beyond_friction_from`` (first row above the friction, or None),
            ``laws_carrying`` (labels of family laws whose torque is within noise on
            every row of the range; with ``law_family``).
        ``sentence`` : str
            Where the gap lies, with its numbers.
        ``noise_model`` : str;  ``sigma`` : dict;  ``initial_pressure_scatter_kpa`` :
        [p1, p2] standard deviation of the table's initial readings over the rows;
        ``friction_allowance_nm`` : float;  ``n_laws`` : int.
    """
    n_all = len(table["theta_final_deg"])
    idx = np.arange(n_all) if rows is None else np.asarray(rows, int)
    if idx.size == 0:
        raise ValueError("rest_state_balance needs at least one row")
    if not np.isfinite(friction_nm) or friction_nm < 0:
        raise ValueError(f"friction_nm must be finite and >= 0, got {friction_nm}")
    sig = _sigma(sigma)
    col = {c: np.asarray(table[c], float)[idx] for c in (*READINGS, *INITIAL, "t_open_s")}
    y = np.c_[[col[c] for c in READINGS]].T
    s_y = np.array([sig[c] for c in READINGS])
    s_init = np.array([sig[c] for c in INITIAL])

    torque, grad = _torques(params, y)
    h_t = np.array([_half_width(g, s_y) for g in grad])
    air, dth, dinit, pred = _air(params, table, idx, col["theta_final_deg"], mode, muscle)
    d_air = air - np.c_[col["p1_final_kpa"], col["p2_final_kpa"]]
    # each pressure residual: the angle through the volume, its own reading (-1), the
    # initial readings through the prediction
    h_air = np.full((idx.size, 2), np.nan)
    for j in range(idx.size):
        for m in range(2):
            g = np.r_[dth[j, m] * s_y[0], s_y[1 + m], dinit[j, m] * s_init]
            h_air[j, m] = Z95 * np.sqrt(np.sum(g ** 2))
    laws = [(label, _torques(p, y)) for label, p in (law_family or [])]
    # the geometry's own check: the model's k2 at the measured angle minus the reading
    _, k2 = contractions(np.radians(col["theta_final_deg"]),
                         {n: params[n] for n in ("k0", "k0_offset", "r_m", "l0_m")})
    k2_gap = 100.0 * np.asarray(k2, float) - np.asarray(table["k2_final_percent"],
                                                         float)[idx]

    out_rows: list[dict[str, Any]] = []
    for j, i in enumerate(idx):
        t_ok = np.isfinite(torque[j]) and np.isfinite(h_t[j])
        a_ok = np.all(np.isfinite(d_air[j])) and np.all(np.isfinite(h_air[j]))
        t_sig = bool(t_ok and abs(torque[j]) > h_t[j])
        a_sig = [bool(a_ok and abs(d_air[j, m]) > h_air[j, m]) for m in range(2)]
        if not (t_ok and a_ok):
            verdict = "unknown"
        else:
            verdict = {(True, True): "both", (True, False): "mechanics",
                       (False, True): "air", (False, False): "neither"}[(t_sig, any(a_sig))]
        r: dict[str, Any] = {"row": int(i) + 1, "t_open_s": col["t_open_s"][j],
             **{c: col[c][j] for c in READINGS},
             "torque_nm": torque[j], "torque_ci95": [-h_t[j], h_t[j]],
             "torque_significant": t_sig,
             "beyond_friction": bool(t_ok and abs(torque[j]) > friction_nm),
             "torque_as_p2_kpa": (-torque[j] / grad[j, 2] if t_ok and grad[j, 2] else None),
             "pressure_kpa": {"p1": d_air[j, 0], "p2": d_air[j, 1]},
             "pressure_ci95": {m: [-h_air[j, k], h_air[j, k]]
                               for k, m in enumerate(("p1", "p2"))},
             "pressure_significant": {"p1": a_sig[0], "p2": a_sig[1]},
             "k2_at_angle_percent": k2_gap[j],
             "prediction_residual": {
                 "theta_deg": pred["theta_final_deg"][j] - col["theta_final_deg"][j],
                 "p1_kpa": pred["p1_final_kpa"][j] - col["p1_final_kpa"][j],
                 "p2_kpa": pred["p2_final_kpa"][j] - col["p2_final_kpa"][j]},
             "subsystem": verdict}
        if law_family:
            r["laws"] = {label: lt[j] for label, (lt, _) in laws}
            r["_laws_carry"] = [label for label, (lt, lg) in laws
                                if np.isfinite(lt[j]) and abs(lt[j]) <= _half_width(lg[j], s_y)]
        out_rows.append(r)

    ranges = _ranges(out_rows, friction_nm, bool(law_family))
    sentence = _sentence(out_rows, friction_nm, len(laws))
    scatter: list[float | None] = [
        float(np.nanstd(np.asarray(table[c], float), ddof=1)) for c in INITIAL] \
        if n_all > 1 else [None, None]
    for r in out_rows:
        r.pop("_laws_carry", None)
    result: dict[str, Any] = {
        "rows": out_rows, "ranges": ranges,
        "sentence": sentence,
        "noise_model": (
            "independent Gaussian reading errors of each row's readings, sigma "
            f"theta {sig['theta_final_deg']:g} deg, p1/p2 final {sig['p1_final_kpa']:g} / "
            f"{sig['p2_final_kpa']:g} kPa, initial {sig['p1_initial_kpa']:g} / "
            f"{sig['p2_initial_kpa']:g} kPa; residuals linearised in the readings, "
            "intervals +-1.96 sigma of a true zero; the table's own scatter of its "
            "initial pressures over the rows is "
            + (" / ".join(f"{v:.2f}" for v in scatter) if scatter[0] is not None else "-")
            + " kPa"),
        "sigma": {c: float(sig[c]) for c in (*READINGS, *INITIAL)},
        "initial_pressure_scatter_kpa": scatter,
        "friction_allowance_nm": float(friction_nm),
        "n_laws": len(laws)}
    return jsonable(result)


#: a run of contiguous rows of :func:`rest_state_balance`
Run = list[dict[str, Any]]


def _ranges(out_rows: Sequence[dict[str, Any]], friction_nm: float, with_laws: bool
            ) -> list[dict[str, Any]]:
    """Contiguous rows with one verdict, with their regime and numbers."""
    groups: list[Run] = []
    for r in out_rows:
        if groups and groups[-1][-1]["row"] + 1 == r["row"] \
                and groups[-1][-1]["subsystem"] == r["subsystem"]:
            groups[-1].append(r)
        else:
            groups.append([r])
    out: list[dict[str, Any]] = []
    for g in groups:
        t = [r["torque_nm"] for r in g if np.isfinite(r["torque_nm"])]
        t = sorted(t, key=abs)
        p = [abs(v) for r in g for v in r["pressure_kpa"].values() if np.isfinite(v)]
        beyond = [r["row"] for r in g if r["beyond_friction"]]
        rg = {"rows": [g[0]["row"], g[-1]["row"]], "subsystem": g[0]["subsystem"],
              "t_open_s": [g[0]["t_open_s"], g[-1]["t_open_s"]],
              **{c: [g[0][c], g[-1][c]] for c in READINGS},
              "torque_nm": [t[0], t[-1]] if t else [None, None],
              "torque_ci95_max": max(r["torque_ci95"][1] for r in g),
              "pressure_kpa": max(p) if p else None,
              "pressure_ci95_max": max(max(r["pressure_ci95"]["p1"][1],
                                           r["pressure_ci95"]["p2"][1]) for r in g),
              "beyond_friction_from": beyond[0] if beyond else None}
        if with_laws:
            carry = set(g[0]["_laws_carry"])
            for r in g[1:]:
                carry &= set(r["_laws_carry"])
            rg["laws_carrying"] = sorted(carry)
        out.append(rg)
    return out


def _runs(out_rows: Sequence[dict[str, Any]], flag: Callable[[dict[str, Any]], bool]
          ) -> list[Run]:
    """Contiguous runs (by row number) of rows where ``flag(row)`` holds."""
    runs: list[Run] = []
    for r in out_rows:
        if not flag(r):
            continue
        if runs and runs[-1][-1]["row"] + 1 == r["row"]:
            runs[-1].append(r)
        else:
            runs.append([r])
    return runs


def _span(run: Run) -> str:
    """``row 4`` or ``rows 4-6``."""
    a, b = run[0]["row"], run[-1]["row"]
    return f"row {a}" if a == b else f"rows {a}-{b}"


def _spans(runs: Sequence[Run]) -> str:
    """``rows 1, 8-9`` of several runs (``row 4`` for one single row)."""
    parts = [str(run[0]["row"]) if len(run) == 1 else f"{run[0]['row']}-{run[-1]['row']}"
             for run in runs]
    return ("row " if parts == [str(runs[0][0]["row"])] else "rows ") + ", ".join(parts)


def _between(values: Sequence[float], unit: str) -> str:
    """``lo to hi unit``: smallest to largest magnitude, or by value when signs differ."""
    v = sorted(values, key=abs)
    lo, hi = v[0], v[-1]
    if np.isclose(lo, hi, rtol=0.05):
        return f"{lo:.2g} {unit}"
    if min(values) < 0 < max(values):
        return f"{min(values):.2g} to {max(values):+.2g} {unit}"
    return f"{lo:.2g} to {hi:.2g} {unit}"


def _marginal(run: Run, value: Callable[[dict[str, Any]], float],
              half_width: Callable[[dict[str, Any]], float]) -> bool:
    """A single row less than twice its interval outside: named, not stated."""
    return len(run) == 1 and abs(value(run[0])) < 2.0 * half_width(run[0])


def _pressure_of(muscle: str, row: Mapping[str, Any]) -> float:
    """The air's pressure residual [kPa] of ``muscle`` (``p1``, ``p2``) in a row."""
    return row["pressure_kpa"][muscle]


def _pressure_half_width(muscle: str, row: Mapping[str, Any]) -> float:
    """The half-width [kPa] of that residual's 95 % interval."""
    return row["pressure_ci95"][muscle][1]


def _sentence(out_rows: Sequence[dict[str, Any]], friction_nm: float, laws: int) -> str:
    """One sentence: the runs of rows with a significant torque (mechanics) and with a
    significant pressure at the measured angle (air), each with its numbers."""
    mech = _runs(out_rows, lambda r: r["torque_significant"])
    air = _runs(out_rows, lambda r: any(r["pressure_significant"].values()))
    quiet = _runs(out_rows, lambda r: r["subsystem"] == "neither")
    unknown = _runs(out_rows, lambda r: r["subsystem"] == "unknown")
    clauses, faint = [], []
    for run in sorted(mech, key=lambda run: -max(abs(r["torque_nm"]) for r in run)):
        if _marginal(run, lambda r: r["torque_nm"], lambda r: r["torque_ci95"][1]):
            faint.append(f"{_span(run)} marginally ({run[0]['torque_nm']:.2g} N m)")
            continue
        law = "that the force law does not carry"
        if laws:
            carry = set.intersection(*(set(r["_laws_carry"]) for r in run))
            law = ("that no force law of the family carries" if not carry else
                   f"that the force law does not carry ({len(carry)} of the family's "
                   f"{laws} laws do)")
        beyond = [r["row"] for r in run if r["beyond_friction"]]
        if not beyond:
            fric = f"within the {friction_nm:.2f} N m friction allowance"
        elif beyond[0] == run[0]["row"]:
            fric = f"above the {friction_nm:.2f} N m friction allowance"
        else:
            fric = f"above the {friction_nm:.2f} N m friction allowance from row {beyond[0]}"
        clauses.append(f"{_span(run)}: a torque of "
                       f"{_between([r['torque_nm'] for r in run], 'N m')} left at the "
                       f"measured pressures and angle {law} ({fric})")
    mech_text = "; ".join(clauses + faint) if clauses else ", ".join(faint)
    clauses, faint = [], []
    for run in sorted(air, key=lambda run: -max(abs(v) for r in run
                                               for v in r["pressure_kpa"].values())):
        worst = max(("p1", "p2"), key=lambda m: abs(run[0]["pressure_kpa"][m])
                    - run[0]["pressure_ci95"][m][1])
        if _marginal(run, partial(_pressure_of, worst), partial(_pressure_half_width, worst)):
            faint.append(f"{_span(run)} marginally (muscle {worst[1]} "
                         f"{run[0]['pressure_kpa'][worst]:.2g} kPa)")
            continue
        parts = []
        for m, name in (("p1", "muscle 1"), ("p2", "muscle 2")):
            v = [r["pressure_kpa"][m] for r in run if r["pressure_significant"][m]]
            if v:
                parts.append(f"{name} by {_between(v, 'kPa')}")
        clauses.append(f"{_span(run)}: the model's air misses the pressures at the measured "
                       f"angle ({', '.join(parts)})")
    air_text = "; ".join(clauses + faint) if clauses else ", ".join(faint)
    # a torque nowhere beyond the friction may be the joint's friction (still mechanics,
    # but not evidence against the force law): then the air, if it misses, leads
    past_friction = any(r["beyond_friction"] for run in mech for r in run)
    mech_label = "mechanics" if past_friction else "mechanics (or joint friction)"
    if mech and air:
        text = (f"{mech_text}: {mech_label}; {air_text}: air" if past_friction else
                f"{air_text}: air; {mech_text}: {mech_label}")
    elif mech:
        h = max(max(r["pressure_ci95"]["p1"][1], r["pressure_ci95"]["p2"][1])
                for run in mech for r in run)
        text = (f"{mech_text}: {mech_label}, not air (pressures at the measured angle within "
                f"{h:.2g} kPa of the readings)")
    elif air:
        h = max(r["torque_ci95"][1] for run in air for r in run)
        text = (f"{air_text} while the force law balances the measured state within "
                f"{h:.2g} N m: air, not mechanics")
    else:
        text = ""
    if unknown:
        text += ("; " if text else "") + _spans(unknown) + \
            " not assessed (a reading missing or no rest state predicted)"
    if not (mech or air):
        h_t = np.nanmax([r["torque_ci95"][1] for r in out_rows])
        h_p = np.nanmax([r["pressure_ci95"][m][1] for r in out_rows for m in ("p1", "p2")])
        lead = _spans(quiet) if quiet else ""
        if lead:
            text = (f"{lead}: the static balance holds within noise (torque within "
                    f"{h_t:.2g} N m, pressures at the measured angle within {h_p:.2g} kPa): "
                    "no gap at the rest states") + ("; " + text if text else "")
    elif quiet:
        text += "; " + _spans(quiet) + " within noise"
    return text[0].upper() + text[1:] + "."


def markdown_lines(result: Mapping[str, Any]) -> list[str]:
    """Markdown of :func:`rest_state_balance`'s result: the sentence, then a table per row.

    Parameters
    ----------
    result : dict
        The output of :func:`rest_state_balance`.

    Returns
    -------
    list of str
    """
    def f(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    lines = [result["sentence"], "",
             ("Static balance at the measured rest states: torque left at the measured "
              "angle and pressures (mechanics) and the model's pressures at the measured "
              "angle minus the readings (air), 95 % intervals of a true zero; friction "
              f"allowance {result['friction_allowance_nm']:.2f} N m; noise: "
              f"{result['noise_model']}."), "",
             ("| row | t_open [s] | torque [N m] | +- 95 % | as p2 [kPa] | p1 air [kPa] | "
              "+- 95 % | p2 air [kPa] | +- 95 % | subsystem |"),
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in result["rows"]:
        lines.append(
            f"| {r['row']} | {f(r['t_open_s'], '.2f')} | {f(r['torque_nm'], '.3f')} | "
            f"{f(r['torque_ci95'][1], '.3f')} | {f(r['torque_as_p2_kpa'], '.1f')} | "
            f"{f(r['pressure_kpa']['p1'], '.2f')} | {f(r['pressure_ci95']['p1'][1], '.2f')} | "
            f"{f(r['pressure_kpa']['p2'], '.2f')} | {f(r['pressure_ci95']['p2'][1], '.2f')} | "
            f"{r['subsystem']} |")
    return lines
