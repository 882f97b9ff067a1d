"""Which effect: refit each candidate with the baseline's parameters, score it on held-out
data, add the best one and rank the rest again (forward selection).

Scores, with ``N`` training residuals (weighted by 1/sigma), ``S`` their sum of squares
and ``k`` the free parameters (nuisance initial states included)::

    BIC = N ln(S / N) + k ln N                      (training data)
    F   = ((S0 - S1) / q) / (S1 / (N - k1))         (likelihood ratio, nested models)

A candidate is *significant* when its training BIC is at least 10 below the model it
extends ("very strong" evidence), its F test rejects the smaller model at 0.1 %, it
also lowers the held-out BIC ``N_h ln(S_h / N_h) + q ln N_h`` (q: parameters it adds), so
an effect must predict experiments it was not fitted to, and none of its parameters ends
on a bound of its physical range (``at_bound``: then it absorbs something else), and its
fit converged.
Candidates are ranked by that held-out BIC.
"""
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import ExitStack

import numpy as np
from scipy import stats

from pam_casadi.errors import SolverError
from pam_casadi.params import SPEC_BY_NAME

from ..datasets import keep_residual_graphs
from ._blas import set_threads
from .candidates import CANDIDATES, scales_of

BIC_MARGIN = 10.0
LR_ALPHA = 1e-3


def _fit_task(case, free, start, hysteresis, nuisance_start, scales, eval_start=None):
    """Fit and evaluate one model; runs in a worker process."""
    t0 = time.perf_counter()
    try:
        res = case.fit_model(free, start, hysteresis, nuisance_start, scales=scales)
    except (SolverError, RuntimeError) as e:
        return {"ok": False, "error": str(e)[:300], "time_s": time.perf_counter() - t0}
    ev = case.evaluate(res.params, hysteresis, start=eval_start)
    return {"ok": True, "fit": res, "eval": ev, "time_s": time.perf_counter() - t0}


_WORKER_CASE = []  # the case of this worker process (set once, by _init_worker)
_WORKER_STACK = ExitStack()  # its residual-graph cache (see _init_worker)


def _init_worker(case, blas_threads):
    """Worker start: keep the case (sent once, not with every task) and the residual
    graphs of its fits (:func:`~identification.datasets.keep_residual_graphs`, for the
    worker's life), set the BLAS threads (None: as inherited)."""
    if blas_threads is not None:
        set_threads(blas_threads)
    _WORKER_CASE[:] = [case]
    _WORKER_STACK.enter_context(keep_residual_graphs())  # left when the worker exits


def _pooled_task(task):
    return _fit_task(_WORKER_CASE[0], *task)


def bic(sse, n, k):
    return float(n * np.log(max(sse, 1e-300) / n) + k * np.log(n))


class Model:
    """A fitted model: which effects are on, its fit, its held-out evaluation."""

    def __init__(self, effects, free, fit_result, evaluation, n_train, n_nuisance):
        self.effects = list(effects)
        self.free = list(free)
        self.fit = fit_result
        self.eval = evaluation
        self.k = len(free) + n_nuisance
        self.n_train = n_train
        self.sse = float(fit_result.cost)
        self.bic = bic(self.sse, n_train, self.k)

    @property
    def hysteresis(self):
        return "hysteresis" in self.effects

    @property
    def params(self):
        return self.fit.params


def effect_parameters(fit_result, names):
    """Fitted value, standard error and 95 % interval of each named parameter (SI)."""
    out = {}
    unc = fit_result.uncertainty["parameters"]
    for n in names:
        u = unc.get(n, {})
        out[n] = {"value": float(fit_result.params[n]), "unit": SPEC_BY_NAME[n].unit,
                  "std_error": u.get("std_error"), "ci95": u.get("ci95"),
                  "determined": u.get("determined", False)}
    return out


def compare(base, cand, effect):
    """Scores of ``cand`` (the model ``base`` plus ``effect``) against ``base``."""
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
    # an effect that only helps with a parameter pinned at the edge of its physical range
    # is not credible as that effect
    converged = cand.fit.status != 0  # 0: the fit used up its evaluations
    significant = bool(d_bic < -BIC_MARGIN and p_lr < LR_ALPHA and h_bic < 0 and not at_bound
                       and converged)
    return {"effect": effect, "params": effect_parameters(cand.fit, cd.free),
            "values": [float(v) for v in cd.effect_values(cand.params)],
            "holdout_rmse": cand.eval.rmse, "holdout_rms_weighted": cand.eval.rms,
            "improvement": float(improvement),
            "improvement_per_signal": {
                s: (base.eval.rmse[s] / cand.eval.rmse[s]
                    if cand.eval.rmse.get(s) and base.eval.rmse.get(s) else None)
                for s in cand.eval.rmse},
            "significant": significant, "train_delta_bic": d_bic, "lr_p_value": p_lr,
            "holdout_delta_bic": h_bic, "added_parameters": q, "relative_to": base.effects,
            "at_bound": at_bound, "converged": converged}


def _at_bound(name, value, off):
    """Whether ``value`` sits on a bound of ``name``'s range other than its "off" value."""
    lo, hi = SPEC_BY_NAME[name].bounds
    span = hi - lo
    return any(abs(value - b) <= 1e-3 * span and abs(b - off) > 1e-3 * span
               for b in (lo, hi))


