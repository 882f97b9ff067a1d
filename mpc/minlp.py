"""The exact MINLP (binary mode weights) with CasADi's bonmin: an offline reference.

Same NLP as :class:`mpc.ocp.RelaxedOCP` with every mode weight declared discrete; bonmin's
branch and bound (B-BB, IPOPT inside) gives the best integer schedule it can find within
its time limit. Only for short horizons: the tree grows with 3^(2N).
"""
from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._types import Disturbance
from .ocp import X_SCALE

if TYPE_CHECKING:
    from .ocp import RelaxedOCP


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def solve_minlp(ocp: RelaxedOCP, x_init: ArrayLike, theta_ref_deg: float | ArrayLike,
                w_prev: ArrayLike | None = None, time_limit: float = 120.0,
                warm_w: ArrayLike | None = None, options: dict[str, Any] | None = None,
                disturbance: Disturbance = None) -> dict[str, Any]:
    """Best integer schedule found by bonmin for ``ocp``'s problem.

    ``warm_w`` (6 x N weights, e.g. a rounded schedule) starts the search from its
    simulation; ``options`` are further bonmin options (``{"algorithm": "B-Hyb"}``, node
    selection, ...), merged over the defaults (B-BB, quiet, integer tolerance 1e-6);
    ``disturbance`` the OCP's disturbances (default the model's own).

    Returns
    -------
    dict
        ``w`` (6 x N one-hot), ``cost``, ``status``, ``time_s``.
    """
    from .ocp import HOLD
    w_prev = HOLD if w_prev is None else w_prev
    n = ocp.s.n
    discrete = []
    for _ in range(n):
        discrete += [False] * 4 + [True] * 6
    discrete += [False] * 4
    solver = ca.nlpsol("pam_minlp", "bonmin", ocp.nlp,
                       {"expand": True, "discrete": discrete, "print_time": False,
                        "bonmin": {"time_limit": time_limit, "algorithm": "B-BB",
                                   "print_level": 0, "bb_log_level": 0, "nlp_log_level": 0,
                                   "integer_tolerance": 1e-6, **(options or {})},
                        })
    x_init = np.asarray(x_init, float)
    ref = ocp.reference(theta_ref_deg)
    dv = ocp.problem.disturbances.of(disturbance)
    p = np.r_[x_init / X_SCALE, ref, w_prev, dv]
    lbx, ubx = ocp._lbx.copy(), ocp._ubx.copy()
    lbx[:4] = ubx[:4] = x_init / X_SCALE
    x0 = ocp.initial_guess(x_init, warm_w, dv)
    t0 = time.perf_counter()
    with _quiet_stdout():  # bonmin's node log ignores its log-level options
        sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=ocp._lbg, ubg=ocp._ubg)
    elapsed = time.perf_counter() - t0
    st = solver.stats()
    _, w = ocp._split(sol["x"])
    w = np.asarray(np.round(np.clip(w, 0, 1)), float)
    cost, _ = ocp.cost(x_init, ref, w, w_prev)
    return {"w": w, "cost": cost, "status": str(st.get("return_status", "?")),
            "success": bool(st.get("success", False)), "time_s": elapsed}
