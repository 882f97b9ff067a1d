"""The data a diagnosis works on: a training part to fit, a held-out part to score.

Three kinds: trace files (whole experiments held out), steady-state tables (rows held
out) and isometric pressure series (whole series held out: by rest length, test or
contraction). All give the same three operations, so the ranking does not care which it has:
``fit_model`` (least squares on the training part, :func:`identification.fit.fit`),
``evaluate`` (residuals on the held-out part) and ``signals``.

A fit that uses up its evaluations is kept (scored, but marked not converged, so it
cannot be significant) rather than dropped from the ranking.

On held-out experiments only the initial state (3 numbers each, the first sample's
neighbourhood) is estimated, with every model parameter fixed: the first sample is one
noisy reading, and an error in where an experiment starts is not an error of the model.
"""
from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.errors import DataError, PamError, SolverError
from pam_casadi.experiment import Experiment
from pam_casadi.params import ParameterSet
from pam_casadi.steady import REST_TOLERANCES, STEADY_OUTPUTS, predict_steady_table

from .._typing import Columns, FloatArray
from ..datasets import STEADY_SIGMA, TRACE_SIGMA, TRACE_SIGNALS, SteadyData, TraceData
from ..datasets import rmse_or_none as rmse
from ..fit import FitResult, FitSettings, fit
from ..heat_exchange import Series, rig_base
from ..series_data import LOST_RANGE_S, SERIES_SIGMA_KPA, SeriesData
from ..series_data import SIGNAL as SERIES_SIGNAL

#: The baseline's free parameters: the paper's model with its uncertain quantities (the
#: damper R, the initial contraction, the effective valve conductance, the spring K_S);
#: every effect parameter stays at its "off" value.
#: A pressure series' baseline is the rig's pneumatics with eq. (8): its valve's
#: conductance and subsonic index, the supply pressure and the dead volume of its tubing
#: and fittings (constants of the rig, not effects of the muscle), plus the valve's lost
#: opening (:class:`~identification.series_data.SeriesData`).
BASELINE_FREE = {"traces": ["R_m2s", "k0", "C_m3_per_s_pa", "K_S_N"],
                 "steady": ["k0", "C_m3_per_s_pa", "K_S_N"],
                 "series": ["C_m3_per_s_pa", "p_supply_pa", "subsonic_index_m",
                            "dead_volume_m3"]}


#: CVODES tolerances of the diagnosis' simulations and the fits' stopping tolerance
#: (``xtol``, ``ftol``, ``gtol`` of the trust region): looser than identification's
#: defaults. A ranking needs BIC, F and held-out differences: a relative cost change of
#: 1e-5 at the last step is a BIC change of ~0.1 on ~10^4 residuals (the margin is 10),
#: and simulation errors of these tolerances stay far below the sensor noise (at most
#: 0.01 sigma on the benchmark plant). ``REFERENCE_*``: the tighter values used before
#: (``DiagnosisSettings.reference()``, the benchmark's comparison).
TOLERANCES = (1e-6, 1e-4)
FIT_TOL = 1e-5
REFERENCE_TOLERANCES = (1e-7, 1e-5)
#: CVODES tolerances of a table's simulated rest states in a ranking: their reverse-mode
#: Jacobians feed the linearised leave-one-out, which is more sensitive than the traces'
#: forward ones (on Table 3 at the traces' 1e-6 / 1e-4 a candidate's cross-validated
#: ratio moved by up to 0.4; at these, by at most 0.003 from the 1e-8 / 1e-6 of
#: :data:`pam_casadi.steady.REST_TOLERANCES`, in about four fifths of the time)
REST_RANKING_TOLERANCES = (1e-7, 1e-5)
REFERENCE_FIT_TOL = 1e-8
#: one start, that stopping tolerance, a start that uses up its evaluations kept
FIT_SETTINGS = FitSettings(n_starts=1, tol=FIT_TOL, accept_max_nfev=True)


@dataclass
class Evaluation:
    """Residuals of one parameter set on the held-out part.

    Attributes
    ----------
    rmse : dict
        Signal -> RMSE in the signal's units (None where not measured).
    sse : float
        Sum of squared weighted residuals (weights 1/sigma).
    n : int
        Number of residuals.
    cells : list of dict
        Per unit (experiment or row): ``name``, ``resid`` (signal -> weighted residual
        array), ``pred`` and ``meas`` (signal -> arrays), plus what localisation needs.
    """

    rmse: dict[str, float | None]
    sse: float
    n: int
    cells: list[dict[str, Any]]
    #: held-out experiment -> its fitted initial-state offsets
    x0_offsets: dict[str, list[float]] | None = None

    @property
    def rms(self) -> float:
        """Pooled RMS of the weighted residuals (1 = at the noise level of sigma)."""
        return float(np.sqrt(self.sse / max(self.n, 1)))


