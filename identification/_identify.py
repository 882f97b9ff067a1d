"""``identify(model, experiments, free=...)``: the notebook-level identification call.

No files: the data come in as :class:`~pam_casadi.experiment.Experiment` objects and/or a
steady-state table (dict of columns), the result is an :class:`Identification` with
``to_json()`` and ``to_frame()``. ``pam identify`` (``pam_app.identify``) reads the files,
calls this and writes the outputs.
"""
from __future__ import annotations

import dataclasses
import functools
import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pam_casadi.errors import InputError, PamError
from pam_casadi.experiment import Experiment
from pam_casadi.model import ActuatorModel
from pam_casadi.params import ParameterSet
from pam_casadi.results import JsonResult, data_frame
from pam_casadi.steady import predict_steady_rows

from ._typing import Columns, IntArray
from .datasets import STEADY_SIGMA, TRACE_SIGMA, TRACE_SIGNALS, SteadyData, TraceData
from .fit import FitResult, FitSettings, fit
from .problem import resolve_free
from .report import bounds_hit, format_report, steady_scores, trace_scores

if TYPE_CHECKING:
    import pandas

_log = logging.getLogger(__name__)


@dataclass
class IdentifySettings:
    """What :func:`identify` fits and how (checked by :meth:`validate` on use).

    Attributes
    ----------
    fit : FitSettings
        Starts, evaluations, tolerance, single or multiple shooting.
    force_poly : {"correction", "full", "scale", "none"}
        How the force surface is freed (:func:`.problem.resolve_free`).
    sigma : dict
        Column or signal -> measurement standard deviation, overriding
        :data:`.datasets.STEADY_SIGMA` / :data:`.datasets.TRACE_SIGMA` (> 0).
    steady_weight, traces_weight : float
        Factors on the steady and trace residuals when both are fitted (> 0).
    decimate : int
        Fit every ``decimate``-th trace sample (>= 1).
    kfold : int or None
        Also K-fold cross-validate the traces by experiment (2 <= K <= experiments).
    """

    fit: FitSettings = field(default_factory=FitSettings)
    force_poly: str = "correction"
    sigma: dict[str, float] = field(default_factory=dict)
    steady_weight: float = 1.0
    traces_weight: float = 1.0
    decimate: int = 1
    kfold: int | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> IdentifySettings:
        """Raise ``ValueError`` naming the first setting out of its range."""
        self.fit.validate()
        known = set(STEADY_SIGMA) | set(TRACE_SIGMA)
        bad = [k for k, v in self.sigma.items() if k not in known or not v > 0]
        checks = [("force_poly", self.force_poly in ("correction", "full", "scale", "none")),
                  ("sigma", not bad), ("steady_weight", self.steady_weight > 0),
                  ("traces_weight", self.traces_weight > 0), ("decimate", self.decimate >= 1),
                  ("kfold", self.kfold is None or self.kfold >= 2)]
        for name, ok in checks:
            if not ok:
                raise InputError(f"IdentifySettings.{name} = {getattr(self, name)!r} is out "
                                 "of range (see the IdentifySettings docstring)")
        return self


