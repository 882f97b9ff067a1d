"""The trace fits' two integrators against the friction's steepness: where BDF with Newton
iteration overtakes Adams with functional iteration.

Usage: ``python3 benchmarks/bench_stiff_friction.py [--repeats R] [--out FILE.json]``

The joint's friction ``T_f = (T_c + T_b exp(-|w| / w_s)) tanh(w / w_f)`` has the slope
``(T_c + T_b) / w_f`` at rest; over the inertia that is the rate
:func:`pam_casadi.actuator.friction_rate` at which it acts on the arm's speed. Far above the
pneumatic rates it makes the equations stiff, and Adams' step is held by its stability, not
by accuracy. On the ten-experiment mix set of the blind diagnoses (simulated by the
separately written plant, case 9: no effect), at the diagnosis' tolerances
(:data:`identification.diagnosis.cases.TOLERANCES`), this script times the weighted
residual and its Jacobian (three friction parameters and the 30 initial-state offsets as
directions, as a friction candidate's fit evaluates them) with both integrators at friction
rates from 20 to 1,600 /s, alternated in one run (the best of ``--repeats``), and checks that
they agree. The switch :data:`pam_casadi.simulate.STIFF_FRICTION_RATE` sits where the
Jacobian's times cross.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.blind_cases import build_cases, simulate_case  # noqa: E402
from benchmarks.blind_diagnosis import experiments_of  # noqa: E402
from identification.datasets import TraceData  # noqa: E402
from identification.diagnosis.cases import TOLERANCES  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.actuator import friction_rate  # noqa: E402
from pam_casadi.params import NAMES  # noqa: E402
from pam_casadi.simulate import STIFF_FRICTION_RATE  # noqa: E402

FREE = ("friction_nm", "friction_breakaway_nm", "friction_speed_rad_s")
#: (sliding level [N m], excess at rest [N m], smooth sign's width [rad/s])
FRICTIONS = ((0.1, 0.0, 0.05), (0.5, 0.0, 0.05), (1.0, 0.0, 0.05), (1.0, 0.0, 0.03),
             (1.0, 0.0, 0.02), (2.0, 0.0, 0.02), (2.0, 0.5, 0.014))


def functions(data: TraceData, stiff: bool) -> tuple[ca.Function, ca.Function]:
    """Residual and Jacobian in (friction parameters, initial-state offsets), of the
    parameter vector ``fixed + sel z`` (``fixed`` zero at the friction's entries)."""
    sel = np.zeros((len(NAMES), len(FREE)))
    for j, n in enumerate(FREE):
        sel[NAMES.index(n), j] = 1.0
    fixed, z = ca.MX.sym("fixed", len(NAMES)), ca.MX.sym("z", len(FREE))
    zn = ca.MX.sym("zn", 3 * len(data.experiments))
    r, _ = data.residual(fixed + ca.mtimes(ca.DM(sel), z), None, zn, 0.0, stiff)
    return (ca.Function("r", [fixed, z, zn], [r]),
            ca.Function("J", [fixed, z, zn], [ca.densify(ca.jacobian(r, ca.vertcat(z, zn)))]))


def best_time(f: ca.Function, args: tuple[np.ndarray, ...], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args)
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv: list[str] | None = None) -> dict[str, object]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", metavar="JSON")
    a = ap.parse_args(argv)
    params = default_parameters()
    pj = params.to_dict()
    case = next(c for c in build_cases(pj) if c["name"].endswith("_none"))
    data = TraceData(experiments_of(simulate_case(case, pj)), tolerances=TOLERANCES)
    fns = {stiff: functions(data, stiff) for stiff in (False, True)}
    zn = np.zeros(3 * len(data.experiments))
    rows = []
    print(f"{'rate /s':>8s} {'r adams':>8s} {'r bdf':>8s} {'J adams':>8s} {'J bdf':>8s} "
          f"{'J ratio':>8s} {'|dr| max':>9s}")
    for t_c, t_b, w_f in FRICTIONS:
        prm = params.replace(friction_nm=t_c, friction_breakaway_nm=t_b,
                             friction_speed_rad_s=w_f)
        pv = prm.vector()
        z = np.array([prm[n] for n in FREE])
        pv[[NAMES.index(n) for n in FREE]] = 0.0
        args = (pv, z, zn)
        res = {}
        for stiff, (rf, jf) in fns.items():
            r = np.array(rf(*args)).ravel()
            jf(*args)  # the derivative functions are built on the first call
            res[stiff] = {"r": r, "t_r": best_time(rf, args, a.repeats),
                          "t_j": best_time(jf, args, a.repeats)}
        rate = float(friction_rate(prm))
        row = {"friction": [t_c, t_b, w_f], "rate_per_s": rate,
               "residual_s": {"adams": res[False]["t_r"], "bdf": res[True]["t_r"]},
               "jacobian_s": {"adams": res[False]["t_j"], "bdf": res[True]["t_j"]},
               "max_residual_difference": float(np.max(np.abs(res[True]["r"] - res[False]["r"])))}
        rows.append(row)
        print(f"{rate:8.0f} {res[False]['t_r']:8.3f} {res[True]['t_r']:8.3f} "
              f"{res[False]['t_j']:8.3f} {res[True]['t_j']:8.3f} "
              f"{res[False]['t_j'] / res[True]['t_j']:8.2f} "
              f"{row['max_residual_difference']:9.2g}", flush=True)
    faster = [r["rate_per_s"] for r in rows
              if r["jacobian_s"]["bdf"] < r["jacobian_s"]["adams"]]  # type: ignore[index]
    out = {"switch_rate_per_s": STIFF_FRICTION_RATE, "rows": rows,
           "bdf_faster_from_per_s": min(faster) if faster else None}
    print(f"switch at {STIFF_FRICTION_RATE:.0f} /s; BDF's Jacobian faster from "
          f"{out['bdf_faster_from_per_s']} /s on; residual differences in noise standard "
          "deviations (weighted units)")
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
