"""Settled states: where the arm comes to rest once both valves hold.

With both valves closed the air in each muscle is conserved, ``P_i V_i(k_i)^n = c_i``
(eq. 7 for n = 1), and the arm rests where the static torque vanishes:

    T(theta) = [F_S(k2(theta), c2 / V2^n) - F_S(k1(theta), c1 / V1^n)] r - T_L = 0.

The root is found with CasADi's Newton rootfinder, started from the angle at the moment
the valves closed, so it carries exact parametric sensitivities (implicit function
theorem). A long simulation converges to the same state (tested).
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from . import muscle
from ._typing import FloatArray, Numbers
from .actuator import build_model, contractions, initial_state
from .errors import InputError, NoRestStateError, SolverError, solver_dump_withheld
from .measurement import named, state_from_readings
from .params import ParameterSet, symbols
from .schedule import ValveSchedule
from .simulate import Simulator, is_stiff


@lru_cache(maxsize=None)
def equilibrium_function(smooth: bool = False) -> ca.Function:
    """CasADi Function ``(x_closed[4], p) -> x_rest[4]`` for closed valves (see module)."""
    model = build_model(smooth)
    theta = ca.SX.sym("theta")
    xc = ca.SX.sym("xc", 4)
    p, prm = symbols()
    content = model.air_content(xc, p)
    k1, k2 = contractions(theta, prm)
    n = prm["polytropic_n"]
    p1 = content[0] / muscle.muscle_volume(k1, prm) ** n
    p2 = content[1] / muscle.muscle_volume(k2, prm) ** n
    torque = model.static_torque(theta, p1, p2, p)
    res = ca.Function("torque_residual", [theta, ca.vertcat(xc, p)], [torque])
    solver = ca.rootfinder("settle", "newton", res,
                           {"abstol": 1e-10, "max_iter": 60, "error_on_fail": True})
    xm = ca.MX.sym("xc", 4)
    pm = ca.MX.sym("p", p.numel())
    th_eq = solver(xm[0], ca.vertcat(xm, pm))
    pres = ca.Function("pres", [theta, xc, p], [p1, p2])
    p1e, p2e = pres(th_eq, xm, pm)
    return ca.Function("pam_settle", [xm, pm], [ca.vertcat(th_eq, 0, p1e, p2e)],
                       ["x_closed", "p"], ["x_rest"])


def settle(x_closed: FloatArray, params: ParameterSet, smooth: bool = False) -> FloatArray:
    """Rest state [theta, 0, p1, p2] after both valves close in state ``x_closed``."""
    try:
        return np.array(equilibrium_function(smooth)(x_closed, params.vector())).ravel()
    except RuntimeError:
        raise SolverError(
            f"no rest angle found by Newton from theta = {np.degrees(x_closed[0]):.3g} deg "
            "(torque balance with conserved air masses); the parameters may give no "
            "equilibrium in the muscles' range") from None


def steady_after_schedule(schedule: ValveSchedule, params: ParameterSet,
                          x0: ArrayLike | None = None, method: str = "cvodes",
                          simulator: Simulator | None = None) -> dict[str, float]:
    """Simulate to the last switch of ``schedule`` (which must end holding), then settle.

    Returns
    -------
    dict
        ``theta_final_deg``, ``p1_final_kpa``, ``p2_final_kpa``, ``k1_final_percent``,
        ``k2_final_percent``.
    """
    if not schedule.holds_at_end():
        raise InputError("a steady state needs both valves holding after the last switch")
    x0 = initial_state(params) if x0 is None else np.asarray(x0, float)
    t_close = schedule.last_switch() + params["valve_delay_s"]  # when the valves close
    if t_close > 0:
        sim = simulator or Simulator(method, dt_out=max(t_close, 1e-3))
        xc = sim.simulate(schedule, t_close, x0, params).x[:, -1]
    else:
        xc = x0
    xr = settle(xc, params)
    y = np.array(build_model().outputs(xr, params.vector())).ravel()
    return {"theta_final_deg": y[0], "p1_final_kpa": y[1], "p2_final_kpa": y[2],
            "k1_final_percent": 100 * y[5], "k2_final_percent": 100 * y[6]}


STEADY_OUTPUTS = ["p1_final_kpa", "p2_final_kpa", "k2_final_percent", "theta_final_deg"]

#: How a table row's rest state is found once its valve closes: ``"balance"``, the
#: frictionless torque balance at the air's conserved content (:func:`equilibrium_function`,
#: exact and cheap); ``"simulated"``, the full dynamics held for :data:`SETTLE_S` (the
#: friction, the hysteresis branches and the damper act as the arm settles: rest states
#: that depend on the path).
REST_KINDS = ("balance", "simulated")
#: How long after its valve closes a simulated row's rest state is read [s]: the paper's
#: arm settles within about 1 s of the longest pulse (Figs. 8-16); a smooth friction sign
#: (``friction_speed_rad_s``) lets an arm held by friction creep on, so a simulated rest
#: is the state at this reading time, not a limit.
SETTLE_S = 2.0
#: CVODES (reltol, abstol) of a simulated rest state by default (states in SI)
REST_TOLERANCES = (1e-8, 1e-6)


@lru_cache(maxsize=None)
def _pulse_integrator(reltol: float = 1e-8, abstol: float = 1e-6) -> ca.Function:
    """CVODES over one valve-open interval, time scaled: dx/dtau = h f(x, u, p), tau in [0, 1]."""
    model = build_model()
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    p, h = ca.SX.sym("p", model.n_p), ca.SX.sym("h")
    return ca.integrator("pulse", "cvodes",
                         {"x": x, "p": ca.vertcat(u, p, h), "ode": h * model.ode(x, u, p)},
                         0.0, 1.0, {"reltol": reltol, "abstol": abstol,
                                    "linear_multistep_method": "adams",
                                    # a table row takes ~100 steps; an arm running away
                                    # from an unstable balance would take all it is given
                                    "max_num_steps": 5000})


@lru_cache(maxsize=None)
def _variant_integrator(hysteresis: bool, stiff: bool = False,
                        tolerances: tuple[float, float] = REST_TOLERANCES) -> ca.Function:
    """:func:`_pulse_integrator` of the model variant a simulated rest needs (the
    hysteresis states with ``hysteresis``), with the steps a settling arm takes; BDF in
    place of Adams for a steep friction sign (``stiff``, :func:`.simulate.is_stiff`);
    ``tolerances`` CVODES' (reltol, abstol)."""
    model = build_model(False, hysteresis)
    x, u = ca.SX.sym("x", model.n_x), ca.SX.sym("u", 2)
    p, h = ca.SX.sym("p", model.n_p), ca.SX.sym("h")
    return ca.integrator(f"pulse_h{int(hysteresis)}{'_stiff' if stiff else ''}", "cvodes",
                         {"x": x, "p": ca.vertcat(u, p, h), "ode": h * model.ode(x, u, p)},
                         0.0, 1.0, {"reltol": tolerances[0], "abstol": tolerances[1],
                                    "linear_multistep_method": "bdf" if stiff else "adams",
                                    "max_num_steps": 50000})


