"""The relaxed optimal control problem: direct multiple shooting on the core model.

Each valve is a three-mode input written as mode weights ``[fill, hold, exhaust]`` in
[0, 1] that sum to one (the convex hull of the on/off modes), so the 6 weights of an
interval enter the relaxed dynamics ``f(x, w) = sum_m w_m f(x, mode m)``
(:func:`pam_casadi.actuator.build_model`, smooth force limit). Stage ``k`` holds
``x_k`` then ``w_k``; the gap constraint ``x_{k+1} = F(x_k, w_k)`` (RK4, ``substeps`` per
interval) and the two sum-to-one constraints follow in stage order, which is the layout
FATROP's structure detection expects.

Cost (theta in degrees, air in normal litres)::

    J = sum_k dt q_theta (theta_k - ref_k)^2 + q_T (theta_N - ref_N)^2 + q_w omega_N^2
        + r_switch sum_k |w_k - w_{k-1}|^2 + r_air sum_k air_k
"""
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pam_casadi.actuator import build_model
from pam_casadi.errors import PamError
from pam_casadi.simulate import rk4_step_function

X_SCALE = np.array([1.0, 10.0, 1e5, 1e5])  # theta rad, omega rad/s, p1, p2 Pa
HOLD = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])


@dataclass
class OcpSettings:
    """Tuning of the relaxed OCP.

    Attributes
    ----------
    horizon_s : float
        Prediction horizon [s].
    dt : float
        Control interval [s] (the valves switch only at its boundaries).
    substeps : int
        RK4 steps per interval.
    q_theta : float
        Tracking weight [1/(deg^2 s)].
    q_theta_terminal, q_omega_terminal : float
        Terminal weights [1/deg^2], [1/(deg/s)^2].
    r_switch : float
        Weight on the change of the mode weights between intervals (switching).
    r_air : float
        Weight on the air drawn from the supply [1/normal litre].
    theta_bounds_deg : tuple
        Angle bounds [deg].
    p_bounds_kpa : tuple
        Gauge pressure bounds [kPa]; the upper one allows some compression above supply.
    solver : {"ipopt", "fatrop"}
    max_iter : int
    tol : float
    """

    horizon_s: float = 0.5
    dt: float = 0.02
    substeps: int = 2
    q_theta: float = 1.0
    q_theta_terminal: float = 1.0
    q_omega_terminal: float = 1e-3
    r_switch: float = 0.2
    r_air: float = 0.05
    theta_bounds_deg: tuple = (-60.0, 60.0)
    p_bounds_kpa: tuple = (-5.0, 700.0)
    solver: str = "ipopt"
    max_iter: int = 200
    tol: float = 1e-6
    options: dict = field(default_factory=dict)

    @property
    def n(self):
        return int(round(self.horizon_s / self.dt))

    def validate(self):
        if self.dt <= 0 or self.horizon_s < self.dt:
            raise PamError(f"horizon ({self.horizon_s} s) must hold at least one control "
                           f"interval of dt = {self.dt} s")
        if abs(self.n * self.dt - self.horizon_s) > 1e-9:
            raise PamError(f"horizon {self.horizon_s} s is not a multiple of dt {self.dt} s")
        if self.solver not in ("ipopt", "fatrop"):
            raise PamError(f"solver must be 'ipopt' or 'fatrop', got {self.solver!r}")
        if self.theta_bounds_deg[0] >= self.theta_bounds_deg[1]:
            raise PamError("theta bounds must be increasing")
        return self


@dataclass
class OcpSolution:
    x: np.ndarray          # states (4 x N+1), SI
    w: np.ndarray          # mode weights (6 x N)
    cost: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    raw: dict = field(default_factory=dict)

    @property
    def theta_deg(self):
        return np.degrees(self.x[0])


