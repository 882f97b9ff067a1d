"""``diagnose(model, experiments)``: baseline, where, which, how far, without files.

1. *baseline*: the nominal model refitted (:data:`.cases.BASELINE_FREE`) on the training
   part; whole experiments (traces) or rows (steady tables) are held out.
2. *where*: :mod:`.localize`.
3. *which*: :mod:`.rank` (refit per candidate in parallel, forward selection) and
   :mod:`.sindy` (sparse regression of the residual rates).
4. *how far*: held-out RMSE before and after the selected effects, their parameters with
   95 % intervals.

``pam diagnose`` (``pam_app.diagnose``) reads the file, calls :func:`diagnose` and writes
the JSON, report and plots of the :class:`DiagnosisReport`.
"""
from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from pam_casadi.errors import PamError
from pam_casadi.experiment import Experiment
from pam_casadi.model import ActuatorModel
from pam_casadi.params import ParameterSet
from pam_casadi.results import JsonResult, jsonable
from pam_casadi.steady import REST_KINDS, REST_TOLERANCES, SETTLE_S

from .._typing import Columns
from ..datasets import keep_residual_graphs
from ..heat_exchange import Series
from . import localize, noise_floor, report, sindy, subsystem
from .candidates import CANDIDATES, applicable, parse_candidates
from .cases import (
    BASELINE_FREE,
    FIT_TOL,
    REFERENCE_FIT_TOL,
    REFERENCE_TOLERANCES,
    REST_RANKING_TOLERANCES,
    TOLERANCES,
    Case,
    Evaluation,
    SeriesCase,
    SteadyCase,
    TraceCase,
    default_series_holdout,
    default_trace_holdout,
    series_start,
)
from .crossval import whiteness
from .rank import Model, effect_parameters, forward_selection, held_out_cells
from .relaxation import relaxation_summary

CRITERIA = {"significant": "decided on whole units (experiments, rows of a steady table, "
            "series), on the whole or on the part of a signal the candidate helps most (a "
            "series' plateau levels or the shape within its plateaus). On the whole: the "
            "cross-validated RMS (training units left out one at a time, held-out ones as "
            "evaluated) falls, with the unit-level bootstrap 95 % interval of the ratio above "
            "1; by at least 10 % on the signal it helps most, and the held-out units' "
            "weighted RMS by 10 % too. On a part: the same interval, cut and held-out cut "
            "in that part, the held-out RMS over everything not grown, and no other part "
            "worse beyond its own interval. Either way: the pooled log ratio beyond the "
            "half-width of the bootstrap 95 % interval of the improvement already explained "
            "by the effects selected before it; no parameter on a bound of its range; fit "
            "converged. Of two nested candidates (one's free parameters a subset of the "
            "other's) the smaller is selected unless the larger cuts the cross-validated RMS "
            "by a further 10 %; a candidate whose fit made the cross-validated RMS worse and "
            "cut no cell's by 5 % is not refitted in the next round",
            "improvement": "baseline held-out weighted RMS / candidate's (relative to the "
            "model it extends)",
            "unexplained": "a signal's held-out RMSE at least 1.2 times the noise floor "
            "estimated from the data (high-frequency content of traces; the assumed reading "
            "resolution of a steady table; the pressure channel's count for a series)"}

_log = logging.getLogger(__name__)


