"""Time the FMU's Co-Simulation in FMPy next to the exported C ``pam_step``, in one run.

Usage: ``python benchmarks/bench_fmu.py [--calls N] [--repeat R]``

Exports the calibrated model as an FMU (:func:`pam_casadi.fmu.export_fmu`, gcc -O2) and
simulates 2 s of plant at 0.1 ms steps (the paper's T0 = 0.5 s exhaust of muscle 2):

* ``simulate_fmu``: FMPy's own Co-Simulation loop, communication step 0.1 ms (one RK4 step
  per ``fmi2DoStep``), outputs recorded every step: what an FMPy user gets;
* ``doStep loop``: the bare FMI calls from Python (``setInteger`` + ``doStep`` per 0.1 ms);
* ``one doStep``: one ``fmi2DoStep`` of 2 s, i.e. 20000 RK4 steps inside the FMU: the
  FMU's own cost per step, without Python.

Baseline in the same run: the exported C ``pam_step`` (``pam export-c``, one RK4 step),
timed by :func:`benchmarks.bench_export.main` (its ``example_main --bench``). Prints the
figures and their ratios as JSON (best of ``--repeat`` runs each).
"""
import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import bench_export  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.fmu import export_fmu  # noqa: E402

T_END, STEP, T_OPEN = 2.0, 1e-4, 0.5


def _best(fn, repeat):
    """Best wall time [s] of ``repeat`` calls of ``fn``, and its last result."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def fmpy_simulate(path):
    """FMPy ``simulate_fmu`` Co-Simulation, 0.1 ms communication steps."""
    from fmpy import simulate_fmu
    sig = np.array([(0.0, 0, -1), (T_OPEN, 0, -1), (T_OPEN, 0, 0), (T_END, 0, 0)],
                   dtype=[("time", float), ("valve1", np.int32), ("valve2", np.int32)])
    res = simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=T_END,
                       output_interval=STEP, input=sig, output=["theta_deg"])
    return float(res["theta_deg"][-1])


def fmu_slave(path, folder):
    """An instantiated FMPy Co-Simulation slave and the value references by name."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(path))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(folder)),
                      modelIdentifier=md.coSimulation.modelIdentifier)
    slave.instantiate()
    return slave, {v.name: v.valueReference for v in md.modelVariables}


def run_slave(slave, vr, steps):
    """Reset and run the exhaust: ``steps`` doStep calls of equal length over T_END."""
    slave.reset()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    h, t = T_END / steps, 0.0
    valves = [vr["valve1"], vr["valve2"]]
    for k in range(steps):
        slave.setInteger(valves, [0, -1 if t < T_OPEN - 1e-12 else 0])
        slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t = (k + 1) * h
    return slave.getReal([vr["theta_deg"]])[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=1_000_000, help="pam_step calls timed in C")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    n = int(round(T_END / STEP))
    with tempfile.TemporaryDirectory() as d:
        path = export_fmu(Path(d) / "actuator.fmu", default_parameters())
        sim_s, theta_sim = _best(lambda: fmpy_simulate(path), args.repeat)
        slave, vr = fmu_slave(path, Path(d) / "x")
        loop_s, theta_loop = _best(lambda: run_slave(slave, vr, n), args.repeat)
        one_s, _ = _best(lambda: run_slave(slave, vr, 1), args.repeat)
        slave.terminate()
        slave.freeInstance()
    with contextlib.redirect_stdout(io.StringIO()) as out:
        bench_export.main(["--calls", str(args.calls)])
    c_us = json.loads(out.getvalue())["substeps"]["1"]["c_us_per_step"]
    per = {"fmpy_simulate_fmu_us_per_step": 1e6 * sim_s / n,
           "fmi2_doStep_loop_us_per_step": 1e6 * loop_s / n,
           "fmu_internal_rk4_us_per_step": 1e6 * one_s / n}
    result = {"plant_s": T_END, "step_s": STEP, "steps": n, **per, "c_pam_step_us": c_us,
              "ratios_to_c_pam_step": {k.replace("_us_per_step", ""): v / c_us
                                       for k, v in per.items()},
              "theta_deg_end": {"simulate_fmu": theta_sim, "doStep_loop": theta_loop}}
    for k, v in per.items():
        print(f"{k:32s} {v:9.3f} us  (x{v / c_us:.1f} the C pam_step)", file=sys.stderr)
    print(f"{'c_pam_step_us':32s} {c_us:9.3f} us", file=sys.stderr)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
