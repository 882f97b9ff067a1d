"""The air's heat exchange in a muscle, measured on the rig's raw pressure series.

Between the inlet pulses of an isometric test the pressure falls for a few hundred
milliseconds (``shared/data/festo20_isometric/README.md``): the air a pulse pushes in is
compressed nearly adiabatically and cools towards the wall's temperature at constant
volume. Two models of the same muscle, both made of the one model's physics:

* ``isothermal``: eq. (8) (:func:`pam_casadi.muscle.pressure_rate` fed by
  :func:`pam_casadi.actuator.muscle_inflow`), the paper's;
* ``thermal``: :func:`pam_casadi.muscle.thermal_rates` fed by
  :func:`pam_casadi.actuator.muscle_flows` (time constant ``heat_time_s``), the model's
  thermal variant.

Each test (a series) is simulated from the last sample before its first inlet command
at a reading of at least :data:`MIN_START_KPA` (below it the rubber is not on the braid)
to its end, pulse by pulse: the valve opens :data:`OPEN_DELAY_S` after each command for
``pulse_ms - t_lost`` (fixed-step RK4), and the muscle holds in between. Before each
pulse the pressure is set to the plateau just read (so that the error of one pulse's rise
does not carry into the next); the air temperature, which no sensor reads, carries on
from pulse to pulse. Fitted to every
reading from :data:`SENSOR_BLIND_S` after a command on (before it the inlet-side sensor
reads line pressure): the rig's C, supply pressure, dead volume, subsonic index and lost
opening (as :mod:`identification.pulses`), and for the thermal model ``heat_time_s`` and
each series' initial air temperature (a nuisance: the air is still warm from the pulses
before). Volume law: the reference cubic scaled by the rest length, plus the dead volume
(the law :mod:`identification.pulses` chooses).
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from pam_casadi.actuator import muscle_flows, muscle_inflow
from pam_casadi.errors import DataError, PamError
from pam_casadi.measurement import pressure_from_reading_pa, pressure_reading_kpa
from pam_casadi.metrics import rmse
from pam_casadi.muscle import closed_hold, pressure_rate, thermal_rates
from pam_casadi.params import NAMES, ParameterSet, default_parameters, symbols
from pam_casadi.simulate import rk4

from ._typing import FloatArray, IntArray
from .pulses import RIG_SENSOR_OFFSET_KPA, volume_coefficients

_log = logging.getLogger(__name__)

#: from an inlet command to the valve opening [s] (source README: rises start ~15 ms after)
OPEN_DELAY_S = 0.015
#: readings within this time after a command are line pressure, not the muscle's [s]
SENSOR_BLIND_S = 0.045
#: the first pulse fitted starts from a plateau of at least this reading [kPa]
MIN_START_KPA = 100.0
HOLD_STEP_S = 0.01
OPEN_RK4_STEPS = 6
VOLUME_LAW = "reference"
MODELS = ("isothermal", "thermal")
#: fitted rig constants: name -> (scale, (low, high)) in SI
FREE = {"C_m3_per_s_pa": (1e-9, (1e-12, 1e-7)), "p_supply_pa": (7e5, (2e5, 1.2e6)),
        "dead_volume_m3": (1e-5, (0.0, 2e-4)), "subsonic_index_m": (0.5, (0.2, 2.0)),
        "t_lost_s": (1e-3, (-5e-3, 4.9e-3)), "heat_time_s": (0.5, (0.02, 20.0))}
#: scale and bounds of each series' initial relative air temperature T/T_w - 1
TEMP0 = (0.01, (-0.2, 0.5))


def _step_functions(thermal: bool) -> tuple[Any, Any, Any]:
    """SX ``hold(x, k, h, p)`` (one RK4 step, valve closed) and ``pulse(x, k, t, p)``
    (valve open for ``t``), with x = [P] or [P, T/T_w - 1]."""
    p, prm = symbols()
    x = ca.SX.sym("x", 2 if thermal else 1)
    k, h, t = ca.SX.sym("k"), ca.SX.sym("h"), ca.SX.sym("t")

    def rate(xx: Any, w_fill: float) -> Any:
        if thermal:
            flows = muscle_flows(xx[0], xx[1], w_fill, 0.0, prm, prm["p_supply_pa"])
            return ca.vertcat(*thermal_rates(xx[0], xx[1], k, 0.0, flows, prm))
        return pressure_rate(xx[0], k, 0.0, muscle_inflow(xx[0], w_fill, 0.0, prm), prm)

    hold = ca.Function("hx_hold", [x, k, h, p], [rk4(lambda xx: rate(xx, 0.0), x, h)])
    xo = rk4(lambda xx: rate(xx, 1.0), x, ca.fmax(t, 0) / OPEN_RK4_STEPS, OPEN_RK4_STEPS)
    pulse = ca.Function("hx_pulse", [x, k, t, p], [xo])
    read = ca.Function("hx_read", [x, p], [pressure_reading_kpa(x[0], prm, 1)])
    return hold, pulse, read


_FUNCTIONS: dict[bool, tuple[Any, Any, Any]] = {}


def step_functions(thermal: bool) -> tuple[Any, Any, Any]:
    """:func:`_step_functions`, built once per variant."""
    if thermal not in _FUNCTIONS:
        _FUNCTIONS[thermal] = _step_functions(thermal)
    return _FUNCTIONS[thermal]


@dataclass
class Series:
    """One test's rows prepared for simulation: start row, commands, fitted samples."""

    rest_length_m: float
    contraction: float
    test: float
    start: int            # row of the initial reading
    #: (time [s], pulse [s], row read just before) after the start
    commands: list[tuple[float, float, int]]
    fit_rows: IntArray    # rows whose readings are fitted, in time order

    @property
    def label(self) -> str:
        """The series' name: rest length, contraction and test number."""
        return f"L0 {100 * self.rest_length_m:.1f} cm, k {100 * self.contraction:.1f} %, " \
               f"test {self.test:g}"