@dataclass
class DiagnosisSettings:
    """What :func:`diagnose` tries and how (checked by :meth:`validate` on use).

    Attributes
    ----------
    effects : list of str or None
        Candidate effects (:data:`.candidates.CANDIDATES`); None: all.
    free : list of str or None
        The baseline's free parameters; None: :data:`.cases.BASELINE_FREE` of the data kind.
    jobs : int or None
        Worker processes of the candidate fits (>= 1; None: the cores).
    max_effects : int
        Most effects forward selection adds (>= 1).
    decimate : int
        Fit every ``decimate``-th trace sample (>= 1).
    tolerances : (float, float)
        CVODES (reltol, abstol) of the trace fits (:data:`.cases.TOLERANCES`).
    rest_tolerances : (float, float)
        CVODES (reltol, abstol) of a table's simulated rest states
        (:data:`.cases.REST_RANKING_TOLERANCES`).
    fit_tol : float
        Stopping tolerance of the trust region of the trace fits and of a table's fits on
        simulated rest states (:data:`.cases.FIT_TOL`; on the torque balance a table's
        fits are cheap and keep :data:`.cases.REFERENCE_FIT_TOL`).
    blas_threads : int or None
        BLAS threads while diagnosing (one: the Jacobians are thin, see :func:`diagnose`);
        None leaves them as they are.
    table_rest : str
        How a steady table's rest states are predicted
        (:data:`pam_casadi.steady.REST_KINDS`): ``"simulated"`` (the default), each row's
        experiment simulated until its rest state is read, so that the path-dependent
        candidates (:data:`.candidates.PATH_DEPENDENT`) are tested on the table too; or
        ``"balance"``, the frictionless torque balance (about five times faster on
        Table 3; friction and hysteresis cannot act, and other effects may absorb theirs).
    """

    effects: list[str] | None = None
    free: list[str] | None = None
    jobs: int | None = None
    max_effects: int = 3
    decimate: int = 10
    tolerances: tuple[float, float] = TOLERANCES
    rest_tolerances: tuple[float, float] = REST_RANKING_TOLERANCES
    fit_tol: float = FIT_TOL
    blas_threads: int | None = 1
    table_rest: str = "simulated"

    @classmethod
    def reference(cls, **changes: Any) -> DiagnosisSettings:
        """Tighter settings (CVODES tolerances and the fits' stop) with the default BLAS
        threads: what ``benchmarks/bench_diagnosis.py`` compares the defaults with."""
        return cls(tolerances=REFERENCE_TOLERANCES, rest_tolerances=REST_TOLERANCES,
                   fit_tol=REFERENCE_FIT_TOL, blas_threads=None, **changes)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> DiagnosisSettings:
        """Raise ``ValueError`` naming the first setting out of its range; unknown effect
        names raise :class:`~pam_casadi.errors.PamError`."""
        checks = [("jobs", self.jobs is None or self.jobs >= 1),
                  ("max_effects", self.max_effects >= 1), ("decimate", self.decimate >= 1),
                  ("tolerances", len(self.tolerances) == 2 and min(self.tolerances) > 0),
                  ("rest_tolerances", len(self.rest_tolerances) == 2
                   and min(self.rest_tolerances) > 0),
                  ("fit_tol", self.fit_tol > 0),
                  ("blas_threads", self.blas_threads is None or self.blas_threads >= 1),
                  ("table_rest", self.table_rest in REST_KINDS)]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"DiagnosisSettings.{name} = {getattr(self, name)!r} is out "
                                 "of range (see the DiagnosisSettings docstring)")
        if self.effects is not None:
            parse_candidates(",".join(self.effects))
        return self


@dataclass
class DiagnosisReport(JsonResult):
    """Result of :func:`diagnose`.

    Attributes
    ----------
    result : dict
        Every finding in JSON types (what ``pam diagnose --json`` writes).
    baseline, final : rank.Model
        The refitted nominal model and the model with the selected effects.
    kind : {"traces", "steady"}
    """

    result: dict[str, Any]
    baseline: Model = field(repr=False)
    final: Model = field(repr=False)
    kind: str = "traces"

    @property
    def verdict(self) -> str:
        """The first effect selected, or ``"none"``."""
        return self.result["verdict"]

    @property
    def selected(self) -> list[str]:
        """The selected effects, in order."""
        return list(self.result["selected"])

    def to_dict(self) -> dict[str, Any]:
        """Every finding in JSON types."""
        return self.result

    def markdown(self) -> str:
        """The report text (:func:`.report.markdown`)."""
        return report.markdown(self.result)

    def write_plots(self, folder: Path) -> None:
        """``localization.png``, ``ranking.png``, ``responses.png`` into ``folder``."""
        sel = self.result["selected"]
        report.localization_plot(self.result, folder / "localization.png")
        report.ranking_plot(self.result, folder / "ranking.png")
        report.response_plot(self.baseline.eval, self.final.eval if sel else None,
                             "with " + ", ".join(sel), folder / "responses.png", self.kind)


