"""How fast the closed loop finishes a step against what the actuator allows open loop.

Usage: ``python benchmarks/bench_mpc_speed.py [--plants N] [--random-steps N]
[--skip-mismatched] [--out FILE] [--markdown FILE]``

For each step the **open-loop time to a band** is the shortest horizon ``H`` (a multiple
of the 20 ms interval, bisection over ``H`` up to :data:`H_MAX_S`, from the first of a
0.1 s grid that stays if :data:`H_MAX_S` does not) on which the rounded schedule to the
target, started from the plant's state at the step's start, ends within the band and
stays in it over :data:`TAIL_S` of holding afterwards, replayed on the plant itself. The
schedule is ``pam schedule``'s (Gauss-Newton SQP of the same relaxed OCP, CIA rounding)
with the valves' holding after ``H`` written into the OCP (0.2 s of held intervals,
:class:`HeldTailOCP`): ``pam schedule`` alone plans to pass the target at ``H`` with
valves still open, and the arm then drifts on. The closed loop's settling time to the
same band is the first sample from which the angle stays inside it until the step ends.
Bands 1, 0.5 and 0.3 deg; the ratio closed / open loop is printed for each.

Controllers (:data:`CONTROLLERS`, all with the default EKF, RTI, 50 Hz, 0.5 s horizon):
``interval``, the default settings (each valve opening a whole 20 ms interval), and
``pulse``, openings of part of the interval (``RoundingSettings.valve_timing("pulse")``,
:class:`mpc.pulse.PulseRounding`: 1 ms edge resolution, 5 ms shortest opening, a valve
closed for at least 100 ms after closing). The
diagnosis section runs more variants on the steps -10, -25, -5 deg (the trade-off of
settle time against switches and air) and prints the angle one valve opening moves the
arm at each target (the model's prediction over the horizon).

Plants:

* nominal: the calibrated model (CVODES, noise 0.05 deg / 1 kPa), steps -10, -25, -5 deg
  (2 s each) and :data:`N_RANDOM` random steps over :data:`WORKING_RANGE_DEG` (1.5 s
  each, targets drawn with the fixed seed :data:`SEED_STEPS`);
* mismatched: the separately written plant of :mod:`benchmarks.independent_plant` with
  :data:`MISMATCH` drawn per plant (seed :data:`SEED_PLANTS`): valve dead time 0-20 ms
  (plus a 2 ms valve lag), Stribeck friction with Coulomb level 0-1 N m, dead volume
  0-5e-5 m3, C +-20 %, K_S +-15 %; the controller is the nominal model told the delay
  (dead time + lag). Its open-loop time is planned on the library model with that
  plant's values (delay, friction, dead volume, C, K_S) and replayed on the independent
  plant.

Targets (:data:`TARGETS`): nominal, every step to 0.5 deg within 1.5x its open-loop time
+ 0.1 s and to 0.3 deg within 2x + 0.1 s, overshoot <= 1 deg, steady error <= 0.3 deg;
mismatched, 0.5 deg within max(0.9 s, 1.5x the open-loop time + 0.1 s) and steady error
<= 0.5 deg on >= 90 % of the plants. Switches (every valve edge sent) and air per step are
printed beside the times, with their ratio to the ``interval`` controller's. Solve times
are per controller step (``OPENBLAS_NUM_THREADS=1``) on whatever machine runs this; the
ratio to the ``interval`` controller measured in the same run is the comparable figure.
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

from benchmarks.bench_robust_mpc import IndependentAdapter  # noqa: E402
from mpc import (  # noqa: E402
    LoopSettings,
    OcpSettings,
    Reference,
    RoundingSettings,
    RtiOCP,
    SimulatedPlant,
    round_schedule,
    run_closed_loop,
    solve_gauss_newton,
)
from mpc.controller import Controller  # noqa: E402
from mpc.loop import step_metrics  # noqa: E402
from mpc.rounding import codes_of  # noqa: E402
from pam_casadi import default_parameters  # noqa: E402
from pam_casadi.model import ActuatorModel  # noqa: E402
from pam_casadi.schedule import ValveSchedule  # noqa: E402
from pam_casadi.simulate import Simulator  # noqa: E402

DT = 0.02
BANDS = (1.0, 0.5, 0.3)
STEPS, DWELL = [-10.0, -25.0, -5.0], 2.0
#: random steps: number, range [deg], dwell [s], seed (fixed before any run)
N_RANDOM, WORKING_RANGE_DEG, RANDOM_DWELL, SEED_STEPS = 20, (-30.0, 0.0), 1.5, 1
#: mismatched plants: seed of the draw (fixed before any run) and ranges
SEED_PLANTS = 2
MISMATCH = {"dead_time_s": (0.0, 0.020), "coulomb_nm": (0.0, 1.0),
            "dead_volume_m3": (0.0, 5e-5), "C": (0.8, 1.2), "K_S": (0.85, 1.15)}
VALVE_LAG_TAU_S = 0.002
H_MAX_S, TAIL_S = 1.2, 1.0
TARGETS = {"nominal_0.5": (1.5, 0.1), "nominal_0.3": (2.0, 0.1), "overshoot_deg": 1.0,
           "nominal_steady_deg": 0.3, "mismatched_0.5_floor_s": 0.9,
           "mismatched_0.5": (1.5, 0.1), "mismatched_steady_deg": 0.5,
           "mismatched_share": 0.9, "switch_growth": 1.5}
CONTROLLERS = {"interval": RoundingSettings.valve_timing("interval"),
               "pulse": RoundingSettings.valve_timing("pulse")}
#: the trade-off runs of the diagnosis (nominal plant, steps -10, -25, -5)
VARIANTS = {
    "interval (whole 20 ms intervals)": RoundingSettings(),
    "interval, hold band 0.1 / exit 0.2": RoundingSettings(hold_band_deg=0.1,
                                                           deadband_exit_deg=0.2),
    "interval, horizon 1.0 s": (RoundingSettings(), OcpSettings(horizon_s=1.0)),
    "pulse 1 ms, min 2 ms": RoundingSettings(pulse_resolution_s=0.001, min_pulse_s=0.002),
    "pulse 1 ms, min 5 ms": RoundingSettings(pulse_resolution_s=0.001, min_pulse_s=0.005),
    "pulse 1 ms, min 5 ms, pause 100 ms (pulse)": RoundingSettings.valve_timing("pulse"),
}


class Recorder:
    """A plant with the members of :class:`mpc.loop.SimulatedPlant` that records, at
    each sample, its true state (``state()``) and the air drawn so far."""

    def __init__(self, plant, state):
        self.plant, self._state = plant, state
        self.params = getattr(plant, "params", None)
        self.states, self.air = [], []

    @property
    def air_m3(self):
        return getattr(self.plant, "air_m3", 0.0)

    def reset(self, x0=None):
        y = self.plant.reset(x0)
        self.states, self.air = [self._state()], [self.air_m3]
        return y

    def clean_readings(self):
        return self.plant.clean_readings()

    def step(self, u, dt):
        y = self.plant.step(u, dt)
        self.states.append(self._state())
        self.air.append(self.air_m3)
        return y


# -- open loop ------------------------------------------------------------------------------
#: intervals of holding after the schedule inside the open-loop OCP (0.2 s)
HELD_TAIL = 10


class HeldTailOCP(RtiOCP):
    """The Gauss-Newton OCP over ``n_free`` free intervals and :data:`HELD_TAIL` intervals
    with both valves held (the tail's inputs fixed at hold): the schedule knows that the
    valves hold after it, so its end is a rest, not a pass through the target."""

    def __init__(self, params, n_free):
        super().__init__(params, OcpSettings(horizon_s=(n_free + HELD_TAIL) * DT),
                         blocks=[1] * n_free + [HELD_TAIL])
        self.n_free = n_free

    def _constraints(self, xs, u_bar, g):
        c = super()._constraints(xs, u_bar, g)
        tail = len(self.blocks) - 1
        c["lbx"][4 * tail:] = c["ubx"][4 * tail:] = -u_bar[:, self.n_free]
        return c


def rounded_schedule(params, x0, target, n):
    """The rounded schedule of ``n`` intervals from ``x0`` to ``target`` [deg], both valves
    held after it: Gauss-Newton SQP of the relaxed OCP with the held tail
    (:class:`HeldTailOCP`), CIA rounding of the free intervals (``pam schedule``'s
    rounding); codes (v1, v2) or None."""
    sol = solve_gauss_newton(HeldTailOCP(params, n), x0, target)
    if not sol.success:
        return None
    w, _ = round_schedule(sol.w[:, :n], DT, "cia")
    return codes_of(w)


def model_replay(params):
    """``replay(x0, v1, v2) -> (t, theta_deg)`` on the library model (CVODES), the
    schedule then :data:`TAIL_S` of holding."""
    model = ActuatorModel(params)
    sim = Simulator(model=model, dt_out=DT)

    def replay(x0, v1, v2):
        n = len(v1)
        t = np.arange(n + 1) * DT
        tr = sim.simulate(ValveSchedule(t, np.r_[v1, 0], np.r_[v2, 0]), n * DT + TAIL_S,
                          np.asarray(x0, float)[:4])
        return np.asarray(tr.t_s), np.degrees(np.asarray(tr.x[0]))
    return replay


def independent_replay(plant):
    """``replay(x0, v1, v2)`` on an independent plant from its full state ``x0``."""
    def replay(x0, v1, v2):
        n = len(v1)
        t = np.arange(n + 1) * DT
        out = plant.simulate(t, np.r_[v1, 0], np.r_[v2, 0], n * DT + TAIL_S, DT, x0=x0)
        return np.asarray(out["t_s"]), np.asarray(out["theta_deg"])
    return replay


def open_loop_times(plan_params, replay, x0, target, bands=BANDS):
    """Open-loop time [s] to each band (None beyond :data:`H_MAX_S`), by bisection over
    the number of intervals; the final deviation [deg] of each shortest schedule."""
    cache = {}

    def miss(n):
        """Largest |theta - target| from the schedule's end on [deg] (inf: no schedule)."""
        if n not in cache:
            codes = (rounded_schedule(plan_params, x0[:4], target, n) if n > 0 else
                     (np.zeros(0, int), np.zeros(0, int)))
            if codes is None:
                cache[n] = np.inf
            else:
                t, th = replay(x0, *codes)
                cache[n] = float(np.max(np.abs(th[t >= n * DT - 1e-9] - target)))
        return cache[n]

    n_max, out, lo = int(round(H_MAX_S / DT)), {}, 1
    for band in sorted(bands, reverse=True):
        if miss(lo - 1) <= band:
            out[band] = ((lo - 1) * DT, miss(lo - 1))
            continue
        # an upper end that stays in the band: H_MAX_S, else the first of a 0.1 s grid
        # (the long horizons' Gauss-Newton SQP may not converge in its 30 steps)
        b = n_max if miss(n_max) <= band else next(
            (n for n in range(lo + 4, n_max, 5) if miss(n) <= band), None)
        if b is None:
            out[band] = (None, miss(n_max))
            continue
        a = max([n for n in cache if n < b and cache[n] > band], default=lo - 1)
        # miss(a) > band, miss(b) <= band
        while b - a > 1:
            m = (a + b) // 2
            a, b = (a, m) if miss(m) <= band else (m, b)
        out[band], lo = (b * DT, miss(b)), b
    return out


# -- closed loop ----------------------------------------------------------------------------
def closed_loop(ctrl, plant, reference, rounding, seed, state):
    """One closed loop; per step its settling times to each band, overshoot, steady error,
    switches, air, start state; the solve times."""
    rec = Recorder(plant, state)
    res = run_closed_loop(ctrl, rec, reference, OcpSettings(),
                          LoopSettings(seed=seed), scheme="rti",
                          rounding=rounding)
    t = np.asarray(res.log["t_s"])
    th = np.asarray(res.log["theta_deg"])
    steps = []
    for a, b, target in reference.steps:
        i0 = int(round(a / DT))
        start = th[i0]
        sel = (t >= a - 1e-9) & (t < b - 1e-9)
        sign = np.sign(target - start) or 1.0
        sw = step_switches(res.edges, a, b)
        st = {"target_deg": target, "from_deg": float(start),
              "settle_s": {band: step_metrics(t, th, a, b, target, band)["settling_time_s"]
                           for band in BANDS},
              "overshoot_deg": float(max(0.0, np.max(sign * (th[sel] - target)))),
              "steady_error_deg": step_metrics(t, th, a, b, target, 0.5)["steady_error_deg"],
              "switches": sw, "air_nl": 1e3 * (rec.air[int(round(b / DT))] - rec.air[i0]),
              "x0": np.asarray(rec.states[i0]).tolist()}
        steps.append(st)
    return {"steps": steps, "solve_time_ms": res.solve_time_ms,
            "switches": sum(res.switches.values()), "air_nl": res.air_nl,
            "fallbacks": res.fallbacks["count"]}


def step_switches(edges, a, b):
    """Valve edges sent within ``[a, b)`` [s], both valves."""
    t = np.asarray(edges["t_s"])
    n = 0
    for v in ("valve1", "valve2"):
        c = np.asarray(edges[v])
        before = c[t < a - 1e-9]
        seq = np.r_[before[-1:] if before.size else [0], c[(t >= a - 1e-9) & (t < b - 1e-9)]]
        n += int(np.sum(np.diff(seq) != 0))
    return n


def random_targets():
    rng = np.random.default_rng(SEED_STEPS)
    return [float(np.round(v, 1)) for v in rng.uniform(*WORKING_RANGE_DEG, N_RANDOM)]


def fmt_t(v):
    return "  -  " if v is None else f"{v:5.2f}"


def print_steps(name, runs, ol):
    """One line per step: open-loop and closed-loop times to each band, ratios."""
    print(f"  {name}: target  OL(1/0.5/0.3) [s]   " + "   ".join(
        f"{c}: CL(1/0.5/0.3) [s] ratio(0.5/0.3) os sw air" for c in runs))
    for i, ol_i in enumerate(ol):
        row = f"  {runs[next(iter(runs))]['steps'][i]['target_deg']:7.1f} " + " ".join(
            fmt_t(ol_i[b][0]) for b in BANDS)
        for r in runs.values():
            s = r["steps"][i]
            ratios = [None if s["settle_s"][b] is None or ol_i[b][0] is None else
                      s["settle_s"][b] / ol_i[b][0] for b in (0.5, 0.3)]
            row += (" | " + " ".join(fmt_t(s["settle_s"][b]) for b in BANDS) + " "
                    + " ".join(fmt_t(x) for x in ratios)
                    + f" {s['overshoot_deg']:4.2f} {s['switches']:3d} {s['air_nl']:5.3f}")
        print(row, flush=True)


def nominal_checks(run, ol):
    """Per step, the nominal targets it misses (list of names)."""
    out = []
    for s, o in zip(run["steps"], ol):
        miss = []
        for band, key in ((0.5, "nominal_0.5"), (0.3, "nominal_0.3")):
            f, c = TARGETS[key]
            t_ol, t_cl = o[band][0], s["settle_s"][band]
            if t_cl is None or (t_ol is not None and t_cl > f * t_ol + c) or (
                    t_ol is None and t_cl > f * H_MAX_S + c):
                miss.append(f"settle {band}")
        if s["overshoot_deg"] > TARGETS["overshoot_deg"]:
            miss.append("overshoot")
        if s["steady_error_deg"] > TARGETS["nominal_steady_deg"]:
            miss.append("steady")
        out.append(miss)
    return out


def mismatched_checks(run, ol):
    out = []
    for s, o in zip(run["steps"], ol):
        miss = []
        t_ol, t_cl = o[0.5][0], s["settle_s"][0.5]
        f, c = TARGETS["mismatched_0.5"]
        limit = max(TARGETS["mismatched_0.5_floor_s"],
                    f * (H_MAX_S if t_ol is None else t_ol) + c)
        if t_cl is None or t_cl > limit:
            miss.append("settle 0.5")
        if s["steady_error_deg"] > TARGETS["mismatched_steady_deg"]:
            miss.append("steady")
        out.append(miss)
    return out


def quantum(params, x_end, target):
    """Angle [deg] that one valve opening of a whole interval (20 ms) and of 2 ms moves
    the arm from ``x_end`` (the model's held arm over the 0.5 s horizon, mean of its last
    0.1 s, against holding): fill1, exhaust1, fill2, exhaust2."""
    ctrl = Controller(params)
    base = ctrl.hold_prediction(x_end)[-5:].mean()
    out = {}
    for share, label in ((1.0, "20 ms"), (0.1, "2 ms")):
        vals = []
        for v in range(2):
            for m in (0, 2):
                w = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
                w[3 * v + 1] -= share
                w[3 * v + m] += share
                vals.append(float(ctrl.hold_prediction(x_end, None, w)[-5:].mean() - base))
        out[label] = vals
    return out


def diagnosis(params, log):
    """Variants on the nominal plant, steps -10, -25, -5: times to 0.5 / 0.3 deg, switches,
    air, corrections after entering the 1 deg band; the quantum of one opening."""
    ref = Reference.steps_of(STEPS, DWELL)
    out = {}
    print("\nDiagnosis (nominal plant, steps -10/-25/-5): settle 0.5 | 0.3 deg [s], "
          "edges per step, air per step [NL], samples with a valve opening after first "
          "entering 1 deg")
    for name, r in VARIANTS.items():
        r, ocp = r if isinstance(r, tuple) else (r, OcpSettings())
        res = run_closed_loop(params, params, ref, ocp, LoopSettings(),
                              scheme="rti", rounding=r)
        t, th = np.asarray(res.log["t_s"]), np.asarray(res.log["theta_deg"])
        v1, v2 = np.asarray(res.log["valve1"]), np.asarray(res.log["valve2"])
        rows = []
        for a, b, target in ref.steps:
            sel = (t >= a - 1e-9) & (t < b - 1e-9)
            seg = np.abs(th[sel] - target)
            first = int(np.argmax(seg <= 1.0)) if np.any(seg <= 1.0) else seg.size
            acts = int(np.sum((v1[sel][first:] != 0) | (v2[sel][first:] != 0)))
            rows.append({"settle_0.5": step_metrics(t, th, a, b, target, 0.5)["settling_time_s"],
                         "settle_0.3": step_metrics(t, th, a, b, target, 0.3)["settling_time_s"],
                         "switches": step_switches(res.edges, a, b), "corrections": acts})
        out[name] = {"steps": rows, "air_nl": res.air_nl, "solve_time_ms": res.solve_time_ms}
        print(f"  {name:44s} " + "  ".join(
            f"{fmt_t(s['settle_0.5'])}|{fmt_t(s['settle_0.3'])} sw {s['switches']:2d} "
            f"corr {s['corrections']:2d}" for s in rows)
            + f"  air {res.air_nl:.3f} NL, solve median {res.solve_time_ms['median']:.2f} "
            f"max {res.solve_time_ms['max']:.2f} ms", flush=True)
        if name.startswith("interval ("):
            sim_x = _states_at_ends(params, res, ref)
    print("  angle one opening moves the arm at the end of each step [deg] "
          "(fill1, exhaust1, fill2, exhaust2):")
    out["quantum"] = []
    for (_a, _b, target), x in zip(ref.steps, sim_x):
        q = quantum(params, x, target)
        out["quantum"].append({"target_deg": target, **q})
        print(f"    {target:6.1f} deg: 20 ms " + ", ".join(f"{v:+.2f}" for v in q["20 ms"])
              + "; 2 ms " + ", ".join(f"{v:+.2f}" for v in q["2 ms"]))
    return out


def _states_at_ends(params, res, ref):
    """Rest states at the end of each step of a run, from its logged pressures and angle."""
    from pam_casadi.measurement import state_from_readings
    t = np.asarray(res.log["t_s"])
    out = []
    for _a, b, _target in ref.steps:
        i = int(np.flatnonzero(t < b - 1e-9)[-1])
        out.append(state_from_readings(res.log["theta_deg"][i], res.log["p1_kpa"][i],
                                       res.log["p2_kpa"][i], params))
    return out


def draw_mismatched(nominal, n):
    """``n`` independent plants' settings (see the module docstring)."""
    from benchmarks.independent_plant import EFFECTS
    rng = np.random.default_rng(SEED_PLANTS)
    fr = EFFECTS["stribeck_friction"]["settings"]
    out = []
    for _ in range(n):
        d = {k: float(rng.uniform(*r)) for k, r in MISMATCH.items()}
        d["static_nm"] = d["coulomb_nm"] * float(rng.uniform(1.2, 2.0))
        d["stribeck_speed_rad_s"] = float(rng.uniform(*fr["stribeck_speed_rad_s"][1:]))
        d["viscous_nm_s"] = float(rng.uniform(*fr["viscous_nm_s"][1:]))
        out.append(d)
    return out


def mismatched_plant(nominal, d, seed):
    """(independent plant, controller parameters, planning parameters) of draw ``d``."""
    from benchmarks.independent_plant import IndependentPlant
    pj = nominal.replace(dead_volume_m3=d["dead_volume_m3"],
                         C_m3_per_s_pa=d["C"] * nominal["C_m3_per_s_pa"],
                         K_S_N=d["K_S"] * nominal["K_S_N"]).to_dict()
    effects = {"valve_lag": {"dead_time_s": d["dead_time_s"], "tau_s": VALVE_LAG_TAU_S},
               "stribeck_friction": {k: d[k] for k in ("coulomb_nm", "static_nm",
                                                       "stribeck_speed_rad_s",
                                                       "viscous_nm_s")}}
    delay = d["dead_time_s"] + VALVE_LAG_TAU_S
    plant = IndependentPlant(pj, effects, noise={"theta_deg": 0.05, "p1_kpa": 1.0,
                                                 "p2_kpa": 1.0}, seed=seed)
    plan_params = nominal.replace(
        valve_delay_s=delay, friction_nm=d["coulomb_nm"], dead_volume_m3=d["dead_volume_m3"],
        C_m3_per_s_pa=d["C"] * nominal["C_m3_per_s_pa"], K_S_N=d["K_S"] * nominal["K_S_N"])
    return plant, nominal.replace(valve_delay_s=delay), plan_params


def summary(name, runs, ol, checks):
    """Pass counts, worst ratios, switch and air growth, solve times of each controller."""
    out = {}
    base = runs["interval"]
    for c, r in runs.items():
        miss = checks(r, ol)
        ratios = {b: [s["settle_s"][b] / o[b][0] for s, o in zip(r["steps"], ol)
                      if s["settle_s"][b] is not None and o[b][0]] for b in BANDS}
        growth = [s["switches"] / max(1, p["switches"]) for s, p in
                  zip(r["steps"], base["steps"])]
        air = [s["air_nl"] / p["air_nl"] for s, p in zip(r["steps"], base["steps"])
               if p["air_nl"] > 0]
        out[c] = {"steps_meeting": sum(not m for m in miss), "steps": len(miss),
                  "missed": miss, "median_ratio": {b: float(np.median(v)) if v else None
                                                   for b, v in ratios.items()},
                  "max_ratio": {b: float(np.max(v)) if v else None for b, v in ratios.items()},
                  "switch_growth_max": float(np.max(growth)),
                  "switches": sum(s["switches"] for s in r["steps"]),
                  "air_nl": sum(s["air_nl"] for s in r["steps"]),
                  "air_growth_max": float(np.max(air)) if air else None,
                  "solve_time_ms": r["solve_time_ms"]}
        o = out[c]
        print(f"  {name} {c}: steps meeting every target {o['steps_meeting']}/{o['steps']}; "
              "CL/OL ratio median (max) "
              + ", ".join(f"{b:g} deg {_r(o['median_ratio'][b])} ({_r(o['max_ratio'][b])})"
                          for b in BANDS)
              + f"; edges {o['switches']} (per step at most {o['switch_growth_max']:.2f}x "
              f"interval); air {o['air_nl']:.3f} NL"
              + (f" (per step at most {o['air_growth_max']:.2f}x)" if air else "")
              + f"; solve median {r['solve_time_ms']['median']:.2f} ms, max "
              f"{r['solve_time_ms']['max']:.2f} ms", flush=True)
    return out


def _r(v):
    return "-" if v is None else f"{v:.2f}"


def main(argv=None):
    """Long on purpose: the nominal, random-step and mismatched sections in the order the
    documentation quotes them, each an open-loop pass and the closed loops of each controller."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--random-steps", type=int, default=N_RANDOM)
    ap.add_argument("--skip-mismatched", action="store_true")
    ap.add_argument("--skip-diagnosis", action="store_true")
    ap.add_argument("--skip-nominal", action="store_true")
    ap.add_argument("--out", metavar="JSON")
    ap.add_argument("--markdown", metavar="JSON", nargs="+",
                    help="print the documentation tables of finished runs' JSON and stop")
    a = ap.parse_args(argv)
    if a.markdown:
        print(markdown([json.loads(Path(p).read_text()) for p in a.markdown]))
        return 0
    t_start = time.perf_counter()
    nominal = default_parameters()
    out = {"targets": TARGETS, "controllers": {k: vars(v) for k, v in CONTROLLERS.items()}}
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}; bands {BANDS} deg;"
          f" open loop: bisection over H <= {H_MAX_S} s, {TAIL_S} s hold after")
    if not a.skip_diagnosis:
        out["diagnosis"] = diagnosis(nominal, print)
    replay = model_replay(nominal)
    targets = random_targets()[:a.random_steps]
    nominal_refs = [] if a.skip_nominal else [
        ("steps", Reference.steps_of(STEPS, DWELL)),
        ("random", Reference.steps_of(targets, RANDOM_DWELL))]
    for label, ref in nominal_refs:
        print(f"\nNominal plant, {label} {[s[2] for s in ref.steps]}:")
        runs = {}
        for c, r in CONTROLLERS.items():
            plant = SimulatedPlant(nominal, DT, LoopSettings().sensors())
            runs[c] = closed_loop(nominal, plant, ref, r, 0, lambda p=plant: np.array(p.sim.x))
        # the open loop starts from the plant's true state at the step's start in the
        # interval controller's run (the rest its previous step left)
        ol = [open_loop_times(nominal, replay, np.asarray(s["x0"]), s["target_deg"])
              for s in runs["interval"]["steps"]]
        print_steps(label, runs, ol)
        out[f"nominal_{label}"] = {"runs": runs, "open_loop": _ol_json(ol),
                                   "summary": summary(label, runs, ol, nominal_checks)}
    if not a.skip_mismatched:
        print(f"\nMismatched (independent) plants, steps {STEPS}:")
        plants = []
        for i, d in enumerate(draw_mismatched(nominal, a.plants)):
            plant, ctrl, plan_params = mismatched_plant(nominal, d, i + 1)
            plant.noise = {}   # the open-loop replay reads the clean angle
            runs = {}
            for c, r in CONTROLLERS.items():
                plant_c, _, _ = mismatched_plant(nominal, d, i + 1)
                runs[c] = closed_loop(ctrl, IndependentAdapter(plant_c),
                                      Reference.steps_of(STEPS, DWELL), r, i + 1,
                                      lambda p=plant_c: p.x.copy())
            ol = [open_loop_times(plan_params, independent_replay(plant), np.asarray(s["x0"]),
                                  s["target_deg"], bands=(0.5,))
                  for s in runs["interval"]["steps"]]
            ol = [{b: o.get(b, (None, None)) for b in BANDS} for o in ol]
            print(f" plant {i + 1}: dead time {1e3 * d['dead_time_s']:.1f} ms, Coulomb "
                  f"{d['coulomb_nm']:.2f} N m, dead volume {1e6 * d['dead_volume_m3']:.0f} cm3,"
                  f" C x{d['C']:.2f}, K_S x{d['K_S']:.2f}")
            print_steps(f"plant {i + 1}", runs, ol)
            plants.append({"draw": d, "runs": runs, "open_loop": _ol_json(ol),
                           "missed": {c: mismatched_checks(r, ol) for c, r in runs.items()}})
        out["mismatched"] = {"plants": plants, "summary": {}}
        for c in CONTROLLERS:
            ok = sum(not any(p["missed"][c]) for p in plants)
            sw = max(s["switches"] / max(1, q["switches"]) for p in plants for s, q in
                     zip(p["runs"][c]["steps"], p["runs"]["interval"]["steps"]))
            med = [p["runs"][c]["solve_time_ms"]["median"] for p in plants]
            mx = [p["runs"][c]["solve_time_ms"]["max"] for p in plants]
            t05 = [s["settle_s"][0.5] for p in plants for s in p["runs"][c]["steps"]]
            worst = max(np.inf if v is None else v for v in t05)
            out["mismatched"]["summary"][c] = {"plants_meeting": ok, "plants": len(plants),
                                               "switch_growth_max": sw,
                                               "settle_0.5_worst_s": worst,
                                               "solve_median_ms_max": max(med),
                                               "solve_max_ms_max": max(mx)}
            print(f"  mismatched {c}: plants meeting both targets on every step {ok}/"
                  f"{len(plants)} ({100 * ok / len(plants):.0f} %); worst time to 0.5 deg "
                  f"{worst:.2f} s; edges per step at most {sw:.2f}x interval; solve median "
                  f"<= {max(med):.2f} ms, max <= {max(mx):.2f} ms", flush=True)
    print(f"\nwall time {time.perf_counter() - t_start:.0f} s")
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=2, default=_json_default) + "\n")
        print(f"wrote {a.out}")
    return 0


def markdown(results):
    """The documentation's tables of finished runs (their JSON dicts, e.g. the nominal and the
    mismatched half): per nominal step the open-loop and closed-loop times, then the
    summaries."""
    lines = []
    for res in results:
        for label in ("steps", "random"):
            sec = res.get(f"nominal_{label}")
            if not sec:
                continue
            runs, ol = sec["runs"], sec["open_loop"]
            if label == "steps":
                lines += ["| target [deg] | open loop 1 / 0.5 / 0.3 deg [s] | "
                          + " | ".join(f"{c}: 1 / 0.5 / 0.3 deg [s], ratio 0.5 / 0.3, "
                                       "overshoot, steady error [deg], edges, air [NL]"
                                       for c in runs) + " |",
                          "| --- | --- | " + " | ".join("---" for _ in runs) + " |"]
                for i, o in enumerate(ol):
                    cells = []
                    for r in runs.values():
                        st = r["steps"][i]
                        t = [st["settle_s"][str(b)] for b in BANDS]
                        rat = [None if t[k] is None or o[str(b)]["time_s"] is None else
                               t[k] / o[str(b)]["time_s"] for k, b in ((1, 0.5), (2, 0.3))]
                        cells.append(" / ".join(_r(v) for v in t) + ", "
                                     + " / ".join(_r(v) for v in rat)
                                     + f", {st['overshoot_deg']:.2f}, "
                                     f"{st['steady_error_deg']:.2f}, {st['switches']}, "
                                     f"{st['air_nl']:.3f}")
                    lines.append(f"| {runs['interval']['steps'][i]['target_deg']:g} | "
                                 + " / ".join(_r(o[str(b)]["time_s"]) for b in BANDS)
                                 + " | " + " | ".join(cells) + " |")
                lines.append("")
            for c, sm in sec["summary"].items():
                worst_steady = max(s["steady_error_deg"] for s in runs[c]["steps"])
                worst_os = max(s["overshoot_deg"] for s in runs[c]["steps"])
                lines.append(
                    f"- {label}, {c}: {sm['steps_meeting']} of {sm['steps']} steps meet "
                    "every target; closed / open loop median (max) "
                    + ", ".join(f"{b:g} deg {_r(sm['median_ratio'][str(b)])} "
                                f"({_r(sm['max_ratio'][str(b)])})" for b in BANDS)
                    + f"; overshoot <= {worst_os:.2f} deg, steady error <= "
                    f"{worst_steady:.2f} deg; {sm['switches']} edges (per step at most "
                    f"{sm['switch_growth_max']:.2f}x interval), air {sm['air_nl']:.3f} NL; "
                    f"controller step median {sm['solve_time_ms']['median']:.2f} ms, max "
                    f"{sm['solve_time_ms']['max']:.2f} ms")
        mm = res.get("mismatched")
        if mm:
            for c, sm in mm["summary"].items():
                steady = max(s["steady_error_deg"] for p in mm["plants"]
                             for s in p["runs"][c]["steps"])
                missed = [f"{i + 1} ({', '.join(sorted({m for ms in p['missed'][c] for m in ms}))})"
                          for i, p in enumerate(mm["plants"]) if any(p["missed"][c])]
                lines.append(
                    f"- mismatched, {c}: {sm['plants_meeting']} of {sm['plants']} plants meet "
                    f"both targets on every step; worst time to 0.5 deg "
                    f"{sm['settle_0.5_worst_s']:.2f} s, worst steady error {steady:.2f} deg; "
                    f"edges per step at most {sm['switch_growth_max']:.2f}x interval; "
                    f"controller step median <= {sm['solve_median_ms_max']:.2f} ms, max <= "
                    f"{sm['solve_max_ms_max']:.2f} ms; missing: "
                    + (", ".join(missed) or "none"))
    return "\n".join(lines)


def _ol_json(ol):
    return [{str(b): {"time_s": v[0], "final_miss_deg": v[1]} for b, v in o.items()}
            for o in ol]


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


if __name__ == "__main__":
    sys.exit(main())
