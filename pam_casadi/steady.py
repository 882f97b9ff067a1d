"""Settled states: where the arm comes to rest once both valves hold.

With both valves closed the air in each muscle is conserved, ``P_i V_i(k_i)^n = c_i``
(eq. 7 for n = 1), and the arm rests where the static torque vanishes:

    T(theta) = [F_S(k2(theta), c2 / V2^n) - F_S(k1(theta), c1 / V1^n)] r - T_L = 0.

The root is found with CasADi's Newton rootfinder, started from the angle at the moment
the valves closed, so it carries exact parametric sensitivities (implicit function
theorem). A long simulation converges to the same state (tested).
"""
from functools import lru_cache

import casadi as ca
import numpy as np

from . import muscle
from .actuator import build_model, contractions, initial_state
from .errors import SolverError
from .params import symbols
from .schedule import ValveSchedule
from .simulate import Simulator


@lru_cache(maxsize=None)
def equilibrium_function(smooth=False):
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
    th = ca.MX.sym("theta0")
    xm = ca.MX.sym("xc", 4)
    pm = ca.MX.sym("p", p.numel())
    th_eq = solver(xm[0], ca.vertcat(xm, pm))
    pres = ca.Function("pres", [theta, xc, p], [p1, p2])
    p1e, p2e = pres(th_eq, xm, pm)
    return ca.Function("pam_settle", [xm, pm], [ca.vertcat(th_eq, 0, p1e, p2e)],
                       ["x_closed", "p"], ["x_rest"])


def settle(x_closed, params, smooth=False):
    """Rest state [theta, 0, p1, p2] after both valves close in state ``x_closed``."""
    try:
        return np.array(equilibrium_function(smooth)(x_closed, params.vector())).ravel()
    except RuntimeError:
        raise SolverError(
            f"no rest angle found by Newton from theta = {np.degrees(x_closed[0]):.3g} deg "
            "(torque balance with conserved air masses); the parameters may give no "
            "equilibrium in the muscles' range") from None


def steady_after_schedule(schedule, params, x0=None, method="cvodes", simulator=None):
    """Simulate to the last switch of ``schedule`` (which must end holding), then settle.

    Returns
    -------
    dict
        ``theta_final_deg``, ``p1_final_kpa``, ``p2_final_kpa``, ``k1_final_percent``,
        ``k2_final_percent``.
    """
    if not schedule.holds_at_end():
        raise ValueError("a steady state needs both valves holding after the last switch")
    x0 = initial_state(params) if x0 is None else np.asarray(x0, float)
    t_close = schedule.last_switch()
    if t_close > 0:
        sim = simulator or Simulator(method, dt_out=max(t_close, 1e-3))
        xc = sim.simulate(schedule, t_close, x0, params).x[:, -1]
    else:
        xc = x0
    xr = settle(xc, params)
    y = np.array(build_model().outputs(xr, params.vector())).ravel()
    return {"theta_final_deg": y[0], "p1_final_kpa": y[1], "p2_final_kpa": y[2],
            "k1_final_percent": 100 * y[5], "k2_final_percent": 100 * y[6]}


def predict_steady_table(table, params, mode="exhaust", muscle=2, method="cvodes"):
    """Model's final values for each row of a steady-state table.

    Each row starts at rest at theta = 0 with its own initial pressures and opens
    ``muscle``'s valve in ``mode`` for its ``t_open_s``.

    Parameters
    ----------
    table : dict
        Columns of :data:`pam_casadi.data.STEADY_COLUMNS`.

    Returns
    -------
    dict
        The same columns, final values predicted.
    """
    out = {c: np.array(v, float).copy() for c, v in table.items()}
    sim = Simulator(method, dt_out=1e-2)
    for i, t_open in enumerate(table["t_open_s"]):
        x0 = initial_state(params, table["p1_initial_kpa"][i], table["p2_initial_kpa"][i])
        sched = ValveSchedule.pulse(t_open, muscle, mode)
        if t_open > 0:
            sim.dt_out = t_open
        r = steady_after_schedule(sched, params, x0, simulator=sim)
        for c in ("theta_final_deg", "p1_final_kpa", "p2_final_kpa", "k2_final_percent"):
            out[c][i] = r[c]
    return out
