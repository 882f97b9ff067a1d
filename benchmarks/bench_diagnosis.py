"""``pam diagnose`` speed on a 10-experiment trace set, with the per-stage split; its
findings on Table 3.

Usage: ``python benchmarks/bench_diagnosis.py [--repeats N] [--jobs J] [--sweep]``

1. A synthetic plant with a dead volume (the ten ``mix`` experiments of ``pam synth``: five
   exhaust pulses, two fills after a deflation, three random sequences; 1 ms samples,
   default sensor noise) diagnosed with every candidate on ``J`` processes (default: the
   cores), with the tighter reference settings
   (``DiagnosisSettings.reference()``: CVODES 1e-7/1e-5, trust-region stop 1e-8, default
   BLAS threads) and with the defaults, alternated ``N`` times (default 1) in this one run.
   Per run: wall time, CPU time (this process and its finished worker processes: on a
   machine shared with other work the wall time also holds their share), the stages
   (baseline fit, held-out initial states, localisation, each forward-selection round,
   sparse regression), each candidate fit's time, and the findings. Target: <= 20 s wall
   on 2 cores.
2. The paper's measured Table 3 (``data/table3_measured.csv``): verdict, the baseline's
   and the selected model's held-out RMSE, and the p1 error trend over the opening time;
   its wall time with simulated rest states under the reference and the default settings
   and on the torque balance, in this run (target: <= 10 s).
3. ``--sweep``: every effect of the library at a seeded plausible magnitude (the tests'
   draws and noise): rank, recovered key quantity, held-out improvement, time.

Prints a table of the stages, then JSON.
"""
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from identification.diagnosis import DiagnosisSettings  # noqa: E402
from identification.diagnosis import diagnose as run_diagnosis  # noqa: E402
from pam_app.diagnose import diagnose  # noqa: E402
from pam_app.synth import experiment_set, synthesize  # noqa: E402
from pam_app.trials import EFFECT_ORDER, trial_effect, write_plant  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.data import TRACE_COLUMNS, load_traces, write_csv  # noqa: E402
from pam_casadi.effects import PlantEffects, key_quantities  # noqa: E402
from pam_casadi.experiment import experiments_from_traces  # noqa: E402
from pam_casadi.model import ActuatorModel  # noqa: E402
from pam_casadi.paths import data_file  # noqa: E402

TARGET_S = 20.0
STAGES = ["baseline_fit", "baseline_holdout", "where", "ranking", "sparse_regression"]


def _plant(path, params, effects, seed, **noise):
    cols = synthesize(params, PlantEffects(effects), experiment_set("mix", seed=seed),
                      seed=seed, **noise)
    write_csv(path, TRACE_COLUMNS, cols)


def _cpu():
    own = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + ch.ru_utime + ch.ru_stime


def _one(experiments, params, settings):
    """One diagnosis: wall, CPU, stages and findings."""
    c0, t0 = _cpu(), time.perf_counter()
    rep = run_diagnosis(ActuatorModel(params), experiments, settings, source="plant")
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    r = rep.result
    st = r["timing"]["stages_s"]
    first = r["ranking"][0]
    return {"wall_s": wall, "cpu_s": cpu, "stages_s": {k: st.get(k) for k in STAGES},
            "rounds_s": st["rounds"], "candidate_fits_s": r["timing"]["candidate_fits_s"],
            "verdict": r["verdict"], "selected": r["selected"],
            "first": first["effect"], "improvement": first["improvement"],
            "values": (r["how_far"] or {}).get("values"),
            "holdout_rmse_after": (r["how_far"] or {}).get("holdout_rmse_after")}


def _table(runs):
    rows = [("stage", *[f"{k} #{i + 1}" for k, i, _ in runs])]
    for s in STAGES:
        rows.append((s, *[f"{r['stages_s'][s]:.2f}" for _, _, r in runs]))
    n_rounds = max(len(r["rounds_s"]) for _, _, r in runs)
    for j in range(n_rounds):
        rows.append((f"  round {j + 1}", *[f"{r['rounds_s'][j]:.2f}" if j < len(r["rounds_s"])
                                           else "-" for _, _, r in runs]))
    rows.append(("total wall", *[f"{r['wall_s']:.2f}" for _, _, r in runs]))
    rows.append(("total CPU", *[f"{r['cpu_s']:.2f}" for _, _, r in runs]))
    rows.append(("verdict", *[r["verdict"] for _, _, r in runs]))
    w = [max(len(str(row[k])) for row in rows) for k in range(len(rows[0]))]
    return "\n".join("  ".join(str(c).rjust(w[k]) if k else str(c).ljust(w[k])
                               for k, c in enumerate(row)) for row in rows)


