"""``pam reproduce``: the paper's 15 exhaust experiments, its tables and figures, from one call."""
from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pam_casadi import plots
from pam_casadi.actuator import initial_state
from pam_casadi.data import STEADY_COLUMNS, load_datasheet, load_steady_table, write_csv
from pam_casadi.errors import PamError
from pam_casadi.experiments import DEFLATE_FILL, FILL_START_S, deflate_then_fill, exhaust_pulse
from pam_casadi.force import polynomial
from pam_casadi.metrics import STEADY_FINAL_COLUMNS as COLUMNS
from pam_casadi.metrics import overshoot_percent, rmse_by_column
from pam_casadi.params import P0_KPA, PAPER_F0_N, default_parameters, force_fit, volume_geometry
from pam_casadi.paths import data_file
from pam_casadi.progress import progress
from pam_casadi.simulate import Simulator
from pam_casadi.steady import predict_steady_table

from ._types import Echo

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet

    from .identify import Columns

_log = logging.getLogger(__name__)

#: Paper, Table 1 and section 4 (for side-by-side printing only; never used in a fit).
PAPER_FIT = {"sse": 5.1884e5, "r_square": 0.9918, "adj_r_square": 0.9912, "rmse": 44.4159}
PAPER_OVERSHOOT = {0.1: {"plant": 15.4, "paper_model": 13.6},
                   0.3: {"plant": 1.5, "paper_model": 3.3}}
REFERENCE_VOLUME = [1.6e-4, -6.4e-4, 5.5e-4, 0.8e-4]


OUTPUT_FILES = {"summary.json", "steady_states_ours.csv", "fig04_force_surface.png",
                "fig07_relative_errors.png", "fig14_force_responses.png",
                "fig16_pressure_responses.png"}
MARKER = "pam reproduce"


def _own_previous_run(folder: Path) -> bool:
    """True if ``folder`` holds only what an earlier ``pam reproduce`` wrote there."""
    try:
        with open(folder / "summary.json") as f:
            if json.load(f).get("written_by") != MARKER:
                return False
    except (OSError, ValueError, AttributeError):
        return False
    for p in folder.iterdir():
        if not (p.is_file() and (p.name in OUTPUT_FILES or
                                 (p.name.startswith("fig") and p.suffix == ".png"))):
            return False
    return True


def relative_error(model: ArrayLike, measured: ArrayLike) -> NDArray[np.float64]:
    return 100.0 * (np.asarray(model) - np.asarray(measured)) / np.asarray(measured)


def run(out_dir: Path | str, params: ParameterSet | None = None, method: str = "cvodes",
        force: bool = False, echo: Echo = print) -> dict[str, Any]:
    """Run every experiment, print the comparison, write plots and tables into ``out_dir``.

    Returns
    -------
    dict
        The summary that is also written to ``out_dir/summary.json``.
    """
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()) and not force and not _own_previous_run(out):
        raise PamError(f"{out}: folder exists and holds files that pam reproduce did not "
                       "write; nothing overwritten (pass --force to replace its files, or "
                       "--out another folder)")
    out.mkdir(parents=True, exist_ok=True)
    params = params or default_parameters()
    t3 = load_steady_table(data_file("table3_measured.csv"))
    t4 = load_steady_table(data_file("table4_paper_model.csv"))
    ds = load_datasheet(data_file("festo_20mm_datasheet_points.csv"))
    summary: dict[str, Any] = {"written_by": MARKER}
    summary.update(_submodels(params, echo))
    ours, steady = _steady_states(params, t3, t4, out, method, echo)
    summary["steady"] = steady
    summary["overshoot_percent"] = _dynamics(params, t3, t4, ours, out, method, echo)
    plots.force_surface(ds, params.force_coefficients(), out / "fig04_force_surface.png")
    summary["measured_muscle_data"] = _measured_muscle_data(t3, out, method, echo)
    with open(out / "summary.json", "w") as f:
        json.dump(summary, f, indent=2, default=float)
    echo(f"\nWrote plots, steady_states_ours.csv and summary.json to {out}/")
    return summary


