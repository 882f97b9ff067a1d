"""``identify(model, experiments, free=...)``: the notebook-level identification call.

No files: the data come in as :class:`~pam_casadi.experiment.Experiment` objects and/or a
steady-state table (dict of columns), the result is an :class:`Identification` with
``to_json()`` and ``to_frame()``. ``pam identify`` (``pam_app.identify``) reads the files,
calls this and writes the outputs.
"""
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from pam_casadi.errors import InputError, PamError
from pam_casadi.steady import predict_steady_rows

from .datasets import STEADY_SIGMA, TRACE_SIGMA, TRACE_SIGNALS, SteadyData, TraceData
from .fit import FitSettings, fit
from .problem import resolve_free
from .report import bounds_hit, format_report, steady_scores, trace_scores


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
    sigma: dict = field(default_factory=dict)
    steady_weight: float = 1.0
    traces_weight: float = 1.0
    decimate: int = 1
    kfold: int = None

    def validate(self):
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
class Identification:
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

    params: object
    fit: object
    settings: IdentifySettings
    scores: dict
    train_rows: np.ndarray
    holdout_rows: np.ndarray
    holdout_experiments: list
    datasets: list
    held: object = None
    steady_prediction: dict = None

    @property
    def free(self):
        return self.fit.free

    def to_json(self):
        """The identification record (JSON types; ``pam identify`` stores it in the
        parameter file under ``identification``, with the data files added)."""
        s = self.settings
        return {"free": self.fit.free, "force_poly": s.force_poly, "method": s.fit.method,
                "data": {"steady_train_rows": [int(r) + 1 for r in self.train_rows],
                         "steady_holdout_rows": [int(r) + 1 for r in self.holdout_rows],
                         "trace_holdout_experiments": list(self.holdout_experiments),
                         "sigma": dict(self.datasets[0].sigma),
                         "weights": {"steady": s.steady_weight, "traces": s.traces_weight}},
                "fit": self.fit.summary(), "uncertainty": self.fit.uncertainty,
                "on_bound": [{"parameter": n, "side": side, "bound": bd}
                             for n, side, bd in bounds_hit(self.fit)],
                "scores": self.scores}

    def to_frame(self):
        """The fitted parameters as columns (a dict of lists, e.g. for ``pandas.DataFrame``):
        ``parameter, value, std_error, ci95_low, ci95_high, determined``."""
        cols = {k: [] for k in ("parameter", "value", "std_error", "ci95_low", "ci95_high",
                                "determined")}
        for name, u in self.fit.uncertainty["parameters"].items():
            ci = u["ci95"] or (None, None)
            for k, v in zip(cols, (name, u["value"], u["std_error"], ci[0], ci[1],
                                   u["determined"])):
                cols[k].append(v)
        return cols

    def holdout_rmse(self, kind="traces"):
        """Held-out RMSE per signal (``traces``: pooled over the held-out experiments) or
        per column (``steady``); None where nothing was held out."""
        sc = self.scores.get(kind, {}).get("holdout")
        if not sc:
            return None
        return sc["pooled"] if kind == "traces" else sc["model"]

    def report(self, title="pam identify"):
        """Markdown text of the fit and its validation."""
        return format_report(self.fit, self.scores, title)


def _steady_part(steady, holdout_rows, settings):
    n_rows = len(steady["t_open_s"])
    hold = np.array(sorted(set(int(r) for r in holdout_rows)), int)
    train = np.setdiff1d(np.arange(n_rows), hold)
    if train.size == 0:
        raise PamError("every steady row is held out; nothing left to fit")
    sigma = {**STEADY_SIGMA, **{k: v for k, v in settings.sigma.items() if k in STEADY_SIGMA}}
    return SteadyData(steady, train, sigma, settings.steady_weight), train, hold


def _trace_part(model, experiments, holdout, settings):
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


def _kfold(td, nominal, free, k, settings, progress):
    """K-fold cross-validation of trace data by experiment: held-out RMSE per fold."""
    names = td.names()
    if k < 2 or k > len(names):
        raise PamError(f"--kfold {k}: needs 2 <= K <= number of experiments ({len(names)})")
    out = []
    for i, fold in enumerate(names[j::k] for j in range(k)):
        if progress:
            progress(f"  fold {i + 1}/{k}: holding out {', '.join(fold)}")
        train = td.subset([n for n in names if n not in fold])
        res = fit([train], nominal, free, settings.replace(n_starts=1, method="single"),
                  progress=None)
        out.append({"holdout": fold,
                    "rmse": trace_scores(td.subset(fold), res.params)[0]["pooled"]})
    mean = {c: float(np.mean([f["rmse"][c] for f in out if f["rmse"][c] is not None]))
            if any(f["rmse"][c] is not None for f in out) else None for c in TRACE_SIGNALS}
    return {"folds": out, "mean_holdout_rmse": mean}


def _score(result, steady, train_rows, hold_rows, reference, traces, held, kfold_of):
    scores, pred = {}, None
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


def identify(model, experiments=(), free=None, settings=None, *, steady=None,
             holdout=(), holdout_rows=(), reference=None, progress=print):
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
    progress : callable or None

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
    datasets, train_rows, hold_rows = [], np.zeros(0, int), np.zeros(0, int)
    if steady is not None:
        sd, train_rows, hold_rows = _steady_part(steady, holdout_rows, settings)
        datasets.append(sd)
    traces = held = td_all = None
    if experiments:
        td_all, traces, held = _trace_part(model, experiments, list(holdout), settings)
        datasets.append(traces)
    if progress:
        what = ([f"{len(train_rows)} steady rows"] if steady is not None else []) + \
            ([f"{len(traces.experiments)} trace experiments"] if traces else [])
        progress(f"Fitting {len(free_names)} parameters ({', '.join(free_names)}) to "
                 + " and ".join(what) + f", {settings.fit.n_starts} start(s) ...")
    result = fit(datasets, model.params, free_names, settings.fit, progress=progress)
    kfold_of = None
    if settings.kfold and td_all is not None:
        kfold_of = lambda: _kfold(td_all, model.params, free_names, settings.kfold,  # noqa: E731
                                  settings.fit, progress)
    scores, pred = _score(result, steady, train_rows, hold_rows, reference, traces, held,
                          kfold_of)
    if "traces" in scores:
        scores["traces"]["holdout_experiments"] = list(holdout)
    return Identification(result.params, result, dataclasses.replace(settings), scores,
                          train_rows, hold_rows, list(holdout), datasets, held, pred)