@dataclass
class Identification(JsonResult):
    """Result of :func:`identify`.

    Attributes
    ----------
    params : ParameterSet
        The fitted set.
    fit : FitResult
    settings : IdentifySettings
    scores : dict
        ``steady`` and/or ``traces``: train and held-out RMSE per column.
    train_rows, holdout_rows : numpy.ndarray
        0-based steady-table rows fitted and held out.
    holdout_experiments : list of str
    datasets : list
        The fitted :class:`SteadyData` / :class:`TraceData`.
    held : TraceData or None
        The held-out experiments.
    steady_prediction : dict or None
        The fitted model's steady table (all rows).
    """

    params: ParameterSet
    fit: FitResult
    settings: IdentifySettings
    scores: dict[str, Any]
    train_rows: IntArray
    holdout_rows: IntArray
    holdout_experiments: list[str]
    datasets: list[SteadyData | TraceData]
    held: TraceData | None = None
    steady_prediction: Columns | None = None

    @property
    def free(self) -> list[str]:
        """The fitted parameters' names."""
        return self.fit.free

    def to_dict(self) -> dict[str, Any]:
        """The identification record (JSON types; ``pam identify`` stores it in the
        parameter file under ``identification``, with the data files added)."""
        s = self.settings
        return {"free": self.fit.free, "force_poly": s.force_poly, "method": s.fit.method,
                "data": {"steady_train_rows": [int(r) + 1 for r in self.train_rows],
                         "steady_holdout_rows": [int(r) + 1 for r in self.holdout_rows],
                         "trace_holdout_experiments": list(self.holdout_experiments),
                         "sigma": dict(self.datasets[0].sigma),
                         "weights": {"steady": s.steady_weight, "traces": s.traces_weight}},
                "fit": self.fit.to_dict(), "uncertainty": self.fit.uncertainty,
                "on_bound": [{"parameter": n, "side": side, "bound": bd}
                             for n, side, bd in bounds_hit(self.fit)],
                "scores": self.scores}

    def to_frame(self) -> pandas.DataFrame:
        """The fitted parameters, one row each (needs pandas, the ``pandas`` extra).

        Returns
        -------
        pandas.DataFrame
            Columns ``parameter, value, std_error, ci95_low, ci95_high, determined`` in the
            parameters' units (SI); the interval is empty (None) where the parameter is not
            determined by the data.
        """
        cols: dict[str, list[Any]] = {k: [] for k in ("parameter", "value", "std_error",
                                                      "ci95_low", "ci95_high", "determined")}
        for name, u in self.fit.uncertainty["parameters"].items():
            ci = u["ci95"] or (None, None)
            for k, v in zip(cols, (name, u["value"], u["std_error"], ci[0], ci[1],
                                   u["determined"])):
                cols[k].append(v)
        return data_frame(cols)

    def holdout_rmse(self, kind: str = "traces") -> dict[str, float | None] | None:
        """Held-out RMSE per signal (``traces``: pooled over the held-out experiments) or
        per column (``steady``); None where nothing was held out."""
        sc = self.scores.get(kind, {}).get("holdout")
        if not sc:
            return None
        return sc["pooled"] if kind == "traces" else sc["model"]

    def report(self, title: str = "pam identify") -> str:
        """Markdown text of the fit and its validation."""
        return format_report(self.fit, self.scores, title)


def _steady_part(steady: Columns, holdout_rows: Iterable[int], settings: IdentifySettings
                 ) -> tuple[SteadyData, IntArray, IntArray]:
    """The fitted rows of the steady table, and the rows fitted and held out (0-based)."""
    n_rows = len(steady["t_open_s"])
    hold = np.array(sorted(set(int(r) for r in holdout_rows)), int)
    train = np.setdiff1d(np.arange(n_rows), hold)
    if train.size == 0:
        raise PamError("every steady row is held out; nothing left to fit")
    sigma = {**STEADY_SIGMA, **{k: v for k, v in settings.sigma.items() if k in STEADY_SIGMA}}
    return SteadyData(steady, train, sigma, settings.steady_weight), train, hold


def _trace_part(model: ActuatorModel, experiments: Sequence[Experiment],
                holdout: Sequence[str], settings: IdentifySettings
                ) -> tuple[TraceData, TraceData, TraceData | None]:
    """Every experiment, those fitted and those held out (None if none) as trace sets."""
    names = [e.name for e in experiments]
    unknown = [h for h in holdout if h not in names]
    if unknown:
        raise PamError(f"held-out experiment(s) {unknown} are not among {names}")
    sigma = {**TRACE_SIGMA, **{k: v for k, v in settings.sigma.items() if k in TRACE_SIGMA}}
    td_all = TraceData.from_experiments(experiments, settings.decimate, sigma=sigma,
                                        weight=settings.traces_weight,
                                        hysteresis=model.hysteresis)
    train = [n for n in names if n not in holdout]
    if not train:
        raise PamError("every experiment is held out; nothing left to fit")
    return td_all, td_all.subset(train), (td_all.subset(holdout) if holdout else None)


def _kfold(td: TraceData, nominal: ParameterSet, free: Sequence[str], k: int,
           settings: FitSettings, log_level: int) -> dict[str, Any]:
    """K-fold cross-validation of trace data by experiment: held-out RMSE per fold."""
    names = td.names()
    if k < 2 or k > len(names):
        raise PamError(f"--kfold {k}: needs 2 <= K <= number of experiments ({len(names)})")
    out = []
    for i, fold in enumerate(names[j::k] for j in range(k)):
        _log.log(log_level, f"  fold {i + 1}/{k}: holding out {', '.join(fold)}")
        train = td.subset([n for n in names if n not in fold])
        res = fit([train], nominal, free, settings.replace(n_starts=1, method="single"),
                  log_level=logging.DEBUG)
        out.append({"holdout": fold,
                    "rmse": trace_scores(td.subset(fold), res.params)[0]["pooled"]})
    mean = {c: float(np.mean([f["rmse"][c] for f in out if f["rmse"][c] is not None]))
            if any(f["rmse"][c] is not None for f in out) else None for c in TRACE_SIGNALS}
    return {"folds": out, "mean_holdout_rmse": mean}


