"""The damper laws fitted to the paper's two overshoot figures.

Usage: ``python benchmarks/damper_fit.py``

The plant overshoots its final angle by 15.4 % after a T0 = 0.1 s exhaust and by 1.5 % after
T0 = 0.3 s (the paper's "amplitude reduction", read as in :func:`pam_casadi.metrics.
overshoot_percent`). From the calibrated parameter set, each free set of damper parameters
(eq. (5)'s ``R_m2s``; the velocity-squared ``R_quad_m2s2``; the exhausting factor
``R_exhaust_factor``) is fitted by Nelder-Mead to the squared misses of both figures. The
steady rows do not enter: settled states do not depend on the damper. Then the thermal
variant (the air's heat exchange) at the rig's measured time constant, and with ``R_m2s``
and ``heat_time_s`` fitted the same way; its final angle is the simulation's after 4 s (the
air re-warms after the pulse, so the isothermal steady solver does not give it).

Last, the viscous damper with the joint's dry (Coulomb) friction, ``R_m2s + friction_nm``
(:data:`FRICTION_SET`), fitted to the two figures *and* Table 3's fifteen measured steady
rows, weighted so neither dominates: the mean squared overshoot miss plus the mean squared
steady error in units of each signal's reading resolution
(:data:`identification.datasets.STEADY_SIGMA`), each divided by its own value at the start
(both start at 1: on the calibrated set the steady rows' misses, which neither parameter
can remove, are a hundred times the overshoots' and would otherwise decide alone).
Friction lets the arm stop
anywhere its static torque stays below the friction, so with it both the overshoot's final
angle and the steady rows come from simulation (4 s after the pulse; each row from its own
initial pressures), not from the rootfinder; the same values are also simulated with a five
times sharper sign. Prints JSON: each free set's values and the two overshoots against the
plant's.
"""
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from identification.datasets import STEADY_SIGMA  # noqa: E402
from pam_casadi import ActuatorModel, Simulator, default_parameters  # noqa: E402
from pam_casadi.actuator import initial_state  # noqa: E402
from pam_casadi.data import load_steady_table  # noqa: E402
from pam_casadi.experiments import exhaust_pulse  # noqa: E402
from pam_casadi.metrics import overshoot_percent  # noqa: E402
from pam_casadi.paths import data_file  # noqa: E402
from pam_casadi.steady import STEADY_OUTPUTS, predict_steady_table, steady_after_schedule  # noqa: E402,E501

PLANT = {0.1: 15.4, 0.3: 1.5}  # the paper's overshoot figures [%]
FREE_SETS = [("R_m2s", "R_quad_m2s2"), ("R_m2s", "R_exhaust_factor"),
             ("R_m2s", "R_quad_m2s2", "R_exhaust_factor")]
SCALES = {"R_m2s": 7e-4, "R_quad_m2s2": 1e-3, "R_exhaust_factor": 0.5, "heat_time_s": 0.4,
          "friction_nm": 0.5}
#: the viscous damper with the joint's Coulomb friction, fitted with the steady rows
FRICTION_SET = ("R_m2s", "friction_nm")
#: simulated time after each pulse to the settled state [s]
SETTLE_S = 4.0
#: the heat-exchange time constant measured on the rig's muscles (``pam identify --series
#: data/festo20_series.csv``; docs/validation/measured_muscles.md)
RIG_HEAT_TIME_S = 0.41


def overshoots(params, sim, thermal=False):
    """The model's overshoot [%] for each of the paper's two pulses (``sim`` simulates the
    thermal variant when ``thermal``; with it, or with joint friction, the final angle is
    the simulation's :data:`SETTLE_S` after the pulse)."""
    out = {}
    for t_open in PLANT:
        sched, _ = exhaust_pulse(t_open)
        if thermal or params["friction_nm"] > 0:
            tr = sim.simulate(sched, SETTLE_S, params=params)
            final = tr.y["theta_deg"][-1]
        else:
            final = steady_after_schedule(sched, params)["theta_final_deg"]
            tr = sim.simulate(sched, 2.0, params=params)
        out[t_open] = overshoot_percent(tr.t_s, tr.y["theta_deg"], final)
    return out


def steady_rows(table, params, sim):
    """Table 3's rows by simulation: each row from rest at theta = 0 with its own initial
    pressures, muscle 2 exhausted for its opening, :data:`SETTLE_S` later (what a
    rootfinder cannot give once friction holds the arm). Columns of ``STEADY_OUTPUTS``."""
    out = {c: [] for c in STEADY_OUTPUTS}
    for t_open, p1, p2 in zip(table["t_open_s"], table["p1_initial_kpa"],
                              table["p2_initial_kpa"]):
        sched, _ = exhaust_pulse(t_open)
        x0 = initial_state(params, p1, p2)
        tr = sim.simulate(sched, t_open + SETTLE_S, x0, params)
        out["theta_final_deg"].append(tr.y["theta_deg"][-1])
        out["p1_final_kpa"].append(tr.y["p1_kpa"][-1])
        out["p2_final_kpa"].append(tr.y["p2_kpa"][-1])
        out["k2_final_percent"].append(100 * tr.y["k2"][-1])
    return {c: np.array(v) for c, v in out.items()}


