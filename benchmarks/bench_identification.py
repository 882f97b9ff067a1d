"""Refit Table 3 (all 15 experiments): exact CasADi derivatives vs finite differences.

Usage: ``python benchmarks/bench_identification.py``

Both runs minimise the same weighted residual (the same CasADi simulation, the default free
set, one start from the built-in parameters) with ``scipy.optimize.least_squares``
(``trf``, same tolerances and bounds): once with the CasADi Jacobian (what ``pam identify``
does), once with ``jac='2-point'`` finite differences, in the same run. Prints JSON with the
times, evaluation counts, final costs and the ratio.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from identification import SteadyData, fit, resolve_free  # noqa: E402
from identification.fit import residual_functions, _starts  # noqa: E402
from identification.problem import FreeParameters  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.data import load_steady_table  # noqa: E402
from pam_casadi.paths import data_file  # noqa: E402


def main():
    params = default_parameters()
    table = load_steady_table(data_file("table3_measured.csv"))
    data = [SteadyData(table, np.arange(15))]
    free = resolve_free()
    fit(data, params, free, n_starts=1, progress=None)  # warm-up: builds the functions
    t0 = time.perf_counter()
    exact = fit(data, params, free, n_starts=1, progress=None)
    t_exact = time.perf_counter() - t0

    problem = FreeParameters(free, params)
    rfun, _, _, _ = residual_functions(data, problem)
    z0 = _starts(problem, 1, np.random.default_rng(0), 0.3)[0]
    t0 = time.perf_counter()
    fd = least_squares(rfun, z0, jac="2-point", bounds=(problem.lower, problem.upper),
                       method="trf", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=60 * 10)
    t_fd = time.perf_counter() - t0
    out = {"experiments": 15, "free": free,
           "exact": {"time_s": t_exact, "cost": exact.cost, "nfev": exact.nfev},
           "finite_differences": {"time_s": t_fd, "cost": float(2 * fd.cost),
                                  "nfev": int(fd.nfev), "njev": int(fd.njev),
                                  "status": int(fd.status)},
           "speedup": t_fd / t_exact}
    print(f"exact derivatives {t_exact:.2f} s, finite differences {t_fd:.2f} s: "
          f"x{t_fd / t_exact:.1f}", file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