class TraceCase:
    """Trace experiments (:class:`~pam_casadi.experiment.Experiment`) split into training
    and held-out ones; the fits use every ``decimate``-th sample, the sparse regression
    all of them (:attr:`experiments`)."""

    kind: ClassVar[str] = "traces"

    def __init__(self, experiments: Iterable[Experiment], holdout: Sequence[str],
                 path: str = "<traces>", decimate: int = 10,
                 sigma: Mapping[str, float] | None = None,
                 tolerances: tuple[float, float] = TOLERANCES, fit_tol: float = FIT_TOL
                 ) -> None:
        self.path = path
        self.experiments = list(experiments)
        self.fit_settings = FIT_SETTINGS.replace(tol=fit_tol)
        self.all = TraceData.from_experiments(self.experiments, decimate,
                                              tolerances=tuple(tolerances))
        if sigma:
            self.all.sigma.update(sigma)
        names = self.all.names()
        unknown = [h for h in holdout if h not in names]
        if unknown:
            raise DataError(path, f"--holdout names experiment(s) {unknown} not in the file "
                            f"(experiments: {', '.join(names)})")
        self.holdout = [n for n in names if n in holdout]
        self.train_names = [n for n in names if n not in holdout]
        if not self.train_names or not self.holdout:
            raise PamError(f"{path}: needs at least one training and one held-out "
                           f"experiment (train {self.train_names}, held out {self.holdout})")
        self.train = self.all.subset(self.train_names)
        self.hold = self.all.subset(self.holdout)
        self.n_train = self.train.n_measured()

    def signals(self) -> list[str]:
        return self.all.signals()

    def split(self) -> dict[str, Any]:
        return {"unit": "experiment", "train": self.train_names, "holdout": self.holdout}

    def fit_model(self, free: Sequence[str], start: ParameterSet, hysteresis: bool = False,
                  nuisance_start: ArrayLike | None = None, max_nfev: int = 40,
                  scales: Mapping[str, float] | None = None, thermal: bool = False,
                  line: bool = False) -> FitResult:
        return fit([self.train.variant(hysteresis, thermal, line)], start, list(free),
                   self.fit_settings.replace(max_nfev=max_nfev), log_level=logging.DEBUG,
                   nuisance_start=nuisance_start, scales=scales)

    def evaluate(self, params: ParameterSet, hysteresis: bool = False,
                 start: Evaluation | None = None, thermal: bool = False, line: bool = False,
                 fit_result: FitResult | None = None) -> Evaluation:
        """Held-out residuals of ``params``, each held-out initial state fitted first
        (from ``start``, an :class:`Evaluation` whose offsets are near, e.g. the model's
        that this one extends; default the first samples)."""
        hold = self.hold.variant(hysteresis, thermal, line)
        x0 = start.x0_offsets if start is not None and start.x0_offsets else None
        nuis = (np.concatenate([x0[n] for n in hold.names()])
                if x0 and all(n in x0 for n in hold.names()) else None)
        try:
            st = fit([hold], params, [], self.fit_settings.replace(max_nfev=8),
                     log_level=logging.DEBUG, nuisance_start=nuis)
            dx0 = st.extra["x0_offsets"]
        except (SolverError, RuntimeError):  # the first samples then give the start
            dx0 = None
        pred = hold.predictions(params, dx0)
        ev = self._evaluation(hold, pred)
        ev.x0_offsets = dx0
        return ev

    def _evaluation(self, data: TraceData, pred: Mapping[str, Mapping[str, FloatArray]]
                    ) -> Evaluation:
        """The held-out residuals of ``pred``, per experiment and pooled."""
        cells: list[dict[str, Any]] = []
        sse, n = 0.0, 0
        pairs: dict[str, tuple[list[FloatArray], list[FloatArray]]] = {
            c: ([], []) for c in TRACE_SIGNALS}
        for e in data.experiments:
            resid: dict[str, FloatArray] = {}
            meas: dict[str, FloatArray] = {}
            prd: dict[str, FloatArray] = {}
            for c in e.measured_signals():
                m, y = e.signal(c)[1:], pred[e.name][c][1:]
                r = y - m
                ok = np.isfinite(r)
                resid[c] = np.where(ok, r / data.sigma[c], np.nan)
                sse += float(np.nansum(resid[c] ** 2))
                n += int(ok.sum())
                pairs[c][0].append(y)
                pairs[c][1].append(m)
                meas[c], prd[c] = m, y
            v1, v2 = e.schedule.codes_at(e.t_s[1:])
            cells.append({"name": e.name, "t_s": e.t_s[1:], "resid": resid, "meas": meas,
                          "pred": prd, "valve1": v1, "valve2": v2,
                          "last_switch": float(e.schedule.t_s[-1])})
        rmse_ = {c: rmse(np.concatenate(y), np.concatenate(m)) if y else None
                 for c, (y, m) in pairs.items()}
        return Evaluation(rmse_, sse, n, cells)


