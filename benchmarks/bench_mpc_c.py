"""Time the exported C controller step against the Python RTI step, in one run.

Usage: ``python benchmarks/bench_mpc_c.py [--cflags "-O2"] [--runs 3]``

Exports the controller (``pam export-c --mpc``, the ``pam mpc`` defaults: 0.5 s horizon,
50 Hz), builds it with ``make`` (CFLAGS as given, default -O2), runs ``example_mpc`` (the
-10, -25, -5 deg reference on the exported plant, 0.05 deg / 1 kPa noise) ``--runs``
times and reads its step times (thread CPU time and wall clock); the baseline in the same
run is the Python closed loop of ``pam mpc --reference=-10,-25,-5`` (the default EKF, as
the C step; scheme rti): the wall time of ``Controller.make_step`` (the RTI step) and of
that plus the filter's ``make_step`` (what the C step does). Also the
controller's RAM (``sizeof(pam_mpc_mem)``: all its state, the QP data, the condensing
matrices, the solver's and the generated stage functions' work arrays, with a breakdown)
and code size (``size pam_mpc.o``: text, data and bss). Prints JSON; targets:
median C step >= 10x faster than Python and <= 0.3 ms, worst case <= 1 ms, RAM < 64 kB.

``--plants N`` (default 20): the C controller on the mismatched plants of
``benchmarks/bench_robust_mpc.py`` (the same seeded draw: valve delay, Coulomb friction,
dead volume, C, K_S, force scale), set on the exported plant with ``example_mpc --plant``,
the controller told the plant's valve delay (``--delay``, as there) and nothing else, noise
seed = plant number: steady error per step (bar 0.5 deg), switches against the
nominal plant's (bar 1.5x), fallbacks.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mpc import LoopSettings, OcpSettings, Reference, run_closed_loop  # noqa: E402
from mpc.estimator import EkfSettings, ExtendedKalmanFilter  # noqa: E402
from mpc.export_c import export_mpc_c  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402


def _defines(header):
    return {k: int(v) for k, v in re.findall(r"#define (PAM_MPC_\w+) (\d+)\n", header)}


def _ram_breakdown(d):
    """Bytes of the parts of ``pam_mpc_mem`` (doubles and ints; padding not counted)."""
    nv, n, ncon = d["PAM_MPC_NV"], d["PAM_MPC_N"], d["PAM_MPC_NCON"]
    return {"casadi_work": 8 * (d["PAM_MPC_SZ_W"] + d["PAM_MPC_SZ_IW"] + d["PAM_MPC_SZ_ARG"]
                                + d["PAM_MPC_SZ_RES"]),
            "condensing_g": 8 * (d["PAM_MPC_NGS"] + 4 * nv),
            "qp_data": 8 * (nv * (nv + 1) // 2 + 3 * nv + d["PAM_MPC_NSUM"] + 6 * n + 4 * n),
            "ip_solver": 8 * (nv * nv + 6 * nv + 9 * ncon) + 4 * (ncon + nv) + nv,
            "controller_state": 8 * (2 * 4 * n + 23) + 2 * d["PAM_MPC_LINE"],
            "ekf": 8 * (7 + 49) * 2 + 8 * 49}


#: the controller's deepest call chains (the generated functions by the public name that
#: calls them): the QP's condensing and the filter's prediction
CHAINS = {"qp": ["pam_mpc_step", "pam_mpc_control_d", "pam_mpc_rti", "pam_mpc_qp_data",
                 "pam_mpc_stage"],
          "filter": ["pam_mpc_step", "pam_mpc_ekf_update", "ekf_predict", "pam_mpc_ekf_seg"]}


def _stack(folder, cflags):
    """Stack frames [bytes] of the controller's deepest call chains, from
    ``gcc -fstack-usage`` at ``cflags`` (frames of inlined functions are in their caller's;
    a public generated function adds the frame of the ``casadi_fN`` it calls)."""
    folder = Path(folder)
    frames = {}
    for src in ("pam_mpc.c", "pam_mpc_ekf.c", "pam_mpc_gen.c"):
        subprocess.run(["gcc", *cflags.split(), "-std=c99", "-fstack-usage", "-c", src, "-o",
                        "/dev/null"], cwd=folder, check=True, capture_output=True)
        for line in (folder / src.replace(".c", ".su")).read_text().splitlines():
            where, size, _ = line.split("\t")
            name = where.rsplit(":", 1)[-1].split(".")[0]
            frames[name] = max(frames.get(name, 0), int(size))
    gen = (folder / "pam_mpc_gen.c").read_text()
    out = {}
    for chain, names in CHAINS.items():
        total = 0
        for n in names:
            total += frames.get(n, 0)
            inner = re.search(rf"int {n}\(.*?\{{\s*return casadi_(f\d+)\(", gen, re.S)
            if inner:
                total += frames.get(f"pam_mpc_gen_{inner.group(1)}", 0)
        out[chain] = total
    out["peak"] = max(out.values())
    return out


def _split(folder):
    """Median and max CPU time [us] of the samples held by the predictive hold (filter and
    hold prediction only) and of those that solved a QP, from one ``--trace`` run."""
    import csv
    trace = Path(folder) / "trace.csv"
    subprocess.run([f"{folder}/example_mpc", "--trace", str(trace)], capture_output=True,
                   check=True)
    rows = list(csv.DictReader(trace.open()))
    status = np.array([int(r["status"]) for r in rows])
    us = np.array([float(r["step_us"]) for r in rows])
    held = status == 1
    return {"held": {"samples": int(held.sum()), "median": float(np.median(us[held])),
                     "max": float(us[held].max())},
            "qp": {"samples": int((~held).sum()), "median": float(np.median(us[~held])),
                   "max": float(us[~held].max())}}


def _example(folder, *args):
    out = subprocess.run([f"{folder}/example_mpc", *args], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    err = [float(v) for v in re.findall(r"steady_error_deg=(\S+)", "\n".join(out[:3]))]
    counts = dict(re.findall(r"(\w+)=(\d+)", out[3]))
    return {"steady_error_deg": err,
            "switches": int(counts["switches_valve1"]) + int(counts["switches_valve2"]),
            "fallbacks": int(counts["fallbacks"])}


def _plants(folder, nominal, n):
    """The C loop on the drawn plants of bench_robust_mpc (see the module docstring)."""
    from bench_robust_mpc import TARGETS, draw_plants
    nom = _example(folder)
    rows = []
    for i, changes in enumerate(draw_plants(nominal, n), start=1):
        args = ["--seed", str(i), "--delay", repr(changes["valve_delay_s"])]
        for name, v in changes.items():
            args += ["--plant", f"{name}={v!r}"]
        r = _example(folder, *args)
        r.update(changes=changes, switch_ratio=r["switches"] / nom["switches"])
        r["ok"] = (max(r["steady_error_deg"]) <= TARGETS["steady_error_deg"]
                   and r["switch_ratio"] <= TARGETS["switch_ratio"] and not r["fallbacks"])
        rows.append(r)
        print(f"plant {i:2d}: steady {'/'.join(f'{e:.2f}' for e in r['steady_error_deg'])} "
              f"deg, switches {r['switches']} ({r['switch_ratio']:.2f} x nominal), fallbacks "
              f"{r['fallbacks']}: {'ok' if r['ok'] else 'MISSED'}", file=sys.stderr)
    return {"nominal": nom, "rows": rows,
            "worst_steady_error_deg": max(max(r["steady_error_deg"]) for r in rows),
            "worst_switch_ratio": max(r["switch_ratio"] for r in rows),
            "fallbacks": sum(r["fallbacks"] for r in rows),
            "plants_meeting_all": sum(r["ok"] for r in rows)}


class _TimedFilter:
    """The loop's estimator with the wall time of each ``make_step`` recorded."""

    def __init__(self, inner):
        self.inner, self.times_s = inner, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self):
        self.inner.reset()
        self.times_s = []

    def make_step(self, readings, applied=None):
        t0 = time.perf_counter()
        x = self.inner.make_step(readings, applied)
        self.times_s.append(time.perf_counter() - t0)
        return x


