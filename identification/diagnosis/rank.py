"""Which effect: refit each candidate with the baseline's parameters, score it on whole
experiments, add the best one and rank the rest again (forward selection).

The unit of evidence is the experiment (a row for a steady table, a series for isometric
pressure series), not the sample: the samples of one experiment are autocorrelated, and
tests on thousands of them (BIC, F, still reported) accept almost anything. Every model
gets a cross-validated error per unit (:mod:`.crossval`): the training units left out one
at a time (one Gauss-Newton step from the fit, their initial states refitted on their own
data), the held-out units as evaluated. The errors are kept per *cell* (:func:`cells_of`):
each signal, and where the data kind defines them the parts of a signal a physicist
scores apart (a pressure series: each plateau's level, which the pulse sets, and the shape
within it, the relaxation after the pulse). A candidate is *significant* when it is
judged so on the whole or on the part of a signal it acts on:

1. *on the whole*: its experiment-level bootstrap 95 % interval of the cross-validated RMS
   ratio (the model it extends over the candidate) lies above 1, it cuts the
   cross-validated RMS of the signal it helps most by at least :data:`PRACTICAL_GAIN` (a
   practical threshold: a real effect shows where it acts), and the held-out units'
   weighted RMS by as much (the one-step leave-one-out is a linearisation: the held-out
   units check it);
2. or *on a part of a signal* (where the data kind has parts): in the part it helps most,
   the same interval above 1 and the same practical cut of the cross-validated RMS and of
   the held-out units' RMS, the held-out RMS over everything not grown, and no other part
   worse beyond its own interval (its interval of the ratio wholly below 1);

and in either case

3. its pooled log ratio exceeds the half-width of the bootstrap 95 % interval (1.96
   standard deviations) of the log ratio already explained by the effects selected before
   it (a further effect must improve beyond the uncertainty of the improvement already
   explained);
4. no parameter ends on a bound of its physical range (``at_bound``: it then absorbs
   something else) and its fit converged.

Candidates are ranked by their cross-validated RMS ratio; of two nested candidates (one's
free parameters a subset of the other's) the smaller is selected unless the larger cuts
the cross-validated RMS by a further :data:`PRACTICAL_GAIN` (:func:`_parsimonious`).
After a round, a candidate that showed no sign of its effect (pooled cross-validated ratio
<= 1 and no cell cut by :data:`SCREEN_SIGNAL_GAIN`) is not refitted in the next round
(:func:`worth_refitting`).
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import time
from collections.abc import Hashable, Iterable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from typing import Any, TypeAlias, TypeVar

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats
from threadpoolctl import threadpool_limits

from pam_casadi.errors import SolverError
from pam_casadi.params import SPEC_BY_NAME, ParameterSet
from pam_casadi.progress import progress, shows_bar

from .._typing import FloatArray
from ..datasets import keep_residual_graphs
from ..fit import FitResult
from ..series_data import cell_components
from .candidates import CANDIDATES, scales_of
from .cases import Case, Evaluation
from .crossval import leave_one_out, paired_improvement, pooled_rms

#: the cut of the cross-validated RMS on the signal an effect helps most that counts as
#: practical (10 %)
PRACTICAL_GAIN = 0.10
#: a candidate is refitted in the next selection round only if in the current one it cut
#: the pooled cross-validated RMS at all, or that of one signal by at least this much (5 %: half the
#: practical gain); see :func:`worth_refitting`
SCREEN_SIGNAL_GAIN = 0.05

_log = logging.getLogger(__name__)

#: ``unit -> (sum of squares, count)`` of weighted residuals (:func:`.crossval.unit_errors`)
UnitErrors: TypeAlias = dict[Hashable, tuple[float, int]]
#: :func:`cv_errors`: pooled, per signal, per cell
CvErrors: TypeAlias = tuple[UnitErrors, dict[str, UnitErrors], dict[str, UnitErrors]]
#: the arguments of :func:`_fit_task` after the case
FitTask: TypeAlias = tuple[Any, ...]
_T = TypeVar("_T")


def _fit_task(case: Case, free: Sequence[str], start: ParameterSet,
              states: tuple[bool, bool, bool], nuisance_start: ArrayLike | None,
              scales: Mapping[str, float] | None, eval_start: Evaluation | None = None,
              other_starts: Sequence[Mapping[str, float]] = ()) -> dict[str, Any]:
    """Fit and evaluate one model (``states``: the variant's ``(hysteresis, thermal,
    line)``), from ``start`` and from each of ``other_starts`` (changes to it), keeping
    the lowest cost; runs in a worker process."""
    t0 = time.perf_counter()
    hysteresis, thermal, line = states
    res: FitResult | None = None
    error: str | None = None
    for changes in ({}, *other_starts):
        try:
            r = case.fit_model(free, start.replace(**changes), hysteresis, nuisance_start,
                               scales=scales, thermal=thermal, line=line)
        except (SolverError, RuntimeError) as e:
            error = error or str(e)[:300]
            continue
        if res is None or r.cost < res.cost:
            res = r
    if res is None:
        return {"ok": False, "error": error, "time_s": time.perf_counter() - t0}
    ev = case.evaluate(res.params, hysteresis, start=eval_start, thermal=thermal, line=line,
                       fit_result=res)
    return {"ok": True, "fit": res, "eval": ev, "time_s": time.perf_counter() - t0}


_WORKER_CASE: list[Case] = []  # the case of this worker process (set once, by _init_worker)
_WORKER_STACK = ExitStack()  # its BLAS limit and residual-graph cache (see _init_worker)


def _init_worker(case: Case, blas_threads: int | None) -> None:
    """Worker start: keep the case (sent once, not with every task) and the residual
    graphs of its fits (:func:`~identification.datasets.keep_residual_graphs`, for the
    worker's life), limit the BLAS threads (None: as inherited; one by default, the
    Jacobians are thin: see :func:`~identification.diagnosis.diagnose`)."""
    _WORKER_STACK.enter_context(threadpool_limits(limits=blas_threads, user_api="blas"))
    _WORKER_CASE[:] = [case]
    _WORKER_STACK.enter_context(keep_residual_graphs())  # left when the worker exits


def _pooled_task(task: FitTask) -> dict[str, Any]:
    """:func:`_fit_task` on this worker's case."""
    return _fit_task(_WORKER_CASE[0], *task)


