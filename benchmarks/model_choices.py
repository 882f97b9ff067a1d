"""Figures the documentation quotes about modelling choices, measured here.

Usage: ``python benchmarks/model_choices.py``

1. The volume law: the same Table 4 calibration (C to p2, K_S to theta) with the public
   re-implementation's cubic instead of the braid-geometry one, RMSE per column.
2. Pressures beyond supply: the largest excursion above the supply pressure over 200
   random valve sequences (seeded), from compression of a held muscle.
"""
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pam_app.calibrate as calibration  # noqa: E402
from pam_casadi import Simulator, ValveSchedule, default_parameters  # noqa: E402
from pam_casadi.params import datasheet_parameters  # noqa: E402

REFERENCE_VOLUME = dict(V_a_m3=1.6e-4, V_b_m3=-6.4e-4, V_c_m3=5.5e-4, V_d_m3=0.8e-4)


def volume_law_comparison():
    out = {}
    laws = (("braid geometry (ours)", {}), ("public re-implementation", REFERENCE_VOLUME))
    for name, change in laws:
        base = datasheet_parameters().replace(**change)
        orig = calibration.datasheet_parameters
        calibration.datasheet_parameters = lambda base=base: base
        try:
            res = calibration.calibrate(candidates={"C_m3_per_s_pa":
                                                    calibration.CANDIDATES["C_m3_per_s_pa"]})
        finally:
            calibration.datasheet_parameters = orig
        out[name] = {"values": res["values"], "rmse_vs_table4": res["rmse"]}
    return out


def pressure_beyond_supply(n=200, seed=0):
    params = default_parameters()
    sim = Simulator("cvodes", dt_out=2e-3)
    rng = np.random.default_rng(seed)
    worst = -np.inf
    for _ in range(n):
        m = int(rng.integers(2, 8))
        t = np.sort(rng.uniform(0, 1.5, m))
        t[0] = 0.0
        v1, v2 = rng.integers(-1, 2, m), rng.integers(-1, 2, m)
        v1[-1] = v2[-1] = 0
        tr = sim.simulate(ValveSchedule(t, v1, v2), 3.0, params=params)
        worst = max(worst, (tr.x[2:].max() - params["p_supply_pa"]) / 1e3)
    return {"sequences": n, "seed": seed, "max_above_supply_kpa": worst}


if __name__ == "__main__":
    print(json.dumps({"volume_law": volume_law_comparison(),
                      "pressure_beyond_supply": pressure_beyond_supply()}, indent=2))
