"""Type aliases and the measurement-set protocol shared by the identification modules (the
array aliases are the model package's, :mod:`pam_casadi._typing`)."""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

from numpy.typing import NDArray

from pam_casadi._typing import FloatArray, IntArray

__all__ = ["FloatArray", "IntArray", "Columns", "Record", "Label", "ResidualFunction",
           "JacobianFunction", "Dataset"]

if TYPE_CHECKING:
    from .problem import FreeParameters

#: a table of named columns (a steady table, a force map, pressure series)
Columns = Mapping[str, NDArray[Any]]
#: a JSON-like record (what the results' ``to_json`` give)
Record = dict[str, Any]
#: a residual's label: the unit (row, experiment, series) first, then what it measures
Label = tuple[Any, ...]
#: ``(z, zn) -> r``: a set's weighted residuals of the scaled model parameters ``z`` and
#: its nuisance parameters ``zn``
ResidualFunction = Callable[[FloatArray, FloatArray], FloatArray]
#: ``(z, zn) -> (dr/dz, dr/dzn)``
JacobianFunction = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]


class Dataset(Protocol):
    """What :func:`.fit.fit` needs of a measurement set (steady rows, traces, series)."""

    name: str

    def residual_functions(self, problem: FreeParameters) -> tuple[
            ResidualFunction, JacobianFunction, Sequence[Label]]:
        """``(z, zn) -> r``, ``(z, zn) -> (dr/dz, dr/dzn)`` and the residuals' labels."""

    def nuisance_names(self) -> list[str]:
        """Names of the set's nuisance parameters (the columns of ``zn``)."""

    def same_structure(self, delay_a: float, delay_b: float) -> bool:
        """Whether graphs built at valve delay ``delay_a`` are exact at ``delay_b``."""
