"""Open-loop valve schedules: relaxed OCP, rounding, optional bonmin reference; single pulse."""
from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from pam_casadi.actuator import initial_state
from pam_casadi.errors import PamError, SolverError
from pam_casadi.schedule import ValveSchedule
from pam_casadi.steady import rest_state_at, steady_after_schedule

from ._types import FloatArray
from .minlp import solve_minlp
from .ocp import OcpSettings, RelaxedOCP
from .rounding import codes_of, round_schedule

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet

_log = logging.getLogger(__name__)


def start_state(params: ParameterSet, from_deg: float | None = None) -> FloatArray:
    """The paper's initial state, or a rest state at ``from_deg``."""
    if from_deg is None or from_deg == 0:
        return initial_state(params)
    return rest_state_at(from_deg, params)


def plan(params: ParameterSet, target_deg: float, from_deg: float | None = None,
         settings: OcpSettings | None = None, rounding: str = "cia",
         max_switches: int | None = None, min_dwell: int = 1, bonmin: bool = False,
         bonmin_time_limit: float = 120.0, relaxed: str = "gn") -> dict[str, Any]:
    """Valve schedule from the start state to ``target_deg`` over the OCP's horizon.

    The solves are reported as INFO records of this module's logger, a target not
    reached within the horizon as a WARNING.

    Returns
    -------
    dict
        ``t_s``, ``valve1``, ``valve2``, ``predicted`` (t_s, theta_deg, p1_kpa, p2_kpa),
        ``cost`` (relaxed, integer, bonmin), ``status``, ``integrality_gap`` (if bonmin),
        ``times_s``.

    Long on purpose: the relaxed solve with its fallback, the rounding and the result
    record are one sequence; the bonmin reference is :func:`_bonmin_reference`.
    """
    settings = settings or OcpSettings(horizon_s=1.0)
    ocp = RelaxedOCP(params, settings)
    x0 = start_state(params, from_deg)
    tried = []
    rel = None
    if relaxed == "gn":
        from .rti import RtiOCP, solve_gauss_newton
        gn = RtiOCP(params, settings, blocks=[1] * settings.n)
        t0 = time.perf_counter()
        rel = solve_gauss_newton(gn, x0, target_deg)
        t_rel = time.perf_counter() - t0
        tried.append(f"Gauss-Newton SQP: {rel.status}")
        if rel.success:
            rel.cost, _ = ocp.cost(x0, target_deg, rel.w)
    if rel is None or not rel.success:
        t0 = time.perf_counter()
        rel = ocp.solve(x0, target_deg)
        t_rel = time.perf_counter() - t0
        tried.append(f"{settings.solver}: {rel.status}")
    if not rel.success:
        raise SolverError(f"relaxed OCP failed ({'; '.join(tried)}) after {rel.iterations} "
                          f"iterations (horizon {settings.horizon_s} s, target {target_deg} deg); "
                          "try a longer --horizon or a reachable target")
    _log.info("relaxed OCP (%s): cost %.5g, %s iterations, %.0f ms", "; ".join(tried),
              rel.cost, rel.iterations, 1e3 * t_rel)
    t0 = time.perf_counter()
    w_int, rep = round_schedule(rel.w, settings.dt, rounding, max_switches, min_dwell)
    t_round = time.perf_counter() - t0
    j_int, x_int = ocp.cost(x0, target_deg, w_int)
    v1, v2 = codes_of(w_int)
    n = settings.n
    t = np.arange(n) * settings.dt
    pa = params["p_atm_pa"]
    out = {"target_deg": float(target_deg), "from_deg": float(np.degrees(x0[0])),
           "t_s": t.tolist(), "valve1": v1.tolist(), "valve2": v2.tolist(),
           "predicted": {"t_s": (np.arange(n + 1) * settings.dt).tolist(),
                         "theta_deg": np.degrees(x_int[0]).tolist(),
                         "p1_kpa": ((x_int[2] - pa) / 1e3).tolist(),
                         "p2_kpa": ((x_int[3] - pa) / 1e3).tolist()},
           "cost": {"relaxed": rel.cost, "integer": j_int},
           "status": {"relaxed": rel.status, "tried": tried,
                      "rounding": {"method": rounding, "max_switches": max_switches,
                                   "min_dwell": min_dwell, **rep}},
           "times_s": {"relaxed": t_rel, "rounding": t_round},
           "settings": {"horizon_s": settings.horizon_s, "dt": settings.dt}}
    reached = abs(out["predicted"]["theta_deg"][-1] - target_deg) <= 1.0
    out["reached"] = bool(reached)
    if not reached:
        _log.warning("warning: the target is not reached within the %g s horizon (predicted "
                     "final angle %.2f deg)", settings.horizon_s, out["predicted"]["theta_deg"][-1])
    _log.info("%s rounding: integer cost %.5g (%+.2f %% vs relaxed), %.0f ms", rounding.upper(),
              j_int, 100 * (j_int - rel.cost) / abs(rel.cost), 1e3 * t_round)
    if bonmin:
        _bonmin_reference(out, ocp, x0, target_deg, j_int, t_rel + t_round, bonmin_time_limit,
                          rounding)
    return out


