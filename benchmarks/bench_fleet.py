"""Speed of a fleet task's inner loop, as ratios measured in one run.

Usage: ``python benchmarks/bench_fleet.py [--only batch,refit,fleet]``

1. *batch*: 1,000 two-second experiments, each its own seeded random valve sequence and
   its own parameter set (a spread of R, k0, C, K_S around the calibrated set), in one call
   of :func:`pam_casadi.batch.simulate_batch` (RK4 at 5 ms compiled to C, CasADi ``map``
   with threads), against looping the independent scipy model
   (``benchmarks/scipy_reference.py``) over the same 1,000 with solve_ivp's fastest
   method (tried on the first 20: LSODA, RK45, DOP853 at rtol 1e-6) on the same 5 ms
   output grid; both checked against CVODES at rtol 1e-10 on the first 10.
2. *refit*: R, k0, C, K_S refitted to a 10-experiment log (``pam synth --experiments mix``:
   1 ms samples, default noise, a plant with other R, k0, C, K_S than the start) with
   ``identify``'s defaults (today: every sample, 5 starts) and with the fleet's settings
   (every 10th sample, one start, tol 1e-8); the fitted values must agree within their
   standard errors.
3. *fleet*: 50 actuator-days (``pam synth-fleet``, 10 actuators x 5 days) of ``pam fleet
   --job identify`` on a LocalCluster of one worker and of two.

Prints JSON.
"""
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.scipy_reference import ReferenceModel  # noqa: E402
from pam_casadi.batch import simulate_batch  # noqa: E402
from pam_casadi.effects import PlantEffects  # noqa: E402
from pam_casadi.experiment import experiments_from_traces  # noqa: E402
from pam_casadi.experiments import experiment_set, random_sequences  # noqa: E402
from pam_casadi.model import ActuatorModel  # noqa: E402
from pam_casadi.params import default_parameters  # noqa: E402
from pam_casadi.simulate import Simulator  # noqa: E402

N_BATCH, T_END, DT = 1000, 2.0, 5e-3


def _spread(base, rng):
    return base.replace(R_m2s=base["R_m2s"] * (1 + 0.1 * rng.standard_normal()),
                        k0=base["k0"] * (1 + 0.02 * rng.standard_normal()),
                        C_m3_per_s_pa=base["C_m3_per_s_pa"] * (1 + 0.05 * rng.standard_normal()),
                        K_S_N=base["K_S_N"] * (1 + 0.05 * rng.standard_normal()))


def _max_err(x, ref):
    return {"theta_deg": float(np.degrees(np.max(np.abs(x[0] - ref[0])))),
            "pressure_kpa": float(np.max(np.abs(x[2:4] - ref[2:4])) / 1e3)}


def bench_batch():
    rng = np.random.default_rng(0)
    base = default_parameters()
    scheds = [s for s, _ in random_sequences(N_BATCH, seed=11).values()]
    plist = [_spread(base, rng) for _ in range(N_BATCH)]
    t0 = time.perf_counter()
    simulate_batch(scheds[:2], plist[:2], T_END, DT)   # compile the chain once (JIT)
    simulate_batch(scheds, plist, T_END, DT, outputs=False)  # and the 1000-map
    t_compile = time.perf_counter() - t0
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = simulate_batch(scheds, plist, T_END, DT, outputs=False)
        times.append(time.perf_counter() - t0)
    t_batch = min(times)
    grid = np.arange(int(round(T_END / DT)) + 1) * DT
    refs = [ReferenceModel(p.to_dict()) for p in plist]
    x0s = [ActuatorModel(p).initial_state() for p in plist]
    methods = {}
    for m in ("LSODA", "RK45", "DOP853"):
        t0 = time.perf_counter()
        for k in range(20):
            refs[k].simulate(scheds[k].segments(T_END), x0s[k], grid, method=m, rtol=1e-6,
                             atol=1e-6)
        methods[m] = (time.perf_counter() - t0) / 20
    best = min(methods, key=methods.get)
    t0 = time.perf_counter()
    xs_scipy = [refs[k].simulate(scheds[k].segments(T_END), x0s[k], grid, method=best,
                                 rtol=1e-6, atol=1e-6) for k in range(N_BATCH)]
    t_scipy = time.perf_counter() - t0
    tight = Simulator("cvodes", dt_out=DT, reltol=1e-10, abstol=1e-8)
    err_b, err_s = [], []
    for k in range(10):
        ref = tight.simulate(scheds[k], T_END, x0s[k], plist[k]).x
        err_b.append(_max_err(res.x[k], ref))
        err_s.append(_max_err(xs_scipy[k], ref))
    worst = lambda errs: {c: max(e[c] for e in errs) for c in errs[0]}  # noqa: E731
    return {"experiments": N_BATCH, "t_end_s": T_END, "rk4_dt_s": DT,
            "threads": os.cpu_count(), "batch_s": t_batch, "batch_compile_s": t_compile,
            "scipy_method": best, "scipy_per_experiment_s_by_method": methods,
            "scipy_loop_s": t_scipy, "ratio": t_scipy / t_batch, "target_ratio": 20,
            "max_error_vs_cvodes_1e-10": {"batch_rk4": worst(err_b), "scipy": worst(err_s)}}