class CandidatePool:
    """Worker processes for the candidate fits, started once for every round.

    ``jobs`` processes (forked where the platform can: they inherit the built CVODES
    integrators of the baseline fit), each given the case once at its start; with
    ``jobs <= 1`` the fits run in this process. A context manager.
    """

    def __init__(self, case, jobs, blas_threads=1):
        self.case, self.jobs, self._ex = case, max(1, int(jobs)), None
        self.blas_threads = blas_threads

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None

    def _executor(self):
        if self._ex is None:
            ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            self._ex = ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx,
                                           initializer=_init_worker,
                                           initargs=(self.case, self.blas_threads))
        return self._ex

    def run(self, tasks, echo, label, t_begin=None):
        """Run ``tasks`` (name -> arguments of :func:`_fit_task` after the case), in
        their order (longest expected first), reporting each as it finishes."""
        out, n, t_begin = {}, len(tasks), t_begin or time.perf_counter()
        if self.jobs <= 1 or n == 1:
            for name, t in tasks.items():
                out[name] = _fit_task(self.case, *t)
                _report(echo, label, len(out), n, name, out[name], t_begin)
            return out
        ex = self._executor()
        futs = {ex.submit(_pooled_task, t): name for name, t in tasks.items()}
        for fu in as_completed(futs):
            name = futs[fu]
            out[name] = fu.result()
            _report(echo, label, len(out), n, name, out[name], t_begin)
        return out


def fit_many(case, tasks, jobs, echo, label):
    """Run ``tasks`` (name -> (free, start, hysteresis, nuisance_start, scales)) on a
    pool of their own."""
    with CandidatePool(case, min(jobs, len(tasks))) as pool:
        return pool.run(tasks, echo, label)


def _report(echo, label, i, n, name, r, t_begin):
    if not echo:
        return
    head = f"  [{time.perf_counter() - t_begin:6.1f} s] {label} [{i}/{n}, {n - i} left] {name}"
    if r["ok"]:
        echo(f"{head}: held-out weighted RMS {r['eval'].rms:.3g} (fit {r['time_s']:.1f} s)")
    else:
        echo(f"{head}: fit failed ({r['error'][:80]})")


def _start_params(base_params, effect_names):
    changes = {}
    for e in effect_names:
        changes.update(CANDIDATES[e].start)
    return base_params.replace(**changes)


def _expected_cost(effect, last_time):
    """Sort key of a candidate fit, longest first: its previous round's time, else its
    size (parameters it adds, the hysteresis states)."""
    cd = CANDIDATES[effect]
    return -(last_time.get(effect) or (len(cd.free) + 2 * cd.hysteresis) * 1e-3)


def forward_selection(case, baseline, candidates, jobs=None, max_effects=3, echo=print,
                      t_begin=None, blas_threads=1):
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
    echo = echo or None
    t_begin = t_begin or time.perf_counter()
    current, selected, rounds, last, failed = baseline, [], [], {}, {}
    remaining, times, round_times, fit_times = list(candidates), {}, [], []
    with CandidatePool(case, min(jobs, len(remaining)), blas_threads) as pool:
        while remaining and len(selected) < max_effects:
            t_round = time.perf_counter()
            tasks = {}
            nuis = current.fit.extra.get("x0_offsets")
            nuis_vec = (np.concatenate([nuis[e] for e in nuis]) if nuis else None)
            for e in sorted(remaining, key=lambda e: _expected_cost(e, times)):
                free = current.free + [n for n in CANDIDATES[e].free if n not in current.free]
                hyst = current.hysteresis or CANDIDATES[e].hysteresis
                tasks[e] = (free, _start_params(current.params, [e]), hyst, nuis_vec,
                            scales_of(current.effects + [e]), current.eval)
            label = f"round {len(rounds) + 1}"
            if echo:
                echo(f"  [{time.perf_counter() - t_begin:6.1f} s] {label}: fitting "
                     f"{len(tasks)} candidate(s) on top of "
                     f"{' + '.join(['baseline'] + current.effects)}, {pool.jobs} process(es)")
            res = pool.run(tasks, echo, label, t_begin)
            scores = {}
            for e in tasks:  # in a fixed order, whichever finished first
                r = res[e]
                times[e] = r["time_s"]
                if not r["ok"]:
                    failed[e] = r["error"]
                    continue
                m = Model(current.effects + [e], tasks[e][0], r["fit"], r["eval"],
                          current.n_train, current.k - len(current.free))
                scores[e] = (compare(current, m, e), m)
            order = sorted(scores, key=lambda e: scores[e][0]["holdout_delta_bic"])
            rounds.append([scores[e][0] for e in order])
            round_times.append(time.perf_counter() - t_round)
            fit_times.append({e: res[e]["time_s"] for e in tasks})
            for e in order:
                last[e] = scores[e][0]
            best = next((e for e in order if scores[e][0]["significant"]), None)
            if best is None:
                if echo:
                    echo(f"  [{time.perf_counter() - t_begin:6.1f} s] {label}: no further "
                         f"effect significant ({round_times[-1]:.1f} s)")
                break
            if echo:
                sc = scores[best][0]
                echo(f"  [{time.perf_counter() - t_begin:6.1f} s] {label}: adding {best} "
                     f"(held-out weighted RMS x{1 / sc['improvement']:.3g}, training BIC "
                     f"{sc['train_delta_bic']:+.1f}; {round_times[-1]:.1f} s)")
            selected.append(best)
            current = scores[best][1]
            remaining.remove(best)
            last[best] = scores[best][0]
    rest = sorted((e for e in last if e not in selected),
                  key=lambda e: last[e]["holdout_delta_bic"])
    for e in selected:  # the values in the model with every selected effect
        last[e]["final_values"] = [float(v) for v in CANDIDATES[e].effect_values(current.params)]
    ranking = [last[e] for e in selected] + [last[e] for e in rest]
    return {"ranking": ranking, "rounds": rounds, "selected": selected, "final": current,
            "failed": failed, "round_times_s": round_times, "fit_times_s": fit_times}
