"""Least-squares refit of named parameters with exact CasADi derivatives.

Single shooting: each experiment is simulated from its own initial state with its own valve
sequence (CVODES, forward sensitivities; steady states through the settling rootfinder).
The minimiser is scipy's bounded trust-region reflective least squares (``method='trf'``)
fed with the CasADi Jacobian: a Gauss-Newton method with a trust region, bounds on every
parameter. Several starts (the nominal values and seeded perturbations) are run and the
report says how many reached the best optimum.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from pam_casadi.errors import InputError, SolverError
from pam_casadi.params import ParameterSet
from pam_casadi.progress import progress, shows_bar
from pam_casadi.results import JsonResult

from ._typing import Dataset, FloatArray, JacobianFunction, Label, ResidualFunction
from .problem import FreeParameters
from .uncertainty import analyze

#: how often a fit with a free valve delay is rebuilt around the delay it found
MAX_REBUILDS = 4

_log = logging.getLogger(__name__)


@dataclass
class FitSettings:
    """How :func:`fit` minimises (checked by :meth:`validate` on use).

    Attributes
    ----------
    n_starts : int
        Starts: the nominal point and ``n_starts - 1`` seeded perturbations (>= 1).
    seed : int
        Seed of the start perturbations.
    spread : float
        Relative size of the start perturbations (>= 0).
    max_nfev : int
        Residual evaluations per start (>= 1).
    tol : float
        ``xtol``, ``ftol`` and ``gtol`` of the trust-region solver (> 0).
    method : {"single", "multiple"}
        Single shooting, or multiple shooting for trace data (:mod:`.multiple_shooting`):
        its optimum then starts a single-shooting polish, which also gives the
        uncertainty analysis.
    ms_interval : float
        Multiple-shooting interval [s] (> 0).
    accept_max_nfev : bool
        Take a start that used up ``max_nfev`` as a result (an estimate good enough for its
        purpose, e.g. held-out initial states) instead of failing.
    """

    n_starts: int = 5
    seed: int = 0
    spread: float = 0.3
    max_nfev: int = 60
    tol: float = 1e-10
    method: str = "single"
    ms_interval: float = 0.1
    accept_max_nfev: bool = False

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> FitSettings:
        """Raise ``ValueError`` naming the first setting out of its range."""
        checks = [("n_starts", self.n_starts >= 1), ("max_nfev", self.max_nfev >= 1),
                  ("spread", self.spread >= 0), ("tol", self.tol > 0),
                  ("ms_interval", self.ms_interval > 0),
                  ("method", self.method in ("single", "multiple"))]
        for name, ok in checks:
            if not ok:
                raise InputError(f"FitSettings.{name} = {getattr(self, name)!r} is out of "
                                 "range (see the FitSettings docstring)")
        return self

    def replace(self, **changes: Any) -> FitSettings:
        """A copy with some settings changed (validated)."""
        return dataclasses.replace(self, **changes).validate()


@dataclass
class FitResult(JsonResult):
    """The outcome of :func:`fit`.

    Attributes
    ----------
    params : ParameterSet
        The nominal set with the free parameters at the best optimum.
    free : list of str
    cost : float
        Weighted sum of squared residuals at the optimum.
    status, message :
        The best start's solver status and message (status 0: evaluations used up).
    starts : list of dict
        Every start's cost, status, message, evaluations and time.
    n_at_best : int
        Starts that reached the best cost (within 1e-4 relative).
    uncertainty : dict
        :func:`.uncertainty.analyze` of the model parameters; ``nuisance`` apart.
    labels : list of tuple
        ``(dataset, unit, column)`` of each residual.
    residual : numpy.ndarray
    time_s : float
    nfev : int
    extra : dict
        ``x0_offsets`` (experiment -> fitted scaled initial-state offsets),
        ``multiple_shooting`` (its statistics, or None), ``jacobian`` (of the weighted
        residuals at the optimum, in the fit's scaled variables) and ``columns`` (its
        columns: the free parameters, then the nuisance ``experiment:state`` ones).
    """

    params: ParameterSet
    free: list[str]
    cost: float
    status: int
    message: str
    starts: list[dict[str, Any]]
    n_at_best: int
    uncertainty: dict[str, Any]
    labels: list[Label]
    residual: FloatArray
    time_s: float
    nfev: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The fit's outcome in JSON types (free set, cost, status, every start); the
        parameters and their uncertainty are :attr:`uncertainty`."""
        return {"free": self.free, "cost": self.cost, "status": self.status,
                "message": self.message, "n_starts": len(self.starts),
                "n_at_best": self.n_at_best, "starts": self.starts, "time_s": self.time_s}


