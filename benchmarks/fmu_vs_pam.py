"""FMPy's run of the exported FMU against ``pam simulate``: the plot and figures of the export
validation page.

Usage: ``python benchmarks/fmu_vs_pam.py [--out PNG]`` (default ``bench_out/fmu_vs_pam.png``)

Exports the calibrated model as an FMU, simulates the paper's T0 = 0.5 s exhaust with FMPy
as Model Exchange (FMPy's CVODE, rtol 1e-8) and as Co-Simulation (the FMU's RK4 at 0.1 ms),
and with ``pam_casadi``'s CVODES on the same 1 ms grid; prints the largest differences
(JSON) and plots the three.
"""
import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from fmpy import simulate_fmu  # noqa: E402

from pam_casadi import Simulator, default_parameters  # noqa: E402
from pam_casadi.experiments import exhaust_pulse  # noqa: E402
from pam_casadi.fmu import export_fmu, input_table  # noqa: E402

SIGNALS = ["theta_deg", "p1_kpa", "p2_kpa"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_out/fmu_vs_pam.png")
    args = ap.parse_args(argv)
    params = default_parameters()
    schedule, _ = exhaust_pulse(0.5)
    t_end, dt = 2.0, 1e-3
    ours = Simulator("cvodes", dt_out=dt).simulate(schedule, t_end, params=params)
    runs, diff = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        fmu = export_fmu(Path(tmp) / "actuator.fmu", params)
        for kind, opts in (("ModelExchange", {"relative_tolerance": 1e-8}), ("CoSimulation", {})):
            res = simulate_fmu(str(fmu), fmi_type=kind, stop_time=t_end, output_interval=dt,
                               input=input_table(schedule, t_end), output=SIGNALS, **opts)
            i = np.searchsorted(res["time"], ours.t_s + 1e-9, side="right") - 1
            runs[kind] = {c: res[c][i] for c in SIGNALS}
            diff[kind] = {c: float(np.max(np.abs(runs[kind][c] - ours.y[c]))) for c in SIGNALS}
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, c in zip(axes, SIGNALS):
        ax.plot(ours.t_s, ours.y[c], "k-", lw=2.5, label="pam simulate (CVODES)")
        ax.plot(ours.t_s, runs["ModelExchange"][c], "C1--", label="FMPy, Model Exchange")
        ax.plot(ours.t_s, runs["CoSimulation"][c], "C0:", lw=2, label="FMPy, Co-Simulation")
        ax.set_ylabel(c)
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[0].set_title("T0 = 0.5 s exhaust: the exported FMU in FMPy against pam_casadi")
    axes[-1].set_xlabel("t [s]")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(json.dumps({"max_abs_difference": diff, "plot": str(out)}, indent=2))


if __name__ == "__main__":
    main()