def _check_rest(rest: str) -> None:
    if rest not in REST_KINDS:
        raise InputError(f"rest must be one of {', '.join(REST_KINDS)}, got {rest!r}")


@lru_cache(maxsize=None)
def steady_row_function(rest: str = "balance", hysteresis: bool = False,
                        stiff: bool = False,
                        tolerances: tuple[float, float] = REST_TOLERANCES) -> ca.Function:
    """One steady-state experiment: ``(y0, u, t_open, p) -> y`` with
    ``y = [p1_final_kpa, p2_final_kpa, k2_final_percent, theta_final_deg]``.

    From rest at theta = 0 with the pressure *readings* ``y0 = [p1_initial_kpa,
    p2_initial_kpa]`` (the sensor edge takes the offsets of ``p`` off them), the valves
    ``u`` are open for ``t_open``, then both hold and the arm settles: with ``rest =
    "balance"`` at the torque balance (:func:`equilibrium_function`), with
    ``"simulated"`` as the full dynamics leave it :data:`SETTLE_S` after the valve
    closed (``hysteresis``: the variant with the hysteresis states, started at 0;
    ``stiff``: integrated by BDF, for a steep friction sign, :func:`.simulate.is_stiff`;
    ``tolerances``: CVODES' (reltol, abstol) there); ``y`` is read through the same
    edge. Its Jacobian w.r.t. ``p`` (:func:`steady_row_jacobian`) is computed in reverse
    mode: four adjoint sweeps of the integrator, much cheaper than one forward
    sensitivity per parameter.
    """
    _check_rest(rest)
    model = build_model(False, hysteresis and rest == "simulated")
    y0, u = ca.MX.sym("y0", 2), ca.MX.sym("u", 2)
    t, p = ca.MX.sym("t_open"), ca.MX.sym("p", model.n_p)
    x0 = state_from_readings(0.0, y0[0], y0[1], named(p), n_x=model.n_x)
    if rest == "balance":
        xc = _pulse_integrator()(x0=x0, p=ca.vertcat(u, p, t))["xf"]
        xr = equilibrium_function()(xc, p)
    else:
        integ = _variant_integrator(hysteresis, stiff, tuple(tolerances))
        xc = integ(x0=x0, p=ca.vertcat(u, p, t))["xf"]
        xr = integ(x0=xc, p=ca.vertcat(ca.DM.zeros(2), p, SETTLE_S))["xf"]
    y = model.outputs(xr, p)
    return ca.Function("steady_row", [y0, u, t, p], [ca.vertcat(y[1], y[2], 100 * y[6], y[0])],
                       ["y0", "u", "t_open", "p"], ["y"])


