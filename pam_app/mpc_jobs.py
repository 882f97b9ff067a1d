"""``pam schedule`` and ``pam mpc``: options in, files and summaries out."""
from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mpc import (
    LoopSettings,
    OcpSettings,
    Reference,
    RoundingSettings,
    plan,
    run_closed_loop,
    single_pulse,
)
from mpc.schedule import valve_rows
from pam_casadi import plots
from pam_casadi.data import TRACE_COLUMNS, VALVE_COLUMNS, load_steady_table, write_csv
from pam_casadi.errors import PamError
from pam_casadi.io import check_writable, write_text_safely
from pam_casadi.paths import data_file

from ._types import Echo

if TYPE_CHECKING:
    from mpc import ClosedLoopResult
    from pam_casadi.params import ParameterSet
    from pam_casadi.schedule import ValveSchedule

_log = logging.getLogger(__name__)


def _write_valve_csv(path: Path | str, sched: ValveSchedule, force: bool) -> None:
    write_csv(path, VALVE_COLUMNS, {"t_s": sched.t_s, "valve1": sched.valve1.astype(int),
                                    "valve2": sched.valve2.astype(int)}, force=force)


def schedule_command(params: ParameterSet, target_deg: float, from_deg: float | None = None,
                     horizon: float = 1.0, dt: float = 0.02, solver: str = "ipopt",
                     rounding: str = "cia", max_switches: int | None = None, min_dwell: int = 1,
                     bonmin: bool = False, bonmin_time_limit: float = 120.0, single: bool = False,
                     json_out: Path | str | None = None, valve_csv: Path | str | None = None,
                     plot: Path | str | None = None, force: bool = False,
                     echo: Echo = print) -> dict[str, Any]:
    for p in (json_out, valve_csv, plot):
        if p:
            check_writable(p, force)
    if single:
        if from_deg not in (None, 0):
            raise PamError("--single-pulse starts from the paper's set-up (theta = 0)")
        res = single_pulse(params, target_deg, load_steady_table(data_file("table3_measured.csv")))
        echo(f"single exhaust pulse of muscle {res['muscle']}: t_open = {res['t_open_s']:.4f} s "
             f"settles at {target_deg:g} deg")
        if res.get("measured_t_open_s") is not None:
            echo(f"  Table 3 (measured plant), interpolated: {res['measured_t_open_s']:.4f} s "
                 f"(model - measured = {1e3 * res['difference_s']:+.1f} ms)")
        elif res["muscle"] == 2:
            echo("  outside the range of Table 3's measurements")
        from pam_casadi.schedule import ValveSchedule
        sched = ValveSchedule.pulse(res["t_open_s"], res["muscle"] or 2)
        out = {"single_pulse": res, "t_s": sched.t_s.tolist(), "valve1": sched.valve1.tolist(),
               "valve2": sched.valve2.tolist(), "status": {"single_pulse": "solved"}}
    else:
        s = OcpSettings(horizon_s=horizon, dt=dt, solver=solver)
        out = plan(params, target_deg, from_deg, s, rounding, max_switches, min_dwell, bonmin,
                   bonmin_time_limit)
        sched = valve_rows(out)
        echo(f"schedule: {len(out['t_s'])} intervals of {dt * 1e3:g} ms; predicted final "
             f"angle {out['predicted']['theta_deg'][-1]:.2f} deg (target {target_deg:g})")
    if json_out:
        write_text_safely(json_out, json.dumps(out, indent=2, default=float) + "\n", force=force)
        echo(f"wrote {json_out}")
    if valve_csv:
        _write_valve_csv(valve_csv, sched, force)
        echo(f"wrote {valve_csv} (replay: pam simulate --valve-file {valve_csv})")
    if plot and not single:
        _schedule_plot(out, plot)
        echo(f"wrote {plot}")
    return out


def _schedule_plot(out: Mapping[str, Any], path: Path | str) -> None:
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    pr = out["predicted"]
    ax[0].plot(pr["t_s"], pr["theta_deg"])
    ax[0].axhline(out["target_deg"], ls="--", color="k", lw=0.8)
    ax[0].set_ylabel("theta [deg]")
    ax[1].plot(pr["t_s"], pr["p1_kpa"], label="p1")
    ax[1].plot(pr["t_s"], pr["p2_kpa"], label="p2")
    ax[1].set_ylabel("p [kPa]")
    ax[1].legend(fontsize=8)
    t = np.r_[out["t_s"], pr["t_s"][-1]]
    ax[2].step(t, np.r_[out["valve1"], out["valve1"][-1]], where="post", label="valve1")
    ax[2].step(t, np.r_[out["valve2"], out["valve2"][-1]] - 0.05, where="post", label="valve2")
    ax[2].set_yticks([-1, 0, 1], ["exhaust", "hold", "fill"])
    ax[2].set_xlabel("t [s]")
    ax[2].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].set_title(f"pam schedule to {out['target_deg']:g} deg")
    plots._save(fig, path)