def residual_functions(datasets: Sequence[Dataset], problem: FreeParameters) -> tuple[
        Callable[[FloatArray], FloatArray], Callable[[FloatArray], FloatArray], list[Label],
        int]:
    """Numeric ``z -> r`` and ``z -> dr/dz`` for the datasets combined, and the labels.

    ``z`` holds the scaled model parameters first, then each dataset's nuisance
    parameters (initial states of trace experiments).
    """
    n = len(problem.names)
    parts: list[tuple[ResidualFunction, JacobianFunction]] = []
    slices: list[slice] = []
    labels: list[Label] = []
    start = n
    for ds in datasets:
        rf, jf, lab = ds.residual_functions(problem)
        k = len(ds.nuisance_names())
        parts.append((rf, jf))
        slices.append(slice(start, start + k))
        start += k
        labels += [(ds.name,) + tuple(x) for x in lab]
    n_total = start

    def r(z: FloatArray) -> FloatArray:
        return np.concatenate([rf(z[:n], z[sl]) for (rf, _), sl in zip(parts, slices)])

    def jac(z: FloatArray) -> FloatArray:
        rows = []
        for (_, jf), sl in zip(parts, slices):
            jm, jn = jf(z[:n], z[sl])
            block = np.zeros((jm.shape[0], n_total))
            block[:, :n] = jm
            block[:, sl] = jn
            rows.append(block)
        return np.vstack(rows)

    return r, jac, labels, n_total


def _starts(problem: FreeParameters, n_starts: int, rng: np.random.Generator, spread: float,
            n_nuisance: int = 0, nuisance_start: ArrayLike | None = None) -> list[FloatArray]:
    """The nominal start (just inside the bounds) and ``n_starts - 1`` perturbations of it,
    each followed by the nuisance start."""
    lo, hi = problem.lower, problem.upper
    span = np.where(np.isfinite(hi - lo), hi - lo, 2.0)
    inner_lo = np.where(np.isfinite(lo), lo + 1e-6 * span, -np.inf)
    inner_hi = np.where(np.isfinite(hi), hi - 1e-6 * span, np.inf)
    z0 = np.clip(problem.z_of(problem.nominal), inner_lo, inner_hi)
    out = [z0]
    for _ in range(n_starts - 1):
        z = np.where(z0 != 0, z0 * (1 + spread * rng.standard_normal(z0.size)),
                     spread * rng.standard_normal(z0.size))
        out.append(np.clip(z, inner_lo, inner_hi))
    zn = np.zeros(n_nuisance) if nuisance_start is None else np.asarray(nuisance_start, float)
    return [np.r_[z, zn] for z in out]


