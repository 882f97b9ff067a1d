"""Time one ``pam_step`` call from C (the exported example's timing loop).

Usage: ``python benchmarks/bench_export.py [--calls N] [--cflags "-O2"]``

For 1 and 10 RK4 sub-steps: exports the C code, builds it with ``make`` (CFLAGS as given,
default -O2), runs ``example_main --bench N`` and reads ``us_per_step``. Baseline in the same
run: the same CasADi function called from Python (CasADi's virtual machine, one call per
step, the way a Python loop would use it), so the ratio says what the export buys.
Prints JSON.
"""
import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_casadi import default_parameters, initial_state  # noqa: E402
from pam_casadi.export import export_c, model_functions  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2_000_000)
    ap.add_argument("--cflags", default="-O2")
    args = ap.parse_args(argv)
    params = default_parameters()
    result = {"cflags": args.cflags, "calls": args.calls, "substeps": {}}
    for sub in (1, 10):
        with tempfile.TemporaryDirectory() as d:
            export_c(d, params, substeps=sub)
            t0 = time.perf_counter()
            subprocess.run(["make", "-s", "-C", d, f"CFLAGS={args.cflags}"], check=True)
            build_s = time.perf_counter() - t0
            out = subprocess.run([f"{d}/example_main", "--bench", str(args.calls)],
                                 capture_output=True, text=True, check=True).stdout
        c_us = float(re.search(r"us_per_step=(\S+)", out).group(1))
        step = [f for f in model_functions(params, substeps=sub) if f.name() == "pam_step"][0]
        x, u, pv = initial_state(params), np.array([0.0, -1.0]), params.vector()
        n = 20000
        t0 = time.perf_counter()
        for _ in range(n):
            step(x, u, pv, 1e-4)
        py_us = 1e6 * (time.perf_counter() - t0) / n
        result["substeps"][str(sub)] = {"c_us_per_step": c_us, "python_casadi_us_per_step": py_us,
                                        "speedup": py_us / c_us, "build_s": build_s}
        print(f"substeps={sub:2d}: C {c_us:.3f} us/step, CasADi from Python {py_us:.2f} us/step "
              f"(x{py_us / c_us:.0f}), build {build_s:.1f} s", file=sys.stderr)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