def steady_rmse(pred, table):
    """RMSE per steady signal (its units) of ``pred`` against the measured ``table``."""
    return {c: float(np.sqrt(np.mean((pred[c] - table[c]) ** 2))) for c in STEADY_OUTPUTS}


def fit_with_steady(free, base, sim, table):
    """Nelder-Mead on the joint objective of the module docstring."""
    z0 = np.array([max(base[n], 0.1 * SCALES[n]) / SCALES[n] for n in free])

    def parts(prm):
        ov = overshoots(prm, sim)
        st = steady_rows(table, prm, sim)
        o = np.mean([(ov[t] - PLANT[t]) ** 2 for t in PLANT])
        s = np.mean([np.mean(((st[c] - table[c]) / STEADY_SIGMA[c]) ** 2)
                     for c in STEADY_OUTPUTS])
        return o, s, ov, st

    o0, s0, _, _ = parts(base.replace(**{n: zi * SCALES[n] for n, zi in zip(free, z0)}))

    def objective(z):
        if np.any(z < 0):
            return 1e6
        o, s, _, _ = parts(base.replace(**{n: zi * SCALES[n] for n, zi in zip(free, z)}))
        return o / o0 + s / s0

    sol = minimize(objective, z0, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-4, "maxfev": 200})
    fitted = base.replace(**{n: zi * SCALES[n] for n, zi in zip(free, sol.x)})
    o, s, ov, st = parts(fitted)
    return {"values": {n: fitted[n] for n in free}, "overshoot_percent": ov,
            "objective": {"overshoot": float(o / o0), "steady": float(s / s0)},
            "steady_rmse": steady_rmse(st, table), "evaluations": int(sol.nfev)}


def fit(free, base, sim, thermal=False):
    """Nelder-Mead on the two misses, in scaled units from the calibrated values."""
    z0 = np.array([max(base[n], 0.1 * SCALES[n]) / SCALES[n] for n in free])

    def miss(z):
        low = {n: zi * SCALES[n] for n, zi in zip(free, z)}.get("heat_time_s", 1.0) < 0.005
        if np.any(z < 0) or low:  # heat_time_s: its physical range starts at 5 ms
            return 1e6
        ov = overshoots(base.replace(**{n: zi * SCALES[n] for n, zi in zip(free, z)}), sim,
                        thermal)
        return sum((ov[t] - PLANT[t]) ** 2 for t in PLANT)

    sol = minimize(miss, z0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-4,
                                                            "maxfev": 300})
    fitted = base.replace(**{n: zi * SCALES[n] for n, zi in zip(free, sol.x)})
    return {"values": {n: fitted[n] for n in free},
            "overshoot_percent": overshoots(fitted, sim, thermal), "evaluations": int(sol.nfev)}


def main():
    base = default_parameters()
    sim = Simulator("cvodes", dt_out=1e-3)
    out = {"plant_percent": PLANT, "calibrated_percent": overshoots(base, sim), "fits": {}}
    for free in FREE_SETS:
        r = fit(free, base, sim)
        out["fits"][" + ".join(free)] = r
        print(f"{' + '.join(free):45s} " + ", ".join(f"T0 = {t}: {v:.1f} %" for t, v in
                                                       r["overshoot_percent"].items()),
              file=sys.stderr)
    base_th = base.replace(heat_time_s=RIG_HEAT_TIME_S)
    sim_th = Simulator(model=ActuatorModel(base_th, thermal=True), dt_out=1e-3)
    out["thermal_rig_tau_percent"] = overshoots(base_th, sim_th, True)
    print(f"{'thermal, tau = %g s (the rig)' % RIG_HEAT_TIME_S:45s} " + ", ".join(
        f"T0 = {t}: {v:.1f} %" for t, v in out["thermal_rig_tau_percent"].items()),
        file=sys.stderr)
    r = fit(("R_m2s", "heat_time_s"), base_th, sim_th, thermal=True)
    out["fits"]["thermal: R_m2s + heat_time_s"] = r
    print(f"{'thermal: R_m2s + heat_time_s':45s} " + ", ".join(
        f"T0 = {t}: {v:.1f} %" for t, v in r["overshoot_percent"].items()), file=sys.stderr)
    table = load_steady_table(data_file("table3_measured.csv"))
    out["calibrated_steady_rmse"] = {
        "rootfinder": steady_rmse(predict_steady_table(table, base), table),
        "simulation": steady_rmse(steady_rows(table, base, sim), table)}
    r = fit_with_steady(FRICTION_SET, base, sim, table)
    # the same values with a five times sharper sign (nearer true Coulomb friction)
    sharp = base.replace(**r["values"]).replace(
        friction_speed_rad_s=0.2 * base["friction_speed_rad_s"])
    r["sharper_sign_overshoot_percent"] = overshoots(sharp, sim)
    out["fits"][" + ".join(FRICTION_SET) + " (with Table 3)"] = r
    print(f"{' + '.join(FRICTION_SET) + ' (with Table 3)':45s} " + ", ".join(
        f"T0 = {t}: {v:.1f} %" for t, v in r["overshoot_percent"].items()), file=sys.stderr)
    print(json.dumps(out, indent=2, default=float))


if __name__ == "__main__":
    main()