@dataclass
class _Problem:
    """One fit's residual functions, bounds and names (built once per fit)."""

    free: FreeParameters
    rfun: Callable[[FloatArray], FloatArray]
    jfun: Callable[[FloatArray], FloatArray]
    labels: list[Label]
    n_total: int
    nuisance: list[str]

    @property
    def n_model(self) -> int:
        """Number of model (not nuisance) parameters."""
        return len(self.free.names)

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds of every scaled unknown (nuisances unbounded)."""
        pad = np.full(self.n_total - self.n_model, np.inf)
        return np.r_[self.free.lower, -pad], np.r_[self.free.upper, pad]


def _problem(datasets: Sequence[Dataset], nominal: ParameterSet, free: Sequence[str],
             scales: Mapping[str, float] | None) -> _Problem:
    problem = FreeParameters(list(free), nominal, scales)
    rfun, jfun, labels, n_total = residual_functions(datasets, problem)
    if len(labels) < n_total:
        raise SolverError(f"{len(labels)} measured values cannot determine {len(free)} "
                          f"free parameters ({', '.join(free)})")
    nuisance = [n for ds in datasets for n in ds.nuisance_names()]
    return _Problem(problem, rfun, jfun, labels, n_total, nuisance)


def _start_points(pb: _Problem, datasets: Sequence[Dataset], nominal: ParameterSet,
                  settings: FitSettings, nuisance_start: ArrayLike | None,
                  log_level: int) -> tuple[list[FloatArray], dict[str, Any] | None]:
    """The starts of the trust-region solver, and the multiple-shooting statistics."""
    n_nuis = pb.n_total - pb.n_model
    if settings.method == "multiple":
        from .multiple_shooting import multiple_shooting_fit
        z_ms, ms_stats = multiple_shooting_fit(datasets, nominal, pb.free.names,
                                               settings.ms_interval, log_level=log_level)
        return [np.r_[np.clip(z_ms, pb.free.lower, pb.free.upper), np.zeros(n_nuis)]], ms_stats
    rng = np.random.default_rng(settings.seed)
    return _starts(pb.free, settings.n_starts, rng, settings.spread, n_nuis,
                   nuisance_start), None


def _solve_from(pb: _Problem, k: int, z0: FloatArray, settings: FitSettings
                ) -> dict[str, Any]:
    """One start of the trust-region solver: a record of its outcome."""
    t0 = time.perf_counter()
    tol = settings.tol
    try:
        sol = least_squares(pb.rfun, z0, jac=pb.jfun, bounds=pb.bounds(), method="trf",
                            xtol=tol, ftol=tol, gtol=tol, max_nfev=settings.max_nfev,
                            x_scale=1.0)
        converged = sol.status > 0 or (settings.accept_max_nfev and sol.status == 0)
        return {"start": k, "cost": float(2 * sol.cost), "status": int(sol.status),
                "message": sol.message, "nfev": int(sol.nfev), "z": sol.x,
                "converged": bool(converged), "time_s": time.perf_counter() - t0,
                "at_z": (sol.fun, sol.jac)}  # r and J at z: the solver's last evaluation
    except RuntimeError as e:  # CasADi integrator or rootfinder failure
        return {"start": k, "cost": np.inf, "status": -10, "converged": False,
                "message": "simulation failed: " + str(e).splitlines()[-1][:200],
                "nfev": 0, "z": z0, "time_s": time.perf_counter() - t0}


def _run_starts(pb: _Problem, starts: Sequence[FloatArray], settings: FitSettings,
                log_level: int) -> list[dict[str, Any]]:
    """Every start in turn, each logged; only the best start keeps its r and J."""
    results: list[dict[str, Any]] = []
    numbered: Iterable[tuple[int, FloatArray]] = enumerate(starts)
    if log_level >= logging.INFO and shows_bar(_log):  # off a terminal each start is a record
        numbered = progress(numbered, total=len(starts), desc="fit starts", logger=_log,
                            unit="start")
    for k, z0 in numbered:
        rec = _solve_from(pb, k, z0, settings)
        results.append(rec)
        keep = min((r for r in results if "at_z" in r), key=lambda r: r["cost"], default=None)
        for r in results:  # only the best start's r and J are kept (memory)
            if r is not keep:
                r.pop("at_z", None)
        _log.log(log_level, f"  start {k + 1}/{len(starts)}: cost {rec['cost']:.6g} "
                 f"({rec['message'][:60]}, {rec['nfev']} evaluations, {rec['time_s']:.2f} s)")
    return results


def _best(results: Sequence[dict[str, Any]], settings: FitSettings
          ) -> tuple[dict[str, Any], int]:
    """The best converged start and how many reached it; SolverError if none converged."""
    ok = [r for r in results if r["converged"]]
    if not ok:
        tried = "; ".join(f"start {r['start'] + 1}: status {r['status']}, {r['message']}"
                          for r in results)
        raise SolverError(f"fit did not converge from any of {len(results)} starts "
                          f"(trust-region least squares, max {settings.max_nfev} evaluations "
                          f"each): {tried}")
    best = min(ok, key=lambda r: r["cost"])
    # same optimum: cost within 1e-4 relative (the trust region stops on xtol, not on an
    # exact cost)
    n_best = sum(1 for r in ok if r["cost"] <= best["cost"] * (1 + 1e-4) + 1e-9)
    return best, n_best


def _delay_moved(pb: _Problem, z: FloatArray, datasets: Sequence[Dataset],
                 nominal: ParameterSet) -> bool:
    """Whether a free valve delay moved a switch across a sample (graphs then inexact)."""
    if "valve_delay_s" not in pb.free.names:
        return False
    d_fit = pb.free.params_of(z[:pb.n_model])["valve_delay_s"]
    return not all(ds.same_structure(nominal["valve_delay_s"], d_fit) for ds in datasets)


def _result(pb: _Problem, datasets: Sequence[Dataset], results: Sequence[dict[str, Any]],
            best: dict[str, Any], n_best: int, ms_stats: dict[str, Any] | None,
            t_begin: float) -> FitResult:
    """Package the optimum: fitted set, uncertainty, nuisance offsets per experiment."""
    z, n_model = best["z"], pb.n_model
    # the solver's own r and J at z when it kept them (the same numbers, not recomputed)
    r, jac = best["at_z"] if "at_z" in best else (pb.rfun(z), pb.jfun(z))
    unc = analyze(jac, r, pb.free.names + pb.nuisance,
                  np.r_[pb.free.scale, np.ones(pb.n_total - n_model)],
                  np.r_[z[:n_model] * pb.free.scale, z[n_model:]])
    # nuisance parameters are reported apart from the model's (scaled units)
    unc["nuisance"] = {n: unc["parameters"].pop(n) for n in pb.nuisance}
    unc["undetermined"] = [n for n in unc["undetermined"] if n not in pb.nuisance]
    unc["correlation"] = [row[:n_model] for row in unc["correlation"][:n_model]]
    starts = [{k: v for k, v in rec.items() if k not in ("z", "at_z")} for rec in results]
    # grouped by the unit before ":" (traces: three per experiment)
    x0_offsets: dict[str, list[float]] = {}
    for ds in datasets:
        for nm in ds.nuisance_names():
            x0_offsets.setdefault(nm.split(":")[0], []).append(unc["nuisance"][nm]["value"])
    return FitResult(pb.free.params_of(z[:n_model]), pb.free.names, float(r @ r),
                     best["status"], best["message"], starts, n_best, unc, pb.labels, r,
                     time.perf_counter() - t_begin, sum(x["nfev"] for x in results),
                     {"x0_offsets": x0_offsets, "multiple_shooting": ms_stats,
                      "jacobian": np.asarray(jac), "columns": pb.free.names + pb.nuisance,
                      "scales": np.asarray(pb.free.scale, float)})


def fit(datasets: Sequence[Dataset], nominal: ParameterSet, free: Sequence[str],
        settings: FitSettings | None = None, log_level: int = logging.INFO,
        nuisance_start: ArrayLike | None = None, scales: Mapping[str, float] | None = None,
        _rebuilds: int = 0, **overrides: Any) -> FitResult:
    """Fit ``free`` parameters of ``nominal`` to the datasets.

    Parameters
    ----------
    datasets : list of SteadyData / TraceData
    nominal : ParameterSet
        Start values and every fixed value.
    free : list of str
    settings : FitSettings, optional
        How to minimise (default ``FitSettings()``).
    log_level : int
        Level of the fit's log records (one per start; :data:`logging.DEBUG` for a fit
        nested in a larger job, whose own records stay at INFO).
    nuisance_start : array_like, optional
        Start of the nuisance parameters (default zeros), e.g. a previous fit's.
    scales : dict, optional
        Typical magnitudes of free parameters whose nominal value is no guide (an effect
        that starts near zero); the fit works in ``value / scale``.
    **overrides
        Fields of :class:`FitSettings` to change (``n_starts=1``, ``max_nfev=40``, ...).

    A free valve delay moves valve switches across samples; the trace graphs are exact
    only near the delay they were built at, so the fit is repeated around the new delay
    (at most :data:`MAX_REBUILDS` times) until no switch crosses a sample.

    Returns
    -------
    FitResult

    Raises
    ------
    SolverError
        No start converged; the message lists every start's status.
    """
    settings = (settings or FitSettings()).replace(**overrides)
    t_begin = time.perf_counter()
    pb = _problem(datasets, nominal, free, scales)
    starts, ms_stats = _start_points(pb, datasets, nominal, settings, nuisance_start,
                                     log_level)
    results = _run_starts(pb, starts, settings, log_level)
    best, n_best = _best(results, settings)
    z = best["z"]
    if _rebuilds < MAX_REBUILDS and _delay_moved(pb, z, datasets, nominal):
        moved = pb.free.params_of(z[:pb.n_model])["valve_delay_s"] - nominal["valve_delay_s"]
        _log.log(log_level, f"  valve delay moved {1e3 * moved:+.2f} ms: rebuilding the trace "
                 "graphs around it and refitting")
        again = fit(datasets, pb.free.params_of(z[:pb.n_model]), free,
                    settings.replace(n_starts=1, method="single"), log_level, z[pb.n_model:],
                    scales, _rebuilds + 1)
        again.time_s = time.perf_counter() - t_begin
        again.nfev += sum(x["nfev"] for x in results)
        return again
    return _result(pb, datasets, results, best, n_best, ms_stats, t_begin)