class SteadyCase:
    """Rows of a steady-state table split into training and held-out rows.

    ``rest`` is how a row's rest state is predicted (:data:`pam_casadi.steady.REST_KINDS`):
    the torque balance, or the dynamics simulated until the state is read, with which
    the path-dependent candidates (friction, hysteresis) act on a table too.
    """

    kind: ClassVar[str] = "steady"

    def __init__(self, table: Columns, holdout_rows: Iterable[int], path: str = "<table>",
                 sigma: Mapping[str, float] | None = None,
                 fit_tol: float = REFERENCE_FIT_TOL, rest: str = "balance",
                 tolerances: tuple[float, float] = REST_TOLERANCES) -> None:
        self.rest = rest
        # on the torque balance the fits are cheap (one rootfinder per row) and keep the
        # tight stop; simulated rest states cost what trace fits do, and the caller passes
        # the ranking's stop and CVODES tolerances (``tolerances``: simulated rests only)
        self.path = path
        self.table = table
        self.tolerances = (float(tolerances[0]), float(tolerances[1]))
        self.fit_settings = FIT_SETTINGS.replace(tol=fit_tol)
        n = len(table["t_open_s"])
        self.hold_rows = np.array(sorted(holdout_rows), int)
        self.train_rows = np.setdiff1d(np.arange(n), self.hold_rows)
        if self.train_rows.size < 2 or self.hold_rows.size == 0:
            raise PamError(f"{path}: needs at least two training rows and one held-out row "
                           f"(table has {n} row(s))")
        self.sigma = dict(STEADY_SIGMA, **(sigma or {}))
        self.data = SteadyData(table, self.train_rows, self.sigma, rest=rest,
                               tolerances=self.tolerances)
        self.n_train = int(sum(np.isfinite(table[c][self.train_rows]).sum()
                               for c in STEADY_OUTPUTS))

    def signals(self) -> list[str]:
        return [c for c in STEADY_OUTPUTS if np.isfinite(self.table[c]).any()]

    def split(self) -> dict[str, Any]:
        return {"unit": "row", "train": [int(r) + 1 for r in self.train_rows],
                "holdout": [int(r) + 1 for r in self.hold_rows]}

    def fit_model(self, free: Sequence[str], start: ParameterSet, hysteresis: bool = False,
                  nuisance_start: ArrayLike | None = None, max_nfev: int = 40,
                  scales: Mapping[str, float] | None = None, thermal: bool = False,
                  line: bool = False) -> FitResult:
        data = replace(self.data, hysteresis=hysteresis) if self.rest == "simulated" \
            else self.data
        return fit([data], start, list(free),
                   self.fit_settings.replace(max_nfev=max_nfev), log_level=logging.DEBUG,
                   scales=scales)

    def evaluate(self, params: ParameterSet, hysteresis: bool = False,
                 start: Evaluation | None = None, thermal: bool = False, line: bool = False,
                 fit_result: FitResult | None = None) -> Evaluation:
        pred = predict_steady_table(self.table, params, rest=self.rest,
                                    hysteresis=hysteresis and self.rest == "simulated",
                                    tolerances=self.tolerances)
        rows = self.hold_rows
        cells: list[dict[str, Any]] = []
        sse, n = 0.0, 0
        rmse_: dict[str, float | None] = {}
        for c in STEADY_OUTPUTS:
            r = pred[c][rows] - self.table[c][rows]
            ok = np.isfinite(r)
            rmse_[c] = rmse(pred[c][rows], self.table[c][rows])
            sse += float(np.sum((r[ok] / self.sigma[c]) ** 2))
            n += int(ok.sum())
        for i in rows:
            cells.append({"name": f"row {i + 1}", "t_open_s": float(self.table["t_open_s"][i]),
                          "resid": {c: np.array([(pred[c][i] - self.table[c][i]) / self.sigma[c]])
                                    for c in STEADY_OUTPUTS},
                          "meas": {c: np.array([self.table[c][i]]) for c in STEADY_OUTPUTS},
                          "pred": {c: np.array([pred[c][i]]) for c in STEADY_OUTPUTS}})
        return Evaluation(rmse_, sse, n, cells)