def _score(result: FitResult, steady: Columns | None, train_rows: IntArray,
           hold_rows: IntArray, reference: Columns | None, traces: TraceData | None,
           held: TraceData | None, kfold_of: Callable[[], dict[str, Any]] | None
           ) -> tuple[dict[str, Any], Columns | None]:
    """Train and held-out RMSE of the steady rows and traces, and the steady prediction."""
    scores: dict[str, Any] = {}
    pred: Columns | None = None
    ho_sc: dict[str, Any] | None
    if steady is not None:
        both = predict_steady_rows(steady, result.params)
        tr_sc, pred = steady_scores(steady, result.params, train_rows, reference, both)
        ho_sc, _ = steady_scores(steady, result.params, hold_rows, reference, both)
        scores["steady"] = {"train": tr_sc, "holdout": ho_sc}
    if traces is not None:
        tr_sc, _ = trace_scores(traces, result.params, result.extra.get("x0_offsets"))
        ho_sc = trace_scores(held, result.params)[0] if held is not None else None
        scores["traces"] = {"train": tr_sc, "holdout": ho_sc, "holdout_experiments": []}
        if kfold_of is not None:
            scores["traces"]["kfold"] = kfold_of()
    return scores, pred


def identify(model: ActuatorModel, experiments: Iterable[Experiment] = (),
             free: Sequence[str] | None = None, settings: IdentifySettings | None = None, *,
             steady: Columns | None = None, holdout: Iterable[str] = (),
             holdout_rows: Iterable[int] = (), reference: Columns | None = None,
             log_level: int = logging.INFO) -> Identification:
    """Fit ``free`` parameters of ``model`` to experiments and/or a steady table, and
    score the fit on the parts held out.

    Parameters
    ----------
    model : pam_casadi.model.ActuatorModel
        Its parameters are the start and every fixed value; ``model.hysteresis`` selects
        the model variant the traces are simulated with.
    experiments : list of Experiment
        Trace data (signals named as :data:`pam_casadi.measurement.SIGNALS`).
    free : list of str, optional
        Parameter names (default :data:`.problem.DEFAULT_FREE`, the force surface as
        ``settings.force_poly`` says).
    settings : IdentifySettings, optional
    steady : dict, optional
        Steady-state table (columns of :data:`pam_casadi.data.STEADY_COLUMNS`).
    holdout : list of str
        Experiments held out (never fitted, scored).
    holdout_rows : list of int
        0-based steady rows held out.
    reference : dict, optional
        Another model's steady table aligned with ``steady`` (scored on the same rows).
    log_level : int
        Level of the log records of the fit and its cross-validation
        (:data:`logging.DEBUG` inside a larger job).

    Returns
    -------
    Identification

    Notes
    -----
    Over 60 lines only by this docstring; the steps are the functions above.
    """
    settings = (settings or IdentifySettings()).validate()
    experiments = list(experiments)
    if steady is None and not experiments:
        raise PamError("nothing to fit: give experiments and/or a steady table")
    if settings.fit.method == "multiple" and not experiments:
        raise PamError("multiple shooting needs trace experiments (steady rows are single "
                       "intervals)")
    free_names = resolve_free(free, settings.force_poly)
    datasets: list[SteadyData | TraceData] = []
    train_rows, hold_rows = np.zeros(0, int), np.zeros(0, int)
    if steady is not None:
        sd, train_rows, hold_rows = _steady_part(steady, holdout_rows, settings)
        datasets.append(sd)
    traces = held = td_all = None
    if experiments:
        td_all, traces, held = _trace_part(model, experiments, list(holdout), settings)
        datasets.append(traces)
    what = ([f"{len(train_rows)} steady rows"] if steady is not None else []) + \
        ([f"{len(traces.experiments)} trace experiments"] if traces else [])
    _log.log(log_level, f"Fitting {len(free_names)} parameters ({', '.join(free_names)}) to "
             + " and ".join(what) + f", {settings.fit.n_starts} start(s) ...")
    result = fit(datasets, model.params, free_names, settings.fit, log_level=log_level)
    kfold_of = None
    if settings.kfold and td_all is not None:
        kfold_of = functools.partial(_kfold, td_all, model.params, free_names, settings.kfold,
                                     settings.fit, log_level)
    scores, pred = _score(result, steady, train_rows, hold_rows, reference, traces, held,
                          kfold_of)
    if "traces" in scores:
        scores["traces"]["holdout_experiments"] = list(holdout)
    return Identification(result.params, result, dataclasses.replace(settings), scores,
                          train_rows, hold_rows, list(holdout), datasets, held, pred)
