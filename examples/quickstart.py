"""Quickstart: the pam-casadi Python API end to end, in under a minute.

1. simulate the paper's T0 = 0.5 s exhaust with the model object;
2. make noisy data on a "plant" whose damping and valve conductance differ from the model,
   and identify both back from it (held-out experiment scored);
3. close the loop: estimator + MPC, stepped sample by sample against that plant;
4. export the identified model as C.

Run ``python3 examples/quickstart.py [OUT_DIR]`` (default: a temporary folder).
Headless-safe (no windows).
"""
import sys
import tempfile
from pathlib import Path

import numpy as np

from identification import FitSettings, IdentifySettings, identify
from mpc import Controller, Estimator, EstimatorSettings, OcpSettings, RoundingSettings
from pam_casadi import ActuatorModel, Sensors, Simulator, experiments
from pam_casadi.export import export_c


def simulate_paper_pulse(model):
    """Step 1: the paper's T0 = 0.5 s exhaust of muscle 2, 2 s."""
    schedule, _ = experiments.exhaust_pulse(0.5)
    trace = Simulator("cvodes", dt_out=1e-3).simulate(schedule, 2.0, params=model.params)
    print(f"1. T0 = 0.5 s exhaust: theta settles at {trace.y['theta_deg'][-1]:.2f} deg, "
          f"p2 at {trace.y['p2_kpa'][-1]:.1f} kPa")
    return trace


def plant_data(plant, seed=1):
    """Noisy experiments on the plant: two exhaust pulses and a deflate-then-fill."""
    sensors = Sensors(seed=seed)  # 0.05 deg, 1 kPa, 5 N white noise
    sim = Simulator("cvodes", dt_out=5e-3)
    runs = {**experiments.paper_pulses((0.3, 0.9), duration=2.0),
            **experiments.fills(((0.76, 0.28),))}
    data = []
    for name, (schedule, duration) in runs.items():
        exp = sim.simulate(schedule, duration, params=plant.params).to_experiment(name)
        exp.signals = sensors.measure(exp.signals)
        data.append(exp)
    return data


def identify_plant(model, data):
    """Step 2: fit R and C to the first two experiments; score the third (held out)."""
    held = data[-1].name
    result = identify(model, data, free=["R_m2s", "C_m3_per_s_pa"],
                      settings=IdentifySettings(fit=FitSettings(n_starts=1), force_poly="none",
                                                decimate=4),
                      holdout=[held])
    table = result.to_frame()
    print("2. identified (value +- standard error):")
    for name, value, se in zip(table["parameter"], table["value"], table["std_error"]):
        print(f"     {name:14s} {value:.4g} +- {se:.2g}")
    theta = result.holdout_rmse()["theta_deg"]
    print(f"   held-out experiment {held}: theta RMSE {theta:.3f} deg")
    return result


def close_the_loop(model, plant, target_deg=-10.0, seconds=2.0):
    """Step 3: estimator and MPC against the plant, one ``make_step`` per 20 ms."""
    dt = 0.02
    sim = Simulator(model=plant, dt_out=dt, sensors=Sensors({"theta_deg": 0.05, "p1_kpa": 1.0,
                                                        "p2_kpa": 1.0}, seed=0))
    est = Estimator(model, EstimatorSettings(dt=dt))
    ctrl = Controller(model, OcpSettings(dt=dt), RoundingSettings())
    y, u, switches = sim.reset(), None, 0
    for _ in range(int(round(seconds / dt))):
        u_new = ctrl.make_step(est.make_step(y, u), target_deg)
        switches += u is not None and tuple(u_new) != tuple(u)
        u = u_new
        y = sim.make_step(u)
    print(f"3. MPC to {target_deg:g} deg: after {seconds:g} s theta = "
          f"{np.degrees(sim.x[0]):.2f} deg ({switches} valve changes)")
    return sim


def main(out_dir=None):
    """Run the four steps; returns what each produced (for the test that runs this)."""
    out = Path(out_dir or tempfile.mkdtemp(prefix="pam_quickstart_"))
    model = ActuatorModel()
    simulate_paper_pulse(model)
    plant = model.with_params(R_m2s=1.5 * model.params["R_m2s"],
                              C_m3_per_s_pa=0.8 * model.params["C_m3_per_s_pa"])
    result = identify_plant(model, plant_data(plant))
    fitted = ActuatorModel(result.params)
    loop = close_the_loop(fitted, plant)
    files = export_c(out / "c_model", fitted.params)
    print(f"4. C export: {len(files)} files in {out / 'c_model'} (build with make -C)")
    return {"plant": plant, "identified": result, "final_theta_deg": float(np.degrees(loop.x[0])),
            "c_files": files}


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
