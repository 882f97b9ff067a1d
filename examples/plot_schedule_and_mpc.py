"""
An open-loop valve schedule, then the MPC on a mismatched plant
===============================================================

Two uses of one optimal control problem (:class:`mpc.OcpDescription`: direct multiple
shooting on the model, each valve's three modes as relaxed weights, angle tracking plus
switching plus air use).

1. :func:`mpc.plan` solves the relaxed problem from rest at 0 deg to a -15 deg target and
   rounds it to on/off valve codes (combinatorial integral approximation, CIA); the
   schedule is then replayed on the simulator.
2. :class:`mpc.Controller` with :class:`mpc.Estimator` (an extended Kalman filter with
   load-torque and valve-flow disturbance states) closes the loop at 50 Hz on a plant
   whose valves act 15 ms late and whose conductance is 20 % lower than the model's.
"""
import matplotlib.pyplot as plt
import numpy as np

from mpc import Controller, Estimator, EstimatorSettings, OcpSettings, RoundingSettings, plan
from pam_casadi import ActuatorModel, Sensors, Simulator, ValveSchedule

model = ActuatorModel()
target = -15.0
sched = plan(model.params, target, settings=OcpSettings(horizon_s=0.6))
print(f"schedule: {len(sched['t_s'])} intervals of {sched['settings']['dt'] * 1e3:g} ms, "
      f"relaxed cost {sched['cost']['relaxed']:.4g}, rounded {sched['cost']['integer']:.4g}")
# hold both valves after the horizon, then replay the codes on the simulator
t_s = np.append(sched["t_s"], sched["t_s"][-1] + sched["settings"]["dt"])
schedule = ValveSchedule.from_samples(t_s, np.append(sched["valve1"], 0),
                                      np.append(sched["valve2"], 0))
replay = Simulator("cvodes", dt_out=5e-3).simulate(schedule, 1.5, params=model.params)
print(f"replayed: final angle {replay.y['theta_deg'][-1]:.2f} deg")

# %%
# The closed loop: one ``make_step`` of the estimator and of the controller per 20 ms
# sample; the plant's :class:`~pam_casadi.Simulator` carries a delayed command across the
# sample boundary.
dt = 0.02
plant = model.with_params(valve_delay_s=0.015, C_m3_per_s_pa=0.8 * model.params["C_m3_per_s_pa"])
sim = Simulator(model=plant, dt_out=dt, sensors=Sensors({"theta_deg": 0.05, "p1_kpa": 1.0,
                                                    "p2_kpa": 1.0}, seed=0))
est = Estimator(model, EstimatorSettings(dt=dt))
ctrl = Controller(model, OcpSettings(dt=dt), RoundingSettings())
y, u = sim.reset(), None
t_loop, theta, v1, v2 = [], [], [], []
for i in range(75):                                        # 1.5 s
    u = ctrl.make_step(est.make_step(y, u), target)
    y = sim.make_step(u)
    t_loop.append((i + 1) * dt)
    theta.append(np.degrees(sim.x[0]))
    v1.append(u[0])
    v2.append(u[1])
print(f"closed loop: angle after 1.5 s {theta[-1]:.2f} deg "
      f"({sum(np.diff(v1) != 0) + sum(np.diff(v2) != 0)} valve changes)")

fig, (ax, axv) = plt.subplots(2, 1, sharex=True, figsize=(7, 5),
                              gridspec_kw={"height_ratios": [3, 1]})
ax.plot(replay.t_s, replay.y["theta_deg"], label="open-loop schedule (model)")
ax.plot(sched["predicted"]["t_s"], sched["predicted"]["theta_deg"], ":",
        label="schedule's prediction")
ax.plot(t_loop, theta, label="MPC on the mismatched plant")
ax.axhline(target, color="k", lw=0.8, ls="--")
ax.set_ylabel("arm angle [deg]")
ax.legend()
axv.step(t_loop, v1, where="pre", label="valve 1")
axv.step(t_loop, v2, where="pre", label="valve 2")
axv.set_yticks([-1, 0, 1])
axv.set_ylabel("MPC code")
axv.set_xlabel("t [s]")
axv.legend(loc="right")
fig.tight_layout()