def _submodels(params: ParameterSet, echo: Echo) -> dict[str, Any]:
    """Print and return the force fit (eq. 3, Table 1), the volume law and the calibration."""
    summary = {}
    fit = force_fit()
    f0 = float(polynomial(params["k0"], P0_KPA, params.force_coefficients()))
    echo("Static force, eq. (3), fitted to %d FESTO datasheet points (k/0.25, p/600 kPa scaled)"
         % fit.n_points)
    echo(f"  {'':14s}{'SSE':>12s}{'R-square':>10s}{'adj R-sq':>10s}{'RMSE [N]':>10s}")
    echo(f"  {'paper Table 1':14s}{PAPER_FIT['sse']:12.4g}{PAPER_FIT['r_square']:10.4f}"
         f"{PAPER_FIT['adj_r_square']:10.4f}{PAPER_FIT['rmse']:10.2f}")
    echo(f"  {'ours':14s}{fit.sse:12.4g}{fit.r_square:10.4f}{fit.adj_r_square:10.4f}"
         f"{fit.rmse:10.2f}")
    echo(f"  F(k = 10.8 %, 548 kPa) = {f0:.1f} N   (paper Table 2: F0 = {PAPER_F0_N} N)")
    summary["force_fit"] = {"ours": {"sse": fit.sse, "r_square": fit.r_square,
                                     "adj_r_square": fit.adj_r_square, "rmse": fit.rmse,
                                     "n_points": fit.n_points},
                            "paper": PAPER_FIT, "F0_n": f0, "paper_F0_n": PAPER_F0_N}
    geo = volume_geometry(params["l0_m"])
    vc = params.volume_coefficients()
    echo(f"Volume, eq. (9): braid angle {np.degrees(geo.alpha0_rad):.1f} deg from datasheet "
         f"F(0, p); V = {vc[0]:.3g} k^3 + {vc[1]:.3g} k^2 + {vc[2]:.3g} k + {vc[3]:.3g} m3")
    for k in (0.0, params["k0"], 0.2):
        ours = np.polyval(vc, k) * 1e6
        ref = np.polyval(REFERENCE_VOLUME, k) * 1e6
        echo(f"  V({100 * k:4.1f} %) = {ours:6.1f} cm3   (public re-implementation: {ref:6.1f})")
    summary["volume"] = {"coefficients_m3": vc, "alpha0_deg": float(np.degrees(geo.alpha0_rad)),
                         "reference_coefficients_m3": REFERENCE_VOLUME}
    echo(f"Gear radius from Table 4 (k2 - k0 = r theta / l0): r = {1e3 * params['r_m']:.2f} mm")
    echo(f"Calibrated to Table 4: C = {params['C_m3_per_s_pa']:.4g} m3/(s Pa) "
         f"(datasheet 2.6167e-9), K_S = {params['K_S_N']:.4g} N; supply "
         f"{(params['p_supply_pa'] - params['p_atm_pa']) / 1e3:g} kPa")

    return summary


def _steady_states(params: ParameterSet, t3: Columns, t4: Columns, out: Path, method: str,
                   echo: Echo) -> tuple[Columns, dict[str, Any]]:
    """The 15 exhaust experiments settled: Tables 3 / 4 / ours, RMSE, Fig. 7."""
    _log.info("Simulating the 15 exhaust experiments (muscle 2, both muscles at 548 kPa) ...")
    ours = predict_steady_table(t4, params, method=method)
    write_csv(out / "steady_states_ours.csv", STEADY_COLUMNS, ours, force=True)
    labels = {"p1_final_kpa": "p1 [kPa]", "p2_final_kpa": "p2 [kPa]",
              "k2_final_percent": "k2 [%]", "theta_final_deg": "theta [deg]"}
    head = f"{'T0':>4s} |" + "|".join(f"{labels[c]:^26s}" for c in COLUMNS)
    echo("\nSteady states: measured (Table 3) / paper model (Table 4) / ours")
    echo(head)
    for i, t in enumerate(t4["t_open_s"]):
        cells = [f"{t3[c][i]:7.1f} {t4[c][i]:7.1f} {ours[c][i]:7.1f}  " for c in COLUMNS]
        echo(f"{t:4.1f} |" + "|".join(f" {s:25s}" for s in cells))
    rm_ours_t4 = rmse_by_column(ours, t4)
    rm_ours_t3 = rmse_by_column(ours, t3)
    rm_t4_t3 = rmse_by_column(t4, t3)
    echo("\nRMSE             " + "".join(f"{labels[c]:>13s}" for c in COLUMNS))
    for name, r in (("ours vs Table 4", rm_ours_t4), ("ours vs Table 3", rm_ours_t3),
                    ("paper vs Table 3", rm_t4_t3)):
        echo(f"{name:17s}" + "".join(f"{r[c]:13.2f}" for c in COLUMNS))
    rel_ours = {c: relative_error(ours[c], t3[c]) for c in COLUMNS}
    rel_paper = {c: relative_error(t4[c], t3[c]) for c in COLUMNS}
    echo("Relative error vs measured (Fig. 7), mean |delta| [%]:  "
         + ", ".join(f"{labels[c]} ours {np.mean(np.abs(rel_ours[c])):.1f} / paper "
                     f"{np.mean(np.abs(rel_paper[c])):.1f}" for c in COLUMNS))
    steady = {"rmse_ours_vs_table4": rm_ours_t4, "rmse_ours_vs_table3": rm_ours_t3,
                         "rmse_paper_vs_table3": rm_t4_t3,
                         "mean_abs_relative_error_percent": {
                             "ours": {c: float(np.mean(np.abs(rel_ours[c]))) for c in COLUMNS},
                             "paper": {c: float(np.mean(np.abs(rel_paper[c]))) for c in COLUMNS}}}
    plots.relative_errors(t4["t_open_s"], {
        labels[c]: (rel_ours[c], rel_paper[c]) for c in COLUMNS},
        out / "fig07_relative_errors.png", "Relative errors of predicted steady states (Fig. 7)")

    return ours, steady


