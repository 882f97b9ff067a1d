"""Valve scheduling and MPC for on/off valves on the pam_casadi model.

The objects a notebook drives, in the style of do-mpc::

    from pam_casadi.model import ActuatorModel
    from pam_casadi.simulate import Simulator
    from mpc import Controller, EkfSettings, ExtendedKalmanFilter, OcpSettings, RoundingSettings

    model = ActuatorModel()
    sim = Simulator(model=model, dt_out=0.02)
    est = ExtendedKalmanFilter(model, EkfSettings(dt=0.02))   # or Estimator (no disturbances)
    ctrl = Controller(model, OcpSettings(), RoundingSettings())
    y, u = sim.reset(), None
    for k in range(100):
        x_hat = est.make_step(y, u)
        u = ctrl.make_step(x_hat, -10.0, disturbance=est.disturbance)
        y = sim.make_step(u)

:func:`run_closed_loop` is that loop with logging and :func:`loop_metrics`; :func:`plan`
an open-loop schedule (relaxed OCP, CIA rounding, optional bonmin reference).
``RoundingSettings.valve_timing("pulse")`` lets a valve open for part of an interval
(:mod:`mpc.pulse`); then pass ``ctrl.command`` (a :class:`ValveCommand`) to
``sim.make_step`` segment by segment (:func:`mpc.pulse.step_plant`) and to the estimator.
"""
from .controller import Controller, Reference
from .disturbance import DISTURBANCE_NAMES, DisturbanceModel
from .estimator import (
                        EkfSettings,
                        Estimator,
                        EstimatorSettings,
                        ExtendedKalmanFilter,
                        MheSettings,
                        MovingHorizonEstimator,
                        make_estimator,
)
from .loop import ClosedLoopResult, LoopSettings, SimulatedPlant, loop_metrics, run_closed_loop
from .minlp import solve_minlp
from .ocp import OcpDescription, OcpSettings, OcpSolution, RelaxedOCP
from .pulse import PulseRounding, ValveCommand
from .rounding import RoundingSettings, SumUpRounding, cia_milp, round_schedule, sum_up_rounding
from .rti import RtiOCP, solve_gauss_newton
from .schedule import plan, single_pulse

__all__ = ["ClosedLoopResult", "Controller", "DISTURBANCE_NAMES", "DisturbanceModel",
           "EkfSettings", "Estimator", "EstimatorSettings", "ExtendedKalmanFilter",
           "LoopSettings", "MheSettings", "MovingHorizonEstimator", "SimulatedPlant",
           "make_estimator",
           "OcpDescription", "OcpSettings", "OcpSolution", "PulseRounding", "Reference",
           "RelaxedOCP", "ValveCommand",
           "RoundingSettings", "RtiOCP", "SumUpRounding", "cia_milp", "loop_metrics", "plan",
           "round_schedule", "run_closed_loop", "single_pulse", "solve_gauss_newton",
           "solve_minlp", "sum_up_rounding"]
