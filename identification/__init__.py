"""Identification: least-squares refits of the pam_casadi parameter set from measurements.

:mod:`.datasets` (steady tables, traces, residual graphs), :mod:`.problem` (free
parameters, scaling, bounds), :mod:`.fit` (exact-derivative least squares, multi-start),
:mod:`.uncertainty` (covariance, identifiability), :mod:`.report` (held-out validation).
"""
from .datasets import SteadyData, TraceData
from .fit import FitResult, fit
from .problem import DEFAULT_FREE, FreeParameters, resolve_free

__all__ = ["SteadyData", "TraceData", "FitResult", "fit", "DEFAULT_FREE", "FreeParameters",
           "resolve_free"]
