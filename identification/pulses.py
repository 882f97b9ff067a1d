"""Inlet conductance and volume law from the pressure rise per inlet pulse (isometric).

One pulse is the model's own filling of a muscle held at fixed contraction: the pressure
ODE :func:`pam_casadi.muscle.pressure_rate` (eq. 8, ``dV/dt = 0``) fed by the fill flow
:func:`pam_casadi.actuator.muscle_inflow` (ISO 6358, eq. 6), integrated by RK4 over the
effective opening ``pulse_ms - t_lost``, with the volume law and the sensor edge of the
parameter vector. Nothing of the physics is written here.

The rig (data/README.md) is not the paper's: its valve, its tubing, its compressor. What
it can give the actuator model is the structure: which volume law holds across
contractions, the flow form, and that a short pulse loses a fixed part of its opening to
the valve's dead times (``t_lost``). Its conductance value is the rig valve's.

Unknowns handled as fitted rig constants: the supply pressure (the README says it is not
recorded; the saturated pulses at the end of every inflation pin it), the lost opening
``t_lost`` (opening dead time minus closing dead time; 5 and 10 ms pulses separate it from
C), and, for the "+ dead volume" laws, the tubing volume. The sensor reads 8.2 kPa at
atmosphere (the README's ADC 35): that offset is the sensor edge's
``p1_sensor_offset_pa`` and is taken off every reading. Pulses that did not open the valve
(rise below 0.5 kPa far below supply, as the README warns) are left out and counted.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from pam_casadi.actuator import muscle_inflow
from pam_casadi.errors import PamError
from pam_casadi.measurement import pressure_from_reading_pa, pressure_reading_kpa
from pam_casadi.metrics import rmse
from pam_casadi.muscle import pressure_rate
from pam_casadi.params import NAMES, ParameterSet, default_parameters, symbols
from pam_casadi.results import JsonResult
from pam_casadi.simulate import rk4
from pam_casadi.volume import D0_M, REFERENCE_COEFFICIENTS_M3, VolumeGeometry

from ._typing import FloatArray, IntArray

#: the rig's pressure reading at atmospheric pressure [kPa] (data README, ADC 35)
RIG_SENSOR_OFFSET_KPA = 8.2
VOLUME_LAWS = ("geometric", "reference", "geometric+dead", "reference+dead")
RK4_STEPS = 6
_VOLUME_NAMES = ["V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3"]
#: fitted rig constants: name, scale, bounds (SI)
RIG_FREE = {"C_m3_per_s_pa": (1e-9, (1e-12, 1e-7)), "p_supply_pa": (7e5, (2e5, 1.2e6)),
            "t_lost_s": (1e-3, (-5e-3, 4.9e-3)), "dead_volume_m3": (1e-5, (0.0, 2e-4)),
            "b_critical": (0.433, (0.05, 0.95)), "subsonic_index_m": (0.5, (0.2, 2.0))}
#: flow forms of the valve: ISO 6358-1 (the paper's eq. (6), subsonic index m = 0.5) and
#: ISO 6358-2 (m measured: fitted here as a rig constant)
FLOW_FORMS = ("iso6358-1", "iso6358-2")


def volume_coefficients(law: str, l0_m: float, alpha0_rad: float) -> Any:
    """``[a, b, c, d]`` of eq. (9) [m3] for a muscle of rest length ``l0_m``.

    ``geometric``: the ideal braided cylinder (:class:`pam_casadi.volume.VolumeGeometry`);
    ``reference``: the public re-implementation's cubic for 0.25 m, scaled by l0 / 0.25.
    """
    if law.startswith("geometric"):
        return VolumeGeometry(l0_m, D0_M, alpha0_rad).coefficients
    if law.startswith("reference"):
        return [c * l0_m / 0.25 for c in REFERENCE_COEFFICIENTS_M3]
    raise PamError(f"unknown volume law {law!r}; use one of {list(VOLUME_LAWS)}")


def _pulse_function() -> Any:
    """CasADi ``(p_before_read_kpa, k, t_open_s, p) -> p_after_read_kpa``."""
    p, prm = symbols()
    pb, k, t = ca.SX.sym("pb"), ca.SX.sym("k"), ca.SX.sym("t")
    x = pressure_from_reading_pa(pb, prm, 1)  # the rig's one inlet sensor, the sensor edge
    h = ca.fmax(t, 0) / RK4_STEPS

    def f(pa: Any) -> Any:
        return pressure_rate(pa, k, 0.0, muscle_inflow(pa, 1.0, 0.0, prm), prm)
    x = rk4(f, x, h, RK4_STEPS)
    return ca.Function("pam_pulse", [pb, k, t, p], [pressure_reading_kpa(x, prm, 1)])


_PULSE: list[Any] = []


def pulse_function() -> Any:
    """The cached :func:`_pulse_function`."""
    if not _PULSE:
        _PULSE.append(_pulse_function())
    return _PULSE[0]


_PULSE_DERIVATIVES: dict[tuple[str, ...], Any] = {}


def pulse_derivative_function(free: Sequence[str]) -> Any:
    """CasADi ``(p_before_read_kpa, k, t_open_s, p) -> (p_after_read_kpa, d/d[free..., t])``:
    the pulse of :func:`pulse_function` and its derivatives by the parameter-vector entries
    ``free`` and by the opening, as one SX function (one evaluation per iterate of a fit)."""
    names = tuple(free)
    if names not in _PULSE_DERIVATIVES:
        p, _ = symbols()
        pb, k, t = ca.SX.sym("pb"), ca.SX.sym("k"), ca.SX.sym("t")
        y = pulse_function()(pb, k, t, p)
        by = ca.vertcat(*[p[NAMES.index(n)] for n in names], t)
        _PULSE_DERIVATIVES[names] = ca.Function("pam_pulse_derivatives", [pb, k, t, p],
                                                [y, ca.jacobian(y, by)])
    return _PULSE_DERIVATIVES[names]


def _residual_and_jacobian(free: list[str], scale: FloatArray, pm: FloatArray,
                           data: Mapping[str, Any], rows: IntArray
                           ) -> tuple[Callable[[FloatArray], FloatArray],
                                      Callable[[FloatArray], FloatArray]]:
    """Residual ``z -> p_after model - measured`` [kPa] of the scaled rig constants ``z``
    (``free`` times ``scale``; ``t_lost_s`` shortens every opening) and its Jacobian, both
    from one mapped evaluation per iterate (``least_squares`` asks for the Jacobian at the
    point whose residual it has just taken)."""
    it = free.index("t_lost_s")
    in_vector = [n for n in free if n != "t_lost_s"]
    idx = [NAMES.index(n) for n in in_vector]
    cols = [free.index(n) for n in in_vector]
    g = pulse_derivative_function(in_vector).map(len(rows), "thread", 2)
    pb = data["p_before_kpa"][rows][None, :]
    k = data["contraction"][rows][None, :]
    t_nominal = data["pulse_ms"][rows] / 1e3
    measured = data["p_after_kpa"][rows]
    pm = pm.copy()
    cache: dict[bytes, tuple[FloatArray, FloatArray]] = {}

    def evaluate(z: FloatArray) -> tuple[FloatArray, FloatArray]:
        key = np.asarray(z, float).tobytes()
        if key not in cache:
            cache.clear()
            pm[idx, :] = (np.asarray(z)[cols] * scale[cols])[:, None]
            y, dy = g(pb, k, (t_nominal - z[it] * scale[it])[None, :], pm)
            dy = np.array(dy).reshape(len(rows), len(in_vector) + 1)  # rows x (free, t)
            jac = np.empty((len(rows), len(free)))
            jac[:, cols] = dy[:, :-1] * scale[cols]
            jac[:, it] = -dy[:, -1] * scale[it]
            cache[key] = (np.array(y).ravel() - measured, jac)
        return cache[key]

    def residual(z: FloatArray) -> FloatArray:
        return evaluate(z)[0]

    def jacobian(z: FloatArray) -> FloatArray:
        return evaluate(z)[1]

    return residual, jacobian


#: below this reading [kPa] the rubber is not yet expanded onto the braid and no
#: braided-cylinder volume law holds (the first pulses rise 5-10 kPa more than any does)
MIN_P_BEFORE_KPA = 100.0


def usable_rows(data: Mapping[str, Any], min_rise_kpa: float = 0.5, margin_kpa: float = 100.0,
                min_p_before_kpa: float = MIN_P_BEFORE_KPA) -> IntArray:
    """Rows to fit: pulses from at least ``min_p_before_kpa``, except those that did not
    open the valve (rise below ``min_rise_kpa`` while more than ``margin_kpa`` below the
    highest plateau)."""
    rise = data["p_after_kpa"] - data["p_before_kpa"]
    top = np.nanmax(data["p_after_kpa"])
    dud = (rise < min_rise_kpa) & (data["p_before_kpa"] < top - margin_kpa)
    return np.flatnonzero(np.isfinite(data["p_after_kpa"]) & ~dud
                          & (data["p_before_kpa"] >= min_p_before_kpa))


@dataclass
class PulseModel(JsonResult):
    """The rig: a parameter set plus the volume law and the lost opening.

    Attributes
    ----------
    params : ParameterSet
        C, supply pressure, dead volume, sensor offset as fitted / fixed.
    volume_law : str
    t_lost_s : float
    alpha0_rad : float
        Braid angle for the geometric volume law.
    flow_form : str
        One of :data:`FLOW_FORMS` (the subsonic index itself is in ``params``).
    """

    params: ParameterSet
    volume_law: str
    t_lost_s: float
    alpha0_rad: float
    flow_form: str = "iso6358-1"

    def to_dict(self) -> dict[str, Any]:
        """The rig model's settings beyond its parameter set (JSON types)."""
        return {"volume_law": self.volume_law, "t_lost_s": self.t_lost_s,
                "alpha0_rad": self.alpha0_rad, "flow_form": self.flow_form}

    def predict(self, data: Mapping[str, Any], rows: ArrayLike | None = None) -> FloatArray:
        """Predicted ``p_after_kpa`` (readings) at the rows (all by default)."""
        rows = np.arange(len(data["p_before_kpa"])) if rows is None else np.asarray(rows, int)
        return _predict(self.params.vector(), self.volume_law, self.t_lost_s,
                        self.alpha0_rad, data, rows)


