"""Refit Table 3 (all 15 experiments): exact CasADi derivatives vs finite differences.

Usage: ``python benchmarks/bench_identification.py``

All runs minimise the same weighted residual (the same CasADi simulation, the default free
set, one start from the built-in parameters) with ``scipy.optimize.least_squares``
(``trf``, same tolerances and bounds): once with the CasADi Jacobian (what ``pam identify``
does), then with finite differences in each configuration of :data:`FD_VARIANTS`, in the
same run. Prints JSON with the times, evaluation counts, final costs and the ratio against
the best finite-difference configuration.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from identification import SteadyData, fit, resolve_free  # noqa: E402
from identification.fit import _starts, residual_functions  # noqa: E402
from identification.problem import FreeParameters  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.data import load_steady_table  # noqa: E402
from pam_casadi.paths import data_file  # noqa: E402

#: Finite-difference configurations of ``least_squares`` a competent user would try on a
#: residual computed by an adaptive integrator: scipy's default step, a step well above the
#: integrator's noise (rtol 1e-8 -> relative steps of 1e-5 and 1e-4), and central differences.
FD_VARIANTS = {
    "2-point, default step": {"jac": "2-point"},
    "2-point, diff_step 1e-5": {"jac": "2-point", "diff_step": 1e-5},
    "2-point, diff_step 1e-4": {"jac": "2-point", "diff_step": 1e-4},
    "3-point, diff_step 1e-4": {"jac": "3-point", "diff_step": 1e-4},
}


def finite_differences(rfun, z0, problem, options):
    """One ``least_squares`` run with finite differences; its time, cost and counts."""
    t0 = time.perf_counter()
    fd = least_squares(rfun, z0, bounds=(problem.lower, problem.upper), method="trf",
                       xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=60 * 10, **options)
    return {"time_s": time.perf_counter() - t0, "cost": float(2 * fd.cost), "nfev": int(fd.nfev),
            "njev": int(fd.njev), "status": int(fd.status), "options": options}


def main():
    params = default_parameters()
    table = load_steady_table(data_file("table3_measured.csv"))
    data = [SteadyData(table, np.arange(15))]
    free = resolve_free()
    fit(data, params, free, n_starts=1)  # warm-up: builds the functions
    t0 = time.perf_counter()
    exact = fit(data, params, free, n_starts=1)
    t_exact = time.perf_counter() - t0

    problem = FreeParameters(free, params)
    rfun, _, _, _ = residual_functions(data, problem)
    z0 = _starts(problem, 1, np.random.default_rng(0), 0.3)[0]  # the same start as ours
    fd = {name: finite_differences(rfun, z0, problem, opts)
          for name, opts in FD_VARIANTS.items()}
    # the peer's figure: the fastest configuration that reaches our optimum (cost within
    # 1 %), else the one with the lowest cost
    reached = [n for n, r in fd.items() if r["cost"] <= 1.01 * exact.cost]
    best = min(reached, key=lambda n: fd[n]["time_s"]) if reached else \
        min(fd, key=lambda n: fd[n]["cost"])
    out = {"experiments": 15, "free": free,
           "exact": {"time_s": t_exact, "cost": exact.cost, "nfev": exact.nfev},
           "finite_differences": fd, "best_finite_differences": best,
           "best_reaches_our_optimum": bool(reached),
           "speedup_vs_best": fd[best]["time_s"] / t_exact}
    for name, r in fd.items():
        print(f"{name:26s} {r['time_s']:6.2f} s  cost {r['cost']:9.4g}  ({r['nfev']} evaluations)",
              file=sys.stderr)
    print(f"exact derivatives {t_exact:.2f} s, cost {exact.cost:.4g}; the best finite "
          f"differences ({best}) take {out['speedup_vs_best']:.2f}x that time", file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
