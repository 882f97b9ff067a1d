"""Many experiments in one call: fixed-step RK4 of the one model, mapped over a batch.

``simulate_batch(schedules, params_list, t_end, dt)`` integrates N experiments (each its own
valve schedule, parameter set and initial state) with the classical RK4 step of
:func:`pam_casadi.simulate.rk4_step_function` (the model's ODE, no second copy of the
physics). The step is chained over the horizon with ``mapaccum``, the chain compiled to C
(CasADi JIT: one C function, the step inside a loop) and mapped over the batch with CasADi
``map`` (``thread`` parallelism across experiments). Valve
switches act at the step nearest to them, as in :class:`pam_casadi.simulate.Simulator`'s
RK4; the valves follow the commands through the actuation edge (``valve_delay_s``).
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._typing import FloatArray
from .actuator import OUTPUT_NAMES, build_model, initial_state, pad_state
from .errors import InputError
from .measurement import Actuation
from .params import ParameterSet
from .results import JsonResult
from .schedule import ValveSchedule
from .simulate import rk4_step_function


@dataclass
class BatchResult(JsonResult):
    """States and outputs of a batch.

    Attributes
    ----------
    t_s : numpy.ndarray
        Sample times [s] (every step, from 0 to ``t_end``), shared by all experiments.
    x : numpy.ndarray
        States, ``(N, n_x, n_samples)`` (SI).
    y : dict
        Output name (:data:`pam_casadi.actuator.OUTPUT_NAMES`) -> ``(N, n_samples)``.
    """

    t_s: FloatArray
    x: FloatArray
    y: dict[str, FloatArray]

    def to_dict(self) -> dict[str, Any]:
        """Times, states and outputs as nested lists (experiment first)."""
        return {"t_s": self.t_s, "x": self.x, "y": self.y}


def _jit_options(jit: bool) -> dict[str, Any]:
    """CasADi options that JIT-compile a function (empty without ``jit``)."""
    if not jit:
        return {}
    return {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"],
                                                              "verbose": False}}


@lru_cache(maxsize=None)
def experiment_function(n_steps: int, substeps: int = 1, jit: bool = True,
                        hysteresis: bool = False) -> ca.Function:
    """One experiment: ``(x0, U[2 x n_steps], p, dt) -> X[n_x x n_steps]``.

    The model's RK4 step chained ``n_steps`` times by ``mapaccum`` and, with ``jit``, the
    whole chain generated as one C function (the step's expressions once, a loop around
    them) and compiled: no interpreter between steps.
    """
    step = rk4_step_function(substeps, hysteresis=hysteresis)
    n_x, n_p = step.size1_in(0), step.size1_in(2)
    chain = step.mapaccum("pam_batch_chain", n_steps, [0], [0])
    x0, us = ca.MX.sym("x0", n_x), ca.MX.sym("u", 2, n_steps)
    p, dt = ca.MX.sym("p", n_p), ca.MX.sym("dt")
    return ca.Function(f"pam_batch_one_{n_steps}", [x0, us, p, dt], [chain(x0, us, p, dt)],
                       ["x0", "u", "p", "dt"], ["x"], _jit_options(jit))


@lru_cache(maxsize=None)
def batch_function(n_steps: int, n_batch: int, substeps: int = 1, jit: bool = True,
                   n_threads: int | None = None, hysteresis: bool = False) -> ca.Function:
    """The batch map ``(X0[n_x x N], U[2 x n N], P[n_p x N], dt) -> X[n_x x n N]``
    (CasADi ``map``, ``thread`` parallelism over the experiments)."""
    one = experiment_function(n_steps, substeps, jit, hysteresis)
    threads = n_threads or os.cpu_count() or 1
    if n_batch == 1:
        return one
    return one.map(n_batch, "thread", min(threads, n_batch))


@lru_cache(maxsize=None)
def _outputs(n: int) -> ca.Function:
    """The model's outputs mapped over ``n`` states."""
    return build_model().outputs.map(n)


def simulate_batch(schedules: Iterable[ValveSchedule],
                   params_list: ParameterSet | list[ParameterSet] | tuple[ParameterSet, ...],
                   t_end: float,
                   dt: float = 1e-3, x0s: Iterable[ArrayLike] | None = None, substeps: int = 1,
                   jit: bool = True, n_threads: int | None = None,
                   outputs: bool = True) -> BatchResult:
    """Simulate N experiments in one call.

    Parameters
    ----------
    schedules : list of ValveSchedule
        The commands of each experiment (through the actuation edge of its parameters).
    params_list : ParameterSet or list of ParameterSet
        One set for all, or one per experiment.
    t_end : float
        Duration [s] (rounded to whole steps).
    dt : float
        RK4 step and sample period [s].
    x0s : list of array_like, optional
        Initial states (default each set's set-up state, 548 kPa, theta = 0).
    substeps : int
        RK4 sub-steps per sample step.
    jit : bool
        Compile the chain to C (needs a C compiler; a few seconds once per process and
        number of steps).
    n_threads : int, optional
        Threads of the batch map (default: the cores).
    outputs : bool
        Also evaluate the outputs at every sample.

    Returns
    -------
    BatchResult

    Long on purpose: mostly this docstring; the body builds the inputs of one mapped call.
    """
    schedules = list(schedules)
    n = len(schedules)
    if n == 0:
        raise InputError("simulate_batch needs at least one schedule")
    plist = list(params_list) if isinstance(params_list, (list, tuple)) else [params_list] * n
    if len(plist) != n:
        raise InputError(f"{len(plist)} parameter sets for {n} schedules")
    if not (np.isfinite(dt) and dt > 0 and np.isfinite(t_end) and t_end >= dt):
        raise InputError(f"need 0 < dt <= t_end, got dt {dt}, t_end {t_end}")
    n_steps = int(round(t_end / dt))
    mid = (np.arange(n_steps) + 0.5) * dt
    U = np.empty((2, n_steps * n))
    for k, (s, p) in enumerate(zip(schedules, plist)):
        v1, v2 = Actuation.of(p).applied(s).codes_at(mid)
        U[:, k * n_steps:(k + 1) * n_steps] = np.vstack([v1, v2])
    P = np.column_stack([p.vector() for p in plist])
    n_x = build_model().n_x
    if x0s is None:
        X0 = np.column_stack([initial_state(p) for p in plist])
    else:
        X0 = np.column_stack([pad_state(np.asarray(x, float), n_x) for x in x0s])
    f = batch_function(n_steps, n, substeps, jit, n_threads)
    xs = np.array(f(X0, U, P, dt)).reshape(n_x, n, n_steps)
    x = np.concatenate([X0.T[:, :, None], xs.transpose(1, 0, 2)], axis=2)
    y: dict[str, FloatArray] = {}
    if outputs:
        m = x.shape[2]
        flat = x.transpose(1, 0, 2).reshape(n_x, n * m)
        yy = np.array(_outputs(n * m)(flat, np.repeat(P, m, axis=1)))
        y = {name: yy[i].reshape(n, m) for i, name in enumerate(OUTPUT_NAMES)}
    return BatchResult(np.arange(n_steps + 1, dtype=float) * dt, x, y)