#: readings denser than half this spacing [s] (a raw log on its own grid) are fitted one
#: per spacing: the 200 Hz grid of the rig's file is a linear resampling of its logger's
#: samples, so neighbouring readings are not independent, and the relaxation after a pulse
#: (0.4-0.6 s) is resolved by one reading per 40 ms
READING_SPACING_S = 0.04


def _thinned(rows: IntArray, t: FloatArray) -> IntArray:
    """``rows`` (in time order), one per :data:`READING_SPACING_S` where their median
    spacing is below half of it; unchanged otherwise."""
    if rows.size < 3 or np.median(np.diff(t[rows])) >= READING_SPACING_S / 2:
        return rows
    keep = [0]
    for i in range(1, rows.size):
        if t[rows[i]] - t[rows[keep[-1]]] >= READING_SPACING_S - 1e-9:
            keep.append(i)
    return rows[np.array(keep, int)]


def prepare(data: Mapping[str, Any], path: Path | str | None = None) -> list[Series]:
    """The series of :func:`pam_casadi.data.load_pressure_series` data that can be fitted
    (``path`` names the file in the error raised when none can).

    A series ends before its first outlet opening (``exhaust_ms``): the model fills the
    muscle through its inlet and holds it; the exhaust phase is read by
    :func:`identification.diagnosis.relaxation.relaxations` instead. Readings denser than
    :data:`READING_SPACING_S` are thinned to it (:func:`_thinned`).
    """
    out = []
    t, pm, pr = data["t_s"], data["pulse_ms"], data["pressure_kpa"]
    ex = data.get("exhaust_ms")
    for l0, k, test, rows in data["_series"]:
        if ex is not None and (ex[rows] > 0).any():
            rows = rows[:int(np.flatnonzero(ex[rows] > 0)[0])]
        cmd = rows[pm[rows] > 0]
        in_series = set(rows.tolist())
        first = [r for r in cmd if r - 1 in in_series and np.isfinite(pr[r - 1])
                 and pr[r - 1] >= MIN_START_KPA]
        if not first:
            continue
        start = int(first[0]) - 1
        # each command with the row read just before it (the plateau it starts from)
        cmds = [(float(t[r]), pm[r] / 1e3, int(r - 1) if r - 1 in in_series else -1)
                for r in cmd if r > start]
        ct = np.array([c[0] for c in cmds])
        later = rows[rows > start]
        last_cmd = np.searchsorted(ct, t[later], side="right") - 1
        blind = (last_cmd >= 0) & (t[later] - ct[np.maximum(last_cmd, 0)] < SENSOR_BLIND_S)
        fit_rows = _thinned(later[~blind & np.isfinite(pr[later])], t)
        if fit_rows.size:
            out.append(Series(l0, k, test, start, cmds, fit_rows))
    if not out:
        raise DataError(path or "<series>", "no series has an inlet command after a "
                        f"reading of at least {MIN_START_KPA:g} kPa (column pressure_kpa) "
                        "followed by a reading outside the sensor's blind time")
    return out


