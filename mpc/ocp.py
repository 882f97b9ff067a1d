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

written once, as residuals and an air term, in :class:`OcpDescription`; the NLP here and
the real-time iteration of :mod:`mpc.rti` are both built from it.

Offset-free: the dynamics take the estimated disturbances ``d`` (load torque, the valves'
flow scales, :mod:`mpc.disturbance`) as parameters, so the prediction is the disturbed
model's and the cost's minimum (theta at the reference, at rest) is the steady state that
cancels the disturbances: no separate target calculation is needed, since the cost holds
no input or state reference other than the angle's.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.actuator import build_model
from pam_casadi.errors import PamError
from pam_casadi.model import ActuatorModel
from pam_casadi.params import ParameterSet

from ._types import Disturbance, FloatArray, Warm
from .disturbance import DisturbanceModel

X_SCALE = np.array([1.0, 10.0, 1e5, 1e5])  # theta rad, omega rad/s, p1, p2 Pa
HOLD = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])


def params_of(model: ActuatorModel | ParameterSet) -> ParameterSet:
    """The parameter set of an :class:`~pam_casadi.model.ActuatorModel` (or the set itself)."""
    if isinstance(model, ActuatorModel):
        return model.params
    if not isinstance(model, ParameterSet):
        raise PamError(f"expected an ActuatorModel or a ParameterSet, got {type(model).__name__}")
    return model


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
        NLP solver of :class:`RelaxedOCP`.
    max_iter : int
        Iteration limit of the NLP solver.
    tol : float
        Convergence tolerance of the NLP solver.
    options : dict
        Further ``nlpsol`` options (override the defaults).
    """

    horizon_s: float = 0.5
    dt: float = 0.02
    substeps: int = 2
    q_theta: float = 1.0
    q_theta_terminal: float = 1.0
    q_omega_terminal: float = 1e-3
    r_switch: float = 0.2
    r_air: float = 0.05
    theta_bounds_deg: tuple[float, float] = (-60.0, 60.0)
    p_bounds_kpa: tuple[float, float] = (-5.0, 700.0)
    solver: str = "ipopt"
    max_iter: int = 200
    tol: float = 1e-6
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(round(self.horizon_s / self.dt))

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> OcpSettings:
        if self.dt <= 0 or self.horizon_s < self.dt:
            raise PamError(f"horizon ({self.horizon_s} s) must hold at least one control "
                           f"interval of dt = {self.dt} s")
        if abs(self.n * self.dt - self.horizon_s) > 1e-9:
            raise PamError(f"horizon {self.horizon_s} s is not a multiple of dt {self.dt} s")
        if self.solver not in ("ipopt", "fatrop"):
            raise PamError(f"solver must be 'ipopt' or 'fatrop', got {self.solver!r}")
        if self.theta_bounds_deg[0] >= self.theta_bounds_deg[1]:
            raise PamError("theta bounds must be increasing")
        if self.p_bounds_kpa[0] >= self.p_bounds_kpa[1]:
            raise PamError("pressure bounds must be increasing")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise PamError(f"substeps must be a whole number >= 1, got {self.substeps}")
        for name in ("q_theta", "q_theta_terminal", "q_omega_terminal", "r_switch", "r_air"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise PamError(f"OCP weight {name} must be a finite number >= 0, got {v}")
        if self.max_iter < 1 or not self.tol > 0:
            raise PamError(f"max_iter must be >= 1 and tol > 0 (got {self.max_iter}, {self.tol})")
        return self


@dataclass
class OcpSolution:
    """One solve of the relaxed OCP (NLP or real-time iteration).

    Attributes
    ----------
    x : numpy.ndarray
        Predicted states (4 x N+1) [rad, rad/s, Pa, Pa].
    w : numpy.ndarray
        Mode weights (6 x N), ``[fill, hold, exhaust]`` per valve.
    cost : float
        The cost ``J`` of :class:`OcpDescription` (inf on failure).
    status : str
        Solver status (or the reason of a failure).
    success : bool
    iterations : int
    solve_time_s : float
    raw : dict
        Solver data for the warm start (:meth:`RelaxedOCP.shift`, :meth:`RtiOCP.shift`).
    """

    x: FloatArray          # states (4 x N+1), SI
    w: FloatArray          # mode weights (6 x N)
    cost: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def theta_deg(self) -> FloatArray:
        return np.degrees(self.x[0])


class OcpDescription:
    r"""The relaxed OCP written once: dynamics, cost terms as residuals, bounds, reference.

    Both :class:`RelaxedOCP` (the NLP, IPOPT / FATROP) and :class:`mpc.rti.RtiOCP`
    (a condensed Gauss-Newton QP) are built from this object, states in SI. With
    ``x_k`` the state, ``w_k`` the six mode weights of interval ``k`` and ``ref`` the
    reference [deg], the cost is

    .. math::

        J = \sum_{k=0}^{N-1} \big( r_{s}(x_k, ref_k)^2 + \lVert r_{w}(w_k, w_{k-1})\rVert^2
            + a(x_k, w_k) \big) + \lVert r_T(x_N, ref_N) \rVert^2

    with the least-squares residuals

    * tracking ``r_s = sqrt(dt q_theta) (theta_k [deg] - ref_k)``,
    * terminal ``r_T = [sqrt(q_T) (theta_N [deg] - ref_N), sqrt(q_w) omega_N [deg/s]]``,
    * switching ``r_w = sqrt(r_switch) (w_k - w_{k-1})`` (``w_{-1}`` the weights applied
      before the horizon),

    and the air term ``a = r_air 1e3 dt q(x_k, w_k)`` (``q`` the supply flow [m3/s normal]
    of :func:`pam_casadi.actuator.build_model`, linear in ``w``; 1e3 dt q in normal litres).
    Dynamics: ``x_{k+1} = F(x_k, w_k, d)``, RK4 with ``substeps`` steps of the relaxed smooth
    model with the disturbances ``d`` (:class:`mpc.disturbance.DisturbanceModel`, a parameter
    of each solve; default the model's own values). Bounds: theta within
    ``theta_bounds_deg``, both pressures within ``p_atm + 1e3 p_bounds_kpa``, weights in
    [0, 1] summing to one per valve.

    Parameters
    ----------
    params : ParameterSet
        The controller's model.
    settings : OcpSettings
    """

    params: ParameterSet
    s: OcpSettings
    disturbances: DisturbanceModel
    step_d: ca.Function
    step: ca.Function
    stage_residual: ca.Function
    terminal_residual: ca.Function
    switch_residual: ca.Function
    air_d: ca.Function
    air: ca.Function
    x_lo: FloatArray
    x_hi: FloatArray

    def __init__(self, params: ParameterSet, settings: OcpSettings | None = None) -> None:
        self.params = params
        self.s = (settings or OcpSettings()).validate()
        s = self.s
        model = build_model(smooth=True)
        #: the disturbance model (:mod:`mpc.disturbance`): its ``advance`` is the dynamics
        self.disturbances = dm = DisturbanceModel(params, s.substeps)
        x, w, w_before = ca.SX.sym("x", 4), ca.SX.sym("w", 6), ca.SX.sym("w_before", 6)
        d = ca.SX.sym("d", dm.n_d)
        ref = ca.SX.sym("ref_deg")
        deg = 180.0 / np.pi
        #: one interval of the dynamics with disturbances, ``(x [SI], w, d) -> x_next``
        self.step_d = ca.Function("ocp_step_d", [x, w, d], [dm.advance(x, w, d, s.dt)],
                                  ["x", "w", "d"], ["x_next"])
        #: one interval of the nominal dynamics (``d`` the model's own), ``(x, w) -> x_next``
        self.step = ca.Function("ocp_step", [x, w], [self.step_d(x, w, dm.nominal)],
                                ["x", "w"], ["x_next"])
        #: tracking residual of a stage, ``(x, ref) -> r_s``
        self.stage_residual = ca.Function(
            "ocp_stage_residual", [x, ref], [np.sqrt(s.dt * s.q_theta) * (x[0] * deg - ref)])
        #: terminal residuals, ``(x_N, ref_N) -> r_T`` (2)
        self.terminal_residual = ca.Function(
            "ocp_terminal_residual", [x, ref],
            [ca.vertcat(np.sqrt(s.q_theta_terminal) * (x[0] * deg - ref),
                        np.sqrt(s.q_omega_terminal) * x[1] * deg)])
        #: switching residuals, ``(w_k, w_{k-1}) -> r_w`` (6)
        self.switch_residual = ca.Function("ocp_switch_residual", [w, w_before],
                                           [np.sqrt(s.r_switch) * (w - w_before)])
        #: air term of a stage, ``(x, w, d) -> a`` (linear in ``w``)
        self.air_d = ca.Function("ocp_air_d", [x, w, d], [
            s.r_air * 1e3 * s.dt * model.supply_flow(x, w, dm.parameters(d))])
        #: air term of a stage with the nominal ``d``, ``(x, w) -> a``
        self.air = ca.Function("ocp_air", [x, w], [self.air_d(x, w, dm.nominal)])
        th_lo, th_hi = np.radians(s.theta_bounds_deg)
        p_lo, p_hi = (params["p_atm_pa"] + 1e3 * v for v in s.p_bounds_kpa)
        #: state bounds [SI] (theta, omega, p1, p2)
        self.x_lo = np.array([th_lo, -np.inf, p_lo, p_lo])
        self.x_hi = np.array([th_hi, np.inf, p_hi, p_hi])

    def objective(self, xs: Sequence[Any], ws: Sequence[Any], ref: Any, w_prev: Any,
                  d: Any = None) -> Any:
        """The cost ``J`` (see the class) of states ``xs`` (N+1 of them, SI) and weights
        ``ws`` (N) under disturbances ``d`` (default nominal); symbolic or numeric."""
        n = len(ws)
        d = self.disturbances.nominal if d is None else d
        j = 0
        for k in range(n):
            j += ca.sumsqr(self.stage_residual(xs[k], ref[k]))
            j += ca.sumsqr(self.switch_residual(ws[k], w_prev if k == 0 else ws[k - 1]))
            j += self.air_d(xs[k], ws[k], d)
        return j + ca.sumsqr(self.terminal_residual(xs[n], ref[n]))

    def reference(self, theta_ref_deg: float | ArrayLike) -> FloatArray:
        """The reference over the horizon's N+1 points [deg]; a scalar is held."""
        ref = np.broadcast_to(np.asarray(theta_ref_deg, float), (self.s.n + 1,)).copy()
        if not np.all(np.isfinite(ref)):
            raise PamError("the reference contains NaN")
        return ref

    def simulate(self, x_init: ArrayLike, w: ArrayLike, d: Disturbance = None) -> FloatArray:
        """States under weights ``w`` (6 x K) with the OCP's own discretisation (4 x K+1),
        disturbances ``d`` (default nominal)."""
        xs = [np.asarray(x_init, float)]
        dv = self.disturbances.of(d)
        for k in range(np.asarray(w).shape[1]):
            xs.append(np.array(self.step_d(xs[-1], np.asarray(w)[:, k], dv)).ravel())
        return np.array(xs).T


class RelaxedOCP:
    """Relaxed valve-schedule OCP for one parameter set (the controller's model): the NLP
    of :class:`OcpDescription` by direct multiple shooting, states scaled by ``X_SCALE``.

    Parameters
    ----------
    params : ParameterSet or ActuatorModel
        The model the controller believes in.
    settings : OcpSettings
    """

    problem: OcpDescription
    params: ParameterSet
    s: OcpSettings
    _z: ca.MX
    _p: ca.MX
    _g: ca.MX
    _lbg: FloatArray
    _ubg: FloatArray
    _lbx: FloatArray
    _ubx: FloatArray
    _n_stage: int
    nlp: dict[str, ca.MX]
    solver: ca.Function
    _cost_fn: ca.Function

    def __init__(self, params: ActuatorModel | ParameterSet,
                 settings: OcpSettings | None = None) -> None:
        self.problem = OcpDescription(params_of(params), settings)
        self.params, self.s = self.problem.params, self.problem.s
        n = self.s.n
        S = ca.DM(X_SCALE)
        x_init = ca.MX.sym("x_init", 4)         # scaled
        ref = ca.MX.sym("ref_deg", n + 1)
        w_prev = ca.MX.sym("w_prev", 6)
        d = ca.MX.sym("d", self.problem.disturbances.n_d)
        xs = [ca.MX.sym(f"x{k}", 4) for k in range(n + 1)]
        ws = [ca.MX.sym(f"w{k}", 6) for k in range(n)]
        z, g = [], []
        for k in range(n):
            z += [xs[k], ws[k]]
            g += [xs[k + 1] - self.problem.step_d(xs[k] * S, ws[k], d) / S,
                  ws[k][0] + ws[k][1] + ws[k][2] - 1, ws[k][3] + ws[k][4] + ws[k][5] - 1]
        z.append(xs[n])
        J = self.problem.objective([xk * S for xk in xs], ws, ref, w_prev, d)
        self._z = ca.vertcat(*z)
        self._p = ca.vertcat(x_init, ref, w_prev, d)
        self._g = ca.vertcat(*g)
        self._lbg = self._ubg = np.zeros(self._g.shape[0])
        # bounds: x0 fixed through the bounds (updated per solve), weights in [0, 1]
        x_lo, x_hi = self.problem.x_lo / X_SCALE, self.problem.x_hi / X_SCALE
        self._lbx = np.r_[np.tile(np.r_[x_lo, np.zeros(6)], n), x_lo]
        self._ubx = np.r_[np.tile(np.r_[x_hi, np.ones(6)], n), x_hi]
        self._n_stage = 10
        self.nlp = {"x": self._z, "p": self._p, "f": J, "g": self._g}
        self.solver = self._make_solver()
        self._cost_fn = ca.Function("cost", [self._z, self._p], [J])

    def _make_solver(self) -> ca.Function:
        s = self.s
        opts: dict[str, Any]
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

    def _split(self, z: ArrayLike) -> tuple[FloatArray, FloatArray]:
        n = self.s.n
        z = np.asarray(z, float).ravel()
        xs = np.array([z[10 * k:10 * k + 4] for k in range(n)] + [z[10 * n:10 * n + 4]]).T
        ws = np.array([z[10 * k + 4:10 * k + 10] for k in range(n)]).T
        return xs * X_SCALE[:, None], ws

    def pack(self, x: ArrayLike, w: ArrayLike) -> FloatArray:
        """Decision vector from states (4 x N+1, SI) and weights (6 x N)."""
        n = self.s.n
        parts = []
        for k in range(n):
            parts += [np.asarray(x)[:, k] / X_SCALE, np.asarray(w)[:, k]]
        parts.append(np.asarray(x)[:, n] / X_SCALE)
        return np.concatenate(parts)

    def reference(self, theta_ref_deg: float | ArrayLike) -> FloatArray:
        """See :meth:`OcpDescription.reference`."""
        return self.problem.reference(theta_ref_deg)

    def initial_guess(self, x_init: ArrayLike, w: ArrayLike | None = None,
                      disturbance: Disturbance = None) -> FloatArray:
        """States from simulating the (default: holding) weights from ``x_init``."""
        n = self.s.n
        w = np.tile(HOLD[:, None], (1, n)) if w is None else np.asarray(w)
        x = self.simulate(x_init, w, disturbance)
        return self.pack(x, w)

    def simulate(self, x_init: ArrayLike, w: ArrayLike,
                 disturbance: Disturbance = None) -> FloatArray:
        """See :meth:`OcpDescription.simulate`."""
        return self.problem.simulate(x_init, w, disturbance)

    def cost(self, x_init: ArrayLike, theta_ref_deg: float | ArrayLike, w: ArrayLike,
             w_prev: ArrayLike = HOLD, disturbance: Disturbance = None) -> tuple[float, FloatArray]:
        """Cost of a given weight schedule (integer or relaxed), states by simulation.

        With the schedule fixed, the OCP has no freedom left, so this is the re-solve of the
        NLP with the integer schedule fixed.
        """
        x = self.simulate(x_init, w, disturbance)
        p = np.r_[np.asarray(x_init) / X_SCALE, self.reference(theta_ref_deg), w_prev,
                  self.problem.disturbances.of(disturbance)]
        return float(self._cost_fn(self.pack(x, w), p)), x

    def solve(self, x_init: ArrayLike, theta_ref_deg: float | ArrayLike, w_prev: ArrayLike = HOLD,
              warm: Warm | None = None, disturbance: Disturbance = None) -> OcpSolution:
        """Solve the relaxed problem from state ``x_init`` (SI) towards the reference.

        Parameters
        ----------
        warm : dict or None
            ``{"x": decision vector, "lam_g": ..., "lam_x": ...}``, e.g. a shifted previous
            solution; default a simulation with both valves holding.
        disturbance : dict or array_like, optional
            The disturbances ``d`` of :mod:`mpc.disturbance` (default the model's own).
        """
        x_init = np.asarray(x_init, float)
        ref = self.reference(theta_ref_deg)
        dv = self.problem.disturbances.of(disturbance)
        p = np.r_[x_init / X_SCALE, ref, w_prev, dv]
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[:4] = ubx[:4] = x_init / X_SCALE  # the initial state, fixed through its bounds
        args = {"p": p, "lbx": lbx, "ubx": ubx, "lbg": self._lbg, "ubg": self._ubg}
        if warm is None:
            args["x0"] = self.initial_guess(x_init, None, dv)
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
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        return OcpSolution(x, np.clip(w, 0, 1), float(sol["f"]),
                           str(stats.get("return_status", "?")), ok,
                           int(stats.get("iter_count", -1)), elapsed,
                           {"x": np.array(sol["x"]).ravel(),
                            "lam_g": np.array(sol["lam_g"]).ravel(),
                            "lam_x": np.array(sol["lam_x"]).ravel()})

    def shift(self, solution: OcpSolution) -> Warm:
        """Warm start for the next sample: drop the first interval, repeat the last one."""
        n, st = self.s.n, self._n_stage

        def shifted(v: FloatArray) -> FloatArray:
            return np.r_[v[st:], v[st * (n - 1) + 4:st * n], v[st * n:]]

        z, lg, lx = (solution.raw[k] for k in ("x", "lam_g", "lam_x"))
        return {"x": shifted(z), "lam_g": np.r_[lg[6:], lg[-6:]], "lam_x": shifted(lx)}
