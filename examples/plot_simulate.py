"""
Simulate the paper's exhaust pulses
===================================

The paper's experiment: both muscles at 548 kPa, arm at 0 deg; muscle 2's valve exhausts
for ``T0`` seconds, then both valves hold. One :class:`~pam_casadi.ActuatorModel` (the
calibrated parameter set) and one :class:`~pam_casadi.Simulator` (CVODES, restarted at
every valve switch) give the angle and both pressures; the dashed lines are the plant's
measured final angles from the paper's Table 3.
"""
import matplotlib.pyplot as plt

from pam_casadi import ActuatorModel, Simulator, experiments
from pam_casadi.data import load_steady_table
from pam_casadi.paths import data_file

model = ActuatorModel()
sim = Simulator("cvodes", dt_out=5e-3)
table3 = load_steady_table(data_file("table3_measured.csv"))
measured = dict(zip(table3["t_open_s"].round(2), table3["theta_final_deg"]))

fig, (ax_theta, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
for t_open in (0.1, 0.3, 0.5, 0.9):
    schedule, _ = experiments.exhaust_pulse(t_open)
    trace = sim.simulate(schedule, 2.0, params=model.params)
    line, = ax_theta.plot(trace.t_s, trace.y["theta_deg"], label=f"T0 = {t_open:g} s")
    ax_theta.axhline(measured[round(t_open, 2)], ls="--", lw=0.8, color=line.get_color())
    ax_p.plot(trace.t_s, trace.y["p2_kpa"], color=line.get_color())
    ax_p.plot(trace.t_s, trace.y["p1_kpa"], color=line.get_color(), ls=":")
    print(f"T0 = {t_open:.1f} s: final angle {trace.y['theta_deg'][-1]:6.2f} deg "
          f"(Table 3: {measured[round(t_open, 2)]:6.2f} deg), "
          f"p2 {trace.y['p2_kpa'][-1]:5.1f} kPa")

ax_theta.set_ylabel("arm angle [deg]")
ax_theta.legend()
ax_p.set_ylabel("pressure [kPa gauge]\n(solid p2, dotted p1)")
ax_p.set_xlabel("t [s]")
fig.tight_layout()