#: RK4 sub-steps of every hold interval between two events of a plateau (an interval is
#: at most ``HOLD_SUBSTEPS * HOLD_STEP_S`` long: longer gaps get events that read nothing)
HOLD_SUBSTEPS = 4
#: RK4 steps of the hold from the valve's closing to the end of the sensor's blind time
BLIND_STEPS = 3


@dataclass
class SeriesPlan:
    """One series cut into plateaus (inlet command, then the readings it starts), the
    numbers :func:`plateau_function` takes per plateau, one column each.

    Attributes
    ----------
    anchor : numpy.ndarray
        1 where the plateau starts from the reading just before its command.
    p_read_kpa : numpy.ndarray
        That reading [kPa] (0 where not anchored).
    dt_anchor, dt_pre : numpy.ndarray
        Hold from the last event to the anchoring reading, and from it to the valve's
        opening [s].
    width_s : numpy.ndarray
        The commanded opening [s].
    dts : numpy.ndarray
        ``kmax x n`` hold before each event [s] (0-padded).
    read : numpy.ndarray
        ``kmax x n``: the fitted row an event reads, -1 for none.
    """

    anchor: FloatArray
    p_read_kpa: FloatArray
    dt_anchor: FloatArray
    dt_pre: FloatArray
    width_s: FloatArray
    dts: FloatArray
    read: IntArray

    @property
    def kmax(self) -> int:
        """Most events of a plateau (the rows of :attr:`dts`)."""
        return self.dts.shape[0]


def plan_series(s: Series, data: Mapping[str, Any]) -> SeriesPlan:
    """The plateaus of series ``s``: what :func:`heat_exchange.simulate_series` does
    reading by reading (each pulse started from the plateau just read, the air's
    temperature carried on), grouped per inlet command."""
    t, reading = data["t_s"], data["pressure_kpa"]
    max_gap = HOLD_SUBSTEPS * HOLD_STEP_S
    cols: list[tuple[float, float, float, float, float, list[float], list[int]]] = []
    now = float(t[s.start])
    plateau = plateau_of_rows(s, t)
    for ci, (tc, width, before) in enumerate(s.commands):
        rows = s.fit_rows[plateau == ci]
        if not rows.size and ci > plateau.max():
            break
        anchor, p_read, dt_anchor = 0.0, 0.0, 0.0
        if before >= 0 and t[before] >= now:
            dt_anchor = float(t[before] - now)
            now = float(t[before])
            if np.isfinite(reading[before]):
                anchor, p_read = 1.0, float(reading[before])
        dt_pre = max(0.0, tc + OPEN_DELAY_S - now)
        now = tc + SENSOR_BLIND_S
        dts, read = [], []
        for r in rows:
            gap = max(0.0, float(t[r] - now))
            n_extra = int(np.ceil(gap / max_gap - 1e-9)) - 1
            for _ in range(max(n_extra, 0)):
                dts.append(gap / (n_extra + 1))
                read.append(-1)
            dts.append(gap / (max(n_extra, 0) + 1))
            read.append(int(r))
            now = float(t[r])
        cols.append((anchor, p_read, dt_anchor, dt_pre, width, dts, read))
    kmax = max(1, max(len(c[5]) for c in cols))
    holds = np.zeros((kmax, len(cols)))
    reads = -np.ones((kmax, len(cols)), int)
    for j, c in enumerate(cols):
        holds[:len(c[5]), j] = c[5]
        reads[:len(c[6]), j] = c[6]
    a = np.array([c[:5] for c in cols], float).T
    return SeriesPlan(a[0], a[1], a[2], a[3], a[4], holds, reads)


_PLATEAU_FUNCTIONS: dict[tuple[bool, int, bool, int], Any] = {}


