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

import casadi as ca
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
    """Numeric ``z -> r`` and ``z -> dr/dz`` for the datasets combined, and the labels."""
    parts = [ds.residual_functions(problem) for ds in datasets]
    labels = []
    for ds, (_, _, lab) in zip(datasets, parts):
        labels += [(ds.name,) + tuple(x) for x in lab]

    def r(z):
        return np.concatenate([f(z) for f, _, _ in parts])

    def jac(z):
        return np.vstack([j(z) for _, j, _ in parts])

    return r, jac, labels


def _starts(problem, n_starts, rng, spread):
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
    return out


def fit(datasets, nominal, free, n_starts=5, seed=0, spread=0.3, max_nfev=60,
        progress=print, tol=1e-10):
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

    Returns
    -------
    FitResult

    Raises
    ------
    SolverError
        No start converged; the message lists every start's status.
    """
    t_begin = time.perf_counter()
    problem = FreeParameters(list(free), nominal)
    rfun, jfun, labels = residual_functions(datasets, problem)
    if len(labels) < len(free):
        raise SolverError(f"{len(labels)} measured values cannot determine {len(free)} "
                          f"free parameters ({', '.join(free)})")
    rng = np.random.default_rng(seed)
    results = []
    for k, z0 in enumerate(_starts(problem, n_starts, rng, spread)):
        t0 = time.perf_counter()
        try:
            sol = least_squares(rfun, z0, jac=jfun,
                                bounds=(problem.lower, problem.upper), method="trf",
                                xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev,
                                x_scale=1.0)
            rec = {"start": k, "cost": float(2 * sol.cost), "status": int(sol.status),
                   "message": sol.message, "nfev": int(sol.nfev), "z": sol.x,
                   "converged": bool(sol.status > 0), "time_s": time.perf_counter() - t0}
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
    r = rfun(z)
    jac = jfun(z)
    fitted = problem.params_of(z)
    unc = analyze(jac, r, problem.names, problem.scale, z * problem.scale)
    starts = [{k: (v if k != "z" else None) for k, v in rec.items() if k != "z"}
              for rec in results]
    return FitResult(fitted, problem.names, float(r @ r), best["status"], best["message"],
                     starts, n_best, unc, labels, r, time.perf_counter() - t_begin,
                     sum(x["nfev"] for x in results))