def bic(sse: float, n: int, k: int) -> float:
    """Bayesian information criterion of ``k`` parameters fitted to ``n`` residuals."""
    return float(n * np.log(max(sse, 1e-300) / n) + k * np.log(n))


class Model:
    """A fitted model: which effects are on, its fit, its held-out evaluation."""

    def __init__(self, effects: Iterable[str], free: Sequence[str], fit_result: FitResult,
                 evaluation: Evaluation, n_train: int, n_nuisance: int) -> None:
        self.effects = list(effects)
        self.free = list(free)
        self.fit = fit_result
        self.eval = evaluation
        self.k = len(free) + n_nuisance
        self.n_train = n_train
        self.sse = float(fit_result.cost)
        self.bic = bic(self.sse, n_train, self.k)
        self._cv: CvErrors | None = None

    @property
    def hysteresis(self) -> bool:
        """Whether an effect on needs the hysteresis states."""
        return any(CANDIDATES[e].hysteresis for e in self.effects)

    @property
    def thermal(self) -> bool:
        """Whether an effect on needs the thermal states."""
        return any(CANDIDATES[e].thermal for e in self.effects)

    @property
    def line(self) -> bool:
        """Whether an effect on needs the supply-line state."""
        return any(CANDIDATES[e].line for e in self.effects)

    @property
    def cv(self) -> CvErrors:
        """Cross-validated errors (:func:`cv_errors`), computed once."""
        if self._cv is None:
            self._cv = cv_errors(self.fit, self.eval)
        return self._cv

    @property
    def params(self) -> ParameterSet:
        """The fitted parameter set."""
        return self.fit.params