def _dynamics(params: ParameterSet, t3: Columns, t4: Columns, ours: Columns, out: Path, method: str,
              echo: Echo) -> dict[str, Any]:
    """Overshoot figures against the paper's, and the plots of Figs. 8-18."""
    sim = Simulator(method, dt_out=1e-3)
    traces = {}
    for t in progress(t4["t_open_s"], desc="exhaust pulse traces", logger=_log, unit="trace"):
        traces[t] = sim.simulate(exhaust_pulse(t)[0], 2.0, initial_state(params), params)
    echo("\nOvershoot of the position response beyond its final value ('amplitude reduction'):")
    overshoot = {}
    for t, ref in PAPER_OVERSHOOT.items():
        i = int(np.argmin(np.abs(t4["t_open_s"] - t)))
        tr = traces[t4["t_open_s"][i]]
        ov = overshoot_percent(tr.t_s, tr.y["theta_deg"], ours["theta_final_deg"][i])
        echo(f"  T0 = {t} s: plant {ref['plant']} %, paper model {ref['paper_model']} %, "
             f"ours {ov:.1f} %")
        overshoot[str(t)] = {**ref, "ours": ov}
    five = [0.1, 0.3, 0.5, 0.7, 0.9]
    sel = {f"T0 = {t} s": traces[t4["t_open_s"][int(np.argmin(np.abs(t4['t_open_s'] - t)))]]
           for t in five}
    for fig_no, t in zip(range(8, 13), five):
        i = int(np.argmin(np.abs(t4["t_open_s"] - t)))
        plots.response_family(
            {f"ours, T0 = {t} s": traces[t4["t_open_s"][i]]}, "theta_deg", "theta [deg]",
            out / f"fig{fig_no:02d}_position_T0_{t}.png",
            f"Position response, T0 = {t} s (dashed: measured final, dotted: paper model)",
            finals={f"ours, T0 = {t} s": [(t3["theta_final_deg"][i], "--"),
                                         (t4["theta_final_deg"][i], ":")]})
    plots.response_family({k: v for k, v in sel.items()}, "force2_n", "muscle force F2 [N]",
                          out / "fig14_force_responses.png",
                          "Simulated muscle-2 force, five valve openings (Fig. 14)")
    plots.response_family({k: v for k, v in sel.items()}, "p2_kpa", "p2 [kPa]",
                          out / "fig16_pressure_responses.png",
                          "Simulated muscle-2 pressure, five valve openings (Fig. 16)")
    for fig_no, (t_def, t_inf) in zip((17, 18), DEFLATE_FILL):
        sched, duration = deflate_then_fill(t_def, t_inf)
        tr = sim.simulate(sched, duration, initial_state(params), params)
        plots.trace_plot(tr, out / f"fig{fig_no}_deflate_{t_def}_inflate_{t_inf}.png",
                         f"Exhaust muscle 2 for {t_def} s, then fill it for {t_inf} s at "
                         f"{FILL_START_S:g} s")
    return overshoot


