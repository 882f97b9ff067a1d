"""``pam diagnose`` speed on a 10-experiment trace set, and its findings on Table 3.

Usage: ``python benchmarks/bench_diagnosis.py [--sweep]``

1. A synthetic plant with a dead volume (the ten ``mix`` experiments of ``pam synth``: five
   exhaust pulses, two fills after a deflation, three random sequences; 1 ms samples,
   default sensor noise) diagnosed with every candidate on all cores: the wall time of the
   whole diagnosis against the issue's 60 s.
2. The paper's measured Table 3 (``data/table3_measured.csv``): verdict, the baseline's
   and the selected model's held-out RMSE, and the p1 error trend over the opening time.
3. ``--sweep``: every effect of the library at a seeded plausible magnitude (the tests'
   draws and noise): rank, recovered key quantity, held-out improvement, time.

Prints JSON.
"""
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_app.diagnose import diagnose  # noqa: E402
from pam_app.trials import EFFECT_ORDER, trial_effect, write_plant  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.data import TRACE_COLUMNS, write_csv  # noqa: E402
from pam_casadi.effects import PlantEffects, key_quantities  # noqa: E402
from pam_casadi.paths import data_file  # noqa: E402
from pam_app.synth import experiment_set, synthesize  # noqa: E402


def _plant(path, params, effects, seed, **noise):
    cols = synthesize(params, PlantEffects(effects), experiment_set("mix", seed=seed),
                      seed=seed, progress=None, **noise)
    write_csv(path, TRACE_COLUMNS, cols)


def main():
    params = default_parameters()
    out = {"cores": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plant.csv"
        _plant(path, params, {"dead_volume": [6e-5]}, seed=1)
        t0 = time.perf_counter()
        res = diagnose(path, params, echo=None)
        out["ten_experiments"] = {
            "wall_s": time.perf_counter() - t0, "target_s": 60.0,
            "verdict": res["verdict"], "candidates": len(res["scope"]["candidates"]),
            "rounds": len(res["rounds"]), "improvement": res["ranking"][0]["improvement"]}
        t3 = diagnose(data_file("table3_measured.csv"), params, echo=None)
        out["table3"] = {
            "verdict": t3["verdict"], "selected": t3["selected"],
            "baseline_holdout_rmse": t3["baseline"]["holdout_rmse"],
            "after_holdout_rmse": (t3["how_far"] or {}).get("holdout_rmse_after"),
            "values": (t3["how_far"] or {}).get("values"),
            "where": t3["where"], "trend": t3["trend"],
            "ranking": [(r["effect"], r["improvement"], r["significant"])
                        for r in t3["ranking"]]}
        if "--sweep" in sys.argv:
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