def cv_errors(fit_result: FitResult, evaluation: Evaluation) -> CvErrors:
    """Per unit ``(sum of squares, count)`` of the weighted cross-validated residuals:
    training units left out one at a time (:func:`.crossval.leave_one_out`, each unit's
    own nuisance columns refitted on it), held-out units as ``evaluation`` has them.

    Returns
    -------
    (dict, dict, dict)
        ``unit -> (sse, n)`` over every signal, ``signal -> {unit -> (sse, n)}``, and the
        same per cell (:func:`cells_of`): ``cell -> {unit -> (sse, n)}``.
    """
    units = [lab[1] for lab in fit_result.labels]
    signals = np.array([lab[2] for lab in fit_result.labels], dtype=object)
    segments = np.array([lab[3] if len(lab) > 3 else -1 for lab in fit_result.labels])
    by_name: dict[str, list[int]] = {}
    for j, c in enumerate(fit_result.extra["columns"]):
        if ":" in c:
            by_name.setdefault(c.rsplit(":", 1)[0], []).append(j)
    own: dict[Hashable, list[int]] = {u: by_name.get(str(u), []) for u in set(units)}
    loo = leave_one_out(fit_result.extra["jacobian"], fit_result.residual, units, own,
                        fit_result.extra.get("loo_rcond"))
    pooled: UnitErrors = {}
    by_signal: dict[str, UnitErrors] = {}
    by_cell: dict[str, UnitErrors] = {}
    unit_arr = np.array(units, dtype=object)
    for u, r in loo.items():
        sig, seg = signals[unit_arr == u], segments[unit_arr == u]
        resid = {s: r[sig == s] for s in np.unique(sig)}
        segs = {s: seg[sig == s] for s in resid} if (seg >= 0).any() else None
        _add(pooled, by_signal, by_cell, u, resid, segs)
    for cell in evaluation.cells:
        _add(pooled, by_signal, by_cell, cell["name"], cell["resid"], cell.get("segments"))
    return pooled, by_signal, by_cell


def cells_of(resid: Mapping[str, ArrayLike], segments: Mapping[str, ArrayLike] | None = None
             ) -> dict[str, FloatArray]:
    """The cells a unit's residuals are scored in: each signal, or where the residuals lie
    on segments (a series' plateaus) each segment's level and the shape within it
    (:func:`identification.series_data.cell_components`)."""
    out: dict[str, FloatArray] = {}
    for s, r in resid.items():
        out.update(cell_components(s, r, None if segments is None else segments.get(s)))
    return out


def _add(pooled: UnitErrors, by_signal: dict[str, UnitErrors], by_cell: dict[str, UnitErrors],
         unit: Hashable, resid: Mapping[str, ArrayLike],
         segments: Mapping[str, ArrayLike] | None = None) -> None:
    """Add one unit's residuals to the pooled, per-signal and per-cell errors."""
    for s, rs in resid.items():
        r = np.asarray(rs, float)
        ok = np.isfinite(r)
        sse, n = float(np.sum(r[ok] ** 2)), int(ok.sum())
        a, b = pooled.get(unit, (0.0, 0))
        pooled[unit] = (a + sse, b + n)
        by_signal.setdefault(s, {})[unit] = (sse, n)
    for c, rc in cells_of(resid, segments).items():
        ok = np.isfinite(rc)
        by_cell.setdefault(c, {})[unit] = (float(np.sum(rc[ok] ** 2)), int(ok.sum()))


def held_out_cells(evaluation: Evaluation) -> dict[str, tuple[float, int]]:
    """``cell -> (sse, n)`` of the held-out residuals of ``evaluation``."""
    out: dict[str, tuple[float, int]] = {}
    for cell in evaluation.cells:
        for c, r in cells_of(cell["resid"], cell.get("segments")).items():
            ok = np.isfinite(r)
            a, b = out.get(c, (0.0, 0))
            out[c] = (a + float(np.sum(r[ok] ** 2)), b + int(ok.sum()))
    return out


def effect_parameters(fit_result: FitResult, names: Iterable[str]) -> dict[str, dict[str, Any]]:
    """Fitted value, standard error and 95 % interval of each named parameter (SI)."""
    out: dict[str, dict[str, Any]] = {}
    unc = fit_result.uncertainty["parameters"]
    for n in names:
        u = unc.get(n, {})
        out[n] = {"value": float(fit_result.params[n]), "unit": SPEC_BY_NAME[n].unit,
                  "std_error": u.get("std_error"), "ci95": u.get("ci95"),
                  "determined": u.get("determined", False)}
    return out