def _measured_muscle_data(t3: Columns, out: Path, method: str, echo: Echo) -> dict[str, Any]:
    """Section "measured muscle data": the force law and the inlet pulses refitted to the
    built-in isometric tests of real 20 mm FESTO muscles (data/README.md), and the
    'measured' preset (datasheet set with the measured force law) next to the calibrated
    one on Table 3."""
    from identification.force_map import datasheet_law, force_map_plot, refit_force_map
    from identification.pulses import candidate_name, fit_pulses, pulse_plot, usable_rows
    from pam_casadi.data import load_force_map, load_pulses
    from pam_casadi.params import default_parameters
    echo("\nMeasured muscle data (isometric tests of 20 mm FESTO muscles, data/README.md)")
    fm = load_force_map(data_file("festo20_plateaus.csv"))
    res = refit_force_map(fm, default_parameters("datasheet"), "length", "braid")
    echo("  Force map, each rest length held out in turn: RMSE [N] inflate / exhaust")
    echo(f"  {'held out':14s}{'datasheet':>16s}{'eq.(3) refit':>16s}{'braid law':>16s}"
         f"{'gain':>14s}")

    def c(d: Mapping[str, float]) -> str:
        return f"{d['inflate']:.0f} / {d['exhaust']:.0f}"

    for r in res.folds:
        g = r["ratio_braid"]
        echo(f"  {r['held_out']:14s}{c(r['datasheet']):>16s}{c(r['polynomial']):>16s}"
             f"{c(r['braid']):>16s}   x{g['inflate']:.2f} / x{g['exhaust']:.2f}")
    force_map_plot(fm, {"datasheet": datasheet_law(), "polynomial": res.fits["polynomial"].params,
                        "braid": res.fits["braid"].params},
                   out / "fig_measured_force_map.png",
                   "Measured (dots: inflate, open: exhaust) vs model force, per contraction")
    pu = load_pulses(data_file("festo20_pulses.csv"))
    rows = usable_rows(pu)
    pulses = {}
    echo("  Inlet pulses (rise per pulse, all usable pulses fitted; iso6358-2: the valve's "
         "subsonic index fitted):")
    p_atm = default_parameters("datasheet")["p_atm_pa"]  # the fits' start; not fitted
    models = {}
    for law, form in (("geometric", "iso6358-1"), ("geometric+dead", "iso6358-1"),
                      ("reference+dead", "iso6358-2")):
        pf = fit_pulses(pu, rows, law, None, form)
        name = candidate_name(law, form)
        models[name] = pf.model
        pulses[name] = {"values": pf.values, "rmse_kpa": pf.rmse_kpa, "on_bound": pf.on_bound}
        echo(f"    {name:27s} RMSE {pf.rmse_kpa:.2f} kPa, C = {pf.values['C_m3_per_s_pa']:.3g} "
             f"m3/(s Pa), supply {(pf.values['p_supply_pa'] - p_atm) / 1e3:.0f} kPa, lost "
             f"opening {1e3 * pf.values['t_lost_s']:.2f} ms"
             + (f", dead volume {1e6 * pf.values['dead_volume_m3']:.1f} cm3"
                if "dead_volume_m3" in pf.values else "")
             + (f", m = {pf.values['subsonic_index_m']:.2f}"
                if "subsonic_index_m" in pf.values else "")
             + (f"; ON BOUND: {', '.join(pf.on_bound)}" if pf.on_bound else ""))
    pulse_plot(pu, models, out / "fig_measured_pulses.png")
    heat = _heat_exchange(out, echo)
    meas = default_parameters("measured")
    pred = predict_steady_table(t3, meas, method=method)
    rm = rmse_by_column(pred, t3)
    echo("  Preset 'measured' (datasheet set, measured force law, nothing fitted to the "
         "actuator) vs Table 3, RMSE: " + ", ".join(f"{c} {rm[c]:.2f}" for c in COLUMNS))
    return {"force_map": {"folds": res.folds, "fit_rmse": res.overall,
                          "braid": res.fits["braid"].values},
            "pulses": pulses, "heat_exchange": heat, "measured_preset_rmse_vs_table3": rm}


def _heat_exchange(out: Path, echo: Echo) -> dict[str, Any]:
    """The raw pressure series between inlet pulses: isothermal against thermal model
    (all series; ``pam identify --series`` adds each rest length held out)."""
    from identification.heat_exchange import MODELS, drop_scores, fit_series, prepare, series_plot
    from pam_casadi.data import load_pressure_series
    data = load_pressure_series(data_file("festo20_series.csv"))
    series = prepare(data)
    echo(f"  Pressure between inlet pulses ({len(series)} raw series; the fall of each "
         "plateau is the air cooling after the pulse):")
    fits, rec = {}, {}
    for m in MODELS:
        fits[m] = fit_series(data, series, m)
        d = drop_scores(data, series, fits[m])
        rec[m] = {"values": fits[m].values, "rmse_kpa": fits[m].rmse_kpa, "plateau_fall": d,
                  "on_bound": fits[m].on_bound}
        echo(f"    {m:10s} RMSE {fits[m].rmse_kpa:.2f} kPa; plateau fall measured "
             f"{d['measured_mean_kpa']:.2f} kPa, model {d['model_mean_kpa']:.2f} kPa, "
             f"correlation {d['correlation']:.2f}"
             + (f"; heat-exchange time {fits[m].values['heat_time_s']:.3f} s"
                if "heat_time_s" in fits[m].values else "")
             + (f"; ON BOUND: {', '.join(fits[m].on_bound)}" if fits[m].on_bound else ""))
    series_plot(data, series, fits, out / "fig_measured_heat_exchange.png")
    return rec
