"""Offset-free, delay-aware MPC on 20 mismatched plants.

Usage: ``python benchmarks/bench_robust_mpc.py [--estimator ekf|mhe|none] [--plants N]
[--skip-independent] [--out FILE]``

The controller's model is the calibrated nominal set, told the plant's valve delay (a
known, measured delay: its ``valve_delay_s``); every other mismatch is unknown to it. The
plants are drawn once with the fixed seed :data:`SEED` (chosen before any outcome was
seen: the issue's number) from the ranges of :data:`RANGES`: valve delay 0-20 ms,
Coulomb friction 0-1 N m, dead volume 0-5e-5 m3, conductance C and spring K_S each within
+-25 %, force scale within +-15 %; sensor noise 0.05 deg / 1 kPa (seed = plant number).
Each runs the steps -10, -25, -5 deg (2 s each) at 50 Hz, RTI scheme, and is checked
against :data:`TARGETS`: steady error (mean |error| over the last quarter of the step)
<= 0.5 deg, settling within 1 deg <= 1.0 s, no fallbacks, valve switches <= 1.5 x the
nominal plant's (same controller), per-sample controller time median <= 5 ms and max
<= 20 ms. Solve times are measured with ``OPENBLAS_NUM_THREADS=1`` (set below before numpy
loads) on whatever machine runs this; a shared machine inflates the maxima.

Then the separately written plant :mod:`benchmarks.independent_plant` with the effects
of :data:`INDEPENDENT_EFFECTS` switched on (settings drawn with the same seed): its
Stribeck friction, valve dead time plus lag (the controller is told
``dead_time + tau``), load torque, per-valve conductance and pressure-sensor offsets.
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpc import LoopSettings, OcpSettings, Reference, run_closed_loop  # noqa: E402
from mpc.pulse import step_plant  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402

#: Seed of the plant draw (the issue's number, fixed before any run).
SEED = 16
#: Parameter ranges of the drawn plants: absolute values, or factors on the nominal (x).
RANGES = {"valve_delay_s": (0.0, 0.020), "friction_nm": (0.0, 1.0),
          "dead_volume_m3": (0.0, 5e-5), "C_m3_per_s_pa": ("x", 0.75, 1.25),
          "K_S_N": ("x", 0.75, 1.25), "force_scale": ("x", 0.85, 1.15)}
TARGETS = {"steady_error_deg": 0.5, "settling_time_s": 1.0, "switch_ratio": 1.5,
           "solve_median_ms": 5.0, "solve_max_ms": 20.0}
STEPS, DWELL = [-10.0, -25.0, -5.0], 2.0
INDEPENDENT_EFFECTS = ("stribeck_friction", "valve_lag", "load_torque", "conductance_scale",
                       "sensor_offset")


def draw_plants(nominal, n=20, seed=SEED):
    """``n`` plant parameter sets and the drawn values, uniform over :data:`RANGES`."""
    rng = np.random.default_rng(seed)
    plants = []
    for _ in range(n):
        changes = {}
        for name, r in RANGES.items():
            if r[0] == "x":
                changes[name] = nominal[name] * rng.uniform(r[1], r[2])
            else:
                changes[name] = rng.uniform(*r)
        plants.append(changes)
    return plants


def run(ctrl, plant, estimator, seed):
    """One closed loop of the step reference; the figures of :func:`check`."""
    t0 = time.perf_counter()
    res = run_closed_loop(ctrl, plant, Reference.steps_of(STEPS, DWELL), OcpSettings(),
                          LoopSettings(settle_band_deg=1.0, seed=seed, estimator=estimator),
                          scheme="rti")
    return {"steps": res.steps, "switches": sum(res.switches.values()),
            "solve_time_ms": res.solve_time_ms, "fallbacks": res.fallbacks["count"],
            "estimator": res.estimator, "wall_s": time.perf_counter() - t0}


def check(r, nominal_switches):
    """Which targets a run misses (list of names)."""
    miss = []
    if any(s["steady_error_deg"] > TARGETS["steady_error_deg"] for s in r["steps"]):
        miss.append("steady")
    if any(s["settling_time_s"] is None or s["settling_time_s"] > TARGETS["settling_time_s"]
           for s in r["steps"]):
        miss.append("settling")
    if r["fallbacks"]:
        miss.append("fallbacks")
    if r["switches"] > TARGETS["switch_ratio"] * nominal_switches:
        miss.append("switches")
    if r["solve_time_ms"]["median"] > TARGETS["solve_median_ms"]:
        miss.append("solve_median")
    if r["solve_time_ms"]["max"] > TARGETS["solve_max_ms"]:
        miss.append("solve_max")
    return miss


def _row(name, r, nominal_switches):
    st = r["steps"]
    settle = "/".join("-" if s["settling_time_s"] is None else f"{s['settling_time_s']:.2f}"
                      for s in st)
    err = "/".join(f"{s['steady_error_deg']:.2f}" for s in st)
    miss = check(r, nominal_switches)
    return (f"{name:>5} {err:>16} {settle:>16} {r['switches']:5d} "
            f"{r['switches'] / nominal_switches:5.2f} {r['solve_time_ms']['median']:6.2f} "
            f"{r['solve_time_ms']['max']:6.2f} {r['fallbacks']:3d}  "
            f"{'ok' if not miss else ','.join(miss)}")


HEADER = (f"{'plant':>5} {'steady err [deg]':>16} {'settle [s]':>16} {'sw':>5} {'x nom':>5} "
          f"{'med ms':>6} {'max ms':>6} {'fb':>3}  targets")


def independent(nominal, estimator, seed=SEED):
    """The closed loop against :class:`benchmarks.independent_plant.IndependentPlant`."""
    from benchmarks.independent_plant import IndependentPlant, draw
    rng = np.random.default_rng(seed)
    effects = {name: draw(name, rng) for name in INDEPENDENT_EFFECTS}
    lag = effects["valve_lag"]
    ctrl = nominal.replace(valve_delay_s=lag["dead_time_s"] + lag["tau_s"])
    plant = IndependentAdapter(IndependentPlant(
        nominal.to_dict(), effects, noise={"theta_deg": 0.05, "p1_kpa": 1.0,
                                                "p2_kpa": 1.0}, seed=seed))
    r = run(ctrl, plant, estimator, seed)
    r["effects"] = effects
    return r


class IndependentAdapter:
    """The independent plant with the members of :class:`mpc.loop.SimulatedPlant` (no
    air count, no known truth of the disturbances); a command opening a valve for part
    of the interval is sent as its edges (:func:`mpc.pulse.step_plant`)."""

    params = None
    air_m3 = 0.0

    def __init__(self, plant):
        self.plant = plant

    def reset(self, x0=None):
        return self.plant.reset()

    def clean_readings(self):
        return self.plant.readings(self.plant.x, noisy=False)

    def step(self, u, dt):
        return step_plant(self.plant.step, u, dt)


def markdown(result):
    """The documentation's table of a finished run (its JSON): one row per plant, then the worst."""
    n_sw = result["nominal"]["switches"]
    lines = ["| plant | delay [ms] | friction [N m] | dead vol. [cm3] | C, K_S, F x | steady "
             "error [deg] | settling (1 deg) [s] | switches (x nominal) | median / max [ms] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    base = default_parameters()

    def row(name, r, ch):
        st = r["steps"]
        err = "/".join(f"{s['steady_error_deg']:.2f}" for s in st)
        sett = "/".join("-" if s["settling_time_s"] is None else f"{s['settling_time_s']:.2f}"
                        for s in st)
        if ch:
            mism = (f"{1e3 * ch['valve_delay_s']:.1f} | {ch['friction_nm']:.2f} | "
                    f"{1e6 * ch['dead_volume_m3']:.0f} | "
                    + ", ".join(f"{ch[k] / base[k]:.2f}" for k in ("C_m3_per_s_pa", "K_S_N",
                                                                     "force_scale")))
        else:
            mism = "0 | 0 | 0 | 1, 1, 1"
        t = r["solve_time_ms"]
        return (f"| {name} | {mism} | {err} | {sett} | {r['switches']} "
                f"({r['switches'] / n_sw:.2f}) | {t['median']:.1f} / {t['max']:.1f} |")

    lines.append(row("nominal", result["nominal"], None))
    lines += [row(str(i + 1), r, r["changes"]) for i, r in enumerate(result["plants"])]
    w = result["worst"]
    lines += ["", f"Worst case: steady error {w['steady_error_deg']:.2f} deg, settling "
              f"{w['settling_time_s']:.2f} s, switches {w['switch_ratio']:.2f}x nominal, median "
              f"{w['solve_median_ms']:.1f} ms, max {w['solve_max_ms']:.1f} ms, fallbacks "
              f"{w['fallbacks']}; plants meeting every target: {w['plants_meeting_all']} of "
              f"{len(result['plants'])}."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", choices=["ekf", "mhe", "none"], default="ekf")
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--skip-independent", action="store_true")
    ap.add_argument("--out", metavar="JSON")
    ap.add_argument("--markdown", metavar="JSON",
                    help="print the documentation table of a finished run's JSON and stop")
    a = ap.parse_args(argv)
    if a.markdown:
        print(markdown(json.loads(Path(a.markdown).read_text())))
        return
    nominal = default_parameters()
    print(f"estimator {a.estimator}; plants seed {SEED}; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}")
    nom = run(nominal, nominal, a.estimator, 0)
    n_sw = nom["switches"]
    print(HEADER)
    print(_row("nom", nom, n_sw))
    out = {"seed": SEED, "ranges": {k: list(v) for k, v in RANGES.items()}, "targets": TARGETS,
           "estimator": a.estimator, "nominal": nom, "plants": []}
    for i, changes in enumerate(draw_plants(nominal, a.plants)):
        plant = nominal.replace(**changes)
        r = run(nominal.replace(valve_delay_s=changes["valve_delay_s"]), plant, a.estimator,
                i + 1)
        r.update(changes=changes, missed=check(r, n_sw))
        out["plants"].append(r)
        print(_row(str(i + 1), r, n_sw), flush=True)
    rows = out["plants"]
    worst = {"steady_error_deg": max(s["steady_error_deg"] for r in rows for s in r["steps"]),
             "settling_time_s": max(np.inf if s["settling_time_s"] is None else
                                    s["settling_time_s"] for r in rows for s in r["steps"]),
             "switch_ratio": max(r["switches"] for r in rows) / n_sw,
             "solve_median_ms": max(r["solve_time_ms"]["median"] for r in rows),
             "solve_max_ms": max(r["solve_time_ms"]["max"] for r in rows),
             "fallbacks": sum(r["fallbacks"] for r in rows),
             "plants_meeting_all": sum(not r["missed"] for r in rows)}
    out["worst"] = worst
    print("worst case: " + ", ".join(f"{k} {v:.3g}" for k, v in worst.items()))
    print("plant draws (delay ms, friction N m, dead volume 1e-5 m3, C x, K_S x, F x):")
    for i, c in enumerate(draw_plants(nominal, a.plants), start=1):
        rel = {k: c[k] / nominal[k] for k in ("C_m3_per_s_pa", "K_S_N", "force_scale")}
        print(f"  {i:2d}: {1e3 * c['valve_delay_s']:5.1f} {c['friction_nm']:5.2f} "
              f"{1e5 * c['dead_volume_m3']:5.2f} {rel['C_m3_per_s_pa']:5.2f} "
              f"{rel['K_S_N']:5.2f} {rel['force_scale']:5.2f}")
    if not a.skip_independent:
        try:
            ind = independent(nominal, a.estimator)
        except ImportError as e:
            print(f"independent plant not available: {e}")
        else:
            ind["missed"] = check(ind, n_sw)
            out["independent"] = ind
            print("independent plant, effects " + ", ".join(INDEPENDENT_EFFECTS) + ":")
            print(HEADER)
            print(_row("ind", ind, n_sw))
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=2, default=float) + "\n")
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
