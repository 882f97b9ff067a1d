"""Closed-loop MPC against a plant simulator that is not the controller's model.

Every ``dt`` (default 20 ms, 50 Hz): estimate the state from the noisy measurements
(angle and pressures measured; the speed from the controller model's one-step prediction
corrected by the angle innovation), solve the relaxed OCP warm-started from the shifted
previous solution, round the first interval by sum-up rounding of the whole horizon (the
rounding memory is carried between samples), apply the valve codes to the plant for one
interval. If the solver fails, or returns anything not finite, both valves hold and the
fallback is recorded; no NaN or out-of-range code is ever applied.
"""
import time
from dataclasses import dataclass, field

import numpy as np

from pam_casadi.actuator import build_model, code_to_weights, initial_state
from pam_casadi.errors import PamError
from pam_casadi.schedule import ValveSchedule
from pam_casadi.simulate import Simulator

from .ocp import HOLD, OcpSettings, RelaxedOCP
from .rounding import CODES


@dataclass
class Reference:
    """Angle reference theta_ref(t) [deg]: steps with a dwell, or a sampled trajectory."""

    t_s: np.ndarray
    theta_deg: np.ndarray
    steps: list = field(default_factory=list)  # [(t_start, t_end, target)]

    @classmethod
    def steps_of(cls, targets, dwell):
        if dwell <= 0 or not targets:
            raise PamError("a step reference needs targets and a positive dwell")
        t = np.arange(len(targets)) * dwell
        steps = [(float(a), float(a + dwell), float(v)) for a, v in zip(t, targets)]
        return cls(np.r_[t, t[-1] + dwell], np.r_[targets, targets[-1]], steps)

    @classmethod
    def from_csv(cls, path):
        import csv
        from pam_casadi.errors import DataError
        try:
            rows = list(csv.DictReader(open(path, newline="")))
        except OSError as e:
            raise DataError(path, f"cannot read: {e.strerror}") from None
        if not rows or set(rows[0]) != {"t_s", "theta_deg"}:
            raise DataError(path, "expected columns t_s,theta_deg", row=0)
        t, th = [], []
        for i, r in enumerate(rows, start=1):
            for c in ("t_s", "theta_deg"):
                try:
                    v = float(r[c])
                except ValueError:
                    raise DataError(path, f"'{r[c]}' is not a number", row=i, column=c) from None
                if not np.isfinite(v):
                    raise DataError(path, "not a finite number", row=i, column=c)
            t.append(float(r["t_s"]))
            th.append(float(r["theta_deg"]))
        if np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 2
            raise DataError(path, "time does not increase", row=i, column="t_s")
        return cls(np.array(t), np.array(th))

    @property
    def duration(self):
        return float(self.t_s[-1])

    def __call__(self, t):
        t = np.asarray(t, float)
        if self.steps:
            idx = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 1)
            return self.theta_deg[idx]
        return np.interp(t, self.t_s, self.theta_deg)


@dataclass
class LoopSettings:
    """Closed-loop settings.

    Attributes
    ----------
    noise_deg, noise_kpa : float
        Standard deviations of the angle and pressure measurement noise.
    seed : int
    settle_band_deg : float
        Band for the settling time of each step.
    speed_gain : float
        Correction gain of the speed estimate.
    preview : bool
        Let the OCP see future reference changes (default: the current target is held
        over the horizon, so a step is not anticipated).
    deadband_deg, deadband_speed_deg_s : float
        Within this angle error and speed of a constant target both valves hold: the
        relaxed optimum stays slightly fractional near the target, and rounding it makes
        on/off valves chatter (0 switches the deadband off).
    """

    noise_deg: float = 0.05
    noise_kpa: float = 1.0
    seed: int = 0
    settle_band_deg: float = 0.5
    speed_gain: float = 0.5
    preview: bool = False
    deadband_deg: float = 0.15
    deadband_speed_deg_s: float = 2.0