def _case(experiments: Sequence[Experiment] | None, steady: Columns | None,
          holdout: Iterable[Any] | None, source: str, settings: DiagnosisSettings,
          series: tuple[Mapping[str, Any], Sequence[Series]] | None = None
          ) -> tuple[Case, list[str]]:
    """The training / held-out split of the data, and the scope notes it implies."""
    if sum(x is not None for x in (experiments, steady, series)) != 1:
        raise PamError("give one of experiments, a steady table or pressure series")
    if series is not None:
        data, prepared = series
        hold = default_series_holdout(prepared) if holdout is None else list(holdout)
        note = ("isometric pressure series: a clamped muscle filled by inlet pulses, read by "
                "an inlet-side sensor (readings within the sensor's blind time after each "
                "command are left out); each plateau starts from the reading before its "
                "pulse")
        if (data.get("exhaust_ms", np.zeros(1)) > 0).any():
            note += ("; the exhaust phase (outlet openings) is not simulated, each series "
                     "is fitted up to its first outlet opening: the exhaust phase enters "
                     "through the sign of the pressure change while the valves are closed")
        return SeriesCase(data, prepared, hold, source, fit_tol=settings.fit_tol), [note]
    if experiments is not None:
        names = [e.name for e in experiments]
        hold = default_trace_holdout(names) if holdout is None else list(holdout)
        return TraceCase(experiments, hold, source, settings.decimate,
                         tolerances=settings.tolerances, fit_tol=settings.fit_tol), []
    assert steady is not None  # exactly one of the three is given (checked above)
    n_rows = len(steady["t_open_s"])
    rows = list(range(1, n_rows, 2)) if holdout is None else list(holdout)
    note = ("steady-state table: only settled final values, so only effects that change "
            "where the arm comes to rest can be told apart; rest states "
            + ("simulated: each row's experiment held for "
               f"{SETTLE_S:g} s after its valve closes (friction and hysteresis act as the "
               "arm settles)" if settings.table_rest == "simulated"
               else "from the frictionless torque balance"))
    if settings.table_rest == "simulated":
        return SteadyCase(steady, rows, source, fit_tol=settings.fit_tol, rest="simulated",
                          tolerances=settings.rest_tolerances), [note]
    return SteadyCase(steady, rows, source, rest=settings.table_rest), [note]


def _scope(case: Case, settings: DiagnosisSettings, notes: list[str]
           ) -> tuple[list[str], list[str], dict[str, str], list[str]]:
    """Candidates the data can test, those they cannot, and the baseline's free set."""
    signals = case.signals()
    if not any(s.startswith("p") for s in signals):
        notes.append("no pressure is measured: the diagnosis uses "
                     + ", ".join(signals) + " only, and cannot test sensor offsets")
    names = list(CANDIDATES) if settings.effects is None else list(settings.effects)
    cands, skipped = applicable(names, case.kind, signals,
                                getattr(case, "rest", "balance"))
    if not cands:
        raise PamError("no candidate effect can be tested on these data: "
                       + "; ".join(f"{k}: {v}" for k, v in skipped.items()))
    base_free = list(settings.free) if settings.free else list(BASELINE_FREE[case.kind])
    clash = [n for c in cands for n in CANDIDATES[c].free if n in base_free]
    if clash:
        raise PamError(f"--free frees effect parameter(s) {sorted(set(clash))}: the baseline "
                       "must leave every candidate's parameters off")
    return signals, cands, skipped, base_free


