"""Multiple shooting for trace data: node states as unknowns, continuity as constraints.

Each experiment is cut into shooting intervals of about ``interval`` seconds (at sample
times). The unknowns are the scaled model parameters and one state per node, initialised
from the measurements themselves (theta and pressures measured at the node, omega from a
central difference of theta), which is what makes multiple shooting robust against poor
parameter guesses: the trajectory never has to be simulated far from the data. IPOPT
solves ``min 1/2 |r|^2`` subject to ``x_end(interval j) = s_(j+1)`` with the Gauss-Newton
Hessian ``J^T J`` passed as ``hess_lag`` (constraint curvature ignored). Steady-state
residuals, if any, enter the same objective.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from pam_casadi.errors import SolverError
from pam_casadi.experiment import Experiment
from pam_casadi.measurement import state_from_readings
from pam_casadi.params import ParameterSet
from pam_casadi.simulate import trace_function

from ._typing import Dataset, FloatArray
from .datasets import TRACE_SIGNALS, SteadyData, TraceData
from .problem import FreeParameters

_log = logging.getLogger(__name__)

STATE_SCALE = np.array([np.radians(1.0), 1.0, 1e4, 1e4])  # theta, omega, p1, p2


def _node_indices(t: FloatArray, interval: float) -> list[int]:
    """Sample indices of the shooting nodes, about ``interval`` apart, the last sample
    last."""
    dt = np.median(np.diff(t)) if len(t) > 1 else interval
    k = max(1, int(round(interval / dt)))
    idx = list(range(0, len(t) - 1, k))
    return idx + [len(t) - 1]


class _Nodes:
    """The unknowns, starts, bounds, residuals and continuity constraints, by node."""

    def __init__(self, w: list[Any], w0: list[FloatArray], lbw: list[FloatArray],
                 ubw: list[FloatArray]) -> None:
        self.w, self.w0, self.lbw, self.ubw = w, w0, lbw, ubw
        self.res: list[Any] = []
        self.cons: list[Any] = []
        self.n_nodes = 0

    def _node(self, name: str, guess: FloatArray) -> Any:
        """A new node state (MX, scaled), started at ``guess`` and unbounded."""
        s = ca.MX.sym(name, 4)
        self.w.append(s)
        self.w0.append(guess / STATE_SCALE)
        self.lbw.append(np.full(4, -np.inf))
        self.ubw.append(np.full(4, np.inf))
        self.n_nodes += 1
        return s

    def add_experiment(self, ds: TraceData, e: Experiment, p: Any, nominal: ParameterSet,
                       interval: float) -> None:
        """Nodes of one experiment, started from its readings through the sensor edge."""
        nodes = _node_indices(e.t_s, interval)
        theta_deg = e.signal("theta_deg")
        omega = np.gradient(np.where(np.isfinite(theta_deg), np.radians(theta_deg), 0.0),
                            e.t_s)
        first_state = np.array(ds.initial_state(e, nominal.vector()), float)
        s_prev = None
        for j, (a, b) in enumerate(zip(nodes[:-1], nodes[1:])):
            guess = state_from_readings(theta_deg[a], e.signal("p1_kpa")[a],
                                        e.signal("p2_kpa")[a], nominal, omega[a])
            if not np.all(np.isfinite(guess)):
                guess = first_state.copy()
            if j == 0:
                guess[1] = 0.0  # experiments start at rest
            s = self._node(f"s_{e.name}_{j}", guess)
            if s_prev is not None:
                self.cons.append(s_prev - s)
            fy = trace_function(e.schedule, e.t_s[a:b + 1], None, with_states=True)
            y, xs = fy(s * ca.DM(STATE_SCALE), p)
            first = 0 if j == 0 else 1
            for k, c in enumerate(TRACE_SIGNALS):
                m = e.signal(c)[a + first:b + 1]
                ok = np.flatnonzero(np.isfinite(m))
                if ok.size:
                    self.res.append(ds.weight / ds.sigma[c]
                                    * (y[k, (ok + first).tolist()].T - ca.DM(m[ok])))
            s_prev = xs[:, -1] / ca.DM(STATE_SCALE)


def multiple_shooting_fit(datasets: Sequence[Dataset], nominal: ParameterSet,
                          free: Sequence[str], interval: float = 0.1, max_iter: int = 100,
                          log_level: int = logging.INFO) -> tuple[FloatArray, dict[str, Any]]:
    """Fit by multiple shooting; returns (scaled z at the optimum, stats dict).

    Its problem size and IPOPT's outcome are logged at ``log_level``.

    Raises
    ------
    SolverError
        IPOPT did not converge (its return status is in the message).
    """
    t0 = time.perf_counter()
    problem = FreeParameters(list(free), nominal)
    z = ca.MX.sym("z", len(problem.names))
    p = problem.full_vector(z)
    nlp = _Nodes([z], [problem.z_of(nominal)], [problem.lower], [problem.upper])
    for ds in datasets:
        if isinstance(ds, SteadyData):
            nlp.res.append(ds.residual(p)[0])
            continue
        assert isinstance(ds, TraceData)
        for e in ds.experiments:
            nlp.add_experiment(ds, e, p, nominal, interval)
    w_parts, w0, lbw, ubw, res, cons = (nlp.w, nlp.w0, nlp.lbw, nlp.ubw, nlp.res, nlp.cons)
    n_nodes = nlp.n_nodes
    w = ca.vertcat(*w_parts)
    r = ca.vertcat(*res)
    g = ca.vertcat(*cons) if cons else ca.MX(0, 1)
    jr = ca.jacobian(r, w)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
    hess = ca.Function("gn_hess", [w, ca.MX.sym("p", 0), lam_f, lam_g],
                       [ca.triu(lam_f * (jr.T @ jr))], ["x", "p", "lam_f", "lam_g"],
                       ["hess_gamma_x_x"])
    solver = ca.nlpsol("ms_fit", "ipopt", {"x": w, "f": 0.5 * ca.sumsqr(r), "g": g},
                       {"hess_lag": hess, "print_time": False,
                        "ipopt": {"print_level": 0, "max_iter": max_iter, "tol": 1e-9,
                                  "sb": "yes"}})
    _log.log(log_level, f"  multiple shooting: {len(problem.names)} parameters, {n_nodes} nodes, "
             f"{g.shape[0]} continuity constraints, IPOPT with Gauss-Newton Hessian")
    sol = solver(x0=np.concatenate(w0), lbx=np.concatenate(lbw), ubx=np.concatenate(ubw),
                 lbg=0, ubg=0)
    st = solver.stats()
    if not st["success"]:
        raise SolverError(f"multiple-shooting fit did not converge: IPOPT status "
                          f"'{st['return_status']}' after {st['iter_count']} iterations "
                          f"({n_nodes} nodes of {interval} s; tried from the measured states)")
    zf = np.array(sol["x"]).ravel()[:len(problem.names)]
    stats = {"method": "multiple shooting", "status": st["return_status"],
             "iterations": st["iter_count"], "nodes": n_nodes, "interval_s": interval,
             "cost": float(2 * sol["f"]), "time_s": time.perf_counter() - t0}
    _log.log(log_level, f"  IPOPT: {st['return_status']} in {st['iter_count']} iterations, cost "
             f"{stats['cost']:.6g}, {stats['time_s']:.2f} s")
    return zf, stats
