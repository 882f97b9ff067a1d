"""pam-casadi: hybrid model of a one-DOF antagonistic pneumatic-muscle actuator in CasADi.

The physics lives here and only here: :mod:`.params` (the named parameter set),
:mod:`.force`, :mod:`.volume`, :mod:`.valve`, :mod:`.muscle`, :mod:`.actuator`
(``(x, u, p) -> dx/dt``), :mod:`.measurement` (the actuation and sensor edges),
:mod:`.experiment` / :mod:`.experiments` (what an experiment is, and the paper's, each
defined once), :mod:`.model` (:class:`ActuatorModel`, the object every other layer takes),
:mod:`.simulate` (CVODES, IDAS, RK4; stepwise ``make_step``), :mod:`.steady` and
:mod:`.export` (C code).
"""
from .actuator import build_model, initial_state
from .errors import DataError, PamError, SolverError
from .experiment import Experiment
from .measurement import Actuation, Sensors, ValveLine
from .model import ActuatorModel
from .params import ParameterSet, default_parameters, load_parameters
from .schedule import ValveSchedule
from .simulate import Simulator, Trace, simulate

__all__ = ["build_model", "initial_state", "DataError", "PamError", "SolverError",
           "Experiment", "Actuation", "Sensors", "ValveLine", "ActuatorModel",
           "ParameterSet", "default_parameters", "load_parameters", "ValveSchedule",
           "Simulator", "Trace", "simulate"]


def _installed_version() -> str:
    """The version of the installed distribution ``pam-casadi`` (its metadata), or
    ``"0+unknown"`` when the package runs from a source tree that was never installed."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("pam-casadi")
    except PackageNotFoundError:
        return "0+unknown"


#: the package version, from the installed distribution's metadata (``pyproject.toml``)
__version__ = _installed_version()