class _Clock:
    """Elapsed time of a diagnosis, the time of each stage, and log records that say
    both (``[  12.3 s] stage: ...``)."""

    def __init__(self, log_level: int) -> None:
        self.t0 = self.t_last = time.perf_counter()
        self.log_level = log_level
        self.stages: dict[str, float] = {}

    def elapsed(self) -> float:
        """Seconds since the diagnosis started."""
        return time.perf_counter() - self.t0

    def echo(self, text: str) -> None:
        """Log ``text`` with the elapsed time."""
        _log.log(self.log_level, f"  [{self.elapsed():6.1f} s] {text}")

    def stage(self, name: str) -> float:
        """Close the stage running since the last call under ``name``; its seconds."""
        now = time.perf_counter()
        self.stages[name] = self.stages.get(name, 0.0) + now - self.t_last
        self.t_last = now
        return self.stages[name]


def _baseline(case: Case, nominal: ParameterSet, base_free: list[str], clock: _Clock
              ) -> tuple[Model, float]:
    """The nominal model refitted on the training part and evaluated on the held-out part,
    and the seconds it took."""
    clock.echo(f"baseline: fitting {', '.join(base_free)} on {len(case.split()['train'])} "
               "training unit(s) ...")
    res = case.fit_model(base_free, nominal, max_nfev=80)
    t_fit = clock.stage("baseline_fit")
    clock.echo(f"baseline: fitted ({res.nfev} evaluations, {t_fit:.1f} s); held-out "
               "initial states ...")
    ev = case.evaluate(res.params, fit_result=res)
    n_nuis = len(res.extra["columns"]) - len(base_free)
    baseline = Model([], base_free, res, ev, case.n_train, n_nuis)
    t_ev = clock.stage("baseline_holdout")
    clock.echo(f"baseline: held-out weighted RMS {ev.rms:.3g} ({t_ev:.1f} s)")
    return baseline, t_fit + t_ev


def _trends(evaluation: Evaluation, model_name: str) -> list[dict[str, Any]]:
    """The held-out error trends of a steady table over the opening time."""
    out = []
    for s in ("p1_final_kpa", "theta_final_deg"):
        tr = localize.error_trend_with_opening_time(evaluation, s)
        if tr:
            out.append({"model": model_name, **tr})
    return out


def _where(case: Case, baseline: Model) -> dict[str, Any]:
    """Localisation of the baseline's held-out error (shares, regions, oscillation)."""
    trend: list[dict[str, Any]]
    osc: dict[str, Any] | None
    if case.kind == "traces":
        loc, regions = localize.localize_traces(baseline.eval, baseline.params)
        osc, trend = localize.oscillation_summary(baseline.eval), []
    elif case.kind == "series":
        loc, regions = localize.localize_series(baseline.eval)
        osc, trend = None, []
    else:
        loc, regions = localize.localize_steady(baseline.eval)
        osc, trend = None, _trends(baseline.eval, "baseline")
    where = localize.describe(loc, regions, osc, trend[0] if trend else None)
    return {"localization": loc, "regions": regions, "oscillation": osc, "where": where,
            "trend": trend}


def _sparse(case: Case, baseline: Model, sel: Mapping[str, Any]) -> dict[str, Any] | None:
    """Sparse regression of the residual rates before (and after) the selected effects."""
    if not isinstance(case, TraceCase):
        return None
    final = sel["final"]
    sparse: dict[str, Any] = {
        "baseline": sindy.sparse_regression(case.experiments, baseline.params)}
    if sel["selected"] and not (final.hysteresis or final.thermal or final.line):
        after = sindy.sparse_regression(case.experiments, final.params)
        sparse["after_selected"] = after
        sparse["unexplained"] = sindy.flag_unexplained(after)
    elif sel["selected"]:
        sparse["unexplained"] = []
        sparse["note"] = ("not repeated after the selection: the hysteresis, thermal or line "
                          "states are not measured")
    else:
        sparse["unexplained"] = sindy.flag_unexplained(sparse["baseline"])
    return sparse


