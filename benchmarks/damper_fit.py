"""The damper laws fitted to the paper's two overshoot figures (issue 11, point 5).

Usage: ``python benchmarks/damper_fit.py``

The plant overshoots its final angle by 15.4 % after a T0 = 0.1 s exhaust and by 1.5 % after
T0 = 0.3 s (the paper's "amplitude reduction", read as in :func:`pam_casadi.metrics.
overshoot_percent`). From the calibrated parameter set, each free set of damper parameters
(eq. (5)'s ``R_m2s``; the velocity-squared ``R_quad_m2s2``; the exhausting factor
``R_exhaust_factor``) is fitted by Nelder-Mead to the squared misses of both figures. The
steady rows do not enter: settled states do not depend on the damper. Then the thermal
variant (the air's heat exchange) at the rig's measured time constant, and with ``R_m2s``
and ``heat_time_s`` fitted the same way; its final angle is the simulation's after 4 s (the
air re-warms after the pulse, so the isothermal steady solver does not give it). Prints
JSON: each free set's values and the two overshoots against the plant's.
"""
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_casadi import ActuatorModel, Simulator, default_parameters  # noqa: E402
from pam_casadi.experiments import exhaust_pulse  # noqa: E402
from pam_casadi.metrics import overshoot_percent  # noqa: E402
from pam_casadi.steady import steady_after_schedule  # noqa: E402

PLANT = {0.1: 15.4, 0.3: 1.5}  # the paper's overshoot figures [%]
FREE_SETS = [("R_m2s", "R_quad_m2s2"), ("R_m2s", "R_exhaust_factor"),
             ("R_m2s", "R_quad_m2s2", "R_exhaust_factor")]
SCALES = {"R_m2s": 7e-4, "R_quad_m2s2": 1e-3, "R_exhaust_factor": 0.5, "heat_time_s": 0.4}
#: the heat-exchange time constant measured on the rig's muscles (``pam identify --series
#: data/festo20_series.csv``; README "Measured muscle data")
RIG_HEAT_TIME_S = 0.41


def overshoots(params, sim, thermal=False):
    """The model's overshoot [%] for each of the paper's two pulses (``sim`` simulates the
    thermal variant when ``thermal``)."""
    out = {}
    for t_open in PLANT:
        sched, _ = exhaust_pulse(t_open)
        if thermal:
            tr = sim.simulate(sched, 4.0, params=params)
            final = tr.y["theta_deg"][-1]
        else:
            final = steady_after_schedule(sched, params)["theta_final_deg"]
            tr = sim.simulate(sched, 2.0, params=params)
        out[t_open] = overshoot_percent(tr.t_s, tr.y["theta_deg"], final)
    return out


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
    sim_th = Simulator(ActuatorModel(base_th, thermal=True), dt_out=1e-3)
    out["thermal_rig_tau_percent"] = overshoots(base_th, sim_th, True)
    print(f"{'thermal, tau = %g s (the rig)' % RIG_HEAT_TIME_S:45s} " + ", ".join(
        f"T0 = {t}: {v:.1f} %" for t, v in out["thermal_rig_tau_percent"].items()),
        file=sys.stderr)
    r = fit(("R_m2s", "heat_time_s"), base_th, sim_th, thermal=True)
    out["fits"]["thermal: R_m2s + heat_time_s"] = r
    print(f"{'thermal: R_m2s + heat_time_s':45s} " + ", ".join(
        f"T0 = {t}: {v:.1f} %" for t, v in r["overshoot_percent"].items()), file=sys.stderr)
    print(json.dumps(out, indent=2, default=float))


if __name__ == "__main__":
    main()