def _bonmin_reference(out: dict[str, Any], ocp: RelaxedOCP, x0: FloatArray, target_deg: float,
                      j_int: float, t_ours: float, time_limit: float, rounding: str) -> None:
    """Add bonmin's best integer schedule to ``out``: its cost, status and time, the
    integrality gap ``(J_int - J_bonmin) / |J_bonmin|`` and the speed-up of our schedule."""
    _log.info("bonmin (time limit %g s) ...", time_limit)
    m = solve_minlp(ocp, x0, target_deg, time_limit=time_limit)
    out["cost"]["bonmin"] = m["cost"]
    out["status"]["bonmin"] = m["status"]
    out["times_s"]["bonmin"] = m["time_s"]
    out["integrality_gap"] = (j_int - m["cost"]) / abs(m["cost"])
    out["speedup_vs_bonmin"] = m["time_s"] / t_ours
    _log.info("bonmin: %s, cost %.5g, %.2f s; integrality gap of %s %.2f %%", m["status"],
              m["cost"], m["time_s"], rounding.upper(), 100 * out["integrality_gap"])


def valve_rows(plan_result: Mapping[str, Any]) -> ValveSchedule:
    """Rows ``(t_s, valve1, valve2)`` replayable by ``pam simulate --valve-file``: the codes
    per interval, then both valves holding from the horizon's end."""
    t = list(plan_result["t_s"])
    v1, v2 = list(plan_result["valve1"]), list(plan_result["valve2"])
    t_end = plan_result["predicted"]["t_s"][-1]
    return ValveSchedule.from_samples(np.r_[t, t_end], np.r_[v1, 0], np.r_[v2, 0])


def single_pulse(params: ParameterSet, target_deg: float,
                 table: Mapping[str, ArrayLike] | None = None,
                 t_max: float = 3.0) -> dict[str, Any]:
    """Exhaust opening time whose settled angle is ``target_deg`` (the inverse of Table 3).

    Negative targets exhaust muscle 2, positive ones muscle 1. With ``table`` (a measured
    steady-state table), also the opening time its measurements give by interpolation.
    """
    if target_deg == 0:
        return {"target_deg": 0.0, "muscle": None, "t_open_s": 0.0}
    muscle = 2 if target_deg < 0 else 1

    def final(t: float) -> float:
        return steady_after_schedule(ValveSchedule.pulse(t, muscle), params)["theta_final_deg"]

    reach = final(t_max)
    if abs(reach) < abs(target_deg):
        raise PamError(f"target {target_deg:g} deg is unreachable by one exhaust pulse: even "
                       f"{t_max:g} s reach only {reach:.2f} deg")
    t_open = brentq(lambda t: final(t) - target_deg, 1e-4, t_max, xtol=1e-6)
    out: dict[str, Any] = {"target_deg": float(target_deg), "muscle": muscle,
                           "t_open_s": float(t_open),
           "predicted": steady_after_schedule(ValveSchedule.pulse(t_open, muscle), params)}
    out["predicted"] = {k: float(v) for k, v in out["predicted"].items()}
    if table is not None and muscle == 2:
        th, to = np.asarray(table["theta_final_deg"]), np.asarray(table["t_open_s"])
        order = np.argsort(th)
        inside = th.min() <= target_deg <= th.max()
        t_meas = float(np.interp(target_deg, th[order], to[order]))
        out["measured_t_open_s"] = t_meas if inside else None
        out["measured_within_range"] = bool(inside)
        if inside:
            out["difference_s"] = float(t_open - t_meas)
    return out