class RelaxedOCP:
    """Relaxed valve-schedule OCP for one parameter set (the controller's model).

    Parameters
    ----------
    params : ParameterSet
        The model the controller believes in.
    settings : OcpSettings
    """

    def __init__(self, params, settings=None):
        self.params = params
        self.s = (settings or OcpSettings()).validate()
        n, dt = self.s.n, self.s.dt
        model = build_model(smooth=True)
        pv = ca.DM(params.vector())
        step = rk4_step_function(self.s.substeps, smooth=True, relaxed=True)
        S = ca.DM(X_SCALE)
        x_init = ca.MX.sym("x_init", 4)         # scaled
        ref = ca.MX.sym("ref_deg", n + 1)
        w_prev = ca.MX.sym("w_prev", 6)
        xs = [ca.MX.sym(f"x{k}", 4) for k in range(n + 1)]
        ws = [ca.MX.sym(f"w{k}", 6) for k in range(n)]
        z, g, lbg, ubg = [], [], [], []
        J = 0
        deg = 180 / np.pi
        for k in range(n):
            z += [xs[k], ws[k]]
            x_next = step(xs[k] * S, ws[k], pv, dt) / S
            g += [xs[k + 1] - x_next, ws[k][0] + ws[k][1] + ws[k][2] - 1,
                  ws[k][3] + ws[k][4] + ws[k][5] - 1]
            lbg += [0] * 6
            ubg += [0] * 6
            J += dt * self.s.q_theta * (xs[k][0] * deg - ref[k]) ** 2
            dw = ws[k] - (w_prev if k == 0 else ws[k - 1])
            J += self.s.r_switch * ca.sumsqr(dw)
            J += self.s.r_air * 1e3 * dt * model.supply_flow(xs[k] * S, ws[k], pv)
        z.append(xs[n])
        J += self.s.q_theta_terminal * (xs[n][0] * deg - ref[n]) ** 2
        J += self.s.q_omega_terminal * (xs[n][1] * 10 * deg) ** 2
        self._z = ca.vertcat(*z)
        self._p = ca.vertcat(x_init, ref, w_prev)
        self._g = ca.vertcat(*g)
        self._lbg, self._ubg = np.array(lbg, float), np.array(ubg, float)
        # bounds: x0 fixed through the bounds (updated per solve), weights in [0, 1]
        th_lo, th_hi = np.radians(self.s.theta_bounds_deg)
        pa = params["p_atm_pa"]
        p_lo, p_hi = (pa + 1e3 * v for v in self.s.p_bounds_kpa)
        x_lo = np.array([th_lo, -np.inf, p_lo, p_lo]) / X_SCALE
        x_hi = np.array([th_hi, np.inf, p_hi, p_hi]) / X_SCALE
        lo, hi = [], []
        for k in range(n):
            lo += [x_lo, np.zeros(6)]
            hi += [x_hi, np.ones(6)]
        lo.append(x_lo)
        hi.append(x_hi)
        self._lbx, self._ubx = np.concatenate(lo), np.concatenate(hi)
        self._n_stage = 10
        self.nlp = {"x": self._z, "p": self._p, "f": J, "g": self._g}
        self._J = J
        self.solver = self._make_solver()
        self._cost_fn = ca.Function("cost", [self._z, self._p], [J])
        self._ng = self._g.shape[0]
        self._warm = None

    def _make_solver(self):
        s = self.s
        if s.solver == "ipopt":
            opts = {"expand": True, "print_time": False,
                    "ipopt": {"print_level": 0, "max_iter": s.max_iter, "tol": s.tol,
                              "sb": "yes", "warm_start_init_point": "yes",
                              "mu_init": 1e-3}}
        else:
            opts = {"expand": True, "print_time": False, "structure_detection": "auto",
                    "equality": [True] * self._g.shape[0],
                    "fatrop": {"print_level": 0, "max_iter": s.max_iter, "tol": s.tol}}
        opts.update(s.options)
        return ca.nlpsol("pam_ocp", s.solver, self.nlp, opts)

    def _split(self, z):
        n = self.s.n
        z = np.asarray(z, float).ravel()
        xs = np.array([z[10 * k:10 * k + 4] for k in range(n)] + [z[10 * n:10 * n + 4]]).T
        ws = np.array([z[10 * k + 4:10 * k + 10] for k in range(n)]).T
        return xs * X_SCALE[:, None], ws

    def pack(self, x, w):
        """Decision vector from states (4 x N+1, SI) and weights (6 x N)."""
        n = self.s.n
        parts = []
        for k in range(n):
            parts += [np.asarray(x)[:, k] / X_SCALE, np.asarray(w)[:, k]]
        parts.append(np.asarray(x)[:, n] / X_SCALE)
        return np.concatenate(parts)

    def reference(self, theta_ref_deg):
        ref = np.broadcast_to(np.asarray(theta_ref_deg, float), (self.s.n + 1,)).copy()
        if not np.all(np.isfinite(ref)):
            raise PamError("the reference contains NaN")
        return ref

    def initial_guess(self, x_init, w=None):
        """States from simulating the (default: holding) weights from ``x_init``."""
        n = self.s.n
        w = np.tile(HOLD[:, None], (1, n)) if w is None else np.asarray(w)
        x = self.simulate(x_init, w)
        return self.pack(x, w)

    def simulate(self, x_init, w):
        """States under weights ``w`` with the OCP's own discretisation (4 x N+1)."""
        step = rk4_step_function(self.s.substeps, smooth=True, relaxed=True)
        xs = [np.asarray(x_init, float)]
        pv = self.params.vector()
        for k in range(np.asarray(w).shape[1]):
            xs.append(np.array(step(xs[-1], np.asarray(w)[:, k], pv, self.s.dt)).ravel())
        return np.array(xs).T

    def cost(self, x_init, theta_ref_deg, w, w_prev=HOLD):
        """Cost of a given weight schedule (integer or relaxed), states by simulation.

        With the schedule fixed, the OCP has no freedom left, so this is the re-solve of the
        NLP with the integer schedule fixed.
        """
        x = self.simulate(x_init, w)
        p = np.r_[np.asarray(x_init) / X_SCALE, self.reference(theta_ref_deg), w_prev]
        return float(self._cost_fn(self.pack(x, w), p)), x

    def solve(self, x_init, theta_ref_deg, w_prev=HOLD, warm=None):
        """Solve the relaxed problem from state ``x_init`` (SI) towards the reference.

        Parameters
        ----------
        warm : dict or None
            ``{"x": decision vector, "lam_g": ..., "lam_x": ...}``, e.g. a shifted previous
            solution; default a simulation with both valves holding.
        """
        x_init = np.asarray(x_init, float)
        ref = self.reference(theta_ref_deg)
        p = np.r_[x_init / X_SCALE, ref, w_prev]
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[:4] = ubx[:4] = x_init / X_SCALE  # the initial state, fixed through its bounds
        args = {"p": p, "lbx": lbx, "ubx": ubx, "lbg": self._lbg, "ubg": self._ubg}
        if warm is None:
            args["x0"] = self.initial_guess(x_init)
        else:
            args["x0"] = warm["x"]
            for key in ("lam_g", "lam_x"):
                if key in warm and self.s.solver == "ipopt":
                    args[key + "0"] = warm[key]
        t0 = time.perf_counter()
        try:
            sol = self.solver(**args)
            stats = self.solver.stats()
        except RuntimeError as e:
            return OcpSolution(np.full((4, self.s.n + 1), np.nan), np.full((6, self.s.n), np.nan),
                               np.inf, "exception: " + str(e).splitlines()[-1][:120], False, 0,
                               time.perf_counter() - t0)
        elapsed = time.perf_counter() - t0
        x, w = self._split(sol["x"])
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(w))
        return OcpSolution(x, np.clip(w, 0, 1), float(sol["f"]),
                           str(stats.get("return_status", "?")), ok,
                           int(stats.get("iter_count", -1)), elapsed,
                           {"x": np.array(sol["x"]).ravel(), "lam_g": np.array(sol["lam_g"]).ravel(),
                            "lam_x": np.array(sol["lam_x"]).ravel()})

    def shift(self, solution):
        """Warm start for the next sample: drop the first interval, repeat the last one."""
        n, st = self.s.n, self._n_stage

        def shifted(v):
            return np.r_[v[st:], v[st * (n - 1) + 4:st * n], v[st * n:]]

        z, lg, lx = (solution.raw[k] for k in ("x", "lam_g", "lam_x"))
        return {"x": shifted(z), "lam_g": np.r_[lg[6:], lg[-6:]], "lam_x": shifted(lx)}