def compare(base: Model, cand: Model, effect: str, explained_sd: float = 0.0
            ) -> dict[str, Any]:
    """Scores of ``cand`` (the model ``base`` plus ``effect``) against ``base``.

    ``explained_sd``: the bootstrap standard deviation of the log cross-validated RMS
    ratio of the effects already selected (0 in the first round); see the module
    docstring for the rule.
    """
    q = cand.k - base.k
    n, nh = cand.n_train, cand.eval.n
    d_bic = cand.bic - base.bic
    s0, s1 = base.sse, cand.sse
    f = ((s0 - s1) / max(q, 1)) / (s1 / max(n - cand.k, 1))
    p_lr = float(stats.f.sf(f, max(q, 1), max(n - cand.k, 1))) if s1 < s0 else 1.0
    h_bic = bic(cand.eval.sse, nh, q) - bic(base.eval.sse, nh, 0)
    improvement = base.eval.rms / cand.eval.rms if cand.eval.rms > 0 else np.inf
    cd = CANDIDATES[effect]
    at_bound = [n for n in cd.free if _at_bound(n, cand.params[n], base.params[n])]
    converged = cand.fit.status != 0  # 0: the fit used up its evaluations
    (pb, sb, cb), (pc, sc, cc) = base.cv, cand.cv
    cv = paired_improvement(pb, pc)
    cv_signal = {s: pooled_rms(sb[s]) / max(pooled_rms(sc[s]), 1e-300) for s in sb if s in sc}
    best_signal = max(cv_signal, key=lambda s: cv_signal[s])
    cells = {c: paired_improvement(cb[c], cc[c]) for c in cb if c in cc}
    best_cell = max(cells, key=lambda c: cells[c]["ratio"])
    hb, hc = held_out_cells(base.eval), held_out_cells(cand.eval)
    held_cell = {c: float(np.sqrt(hb[c][0] / max(hc[c][0], 1e-300)))
                 for c in hb if c in hc and hb[c][1]}
    # the parts of a signal (cells that are not whole signals): the cell route's scope
    parts = {c: v for c, v in cells.items() if c not in sb}
    best_part = max(parts, key=lambda c: parts[c]["ratio"]) if parts else None
    worse = sorted(c for c, v in parts.items() if v["ci95_ratio"][1] < 1.0)
    rule = {"interval_above_1": cv["ci95_ratio"][0] > 1.0,
            "practical": cv_signal[best_signal] >= 1.0 + PRACTICAL_GAIN,
            "held_out_practical": improvement >= 1.0 + PRACTICAL_GAIN}
    route = "whole" if all(rule.values()) else None
    if best_part is not None:
        held_part = held_cell.get(best_part, 0.0)
        part_rule = {"part_interval_above_1": parts[best_part]["ci95_ratio"][0] > 1.0,
                     "part_practical": parts[best_part]["ratio"] >= 1.0 + PRACTICAL_GAIN,
                     "part_held_out_practical": (held_part >= 1.0 + PRACTICAL_GAIN
                                                 and improvement >= 1.0),
                     "no_part_worse": not worse}
        rule.update(part_rule)
        if route is None and all(part_rule.values()):
            route = "part of a signal"
    common = {"beyond_explained": float(np.log(max(cv["ratio"], 1e-300))) > 1.96 * explained_sd,
              "not_at_bound": not at_bound, "converged": converged}
    rule.update(common)
    significant = bool(route is not None and all(common.values()))
    return {"effect": effect, "params": effect_parameters(cand.fit, cd.free),
            "values": [float(v) for v in cd.effect_values(cand.params)],
            "holdout_rmse": cand.eval.rmse, "holdout_rms_weighted": cand.eval.rms,
            "improvement": float(improvement),
            "improvement_per_signal": {
                s: _ratio(base.eval.rmse.get(s), cand.eval.rmse.get(s)) for s in cand.eval.rmse},
            "cv_ratio": cv["ratio"], "cv_ci95": cv["ci95_ratio"], "cv_units": cv["units"],
            "cv_units_improved": cv["wins"], "cv_log_ratio_sd": cv["log_ratio_sd"],
            "cv_ratio_per_signal": cv_signal, "cv_best_signal": best_signal,
            "cv_ratio_per_cell": {c: v["ratio"] for c, v in cells.items()},
            "cv_ci95_per_cell": {c: v["ci95_ratio"] for c, v in cells.items()},
            "cv_best_cell": best_cell, "cv_best_part": best_part, "parts_worse": worse,
            "route": route if significant else None,
            "holdout_improvement_per_cell": held_cell,
            "explained_sd": float(explained_sd), "rule": rule,
            "significant": significant, "train_delta_bic": d_bic, "lr_p_value": p_lr,
            "holdout_delta_bic": h_bic, "added_parameters": q, "relative_to": base.effects,
            "at_bound": at_bound, "converged": converged}