def _row_vectors(pv: ArrayLike, law: str, alpha0: float, data: Mapping[str, Any],
                 rows: IntArray) -> FloatArray:
    """Parameter vector per row: the volume law's coefficients for the row's rest length."""
    pm = np.repeat(np.asarray(pv, float)[:, None], len(rows), axis=1)
    idx = [NAMES.index(n) for n in _VOLUME_NAMES]
    for j, r in enumerate(rows):
        pm[idx, j] = volume_coefficients(law, data["rest_length_m"][r], alpha0)
    return pm


def _predict(pv: ArrayLike, law: str, t_lost: float, alpha0: float, data: Mapping[str, Any],
             rows: IntArray) -> FloatArray:
    """Predicted readings after the pulses of ``rows``, with the parameter vector ``pv``."""
    if len(rows) == 0:
        return np.zeros(0)
    f = pulse_function().map(len(rows))
    t = data["pulse_ms"][rows] / 1e3 - t_lost
    out = f(data["p_before_kpa"][rows], data["contraction"][rows], t,
            _row_vectors(pv, law, alpha0, data, rows))
    return np.array(out).ravel()


def rig_constants(law: str, flow_form: str) -> list[str]:
    """The rig constants a pulse fit frees: C, the supply pressure and the lost opening
    ``t_lost``, the dead volume for ``+dead`` volume laws, the subsonic index m for the
    ``iso6358-2`` flow form."""
    return ["C_m3_per_s_pa", "p_supply_pa", "t_lost_s"] + (
        ["dead_volume_m3"] if law.endswith("+dead") else []) + (
        ["subsonic_index_m"] if flow_form == "iso6358-2" else [])


