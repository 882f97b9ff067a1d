"""Least-squares refit of named parameters with exact CasADi derivatives.

Single shooting: each experiment is simulated from its own initial state with its own valve
sequence (CVODES, forward sensitivities; steady states through the settling rootfinder).
The minimiser is scipy's bounded trust-region reflective least squares (``method='trf'``)
fed with the CasADi Jacobian: a Gauss-Newton method with a trust region, bounds on every
parameter. Several starts (the nominal values and seeded perturbations) are run and the
report says how many reached the best optimum.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from pam_casadi.errors import SolverError

from .problem import FreeParameters
from .uncertainty import analyze


@dataclass
class FitResult:
    params: object
    free: list
    cost: float
    status: int
    message: str
    starts: list
    n_at_best: int
    uncertainty: dict
    labels: list
    residual: np.ndarray
    time_s: float
    nfev: int = 0
    extra: dict = field(default_factory=dict)

    def summary(self):
        return {"free": self.free, "cost": self.cost, "status": self.status,
                "message": self.message, "n_starts": len(self.starts),
                "n_at_best": self.n_at_best, "starts": self.starts, "time_s": self.time_s}


def residual_functions(datasets, problem):
    """Numeric ``z -> r`` and ``z -> dr/dz`` for the datasets combined, and the labels.

    ``z`` holds the scaled model parameters first, then each dataset's nuisance
    parameters (initial states of trace experiments).
    """
    n = len(problem.names)
    parts, slices, labels, start = [], [], [], n
    for ds in datasets:
        rf, jf, lab = ds.residual_functions(problem)
        k = len(ds.nuisance_names())
        parts.append((rf, jf))
        slices.append(slice(start, start + k))
        start += k
        labels += [(ds.name,) + tuple(x) for x in lab]
    n_total = start

    def r(z):
        return np.concatenate([rf(z[:n], z[sl]) for (rf, _), sl in zip(parts, slices)])

    def jac(z):
        rows = []
        for (_, jf), sl in zip(parts, slices):
            jm, jn = jf(z[:n], z[sl])
            block = np.zeros((jm.shape[0], n_total))
            block[:, :n] = jm
            block[:, sl] = jn
            rows.append(block)
        return np.vstack(rows)

    return r, jac, labels, n_total


def _starts(problem, n_starts, rng, spread, n_nuisance=0, nuisance_start=None):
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


def fit(datasets, nominal, free, n_starts=5, seed=0, spread=0.3, max_nfev=60,
        progress=print, tol=1e-10, method="single", ms_interval=0.1, nuisance_start=None,
        accept_max_nfev=False, scales=None, _rebuilds=0):
    """Fit ``free`` parameters of ``nominal`` to the datasets.

    Parameters
    ----------
    datasets : list of SteadyData / TraceData
    nominal : ParameterSet
        Start values and every fixed value.
    free : list of str
    n_starts : int
        Starts: the nominal point and ``n_starts - 1`` seeded perturbations.
    spread : float
        Relative size of the start perturbations.
    method : {"single", "multiple"}
        Single shooting (default), or multiple shooting for trace data
        (:mod:`.multiple_shooting`): its optimum then starts a single-shooting polish, which
        also gives the uncertainty analysis.
    nuisance_start : array_like, optional
        Start of the nuisance parameters (default zeros), e.g. a previous fit's.
    scales : dict, optional
        Typical magnitudes of free parameters whose nominal value is no guide (an effect
        that starts near zero); the fit works in ``value / scale``.
    accept_max_nfev : bool
        Take a start that used up ``max_nfev`` as a result (an estimate good enough for
        its purpose, e.g. held-out initial states) instead of failing.

    A free valve delay moves valve switches across samples; the trace graphs are exact
    only near the delay they were built at, so the fit is repeated around the new delay
    (at most 4 times) until no switch crosses a sample.

    Returns
    -------
    FitResult

    Raises
    ------
    SolverError
        No start converged; the message lists every start's status.
    """
    t_begin = time.perf_counter()
    problem = FreeParameters(list(free), nominal, scales)
    rfun, jfun, labels, n_total = residual_functions(datasets, problem)
    n_model = len(problem.names)
    nuisance = [n for ds in datasets for n in ds.nuisance_names()]
    lower = np.r_[problem.lower, np.full(n_total - n_model, -np.inf)]
    upper = np.r_[problem.upper, np.full(n_total - n_model, np.inf)]
    if len(labels) < n_total:
        raise SolverError(f"{len(labels)} measured values cannot determine {len(free)} "
                          f"free parameters ({', '.join(free)})")
    rng = np.random.default_rng(seed)
    results = []
    starts = _starts(problem, n_starts, rng, spread, n_total - n_model, nuisance_start)
    ms_stats = None
    if method == "multiple":
        from .multiple_shooting import multiple_shooting_fit
        z_ms, ms_stats = multiple_shooting_fit(datasets, nominal, free, ms_interval,
                                               progress=progress)
        starts = [np.r_[np.clip(z_ms, problem.lower, problem.upper), np.zeros(n_total - n_model)]]
    elif method != "single":
        raise ValueError("method must be 'single' or 'multiple'")
    n_starts = len(starts)
    for k, z0 in enumerate(starts):
        t0 = time.perf_counter()
        try:
            sol = least_squares(rfun, z0, jac=jfun,
                                bounds=(lower, upper), method="trf",
                                xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev,
                                x_scale=1.0)
            rec = {"start": k, "cost": float(2 * sol.cost), "status": int(sol.status),
                   "message": sol.message, "nfev": int(sol.nfev), "z": sol.x,
                   "converged": bool(sol.status > 0 or (accept_max_nfev and sol.status == 0)),
                   "time_s": time.perf_counter() - t0}
        except RuntimeError as e:  # CasADi integrator or rootfinder failure
            rec = {"start": k, "cost": np.inf, "status": -10, "converged": False,
                   "message": "simulation failed: " + str(e).splitlines()[-1][:200],
                   "nfev": 0, "z": z0, "time_s": time.perf_counter() - t0}
        results.append(rec)
        if progress:
            progress(f"  start {k + 1}/{n_starts}: cost {rec['cost']:.6g} "
                     f"({rec['message'][:60]}, {rec['nfev']} evaluations, "
                     f"{rec['time_s']:.2f} s)")
    ok = [r for r in results if r["converged"]]
    if not ok:
        tried = "; ".join(f"start {r['start'] + 1}: status {r['status']}, {r['message']}"
                          for r in results)
        raise SolverError(f"fit did not converge from any of {n_starts} starts "
                          f"(trust-region least squares, max {max_nfev} evaluations each): "
                          f"{tried}")
    best = min(ok, key=lambda r: r["cost"])
    # same optimum: cost within 1e-4 relative (the trust region stops on xtol, not on an
    # exact cost)
    n_best = sum(1 for r in ok if r["cost"] <= best["cost"] * (1 + 1e-4) + 1e-9)
    z = best["z"]
    if "valve_delay_s" in problem.names and _rebuilds < 4:
        d_fit = problem.params_of(z[:n_model])["valve_delay_s"]
        moved = d_fit - nominal["valve_delay_s"]
        if not all(ds.same_structure(nominal["valve_delay_s"], d_fit) for ds in datasets):
            if progress:
                progress(f"  valve delay moved {1e3 * moved:+.2f} ms: rebuilding the trace "
                         "graphs around it and refitting")
            again = fit(datasets, problem.params_of(z[:n_model]), free, 1, seed, spread,
                        max_nfev, progress, tol, "single", ms_interval, z[n_model:],
                        accept_max_nfev, scales, _rebuilds + 1)
            again.time_s = time.perf_counter() - t_begin
            again.nfev += sum(x["nfev"] for x in results)
            return again
    r = rfun(z)
    jac = jfun(z)
    fitted = problem.params_of(z[:n_model])
    unc = analyze(jac, r, problem.names + nuisance,
                  np.r_[problem.scale, np.ones(n_total - n_model)],
                  np.r_[z[:n_model] * problem.scale, z[n_model:]])
    # nuisance parameters are reported apart from the model's (scaled units)
    unc["nuisance"] = {n: unc["parameters"].pop(n) for n in nuisance}
    unc["undetermined"] = [n for n in unc["undetermined"] if n not in nuisance]
    unc["correlation"] = [row[:n_model] for row in unc["correlation"][:n_model]]
    starts = [{k: (v if k != "z" else None) for k, v in rec.items() if k != "z"}
              for rec in results]
    x0_offsets = {}
    for ds in datasets:
        names = ds.nuisance_names()
        for i, nm in enumerate(names[::3]):
            exp = nm.split(":")[0]
            x0_offsets[exp] = [unc["nuisance"][names[3 * i + j]]["value"] for j in range(3)]
    return FitResult(fitted, problem.names, float(r @ r), best["status"], best["message"],
                     starts, n_best, unc, labels, r, time.perf_counter() - t_begin,
                     sum(x["nfev"] for x in results),
                     {"x0_offsets": x0_offsets, "multiple_shooting": ms_stats})