def parse_reference(spec: str | None, dwell: float) -> Reference:
    if spec is None:
        raise PamError("--reference is required: a step list like -10,-25,-5 or a CSV file")
    if Path(spec).suffix == ".csv" or Path(spec).exists():
        return Reference.from_csv(spec)
    try:
        targets = [float(v) for v in spec.split(",") if v.strip()]
    except ValueError:
        raise PamError(f"--reference '{spec}': expected degrees separated by commas, or a "
                       "CSV file with columns t_s,theta_deg") from None
    return Reference.steps_of(targets, dwell)


def mpc_command(ctrl_params: ParameterSet, plant_params: ParameterSet, reference: Reference,
                horizon: float = 0.5, dt: float = 0.02, solver: str = "ipopt",
                noise_deg: float = 0.05, noise_kpa: float = 1.0, seed: int = 0,
                json_out: Path | str | None = None, csv_out: Path | str | None = None,
                plot: Path | str | None = None, force: bool = False, scheme: str = "rti",
                echo: Echo = print, settle_band: float = 0.5, estimator: str = "ekf",
                valve_timing: str = "interval") -> tuple[dict[str, Any], dict[str, list[float]]]:
    for p in (json_out, csv_out, plot):
        if p:
            check_writable(p, force)
    s = OcpSettings(horizon_s=horizon, dt=dt, solver=solver)
    loop = LoopSettings(noise_deg=noise_deg, noise_kpa=noise_kpa, seed=seed,
                        settle_band_deg=settle_band, estimator=estimator)
    rounding = RoundingSettings.valve_timing(valve_timing)
    _log.info("closed loop: %g s at %g Hz, horizon %g s, %s, scheme %s, estimator %s, valve "
              "timing %s, valve delay %g ms in the prediction", reference.duration, 1 / dt,
              horizon, solver, scheme, estimator, valve_timing,
              1e3 * ctrl_params["valve_delay_s"])
    result = run_closed_loop(ctrl_params, plant_params, reference, s, loop, scheme=scheme,
                             rounding=rounding)
    res, log = result.to_dict(), result.log
    echo(f"tracking RMSE {res['tracking_rmse_deg']:.3f} deg; solve time median "
         f"{res['solve_time_ms']['median']:.2f} ms, p95 {res['solve_time_ms']['p95']:.2f}, max "
         f"{res['solve_time_ms']['max']:.2f}; switches {res['switches']}; air "
         f"{res['air_nl']:.2f} NL; fallbacks {res['fallbacks']['count']}")
    for st in res["steps"]:
        echo(f"  step to {st['target_deg']:g} deg: steady error {st['steady_error_deg']:.3f} "
             f"deg, settling time {st['settling_time_s']}, settled {st['settled']}")
    est = res["estimator"]
    if est["disturbance"]:
        echo("  final disturbance estimates: " + ", ".join(
            f"{k} {v:.3f} (plant {(est['truth'] or {}).get(k, float('nan')):.3f})"
            for k, v in est["disturbance"].items()))
    if json_out:
        write_text_safely(json_out, json.dumps(res, indent=2, default=float) + "\n", force=force)
        echo(f"wrote {json_out}")
    n = len(log["t_s"])
    cols: dict[str, list[Any]] = {"experiment": ["mpc"] * n,
                                  **{k: log[k] for k in TRACE_COLUMNS[1:]}}
    if csv_out:
        write_csv(csv_out, TRACE_COLUMNS, cols, force=force)
        echo(f"wrote {csv_out}")
    if plot:
        _mpc_plot(result, reference, plot)
        echo(f"wrote {plot}")
    return res, log


def _mpc_plot(result: ClosedLoopResult, reference: Reference, path: Path | str) -> None:
    """Angle, pressures, valves and (with an estimator) the disturbance estimates against
    the plant's values (its load torque and conductance relative to the controller's)."""
    import matplotlib.pyplot as plt
    log, est = result.log, result.estimates
    fig, ax = plt.subplots(4 if est else 3, 1, figsize=(8, 9 if est else 7), sharex=True)
    t = np.array(log["t_s"])
    ax[0].plot(t, log["theta_deg"], label="plant")
    ax[0].plot(t, reference(t), "k--", lw=0.8, label="reference")
    ax[0].set_ylabel("theta [deg]")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, log["p1_kpa"], label="p1")
    ax[1].plot(t, log["p2_kpa"], label="p2")
    ax[1].set_ylabel("p [kPa]")
    ax[1].legend(fontsize=8)
    ax[2].step(t, log["valve1"], where="post", label="valve1")
    ax[2].step(t, np.array(log["valve2"]) - 0.05, where="post", label="valve2")
    ax[2].set_yticks([-1, 0, 1], ["exhaust", "hold", "fill"])
    ax[2].set_xlabel("t [s]")
    if est:
        truth = result.estimator["truth"] or {}
        for name in (k for k in est if k != "t_s"):
            line, = ax[3].plot(est["t_s"], est[name], label=f"{name} (estimate)")
            if name in truth:
                ax[3].axhline(truth[name], ls="--", lw=0.8, color=line.get_color())
        ax[3].set_ylabel("disturbance\n[N m] / [-]")
        ax[3].legend(fontsize=7, title="dashed: plant", title_fontsize=7)
        ax[3].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
    plots._save(fig, path)