def run_closed_loop(ctrl_params, plant_params, reference, ocp_settings=None, loop=None,
                    x0=None, progress=print, scheme="nlp"):
    """Simulate the closed loop; returns the result dict and the plant trace columns."""
    s = ocp_settings or OcpSettings()
    loop = loop or LoopSettings()
    if scheme == "nlp":
        ocp = RelaxedOCP(ctrl_params, s)
    elif scheme == "rti":
        from .rti import RtiOCP
        ocp = RtiOCP(ctrl_params, s)
    else:
        raise PamError(f"unknown scheme {scheme!r}: 'nlp' or 'rti'")
    plant = Simulator("cvodes", dt_out=s.dt)
    model = build_model()
    rng = np.random.default_rng(loop.seed)
    x = initial_state(plant_params) if x0 is None else np.asarray(x0, float)
    n_steps = int(round(reference.duration / s.dt))
    est = x.copy()
    warm, w_prev, memory = None, HOLD.copy(), np.zeros(6)
    log = {k: [] for k in ("t_s", "valve1", "valve2", "theta_deg", "p1_kpa", "p2_kpa",
                           "force1_n", "force2_n")}
    times, fallbacks, air = [], [], 0.0
    deadband_count = 0
    cold_retries = 0
    x_pred = None
    for k in range(n_steps):
        t = k * s.dt
        # measurement and estimate
        meas = x + np.array([np.radians(loop.noise_deg) * rng.standard_normal(), 0.0,
                             1e3 * loop.noise_kpa * rng.standard_normal(),
                             1e3 * loop.noise_kpa * rng.standard_normal()])
        if x_pred is None:
            omega = 0.0
        else:
            omega = x_pred[1] + loop.speed_gain * (meas[0] - x_pred[0]) / s.dt
        est = np.array([meas[0], omega, meas[2], meas[3]])
        ref = reference(t + np.arange(s.n + 1) * s.dt) if loop.preview else \
            np.full(s.n + 1, float(reference(t)))
        t0 = time.perf_counter()
        sol = ocp.solve(est, ref, w_prev, warm)
        if not sol.success and warm is not None:
            retried = ocp.solve(est, ref, w_prev, None)  # second try: cold start
            if retried.success:
                sol = retried
                cold_retries += 1
        codes = (0, 0)
        in_band = (loop.deadband_deg > 0 and abs(np.degrees(est[0]) - ref[0]) < loop.deadband_deg
                   and abs(np.degrees(est[1])) < loop.deadband_speed_deg_s
                   and np.all(ref == ref[0]))
        if sol.success and in_band:
            warm = ocp.shift(sol)
            memory = np.zeros(6)
            deadband_count += 1
        elif sol.success:
            # sum-up rounding with memory: the first interval's mode per valve
            chosen = []
            for v in range(2):
                a = sol.w[3 * v:3 * v + 3, 0]
                acc = memory[3 * v:3 * v + 3] + a * s.dt
                m = int(np.argmax(acc))
                acc[m] -= s.dt
                memory[3 * v:3 * v + 3] = acc
                chosen.append(int(CODES[m]))
            codes = tuple(chosen)
            warm = ocp.shift(sol)
        else:
            fallbacks.append({"t_s": t, "reason": sol.status})
            warm, memory = None, np.zeros(6)
        times.append(time.perf_counter() - t0)
        w_applied = np.r_[code_to_weights(codes[0]), code_to_weights(codes[1])]
        w_prev = w_applied
        # plant: one interval
        y = np.array(model.outputs(x, plant_params.vector())).ravel()
        for key, val in zip(("theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n"), y[:5]):
            log[key].append(float(val))
        log["t_s"].append(t)
        log["valve1"].append(codes[0])
        log["valve2"].append(codes[1])
        q0 = float(model.supply_flow(x, w_applied, plant_params.vector()))
        tr = plant.simulate(ValveSchedule([0.0], [codes[0]], [codes[1]]), s.dt, x, plant_params)
        x_new = tr.x[:, -1]
        q1 = float(model.supply_flow(x_new, w_applied, plant_params.vector()))
        air += 0.5 * (q0 + q1) * s.dt
        x = x_new
        x_pred = ocp.simulate(est, w_applied[:, None])[:, -1]
        if progress and (k + 1) % 50 == 0:
            progress(f"  t = {t + s.dt:5.2f} s: theta {np.degrees(x[0]):7.2f} deg, ref "
                     f"{ref[0]:7.2f}, solve {1e3 * times[-1]:.1f} ms")
    y = np.array(model.outputs(x, plant_params.vector())).ravel()
    log["t_s"].append(n_steps * s.dt)
    log["valve1"].append(0)
    log["valve2"].append(0)
    for key, val in zip(("theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n"), y[:5]):
        log[key].append(float(val))
    th = np.array(log["theta_deg"])
    tt = np.array(log["t_s"])
    err = th[:-1] - reference(tt[:-1])
    steps = []
    for a, b, target in (reference.steps or [(0.0, reference.duration, float(reference(0)))]):
        sel = (tt >= a - 1e-9) & (tt < b - 1e-9)
        seg_t, seg = tt[sel], th[sel]
        tail = seg[seg_t >= a + 0.75 * (b - a)]
        outside = np.flatnonzero(np.abs(seg - target) > loop.settle_band_deg)
        if outside.size == 0:
            settle = 0.0
        elif outside[-1] == seg.size - 1:
            settle = None
        else:
            settle = float(seg_t[outside[-1] + 1] - a)
        steps.append({"target_deg": target, "steady_error_deg": float(abs(np.mean(tail) - target))
                      if tail.size else None, "settling_time_s": settle})
    v1, v2 = np.array(log["valve1"]), np.array(log["valve2"])
    ms = 1e3 * np.array(times)
    result = {"tracking_rmse_deg": float(np.sqrt(np.mean(err ** 2))), "steps": steps,
              "switches": {"valve1": int(np.sum(v1[1:-1] != v1[:-2])),
                           "valve2": int(np.sum(v2[1:-1] != v2[:-2]))},
              "air_nl": 1e3 * air,
              "solve_time_ms": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                                "max": float(np.max(ms))},
              "fallbacks": {"count": len(fallbacks), "events": fallbacks},
              "deadband_holds": deadband_count,
              "cold_start_retries": cold_retries,
              "settings": {"dt": s.dt, "horizon_s": s.horizon_s, "solver": s.solver,
                           "scheme": scheme,
                           "noise_deg": loop.noise_deg, "noise_kpa": loop.noise_kpa,
                           "seed": loop.seed}}
    return result, log