def pulses_needed(law: str, flow_form: str) -> int:
    """Fewest pulses a fit of ``law`` and ``flow_form`` takes: two per rig constant."""
    return 2 * len(rig_constants(law, flow_form))


@dataclass
class PulseFit:
    """One volume law fitted to pulses: the model, the values, bounds hit, RMSE of rise."""

    model: PulseModel
    values: dict[str, float]
    std_error: dict[str, float | None]
    on_bound: list[str]
    rmse_kpa: float
    time_s: float


def fit_pulses(data: Mapping[str, Any], rows: ArrayLike, law: str = "geometric+dead",
               start: ParameterSet | None = None, flow_form: str = "iso6358-1") -> PulseFit:
    """Fit C, the supply pressure, ``t_lost`` (and the dead volume for ``+dead`` laws; the
    subsonic index m for the ``iso6358-2`` flow form) to the measured ``p_after_kpa`` of
    ``rows`` (0-based)."""
    if flow_form not in FLOW_FORMS:
        raise PamError(f"unknown flow form {flow_form!r}; use one of {list(FLOW_FORMS)}")
    t0 = time.perf_counter()
    start = start or default_parameters("datasheet")
    base = start.replace(p1_sensor_offset_pa=RIG_SENSOR_OFFSET_KPA * 1e3, dead_volume_m3=0.0,
                         leak_C_m3_per_s_pa=0.0, polytropic_n=1.0, valve1_flow_scale=1.0,
                         subsonic_index_m=0.5)
    alpha0 = start["braid_alpha0_rad"] if "braid_alpha0_rad" in start.values else 0.44
    free = rig_constants(law, flow_form)
    rows = np.asarray(rows, int)
    if len(rows) < pulses_needed(law, flow_form):
        raise PamError(f"{len(rows)} pulses cannot determine {len(free)} rig constants")
    scale = np.array([RIG_FREE[n][0] for n in free])
    lo = np.array([RIG_FREE[n][1][0] for n in free]) / scale
    hi = np.array([RIG_FREE[n][1][1] for n in free]) / scale
    pm = _row_vectors(base.vector(), law, alpha0, data, rows)
    resid, jac_of = _residual_and_jacobian(free, scale, pm, data, rows)
    first = {"C_m3_per_s_pa": start["C_m3_per_s_pa"] / 1e-9 * 0.3, "p_supply_pa": 7.3e5 / 7e5}
    z0 = np.clip([first.get(n, 1.0) for n in free], lo + 1e-3 * (hi - lo),
                 hi - 1e-3 * (hi - lo))
    sol = least_squares(resid, z0, jac=jac_of, bounds=(lo, hi), method="trf", xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=200)
    vals = {n: float(v * s) for n, v, s in zip(free, sol.x, scale)}
    jac = jac_of(sol.x) / scale
    dof = max(len(rows) - len(free), 1)
    s2 = float(sol.fun @ sol.fun) / dof
    se: dict[str, float | None]
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
        se = {n: float(np.sqrt(max(cov[i, i], 0))) for i, n in enumerate(free)}
    except np.linalg.LinAlgError:
        se = {n: None for n in free}
    on_bound = [n for n, v, a, b in zip(free, sol.x, lo, hi) if min(v - a, b - v) < 1e-4 * (b - a)]
    pset = base.replace(**{n: v for n, v in vals.items() if n != "t_lost_s"})
    model = PulseModel(pset, law, vals["t_lost_s"], alpha0, flow_form)
    return PulseFit(model, vals, se, on_bound, float(np.sqrt(np.mean(sol.fun ** 2))),
                    time.perf_counter() - t0)


