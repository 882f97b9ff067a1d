"""Integration of the hybrid model: CVODES, IDAS (CasADi ``integrator``) and fixed-step RK4.

All three integrate the same :func:`pam_casadi.actuator.build_model` ODE. The valve codes
are piecewise constant, so CVODES and IDAS are restarted at every switch (never stepping
across a discontinuity). RK4 uses a fixed step (default 0.1 ms, the paper's) built with
``mapaccum``; valve switches are applied at the nearest step. The valves act
``valve_delay_s`` after their commands (0 by default); traces report the commands.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any, ClassVar, TypeAlias, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._typing import Expr, FloatArray, IntArray, Numbers
from .actuator import (
    OUTPUT_NAMES,
    ModelFunctions,
    build_model,
    friction_rate,
    initial_state,
    pad_state,
    variant_flags,
)
from .errors import InputError, SolverError
from .measurement import SIGNALS, Actuation, Sensors, ValveLine, named
from .model import ActuatorModel
from .params import ParameterSet, default_parameters
from .results import JsonResult, data_frame
from .schedule import ValveSchedule

if TYPE_CHECKING:
    import pandas

    from .experiment import Experiment

METHODS = ("cvodes", "idas", "rk4")
#: an interval of :func:`_event_intervals`: length [s], its change with the delay (-1, 0,
#: +1), the valve codes acting over it, whether it ends at a sample
Interval: TypeAlias = tuple[float, int, tuple[int, int], bool]


@dataclass
class Trace(JsonResult):
    """A simulated (or measured) experiment.

    Attributes
    ----------
    t_s : numpy.ndarray
        Sample times [s].
    x : numpy.ndarray
        States (4 x N): theta [rad], omega [rad/s], p1, p2 [Pa abs].
    valve1, valve2 : numpy.ndarray
        Codes in force from each sample on.
    y : dict
        Outputs by name (theta_deg, p1_kpa, p2_kpa, force1_n, force2_n, k1, k2).
    """

    t_s: FloatArray
    x: FloatArray
    valve1: IntArray
    valve2: IntArray
    y: dict[str, FloatArray] = field(default_factory=dict)

    def to_experiment(self, name: str = "sim") -> Experiment:
        """This trace as an :class:`~pam_casadi.experiment.Experiment` (fit data): its
        commands, its readings, its initial state."""
        from .experiment import Experiment
        sched = ValveSchedule.from_samples(self.t_s, self.valve1, self.valve2)
        return Experiment(name, sched, float(self.t_s[-1] - self.t_s[0]), self.t_s,
                          {c: self.y[c] for c in SIGNALS}, self.x[:, 0].copy())

    def to_dict(self) -> dict[str, Any]:
        """Sample times, valve codes and every output by name (the trace file's units)."""
        return {"t_s": self.t_s, "valve1": self.valve1, "valve2": self.valve2, **self.y}

    def to_frame(self) -> pandas.DataFrame:
        """:meth:`to_dict` as a pandas DataFrame, one row per sample (the ``pandas``
        extra)."""
        return data_frame(self.to_dict())

    def columns(self, experiment: str = "sim") -> dict[str, Any]:
        """The trace CSV columns (``pam_casadi.data.TRACE_COLUMNS``)."""
        n = len(self.t_s)
        return {"experiment": [experiment] * n, "t_s": self.t_s, "valve1": self.valve1,
                "valve2": self.valve2, "theta_deg": self.y["theta_deg"],
                "p1_kpa": self.y["p1_kpa"], "p2_kpa": self.y["p2_kpa"],
                "force1_n": self.y["force1_n"], "force2_n": self.y["force2_n"]}


def rk4(rate: Callable[[Expr], Expr], x: Expr, h: Expr, steps: int = 1) -> Expr:
    """``steps`` classical RK4 steps of length ``h`` of ``dx/dt = rate(x)`` (symbolic or
    numeric): the fixed-step integrator of the measured-muscle fits."""
    for _ in range(steps):
        k1 = rate(x)
        k2 = rate(x + h / 2 * k1)
        k3 = rate(x + h / 2 * k2)
        k4 = rate(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def rk4_step_function(n_sub: int = 1, smooth: bool = False, relaxed: bool = False,
                      hysteresis: bool = False, thermal: bool = False,
                      line: bool = False) -> ca.Function:
    """One RK4 sample step ``(x, u, p, dt) -> x_next`` with ``n_sub`` equal sub-steps.

    Parameters
    ----------
    n_sub : int
        Number of classical RK4 steps of length ``dt / n_sub``.
    relaxed : bool
        Take mode weights ``w[6]`` instead of valve codes ``u[2]``.
    hysteresis : bool
        The 6-state hysteresis variant of the model.
    thermal : bool
        The 8-state thermal variant.
    line : bool
        The supply-line variant (7 states, 9 with ``thermal``).
    """
    model = build_model(smooth, hysteresis, thermal, line)
    f = model.ode_relaxed if relaxed else model.ode
    x = ca.SX.sym("x", model.n_x)
    u = ca.SX.sym("w" if relaxed else "u", 6 if relaxed else 2)
    p = ca.SX.sym("p", model.n_p)
    dt = ca.SX.sym("dt")
    h = dt / n_sub
    xk = x
    for _ in range(n_sub):
        k1 = f(xk, u, p)
        k2 = f(xk + h / 2 * k1, u, p)
        k3 = f(xk + h / 2 * k2, u, p)
        k4 = f(xk + h * k3, u, p)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    name = "pam_step_relaxed" if relaxed else "pam_step"
    return ca.Function(name, [x, u, p, dt], [xk], ["x", "w" if relaxed else "u", "p", "dt"],
                       ["x_next"])


class Simulator:
    """Simulate experiments with one of :data:`METHODS`, whole or step by step.

    ``Simulator(method, ...)`` simulates whole experiments (:meth:`simulate`, parameters
    per call). ``Simulator(model=model)`` with an :class:`~pam_casadi.model.ActuatorModel`
    is also a plant to step (:meth:`reset`, :meth:`make_step`), in the style of do-mpc: its
    parameters are the default of every call and its variant (hysteresis, thermal,
    supply line, smooth force limit) is the simulated one.

    Parameters
    ----------
    method : {"cvodes", "idas", "rk4"}
        The integrator.
    dt_out : float
        Output sample period [s] (a multiple of ``rk4_dt`` for RK4).
    rk4_dt : float
        RK4 step [s]; default the paper's 0.1 ms.
    reltol, abstol : float
        Tolerances of CVODES / IDAS.
    jit : bool
        Compile the RK4 loop to C with CasADi's JIT (needs a C compiler).
    smooth : bool
        Use the smooth force limit.
    hysteresis : bool
        Simulate the 6-state hysteresis variant (a 4-entry ``x0`` is padded with zeros).
    thermal : bool
        Simulate the 8-state thermal variant (a shorter ``x0`` is padded: air at the
        wall's temperature).
    line : bool
        Simulate the supply-line variant (a shorter ``x0`` is padded: the line at the
        source's pressure).
    sensors : pam_casadi.measurement.Sensors, optional
        Noise that :meth:`make_step` adds to its readings (default none).
    model : ActuatorModel, optional
        The plant's model (keyword only); its variant flags replace ``smooth``,
        ``hysteresis``, ``thermal`` and ``line``.
    """

    RK4_CHUNK: ClassVar[int] = 10  # steps unrolled per SX chunk: small enough to compile in seconds

    actuator: ActuatorModel | None
    method: str
    dt_out: float
    rk4_dt: float
    decimate: int
    model: ModelFunctions
    reltol: float
    abstol: float
    jit: bool
    integrator_options: dict[str, Any]
    sensors: Sensors | None

    def __init__(self, method: str = "cvodes", dt_out: float = 1e-3,
                 rk4_dt: float = 1e-4, reltol: float = 1e-8, abstol: float = 1e-6,
                 jit: bool = False, smooth: bool = False,
                 integrator_options: Mapping[str, Any] | None = None, hysteresis: bool = False,
                 sensors: Sensors | None = None, thermal: bool = False, line: bool = False,
                 *, model: ActuatorModel | None = None) -> None:
        if isinstance(method, ActuatorModel):
            raise InputError("Simulator's first argument is the integrator; pass a model as "
                             "Simulator(model=...)")
        self.actuator = model
        if model is not None:
            smooth, hysteresis = model.smooth, model.hysteresis
            thermal, line = model.thermal, model.line
        if method not in METHODS:
            raise InputError(f"unknown method {method!r}; choose one of {METHODS}")
        if not (np.isfinite(dt_out) and dt_out > 0 and np.isfinite(rk4_dt) and rk4_dt > 0):
            raise InputError(f"sample period and RK4 step must be positive (dt_out {dt_out}, "
                             f"rk4_dt {rk4_dt})")
        self.method = method
        self.dt_out = float(dt_out)
        self.rk4_dt = float(rk4_dt)
        self.decimate = int(round(self.dt_out / self.rk4_dt))
        if method == "rk4" and (self.decimate < 1 or
                                abs(self.decimate * self.rk4_dt - self.dt_out) > 1e-12):
            raise InputError(f"the output period {self.dt_out:g} s must be a whole multiple "
                             f"of the RK4 step {self.rk4_dt:g} s")
        self.model = build_model(smooth, hysteresis, thermal, line)
        self.reltol, self.abstol = reltol, abstol
        self.jit = jit
        self.integrator_options = dict(integrator_options or {})
        self.sensors = sensors
        self._cache: dict[Any, ca.Function] = {}
        self._stepper: dict[str, Any] | None = None

    # -- integrator building blocks -------------------------------------------------------
    def _integrator(self, m: int) -> ca.Function:
        """CasADi integrator over m output points of spacing h: dx/dtau = h f, tau = 1..m."""
        key = ("int", m)
        if key not in self._cache:
            x = ca.SX.sym("x", self.model.n_x)
            u = ca.SX.sym("u", 2)
            p = ca.SX.sym("p", self.model.n_p)
            h = ca.SX.sym("h")
            ode = h * self.model.ode(x, u, p)
            opts: dict[str, Any] = {"reltol": self.reltol, "abstol": self.abstol}
            if self.method == "cvodes":
                # Adams is the cheaper multistep family here: the ODE is not stiff (the
                # supply line's bounds keep its time constant above milliseconds)
                opts.update(max_num_steps=100000, linear_multistep_method="adams")
            opts.update(self.integrator_options)
            self._cache[key] = ca.integrator(
                f"sim_{self.method}_{m}", self.method,
                {"x": x, "p": ca.vertcat(u, p, h), "ode": ode}, 0.0, list(range(1, m + 1)),
                opts)
        return self._cache[key]

    def _jit_options(self) -> dict[str, Any]:
        """CasADi options that JIT-compile a function (empty without :attr:`jit`)."""
        if not self.jit:
            return {}
        return {"jit": True, "compiler": "shell",
                "jit_options": {"flags": ["-O2"], "verbose": False}}

    def _rk4_chain(self, n_chunks: int) -> ca.Function:
        """RK4 steps chained: (x0, U[2 x K n], p, dt) -> X[4 x K n], K = RK4_CHUNK.

        Each chunk of K steps is one unrolled SX function (optionally JIT-compiled), and
        ``mapaccum`` chains the chunks: far less call overhead than one call per step.
        """
        key = ("rk4", n_chunks)
        if key not in self._cache:
            chunk = self._cache.get("rk4_chunk")
            if chunk is None:
                h_, t_, l_ = variant_flags(self.model.n_x)
                step = rk4_step_function(smooth=self.model.smooth, hysteresis=h_,
                                         thermal=t_, line=l_)
                k = self.RK4_CHUNK
                x = ca.SX.sym("x", self.model.n_x)
                us = ca.SX.sym("u", 2, k)
                p = ca.SX.sym("p", self.model.n_p)
                dt = ca.SX.sym("dt")
                cols, xk = [], x
                for i in range(k):
                    xk = step(xk, us[:, i], p, dt)
                    cols.append(xk)
                chunk = ca.Function("pam_rk4_chunk", [x, us, p, dt], [xk, ca.horzcat(*cols)],
                                    self._jit_options())
                self._cache["rk4_chunk"] = chunk
            self._cache[key] = chunk.mapaccum(f"rk4_chain_{n_chunks}", n_chunks, [0], [0])
        return self._cache[key]

    def _outputs(self, n: int) -> ca.Function:
        """The model's outputs mapped over ``n`` states (JIT-compiled with :attr:`jit`)."""
        key = ("out", n)
        if key not in self._cache:
            f = self.model.outputs
            if self.jit:
                f = ca.Function("pam_outputs_jit", f.sx_in(), f.call(f.sx_in()),
                                self._jit_options())
            self._cache[key] = f.map(n)
        return self._cache[key]

    # -- public ---------------------------------------------------------------------------
    def simulate(self, schedule: ValveSchedule, t_end: float, x0: ArrayLike | None = None,
                 params: ParameterSet | None = None) -> Trace:
        """Simulate one experiment.

        Parameters
        ----------
        schedule : ValveSchedule
            The commands; the valves follow them through the actuation edge
            (:class:`~pam_casadi.measurement.Actuation`, ``valve_delay_s``).
        t_end : float
            Duration [s].
        x0 : array_like, optional
            Initial state; default the paper's (548 kPa in both muscles, theta = 0).
        params : ParameterSet, optional
            Default: the model's (``Simulator(model=...)``), else
            :func:`pam_casadi.params.default_parameters`.

        Returns
        -------
        Trace
        """
        params = self._params(params)
        if not (np.isfinite(t_end) and t_end > 0):
            raise InputError(f"the duration must be positive, got {t_end}")
        return self._run(Actuation.of(params).applied(schedule), schedule, t_end, x0, params)

    def _params(self, params: ParameterSet | None) -> ParameterSet:
        """``params``, else the model's (``Simulator(model=...)``), else the default set."""
        if params is not None:
            return params
        return self.actuator.params if self.actuator is not None else default_parameters()

    def _run(self, acting: ValveSchedule, commands: ValveSchedule, t_end: float,
             x0: ArrayLike | None, params: ParameterSet) -> Trace:
        """Simulate valves ``acting`` (already through the actuation edge); the trace
        reports ``commands``."""
        start = pad_state(initial_state(params) if x0 is None else np.asarray(x0, float),
                          self.model.n_x)
        pv = params.vector()
        if self.method == "rk4":
            t, xs = self._simulate_rk4(acting, t_end, start, pv)
        else:
            t, xs = self._simulate_integrator(acting, t_end, start, pv)
            # the integrator also stops where delayed valves switch: report the output grid
            # and the command times only
            on_grid = np.abs(t / self.dt_out - np.round(t / self.dt_out)) < 1e-6
            at_cmd = np.min(np.abs(t[:, None] - commands.t_s[None, :]), axis=1) < 1e-12
            keep = on_grid | at_cmd | (np.arange(t.size) == t.size - 1)
            t, xs = t[keep], xs[:, keep]
        v1, v2 = commands.codes_at(t)  # the commands (the valves follow them with the delay)
        y = np.array(self._outputs(len(t))(xs, pv))
        return Trace(t, xs, v1, v2, dict(zip(OUTPUT_NAMES, y)))

    # -- stepwise: the plant of a closed loop -----------------------------------------------
    def reset(self, x0: ArrayLike | None = None, t0: float = 0.0,
              params: ParameterSet | None = None) -> dict[str, float]:
        """Start stepping from state ``x0`` (default the set-up) at time ``t0`` [s].

        Returns
        -------
        dict
            The readings at ``t0`` (through the sensors, noisy if :attr:`sensors` is set).
        """
        params = self._params(params)
        self._stepper = {"params": params, "t": float(t0),
                         "line": ValveLine(Actuation.of(params)),
                         "x": pad_state(initial_state(params) if x0 is None else x0,
                                        self.model.n_x)}
        return self.readings()

    @property
    def x(self) -> FloatArray:
        """The current state of the stepped plant (SI)."""
        return self._require_stepper()["x"].copy()

    @property
    def t(self) -> float:
        """The current time of the stepped plant [s]."""
        return float(self._require_stepper()["t"])

    def _require_stepper(self) -> dict[str, Any]:
        """The stepped plant's state (params, t, valve line, x); an error before :meth:`reset`."""
        if self._stepper is None:
            raise RuntimeError("call reset(x0) before make_step")
        return self._stepper

    def readings(self, noisy: bool = True) -> dict[str, float]:
        """What the sensors read now (dict of :data:`~pam_casadi.measurement.SIGNALS`)."""
        st = self._require_stepper()
        y = np.array(self.model.outputs(st["x"], st["params"].vector())).ravel()
        clean = {k: float(v) for k, v in zip(OUTPUT_NAMES[:len(SIGNALS)], y[:len(SIGNALS)])}
        if noisy and self.sensors is not None:
            # scalar readings stay scalar: Sensors.measure returns a float for each
            return cast(dict[str, float], self.sensors.measure(clean))
        return clean

    def make_step(self, u: Numbers, dt: float | None = None) -> dict[str, float]:
        """Send valve command ``u = (valve1, valve2)`` now and advance ``dt`` [s].

        Commands pass the actuation edge: with a valve delay, the previous command keeps
        acting until this one arrives (also across step boundaries).

        Returns
        -------
        dict
            The readings at the end of the step.
        """
        st = self._require_stepper()
        dt = self.dt_out if dt is None else float(dt)
        if not dt > 0:
            raise InputError(f"the step must be positive, got {dt}")
        codes = tuple(int(c) for c in np.asarray(u).ravel())
        if len(codes) != 2 or any(c not in (-1, 0, 1) for c in codes):
            raise InputError(f"a valve command is two codes in {{-1, 0, +1}}, got {u}")
        st["line"].send(st["t"], codes)
        acting = st["line"].applied_over(st["t"], st["t"] + dt)
        tr = self._run(acting, acting, dt, st["x"], st["params"])
        st["x"], st["t"] = tr.x[:, -1], st["t"] + dt
        return self.readings()

    def _simulate_integrator(self, schedule: ValveSchedule, t_end: float, x0: FloatArray,
                             pv: FloatArray) -> tuple[FloatArray, FloatArray]:
        """CVODES or IDAS, restarted at every valve switch: sample times and states."""
        dt = self.dt_out
        times: list[float] = [0.0]
        states: list[FloatArray] = [x0]
        x = x0
        for a, b, u in schedule.segments(t_end):
            # output times: global multiples of dt inside (a, b), then b itself; runs of
            # equal spacing go to one integrator call, so CVODES restarts only at switches
            # (and once more after a switch that falls between output samples)
            first = np.floor(a / dt + 1e-9) + 1
            out_t = np.r_[np.arange(first, np.floor(b / dt - 1e-9) + 1) * dt, b]
            steps = np.diff(np.r_[a, out_t])
            keep = steps > 1e-12
            out_t, steps = out_t[keep], steps[keep]
            pieces: list[tuple[float, int]] = []  # (spacing, number of equal steps)
            for h in steps:
                if pieces and abs(pieces[-1][0] - h) <= 1e-9 * dt:
                    pieces[-1] = (pieces[-1][0], pieces[-1][1] + 1)
                else:
                    pieces.append((float(h), 1))
            t_now = a
            for h, m in pieces:
                try:
                    res = self._integrator(m)(x0=x, p=np.r_[u, pv, h])
                except RuntimeError as e:
                    raise SolverError(
                        f"{self.method} failed on [{t_now:.6g}, {t_now + m * h:.6g}] s with "
                        f"valve codes {u}: {str(e).splitlines()[-1]} (reltol {self.reltol}, "
                        f"abstol {self.abstol}); try --method rk4") from None
                xf = np.array(res["xf"])
                states.extend(xf.T)
                x = xf[:, -1]
                t_now += m * h
            times.extend(out_t)
        return np.array(times), np.array(states).T

    def _simulate_rk4(self, schedule: ValveSchedule, t_end: float, x0: FloatArray,
                      pv: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Fixed-step RK4, switches at the nearest step: sample times and states."""
        n_out = int(round(t_end / self.dt_out))
        n = n_out * self.decimate
        k = self.RK4_CHUNK
        n_chunks = -(-n // k)
        # the code applied during each step; switches land on the nearest step
        mid = (np.arange(n_chunks * k) + 0.5) * self.rk4_dt
        v1, v2 = schedule.codes_at(mid)
        _, chain = self._rk4_chain(n_chunks)(x0, np.vstack([v1, v2]), pv, self.rk4_dt)
        xs = np.array(chain)[:, :n]
        t = np.arange(n_out + 1, dtype=float) * self.dt_out
        return t, np.hstack([x0[:, None], xs[:, self.decimate - 1::self.decimate]])


def simulate(schedule: ValveSchedule, t_end: float = 2.0, params: ParameterSet | None = None,
             method: str = "cvodes", x0: ArrayLike | None = None,
             **options: Any) -> Trace:
    """Simulate one experiment (see :class:`Simulator`; ``options`` are its settings,
    ``model=`` among them)."""
    return Simulator(method, **options).simulate(schedule, t_end, x0, params)


#: friction rate [1/s] (:func:`~pam_casadi.actuator.friction_rate`) above which the trace
#: maps integrate with BDF and Newton iteration: below it Adams with functional iteration
#: is faster, above it the friction's steep smooth sign limits Adams' step
#: (``benchmarks/bench_stiff_friction.py`` measures both sides)
STIFF_FRICTION_RATE = 250.0


def is_stiff(params: ParameterSet | ArrayLike) -> bool:
    """Whether a trace map at ``params`` (a set or a full vector) takes the stiff
    integrator: its friction rate above :data:`STIFF_FRICTION_RATE`."""
    prm = params if isinstance(params, ParameterSet) else named(params)
    return bool(float(friction_rate(prm)) > STIFF_FRICTION_RATE)


@lru_cache(maxsize=None)
def _grid_integrator(m: int, reltol: float = 1e-9, abstol: float = 1e-7, hysteresis: bool = False,
                     thermal: bool = False, line: bool = False,
                     stiff: bool = False) -> ca.Function:
    """CVODES with m outputs at tau = 1..m of dx/dtau = h f(x, u, p) (h: sample spacing).

    Adams with functional iteration, the non-stiff pairing: no Newton matrix to factor,
    which halves the cost of the forward sensitivities (their augmented system is 4 (1 +
    n_directions) states) at no loss of accuracy on these dynamics (the supply line's
    bounds keep its time constant above milliseconds: its variant is not stiff either).
    A steep friction sign (``stiff``) makes them stiff: then BDF with Newton iteration.
    """
    model = build_model(False, hysteresis, thermal, line)
    x, u = ca.SX.sym("x", model.n_x), ca.SX.sym("u", 2)
    p, h = ca.SX.sym("p", model.n_p), ca.SX.sym("h")
    method = (("bdf", "newton") if stiff else ("adams", "functional"))
    return ca.integrator(f"grid_{m}{'_stiff' if stiff else ''}", "cvodes",
                         {"x": x, "p": ca.vertcat(u, p, h), "ode": h * model.ode(x, u, p)},
                         0.0, list(range(1, m + 1)),
                         {"reltol": reltol, "abstol": abstol, "max_num_steps": 100000,
                          "linear_multistep_method": method[0],
                          "nonlinear_solver_iteration": method[1]})


def _event_intervals(schedule: ValveSchedule, t_samples: FloatArray,
                     delay_ref: float) -> list[Interval]:
    """Intervals between sample times and delayed valve switches, in time order.

    Switch ``k`` acts at ``t_k + delay``. Returns a list of ``(length, moves, codes,
    is_sample)``: the interval's length [s] at ``delay_ref``, how the length changes with
    the delay (+1: it ends at a switch, -1: it starts at one, 0: both or neither), the
    codes acting over it, and whether it ends at a sample. A switch that falls on a sample
    is ordered just after it (so the sample stays at its fixed time); lengths use the exact
    times, so the map is exact at ``delay_ref`` itself.
    """
    t0, t_end = t_samples[0], t_samples[-1]
    switches: list[tuple[float, float, tuple[int, int]]] = []
    arrivals = Actuation(delay_ref).arrival(schedule.t_s)
    for t_true, c1, c2 in zip(arrivals, schedule.valve1, schedule.valve2):
        t_order = t_true
        while np.min(np.abs(t_samples - t_order)) < 1e-9:
            t_order += 1e-6
        switches.append((t_order, t_true, (int(c1), int(c2))))
    codes: tuple[int, int] = (0, 0)
    for t_order, _, c in switches:
        if t_order <= t0:
            codes = c
    events: list[tuple[float, float, str, tuple[int, int] | None]] = sorted(
        [(t, t, "s", None) for t in t_samples[1:]]
        + [(a, b, "w", c) for a, b, c in switches if t0 < a < t_end])
    out: list[Interval] = []
    prev_t, prev_kind = t0, "s"
    for _, t_true, kind, switched in events:
        moves = (1 if kind == "w" else 0) - (1 if prev_kind == "w" else 0)
        out.append((t_true - prev_t, moves, codes, kind == "s"))
        if switched is not None:  # a switch (kind "w")
            codes = switched
        prev_t, prev_kind = t_true, kind
    return out


def same_event_order(schedule: ValveSchedule, t_samples: ArrayLike, delay_a: float,
                     delay_b: float) -> bool:
    """Whether delays ``a`` and ``b`` put every valve switch between the same two samples
    (then a :func:`trace_function` built at one is exact at the other)."""
    def order(d: float) -> list[tuple[int, tuple[int, int], bool]]:
        iv = _event_intervals(schedule, np.asarray(t_samples, float), d)
        return [(m, c, s) for _, m, c, s in iv]
    return order(delay_a) == order(delay_b)


def _shoot_intervals(intervals: Sequence[Interval], x_now: list[Expr],
                     integrate: Callable[[int, tuple[int, int], Expr], Expr],
                     delay_change: Expr) -> list[Expr]:
    """States at the samples, integrating interval by interval (see :func:`trace_function`).

    ``x_now`` is a one-element list holding the running state (updated in place);
    ``integrate(m, codes, h)`` integrates ``m`` steps of length ``h`` from it; an interval
    that starts or ends at a delayed switch lasts ``h + moves * delay_change``.
    """
    cols = [x_now[0]]
    i = 0
    while i < len(intervals):
        h, moves, codes, is_sample = intervals[i]
        if moves != 0:
            x_now[0] = integrate(1, codes, h + moves * delay_change)
            if is_sample:
                cols.append(x_now[0])
            i += 1
            continue
        if h <= 1e-12:  # two switches at the same time, or nothing in between
            if is_sample:
                cols.append(x_now[0])
            i += 1
            continue
        j = i  # a run of equal fixed steps between samples, all with the same codes
        while (j + 1 < len(intervals) and intervals[j + 1][1] == 0 and intervals[j + 1][3]
               and is_sample and intervals[j + 1][2] == codes
               and abs(intervals[j + 1][0] - h) <= 1e-9 * h):
            j += 1
        m = j - i + 1
        xf = integrate(m, codes, h)
        cols += [xf[:, k] for k in range(m) if intervals[i + k][3]]
        x_now[0] = xf[:, -1]
        i = j + 1
    return cols


def trace_function(schedule: ValveSchedule, t_samples: ArrayLike, x0: ArrayLike | None,
                   with_states: bool = False, delay_ref: float | None = None,
                   hysteresis: bool = False, reltol: float = 1e-9, abstol: float = 1e-7,
                   thermal: bool = False, line: bool = False,
                   stiff: bool = False) -> ca.Function:
    """Symbolic map ``p -> Y`` of one experiment's outputs at its sample times.

    Single shooting with CVODES (forward sensitivities give exact derivatives), restarted at
    every valve switch; the samples need not be uniform. The valves act ``valve_delay_s``
    (an entry of ``p``) after their commands: each switch time is ``t_cmd + delay`` with
    the delay symbolic, so the outputs are differentiable in it. The order of samples and
    switches is fixed at ``delay_ref``: the map is exact for delays that keep every switch
    between the same two samples (and a smooth extension beyond).

    Parameters
    ----------
    schedule : ValveSchedule
        The commands.
    t_samples : array_like
        Strictly increasing sample times [s], the first one the initial time (>= 0).
    x0 : array_like or None
        State at ``t_samples[0]``; None makes it an input of the function.
    delay_ref : float or None
        Delay [s] at which the structure is built (default 0); pass the value the function
        will be evaluated near.
    hysteresis : bool
        The 6-state hysteresis variant (``x0`` then has 6 entries).
    thermal : bool
        The 8-state thermal variant (``x0`` then has 8 entries).
    line : bool
        The supply-line variant (7 entries, 9 with ``thermal``).
    reltol, abstol : float
        CVODES tolerances (states in SI: rad, rad/s, Pa, N).
    stiff : bool
        BDF with Newton iteration in place of Adams with functional iteration: for
        parameters with a steep friction sign (:func:`is_stiff`); the same outputs to the
        tolerances.

    Returns
    -------
    casadi.Function
        ``(p) -> Y[5 x n]`` (or ``(x0, p) -> Y`` when ``x0`` is None): theta_deg, p1_kpa,
        p2_kpa, force1_n, force2_n at each sample; with ``with_states`` a second output,
        the states X[n_x x n].
    """
    model = build_model(False, hysteresis, thermal, line)
    t_samples = np.asarray(t_samples, float)
    p = ca.MX.sym("p", model.n_p)
    d_ref = 0.0 if delay_ref is None else float(delay_ref)
    x0_in = ca.MX.sym("x0", model.n_x)
    x = x0_in if x0 is None else ca.DM(pad_state(x0, model.n_x))
    x_now = [x]

    def integrate(m: int, codes: tuple[int, int], h: Expr) -> ca.MX:
        return _grid_integrator(m, reltol, abstol, hysteresis, thermal, line, stiff)(
            x0=x_now[0], p=ca.vertcat(ca.DM(codes), p, h))["xf"]

    # the states at the samples (the first a DM when x0 is given: CasADi promotes it to MX)
    cols: list[ca.MX] = _shoot_intervals(_event_intervals(schedule, t_samples, d_ref), x_now,
                                         integrate, named(p)["valve_delay_s"] - d_ref)
    xs = ca.horzcat(*cols)
    y = model.outputs.map(xs.shape[1])(xs, ca.repmat(p, 1, xs.shape[1]))
    outs: list[ca.MX] = [y[:5, :], xs] if with_states else [y[:5, :]]
    onames = ["Y", "X"] if with_states else ["Y"]
    if x0 is None:
        return ca.Function("trace", [x0_in, p], outs, ["x0", "p"], onames)
    return ca.Function("trace", [p], outs, ["p"], onames)
