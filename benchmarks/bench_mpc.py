"""MPC and valve-schedule targets, measured in one run.

Usage: ``python benchmarks/bench_mpc.py [--skip-nlp] [--skip-dompc] [--out FILE]``
(do-mpc comes with ``pip install -e ".[bench]"``).

1. Closed loop, steps -10, -25, -5 deg (2 s each), 50 Hz, 0.5 s horizon, real-time
   iteration: each step's steady error and settling time, solve times (nominal plant).
2. The same against plants with C, R and the force scale all 20 % off (up, then down).
3. The same nominal loop with a full IPOPT solve per sample, and with do-mpc solving the
   same relaxed problem (same discrete RK4 model, horizon, cost and bounds): per-step times
   side by side, and the ratio.
4. One relaxed solve, IPOPT against FATROP.
5. Open loop, 0.3 s to -10 deg: CIA schedule cost against bonmin's best MINLP solution, and
   the time each takes.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpc import (LoopSettings, OcpDescription, OcpSettings, Reference, RelaxedOCP,  # noqa: E402
                 plan, run_closed_loop)
from mpc.ocp import HOLD, X_SCALE  # noqa: E402
from pam_casadi import default_parameters, initial_state  # noqa: E402
from pam_casadi.model import ActuatorModel  # noqa: E402
from pam_casadi.simulate import Simulator  # noqa: E402


def loop_summary(res):
    """The figures of a :class:`mpc.ClosedLoopResult` that the README quotes."""
    return {"steps": res.steps, "solve_time_ms": res.solve_time_ms, "switches": res.switches,
            "air_nl": res.air_nl, "fallbacks": res.fallbacks["count"],
            "tracking_rmse_deg": res.tracking_rmse_deg}


def dompc_loop(params, ref, settings, n_steps):
    """do-mpc on the same relaxed problem: the dynamics, stage, terminal and air terms of
    :class:`mpc.OcpDescription` (states scaled as in the NLP), switching as do-mpc's
    ``rterm``; per-step solve times of ``n_steps`` samples against the nominal plant."""
    import casadi as ca
    import do_mpc
    s = settings
    problem = OcpDescription(params, s)
    S = X_SCALE
    m = do_mpc.model.Model("discrete")
    x = m.set_variable("_x", "x", (4, 1))
    w = m.set_variable("_u", "w", (6, 1))
    r = m.set_variable("_tvp", "ref")
    m.set_rhs("x", problem.step(x * S, w) / S)
    m.set_expression("stage", problem.stage_residual(x * S, r) ** 2 + problem.air(x * S, w))
    m.set_expression("term", ca.sumsqr(problem.terminal_residual(x * S, r)))
    m.setup()
    mpc = do_mpc.controller.MPC(m)
    mpc.settings.n_horizon = s.n
    mpc.settings.t_step = s.dt
    mpc.settings.store_full_solution = False
    mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
    mpc.set_objective(lterm=m.aux["stage"], mterm=m.aux["term"])
    mpc.set_rterm(w=s.r_switch)
    mpc.bounds["lower", "_u", "w"] = np.zeros(6)
    mpc.bounds["upper", "_u", "w"] = np.ones(6)
    mpc.set_nl_cons("sum1", w[0] + w[1] + w[2] - 1, ub=0)
    mpc.set_nl_cons("sum1n", 1 - w[0] - w[1] - w[2], ub=0)
    mpc.set_nl_cons("sum2", w[3] + w[4] + w[5] - 1, ub=0)
    mpc.set_nl_cons("sum2n", 1 - w[3] - w[4] - w[5], ub=0)
    tvp = mpc.get_tvp_template()
    state = {"t": 0.0}

    def tvp_fun(t_now):
        for k in range(s.n + 1):
            tvp["_tvp", k, "ref"] = float(ref(state["t"]))
        return tvp

    mpc.set_tvp_fun(tvp_fun)
    mpc.setup()
    plant = Simulator(ActuatorModel(params), dt_out=s.dt)
    plant.reset()
    xk = plant.x
    mpc.x0 = xk / X_SCALE
    mpc.u0 = HOLD
    mpc.set_initial_guess()
    times = []
    for k in range(n_steps):
        state["t"] = k * s.dt
        t0 = time.perf_counter()
        u = np.array(mpc.make_step((xk / X_SCALE)[:, None])).ravel()
        times.append(time.perf_counter() - t0)
        c1 = [1, 0, -1][int(np.argmax(u[:3]))]
        c2 = [1, 0, -1][int(np.argmax(u[3:]))]
        plant.make_step((c1, c2))
        xk = plant.x
    ms = 1e3 * np.array(times)
    return {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
            "max": float(np.max(ms)), "steps_run": n_steps}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-nlp", action="store_true")
    ap.add_argument("--skip-dompc", action="store_true")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    params = default_parameters()
    ref = Reference.steps_of([-10.0, -25.0, -5.0], 2.0)
    settings = OcpSettings()
    out = {}
    log = (lambda msg: print(msg, file=sys.stderr))
    log("1. nominal closed loop, RTI ...")
    res = run_closed_loop(params, params, ref, settings, LoopSettings(), progress=None,
                          scheme="rti")
    out["nominal_rti"] = loop_summary(res)
    out["mismatch_rti"] = {}
    for factor in (1.2, 0.8):
        plant = params.replace(C_m3_per_s_pa=factor * params["C_m3_per_s_pa"],
                               R_m2s=factor * params["R_m2s"],
                               force_scale=factor * params["force_scale"])
        log(f"2. plant with C, R, force scale x{factor} ...")
        # the target for a mismatched plant is +-1 deg: settling is counted in that band
        res = run_closed_loop(params, plant, ref, settings, LoopSettings(settle_band_deg=1.0),
                              progress=None, scheme="rti")
        out["mismatch_rti"][f"x{factor}"] = loop_summary(res)
    if not args.skip_nlp:
        log("3. nominal closed loop, full IPOPT solve per sample ...")
        res = run_closed_loop(params, params, ref, settings, LoopSettings(), progress=None,
                              scheme="nlp")
        out["nominal_nlp_ipopt"] = loop_summary(res)
    if not args.skip_dompc:
        try:
            import do_mpc  # noqa: F401
            log("3. do-mpc on the same relaxed problem ...")
            out["dompc_ms"] = dompc_loop(params, ref, settings, 100)
            out["ratio_dompc_over_rti_median"] = (out["dompc_ms"]["median"]
                                                  / out["nominal_rti"]["solve_time_ms"]["median"])
        except ImportError:
            out["dompc_ms"] = "do-mpc not installed (pip install -e '.[bench]')"
    log("4. one relaxed solve, IPOPT vs FATROP ...")
    out["solver_comparison"] = {}
    for solver in ("ipopt", "fatrop"):
        ocp = RelaxedOCP(params, OcpSettings(solver=solver))
        ocp.solve(initial_state(params), -20.0)
        t0 = time.perf_counter()
        sol = ocp.solve(initial_state(params), -20.0)
        out["solver_comparison"][solver] = {"time_ms": 1e3 * (time.perf_counter() - t0),
                                            "status": sol.status, "success": sol.success,
                                            "iterations": sol.iterations, "cost": sol.cost}
    log("5. CIA vs bonmin, 0.3 s open loop ...")
    res = plan(params, -10.0, settings=OcpSettings(horizon_s=0.3), rounding="cia",
               bonmin=True, progress=None)
    out["cia_vs_bonmin"] = {"cost": res["cost"], "integrality_gap": res["integrality_gap"],
                            "times_s": res["times_s"],
                            "speedup_vs_bonmin": res["speedup_vs_bonmin"],
                            "bonmin_status": res["status"]["bonmin"]}
    text = json.dumps(out, indent=2, default=float)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