def plateau_function(thermal: bool, kmax: int, exact_hold: bool = False,
                     n_sub: int = HOLD_SUBSTEPS) -> ca.Function:
    """SX ``(x, p, k, t_lost, anchor, p_read_kpa, dt_anchor, dt_pre, width, dts) -> (x_next,
    y)``: one plateau of a series (hold, anchor at the reading, hold to the opening, the
    pulse of ``width - t_lost``, the blind hold, then ``kmax`` holds each followed by a
    reading ``y`` [kPa]); ``x = [P]`` or ``[P, T/T_w - 1]``.

    ``exact_hold``: the holds by :func:`pam_casadi.muscle.closed_hold` (exact where nothing
    leaks: the valve is closed and the muscle clamped), else by ``n_sub`` RK4 steps of the
    rates per interval between events."""
    key = (bool(thermal), int(kmax), bool(exact_hold), int(n_sub))
    if key in _PLATEAU_FUNCTIONS:
        return _PLATEAU_FUNCTIONS[key]
    hold, pulse, read = step_functions(thermal)
    p, prm = symbols()
    nx = 2 if thermal else 1
    x = ca.SX.sym("x", nx)
    k, t_lost, anchor, p_read, dt_anchor, dt_pre, width = (
        ca.SX.sym(n) for n in ("k", "t_lost", "anchor", "p_read", "dt_anchor", "dt_pre",
                               "width"))
    dts = ca.SX.sym("dts", kmax)

    def hold_for(xx: Any, dt: Any, n: int) -> Any:
        if exact_hold:
            if not thermal:
                return xx
            return ca.vertcat(*closed_hold(xx[0], xx[1], dt, prm))
        for _ in range(n):
            xx = hold(xx, k, dt / n, p)
        return xx

    xx = hold_for(x, dt_anchor, n_sub)
    p_anchor = pressure_from_reading_pa(p_read, prm, 1)
    p0 = anchor * p_anchor + (1 - anchor) * xx[0]
    xx = ca.vertcat(p0, xx[1]) if thermal else p0
    xx = hold_for(xx, dt_pre, n_sub)
    t_open = width - t_lost
    xx = pulse(xx, k, t_open, p)
    xx = hold_for(xx, SENSOR_BLIND_S - OPEN_DELAY_S - ca.fmax(t_open, 0), BLIND_STEPS)
    ys = []
    for j in range(kmax):
        xx = hold_for(xx, dts[j], n_sub)
        ys.append(read(xx, p))
    f = ca.Function("series_plateau", [x, p, k, t_lost, anchor, p_read, dt_anchor, dt_pre,
                                       width, dts], [xx, ca.vertcat(*ys)])
    _PLATEAU_FUNCTIONS[key] = f
    return f


def simulate_plan(plan: SeriesPlan, s: Series, data: Mapping[str, Any], thermal: bool,
                  pvec: Any, t_lost: Any, temp0: Any, exact_hold: bool = False,
                  n_sub: int = HOLD_SUBSTEPS) -> Any:
    """Readings [kPa] of series ``s`` at its fitted rows, in their order: the plateaus of
    ``plan`` chained (MX where any argument is MX, else numeric); ``exact_hold`` and
    ``n_sub`` as :func:`plateau_function` (exact holds only where the parameter vector has
    no leak)."""
    n = plan.anchor.size
    f = plateau_function(thermal, plan.kmax, exact_hold, n_sub).mapaccum("series_plateaus", n)
    symbolic = any(isinstance(v, ca.MX) for v in (pvec, t_lost, temp0))
    prm = dict(zip(NAMES, ca.vertsplit(pvec) if isinstance(pvec, ca.MX) else
                   np.asarray(pvec, float).ravel()))
    reading0 = data["pressure_kpa"][s.start]
    p0 = pressure_from_reading_pa(reading0, prm, 1) if np.isfinite(reading0) else 0.0
    x0 = ca.vertcat(p0, temp0) if thermal else ca.vertcat(p0)
    rep = ca.repmat(pvec if symbolic else ca.DM(np.asarray(pvec, float)), 1, n)
    ones = np.ones((1, n))
    _, y = f(x0, rep, s.contraction * ones, t_lost * ca.DM(ones) if symbolic else
             float(t_lost) * ones, plan.anchor[None, :], plan.p_read_kpa[None, :],
             plan.dt_anchor[None, :], plan.dt_pre[None, :], plan.width_s[None, :], plan.dts)
    # y: kmax x n; the events that read a fitted row, in time order (column-major)
    flat = plan.read.ravel(order="F")
    idx = np.flatnonzero(flat >= 0)
    order = np.argsort(flat[idx], kind="stable")
    pick = (idx[order]).tolist()
    y_flat = ca.vec(y)
    return y_flat[pick] if symbolic else np.array(y_flat, float).ravel()[pick]


