"""do-mpc on the relaxed valve problem, set up as its documentation recommends.

The peer side of ``benchmarks/bench_mpc.py``. Each variant is the problem of
:class:`mpc.ocp.RelaxedOCP` (same model, horizon, cost terms, bounds) written the way a
do-mpc user would write it:

- a **continuous** ``do_mpc.model.Model`` whose right-hand side is the one model's CasADi
  ODE (``ActuatorModel(smooth=True).functions.ode_relaxed``), states in SI with do-mpc's own
  ``scaling``; discretised by do-mpc's default **orthogonal collocation** (its defaults:
  degree 2, Radau, one finite element per interval), or
- a **discrete** model (do-mpc's multiple-shooting option) whose step is the OCP's own RK4
  interval map, again in SI with ``scaling``;
- each valve's "weights sum to one" handled by **elimination**: the inputs are
  ``[fill1, exhaust1, fill2, exhaust2]`` in [0, 1], ``hold = 1 - fill - exhaust``, and
  ``fill + exhaust <= 1`` is one nonlinear (here linear) inequality per valve;
- IPOPT with the tolerance and iteration limit of ours; do-mpc warm-starts every step from
  its previous solution (its default); a variant adds the IPOPT warm-start options ours
  uses (``warm_start_init_point``, ``mu_init``); a variant with CasADi's JIT where do-mpc
  passes ``nlpsol_opts`` through.

The switching term ``r |w_k - w_{k-1}|^2`` over all six weights is do-mpc's user-defined
input-change penalty (``set_rterm(rterm=...)`` with ``u_prev``, do-mpc >= 4.6.3), so the
cost is the OCP's term for term.
"""
import time

import casadi as ca
import numpy as np

from mpc.ocp import X_SCALE, OcpDescription
from pam_casadi.model import ActuatorModel
from pam_casadi.simulate import Simulator

#: weights w (6) from eliminated inputs u (4): [f1, 1 - f1 - e1, e1, f2, 1 - f2 - e2, e2]
_M = np.array([[1, 0, 0, 0], [-1, -1, 0, 0], [0, 1, 0, 0],
               [0, 0, 1, 0], [0, 0, -1, -1], [0, 0, 0, 1]], float)
_H = np.array([0, 1, 0, 0, 1, 0], float)

VARIANTS = {
    # name: (model type, extra nlpsol options, our IPOPT warm-start options)
    "continuous, collocation (default), elimination": ("continuous", {}, False),
    "continuous, collocation, elimination, IPOPT warm-start options": ("continuous", {}, True),
    "discrete RK4 (multiple shooting), elimination": ("discrete", {}, False),
    "discrete RK4, elimination, IPOPT warm-start options": ("discrete", {}, True),
    "continuous, collocation, elimination, CasADi JIT (-O1)": (
        "continuous", {"jit": True, "compiler": "shell",
                       "jit_options": {"flags": ["-O1"], "verbose": False}}, False),
}


def weights_of_inputs(u):
    """Six mode weights of the four eliminated inputs (symbolic or numeric)."""
    return ca.mtimes(ca.DM(_M), u) + ca.DM(_H)


def _model(params, problem, kind):
    """The do-mpc model: states in SI, the four eliminated inputs, the reference as a
    time-varying parameter; right-hand side the one model's ODE (continuous) or the
    description's RK4 interval map (discrete); stage and terminal cost of the description
    (do-mpc adds lterm once per interval at its start state, as the OCP's sum does)."""
    import do_mpc
    m = do_mpc.model.Model(kind)
    x = m.set_variable("_x", "x", (4, 1))
    u = m.set_variable("_u", "u", (4, 1))
    r = m.set_variable("_tvp", "ref")
    w = weights_of_inputs(u)
    if kind == "continuous":
        am = ActuatorModel(params, smooth=True)
        m.set_rhs("x", am.functions.ode_relaxed(x, w, ca.DM(params.vector())))
    else:
        m.set_rhs("x", problem.step(x, w))
    m.set_expression("stage", problem.stage_residual(x, r) ** 2 + problem.air(x, w))
    m.set_expression("term", ca.sumsqr(problem.terminal_residual(x, r)))
    m.setup()
    return m