def _groups(data: Mapping[str, Any], rows: IntArray, by: str) -> list[tuple[str, IntArray]]:
    """The folds of ``rows``: by rest length, or by contraction band."""
    l0, k = data["rest_length_m"][rows], data["contraction"][rows]
    if by == "length":
        return [(f"L0 = {a:g} m", rows[l0 == a]) for a in np.unique(l0)]
    bands = [("k = 0", k == 0), ("0 < k < 10 %", (k > 0) & (k < 0.1)), ("k >= 10 %", k >= 0.1)]
    return [(name, rows[s]) for name, s in bands if s.any()]


def scatter_residuals(data: Mapping[str, Any], rows: ArrayLike, degree: int = 3
                      ) -> dict[float, FloatArray]:
    """The pulse table's pulse-to-pulse scatter [kPa]: per rest length, the residuals of
    the rise about a smooth curve of the pressure before the pulse.

    Within one test, contraction and pulse width, the rise is a smooth function of the
    pressure before the pulse; a polynomial of ``degree`` in ``p_before_kpa`` is fitted to
    each such group (with more than ``degree + 3`` pulses) and its residuals are scaled by
    ``sqrt(n / (n - degree - 1))`` for the fitted coefficients. What remains is the
    pulse-to-pulse variation of the rig itself (the valve's opening, the supply's ripple):
    a deterministic model of the rise cannot be expected below it.

    Returns
    -------
    dict
        ``{rest length [m]: residuals [kPa]}`` for the lengths with such groups.
    """
    rows = np.asarray(rows, int)
    l0, k, ms = (data[c][rows] for c in ("rest_length_m", "contraction", "pulse_ms"))
    test = data["test"][rows] if "test" in data else np.zeros(rows.size)
    p_before = data["p_before_kpa"][rows]
    rise = data["p_after_kpa"][rows] - p_before
    keys = np.stack([l0, k, ms, test.astype(float)], axis=1)
    out: dict[float, FloatArray] = {}
    for length in np.unique(l0):
        res = []
        for key in np.unique(keys[l0 == length], axis=0):
            s = np.all(keys == key, axis=1)
            n = int(s.sum())
            if n > degree + 3:
                c = np.polyfit(p_before[s], rise[s], degree)
                res.append((rise[s] - np.polyval(c, p_before[s])) * np.sqrt(n / (n - degree - 1)))
        if res:
            out[float(length)] = np.concatenate(res)
    return out