def _ratio(before: float | None, after: float | None) -> float | None:
    """``before / after``, None unless both are given and non-zero."""
    return before / after if after and before else None


def worth_refitting(score: Mapping[str, Any]) -> bool:
    """Whether a candidate's scores of one round earn it a fit in the next.

    A candidate whose fit made the cross-validated RMS worse (pooled ratio <= 1) and cut no
    cell's by :data:`SCREEN_SIGNAL_GAIN` showed no sign of its effect: adding another
    effect first rarely turns that around (it would take the two to mask each other), and
    its fit would cost as much as one that did. It keeps its last scores, marked
    ``screened_after`` (the round), and cannot be selected any more.
    """
    gains = [v for v in score["cv_ratio_per_cell"].values() if np.isfinite(v)]
    return bool(score["cv_ratio"] > 1.0
                or (gains and max(gains) >= 1.0 + SCREEN_SIGNAL_GAIN))


def _parsimonious(best: str | None, scores: Mapping[str, tuple[dict[str, Any], Model]]
                  ) -> str | None:
    """``best``, or the significant candidate nested in it that predicts nearly as well.

    A candidate nests in another when its free parameters are a strict subset of the
    other's and neither switches the model's law (``coulomb_friction`` in
    ``stribeck_friction``: Coulomb friction is the Stribeck law without its excess). The
    larger one wins only if its cross-validated ratio exceeds the nested one's by the
    practical gain (:data:`PRACTICAL_GAIN`); else the smaller set, which predicts as
    well, is taken.
    """
    if best is None:
        return None
    big = CANDIDATES[best]
    nested = [e for e in scores if scores[e][0]["significant"] and e != best
              and not (CANDIDATES[e].switch or big.switch)
              and set(CANDIDATES[e].free) < set(big.free)]
    for e in sorted(nested, key=lambda e: len(CANDIDATES[e].free)):
        if scores[best][0]["cv_ratio"] < (1.0 + PRACTICAL_GAIN) * scores[e][0]["cv_ratio"]:
            return e
    return best


#: a positive range wider than this ratio is judged on a log scale (:func:`_at_bound`)
LOG_RANGE_RATIO = 100.0


def _at_bound(name: str, value: float, off: float) -> bool:
    """Whether ``value`` sits on a bound of ``name``'s range other than its "off" value:
    within 1e-3 of the range, measured on a log scale for a positive range spanning more
    than :data:`LOG_RANGE_RATIO` (a time constant of 0.04 s is not on the bound 0.005 s
    of a range that reaches 100 s)."""
    lo, hi = SPEC_BY_NAME[name].bounds
    if lo > 0 and hi / lo > LOG_RANGE_RATIO and value > 0 and off > 0:
        value, off, lo, hi = np.log(value), np.log(off), np.log(lo), np.log(hi)
    span = hi - lo
    return any(abs(value - b) <= 1e-3 * span and abs(b - off) > 1e-3 * span
               for b in (lo, hi))