def _table_speed(params, jobs):
    """Table 3 diagnosed with simulated rest states under the reference and the default
    settings, and on the torque balance: wall time and selection of each, in this run."""
    from pam_casadi import ActuatorModel
    from pam_casadi.data import load_steady_table
    table = load_steady_table(data_file("table3_measured.csv"))
    presets = {"simulated, reference": DiagnosisSettings.reference(jobs=jobs),
               "simulated, default": DiagnosisSettings(jobs=jobs),
               "balance, default": DiagnosisSettings(jobs=jobs, table_rest="balance")}
    out = {}
    for name, settings in presets.items():
        t0 = time.perf_counter()
        rep = run_diagnosis(ActuatorModel(params), steady=table, settings=settings,
                            source="table3")
        out[name] = {"wall_s": time.perf_counter() - t0, "selected": rep.result["selected"]}
        print(f"Table 3, {name}: {out[name]['wall_s']:.1f} s wall, selected "
              f"{', '.join(out[name]['selected']) or 'none'}", file=sys.stderr, flush=True)
    return out


def main():
    args = sys.argv[1:]
    repeats = int(args[args.index("--repeats") + 1]) if "--repeats" in args else 1
    jobs = int(args[args.index("--jobs") + 1]) if "--jobs" in args else None
    params = default_parameters()
    out = {"cores": os.cpu_count(), "jobs": jobs or os.cpu_count(), "target_s": TARGET_S}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plant.csv"
        _plant(path, params, {"dead_volume": [6e-5]}, seed=1)
        exps = experiments_from_traces(load_traces(path))
        presets = {"reference": DiagnosisSettings.reference(jobs=jobs),
                   "default": DiagnosisSettings(jobs=jobs)}
        runs = []
        for i in range(repeats):
            for name, s in presets.items():
                runs.append((name, i, _one(exps, params, s)))
                print(f"{name} #{i + 1}: {runs[-1][2]['wall_s']:.1f} s wall, "
                      f"{runs[-1][2]['cpu_s']:.1f} s CPU", file=sys.stderr, flush=True)
        print(_table(runs))
        summary = {}
        for name in presets:
            walls = sorted(r["wall_s"] for k, _, r in runs if k == name)
            cpus = sorted(r["cpu_s"] for k, _, r in runs if k == name)
            summary[name] = {"wall_s_median": walls[len(walls) // 2], "wall_s": walls,
                             "cpu_s_median": cpus[len(cpus) // 2]}
        summary["speedup_wall"] = (summary["reference"]["wall_s_median"]
                                   / summary["default"]["wall_s_median"])
        summary["speedup_cpu"] = (summary["reference"]["cpu_s_median"]
                                  / summary["default"]["cpu_s_median"])
        summary["meets_target"] = summary["default"]["wall_s_median"] <= TARGET_S
        out["ten_experiments"] = {"summary": summary,
                                  "runs": [{"settings": k, "repeat": i, **r}
                                           for k, i, r in runs]}
        t3 = diagnose(data_file("table3_measured.csv"), params, echo=None)
        out["table3"] = {
            "verdict": t3["verdict"], "selected": t3["selected"],
            "baseline_holdout_rmse": t3["baseline"]["holdout_rmse"],
            "after_holdout_rmse": (t3["how_far"] or {}).get("holdout_rmse_after"),
            "values": (t3["how_far"] or {}).get("values"),
            "where": t3["where"], "trend": t3["trend"], "time_s": t3["timing"]["total_s"],
            "ranking": [(r["effect"], r["improvement"], r["significant"])
                        for r in t3["ranking"]]}
        out["table3"]["speed"] = _table_speed(params, jobs)
        if "--sweep" in args:
            rows = []
            for i in range(len(EFFECT_ORDER)):
                name, values = trial_effect(i)
                p = write_plant(Path(tmp) / f"plant_{i}.csv", params, {name: values}, seed=i)
                t0 = time.perf_counter()
                r = diagnose(p, params, echo=None)
                first = r["ranking"][0]
                rows.append({"effect": name, "true": key_quantities(name, values),
                             "verdict": r["verdict"],
                             "fitted": key_quantities(name, first["final_values"])
                             if first["effect"] == name else None,
                             "improvement": first["improvement"],
                             "time_s": time.perf_counter() - t0})
            out["sweep"] = rows
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