def repeatability_kpa(data: Mapping[str, Any], rows: ArrayLike, degree: int = 3
                      ) -> dict[float, float]:
    """The pulse-to-pulse scatter [kPa] per rest length (RMS of
    :func:`scatter_residuals`): what no deterministic model of the rise can undercut."""
    return {length: float(np.sqrt(np.mean(r ** 2)))
            for length, r in scatter_residuals(data, rows, degree).items()}


def candidate_name(law: str, flow_form: str) -> str:
    """``"reference+dead"`` or ``"reference+dead, iso6358-2"``: a volume law and flow form."""
    return law if flow_form == "iso6358-1" else f"{law}, {flow_form}"


def refit_pulses(data: Mapping[str, Any], start: ParameterSet | None = None,
                 laws: Sequence[str] = VOLUME_LAWS, law: str | None = None,
                 flow_forms: Sequence[str] = FLOW_FORMS, flow_form: str | None = None
                 ) -> dict[str, Any]:
    """Fit every volume law with every flow form, cross-validate by contraction (three
    bands: k = 0, below and above 10 %, each held out in turn) and by rest length (each in
    turn), and refit the chosen candidate on all usable pulses: the best by contraction
    among those whose folds hit no bound (all, if every one does), restricted to ``law``
    and / or ``flow_form`` where given.

    Returns
    -------
    dict
        ``laws`` (per candidate name, :func:`candidate_name`: ``volume_law``,
        ``flow_form``, held-out RMSE by contraction and by rest length, folds with bounds
        hit), ``chosen``, ``fit`` (:class:`PulseFit` on all rows), ``n_rows``,
        ``n_left_out``, ``time_s``.
    """
    t0 = time.perf_counter()
    rows = usable_rows(data)
    out: dict[str, dict[str, Any]] = {}
    for name in laws:
        for form in flow_forms:
            rec: dict[str, Any] = {"volume_law": name, "flow_form": form}
            for by in ("contraction", "length"):
                folds: list[dict[str, Any]] = []
                pred: list[FloatArray] = []
                meas: list[FloatArray] = []
                for label, held in _groups(data, rows, by):
                    train = np.setdiff1d(rows, held)
                    pf = fit_pulses(data, train, name, start, form)
                    pr = pf.model.predict(data, held)
                    pred.append(pr)
                    meas.append(data["p_after_kpa"][held])
                    folds.append({"held_out": label, "rmse_kpa": rmse(pr, meas[-1]),
                                  "on_bound": pf.on_bound, "values": pf.values,
                                  "rest_length_m": float(data["rest_length_m"][held[0]])
                                  if by == "length" else None})
                rec[by] = {"rmse_kpa": rmse(np.concatenate(pred), np.concatenate(meas)),
                           "folds": folds}
            out[candidate_name(name, form)] = rec
    allowed = [n for n, r in out.items() if (law is None or r["volume_law"] == law)
               and (flow_form is None or r["flow_form"] == flow_form)]
    if not allowed:
        raise PamError(f"no fitted candidate has volume law {law!r} and flow form "
                       f"{flow_form!r}; fitted: {list(out)}")
    admissible = [n for n in allowed if not _bounds_hit(out[n])] or allowed
    chosen = min(admissible, key=lambda n: out[n]["contraction"]["rmse_kpa"])
    final = fit_pulses(data, rows, out[chosen]["volume_law"], start, out[chosen]["flow_form"])
    return {"laws": out, "chosen": chosen, "fit": final, "n_rows": int(rows.size),
            "n_left_out": int(len(data["p_before_kpa"]) - rows.size),
            "repeatability_kpa": repeatability_kpa(data, rows),
            "time_s": time.perf_counter() - t0}