class CandidatePool:
    """Worker processes for the candidate fits, started once for every round.

    ``jobs`` processes (forked where the platform can: they inherit the built CVODES
    integrators of the baseline fit), each given the case once at its start; with
    ``jobs <= 1`` the fits run in this process. A context manager.
    """

    def __init__(self, case: Case, jobs: int, blas_threads: int | None = 1) -> None:
        self.case, self.jobs = case, max(1, int(jobs))
        self._ex: ProcessPoolExecutor | None = None
        self.blas_threads = blas_threads

    def __enter__(self) -> CandidatePool:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None

    def _executor(self) -> ProcessPoolExecutor:
        """The worker processes, started on first use."""
        if self._ex is None:
            ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            self._ex = ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx,
                                           initializer=_init_worker,
                                           initargs=(self.case, self.blas_threads))
        return self._ex

    def run(self, tasks: Mapping[str, FitTask], log_level: int, label: str,
            t_begin: float | None = None) -> dict[str, dict[str, Any]]:
        """Run ``tasks`` (name -> arguments of :func:`_fit_task` after the case), in
        their order (longest expected first), logging each at ``log_level`` as it
        finishes."""
        out: dict[str, dict[str, Any]] = {}
        n, t_begin = len(tasks), t_begin or time.perf_counter()

        def shown(items: Iterable[_T]) -> Iterable[_T]:
            if log_level < logging.INFO or not shows_bar(_log):
                return items  # off a terminal each finished fit is a record already
            return progress(items, total=n, desc=f"{label} candidate fits", logger=_log,
                            unit="fit")

        if self.jobs <= 1 or n == 1:
            for name, t in shown(tasks.items()):
                out[name] = _fit_task(self.case, *t)
                _report(log_level, label, len(out), n, name, out[name], t_begin)
            return out
        ex = self._executor()
        futs: dict[Future[dict[str, Any]], str] = {ex.submit(_pooled_task, t): name
                                                   for name, t in tasks.items()}
        for fu in shown(as_completed(futs)):
            name = futs[fu]
            out[name] = fu.result()
            _report(log_level, label, len(out), n, name, out[name], t_begin)
        return out


def _report(log_level: int, label: str, i: int, n: int, name: str, r: Mapping[str, Any],
            t_begin: float) -> None:
    """Log one finished candidate fit (its held-out RMS, or why it failed)."""
    head = f"  [{time.perf_counter() - t_begin:6.1f} s] {label} [{i}/{n}, {n - i} left] {name}"
    if r["ok"]:
        _log.log(log_level, f"{head}: held-out weighted RMS {r['eval'].rms:.3g} "
                 f"(fit {r['time_s']:.1f} s)")
    else:
        _log.log(log_level, f"{head}: fit failed ({r['error'][:80]})")


def _start_params(base_params: ParameterSet, effect_names: Iterable[str],
                  keep: Sequence[str] = ()) -> ParameterSet:
    """``base_params`` with the candidates' start values (those in ``keep`` left)."""
    changes: dict[str, float] = {}
    for e in effect_names:
        changes.update(CANDIDATES[e].start)
        changes.update(CANDIDATES[e].switch or {})
    return base_params.replace(**{n: v for n, v in changes.items() if n not in keep})


def _expected_cost(effect: str, last_time: Mapping[str, float]) -> float:
    """Sort key of a candidate fit, longest first: its previous round's time, else its
    size (parameters it adds, the hysteresis, thermal and line states)."""
    cd = CANDIDATES[effect]
    return -(last_time.get(effect) or (len(cd.free) + 2 * cd.hysteresis + 4 * cd.thermal
                                          + 2 * cd.line)
             * 1e-3)