class SeriesCase:
    """Isometric pressure series (:class:`~identification.series_data.SeriesData`) split
    into training and held-out series.

    On held-out series the model parameters and the rig valve's lost opening are those of
    the training fit; only each series' initial air temperature (thermal variant) is
    estimated, as a held-out experiment's initial state is.
    """

    kind: ClassVar[str] = "series"
    #: parameters a candidate's start leaves at the case's value: the rig's own reading at
    #: atmosphere is where a sensor offset starts
    keep_start: ClassVar[tuple[str, ...]] = ("p1_sensor_offset_pa", "p2_sensor_offset_pa")
    #: candidate parameters no reading of a series depends on, left at their start: the
    #: rig's one pressure sensor reads the clamped muscle, through muscle 1's offset
    unseen: ClassVar[tuple[str, ...]] = ("p2_sensor_offset_pa",)

    def __init__(self, data: Mapping[str, Any], series: Iterable[Series],
                 holdout: Sequence[str], path: str = "<series>", fit_tol: float = FIT_TOL
                 ) -> None:
        self.path = path
        self.data = data
        self.fit_settings = FIT_SETTINGS.replace(tol=fit_tol)
        self.all = SeriesData(data, list(series))
        names = self.all.names()
        unknown = [h for h in holdout if h not in names]
        if unknown:
            raise DataError(path, f"held-out series {unknown} not in the file")
        self.holdout = [n for n in names if n in holdout]
        self.train_names = [n for n in names if n not in holdout]
        if not self.train_names or not self.holdout:
            raise DataError(path, f"needs at least one training and one held-out series "
                            f"(train {self.train_names}, held out {self.holdout})")
        self.train = self.all.subset(self.train_names)
        self.hold = self.all.subset(self.holdout)
        self.n_train = self.train.n_measured()
        self.segments = self.all.segments()
        self.series = {s.label: s for s in self.all.series}

    def signals(self) -> list[str]:
        return [SERIES_SIGNAL]

    def split(self) -> dict[str, Any]:
        return {"unit": "series", "train": self.train_names, "holdout": self.holdout}

    @staticmethod
    def _nuisance_start(ds: SeriesData, given: ArrayLike | None) -> FloatArray | None:
        """The nuisance start for ``ds`` from a fit of another variant (``given``: the
        lost opening first, then any initial temperatures)."""
        n = len(ds.nuisance_names())
        if given is None or n == 0:
            return None
        given = np.asarray(given, float).ravel()
        if given.size == n:
            return given
        out = np.zeros(n)
        if ds.lost_opening_s is None and given.size:
            out[0] = given[0]
        return out

    #: the leave-one-out step's cut (:func:`.crossval.leave_one_out`): the identifiability
    #: check's 1e-3. With one series left out, the rest may lose a direction only it
    #: determined (the valve's conductance against the dead volume when it is the only
    #: other contraction of its muscle, against the lost opening when the only other
    #: pulse width): the linear step along it is unbounded, the refit it stands for is not
    LOO_RCOND: ClassVar[float] = 1e-3

    def fit_model(self, free: Sequence[str], start: ParameterSet, hysteresis: bool = False,
                  nuisance_start: ArrayLike | None = None, max_nfev: int = 40,
                  scales: Mapping[str, float] | None = None, thermal: bool = False,
                  line: bool = False) -> FitResult:
        ds = self.train.variant(thermal=thermal)
        res = fit([ds], start, list(free), self.fit_settings.replace(max_nfev=max_nfev),
                  log_level=logging.DEBUG,
                  nuisance_start=self._nuisance_start(ds, nuisance_start), scales=scales)
        res.extra["loo_rcond"] = self.LOO_RCOND
        return res

    @staticmethod
    def lost_opening_of(fit_result: FitResult | None) -> float:
        """The lost opening [s] a series fit found."""
        if fit_result is None:
            return 0.0
        v = fit_result.uncertainty["nuisance"].get("lost_opening", {}).get("value", 0.0)
        return float(LOST_RANGE_S * np.tanh(v))

    def evaluate(self, params: ParameterSet, hysteresis: bool = False,
                 start: Evaluation | None = None, thermal: bool = False, line: bool = False,
                 fit_result: FitResult | None = None) -> Evaluation:
        """Held-out residuals of ``params`` with the lost opening of ``fit_result``, each
        held-out series' initial air temperature fitted first (thermal variant)."""
        hold = self.hold.variant(thermal=thermal).with_lost_opening(
            self.lost_opening_of(fit_result))
        zn = None
        if hold.nuisance_names():
            try:
                st = fit([hold], params, [], self.fit_settings.replace(max_nfev=8),
                         log_level=logging.DEBUG)
                zn = [st.uncertainty["nuisance"][n]["value"] for n in hold.nuisance_names()]
            except (SolverError, RuntimeError):
                zn = None
        pred = hold.predictions(params, zn)
        cells: list[dict[str, Any]] = []
        sse, n = 0.0, 0
        ys: list[FloatArray] = []
        ms: list[FloatArray] = []
        for s in hold.series:
            m = self.data["pressure_kpa"][s.fit_rows]
            y = pred[s.label]
            r = (y - m) / SERIES_SIGMA_KPA
            ok = np.isfinite(r)
            sse += float(np.sum(r[ok] ** 2))
            n += int(ok.sum())
            ys.append(y)
            ms.append(m)
            cells.append({"name": s.label, "t_s": self.data["t_s"][s.fit_rows],
                          "resid": {SERIES_SIGNAL: r}, "meas": {SERIES_SIGNAL: m},
                          "pred": {SERIES_SIGNAL: y},
                          "segments": {SERIES_SIGNAL: self.segments[s.label]},
                          "rest_length_m": s.rest_length_m, "contraction": s.contraction,
                          "test": s.test})
        rmse_ = {SERIES_SIGNAL: rmse(np.concatenate(ys), np.concatenate(ms))}
        return Evaluation(rmse_, sse, n, cells)


