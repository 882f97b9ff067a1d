"""Measurement sets a fit can use: steady-state tables and time-series traces.

Each set builds a CasADi residual graph ``p -> r`` over the model's full parameter vector;
missing cells (NaN) are left out of the residual, never treated as zeros. Rows or
experiments held out are not in the graph at all.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.actuator import build_model, state_count
from pam_casadi.errors import InputError
from pam_casadi.experiment import Experiment, experiments_from_traces
from pam_casadi.measurement import SIGNALS, named, state_from_readings
from pam_casadi.metrics import rmse
from pam_casadi.params import ParameterSet
from pam_casadi.simulate import is_stiff, same_event_order, trace_function
from pam_casadi.steady import (
    REST_KINDS,
    REST_TOLERANCES,
    STEADY_OUTPUTS,
    steady_inputs,
    steady_row_function,
    steady_row_jacobian,
)

from ._typing import Columns, FloatArray, IntArray, JacobianFunction, Label, ResidualFunction
from .problem import FreeParameters

#: Default measurement standard deviations, the residual weights (1 / sigma).
STEADY_SIGMA = {"p1_final_kpa": 1.0, "p2_final_kpa": 1.0, "k2_final_percent": 0.1,
                "theta_final_deg": 0.1}
TRACE_SIGMA = {"theta_deg": 0.1, "p1_kpa": 1.0, "p2_kpa": 1.0, "force1_n": 10.0,
               "force2_n": 10.0}
TRACE_SIGNALS = list(SIGNALS)


def rmse_or_none(a: ArrayLike, b: ArrayLike) -> float | None:
    """:func:`pam_casadi.metrics.rmse`, None (JSON null) where nothing is compared."""
    v = rmse(a, b)
    return None if np.isnan(v) else v


@dataclass
class SteadyData:
    """Rows of a steady-state table (exhausts of ``muscle``; the paper's experiments).

    Attributes
    ----------
    table : dict
        Columns of the table (all rows).
    rows : numpy.ndarray
        0-based indices of the rows this set uses.
    sigma : dict
        Column -> standard deviation (weight 1/sigma).
    weight : float
        Extra factor on this set's residuals when combined with others.
    mode, muscle :
        What each row does: ``"exhaust"`` (or ``"fill"``) of muscle 1 or 2 for its
        ``t_open_s``.
    name : str
        Label of this set's residuals.
    columns : tuple of str
        The final-value columns fitted (default all of :data:`STEADY_OUTPUTS`); the others
        are left out of the residual, e.g. to fit one quantity to one column.
    rest : str
        How a row's rest state is found (:data:`pam_casadi.steady.REST_KINDS`): the torque
        balance (default) or the dynamics simulated until it is read.
    hysteresis : bool
        With ``rest="simulated"``: the model variant with the hysteresis states.
    tolerances : (float, float)
        With ``rest="simulated"``: CVODES (reltol, abstol) of the rest states.
    """

    table: Columns
    rows: IntArray
    sigma: dict[str, float] = field(default_factory=lambda: dict(STEADY_SIGMA))
    weight: float = 1.0
    mode: str = "exhaust"
    muscle: int = 2
    name: str = "steady"
    columns: tuple[str, ...] = tuple(STEADY_OUTPUTS)
    rest: str = "balance"
    hysteresis: bool = False
    tolerances: tuple[float, float] = REST_TOLERANCES

    def __post_init__(self) -> None:
        unknown = [c for c in self.columns if c not in STEADY_OUTPUTS]
        if unknown or not self.columns:
            raise InputError(f"SteadyData.columns must be some of {STEADY_OUTPUTS}, got "
                             f"{list(self.columns)}")
        if self.rest not in REST_KINDS:
            raise InputError(f"SteadyData.rest must be one of {', '.join(REST_KINDS)}, got "
                             f"{self.rest!r}")

    def subset(self, rows: ArrayLike) -> SteadyData:
        """The same table and settings on other rows (0-based)."""
        return replace(self, rows=np.asarray(rows, int))

    def measured(self) -> FloatArray:
        """Rows x :data:`STEADY_OUTPUTS` of measured values; NaN where not measured or
        not among :attr:`columns`."""
        return np.column_stack([self.table[c][self.rows] if c in self.columns
                                else np.full(len(self.rows), np.nan) for c in STEADY_OUTPUTS])

    def _inputs(self) -> tuple[Any, Any, Any]:
        """The rows' initial states, valve inputs and opening times (steady row inputs)."""
        t, rows = self.table, self.rows
        return steady_inputs(t["t_open_s"][rows], t["p1_initial_kpa"][rows],
                             t["p2_initial_kpa"][rows], None, self.mode, self.muscle)

    def _cells(self) -> tuple[IntArray, IntArray, FloatArray, FloatArray, list[Label]]:
        """Measured cells ``(row index, column index)``, their weights and targets."""
        meas = self.measured()
        cells = [(i, j) for j in range(len(STEADY_OUTPUTS)) for i in range(len(self.rows))
                 if np.isfinite(meas[i, j])]
        ii = np.array([c[0] for c in cells], int)
        jj = np.array([c[1] for c in cells], int)
        w = np.array([self.weight / self.sigma[STEADY_OUTPUTS[j]] for j in jj])
        labels = [(int(self.rows[i]), STEADY_OUTPUTS[j]) for i, j in cells]
        return ii, jj, w, meas[ii, jj], labels

    def residual(self, p: Any, p_atm_pa: float | None = None) -> tuple[Any, list[Label]]:
        """Weighted residual (MX) of a symbolic parameter vector ``p``, and its labels."""
        y0, u, tt = self._inputs()
        n = len(self.rows)
        y = steady_row_function(self.rest, self.hysteresis, False,
                                tuple(self.tolerances)).map(n)(
            y0, u, tt, ca.repmat(p, 1, n))  # 4 x n (symbolic p: the non-stiff integrator)
        ii, jj, w, target, labels = self._cells()
        parts = [w[k] * (y[int(jj[k]), int(ii[k])] - target[k]) for k in range(len(w))]
        return ca.vertcat(*parts), labels

    def residual_functions(self, problem: FreeParameters) -> tuple[
            ResidualFunction, JacobianFunction, list[Label]]:
        """Numeric ``z -> r`` and ``z -> dr/dz`` (reverse-mode row Jacobians, chain rule).

        Simulated rest states take the integrator each evaluation's parameters call for
        (:func:`~pam_casadi.simulate.is_stiff`: a steep friction sign, BDF)."""
        y0, u, tt = self._inputs()
        n = len(self.rows)
        ii, jj, w, target, labels = self._cells()
        npar = build_model().n_p

        maps: dict[bool, tuple[Any, Any]] = {}

        def mapped(pv: FloatArray) -> tuple[Any, Any]:
            stiff = self.rest == "simulated" and is_stiff(pv)
            if stiff not in maps:
                tol = tuple(self.tolerances)
                maps[stiff] = (
                    steady_row_function(self.rest, self.hysteresis, stiff, tol).map(n),
                    steady_row_jacobian(self.rest, self.hysteresis, stiff, tol).map(n))
            return maps[stiff]

        def r(z: FloatArray) -> FloatArray:
            pv = problem.full_vector(z)
            y = np.array(mapped(pv)[0](y0, u, tt, pv))  # 4 x n
            return w * (y[jj, ii] - target)

        # reverse mode: four adjoint sweeps per row, all parameters at once
        def jac(z: FloatArray) -> FloatArray:
            pv = problem.full_vector(z)
            big = np.array(mapped(pv)[1](y0, u, tt, pv))  # 4 x (n * np)
            blocks = big.reshape(4, n, npar)                         # [output, row, param]
            dz = blocks[:, :, problem.index] * problem.scale
            return w[:, None] * dz[jj, ii, :]

        def r_of(zz: FloatArray, nn: FloatArray) -> FloatArray:
            return r(zz)

        def jac_of(zz: FloatArray, nn: FloatArray) -> tuple[FloatArray, FloatArray]:
            return jac(zz), np.zeros((len(w), 0))

        return r_of, jac_of, labels

    def nuisance_names(self) -> list[str]:
        """None: the rows start from their measured initial pressures."""
        return []

    def same_structure(self, delay_a: float, delay_b: float) -> bool:
        """Always: a delayed pulse lasts as long, the steady rows do not see the delay."""
        return True

    def n_units(self) -> int:
        """Number of rows."""
        return len(self.rows)


#: trace maps already built (see :meth:`TraceData._trace_function`), oldest first
_TRACE_FUNCTIONS: dict[tuple[Any, ...], Any] = {}
_TRACE_CACHE_SIZE = 256
#: residual graphs kept inside :func:`keep_residual_graphs` (None: not kept), least
#: recently used first; each holds its integrators' derivatives, 50-80 MB
_RESIDUAL_FUNCTIONS: dict[tuple[Any, ...], tuple[Any, Any, list[Label]]] | None = None
_RESIDUAL_CACHE_SIZE = 16


@contextmanager
def keep_residual_graphs() -> Iterator[None]:
    """Keep the trace sets' residual graphs (:meth:`TraceData.residual_functions`) for
    reuse inside the block, and free them after it.

    A diagnosis fits the same data with many free sets of a few sizes; outside such a
    block every fit builds its graphs and frees them with it. Worker processes forked
    inside the block inherit the graphs built so far.
    """
    global _RESIDUAL_FUNCTIONS
    outer = _RESIDUAL_FUNCTIONS
    if outer is None:
        _RESIDUAL_FUNCTIONS = {}
    try:
        yield
    finally:
        if outer is None:
            _RESIDUAL_FUNCTIONS = None


class _BufferCall:
    """A CasADi function of ``(z, zn, fixed, sel)`` evaluated straight into a new numpy
    array (its buffer interface: no conversion through ``DM``); ``fixed`` and ``sel``
    are fixed for the caller's fit."""

    def __init__(self, f: Any, fixed: ArrayLike, sel: ArrayLike) -> None:
        self.buf, self.run = f.buffer()
        self.fixed = np.ascontiguousarray(fixed, float)
        self.sel = np.asarray(sel, float).ravel(order="F")  # CasADi is column-major
        self.shape: tuple[int, int] = f.size_out(0)
        self.buf.set_arg(2, self.fixed.data)  # ndarray.data: a memoryview of its buffer
        self.buf.set_arg(3, self.sel.data)

    def __call__(self, z: ArrayLike, zn: ArrayLike) -> FloatArray:
        z, zn = np.ascontiguousarray(z, float), np.ascontiguousarray(zn, float)
        out = np.empty(self.shape[0] * self.shape[1])
        self.buf.set_arg(0, z.data)
        self.buf.set_arg(1, zn.data)
        self.buf.set_res(0, out.data)
        self.run()
        return out.reshape(self.shape[1], self.shape[0]).T


@dataclass
class TraceData:
    """Experiments (:class:`~pam_casadi.experiment.Experiment`), each simulated with its own
    valve commands.

    The initial state of each experiment is its known ``x0``, else its first readings
    through the sensor edge (:func:`pam_casadi.measurement.state_from_readings`: at rest,
    the offsets of the parameter vector taken off the pressure readings); either way it is
    shifted by three fitted nuisance offsets. Samples not measured are NaN and left out.
    ``hysteresis`` selects the 6-state model variant (the hysteresis forces start at 0),
    ``thermal`` the 8-state one (the air starts at the wall's temperature), ``line`` the
    supply-line one (7 or 9 states; the line starts at the source's pressure).
    The valve delay of the parameter vector moves the switches; the graphs are built
    around the nominal delay of the fit.

    Attributes
    ----------
    experiments : list of Experiment
    sigma : dict
        Signal -> standard deviation (weight 1/sigma).
    weight : float
        Extra factor on this set's residuals when combined with others.
    name : str
    hysteresis : bool
    tolerances : (float, float)
        CVODES (reltol, abstol) of the trace simulations.
    thermal : bool
    line : bool
    """

    experiments: list[Experiment]
    sigma: dict[str, float] = field(default_factory=lambda: dict(TRACE_SIGMA))
    weight: float = 1.0
    name: str = "traces"
    hysteresis: bool = False
    tolerances: tuple[float, float] = (1e-9, 1e-7)
    thermal: bool = False
    line: bool = False

    #: scales of the initial-state nuisance offsets, in reading units: theta [deg], p1,
    #: p2 [kPa]
    X0_SCALE: ClassVar[FloatArray] = np.array([0.1, 1.0, 1.0])

    @classmethod
    def from_experiments(cls, experiments: Iterable[Experiment], decimate: int = 1,
                         **settings: Any) -> TraceData:
        """Fit data of ``experiments``, every ``decimate``-th sample (commands exact)."""
        exps = [e.decimated(decimate) if decimate > 1 else e for e in experiments]
        return cls(exps, **settings)

    @classmethod
    def from_traces(cls, traces: Mapping[str, Columns], decimate: int = 1) -> TraceData:
        """From the ``{name: columns}`` of :func:`pam_casadi.data.load_traces`."""
        return cls.from_experiments(experiments_from_traces(traces), decimate)

    def _with(self, experiments: list[Experiment] | None = None, hysteresis: bool | None = None,
              thermal: bool | None = None, line: bool | None = None) -> TraceData:
        """A copy with some of the experiments and the model variant changed."""
        return TraceData(self.experiments if experiments is None else experiments,
                         self.sigma, self.weight, self.name,
                         self.hysteresis if hysteresis is None else hysteresis,
                         self.tolerances, self.thermal if thermal is None else thermal,
                         self.line if line is None else line)

    def subset(self, names: Iterable[str]) -> TraceData:
        """The experiments named in ``names`` (in this set's order)."""
        names = list(names)
        return self._with([e for e in self.experiments if e.name in names])

    def variant(self, hysteresis: bool, thermal: bool = False, line: bool = False) -> TraceData:
        """The same experiments for the model variant with or without hysteresis (and
        thermal, supply-line) states."""
        return self._with(hysteresis=hysteresis, thermal=thermal, line=line)

    @property
    def n_x(self) -> int:
        """States of the model variant: 4, 6 (hysteresis), 7 (line), 8 (thermal), 9."""
        return state_count(self.hysteresis, self.thermal, self.line)

    def same_structure(self, delay_a: float, delay_b: float) -> bool:
        """Whether the trace graphs built at one valve delay are exact at the other."""
        return all(same_event_order(e.schedule, e.t_s, delay_a, delay_b)
                   for e in self.experiments)

    def signals(self) -> list[str]:
        """The signals measured in at least one experiment."""
        return [c for c in TRACE_SIGNALS if any(e.mask(c).any() for e in self.experiments)]

    def n_measured(self) -> int:
        """Number of measured samples over all experiments and signals."""
        return sum(int(e.mask(c).sum()) for e in self.experiments for c in TRACE_SIGNALS)

    def initial_state(self, e: Experiment, p: Any, dx0_k: Any = None) -> Any:
        """Initial state of experiment ``e`` (MX or numeric, as ``p`` and ``dx0_k``).

        ``p`` is a full parameter vector; ``dx0_k`` the 3 scaled nuisance offsets of theta,
        p1 and p2 (:attr:`X0_SCALE`), or None.
        """
        n_x = self.n_x
        d = [0.0, 0.0, 0.0] if dx0_k is None else [dx0_k[i] * self.X0_SCALE[i] for i in range(3)]
        symbolic = any(isinstance(v, (ca.MX, ca.SX)) for v in d + [p])
        if e.x0 is not None:
            shift = [np.radians(1.0) * d[0], 0.0, 1e3 * d[1], 1e3 * d[2]] + [0.0] * (n_x - 4)
            x0 = e.initial_state(None, n_x)
            return ca.DM(x0) + ca.vertcat(*shift) if symbolic else x0 + np.array(shift, float)
        r, sensed = e.initial_readings()
        return state_from_readings(r["theta_deg"] + d[0], r["p1_kpa"] + d[1],
                                   r["p2_kpa"] + d[2], named(p), n_x=n_x,
                                   from_sensors=sensed)

    def names(self) -> list[str]:
        """The experiments' names."""
        return [e.name for e in self.experiments]

    def nuisance_names(self) -> list[str]:
        """Per experiment, offsets of its initial state from the first sample (fitted)."""
        return [f"{e.name}:{c}" for e in self.experiments
                for c in ("theta0_rad", "p1_0_pa", "p2_0_pa")]

    def _trace_function(self, e: Experiment, delay_ref: float, stiff: bool = False) -> Any:
        """The experiment's map ``(x0, p) -> Y``, built once per experiment, delay,
        tolerances and integrator (a diagnosis refits the same experiments for every
        candidate effect)."""
        key = (e.schedule.t_s.tobytes(), e.schedule.valve1.tobytes(),
               e.schedule.valve2.tobytes(), e.t_s.tobytes(), float(delay_ref),
               bool(self.hysteresis), tuple(self.tolerances), bool(self.thermal),
               bool(self.line), bool(stiff))
        if key not in _TRACE_FUNCTIONS:
            if len(_TRACE_FUNCTIONS) >= _TRACE_CACHE_SIZE:
                _TRACE_FUNCTIONS.pop(next(iter(_TRACE_FUNCTIONS)))
            _TRACE_FUNCTIONS[key] = trace_function(
                e.schedule, e.t_s, None, delay_ref=delay_ref, hysteresis=self.hysteresis,
                reltol=self.tolerances[0], abstol=self.tolerances[1], thermal=self.thermal,
                line=self.line, stiff=stiff)
        return _TRACE_FUNCTIONS[key]

    def residual(self, p: Any, p_atm_pa: float | None = None, dx0: Any = None,
                 delay_ref: float = 0.0, stiff: bool = False) -> tuple[Any, list[Label]]:
        """Weighted residual (MX); ``dx0`` (3 per experiment, scaled) shifts initial states;
        ``stiff``: the trace maps' stiff integrator
        (:func:`~pam_casadi.simulate.trace_function`)."""
        parts: list[Any] = []
        labels: list[Label] = []
        for k, e in enumerate(self.experiments):
            x0 = self.initial_state(e, p, None if dx0 is None else dx0[3 * k:3 * k + 3])
            y = self._trace_function(e, delay_ref, stiff)(x0, p)
            for j, c in enumerate(TRACE_SIGNALS):
                m = e.signal(c)
                ok = np.flatnonzero(np.isfinite(m))
                if ok.size == 0:
                    continue
                scale = self.weight / self.sigma[c]
                parts.append(scale * (y[j, ok.tolist()].T - ca.DM(m[ok])))
                labels += [(e.name, c)] * ok.size
        return ca.vertcat(*parts), labels

    def _content_key(self) -> tuple[Any, ...]:
        """Everything the residual graph of this set is built from, as a hashable key."""
        exps = tuple((e.name, e.schedule.t_s.tobytes(), e.schedule.valve1.tobytes(),
                      e.schedule.valve2.tobytes(), e.t_s.tobytes(),
                      None if e.x0 is None else np.asarray(e.x0, float).tobytes(),
                      tuple(e.signal(c).tobytes() for c in TRACE_SIGNALS))
                     for e in self.experiments)
        return (exps, tuple(sorted(self.sigma.items())), float(self.weight),
                bool(self.hysteresis), tuple(self.tolerances), bool(self.thermal),
                bool(self.line))

    def _residual_graphs(self, n_z: int, delay_ref: float,
                         stiff: bool = False) -> tuple[Any, Any, list[Label]]:
        """``(z, zn, fixed, sel) -> r`` and ``-> d r / d(z, zn)`` (dense), and the labels,
        with the full parameter vector ``fixed + sel @ z``
        (:meth:`~.problem.FreeParameters.affine`).

        Inside :func:`keep_residual_graphs`, built once per data, number of free
        parameters, valve delay and integrator (``stiff``): the candidate fits of a
        diagnosis free different parameters of the same data, and building the Jacobian
        (the integrators' forward derivatives) cost about a quarter of each fit. Kept
        alive, the graphs also keep CasADi's derivative functions of the trace maps, which
        it caches only weakly.
        """
        cache = _RESIDUAL_FUNCTIONS
        key: tuple[Any, ...] = ()
        if cache is not None:
            key = (self._content_key(), int(n_z), float(delay_ref), bool(stiff))
            kept = cache.pop(key, None)
            if kept is not None:
                cache[key] = kept  # most recently used last
                return kept
        n_p = build_model().n_p
        z = ca.MX.sym("z", n_z)
        zn = ca.MX.sym("zn", 3 * len(self.experiments))
        fixed, sel = ca.MX.sym("fixed", n_p), ca.MX.sym("sel", n_p, n_z)
        r, labels = self.residual(fixed + ca.mtimes(sel, z), None, zn, delay_ref, stiff)
        inputs = [z, zn, fixed, sel]
        rf = ca.Function("r_traces", inputs, [r])
        # one Jacobian in (z, zn): each integrator's forward sensitivities in one sweep
        # (two separate Jacobians integrate every experiment's nominal solution twice)
        jf = ca.Function("J_traces", inputs, [ca.densify(ca.jacobian(r, ca.vertcat(z, zn)))])
        if cache is not None:
            while len(cache) >= _RESIDUAL_CACHE_SIZE:
                cache.pop(next(iter(cache)), None)
            cache[key] = (rf, jf, labels)
        return rf, jf, labels

    def residual_functions(self, problem: FreeParameters) -> tuple[
            ResidualFunction, JacobianFunction, list[Label]]:
        """``(z, zn) -> r`` and ``(z, zn) -> (dr/dz, dr/dzn)``, forward sensitivities.

        ``zn`` are this set's nuisance parameters (:meth:`nuisance_names`). Each
        evaluation takes the integrator its parameters call for
        (:func:`~pam_casadi.simulate.is_stiff`: a fit whose friction grows steep moves to
        the stiff one); each kind's graphs are built on first use.
        """
        n_z = len(problem.names)
        delay = problem.nominal["valve_delay_s"]
        fixed, sel = problem.affine()
        evals: dict[bool, tuple[_BufferCall, _BufferCall]] = {}

        def pick(zz: FloatArray) -> tuple[_BufferCall, _BufferCall]:
            stiff = is_stiff(fixed + sel @ np.asarray(zz, float))
            if stiff not in evals:
                rf, jf, _ = self._residual_graphs(n_z, delay, stiff)
                evals[stiff] = (_BufferCall(rf, fixed, sel), _BufferCall(jf, fixed, sel))
            return evals[stiff]

        stiff0 = is_stiff(problem.nominal)
        rf0, jf0, labels = self._residual_graphs(n_z, delay, stiff0)
        evals[stiff0] = (_BufferCall(rf0, fixed, sel), _BufferCall(jf0, fixed, sel))

        def r(zz: FloatArray, nn: FloatArray) -> FloatArray:
            return pick(zz)[0](zz, nn).ravel()

        def jac(zz: FloatArray, nn: FloatArray) -> tuple[FloatArray, FloatArray]:
            j = pick(zz)[1](zz, nn)
            return j[:, :n_z], j[:, n_z:]

        return r, jac, labels

    def predictions(self, params: ParameterSet, dx0: Mapping[str, ArrayLike] | None = None
                    ) -> dict[str, dict[str, FloatArray]]:
        """Predicted signals per experiment; ``dx0`` scaled initial-state offsets (or None)."""
        out: dict[str, dict[str, FloatArray]] = {}
        pv = params.vector()
        for e in self.experiments:
            d = None if dx0 is None or e.name not in dx0 else np.asarray(dx0[e.name])
            x0 = self.initial_state(e, pv, d)
            y = np.array(self._trace_function(e, params["valve_delay_s"],
                                              is_stiff(params))(x0, pv))
            out[e.name] = dict(zip(TRACE_SIGNALS, y))
        return out

    def n_units(self) -> int:
        """Number of experiments."""
        return len(self.experiments)