def build(params, settings, kind="continuous", extra_opts=None, our_warm_start=False,
          reference=None):
    """A set-up ``do_mpc.controller.MPC`` for the relaxed problem (see the module text).

    The cost terms, the discrete step and the state bounds are those of
    :class:`mpc.OcpDescription` (the object our NLP and RTI are built from); the
    continuous model's right-hand side is the ODE that the description's RK4 step
    integrates.

    Parameters
    ----------
    params : ParameterSet
    settings : mpc.ocp.OcpSettings
    kind : {"continuous", "discrete"}
    reference : callable
        ``t -> theta_ref [deg]``, held over the horizon (as our controller does).

    Returns
    -------
    (do_mpc.controller.MPC, dict)
        The controller and the mutable state ``{"t": ...}`` its reference reads.
    """
    import do_mpc
    s = settings
    problem = OcpDescription(params, s)
    m = _model(params, problem, kind)
    ctrl = do_mpc.controller.MPC(m)
    ctrl.settings.n_horizon = s.n
    ctrl.settings.t_step = s.dt
    ctrl.settings.store_full_solution = False
    if kind == "continuous":
        ctrl.settings.state_discretization = "collocation"  # do-mpc's default, said aloud
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes",
            "ipopt.tol": s.tol, "ipopt.max_iter": s.max_iter}
    if our_warm_start:
        opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3})
    opts.update(extra_opts or {})
    ctrl.settings.nlpsol_opts = opts
    ctrl.set_objective(lterm=m.aux["stage"], mterm=m.aux["term"])
    # after setup() the model's symbols are m.x / m.u, as do-mpc's rterm example uses them
    ctrl.set_rterm(rterm=ca.sumsqr(problem.switch_residual(
        weights_of_inputs(m.u["u"]), weights_of_inputs(ctrl.u_prev["u"]))))
    ctrl.bounds["lower", "_x", "x"] = problem.x_lo
    ctrl.bounds["upper", "_x", "x"] = problem.x_hi
    ctrl.bounds["lower", "_u", "u"] = np.zeros(4)
    ctrl.bounds["upper", "_u", "u"] = np.ones(4)
    ctrl.scaling["_x", "x"] = X_SCALE
    ctrl.set_nl_cons("valve1_modes", m.u["u"][0] + m.u["u"][1], ub=1.0)
    ctrl.set_nl_cons("valve2_modes", m.u["u"][2] + m.u["u"][3], ub=1.0)
    state = {"t": 0.0}
    tvp = ctrl.get_tvp_template()

    def tvp_fun(_t_now):
        for k in range(s.n + 1):
            tvp["_tvp", k, "ref"] = float(reference(state["t"]))
        return tvp

    ctrl.set_tvp_fun(tvp_fun)
    ctrl.setup()
    return ctrl, state


def closed_loop(params, settings, reference, n_steps, kind="continuous", extra_opts=None,
                our_warm_start=False):
    """Run ``n_steps`` of do-mpc against the nominal plant; per-step solve times [ms].

    The first interval's weights are rounded to the largest mode per valve (the plant needs
    on/off codes); the measured state is passed exactly (the time of the optimiser is what
    is compared, not the estimator).
    """
    ctrl, state = build(params, settings, kind, extra_opts, our_warm_start, reference)
    plant = Simulator(model=ActuatorModel(params), dt_out=settings.dt)
    plant.reset()
    ctrl.x0 = plant.x
    ctrl.u0 = np.zeros(4)
    ctrl.set_initial_guess()
    times, thetas = [], []
    for k in range(n_steps):
        state["t"] = k * settings.dt
        t0 = time.perf_counter()
        u = np.array(ctrl.make_step(plant.x[:, None])).ravel()
        times.append(time.perf_counter() - t0)
        w = np.asarray(weights_of_inputs(ca.DM(u))).ravel()
        codes = tuple(int([1, 0, -1][int(np.argmax(w[3 * v:3 * v + 3]))]) for v in range(2))
        thetas.append(plant.make_step(codes)["theta_deg"])
    ms = 1e3 * np.array(times)
    return {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
            "max": float(np.max(ms)), "steps_run": n_steps,
            "final_theta_deg": float(thetas[-1]),
            "ipopt_status": str(ctrl.solver_stats.get("return_status", "?"))}


def run_variants(params, settings, reference, n_steps, variants=None, progress=None):
    """Every variant of :data:`VARIANTS` (or the names given), timed in one run."""
    out = {}
    for name in (variants or VARIANTS):
        kind, extra, warm = VARIANTS[name]
        if progress:
            progress(f"   do-mpc: {name} ...")
        try:
            out[name] = closed_loop(params, settings, reference, n_steps, kind, extra, warm)
        except Exception as e:  # a peer configuration that fails is reported, not fatal
            out[name] = {"error": f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"}
    return out
