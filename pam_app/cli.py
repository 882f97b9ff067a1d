"""The ``pam`` command line: parses, calls the library, prints. No physics here."""
from __future__ import annotations

import argparse
import logging
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

from pam_casadi.errors import InputError, PamError, SolverError

from .argtypes import count, finite, gauge_kpa, nonnegative, positive

if TYPE_CHECKING:
    from pam_casadi.params import ParameterSet
    from pam_casadi.schedule import ValveSchedule

#: The sub-command parsers of ``pam`` (what ``add_subparsers`` returns).
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"

EPILOG = """Units: pressures are gauge kPa in files and on screen, angles in degrees,
contractions in % on screen. Every command takes --params FILE, a parameter JSON written
by `pam params --json`. No existing file is overwritten without --force.

Output: the results on standard output; progress lines of the fits, solves and loops
there too, as log records (--quiet: none, --verbose: debug records as well); errors on
standard error. --debug, --verbose and --quiet go before or after the command.

Exit status:
  0  success
  1  internal error (a bug): one line; run again with --debug for the traceback
  2  bad input: one message naming the file, row and column (or the argument)
  3  a solver failed or did not converge: the message says what was tried
  (pam fleet: 1 also when some rows failed; 130: interrupted)"""

#: exit status of each outcome (``pam --help`` and docs/cli.md list them)
EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_SOLVER, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

#: The packages whose log records ``pam`` shows (progress of fits, solves, loops).
LOGGERS = ("pam_casadi", "identification", "mpc", "pam_app")
#: The global flags, accepted before or after the command.
GLOBAL_FLAGS = ("--debug", "--verbose", "--quiet")


