"""Valve scheduling and MPC for on/off valves on the pam_casadi model.

The objects a notebook drives, in the style of do-mpc::

    from pam_casadi.model import ActuatorModel
    from pam_casadi.simulate import Simulator
    from mpc import Controller, Estimator, EstimatorSettings, OcpSettings, RoundingSettings

    model = ActuatorModel()
    sim = Simulator(model, dt_out=0.02)
    est = Estimator(model, EstimatorSettings(dt=0.02))
    ctrl = Controller(model, OcpSettings(), RoundingSettings())
    y, u = sim.reset(), None
    for k in range(100):
        u = ctrl.make_step(est.make_step(y, u), -10.0)
        y = sim.make_step(u)

:func:`run_closed_loop` is that loop with logging and :func:`loop_metrics`; :func:`plan`
an open-loop schedule (relaxed OCP, CIA rounding, optional bonmin reference).
"""
from .controller import Controller, Reference
from .estimator import Estimator, EstimatorSettings
from .loop import ClosedLoopResult, LoopSettings, loop_metrics, run_closed_loop
from .minlp import solve_minlp
from .ocp import OcpDescription, OcpSettings, OcpSolution, RelaxedOCP
from .rounding import RoundingSettings, SumUpRounding, cia_milp, round_schedule, sum_up_rounding
from .rti import RtiOCP, solve_gauss_newton
from .schedule import plan, single_pulse

__all__ = ["ClosedLoopResult", "Controller", "Estimator", "EstimatorSettings", "LoopSettings",
           "OcpDescription", "OcpSettings", "OcpSolution", "Reference", "RelaxedOCP",
           "RoundingSettings", "RtiOCP", "SumUpRounding", "cia_milp", "loop_metrics", "plan",
           "round_schedule", "run_closed_loop", "single_pulse", "solve_gauss_newton",
           "solve_minlp", "sum_up_rounding"]
