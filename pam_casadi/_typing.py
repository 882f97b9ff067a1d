"""Type aliases of the model package's annotations.

The physics functions take numbers, numpy arrays or CasADi expressions alike
(:data:`Expr`) and a parameter lookup by name (:class:`ParamLookup`): a
:class:`~pam_casadi.params.ParameterSet`, the dict of parameter symbols of
:func:`pam_casadi.params.symbols`, or :func:`pam_casadi.measurement.named` of a vector.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, TypeAlias, Union

import numpy as np
from numpy.typing import NDArray

#: a float64 numpy array
FloatArray: TypeAlias = NDArray[np.float64]
#: an integer numpy array (valve codes, row indices)
IntArray: TypeAlias = NDArray[np.int_]
#: a numeric vector a CasADi function takes: a numpy array or a sequence of numbers
Numbers: TypeAlias = Union[NDArray[Any], Sequence[float]]
#: what the physics functions take and return: a number, a numpy array or a CasADi
#: expression (``casadi.SX``, ``casadi.MX`` or a numeric ``casadi.DM``). CasADi's stubs
#: keep SX and MX apart (no operator takes one of each) and the same function is called
#: with either, so no union of them type-checks the arithmetic: the alias is ``Any`` to
#: the checker, and its name says what a value is.
Expr: TypeAlias = Any


class ParamLookup(Protocol):
    """Parameter values (numbers or CasADi symbols) by vector name."""

    def __getitem__(self, name: str, /) -> Any: ...