def plateau_of_rows(series: Series, t_s: FloatArray) -> IntArray:
    """Index of the inlet command each fitted reading of ``series`` follows (its plateau)."""
    ct = np.array([c[0] for c in series.commands])
    return np.searchsorted(ct, t_s[series.fit_rows], side="right") - 1


def simulate_series(s: Series, data: Mapping[str, Any], thermal: bool, pvec: Any,
                    t_lost: Any, temp0: Any) -> Any:
    """Readings [kPa] of series ``s`` at its fitted rows ``s.fit_rows``, simulated pulse by
    pulse with the full parameter vector ``pvec``, lost opening ``t_lost`` [s] and initial
    relative air temperature ``temp0`` (MX or numeric, as the arguments): before each
    pulse the pressure is set to the plateau just read, the air's temperature carries on
    (:func:`plan_series`, :func:`simulate_plan`). The rig's parameters (:func:`rig_base`)
    have no leak, so the holds are exact (:func:`pam_casadi.muscle.closed_hold`)."""
    return simulate_plan(plan_series(s, data), s, data, thermal, pvec, t_lost, temp0,
                         exact_hold=True)


def rig_base(start: ParameterSet) -> ParameterSet:
    """``start`` as the isometric rig's: its pressure reading at atmosphere as the sensor
    offset, no dead volume, leak or flow scale, isothermal air."""
    return start.replace(p1_sensor_offset_pa=RIG_SENSOR_OFFSET_KPA * 1e3, dead_volume_m3=0.0,
                         leak_C_m3_per_s_pa=0.0, polytropic_n=1.0, valve1_flow_scale=1.0)


@dataclass
class SeriesFit:
    """One model fitted to series: values (SI), standard errors, bounds hit, RMSE [kPa]."""

    model: str
    values: dict[str, float]
    std_error: dict[str, float]
    temp0: dict[str, float]
    on_bound: list[str]
    rmse_kpa: float
    time_s: float


