"""Time one 2 s experiment with each integrator against the independent scipy baseline.

Usage: ``python benchmarks/bench_simulation.py [--repeat N] [--no-jit] [--out FILE]``

Prints JSON: per method the median wall time of one 2 s simulation (the paper's T0 = 0.5 s
exhaust pulse, outputs every 1 ms and every 10 ms), and its ratio to the baseline measured
in the same run: ``benchmarks/scipy_reference.py`` (plain numpy right-hand side, the same
equations written separately) integrated by ``scipy.integrate.solve_ivp`` at the same
tolerances on the same output grid. Build time (CasADi integrator construction, JIT
compilation) is reported separately and is not in the per-experiment time.
"""
import argparse
import json
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runnable as a plain script

from benchmarks.scipy_reference import ReferenceModel  # noqa: E402
from pam_casadi import Simulator, ValveSchedule, default_parameters, initial_state  # noqa: E402

SCIPY_METHODS = ("LSODA", "RK45", "DOP853")


def timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--no-jit", action="store_true", help="skip the JIT-compiled RK4")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)

    params = default_parameters()
    x0 = initial_state(params)
    sched = ValveSchedule.pulse(0.5)
    t_end = 2.0
    ref = ReferenceModel(params.to_dict())
    result = {"experiment": "exhaust muscle 2 for 0.5 s, 2 s simulated", "repeat": args.repeat,
              "methods": {}, "baseline": {}}
    for dt_out in (1e-3, 1e-2):
        grid = np.round(np.arange(0, t_end + dt_out / 2, dt_out), 12)
        key = f"dt_out={dt_out:g}"
        base_t = {}
        # the methods a competent solve_ivp user would try on a smooth, non-stiff problem at
        # rtol 1e-8 (the high-order DOP853 is the usual pick for tight tolerances); the
        # fastest of them is the baseline
        for m in SCIPY_METHODS:
            def run(m=m, grid=grid):
                return ref.simulate(sched.segments(t_end), x0, grid, method=m, rtol=1e-8,
                                    atol=1e-6)
            base_t[m], xr = timed(run, max(3, args.repeat // 4))
        baseline = min(base_t.values())
        result["baseline"][key] = {"solve_ivp_s": base_t, "fastest_s": baseline}
        configs = [("cvodes", {}), ("idas", {}), ("rk4", {})]
        if not args.no_jit and shutil.which("gcc"):
            configs.append(("cvodes", {"jit": True}))
        if not args.no_jit and shutil.which("gcc"):
            configs.append(("rk4", {"jit": True}))
        for method, opts in configs:
            name = method + ("_jit" if opts.get("jit") else "") + f" ({key})"
            sim = Simulator(method, dt_out=dt_out, **opts)
            t0 = time.perf_counter()
            sim.simulate(sched, t_end, x0, params)  # builds and caches the functions
            build = time.perf_counter() - t0
            rep = args.repeat if method != "rk4" or opts else max(3, args.repeat // 5)
            t, tr = timed(lambda sim=sim: sim.simulate(sched, t_end, x0, params), rep)
            err = float(np.max(np.abs(np.degrees(tr.x[0] - xr[0]))))
            result["methods"][name] = {"time_s": t, "build_s": build,
                                       "speedup_vs_scipy": baseline / t,
                                       "max_theta_diff_vs_scipy_deg": err}
            print(f"{name:28s} {1e3 * t:8.3f} ms   x{baseline / t:6.1f} vs scipy "
                  f"({1e3 * baseline:.2f} ms)   build {build:.2f} s", file=sys.stderr)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