def _bounds_hit(rec: Mapping[str, Any]) -> list[str]:
    """Constants on a bound in any fold of a candidate."""
    return sorted({b for by in ("contraction", "length") for f in rec[by]["folds"]
                   for b in f["on_bound"]})


def format_report(res: Mapping[str, Any]) -> str:
    """Markdown report of :func:`refit_pulses`."""
    fit = res["fit"]
    lines = ["# pam identify --pulses", "",
             f"{res['n_rows']} pulses fitted ({res['n_left_out']} left out: no rise far below "
             f"supply, or nothing measured after); {res['time_s']:.2f} s with every fold.", "",
             "## Volume laws and flow forms, held out (RMSE of the rise per pulse [kPa])",
             "", "iso6358-1: the paper's eq. (6), subsonic index m = 0.5; iso6358-2: m fitted.",
             "", "| volume law, flow form | by contraction | by rest length | worst rest length "
             "| bounds hit |", "| --- | --- | --- | --- | --- |"]
    for name, rec in res["laws"].items():
        worst = max(rec["length"]["folds"], key=lambda f: f["rmse_kpa"])
        hits = _bounds_hit(rec)
        lines.append(f"| {name}{' (chosen)' if name == res['chosen'] else ''} | "
                     f"{rec['contraction']['rmse_kpa']:.2f} | {rec['length']['rmse_kpa']:.2f} | "
                     f"{worst['rmse_kpa']:.2f} ({worst['held_out']}) | "
                     f"{', '.join(hits) or 'none'} |")
    lines += ["", "Target: with a whole rest length held out, rise within 4 kPa RMSE and no "
              "fitted constant on a bound.", ""]
    floor = res.get("repeatability_kpa") or {}
    if floor:
        lines += [f"## {res['chosen']}, each rest length held out in turn", "",
                  "The table's own scatter: the rise about a smooth curve (cubic in the "
                  "pressure before) within each test, contraction and pulse width, which no "
                  "model of the rise can undercut; the model's systematic part is what its "
                  "held-out RMSE has above it (in quadrature).", "",
                  "| rest length held out | held-out RMSE [kPa] | the table's scatter [kPa] "
                  "| systematic part [kPa] |", "| --- | --- | --- | --- |"]
        for f in res["laws"][res["chosen"]]["length"]["folds"]:
            sc = floor.get(f["rest_length_m"])
            if sc is None:
                continue
            sys_part = np.sqrt(max(f["rmse_kpa"] ** 2 - sc ** 2, 0.0))
            lines.append(f"| {f['held_out']} | {f['rmse_kpa']:.2f} | {sc:.2f} | "
                         f"{sys_part:.2f} |")
        lines.append("")
    lines += [f"## {res['chosen']}, fitted to all pulses (RMSE {fit.rmse_kpa:.2f} kPa)", "",
              "| rig constant | value | std error |", "| --- | --- | --- |"]
    units = {"C_m3_per_s_pa": "m3/(s Pa)", "p_supply_pa": "Pa", "t_lost_s": "s", "b_critical": "-",
             "dead_volume_m3": "m3", "subsonic_index_m": "-"}
    for n, v in fit.values.items():
        se = fit.std_error.get(n)
        lines.append(f"| {n} [{units[n]}] | {v:.5g} | {'-' if se is None else f'{se:.3g}'} |")
    if fit.on_bound:
        lines.append(f"\n**Structure failure**: {', '.join(fit.on_bound)} on a bound.")
    lines += ["", "The conductance is the rig valve's (not the paper's Matrix 821); what carries "
              "over to the actuator is the volume law, the flow form and the lost opening."]
    return "\n".join(lines) + "\n"