def forward_selection(case: Case, baseline: Model, candidates: Iterable[str],
                      jobs: int | None = None, max_effects: int = 3,
                      log_level: int = logging.INFO, t_begin: float | None = None,
                      blas_threads: int | None = 1) -> dict[str, Any]:
    """Rank ``candidates`` on top of ``baseline``; add the best significant one and rank
    the rest again, until none is significant (or ``max_effects`` are in).

    The candidate fits of every round run on one :class:`CandidatePool`; each starts from
    the model it extends (its parameters, initial-state offsets and held-out offsets).

    Returns
    -------
    dict
        ``ranking`` (best first: the selected effects in order, then the rest by their
        last round's held-out BIC), ``rounds`` (every candidate's scores per round),
        ``selected`` (names), ``final`` (the :class:`Model` with them), ``failed``,
        ``round_times_s`` (wall time of each round), ``fit_times_s`` (per round, each
        candidate's fit and held-out evaluation time in its worker).

    Long on purpose: the selection loop (rank, accept, refit the rest) reads best as one
    piece; its steps (fits, comparison, reporting) are the functions above.
    """
    jobs = jobs or os.cpu_count() or 1
    t_begin = t_begin or time.perf_counter()
    current = baseline
    selected: list[str] = []
    rounds: list[list[dict[str, Any]]] = []
    last: dict[str, dict[str, Any]] = {}
    failed: dict[str, str] = {}
    explained_sd = 0.0
    remaining = list(candidates)
    times: dict[str, float] = {}
    round_times: list[float] = []
    fit_times: list[dict[str, float]] = []
    keep = getattr(case, "keep_start", ())
    unseen = getattr(case, "unseen", ())
    with CandidatePool(case, min(jobs, len(remaining)), blas_threads) as pool:
        while remaining and len(selected) < max_effects:
            t_round = time.perf_counter()
            tasks = {}
            nuis = current.fit.extra.get("x0_offsets")
            nuis_vec = (np.concatenate([nuis[e] for e in nuis]) if nuis else None)
            for e in sorted(remaining, key=lambda e: _expected_cost(e, times)):
                free = current.free + [n for n in CANDIDATES[e].free
                                       if n not in current.free and n not in unseen]
                states = (current.hysteresis or CANDIDATES[e].hysteresis,
                          current.thermal or CANDIDATES[e].thermal,
                          current.line or CANDIDATES[e].line)
                tasks[e] = (free, _start_params(current.params, [e], keep), states, nuis_vec,
                            scales_of(current.effects + [e]), current.eval,
                            CANDIDATES[e].other_starts.get(case.kind, ()))
            label = f"round {len(rounds) + 1}"
            _log.log(log_level, f"  [{time.perf_counter() - t_begin:6.1f} s] {label}: fitting "
                     f"{len(tasks)} candidate(s) on top of "
                     f"{' + '.join(['baseline'] + current.effects)}, {pool.jobs} process(es)")
            res = pool.run(tasks, log_level, label, t_begin)
            scores = {}
            for e in tasks:  # in a fixed order, whichever finished first
                r = res[e]
                times[e] = r["time_s"]
                if not r["ok"]:
                    failed[e] = r["error"]
                    continue
                m = Model(current.effects + [e], tasks[e][0], r["fit"], r["eval"],
                          current.n_train, current.k - len(current.free))
                scores[e] = (compare(current, m, e, explained_sd), m)
            order = sorted(scores, key=lambda e: -scores[e][0]["cv_ratio"])
            rounds.append([scores[e][0] for e in order])
            round_times.append(time.perf_counter() - t_round)
            fit_times.append({e: res[e]["time_s"] for e in tasks})
            for e in order:
                last[e] = scores[e][0]
            best = _parsimonious(next((e for e in order if scores[e][0]["significant"]),
                                      None), scores)
            if best is None:
                _log.log(log_level, f"  [{time.perf_counter() - t_begin:6.1f} s] {label}: "
                         f"no further effect significant ({round_times[-1]:.1f} s)")
                break
            sc = scores[best][0]
            _log.log(log_level, f"  [{time.perf_counter() - t_begin:6.1f} s] {label}: adding "
                     f"{best} (cross-validated RMS /{sc['cv_ratio']:.3g}, 95 % "
                     f"{sc['cv_ci95'][0]:.3g}-{sc['cv_ci95'][1]:.3g} over "
                     f"{sc['cv_units']} units; {round_times[-1]:.1f} s)")
            selected.append(best)
            current = scores[best][1]
            remaining.remove(best)
            # the same parameters with another law (hysteresis in k or in p) are exclusive
            taken = set(CANDIDATES[best].free)
            remaining = [e for e in remaining if not taken & set(CANDIDATES[e].free)]
            for e in remaining:
                if e in scores and not worth_refitting(scores[e][0]):
                    last[e]["screened_after"] = len(rounds)
            screened = [e for e in remaining if last.get(e, {}).get("screened_after")]
            remaining = [e for e in remaining if e not in screened]
            if screened:
                _log.log(log_level, f"  [{time.perf_counter() - t_begin:6.1f} s] {label}: "
                         "not refitted (no sign of their effect in this selection round): "
                         + ", ".join(screened))
            explained_sd = paired_improvement(baseline.cv[0], current.cv[0])["log_ratio_sd"]
            last[best] = scores[best][0]
    rest = sorted((e for e in last if e not in selected), key=lambda e: -last[e]["cv_ratio"])
    for e in selected:  # the values in the model with every selected effect
        last[e]["final_values"] = [float(v) for v in CANDIDATES[e].effect_values(current.params)]
    ranking = [last[e] for e in selected] + [last[e] for e in rest]
    return {"ranking": ranking, "rounds": rounds, "selected": selected, "final": current,
            "failed": failed, "round_times_s": round_times, "fit_times_s": fit_times}