def _refit_log():
    from pam_app.synth import synthesize
    plant = default_parameters().replace(R_m2s=8.5e-4, k0=0.112, C_m3_per_s_pa=1.3e-9,
                                         K_S_N=1000.0)
    cols = synthesize(plant, PlantEffects({}), experiment_set("mix", seed=3), seed=3)
    names = list(dict.fromkeys(cols["experiment"]))
    traces = {n: {k: v[cols["experiment"] == n] for k, v in cols.items() if k != "experiment"}
              for n in names}
    return plant, experiments_from_traces(traces)


def bench_refit():
    from identification import FitSettings, IdentifySettings, identify
    free = ["R_m2s", "k0", "C_m3_per_s_pa", "K_S_N"]
    plant, exps = _refit_log()
    model = ActuatorModel(default_parameters())
    runs = {"today (identify defaults: every sample, 5 starts)":
            IdentifySettings(force_poly="none"),
            "one start, every sample": IdentifySettings(FitSettings(n_starts=1),
                                                        force_poly="none"),
            "fleet (every 10th sample, one start, tol 1e-8)":
            IdentifySettings(FitSettings(n_starts=1, tol=1e-8, max_nfev=100),
                             force_poly="none", decimate=10)}
    out = {}
    for label, st in runs.items():
        t0 = time.perf_counter()
        res = identify(model, exps, free, st)
        dt = time.perf_counter() - t0
        f = res.to_frame()
        out[label] = {"time_s": dt, "values": dict(zip(f["parameter"], f["value"])),
                      "std_error": dict(zip(f["parameter"], f["std_error"]))}
    labels = list(runs)
    a, b = out[labels[0]], out[labels[-1]]
    agree = {n: abs(a["values"][n] - b["values"][n]) / a["std_error"][n] for n in free}
    return {"runs": out, "true": {n: plant[n] for n in free},
            "ratio": a["time_s"] / b["time_s"], "ratio_same_starts":
            out[labels[1]]["time_s"] / b["time_s"], "target_ratio": 3,
            "difference_in_today_std_errors": agree}


def bench_fleet():
    from pam_app.fleet import run_fleet
    from pam_app.synth_fleet import synth_fleet
    with tempfile.TemporaryDirectory() as tmp:
        synth_fleet(Path(tmp) / "synth", 10, 5, seed=1, echo=lambda *a: None)
        times = {}
        for w in (1, 2):
            s = run_fleet(Path(tmp) / "synth" / "manifest.csv", Path(tmp) / f"out{w}",
                          workers=w, echo=lambda *a: None, report=False)
            assert not s["failed"] and s["ran"] == 50, s
            times[w] = s["wall_s"]
    return {"actuator_days": 50, "one_worker_s": times[1], "two_workers_s": times[2],
            "ratio": times[1] / times[2], "target_ratio": 1.7}


def main():
    only = sys.argv[sys.argv.index("--only") + 1].split(",") if "--only" in sys.argv \
        else ["batch", "refit", "fleet"]
    out = {"cores": os.cpu_count()}
    for name in only:
        out[name] = {"batch": bench_batch, "refit": bench_refit, "fleet": bench_fleet}[name]()
        print(f"# {name}: ratio {out[name]['ratio']:.1f} (target {out[name]['target_ratio']})",
              file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