def pulse_plot(data: Mapping[str, Any], models: Mapping[str, PulseModel], path: Path | str,
               title: str = "rise per inlet pulse: model vs measured") -> Any:
    """Model against measured rise per pulse, one panel per model of ``models`` (label ->
    :class:`PulseModel`), coloured by rest length, with the line of equality and each
    panel's RMSE; the usable pulses only."""
    import matplotlib.pyplot as plt

    from pam_casadi import plots
    rows = usable_rows(data)
    measured = data["p_after_kpa"][rows] - data["p_before_kpa"][rows]
    fig, axes = plt.subplots(1, len(models), figsize=(3.8 * len(models), 3.8), squeeze=False,
                             sharex=True, sharey=True)
    top = float(np.nanmax(measured)) * 1.05
    for ax, (label, model) in zip(axes[0], models.items()):
        rise = model.predict(data, rows) - data["p_before_kpa"][rows]
        for l0 in np.unique(data["rest_length_m"][rows]):
            s = data["rest_length_m"][rows] == l0
            ax.plot(measured[s], rise[s], ".", ms=2, alpha=0.5, label=f"L0 {100 * l0:.1f} cm")
        ax.plot([0, top], [0, top], "k-", lw=0.8)
        ax.set_title(f"{label}\nRMSE {rmse(rise, measured):.2f} kPa", fontsize=9)
        ax.set_xlabel("measured rise [kPa]")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("model rise [kPa]")
    axes[0, 0].legend(fontsize=7, markerscale=4)
    fig.suptitle(title)
    return plots._save(fig, path)