class _StdoutHandler(logging.StreamHandler):
    """Plain ``%(message)s`` lines on the standard output of the moment (the stream the
    command's own lines go to, so both keep their order, also when it is replaced)."""

    def __init__(self) -> None:
        super().__init__(sys.stdout)
        self.setFormatter(logging.Formatter("%(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stdout
        super().emit(record)


def log_level(verbose: bool, quiet: bool) -> int:
    """The level of the packages' loggers: DEBUG with ``--verbose``, WARNING with
    ``--quiet``, INFO otherwise.

    Raises
    ------
    InputError
        If both flags are given.
    """
    if verbose and quiet:
        raise InputError("give --verbose or --quiet, not both")
    return logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO


def _add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE",
                   help="parameter JSON (default: the built-in calibrated set; see `pam params`)")


def _load_params(args: argparse.Namespace) -> ParameterSet:
    from pam_casadi.params import default_parameters, load_parameters
    if getattr(args, "params", None):
        return load_parameters(args.params)
    return default_parameters(getattr(args, "preset", "calibrated") or "calibrated")


def cmd_params(args: argparse.Namespace) -> int:
    from pam_casadi.params import NAMES, SPEC_BY_NAME
    params = _load_params(args)
    if args.json:
        print(params.to_json())
        return 0
    wn = max(len(n) for n in NAMES)
    wu = max(len(SPEC_BY_NAME[n].unit) for n in NAMES)
    print(f"{'name':{wn}s} {'value':>14s}  {'unit':{wu}s} source")
    for n in NAMES:
        s = SPEC_BY_NAME[n]
        print(f"{n:{wn}s} {params[n]:14.6g}  {s.unit:{wu}s} {s.source}")
    return 0


def _schedule_from_args(args: argparse.Namespace) -> ValveSchedule:
    from pam_casadi.schedule import ValveSchedule
    if args.valve_file:
        return ValveSchedule.from_file(args.valve_file)
    if args.t_open < 0:
        raise InputError(f"--t-open must be >= 0 s, got {args.t_open}")
    return ValveSchedule.pulse(args.t_open, args.muscle, args.mode)


def cmd_simulate(args: argparse.Namespace) -> int:
    from pam_casadi.actuator import check_state, initial_state
    from pam_casadi.data import TRACE_COLUMNS, write_csv
    from pam_casadi.io import check_writable
    from pam_casadi.simulate import Simulator
    params = _load_params(args)
    for out in (args.csv, args.plot):
        if out:
            check_writable(out, args.force)
    schedule = _schedule_from_args(args)
    x0 = check_state(initial_state(params, args.p1_kpa, args.p2_kpa, args.theta_deg), params,
                     "initial state (--theta-deg, --p1-kpa, --p2-kpa)")
    sim = Simulator(args.method, dt_out=args.dt)
    trace = sim.simulate(schedule, args.duration, x0, params)
    if args.csv:
        write_csv(args.csv, TRACE_COLUMNS, trace.columns(args.experiment), force=args.force)
    if args.plot:
        from pam_casadi.plots import trace_plot
        trace_plot(trace, args.plot, f"pam simulate ({args.method})")
    y = {k: v[-1] for k, v in trace.y.items()}
    print(f"t_s={trace.t_s[-1]:.4g} theta_deg={y['theta_deg']:.4f} p1_kpa={y['p1_kpa']:.3f} "
          f"p2_kpa={y['p2_kpa']:.3f} k1_percent={100 * y['k1']:.3f} "
          f"k2_percent={100 * y['k2']:.3f}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import run
    run(args.out, _load_params(args), method=args.method, force=args.force)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    import json

    from pam_casadi.data import load_steady_table
    from pam_casadi.io import check_writable
    from pam_casadi.paths import data_file

    from .calibrate import calibrate, write_calibration
    if args.out:
        check_writable(args.out, args.force)  # refuse before the work, not after
    table = load_steady_table(args.table or data_file("table4_paper_model.csv"))
    res = calibrate(table)
    if args.out:
        write_calibration(res, args.out, force=args.force)
        print(f"wrote {args.out}")
    else:
        print(json.dumps(res, indent=2))
    return 0


def cmd_export_c(args: argparse.Namespace) -> int:
    params = _load_params(args)
    if args.mpc:
        if args.baked or args.substeps != 1:
            raise InputError("--baked and --substeps are options of the dynamics export, not "
                             "of --mpc")
    elif args.estimator != "ekf":
        raise InputError("--estimator is an option of --mpc")
    if args.mpc:
        from mpc import OcpSettings
        from mpc.export_c import export_mpc_c
        files = export_mpc_c(args.out, params, OcpSettings(horizon_s=args.horizon, dt=args.dt),
                             force=args.force, estimator=args.estimator)
        example = "example_mpc"
    else:
        from pam_casadi.export import export_c
        files = export_c(args.out, params, baked=args.baked, force=args.force,
                         substeps=args.substeps)
        example = "example_main"
    for f in files:
        print(f"wrote {f}")
    print(f"build with: make -C {args.out}   (then {args.out}/{example})")
    return 0


def cmd_export_fmu(args: argparse.Namespace) -> int:
    from pam_casadi.fmu import export_fmu
    export_fmu(args.out, _load_params(args), fmi=args.fmi, kind=args.kind,
               cs_step_s=args.cs_step, force=args.force)  # says what it wrote
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from pam_casadi.params import default_parameters, load_parameters

    from .identify import identify, identify_force_map, identify_pulses, identify_series
    measured = sum(bool(x) for x in (args.force_map, args.pulses, args.series))
    if measured and (args.steady or args.traces or measured > 1):
        raise InputError("give one of --force-map, --pulses or --series, alone (not with "
                         "--steady or --traces)")
    # the steady/trace default stays the calibrated set: from the measured force law
    # (--start measured) Table 3's extrapolation target is not met, and --select finds
    # no admissible free set (README)
    from pam_casadi.params import measured_start_parameters
    if args.params:
        nominal = load_parameters(args.params)
    elif measured:
        nominal = default_parameters("datasheet")
    else:
        nominal = measured_start_parameters() if args.start == "measured" \
            else default_parameters("calibrated")
    out = args.out
    report = args.report or (str(Path(out).with_suffix(".md")) if out else None)
    plot = args.plot or (str(Path(out).with_suffix(".png")) if out else None)
    if args.force_map:
        identify_force_map(nominal, args.force_map, args.holdout, args.force_law, out, report,
                           plot, args.force)
        return 0
    if args.pulses:
        identify_pulses(nominal, args.pulses, args.volume_law, out, report, args.force,
                        flow_form=args.flow_form)
        return 0
    if args.series:
        identify_series(nominal, args.series, out, report, plot, args.force)
        return 0
    identify(nominal, steady=args.steady, traces=args.traces,
             free=args.free.split(",") if args.free else None, force_poly=args.force_poly,
             holdout=args.holdout, kfold=args.kfold, sigma=args.sigma,
             steady_weight=args.steady_weight, traces_weight=args.traces_weight,
             n_starts=args.starts, seed=args.seed, max_nfev=args.max_nfev,
             decimate=args.decimate, out=out, report=report, plot=plot, force=args.force,
             method=args.method, ms_interval=args.ms_interval, select=args.select)
    return 0


def cmd_diagnose(args: argparse.Namespace) -> int:
    from .diagnose import diagnose
    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs must be at least 1")
    if args.decimate < 1:
        raise InputError("--decimate must be at least 1")
    diagnose(args.data, _load_params(args), effects=args.effects, holdout=args.holdout,
             json_out=args.json, report_out=args.report, plots=args.plots, jobs=args.jobs,
             decimate=args.decimate, free=args.free.split(",") if args.free else None,
             force=args.force, max_effects=args.max_effects, table_rest=args.table_rest)
    return 0


def cmd_predict(args: argparse.Namespace) -> int:
    from .identify import predict, predict_force_map, predict_pulses
    given = [x for x in (args.steady, args.traces, args.force_map, args.pulses) if x]
    if len(given) != 1:
        raise InputError("give exactly one of --steady, --traces, --force-map or --pulses")
    if args.force_map:
        predict_force_map(_load_params(args), args.force_map, args.out, args.force)
    elif args.pulses:
        predict_pulses(_load_params(args), args.pulses, args.out, args.force)
    else:
        predict(_load_params(args), steady=args.steady, traces=args.traces, out=args.out,
                force=args.force)
    print(f"wrote {args.out}")
    return 0


def _check_targets(targets_deg: Sequence[float], option: str) -> None:
    """Targets must lie inside the OCP's angle bounds (where the arm can go)."""
    from mpc.ocp import OcpSettings
    lo, hi = OcpSettings().theta_bounds_deg
    bad = [t for t in targets_deg if not lo < t < hi]
    if bad:
        raise InputError(f"{option}: target(s) {bad} deg outside the arm's range "
                         f"({lo:g}, {hi:g}) deg")


def cmd_schedule(args: argparse.Namespace) -> int:
    from .mpc_jobs import schedule_command
    if args.target_deg is None:
        raise InputError("--target-deg is required")
    _check_targets([args.target_deg], "--target-deg")
    schedule_command(_load_params(args), args.target_deg, args.from_deg, args.horizon, args.dt,
                     args.solver, args.rounding, args.max_switches, args.min_dwell, args.bonmin,
                     args.bonmin_time_limit, args.single_pulse, args.json, args.valve_csv,
                     args.plot, args.force)
    return 0


def cmd_mpc(args: argparse.Namespace) -> int:
    from pam_casadi.params import load_parameters

    from .mpc_jobs import mpc_command, parse_reference
    ctrl = _load_params(args)
    plant = load_parameters(args.plant_params) if args.plant_params else ctrl
    ref = parse_reference(args.reference, args.dwell)
    _check_targets(list(ref.theta_deg), "--reference")
    mpc_command(ctrl, plant, ref, args.horizon, args.dt, args.solver, args.noise_deg,
                args.noise_kpa, args.seed, args.json, args.csv, args.plot, args.force,
                args.scheme, settle_band=args.settle_band, estimator=args.estimator,
                valve_timing=args.valve_timing)
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    from .synth import read_effects, synth_command
    synth_command(_load_params(args), read_effects(args.effects_json, args.effect),
                  args.experiments, args.out, args.steady, n_random=args.n_random,
                  duration=args.duration, dt=args.dt, noise_deg=args.noise_deg,
                  noise_kpa=args.noise_kpa, noise_n=args.noise_n, seed=args.seed,
                  force=args.force)
    return 0


def cmd_fleet(args: argparse.Namespace) -> int:
    from .fleet import run_fleet
    if args.report:
        from .fleet_report import write_report
        if args.manifest:
            raise InputError("--report DIR rebuilds the report only: give no MANIFEST")
        write_report(args.report)
        return 0
    if not args.manifest or not args.out:
        raise InputError("give MANIFEST.csv and --out DIR (or --report DIR)")
    summary = run_fleet(args.manifest, args.out, args.job,
                        args.free.split(",") if args.free else None, args.scheduler,
                        args.workers)
    print(f"pam fleet: {summary['ran']} run, {summary['skipped']} skipped (unchanged), "
          f"{len(summary['failed'])} failed, {summary['wall_s']:.1f} s")
    for rec in summary["failed"]:
        print(f"  failed: row {rec['row']} ({rec['actuator']} {rec['date']}): "
              f"{rec.get('error')}", file=sys.stderr)
    return 1 if summary["failed"] else 0


def cmd_synth_fleet(args: argparse.Namespace) -> int:
    from .synth_fleet import synth_fleet
    synth_fleet(args.out, args.actuators, args.days, args.seed, force=args.force)
    return 0


def _parser_params(sub: Subparsers) -> None:
    p = sub.add_parser("params", help="print the parameter set (name, value, unit, source)",
                       description="Print the parameter set. With --json, print the parameter "
                       "file that every --params option reads.")
    p.add_argument("--json", action="store_true", help="print the JSON parameter file")
    p.add_argument("--preset", choices=["calibrated", "datasheet", "measured"],
                   default="calibrated",
                   help="built-in set: calibrated to Table 4 (default), datasheet values only, "
                   "or datasheet with the force law measured on real muscles")
    _add_params(p)
    p.set_defaults(func=cmd_params)


def _parser_simulate(sub: Subparsers) -> None:
    p = sub.add_parser(
        "simulate", help="simulate one experiment and write its trace",
        description="Simulate one experiment from rest at theta = 0 with both muscles at "
        "548 kPa (the paper's set-up), by default an exhaust pulse of muscle 2. Prints the "
        "final state; --csv writes the trace (columns experiment,t_s,valve1,valve2,theta_deg,"
        "p1_kpa,p2_kpa,force1_n,force2_n), --plot a figure.",
        epilog="Valve codes: -1 exhaust, 0 hold, +1 fill. A --valve-file has columns "
        "t_s,valve1,valve2; each row's codes hold from its t_s until the next row "
        "(both valves hold before the first row).")
    p.add_argument("--t-open", type=nonnegative, default=0.5, metavar="S",
                   help="valve opening time of the pulse [s] (default 0.5)")
    p.add_argument("--mode", choices=["exhaust", "fill"], default="exhaust",
                   help="pulse mode (default exhaust)")
    p.add_argument("--muscle", type=int, choices=[1, 2], default=2,
                   help="muscle whose valve pulses (default 2)")
    p.add_argument("--valve-file", metavar="CSV", help="any valve sequence instead of a pulse")
    p.add_argument("--duration", type=positive, default=2.0, metavar="S",
                   help="simulated time [s] (default 2, the paper's)")
    p.add_argument("--p1-kpa", type=gauge_kpa, default=548.0,
                   help="initial gauge pressure, muscle 1")
    p.add_argument("--p2-kpa", type=gauge_kpa, default=548.0,
                   help="initial gauge pressure, muscle 2")
    p.add_argument("--theta-deg", type=finite, default=0.0, help="initial arm angle [deg]")
    p.add_argument("--method", choices=["cvodes", "idas", "rk4"], default="cvodes",
                   help="integrator (default cvodes; rk4 is fixed-step 0.1 ms)")
    p.add_argument("--dt", type=positive, default=1e-3, metavar="S",
                   help="output sample period [s] (default 0.001)")
    p.add_argument("--experiment", default="sim", help="name in the CSV's experiment column")
    p.add_argument("--csv", metavar="OUT", help="write the trace CSV")
    p.add_argument("--plot", metavar="OUT.png", help="write a plot")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    _add_params(p)
    p.set_defaults(func=cmd_simulate)


def _parser_reproduce(sub: Subparsers) -> None:
    p = sub.add_parser(
        "reproduce", help="the paper's 15 experiments: tables, errors and figures",
        description="Simulate the 15 exhaust experiments of the paper's Tables 3 and 4, print "
        "measured / paper-model / our steady states with RMSE and relative errors (Fig. 7), "
        "the dynamic overshoot figures, and write plots like Figs. 4, 7-18.")
    p.add_argument("--out", default="pam_reproduce", metavar="DIR",
                   help="folder for plots and tables (default ./pam_reproduce)")
    p.add_argument("--method", choices=["cvodes", "idas", "rk4"], default="cvodes")
    p.add_argument("--force", action="store_true", help="replace files in a non-empty --out")
    _add_params(p)
    p.set_defaults(func=cmd_reproduce)


def _parser_calibrate(sub: Subparsers) -> None:
    p = sub.add_parser(
        "calibrate", help="refit the effective conductance and K_S to a steady table",
        description="Fit the effective flow quantity (conductance or dead volume, whichever "
        "fits better) to the p2 column and K_S to the angle column of a steady-state table "
        "(default the paper's Table 4), starting from the datasheet parameters.")
    p.add_argument("--table", metavar="CSV", help="steady-state table (default Table 4)")
    p.add_argument("--out", metavar="JSON", help="write the result (default: print it)")
    p.add_argument("--force", action="store_true", help="overwrite --out")
    p.set_defaults(func=cmd_calibrate)


def _parser_identify(sub: Subparsers) -> None:
    """Long on purpose: argparse declarations, one per option."""
    p = sub.add_parser(
        "identify", help="refit parameters to measurements, validated on held-out data",
        description="Least-squares refit of named parameters (exact CasADi derivatives, "
        "bounded trust-region Gauss-Newton, several starts) to a steady-state table and/or "
        "trace CSV. Held-out rows/experiments never enter the fit; the report gives train and "
        "held-out RMSE per column next to the paper's own model, standard errors, "
        "correlations and which parameters the data cannot determine. Without data options "
        "it fits the paper's Table 3 (odd rows fitted, even rows held out).",
        epilog="Steady tables: each row simulated from rest at theta = 0 with its initial "
        "pressures, muscle 2 exhausted for t_open_s, then settled. Traces: each experiment "
        "simulated from its first sample with its own valve columns.")
    p.add_argument("--steady", metavar="CSV", help="steady-state table")
    p.add_argument("--traces", metavar="CSV", help="trace CSV (experiment,t_s,valve1,...)")
    p.add_argument("--force-map", metavar="CSV", help="isometric force measurements "
                   "(rest_length_m,contraction,pressure_kpa,force_n[,phase,test]): refit the "
                   "static force law (eq. 3 and the braid law); --holdout length (default), "
                   "contraction, none or rest lengths in m")
    p.add_argument("--force-law", choices=["braid", "polynomial", "braid+bladder"],
                   default="braid", help="with --force-map: the law the output file carries "
                   "(default braid; braid+bladder: the braid law with the bladder's own "
                   "stiffness, bladder_stiffness_n, fitted too)")
    p.add_argument("--pulses", metavar="CSV", help="pressure rise per inlet pulse "
                   "(rest_length_m,contraction,pulse_ms,p_before_kpa,p_after_kpa): fit the "
                   "inlet conductance, supply pressure, lost opening and volume law")
    p.add_argument("--volume-law", choices=["geometric", "reference", "geometric+dead",
                                            "reference+dead"],
                   help="with --pulses: the volume law to keep (default: the best held out)")
    p.add_argument("--flow-form", choices=["iso6358-1", "iso6358-2"],
                   help="with --pulses: the valve's flow form to keep: iso6358-1 (eq. (6), "
                   "subsonic index 0.5) or iso6358-2 (index fitted); default: the best held "
                   "out")
    p.add_argument("--series", metavar="CSV", help="raw pressure series of isometric "
                   "muscles filled by inlet pulses (rest_length_m,contraction,t_s,pulse_ms,"
                   "pressure_kpa[,test]): the air's heat exchange, isothermal against thermal "
                   "model, each rest length held out in turn")
    p.add_argument("--free", metavar="NAMES",
                   help="comma list of parameters to fit (vector names, see `pam params`); "
                   "default R_m2s,k0,C_m3_per_s_pa,dead_volume_m3,r_m,k0_offset,K_S_N plus "
                   "the force surface as --force-poly says")
    p.add_argument("--force-poly", choices=["correction", "full", "scale", "none"],
                   default=None,
                   help="force law: its scale and the scale's pressure slope (correction, "
                   "the default), all 21 coefficients of eq. (3), its scale only (the "
                   "default for a braid law), or fixed")
    p.add_argument("--select", action="store_true",
                   help="choose the free set by cross-validated model selection (row folds "
                   "and an extrapolation fold, one-standard-error rule) and report the "
                   "candidates' scores")
    p.add_argument("--start", choices=["calibrated", "measured"], default="calibrated",
                   help="without --params: start from the calibrated set (default) or the "
                   "measured braid force law on the calibrated actuator quantities "
                   "(its scale free; --force-poly correction: its pressure slope too)")
    p.add_argument("--holdout", metavar="SPEC",
                   help="held-out 1-based rows or ranges (11-15) and/or experiment names, "
                   "comma separated, or even / odd / none (default: even rows of a steady "
                   "table)")
    p.add_argument("--kfold", type=count(2), metavar="K", help="also K-fold cross-validate traces "
                   "by experiment")
    p.add_argument("--sigma", metavar="COL=V,...", help="measurement std devs (the weights); "
                   "defaults theta 0.1 deg, pressures 1 kPa, k2 0.1 %%, forces 10 N")
    p.add_argument("--steady-weight", type=positive, default=1.0, metavar="W",
                   help="factor on the steady residuals when fitting both kinds (default 1)")
    p.add_argument("--traces-weight", type=positive, default=1.0, metavar="W",
                   help="factor on the trace residuals when fitting both kinds (default 1)")
    p.add_argument("--starts", type=count(1), default=5, help="number of starts (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-nfev", type=count(1), default=60, help="evaluations per start")
    p.add_argument("--decimate", type=count(1), default=1, help="use every N-th trace sample")
    p.add_argument("--method", choices=["single", "multiple"], default="single",
                   help="single shooting (default) or multiple shooting of traces (IPOPT, "
                   "Gauss-Newton Hessian, nodes initialised from the data)")
    p.add_argument("--ms-interval", type=positive, default=0.1, metavar="S",
                   help="multiple-shooting interval [s] (default 0.1)")
    p.add_argument("--out", default="identified_params.json", metavar="JSON",
                   help="fitted parameter file (default ./identified_params.json); the report "
                   "and plot go beside it (.md, .png) unless --report / --plot say otherwise")
    p.add_argument("--report", metavar="MD")
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    _add_params(p)
    p.set_defaults(func=cmd_identify)


def _parser_predict(sub: Subparsers) -> None:
    p = sub.add_parser(
        "predict", help="model predictions for a steady table or traces, same columns",
        description="For each row of a steady-state table, the predicted final values from "
        "its t_open_s and initial pressures; or, for a trace CSV, each experiment simulated "
        "with its own valve sequence from its first sample. Output has the input's columns.")
    p.add_argument("--steady", metavar="CSV")
    p.add_argument("--traces", metavar="CSV")
    p.add_argument("--force-map", metavar="CSV", help="force map: force_n = the model's "
                   "static force (the file's force law)")
    p.add_argument("--pulses", metavar="CSV", help="inlet pulses: p_after_kpa = the model's "
                   "pressure after each pulse")
    p.add_argument("--out", required=True, metavar="CSV")
    p.add_argument("--force", action="store_true")
    _add_params(p)
    p.set_defaults(func=cmd_predict)


def _parser_schedule(sub: Subparsers) -> None:
    p = sub.add_parser(
        "schedule", help="open-loop valve schedule to a target angle (relaxed OCP + rounding)",
        description="Solve the relaxed valve-schedule OCP (direct multiple shooting, mode "
        "weights) from the paper's set-up (or a rest state at --from-deg) to --target-deg, "
        "round it to on/off codes (CIA as a MILP with switch and dwell limits, or sum-up "
        "rounding), optionally compare with bonmin's exact MINLP. --single-pulse instead "
        "finds the one exhaust opening time that settles at the target (the inverse of "
        "Table 3) and compares it with the measured table.")
    p.add_argument("--target-deg", type=finite, help="target arm angle [deg]")
    p.add_argument("--from-deg", type=finite, help="start at rest at this angle (default 0)")
    p.add_argument("--horizon", type=positive, default=1.0, metavar="S", help="default 1.0 s")
    p.add_argument("--dt", type=positive, default=0.02, metavar="S", help="control interval")
    p.add_argument("--solver", choices=["ipopt", "fatrop"], default="ipopt")
    p.add_argument("--rounding", choices=["cia", "sur"], default="cia")
    p.add_argument("--max-switches", type=count(0), help="CIA: most mode changes per valve")
    p.add_argument("--min-dwell", type=count(1), default=1, help="CIA: minimum intervals per mode")
    p.add_argument("--bonmin", action="store_true", help="also solve the MINLP with bonmin "
                   "(short horizons) and report the integrality gap")
    p.add_argument("--bonmin-time-limit", type=positive, default=120.0, metavar="S")
    p.add_argument("--single-pulse", action="store_true",
                   help="one exhaust pulse: the opening time that reaches --target-deg")
    p.add_argument("--json", metavar="OUT", help="schedule, prediction, costs, statuses")
    p.add_argument("--valve-csv", metavar="OUT", help="t_s,valve1,valve2 for pam simulate")
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--force", action="store_true")
    _add_params(p)
    p.set_defaults(func=cmd_schedule)


def _parser_mpc(sub: Subparsers) -> None:
    p = sub.add_parser(
        "mpc", help="closed-loop MPC against a (mismatched) plant simulator",
        description="Run MPC at 1/dt Hz: noisy measurements; per sample one real-time "
        "iteration (a Gauss-Newton SQP step on a condensed QP, shift-initialised) or a full "
        "IPOPT solve of the relaxed OCP warm-started from the shifted previous solution; "
        "sum-up rounding of the first interval; plant simulated with --plant-params "
        "(default: the controller's own). A failed solve holds both valves and is recorded "
        "as a fallback.")
    p.add_argument("--reference", metavar="SPEC",
                   help="step targets in degrees, e.g. -10,-25,-5, or a CSV t_s,theta_deg")
    p.add_argument("--dwell", type=positive, default=2.0, metavar="S", help="time per step")
    p.add_argument("--plant-params", metavar="FILE", help="plant parameter JSON (mismatch)")
    p.add_argument("--horizon", type=positive, default=0.5, metavar="S")
    p.add_argument("--dt", type=positive, default=0.02, metavar="S")
    p.add_argument("--solver", choices=["ipopt", "fatrop"], default="ipopt")
    p.add_argument("--scheme", choices=["nlp", "rti"], default="rti",
                   help="one real-time iteration per sample (default) or a full NLP solve")
    p.add_argument("--estimator", choices=["ekf", "mhe", "none"], default="ekf",
                   help="state and disturbance estimator: ekf (default: an extended Kalman "
                   "filter with load-torque and per-valve flow-scale states, offset-free on a "
                   "mismatched plant; holds are decided on the predicted held arm), mhe (a "
                   "moving-horizon estimator, too slow for 50 Hz), or none (measured angle and "
                   "pressures, observed speed, no disturbance estimate, instantaneous "
                   "deadband)")
    p.add_argument("--noise-deg", type=nonnegative, default=0.05)
    p.add_argument("--noise-kpa", type=nonnegative, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--settle-band", type=positive, default=0.5, metavar="DEG",
                   help="band around each target for its settling time (default 0.5 deg)")
    p.add_argument("--valve-timing", choices=["interval", "pulse"], default="interval",
                   help="interval (default): each valve opening lasts whole control "
                   "intervals; pulse: a valve may open for part of an interval (1 ms "
                   "resolution, 5 ms shortest opening, 100 ms shortest pause), the relaxed "
                   "weight being the share of the interval it opens for (the Python "
                   "controller only: pam export-c --mpc exports interval timing)")
    p.add_argument("--json", metavar="OUT")
    p.add_argument("--csv", metavar="OUT", help="closed-loop trace in the trace CSV columns")
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--force", action="store_true")
    _add_params(p)
    p.set_defaults(func=cmd_mpc)


def _parser_diagnose(sub: Subparsers) -> None:
    from pam_casadi.effects import EFFECTS
    p = sub.add_parser(
        "diagnose", help="where the model misses the data, which unmodelled effect causes "
        "it, and how far the gap shrinks once it is added",
        description="Fit the nominal model on training experiments (whole experiments or "
        "table rows held out), break the held-out error down by signal, phase, operating "
        "region and oscillation, refit every candidate effect (in parallel) with the "
        "nominal parameters and accept one on whole experiments: its cross-validated error "
        "(experiments left out in turn) must fall beyond the experiment-level bootstrap "
        "interval, by a practical margin, also on the held-out experiments (forward "
        "selection: the best is added and the rest ranked again); run a sparse regression "
        "of the residual rates and say what stays above the data's noise floor. Writes a "
        "JSON result, and optionally a Markdown report and plots.",
        epilog="Candidate effects: " + ", ".join(EFFECTS) + ". Default hold-out: every "
        "third experiment from the second (traces), even rows (steady tables).")
    p.add_argument("data", metavar="DATA", help="trace CSV or steady-state table")
    p.add_argument("--effects", metavar="LIST", help="comma list of candidates (default all)")
    p.add_argument("--json", required=True, metavar="OUT.json")
    p.add_argument("--report", metavar="OUT.md")
    p.add_argument("--plots", metavar="DIR")
    p.add_argument("--holdout", metavar="LIST", help="held-out experiment names (traces) "
                   "or 1-based rows / even / odd (tables)")
    p.add_argument("--free", metavar="NAMES", help="baseline free parameters (default "
                   "R_m2s,k0,C_m3_per_s_pa,K_S_N for traces, without R_m2s for tables)")
    p.add_argument("--jobs", type=count(1), metavar="N", help="worker processes (default: cores)")
    p.add_argument("--decimate", type=count(1), default=10, metavar="N",
                   help="fit every N-th trace sample (default 10: 10 ms at 1 ms data)")
    p.add_argument("--max-effects", type=count(0), default=3, metavar="N",
                   help="most effects forward selection adds (default 3)")
    p.add_argument("--table-rest", choices=("simulated", "balance"), default=None,
                   help="a steady table's rest states: each row's experiment simulated "
                   "until it is read (default: friction and hysteresis act on the table) "
                   "or the frictionless torque balance (about five times faster)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    _add_params(p)
    p.set_defaults(func=cmd_diagnose)


def _parser_synth(sub: Subparsers) -> None:
    p = sub.add_parser(
        "synth", help="synthetic plant data with unmodelled effects switched on",
        description="Simulate experiments on a plant = the model plus unmodelled effects "
        "(each off unless named), with seeded sensor noise; write the trace CSV and, with "
        "--steady, a steady-state table of the exhaust pulses.",
        epilog="Effects (NAME=VALUE[,VALUE]): dead_volume [m3], valve_delay [s], "
        "coulomb_friction [N m], polytropic [-], leakage [m3/(s Pa)], mounting_asymmetry "
        "[-], force_scale s0[,s1 per MPa], supply_droop [kPa per filling valve], "
        "sensor_offset p1[,p2] [kPa], hysteresis amplitude [N][,width of build-up, "
        "contraction fraction].")
    p.add_argument("--out", required=True, metavar="CSV", help="trace CSV")
    p.add_argument("--effect", action="append", metavar="NAME=VALUE[,VALUE]")
    p.add_argument("--effects-json", metavar="FILE", help='{"dead_volume": 5e-5, ...}')
    p.add_argument("--experiments", choices=["paper", "fills", "random", "all", "mix"],
                   default="paper", help="paper exhaust pulses (default), fills after "
                   "deflation, random sequences, all, or mix (10 for a diagnosis: 5 "
                   "pulses, 2 fills, 3 random)")
    p.add_argument("--n-random", type=count(1), default=5)
    p.add_argument("--duration", type=positive, default=2.5, metavar="S")
    p.add_argument("--dt", type=positive, default=1e-3, metavar="S", help="sample period")
    p.add_argument("--noise-deg", type=nonnegative, default=0.05)
    p.add_argument("--noise-kpa", type=nonnegative, default=1.0)
    p.add_argument("--noise-n", type=nonnegative, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steady", metavar="CSV", help="also a steady-state table")
    p.add_argument("--force", action="store_true")
    _add_params(p)
    p.set_defaults(func=cmd_synth)


def _parser_export_c(sub: Subparsers) -> None:
    p = sub.add_parser(
        "export-c", help="C code of the dynamics (pam_ode, pam_step, Jacobians), Makefile, example",
        description="Generate plain C of the model with CasADi: pam_ode(x, u, p) -> dx/dt, "
        "pam_step(x, u, p, dt) -> next state (RK4), their Jacobians w.r.t. x and u, and the "
        "same for the relaxed mode weights w. The header documents the order and units of "
        "every input and output. `make -C DIR` builds libpam_model.so and example_main. "
        "With --mpc: C99 of one step of the valve controller (pam_mpc_init, pam_mpc_step; "
        "no malloc, libm only), the plant and example_mpc.c; `make -C DIR` builds "
        "pam_mpc.o, libpam_mpc.so and example_mpc.",
        epilog="x = [theta rad, omega rad/s, p1 Pa abs, p2 Pa abs]; u = [valve1, valve2] in "
        "{-1, 0, +1}; w = [fill1, hold1, exhaust1, fill2, hold2, exhaust2].")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument("--baked", action="store_true",
                   help="bake the parameter values in as constants (no p input)")
    p.add_argument("--substeps", type=count(1), default=1, metavar="N",
                   help="RK4 sub-steps inside one pam_step call (default 1)")
    p.add_argument("--mpc", action="store_true",
                   help="export the valve controller instead: pam_mpc_init / pam_mpc_step "
                   "(the EKF with disturbance states, prediction through the valve delay, one "
                   "RTI of the relaxed OCP, QP solver, predictive hold, sum-up rounding, hold "
                   "fallback), the plant and example_mpc.c (closed loop)")
    p.add_argument("--estimator", choices=("ekf", "none"), default="ekf",
                   help="with --mpc: the controller of pam mpc (ekf, default) or of "
                   "pam mpc --estimator none (speed-only estimate, deadband)")
    p.add_argument("--horizon", type=positive, default=0.5, metavar="S",
                   help="with --mpc: prediction horizon [s] (default 0.5, as pam mpc)")
    p.add_argument("--dt", type=positive, default=0.02, metavar="S",
                   help="with --mpc: control interval [s] (default 0.02, 50 Hz)")
    p.add_argument("--force", action="store_true", help="write into a non-empty --out")
    _add_params(p)
    p.set_defaults(func=cmd_export_c)


def _parser_fleet(sub: Subparsers) -> None:
    p = sub.add_parser(
        "fleet", help="refit or diagnose every actuator-day of a manifest on Dask, with "
        "drift report",
        description="For every row of MANIFEST.csv (columns actuator,date,data[,params]; "
        "data a trace CSV or steady-state table, params an optional parameter file; "
        "relative paths relative to the manifest) run the refit (--job identify) or the "
        "full diagnosis (--job diagnose) as a Dask distributed task. Each result is "
        "written to DIR/results/ as it finishes; a rerun skips rows whose inputs (data, "
        "params, job, free set, code) are unchanged. Then DIR/fleet.csv, DIR/fleet.md and "
        "DIR/plots/: parameters over time with 95 % intervals, trend tests, ranking.",
        epilog="Exit status 1 when some rows failed (each is reported with its row and "
        "error; the others still run), 2 for bad input.")
    p.add_argument("manifest", nargs="?", metavar="MANIFEST.csv")
    p.add_argument("--out", metavar="DIR", help="result folder")
    p.add_argument("--job", choices=["identify", "diagnose"], default="identify")
    p.add_argument("--free", metavar="NAMES", help="free parameters (default R_m2s,k0,"
                   "C_m3_per_s_pa,K_S_N,dead_volume_m3,friction_nm,leak_C_m3_per_s_pa for "
                   "traces; k0,C_m3_per_s_pa,K_S_N,dead_volume_m3 for tables)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="a running Dask scheduler (default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=count(1), metavar="N",
                   help="LocalCluster worker processes (default: the cores)")
    p.add_argument("--report", metavar="DIR",
                   help="only rebuild the report of DIR from its result files")
    p.set_defaults(func=cmd_fleet)


def _parser_synth_fleet(sub: Subparsers) -> None:
    p = sub.add_parser(
        "synth-fleet", help="a synthetic fleet: actuators with their own parameters, daily "
        "logs, some degrading",
        description="Write DIR/manifest.csv, DIR/truth.json (which actuator drifts in "
        "what, from when), DIR/params/ (each actuator's commissioning parameters) and "
        "DIR/data/ (one short log a day: two exhaust pulses, a deflate-then-fill, a random "
        "sequence, with sensor noise). Drifts: leakage growing, friction rising, a dead-"
        "volume step after a tube change.")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--actuators", type=count(1), default=6, metavar="N")
    p.add_argument("--days", type=count(3), default=5, metavar="D")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    p.set_defaults(func=cmd_synth_fleet)


def _parser_export_fmu(sub: Subparsers) -> None:
    p = sub.add_parser(
        "export-fmu", help="an FMU (FMI 2.0, Model Exchange and Co-Simulation) of the actuator",
        description="Write a Functional Mock-up Unit of the actuator for Simulink, "
        "OpenModelica, Dymola or FMPy: Integer inputs valve1, valve2 (-1/0/+1, others "
        "rejected), outputs theta_deg, p1_kpa, p2_kpa, force1_n, force2_n, every model "
        "parameter tunable with its unit, the binary for this platform built with gcc and "
        "the C sources included.",
        epilog="Co-Simulation integrates with fixed-step RK4 at --cs-step (default 0.1 ms, the "
        "paper's step). The valve delay must be 0 in the parameter file (model it in the "
        "importing tool).")
    p.add_argument("--out", required=True, metavar="FILE.fmu")
    p.add_argument("--fmi", choices=["2"], default="2", help="FMI version (2.0)")
    p.add_argument("--kind", choices=["me", "cs", "both"], default="both",
                   help="Model Exchange, Co-Simulation or both (default)")
    p.add_argument("--cs-step", type=positive, default=1e-4, metavar="S",
                   help="Co-Simulation RK4 step [s] (default 0.0001)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out")
    _add_params(p)
    p.set_defaults(func=cmd_export_fmu)


PARSERS = [_parser_params, _parser_simulate, _parser_reproduce, _parser_calibrate,
           _parser_identify, _parser_predict, _parser_schedule, _parser_mpc, _parser_diagnose,
           _parser_synth, _parser_export_c, _parser_export_fmu, _parser_fleet,
           _parser_synth_fleet]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="pam", description="Hybrid model of a one-DOF antagonistic pneumatic-muscle "
        "actuator (two FESTO MAS-20 muscles, two on/off 3/3 valves), built in CasADi.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    from pam_casadi import __version__
    ap.add_argument("--version", action="version", version=f"pam {__version__}")
    ap.add_argument("--debug", action="store_true",
                    help="on an error, print the full traceback as well")
    ap.add_argument("--verbose", action="store_true",
                    help="show debug records of the fits, solves and loops as well")
    ap.add_argument("--quiet", action="store_true",
                    help="no progress lines: only the results, warnings and errors")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in PARSERS:
        add(sub)
    return ap


def _join_negative_lists(argv: list[str]) -> list[str]:
    """Let ``--reference -10,-25,-5`` through: argparse would take the list for an option."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a == "--reference" and i + 1 < len(argv) and argv[i + 1][:2].startswith("-") \
                and argv[i + 1][1:2].isdigit():
            out.append(f"--reference={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def exit_status(exc: BaseException) -> int:
    """The exit status of a command that raised ``exc``.

    Parameters
    ----------
    exc : BaseException

    Returns
    -------
    int
        3 for :class:`~pam_casadi.errors.SolverError`, 2 for any other
        :class:`~pam_casadi.errors.PamError` (bad input) and for an :class:`OSError` (a file
        that cannot be read or written), 130 for an interrupt, 1 for anything else (a bug).
    """
    if isinstance(exc, SolverError):
        return EXIT_SOLVER
    if isinstance(exc, (PamError, OSError)):
        return EXIT_INPUT
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    return EXIT_INTERNAL


def main(argv: list[str] | None = None) -> int:
    """Run ``pam`` with ``argv`` (default ``sys.argv[1:]``) and return its exit status.

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
        See :data:`EPILOG` and :func:`exit_status`.
    """
    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    given = {f: f in argv for f in GLOBAL_FLAGS}  # accepted after the command too
    args = ap.parse_args(_join_negative_lists([a for a in argv if a not in GLOBAL_FLAGS]))
    args.debug, args.verbose, args.quiet = (given[f] for f in GLOBAL_FLAGS)
    handler = _StdoutHandler()
    loggers = [logging.getLogger(name) for name in LOGGERS]
    levels = [lg.level for lg in loggers]
    try:
        level = log_level(args.verbose, args.quiet)
        for lg in loggers:
            lg.setLevel(level)
            lg.addHandler(handler)
        return args.func(args)
    except (Exception, KeyboardInterrupt) as e:  # noqa: BLE001 -- every outcome has a status
        status = exit_status(e)
        if args.debug:
            traceback.print_exc()
        if status == EXIT_INTERRUPTED:
            print("pam: interrupted", file=sys.stderr)
        elif status == EXIT_INTERNAL:
            first = (str(e).strip().splitlines() or [""])[0]
            print(f"pam: internal error: {type(e).__name__}: {first}"
                  + ("" if args.debug else " (run again with --debug for the traceback)"),
                  file=sys.stderr)
        else:
            print(f"pam: error: {e}", file=sys.stderr)
        return status
    finally:
        for lg, lv in zip(loggers, levels):
            lg.removeHandler(handler)
            lg.setLevel(lv)


if __name__ == "__main__":
    sys.exit(main())
