"""MPC and valve-schedule targets, measured in one run.

Usage: ``python benchmarks/bench_mpc.py [--skip-nlp] [--skip-dompc] [--out FILE]``
(do-mpc comes with ``pip install -e ".[bench]"``).

1. Closed loop, steps -10, -25, -5 deg (2 s each), 50 Hz, 0.5 s horizon, real-time
   iteration: each step's steady error and settling time, solve times (nominal plant), with
   the default EKF and with the speed-only estimator (a solve at every sample: the
   reference of the per-step peer ratio).
2. The same against plants with C, R and the force scale all 20 % off (up, then down).
3. The same nominal loop with a full IPOPT solve per sample, and do-mpc solving the same
   relaxed problem in each configuration its documentation recommends
   (:mod:`benchmarks.peer_dompc`: continuous model with collocation, discrete RK4, the mode
   constraint by elimination, IPOPT at our tolerance, with and without our IPOPT warm-start
   options, with CasADi's JIT): per-step median / p95 / max of each, the ratio against the
   fastest.
4. One relaxed solve, IPOPT against FATROP.
5. Open loop, 0.3 s to -10 deg: CIA schedule cost against bonmin's best MINLP solution in
   each configuration of :data:`BONMIN_VARIANTS`, and the time each takes; the peer figure
   is the fastest configuration that reaches the best cost found.
"""
import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpc import LoopSettings, OcpSettings, Reference, RelaxedOCP, plan, run_closed_loop, solve_minlp  # noqa: E402
from mpc.rounding import weights_of  # noqa: E402
from pam_casadi import default_parameters, initial_state  # noqa: E402


def loop_summary(res):
    """The figures of a :class:`mpc.ClosedLoopResult` that the documentation quotes."""
    return {"steps": res.steps, "solve_time_ms": res.solve_time_ms, "switches": res.switches,
            "air_nl": res.air_nl, "fallbacks": res.fallbacks["count"],
            "tracking_rmse_deg": res.tracking_rmse_deg}


#: bonmin configurations a competent user would try on this nonconvex MINLP: its default
#: NLP branch and bound, the same started from our rounded schedule (a feasible incumbent
#: from the first node), and the hybrid outer-approximation / branch-and-bound algorithm
BONMIN_VARIANTS = {
    "B-BB (default)": ({}, False),
    "B-BB, started at our CIA schedule": ({}, True),
    "B-Hyb": ({"algorithm": "B-Hyb"}, False),
}


def dompc_peer(params, ref, settings, n_steps, log):
    """do-mpc in each documented configuration (:mod:`benchmarks.peer_dompc`), per-step
    times, and the fastest variant's name."""
    try:
        import do_mpc  # noqa: F401
    except ImportError:
        return {"error": "do-mpc not installed (pip install -e '.[bench]')"}
    from benchmarks.peer_dompc import VARIANTS, run_variants
    variants = dict(VARIANTS)
    out = {"variants": run_variants(params, settings, ref, n_steps, variants, log)}
    timed = {k: v for k, v in out["variants"].items() if "median" in v}
    if timed:
        out["fastest"] = min(timed, key=lambda k: timed[k]["median"])
    return out


def bonmin_peer(params, settings, target_deg, log):
    """Our CIA schedule against bonmin in each of :data:`BONMIN_VARIANTS`."""
    ours = plan(params, target_deg, settings=settings, rounding="cia")
    t_ours = ours["times_s"]["relaxed"] + ours["times_s"]["rounding"]
    ocp = RelaxedOCP(params, settings)
    x0 = initial_state(params)
    w_cia = weights_of(ours["valve1"], ours["valve2"])
    runs = {}
    for name, (options, warm) in BONMIN_VARIANTS.items():
        log(f"   bonmin: {name} ...")
        m = solve_minlp(ocp, x0, target_deg, time_limit=120.0, options=options,
                        warm_w=w_cia if warm else None)
        runs[name] = {"cost": m["cost"], "time_s": m["time_s"], "status": m["status"],
                      "options": options, "warm_start": warm}
    best_cost = min(r["cost"] for r in runs.values())
    at_best = [n for n, r in runs.items() if r["cost"] <= best_cost * (1 + 5e-3)]
    peer = min(at_best, key=lambda n: runs[n]["time_s"])
    return {"ours": {"relaxed_cost": ours["cost"]["relaxed"], "cia_cost": ours["cost"]["integer"],
                     "time_s": t_ours},
            "bonmin": runs, "peer": peer,
            "integrality_gap": (ours["cost"]["integer"] - best_cost) / abs(best_cost),
            "speedup_vs_peer": runs[peer]["time_s"] / t_ours}


def main(argv=None):
    """Long on purpose: one section per figure of the control validation page, in its order."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-nlp", action="store_true")
    ap.add_argument("--skip-dompc", action="store_true")
    ap.add_argument("--dompc-steps", type=int, default=100,
                    help="closed-loop samples per do-mpc variant (default 100)")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    params = default_parameters()
    ref = Reference.steps_of([-10.0, -25.0, -5.0], 2.0)
    settings = OcpSettings()
    out = {}

    def log(msg):
        print(msg, file=sys.stderr)

    log("1. nominal closed loop, RTI ...")
    res = run_closed_loop(params, params, ref, settings, LoopSettings(),
                          scheme="rti")
    out["nominal_rti"] = loop_summary(res)
    # the peer comparison needs a solve at every sample: the default loop skips the solve
    # on samples its predictive hold keeps, so the same loop with the speed-only estimator
    # (which solves every sample, then applies the deadband) is the per-solve reference
    res = run_closed_loop(params, params, ref, settings, LoopSettings(estimator="none"),
                          scheme="rti")
    out["nominal_rti_every_sample"] = loop_summary(res)
    out["mismatch_rti"] = {}
    for factor in (1.2, 0.8):
        plant = params.replace(C_m3_per_s_pa=factor * params["C_m3_per_s_pa"],
                               R_m2s=factor * params["R_m2s"],
                               force_scale=factor * params["force_scale"])
        log(f"2. plant with C, R, force scale x{factor} ...")
        # the target for a mismatched plant is +-1 deg: settling is counted in that band
        res = run_closed_loop(params, plant, ref, settings, LoopSettings(settle_band_deg=1.0),
                              scheme="rti")
        out["mismatch_rti"][f"x{factor}"] = loop_summary(res)
    if not args.skip_nlp:
        log("3. nominal closed loop, full IPOPT solve per sample ...")
        res = run_closed_loop(params, params, ref, settings, LoopSettings(),
                              scheme="nlp")
        out["nominal_nlp_ipopt"] = loop_summary(res)
    if not args.skip_dompc:
        log("3. do-mpc on the same relaxed problem, each documented configuration ...")
        out["dompc"] = dompc_peer(params, ref, settings, args.dompc_steps, log)
        if "fastest" in out["dompc"]:
            fastest = out["dompc"]["variants"][out["dompc"]["fastest"]]
            out["ratio_fastest_dompc_over_rti_median"] = (
                fastest["median"]
                / out["nominal_rti_every_sample"]["solve_time_ms"]["median"])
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
    log("5. CIA vs bonmin, 0.3 s open loop, each bonmin configuration ...")
    out["cia_vs_bonmin"] = bonmin_peer(params, OcpSettings(horizon_s=0.3), -10.0, log)
    text = json.dumps(out, indent=2, default=float)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
