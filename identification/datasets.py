"""Measurement sets a fit can use: steady-state tables and time-series traces.

Each set builds a CasADi residual graph ``p -> r`` over the model's full parameter vector;
missing cells (NaN) are left out of the residual, never treated as zeros. Rows or
experiments held out are not in the graph at all.
"""
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pam_casadi.params import NAMES, P0_KPA
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import same_event_order, trace_function
from pam_casadi.actuator import build_model
from pam_casadi.steady import (STEADY_OUTPUTS, steady_inputs, steady_row_function,
                               steady_row_jacobian, steady_table_function)

#: Default measurement standard deviations, the residual weights (1 / sigma).
STEADY_SIGMA = {"p1_final_kpa": 1.0, "p2_final_kpa": 1.0, "k2_final_percent": 0.1,
                "theta_final_deg": 0.1}
TRACE_SIGMA = {"theta_deg": 0.1, "p1_kpa": 1.0, "p2_kpa": 1.0, "force1_n": 10.0,
               "force2_n": 10.0}
TRACE_SIGNALS = ["theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n"]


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
    """

    table: dict
    rows: np.ndarray
    sigma: dict = field(default_factory=lambda: dict(STEADY_SIGMA))
    weight: float = 1.0
    mode: str = "exhaust"
    muscle: int = 2
    name: str = "steady"

    def subset(self, rows):
        return SteadyData(self.table, np.asarray(rows, int), self.sigma, self.weight, self.mode,
                          self.muscle, self.name)

    def measured(self):
        return np.column_stack([self.table[c][self.rows] for c in STEADY_OUTPUTS])

    def prediction_function(self, p_atm_pa):
        t = self.table
        return steady_table_function(t["t_open_s"][self.rows], t["p1_initial_kpa"][self.rows],
                                     t["p2_initial_kpa"][self.rows], p_atm_pa, self.mode,
                                     self.muscle)

    def residual_functions(self, problem):
        """Numeric ``z -> r`` and ``z -> dr/dz`` (reverse-mode row Jacobians, chain rule)."""
        t, rows = self.table, self.rows
        x0, u, tt = steady_inputs(t["t_open_s"][rows], t["p1_initial_kpa"][rows],
                                  t["p2_initial_kpa"][rows], problem.nominal["p_atm_pa"],
                                  self.mode, self.muscle)
        n = len(rows)
        g = steady_row_function().map(n)
        gj = steady_row_jacobian().map(n)
        meas = self.measured()
        cells = [(i, j) for j, c in enumerate(STEADY_OUTPUTS) for i in range(n)
                 if np.isfinite(meas[i, j])]
        ii = np.array([c[0] for c in cells], int)
        jj = np.array([c[1] for c in cells], int)
        w = np.array([self.weight / self.sigma[STEADY_OUTPUTS[j]] for j in jj])
        target = meas[ii, jj]
        labels = [(int(rows[i]), STEADY_OUTPUTS[j]) for i, j in cells]
        npar = build_model().n_p

        def r(z):
            y = np.array(g(x0, u, tt, problem.full_vector(z)))  # 4 x n
            return w * (y[jj, ii] - target)

        def jac(z):
            big = np.array(gj(x0, u, tt, problem.full_vector(z)))  # 4 x (n * np)
            blocks = big.reshape(4, n, npar)                         # [output, row, param]
            dz = blocks[:, :, problem.index] * problem.scale
            return w[:, None] * dz[jj, ii, :]

        return (lambda zz, nn: r(zz)), (lambda zz, nn: (jac(zz), np.zeros((len(w), 0)))), labels

    def nuisance_names(self):
        return []

    def same_structure(self, delay_a, delay_b):
        return True  # a delayed pulse lasts as long: the steady rows do not see the delay

    def n_units(self):
        return len(self.rows)


@dataclass
class TraceExperiment:
    name: str
    t_s: np.ndarray
    schedule: ValveSchedule
    measured: dict
    x0: np.ndarray
    #: whether x0's p1, p2 are sensor readings (then the sensor offsets are taken off)
    x0_from_sensors: tuple = (False, False)


@dataclass
class TraceData:
    """Experiments of a trace file, each simulated with its own valve sequence.

    The initial state of each experiment is its first sample (at rest: omega = 0); cells
    not measured are NaN and left out. ``hysteresis`` selects the 6-state model variant
    (the hysteresis forces start at 0). The valve delay of the parameter vector moves the
    switches; the graphs are built around the nominal delay of the fit.
    """

    experiments: list
    sigma: dict = field(default_factory=lambda: dict(TRACE_SIGMA))
    weight: float = 1.0
    name: str = "traces"
    hysteresis: bool = False
    #: CVODES (reltol, abstol) of the trace simulations
    tolerances: tuple = (1e-9, 1e-7)

    @classmethod
    def from_traces(cls, traces, params, path="<traces>", decimate=1):
        exps = []
        pa = params["p_atm_pa"]
        for name, tr in traces.items():
            idx = np.arange(0, len(tr["t_s"]), decimate)
            t = tr["t_s"][idx]
            sched = ValveSchedule.from_samples(tr["t_s"], tr["valve1"], tr["valve2"])
            # initial state: the first sample where measured, else the paper's set-up
            # (theta 0, 548 kPa); either way it is refined as a nuisance parameter
            default = {"theta_deg": 0.0, "p1_kpa": P0_KPA, "p2_kpa": P0_KPA}
            first = {}
            for c, d0 in default.items():
                v = tr[c][0] if c in tr else np.nan
                first[c] = v if np.isfinite(v) else d0
            x0 = np.array([np.radians(first["theta_deg"]), 0.0, pa + 1e3 * first["p1_kpa"],
                           pa + 1e3 * first["p2_kpa"]])
            meas = {c: tr[c][idx] if c in tr else np.full(idx.size, np.nan)
                    for c in TRACE_SIGNALS}
            from_sensors = tuple(bool(c in tr and np.isfinite(tr[c][0]))
                                 for c in ("p1_kpa", "p2_kpa"))
            exps.append(TraceExperiment(name, t, sched, meas, x0, from_sensors))
        return cls(exps)

    def subset(self, names):
        names = list(names)
        return TraceData([e for e in self.experiments if e.name in names], self.sigma,
                         self.weight, self.name, self.hysteresis, self.tolerances)

    def variant(self, hysteresis):
        """The same experiments for the model variant with or without hysteresis states."""
        return TraceData(self.experiments, self.sigma, self.weight, self.name, hysteresis,
                         self.tolerances)

    def same_structure(self, delay_a, delay_b):
        """Whether the trace graphs built at one valve delay are exact at the other."""
        return all(same_event_order(e.schedule, e.t_s, delay_a, delay_b)
                   for e in self.experiments)

    def signals(self):
        """The signals measured in at least one experiment."""
        return [c for c in TRACE_SIGNALS
                if any(np.isfinite(e.measured[c]).any() for e in self.experiments)]

    def _x0(self, e, p, dx0_k):
        """Initial state (MX or numeric): first sample, sensor offsets of ``p`` taken off
        where it is a reading, shifted by the scaled nuisance offsets ``dx0_k``."""
        numeric = not isinstance(p, (ca.MX, ca.SX))
        off = [p[NAMES.index(n)] for n in ("p1_sensor_offset_pa", "p2_sensor_offset_pa")]
        off = [o if s else 0.0 for o, s in zip(off, e.x0_from_sensors)]
        d = [0.0, 0.0, 0.0] if dx0_k is None else [dx0_k[i] * self.X0_SCALE[i] for i in range(3)]
        parts = [e.x0[0] + d[0], 0.0, e.x0[2] + d[1] - off[0], e.x0[3] + d[2] - off[1]]
        parts += [0.0, 0.0] if self.hysteresis else []
        return np.array(parts, float) if numeric else ca.vertcat(*parts)

    def names(self):
        return [e.name for e in self.experiments]

    #: scales of the initial-state nuisance parameters: theta [rad], p1, p2 [Pa]
    X0_SCALE = np.array([np.radians(0.1), 1e3, 1e3])

    def nuisance_names(self):
        """Per experiment, offsets of its initial state from the first sample (fitted)."""
        return [f"{e.name}:{c}" for e in self.experiments
                for c in ("theta0_rad", "p1_0_pa", "p2_0_pa")]

    def residual(self, p, p_atm_pa, dx0=None, delay_ref=0.0):
        """Weighted residual (MX); ``dx0`` (3 per experiment, scaled) shifts initial states."""
        parts, labels = [], []
        for k, e in enumerate(self.experiments):
            x0 = self._x0(e, p, None if dx0 is None else dx0[3 * k:3 * k + 3])
            y = trace_function(e.schedule, e.t_s, None, delay_ref=delay_ref,
                               hysteresis=self.hysteresis, reltol=self.tolerances[0],
                               abstol=self.tolerances[1])(x0, p)
            for j, c in enumerate(TRACE_SIGNALS):
                m = e.measured[c]
                ok = np.flatnonzero(np.isfinite(m))
                if ok.size == 0:
                    continue
                scale = self.weight / self.sigma[c]
                parts.append(scale * (y[j, ok.tolist()].T - ca.DM(m[ok])))
                labels += [(e.name, c)] * ok.size
        return ca.vertcat(*parts), labels

    def residual_functions(self, problem):
        """``(z, zn) -> r`` and ``(z, zn) -> (dr/dz, dr/dzn)``, forward sensitivities.

        ``zn`` are this set's nuisance parameters (:meth:`nuisance_names`).
        """
        z = ca.MX.sym("z", len(problem.names))
        zn = ca.MX.sym("zn", 3 * len(self.experiments))
        r, labels = self.residual(problem.full_vector(z), problem.nominal["p_atm_pa"], zn,
                                  problem.nominal["valve_delay_s"])
        rf = ca.Function("r_traces", [z, zn], [r])
        jf = ca.Function("J_traces", [z, zn], [ca.jacobian(r, z), ca.jacobian(r, zn)])

        def jac(zz, nn):
            a, b = jf(zz, nn)
            return np.array(a), np.array(b)

        return (lambda zz, nn: np.array(rf(zz, nn)).ravel(), jac, labels)

    def predictions(self, params, dx0=None):
        """Predicted signals per experiment; ``dx0`` scaled initial-state offsets (or None)."""
        out = {}
        pv = params.vector()
        for k, e in enumerate(self.experiments):
            d = None if dx0 is None or e.name not in dx0 else np.asarray(dx0[e.name])
            x0 = self._x0(e, pv, d)
            y = np.array(trace_function(e.schedule, e.t_s, None,
                                        delay_ref=params["valve_delay_s"],
                                        hysteresis=self.hysteresis,
                                        reltol=self.tolerances[0],
                                        abstol=self.tolerances[1])(x0, pv))
            out[e.name] = dict(zip(TRACE_SIGNALS, y))
        return out

    def n_units(self):
        return len(self.experiments)
