"""Where a trace fit's Jacobian spends its time: the forward sensitivities of one CVODES
interval, with the model's right-hand side in CasADi's virtual machine (as the fits run it)
and JIT-compiled (with its forward derivatives), in the same run.

Usage: ``python3 benchmarks/bench_sensitivity_jit.py [--directions N] [--repeats R]``

A trace fit evaluates its Jacobian by forward sensitivities through every integrator call
of every experiment (:func:`pam_casadi.simulate.trace_function`): one call per run of
samples between valve switches, each with ``n_free + 3`` directions. This script times one
such call (the grid integrator of :mod:`pam_casadi.simulate`, one sample interval, the
diagnosis' tolerances 1e-6 / 1e-4, muscle 2 exhausting) nominal and with ``N`` forward
directions (default 11: eight free parameters and the three initial-state offsets), once
with the right-hand side as an SX function evaluated by the virtual machine and once
JIT-compiled by the system C compiler, derivatives included (CasADi's ``forward_options``);
it checks that both give the same sensitivities and prints the times, the ratios and the
compile time. Needs a C compiler for the second half.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

from identification.diagnosis.cases import TOLERANCES  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.actuator import build_model, initial_state  # noqa: E402

JIT = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}}
OPTIONS = {"reltol": TOLERANCES[0], "abstol": TOLERANCES[1], "max_num_steps": 100000,
           "linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}


def interval_integrator(jit: bool) -> ca.Function:
    """CVODES over one sample interval of ``dx/dtau = h f(x, u, p)`` (the fits' form)."""
    model = build_model(False, False, False, False)
    x, u = ca.SX.sym("x", model.n_x), ca.SX.sym("u", 2)
    p, h = ca.SX.sym("p", model.n_p), ca.SX.sym("h")
    pp = ca.vertcat(u, p, h)
    ode = h * model.ode(x, u, p)
    if not jit:
        return ca.integrator("vm", "cvodes", {"x": x, "p": pp, "ode": ode}, 0.0, [1.0],
                             OPTIONS)
    t, z, w = ca.SX.sym("t"), ca.SX.sym("z", 0), ca.SX.sym("u", 0)
    empty = ca.SX(0, 1)
    dae = ca.Function("pam_dae", [t, x, z, pp, w], [ode, empty, empty, empty],
                      ["t", "x", "z", "p", "u"], ["ode", "alg", "quad", "zero"],
                      {**JIT, "forward_options": JIT})
    return ca.integrator("jit", "cvodes", dae, 0.0, [1.0], OPTIONS)


def timed(f: ca.Function, args: dict, repeats: int) -> float:
    f(**args)
    t0 = time.perf_counter()
    for _ in range(repeats):
        f(**args)
    return (time.perf_counter() - t0) / repeats


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--directions", type=int, default=11)
    ap.add_argument("--repeats", type=int, default=200)
    a = ap.parse_args(argv)
    params = default_parameters()
    pv = params.vector()
    x0 = np.asarray(initial_state(params), float)
    arg = {"x0": x0, "p": np.r_[[0, -1], pv, 1e-3]}
    seeds = np.random.default_rng(0).random((x0.size, a.directions))
    out: dict = {"directions": a.directions}
    kinds = ["vm"] + (["jit"] if shutil.which("gcc") or shutil.which("cc") else [])
    sens = {}
    for kind in kinds:
        t0 = time.perf_counter()
        integ = interval_integrator(kind == "jit")
        fwd = integ.forward(a.directions)
        build = time.perf_counter() - t0
        xf = integ(**arg)["xf"]
        fargs = {**arg, "out_xf": xf, "fwd_x0": seeds,
                 "fwd_p": np.zeros((pv.size + 3, a.directions))}
        sens[kind] = np.array(fwd(**fargs)["fwd_xf"])
        out[kind] = {"build_s": build, "nominal_ms": 1e3 * timed(integ, arg, a.repeats),
                     "forward_ms": 1e3 * timed(fwd, fargs, a.repeats)}
        out[kind]["forward_over_nominal"] = out[kind]["forward_ms"] / out[kind]["nominal_ms"]
    if "jit" in out:
        out["jit_speedup_forward"] = out["vm"]["forward_ms"] / out["jit"]["forward_ms"]
        out["jit_speedup_nominal"] = out["vm"]["nominal_ms"] / out["jit"]["nominal_ms"]
        out["max_relative_difference"] = float(np.max(np.abs(sens["jit"] - sens["vm"]))
                                               / np.max(np.abs(sens["vm"])))
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