#: where a series baseline starts (SI): the rig valve's conductance, supply, subsonic index
#: and tubing volume of the order the rig's pulse data give
SERIES_START = {"C_m3_per_s_pa": 6e-9, "p_supply_pa": 7.4e5, "subsonic_index_m": 1.2,
                "dead_volume_m3": 2.5e-5}


#: any of the three kinds of data a diagnosis works on
Case: TypeAlias = TraceCase | SteadyCase | SeriesCase


def series_start(nominal: ParameterSet) -> ParameterSet:
    """The start of a series diagnosis from a parameter set: the rig's pressure reading
    at atmosphere as the sensor offset (:data:`identification.pulses.
    RIG_SENSOR_OFFSET_KPA`), every effect off, :data:`SERIES_START`."""
    return rig_base(nominal).replace(**SERIES_START)


def default_series_holdout(series: Sequence[Series]) -> list[str]:
    """The held-out series: those of the second rest length (sorted) when the data hold
    several lengths; else the one series of the largest contraction and the last test
    (the training part keeps every other contraction and protocol: with one contraction
    the valve's conductance and the dead volume are one ratio, with one pulse width the
    conductance and the lost opening); empty when there is one series."""
    lengths = sorted({s.rest_length_m for s in series})
    if len(lengths) > 1:
        return [s.label for s in series if s.rest_length_m == lengths[1]]
    if len(series) < 2:
        return []
    last = max(series, key=lambda s: (s.contraction, s.test))
    return [last.label]


def default_trace_holdout(names: Sequence[str]) -> list[str]:
    """Every third experiment, starting with the second (a documented, fixed split)."""
    return list(names[1::3])


UNITS = {"theta_deg": "deg", "p1_kpa": "kPa", "pressure_kpa": "kPa", "p2_kpa": "kPa",
         "force1_n": "N",
         "force2_n": "N", "p1_final_kpa": "kPa", "p2_final_kpa": "kPa",
         "k2_final_percent": "%", "theta_final_deg": "deg"}
SIGMA = {**TRACE_SIGMA, **STEADY_SIGMA, SERIES_SIGNAL: SERIES_SIGMA_KPA}