def _residual_functions(series: Sequence[Series], data: Mapping[str, Any], thermal: bool,
                        base: ParameterSet, free: Sequence[str],
                        fixed: Mapping[str, float] | None = None
                        ) -> tuple[Callable[[Any], FloatArray], Callable[[Any], FloatArray]]:
    """Numeric ``q -> readings - measured`` over ``series`` and its Jacobian, with ``q`` =
    the scaled ``free`` constants, then (thermal) one scaled initial temperature per
    series; values in ``fixed`` (SI) replace free constants that are not in ``free``. One
    graph per series (its readings depend on the shared constants and its own
    temperature), the Jacobian assembled from theirs."""
    names = [n for n in free if n != "t_lost_s"]
    n_shared = len(free)
    scale = {n: FREE[n][0] for n in free}
    parts: list[tuple[Any, Any, list[int]]] = []
    for j, s in enumerate(series):
        zj = ca.MX.sym("z", n_shared + (1 if thermal else 0))
        pv = base.replace(**{n: v for n, v in (fixed or {}).items() if n != "t_lost_s"}).vector()
        pv[[NAMES.index(n) for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")]] = \
            volume_coefficients(VOLUME_LAW, s.rest_length_m, base["braid_alpha0_rad"])
        sel = np.zeros((len(NAMES), zj.numel()))
        for i, n in enumerate(free):
            if n in names:
                pv[NAMES.index(n)] = 0.0
                sel[NAMES.index(n), i] = scale[n]
        pvec = ca.DM(pv) + ca.mtimes(ca.DM(sel), zj)
        t_lost = (zj[free.index("t_lost_s")] * scale["t_lost_s"] if "t_lost_s" in free
                  else float((fixed or {}).get("t_lost_s", 0.0)))
        temp0 = zj[n_shared] * TEMP0[0] if thermal else 0.0
        r = simulate_series(s, data, thermal, pvec, t_lost, temp0) \
            - ca.DM(data["pressure_kpa"][s.fit_rows])
        cols = list(range(n_shared)) + ([n_shared + j] if thermal else [])
        parts.append((ca.Function("r", [zj], [r]),
                      ca.Function("J", [zj], [ca.densify(ca.jacobian(r, zj))]), cols))
    n_q = n_shared + (len(series) if thermal else 0)

    def rf(q: Any) -> FloatArray:
        q = np.asarray(q, float)
        return np.concatenate([np.array(f(q[c])).ravel() for f, _, c in parts])

    def jf(q: Any) -> FloatArray:
        q = np.asarray(q, float)
        blocks = []
        for _, g, c in parts:
            jj = np.array(g(q[c]))
            full = np.zeros((jj.shape[0], n_q))
            full[:, c] = jj
            blocks.append(full)
        return np.vstack(blocks)
    return rf, jf


def fit_series(data: Mapping[str, Any], series: Sequence[Series], model: str = "thermal",
               start: ParameterSet | None = None, fixed: Mapping[str, float] | None = None
               ) -> SeriesFit:
    """Fit ``model`` (:data:`MODELS`) to ``series``; with ``fixed`` (rig constants, SI)
    only the series' initial temperatures are fitted (a held-out prediction)."""
    if model not in MODELS:
        raise PamError(f"unknown model {model!r}; use one of {list(MODELS)}")
    t0 = time.perf_counter()
    thermal = model == "thermal"
    base = rig_base(start or default_parameters("datasheet"))
    free = [] if fixed else [n for n in FREE if thermal or n != "heat_time_s"]
    rf, jf = _residual_functions(series, data, thermal, base, free, fixed)
    if fixed and not thermal:
        pred = rf(np.zeros(0))
        return SeriesFit(model, dict(fixed), {}, {}, [], float(np.sqrt(np.mean(pred ** 2))),
                         time.perf_counter() - t0)
    lo = np.array([FREE[n][1][0] / FREE[n][0] for n in free] + [TEMP0[1][0] / TEMP0[0]]
                  * (len(series) if thermal else 0))
    hi = np.array([FREE[n][1][1] / FREE[n][0] for n in free] + [TEMP0[1][1] / TEMP0[0]]
                  * (len(series) if thermal else 0))
    first = {"C_m3_per_s_pa": 6.0, "p_supply_pa": 7.4e5 / 7e5, "dead_volume_m3": 2.5,
             "subsonic_index_m": 2.4, "t_lost_s": 0.0, "heat_time_s": 1.0}
    z0 = np.clip([first[n] for n in free] + [0.5] * (len(series) if thermal else 0),
                 lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
    sol = least_squares(rf, z0, jac=jf,
                        bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=100)
    scale = np.array([FREE[n][0] for n in free] + [TEMP0[0]] * (len(series) if thermal else 0))
    jac = np.array(jf(sol.x)) / scale
    s2 = float(sol.fun @ sol.fun) / max(len(sol.fun) - len(sol.x), 1)
    try:
        se_all = np.sqrt(np.maximum(np.diag(s2 * np.linalg.inv(jac.T @ jac)), 0))
    except np.linalg.LinAlgError:
        se_all = np.full(len(sol.x), np.nan)
    values = dict(fixed or {})
    values.update({n: float(v * FREE[n][0]) for n, v in zip(free, sol.x)})
    on_bound = [n for n, v, a, b in zip(free, sol.x, lo, hi)
                if min(v - a, b - v) < 1e-4 * (b - a)]
    temps = {s.label: float(v * TEMP0[0]) for s, v in zip(series, sol.x[len(free):])}
    return SeriesFit(model, values, {n: float(e) for n, e in zip(free, se_all)}, temps,
                     on_bound, float(np.sqrt(np.mean(sol.fun ** 2))), time.perf_counter() - t0)


def refit_series(data: Mapping[str, Any], start: ParameterSet | None = None
                 ) -> dict[str, Any]:
    """Both models on every series, and each rest length held out in turn (fitted on the
    others, predicted with only its series' initial temperatures fitted); each fit's RMSE
    is logged.

    Returns
    -------
    dict
        ``fits`` (model -> :class:`SeriesFit` on all series), ``held_out`` (model ->
        ``folds``, a list of ``{"held_out", "rmse_kpa", "on_bound", "plateau_fall"}``,
        ``pooled`` and ``plateau_fall_rmse_kpa``, both over the held-out lengths),
        ``drops`` (model -> :func:`drop_scores` of the all-series fit), ``series``,
        ``n_series``, ``n_readings``, ``time_s``.
    """
    t0 = time.perf_counter()
    series = prepare(data)
    lengths = sorted({s.rest_length_m for s in series})
    fits: dict[str, SeriesFit] = {}
    held: dict[str, dict[str, Any]] = {}
    for model in MODELS:
        fits[model] = fit_series(data, series, model, start)
        _log.info(f"  {model}: all {len(series)} series, RMSE {fits[model].rmse_kpa:.2f} kPa "
                  f"({fits[model].time_s:.1f} s)")
        folds: list[dict[str, Any]] = []
        sq, n = 0.0, 0
        for l0 in lengths:
            train = [s for s in series if s.rest_length_m != l0]
            test = [s for s in series if s.rest_length_m == l0]
            f = fit_series(data, train, model, start)
            p = fit_series(data, test, model, start, fixed=f.values)
            m = sum(len(s.fit_rows) for s in test)
            folds.append({"held_out": f"L0 = {l0:g} m", "rmse_kpa": p.rmse_kpa,
                          "on_bound": f.on_bound,
                          "plateau_fall": drop_scores(data, test, p, start)})
            sq += p.rmse_kpa ** 2 * m
            n += m
            _log.info(f"  {model}: L0 = {l0:g} m held out, RMSE {p.rmse_kpa:.2f} kPa")
        falls = [fo["plateau_fall"] for fo in folds]
        held[model] = {"folds": folds, "pooled": float(np.sqrt(sq / n)),
                       "plateau_fall_rmse_kpa": float(np.sqrt(
                           sum(d["rmse_kpa"] ** 2 * d["n_plateaus"] for d in falls)
                           / sum(d["n_plateaus"] for d in falls)))}
    drops = {m: drop_scores(data, series, fits[m], start) for m in MODELS}
    return {"fits": fits, "held_out": held, "drops": drops, "series": series,
            "n_series": len(series),
            "n_readings": int(sum(len(s.fit_rows) for s in series)),
            "time_s": time.perf_counter() - t0}


def predicted_readings(data: Mapping[str, Any], series: Sequence[Series], fit: SeriesFit,
                       start: ParameterSet | None = None) -> dict[str, FloatArray]:
    """Model readings [kPa] at each series' fitted rows, from a :class:`SeriesFit`."""
    thermal = fit.model == "thermal"
    base = rig_base(start or default_parameters("datasheet"))
    out = {}
    for s in series:
        base_s = base.replace(**{n: v for n, v in fit.values.items() if n != "t_lost_s"})
        pv = base_s.vector()
        pv[[NAMES.index(n) for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")]] = \
            volume_coefficients(VOLUME_LAW, s.rest_length_m, base["braid_alpha0_rad"])
        y = simulate_series(s, data, thermal, pv, float(fit.values.get("t_lost_s", 0.0)),
                      fit.temp0.get(s.label, 0.0))
        out[s.label] = np.array(ca.evalf(y) if isinstance(y, (ca.SX, ca.MX)) else y).ravel()
    return out


def plateau_drops(data: Mapping[str, Any], series: Sequence[Series],
                  predicted: Mapping[str, FloatArray]) -> tuple[FloatArray, FloatArray]:
    """Per plateau (the fitted readings after one command): the fall from its first two
    readings to its last two, measured and predicted [kPa] (``predicted``: label ->
    readings, :func:`predicted_readings`)."""
    meas, pred = [], []
    for s in series:
        y, m = predicted[s.label], data["pressure_kpa"][s.fit_rows]
        ct = np.array([c[0] for c in s.commands])
        idx = np.searchsorted(ct, data["t_s"][s.fit_rows], side="right") - 1
        for j in np.unique(idx):
            sel = np.flatnonzero(idx == j)
            if len(sel) >= 5:
                meas.append(m[sel[:2]].mean() - m[sel[-2:]].mean())
                pred.append(y[sel[:2]].mean() - y[sel[-2:]].mean())
    return np.array(meas), np.array(pred)


def drop_scores(data: Mapping[str, Any], series: Sequence[Series], fit: SeriesFit,
                start: ParameterSet | None = None) -> dict[str, Any]:
    """How well a fit predicts the plateaus' fall: mean measured and predicted fall, RMSE
    of the difference [kPa], correlation (0 for a model that predicts no fall)."""
    meas, pred = plateau_drops(data, series, predicted_readings(data, series, fit, start))
    corr = float(np.corrcoef(meas, pred)[0, 1]) if np.std(pred) > 0 else 0.0
    return {"n_plateaus": int(meas.size), "measured_mean_kpa": float(meas.mean()),
            "model_mean_kpa": float(pred.mean()), "rmse_kpa": rmse(pred, meas),
            "correlation": corr}


def format_report(res: Mapping[str, Any]) -> str:
    """Markdown report of :func:`refit_series` (with ``drops`` from :func:`drop_scores`)."""
    lines = ["# pam identify --series: the air's heat exchange", "",
             f"{res['n_series']} series, {res['n_readings']} readings fitted (from "
             f"{1e3 * SENSOR_BLIND_S:.0f} ms after each inlet command); {res['time_s']:.1f} s.",
             "", "| model | RMSE, all series [kPa] | held out by rest length, pooled [kPa] "
             "| plateau fall: measured / model mean [kPa] | fall RMSE [kPa] | fall corr. "
             "| fall RMSE held out [kPa] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for m in MODELS:
        f, h, dr = res["fits"][m], res["held_out"][m], res["drops"][m]
        lines.append(f"| {m} | {f.rmse_kpa:.2f} | {h['pooled']:.2f} | "
                     f"{dr['measured_mean_kpa']:.2f} / {dr['model_mean_kpa']:.2f} | "
                     f"{dr['rmse_kpa']:.2f} | {dr['correlation']:.2f} | "
                     f"{h['plateau_fall_rmse_kpa']:.2f} |")
    lines += ["", "Held out per rest length [kPa]: " + "; ".join(
        f"{m} " + ", ".join(f"{fo['held_out']} {fo['rmse_kpa']:.2f}" for fo in
                            res["held_out"][m]["folds"]) for m in MODELS), "",
              "## Thermal model, all series", "", "| constant | value | std error |",
              "| --- | --- | --- |"]
    f = res["fits"]["thermal"]
    for n, v in f.values.items():
        se = f.std_error.get(n)
        lines.append(f"| {n} | {v:.5g} | {'-' if se is None else f'{se:.3g}'} |")
    bad = sorted({b for m in MODELS for b in res["fits"][m].on_bound}
                 | {b for m in MODELS for fo in res["held_out"][m]["folds"]
                    for b in fo["on_bound"]})
    if bad:
        lines.append(f"\n**Structure failure**: {', '.join(bad)} on a bound.")
    lines += ["", "The heat-exchange time constant is this rig's muscles' (20 mm FESTO, "
              "isometric); the conductance is the rig valve's."]
    return "\n".join(lines) + "\n"


def series_plot(data: Mapping[str, Any], series: Sequence[Series],
                fits: Mapping[str, SeriesFit], path: Path | str, n_plateaus: int = 8,
                start: ParameterSet | None = None) -> Any:
    """Readings and both models over the first ``n_plateaus`` plateaus of one series."""
    import matplotlib.pyplot as plt

    from pam_casadi import plots
    s = max(series, key=lambda q: q.rest_length_m)
    fig, ax = plt.subplots(figsize=(9, 3.8))
    t, m = data["t_s"][s.fit_rows], data["pressure_kpa"][s.fit_rows]
    t_end = s.commands[min(n_plateaus, len(s.commands) - 1)][0]
    keep = t < t_end
    ax.plot(t[keep], m[keep], "k.", ms=3, label="measured (inlet sensor)")
    for name, f in fits.items():
        y = predicted_readings(data, [s], f, start)[s.label]
        ax.plot(t[keep], y[keep], ".-", ms=2, lw=0.8, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("pressure reading [kPa]")
    ax.set_title(f"{s.label}: between inlet pulses", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return plots._save(fig, path)
