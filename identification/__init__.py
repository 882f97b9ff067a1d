"""Identification: least-squares refits of the pam_casadi parameter set from measurements.

:func:`identify` (model, experiments -> :class:`Identification`) is the entry point;
underneath, :mod:`.datasets` (steady tables, traces, residual graphs), :mod:`.problem`
(free parameters, scaling, bounds), :mod:`.fit` (exact-derivative least squares,
multi-start, :class:`FitSettings`), :mod:`.uncertainty` (covariance, identifiability),
:mod:`.report` (held-out validation).
"""
from ._identify import Identification, IdentifySettings, identify
from .datasets import SteadyData, TraceData
from .fit import FitResult, FitSettings, fit
from .problem import DEFAULT_FREE, FreeParameters, resolve_free

__all__ = ["identify", "Identification", "IdentifySettings", "SteadyData", "TraceData",
           "FitResult", "FitSettings", "fit", "DEFAULT_FREE", "FreeParameters", "resolve_free"]