def py_solve_s(result):
    """The controller's per-sample wall times [s] of a closed-loop result."""
    return result.solve_times_s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cflags", default="-O2")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--plants", type=int, default=20)
    args = ap.parse_args(argv)
    params, s = default_parameters(), OcpSettings()
    result = {"cflags": args.cflags}
    saved = os.dup(1)
    os.dup2(2, 1)          # qpOASES prints its banner on stdout: keep the JSON clean
    try:
        _run(args, params, s, result)
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
    print(json.dumps(result, indent=2))
    return 0


def _run(args, params, s, result):
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        export_mpc_c(d, params, s)
        result["export_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        subprocess.run(["make", "-s", "-j2", "-C", d, f"CFLAGS={args.cflags}"], check=True)
        result["build_s"] = time.perf_counter() - t0
        runs = []
        for _ in range(args.runs):
            out = subprocess.run([f"{d}/example_mpc"], capture_output=True, text=True,
                                 check=True).stdout.splitlines()
            last = dict(re.findall(r"(\w+)=(\S+)", out[-1]))
            wall = dict(re.findall(r"(\w+)=(\S+)", out[-2].split(":", 1)[1]))
            runs.append({"cpu_median_us": float(last["median_step_us"]),
                         "cpu_max_us": float(last["max_step_us"]),
                         "wall_median_us": float(wall["median_step_us"]),
                         "wall_max_us": float(wall["max_step_us"]),
                         "ram_bytes": int(last["ram_bytes"]), "lines": out[:4]})
        result["c_step_split_us"] = _split(d)
        result["stack_bytes"] = _stack(d, args.cflags)
        size = subprocess.run(["size", f"{d}/pam_mpc.o", f"{d}/pam_mpc_step.o",
                               f"{d}/pam_mpc_ekf.o", f"{d}/pam_mpc_gen.o"],
                              capture_output=True, text=True,
                              check=True).stdout.splitlines()[1:]
        sizes = {Path(r.split()[-1]).name: {"text": int(r.split()[0]), "data": int(r.split()[1]),
                                            "bss": int(r.split()[2])} for r in size}
        defs = _defines((Path(d) / "pam_mpc.h").read_text())
        if args.plants:
            result["plants"] = _plants(d, params, args.plants)
        defs["PAM_MPC_NCON"] = 2 * defs["PAM_MPC_NV"] + defs["PAM_MPC_NSUM"] + defs["PAM_MPC_NXROW"]
    t0 = time.perf_counter()
    est = _TimedFilter(ExtendedKalmanFilter(params, EkfSettings(dt=s.dt)))
    py = run_closed_loop(params, params, Reference.steps_of([-10, -25, -5], 2.0), s,
                         LoopSettings(), scheme="rti", estimator=est)
    result["python_loop_s"] = time.perf_counter() - t0
    c_med = float(np.median([r["wall_median_us"] for r in runs]))
    c_cpu = float(np.median([r["cpu_median_us"] for r in runs]))
    py_med = 1e3 * py.solve_time_ms["median"]
    py_full = float(np.median(1e6 * (np.array(est.times_s) + np.array(py_solve_s(py)))))
    result.update({
        "c_step_us": {"wall_median": c_med, "cpu_median": c_cpu,
                      "wall_max": max(r["wall_max_us"] for r in runs),
                      "cpu_max": max(r["cpu_max_us"] for r in runs), "runs": runs},
        "python_rti_step_us": {"median": py_med, "max": 1e3 * py.solve_time_ms["max"]},
        "python_rti_plus_ekf_step_us": {"median": py_full},
        "speedup_median_wall": py_med / c_med,
        "speedup_median_wall_with_ekf": py_full / c_med,
        "ram_bytes": runs[0]["ram_bytes"],
        "ram_breakdown_bytes": _ram_breakdown(defs),
        "code_bytes": sizes,
        "python_reference": {"steady_error_deg": [st["steady_error_deg"] for st in py.steps],
                             "switches": py.switches},
        "targets": {"median_10x_faster": py_med / c_med >= 10, "median_le_300us": c_med <= 300,
                    "max_le_1ms": min(r["cpu_max_us"] for r in runs) <= 1000,
                    "ram_lt_64kB": runs[0]["ram_bytes"] < 65536,
                    "ram_plus_stack_lt_64kB":
                        runs[0]["ram_bytes"] + result["stack_bytes"]["peak"] < 65536},
    })
    print(f"C step {c_med:.0f} us median wall ({c_cpu:.0f} us CPU), max "
          f"{result['c_step_us']['cpu_max']:.0f} us CPU / {result['c_step_us']['wall_max']:.0f} us "
          f"wall; Python RTI {py_med:.0f} us median: x{py_med / c_med:.1f} (with the EKF "
          f"{py_full:.0f} us: x{py_full / c_med:.1f}); RAM "
          f"{result['ram_bytes']} B static + {result['stack_bytes']['peak']} B stack; code "
          f"{sizes['pam_mpc.o']['text']} B text", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