def _caveat(sparse: Mapping[str, Any] | None, selected: Sequence[str]) -> str | None:
    """The verdict's caveat when the sparse regression still explains structure."""
    if not (sparse and sparse.get("unexplained")):
        return None
    return ("the sparse regression still explains "
            + "; ".join(f"{u['target']} (R^2 {u['r2']:.2f}: {', '.join(u['terms'])})"
                        for u in sparse["unexplained"])
            + (" after the selected effects" if selected else "")
            + ": structure the candidates do not cover, so the verdict may stand in "
            "for an effect outside the library")


def _strongest_term(sparse: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The sparse regression's largest term (by R^2 of its target) of the final model."""
    if not sparse:
        return None
    reg = sparse.get("after_selected") or sparse.get("baseline")
    if not reg:
        return None
    targets = [(v["r2"], k, v["terms"]) for k, v in reg["targets"].items() if v["terms"]]
    if not targets:
        return None
    r2, target, terms = max(targets, key=lambda t: t[0])
    big = max(terms, key=lambda t: abs(t["coefficient"]))
    return {"target": target, "r2": float(r2), "feature": big["feature"], "hint": big["hint"]}


def _unexplained(case: Case, baseline: Model, sel: Mapping[str, Any], signals: list[str],
                 sparse: Mapping[str, Any] | None) -> dict[str, Any]:
    """How much of the final model's held-out error lies above the data's noise floor
    (:mod:`.noise_floor`), where, the residuals' whiteness, the strongest unexplained
    sparse-regression term."""
    final = sel["final"] if sel["selected"] else baseline
    layers: dict[str, list[tuple[str, float | None]]]
    if isinstance(case, TraceCase):
        noise = noise_floor.trace_floor(case.experiments, signals)
        repeat = noise_floor.trace_replicate_floor(case.experiments, signals)
        layers = {s: [(noise_floor.TRACE_NOISE_LAYER, noise[s]),
                      (noise_floor.TRACE_REPEAT_LAYER, repeat[s])] for s in signals}
        loc = localize.localize_traces(final.eval, final.params)[0]
    elif isinstance(case, SeriesCase):
        one = noise_floor.series_floor_layers(case.data, list(case.series.values()))
        layers = {s: one for s in signals}
        loc = localize.localize_series(final.eval)[0]
    else:
        reading = noise_floor.steady_floor(signals)
        repeat = noise_floor.steady_replicate_floor(case.table, signals)
        layers = {s: [(noise_floor.STEADY_READING_LAYER, reading.get(s)),
                      (noise_floor.STEADY_REPEAT_LAYER, repeat[s])] for s in signals}
        loc = localize.localize_steady(final.eval)[0]
    tops = {s: noise_floor.floor_layers(1.0, ly) for s, ly in layers.items()}
    floor: dict[str, float | None] = {s: t["floor"] for s, t in tops.items()}
    sources = sorted({str(t["source"]) for t in tops.values() if t["source"]})
    source = "; ".join(sources) if sources else "nothing the data measure"
    out = noise_floor.assess(final.eval.rmse, floor, loc, source)
    out["layers"] = {s: noise_floor.floor_layers(r, layers[s])
                     for s, r in final.eval.rmse.items() if r is not None and s in layers}
    out["model"] = ["baseline"] + list(sel["selected"])
    out["whiteness_lag1"] = {"baseline": whiteness(baseline.eval.cells),
                             "final": whiteness(final.eval.cells)}
    out["strongest_term"] = _strongest_term(sparse)
    # the cut a model with nothing but noise left would show: what the data leave to cut
    at_floor = noise_floor.floor_rms(baseline.eval, floor)
    out["reachable_improvement"] = (float(baseline.eval.rms / at_floor) if at_floor
                                    else None)
    return out


def _unexplained_text(u: Mapping[str, Any]) -> str | None:
    """The sentence on unexplained structure (None when none remains)."""
    if not u["remains"]:
        return None
    w = u["signals"][u["worst"]]
    text = (f"unexplained structure remains: {100 * u['structured_share']:.0f} % of the "
            f"held-out error (in noise-floor units) lies above the noise floor, most in "
            f"{u['worst']} (RMSE {w['rmse']:.3g}, {w['ratio']:.1f}x its floor"
            + (f", mostly {w['phase']}" if w.get("phase") else "") + ")")
    t = u.get("strongest_term")
    if t:
        text += (f"; the sparse regression's strongest term: {t['feature']} in "
                 f"{t['target']} (R^2 {t['r2']:.2f}; {t['hint']})")
    return text


def _balance(case: Case, baseline: Model, sel: Mapping[str, Any]) -> dict[str, Any] | None:
    """The rest states' static balance (:func:`.subsystem.rest_state_balance`) of a steady
    table, for the baseline and for the model with the selected effects: where the gap
    lies, mechanics or air, row by row."""
    if not isinstance(case, SteadyCase):
        return None
    out = {"baseline": subsystem.rest_state_balance(case.table, baseline.params,
                                                    sigma=case.sigma)}
    if sel["selected"]:
        out["final"] = subsystem.rest_state_balance(case.table, sel["final"].params,
                                                    sigma=case.sigma)
    return out


#: what a relaxation reading supports (:func:`.relaxation.relaxation_summary`): the
#: effects that make the pressure change so while the valves are closed
RELAXATION_EFFECTS = {"heat exchange": ("thermal",), "leak to atmosphere": ("leakage",),
                      "inflow leak": ()}


def _relaxation(case: Case, start: ParameterSet, selected: Sequence[str]
                ) -> dict[str, Any] | None:
    """The sign test of heat exchange against a leak on a series' closed intervals
    (:mod:`.relaxation`), and whether the selected effects agree with it."""
    if not isinstance(case, SeriesCase):
        return None
    out = relaxation_summary(case.data, start["p_atm_pa"] / 1e3)
    if out is None:
        return None
    backs = RELAXATION_EFFECTS.get(out["reading"])
    if backs is None:
        out["agrees"] = None
    else:
        rivals = [e for ef in RELAXATION_EFFECTS.values() for e in ef if e not in backs]
        out["agrees"] = (any(e in selected for e in backs)
                         and not any(e in selected for e in rivals))
    return out


def _headline(case: Case, where: Mapping[str, Any], sel: Mapping[str, Any],
              how_far: Mapping[str, Any] | None, unexplained: Mapping[str, Any],
              balance: Mapping[str, Any] | None,
              relaxation: Mapping[str, Any] | None = None) -> str:
    """One sentence that says where the gap lies, with its number, first in the report."""
    selected = sel["selected"]
    after = f"With {', '.join(selected)}: " if selected else ""
    if balance:
        b = balance.get("final") or balance["baseline"]
        return after + b["sentence"]
    loc = where["localization"]
    if not loc:
        return "No held-out residual to localise."
    top = loc[0]
    text = (f"The baseline's held-out error lies most in {top['signal']}, "
            f"{top['phase']} ({100 * top['share']:.0f} % of it)")
    if selected and how_far:
        first = sel["ranking"][0]
        cell = (first.get("cv_best_part") if first.get("route") == "part of a signal"
                else first.get("cv_best_signal"))
        gain = (first.get("holdout_improvement_per_cell") or {}).get(cell)
        text += (f"; {selected[0]} cuts {cell} x{gain:.2f} on the held-out units"
                 if cell and gain else f"; {selected[0]} is selected")
        text += f" (x{how_far['improvement']:.2f} overall)"
    u = unexplained
    if u.get("remains") and u.get("worst"):
        w = u["signals"][u["worst"]]
        text += (f"; what remains is {w['ratio']:.1f}x the noise floor in {u['worst']}"
                 + (f", mostly {w['phase']}" if w.get("phase") else ""))
    if relaxation and relaxation["reading"] != "not decided":
        ph = relaxation["phases"]
        text += ("; the closed valves' pressure changes ("
                 + ", ".join(f"{v['median_percent']:+.2f} % {k}" for k, v in ph.items())
                 + f") say {relaxation['reading']}")
        if relaxation.get("agrees") is False and selected:
            text += f", which {', '.join(selected)} does not explain"
    return text + "."


def _how_far(case: Case, baseline: Model, sel: Mapping[str, Any], trend: list[dict[str, Any]]
             ) -> dict[str, Any] | None:
    """Held-out RMSE before and after the selected effects, and their fitted values."""
    if not sel["selected"]:
        return None
    final = sel["final"]
    pnames = [n for e in sel["selected"] for n in CANDIDATES[e].free]
    if case.kind == "steady":
        trend += _trends(final.eval, "with " + ", ".join(sel["selected"]))
    before, after = held_out_cells(baseline.eval), held_out_cells(final.eval)
    per_cell = {c: {"before": float(np.sqrt(before[c][0] / before[c][1])),
                    "after": float(np.sqrt(after[c][0] / after[c][1]))}
                for c in before if c in after and before[c][1] and after[c][1]}
    return {"effects": sel["selected"],
            "holdout_rmse_before": baseline.eval.rmse,
            "holdout_rmse_after": final.eval.rmse,
            "holdout_rms_per_cell": per_cell,
            "improvement": baseline.eval.rms / final.eval.rms,
            "parameters": effect_parameters(final.fit, pnames),
            "values": {e: [float(v) for v in CANDIDATES[e].effect_values(final.params)]
                       for e in sel["selected"]}}


def diagnose(model: ActuatorModel, experiments: Sequence[Experiment] | None = None,
             settings: DiagnosisSettings | None = None, *, steady: Columns | None = None,
             series: tuple[Mapping[str, Any], Sequence[Series]] | None = None,
             holdout: Iterable[Any] | None = None, source: str = "<experiments>",
             log_level: int = logging.INFO) -> DiagnosisReport:
    """Where ``model`` misses the data, which candidate effect explains it, how far.

    Parameters
    ----------
    model : pam_casadi.model.ActuatorModel
        The nominal model (its parameters start every fit).
    experiments : list of Experiment, optional
        Trace data; whole experiments are held out.
    settings : DiagnosisSettings, optional
    steady : dict, optional
        A steady-state table instead (rows are held out).
    series : (dict, list), optional
        Isometric pressure series instead: the columns of
        :func:`pam_casadi.data.load_pressure_series` and the series of
        :func:`identification.heat_exchange.prepare` (whole series are held out).
    holdout : list, optional
        Held-out experiment names, 0-based rows of ``steady`` or series labels; default
        every third experiment from the second, the even rows (1-based), or the series
        of the second rest length (:func:`.cases.default_series_holdout`).
    source : str
        What the data are called in messages and in ``result["data"]["path"]``.
    log_level : int
        Level of the diagnosis' log records, each stage with its elapsed time
        (:data:`logging.DEBUG` inside a larger job).

    Returns
    -------
    DiagnosisReport

    Notes
    -----
    Over 60 lines only by this docstring and the one result dict it assembles; each step
    is a function of its own above.
    """
    settings = (settings or DiagnosisSettings()).validate()
    clock = _Clock(log_level)
    case, notes = _case(experiments, steady, holdout, source, settings, series)
    signals, cands, skipped, base_free = _scope(case, settings, notes)
    start = series_start(model.params) if case.kind == "series" else model.params
    _log.log(log_level, f"pam diagnose: {source} ({case.kind}); held out: "
             f"{case.split()['holdout']}")
    clock.stage("setup")
    # One BLAS thread by default: the fits' linear algebra is on tall, thin Jacobians
    # (thousands of residuals by a few dozen parameters), where a threaded OpenBLAS spends
    # far longer synchronising its threads than computing, the more so when the candidate
    # fits already occupy every core with worker processes (one SVD of a 9320 x 26
    # Jacobian: 0.1-0.3 s with the default threads on 2 busy cores, 6 ms with one).
    # threadpoolctl limits every BLAS loaded (numpy's and scipy's wheels bundle their own)
    # and gives the previous counts back after the block; limits=None leaves them.
    with threadpool_limits(limits=settings.blas_threads, user_api="blas"), \
            keep_residual_graphs():
        baseline, t_base = _baseline(case, start, base_free, clock)
        where = _where(case, baseline)
        clock.stage("where")
        clock.echo("where: " + where["where"])
        jobs = min(settings.jobs or os.cpu_count() or 1, len(cands))
        clock.echo(f"which: {len(cands)} candidates on {jobs} process(es): " + ", ".join(cands))
        sel = forward_selection(case, baseline, cands, jobs, settings.max_effects,
                                log_level, clock.t0,
                                settings.blas_threads)
        t_rank = clock.stage("ranking")
        if case.kind == "traces":
            clock.echo("sparse regression of the residual rates ...")
        sparse = _sparse(case, baseline, sel)
        t_sparse = clock.stage("sparse_regression")
        caveat = _caveat(sparse, sel["selected"])
        if caveat:
            clock.echo("caveat: " + caveat)
        how_far = _how_far(case, baseline, sel, where["trend"])
        unexplained = _unexplained(case, baseline, sel, signals, sparse)
        unexplained["verdict"] = _unexplained_text(unexplained)
        if unexplained["verdict"]:
            clock.echo(unexplained["verdict"])
        balance = _balance(case, baseline, sel)
        relax = _relaxation(case, start, sel["selected"])
        if relax is not None and relax["agrees"] is False:
            caveat = "; ".join(filter(None, [caveat, (
                f"the pressure while the valves are closed says {relax['reading']} "
                f"({relax['sentence'].split(': ')[-1].rstrip('.')}), which the selected "
                "effects do not carry")]))
        headline = _headline(case, where, sel, how_far, unexplained, balance, relax)
        clock.echo("where it lies: " + headline)
    res = baseline.fit
    result = {
        "kind": case.kind, "headline": headline,
        "data": {"path": str(source), "kind": case.kind, "signals": signals},
        "split": case.split(),
        "scope": {"candidates": cands, "not_tested": skipped, "notes": notes},
        "baseline": {"free": base_free, "holdout_rmse": baseline.eval.rmse,
                     "holdout_rms_weighted": baseline.eval.rms,
                     "train_rms_weighted": float(np.sqrt(baseline.sse / baseline.n_train)),
                     "converged": res.status != 0,
                     "params": effect_parameters(res, base_free)},
        **where,
        "ranking": sel["ranking"], "rounds": sel["rounds"], "selected": sel["selected"],
        "failed": sel["failed"], "verdict": sel["selected"][0] if sel["selected"] else "none",
        "verdict_caveat": caveat, "how_far": how_far, "sparse_regression": sparse,
        "noise_floor": unexplained, "rest_state_balance": balance, "relaxation": relax,
        "criteria": dict(CRITERIA),
    }
    clock.stage("how_far")
    stages: dict[str, Any] = dict(clock.stages)
    stages["rounds"] = list(sel["round_times_s"])
    result["timing"] = {"baseline_s": t_base, "ranking_s": t_rank, "sparse_s": t_sparse,
                        "total_s": clock.elapsed(), "jobs": jobs,
                        "candidate_fits_s": sel["fit_times_s"],
                        "stages_s": stages}
    sel_words = (f" (then {', '.join(sel['selected'][1:])})" if len(sel["selected"]) > 1 else "")
    clock.echo(f"verdict: {result['verdict']}" + sel_words + f" ({clock.elapsed():.1f} s in all)")
    return DiagnosisReport(jsonable(result), baseline, sel["final"], case.kind)
