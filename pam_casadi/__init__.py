"""pam-casadi: hybrid model of a one-DOF antagonistic pneumatic-muscle actuator in CasADi.

The physics lives here and only here: :mod:`.params` (the named parameter set),
:mod:`.force`, :mod:`.volume`, :mod:`.valve`, :mod:`.muscle`, :mod:`.actuator`
(``(x, u, p) -> dx/dt``), :mod:`.simulate` (CVODES, IDAS, RK4) and :mod:`.steady`.
"""
from .actuator import build_model, initial_state
from .errors import DataError, PamError, SolverError
from .params import ParameterSet, default_parameters, load_parameters
from .schedule import ValveSchedule
from .simulate import Simulator, Trace, simulate

__all__ = ["build_model", "initial_state", "DataError", "PamError", "SolverError",
           "ParameterSet", "default_parameters", "load_parameters", "ValveSchedule",
           "Simulator", "Trace", "simulate"]
__version__ = "0.1.0"