@lru_cache(maxsize=None)
def steady_row_jacobian(rest: str = "balance", hysteresis: bool = False,
                        stiff: bool = False,
                        tolerances: tuple[float, float] = REST_TOLERANCES) -> ca.Function:
    """``(y0, u, t_open, p) -> dy/dp`` (4 x np) of :func:`steady_row_function`."""
    g = steady_row_function(rest, hysteresis, stiff, tolerances)
    return g.factory("steady_row_jac", ["y0", "u", "t_open", "p"], ["jac:y:p"])


def steady_inputs(t_open: Numbers, p1_initial_kpa: Numbers, p2_initial_kpa: Numbers,
                  p_atm_pa: float | None = None, mode: str = "exhaust",
                  muscle: int = 2) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Numeric inputs (Y0, U, T) of the mapped :func:`steady_row_function`: the initial
    pressure readings [kPa], the valve codes and the opening times of each row.
    (``p_atm_pa`` is not needed: the readings are gauge; kept for callers.)"""
    n = len(t_open)
    code = {"exhaust": -1, "fill": 1}[mode]
    u = [0, 0]
    u[muscle - 1] = code
    y0 = np.vstack([np.asarray(p1_initial_kpa, float), np.asarray(p2_initial_kpa, float)])
    return y0, np.tile(np.array(u, float)[:, None], (1, n)), np.asarray(t_open, float)[None, :]


def steady_table_function(t_open: Numbers, p1_initial_kpa: Numbers,
                          p2_initial_kpa: Numbers, p_atm_pa: float | None,
                          mode: str = "exhaust", muscle: int = 2, rest: str = "balance",
                          hysteresis: bool = False, stiff: bool = False,
                          tolerances: tuple[float, float] = REST_TOLERANCES) -> ca.Function:
    """Symbolic map ``p -> Y`` of a steady-state table's final values, exact derivatives.

    Each row starts at rest at theta = 0 with its own initial pressures, opens ``muscle``'s
    valve in ``mode`` for its ``t_open`` (CVODES), then settles as ``rest`` says
    (:func:`steady_row_function`, with its ``hysteresis``, ``stiff`` and ``tolerances``).

    Returns
    -------
    casadi.Function
        ``(p[np]) -> Y[n_rows x 4]``, columns :data:`STEADY_OUTPUTS`.
    """
    x0, u, t = steady_inputs(t_open, p1_initial_kpa, p2_initial_kpa, p_atm_pa, mode, muscle)
    n = x0.shape[1]
    p = ca.MX.sym("p", build_model().n_p)
    y = steady_row_function(rest, hysteresis, stiff, tuple(tolerances)).map(n)(
        x0, u, t, ca.repmat(p, 1, n))
    return ca.Function("steady_table", [p], [y.T], ["p"], ["Y"])


def predict_steady_table(table: Mapping[str, Numbers], params: ParameterSet,
                         mode: str = "exhaust", muscle: int = 2,
                         method: str = "cvodes", rest: str = "balance",
                         hysteresis: bool = False,
                         tolerances: tuple[float, float] = REST_TOLERANCES
                         ) -> dict[str, FloatArray]:
    """Model's final values for each row of a steady-state table.

    Each row starts at rest at theta = 0 with its own initial pressures and opens
    ``muscle``'s valve in ``mode`` for its ``t_open_s``, then settles as ``rest`` says
    (:data:`REST_KINDS`; see :func:`steady_row_function` and
    :func:`steady_table_function`).

    Parameters
    ----------
    table : dict
        Columns of :data:`pam_casadi.data.STEADY_COLUMNS`.
    tolerances : (float, float)
        CVODES (reltol, abstol) of the simulated rest states (``rest="simulated"``).

    Returns
    -------
    dict
        The same columns, final values predicted.
    """
    f = steady_table_function(table["t_open_s"], table["p1_initial_kpa"],
                              table["p2_initial_kpa"], params["p_atm_pa"], mode, muscle,
                              rest, hysteresis, rest == "simulated" and is_stiff(params),
                              tolerances)
    try:
        with solver_dump_withheld():
            y = np.array(f(params.vector()))
    except RuntimeError as e:
        last = str(e).splitlines()[-1]
        if "rootfinder" in last:
            raise NoRestStateError(
                "steady-state prediction failed: the rest-state rootfinder did not converge "
                "for at least one row (the parameters may give no torque balance in the "
                "muscles' range there, e.g. a slack muscle)") from None
        raise SolverError(f"steady-state prediction failed: {last}") from None
    out = {c: np.array(v, float).copy() for c, v in table.items()}
    for j, c in enumerate(STEADY_OUTPUTS):
        out[c] = y[:, j]
    return out


def predict_steady_rows(table: Mapping[str, Numbers], params: ParameterSet,
                        mode: str = "exhaust", muscle: int = 2,
                        method: str = "cvodes") -> tuple[dict[str, FloatArray], dict[int, str]]:
    """:func:`predict_steady_table` that does not give up a table for one row: a row on
    which the solver fails gets NaN final values and is named with the reason: no rest
    state (the rootfinder finds no torque balance in the muscles' range, e.g. a slack
    muscle), or an integrator that gives up (e.g. an arm that runs away from an unstable
    balance).

    Returns
    -------
    (dict, dict)
        The predicted table, and ``{0-based row: reason}`` of the rows not predicted (empty
        when the whole table settles: then the prediction is :func:`predict_steady_table`'s).
    """
    try:
        return predict_steady_table(table, params, mode, muscle, method), {}
    except SolverError:
        pass
    n = len(table["t_open_s"])
    out = {c: np.array(v, float).copy() for c, v in table.items()}
    failed: dict[int, str] = {}
    for i in range(n):
        row = {c: np.asarray(v, float)[i:i + 1] for c, v in table.items()}
        pred: Mapping[str, Any]
        try:
            pred = predict_steady_table(row, params, mode, muscle, method)
        except SolverError as e:
            failed[i] = _failure_reason(e)
            pred = {c: [np.nan] for c in STEADY_OUTPUTS}
        for c in STEADY_OUTPUTS:
            out[c][i] = pred[c][0]
    return out, failed


def _failure_reason(err: SolverError) -> str:
    """Why a steady row was not predicted, in the model's terms (one short phrase)."""
    if isinstance(err, NoRestStateError):
        return "no rest state (no torque balance in the muscles' range, e.g. a slack muscle)"
    code = re.search(r'CVode returned "(\w+)"', str(err))
    if code:
        return (f"the integrator gave up ({code.group(1)}; e.g. an arm that runs away from "
                "an unstable balance)")
    return str(err).split("failed: ", 1)[-1]


def rest_state_at(theta_deg: float, params: ParameterSet, p_high_kpa: float = 548.0) -> FloatArray:
    """A state at rest at ``theta_deg``: one muscle at ``p_high_kpa``, the other's pressure
    chosen so that the static torque vanishes (negative angles: muscle 2 lower).

    Raises
    ------
    SolverError
        No pressure in [atmosphere, supply] balances the arm there.
    """
    from scipy.optimize import brentq
    model = build_model()
    pv = params.vector()
    pa, ps = params["p_atm_pa"], params["p_supply_pa"]
    th = np.radians(theta_deg)
    hi = pa + 1e3 * p_high_kpa

    def torque(p_low: float, low_is_2: bool) -> float:
        p1, p2 = (hi, p_low) if low_is_2 else (p_low, hi)
        return float(model.static_torque(th, p1, p2, pv))

    low_is_2 = theta_deg <= 0
    f_lo, f_hi = torque(pa, low_is_2), torque(ps, low_is_2)
    if f_lo * f_hi > 0:
        raise SolverError(f"no rest state at {theta_deg:g} deg with one muscle at "
                          f"{p_high_kpa:g} kPa: the other muscle's pressure would have to leave "
                          "[atmosphere, supply]")
    p_low = brentq(lambda q: torque(q, low_is_2), pa, ps, xtol=1e-6)
    p1, p2 = (hi, p_low) if low_is_2 else (p_low, hi)
    return np.array([th, 0.0, p1, p2])
