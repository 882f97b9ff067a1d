"""Which parameters a fit frees, their scaling and bounds: z (scaled) <-> full vector p."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from pam_casadi.errors import PamError
from pam_casadi.force import COEFFICIENT_NAMES
from pam_casadi.params import NAMES, SPEC_BY_NAME, ParameterSet

from ._typing import FloatArray

#: The default free set: the issue's "R, k0, the force polynomial (low-dimensional
#: correction), and the effective quantities the data need".
DEFAULT_FREE = ["R_m2s", "k0", "force_scale", "force_scale_per_mpa", "C_m3_per_s_pa",
                "dead_volume_m3", "r_m", "k0_offset", "K_S_N"]
FORCE_CORRECTION = ["force_scale", "force_scale_per_mpa"]


def resolve_free(names: Sequence[str] | None = None, force_poly: str = "correction"
                 ) -> list[str]:
    """The free parameter names.

    Parameters
    ----------
    names : list of str, optional
        Explicit names (vector names, see ``pam params``); default :data:`DEFAULT_FREE`.
    force_poly : {"correction", "full", "scale", "none"}
        How the force surface is freed: the two-parameter correction ``force_scale`` +
        ``force_scale_per_mpa`` (default: well determined by a few experiments), all 21
        coefficients of eq. (3) (needs force measurements over the surface), only the scale
        ``force_scale`` (a measured law keeps its shape; the actuator's data determine at
        most its scale), or not at all.
    """
    free = list(DEFAULT_FREE if names is None else names)
    unknown = [n for n in free if n not in NAMES]
    if unknown:
        raise PamError(f"unknown parameter name(s) {unknown}; see `pam params` for the names")
    free = [n for n in free if n not in FORCE_CORRECTION + COEFFICIENT_NAMES]
    if force_poly == "correction":
        free += FORCE_CORRECTION
    elif force_poly == "full":
        free += COEFFICIENT_NAMES
    elif force_poly == "scale":
        free += ["force_scale"]
    elif force_poly != "none":
        raise PamError("force_poly must be 'correction', 'full', 'scale' or 'none'")
    return list(dict.fromkeys(free))


@dataclass
class FreeParameters:
    """Map scaled decision variables ``z`` onto the model's parameter vector.

    ``p = p_nominal`` with ``p[free_i] = scale_i * z_i``; ``z`` is of order one.
    """

    names: list[str]
    nominal: ParameterSet
    #: optional name -> typical magnitude, instead of the nominal value's
    scales: Mapping[str, float] | None = None
    #: positions of the free parameters in the full vector
    index: list[int] = field(init=False)
    #: each free parameter's scale (``p = scale * z``)
    scale: FloatArray = field(init=False)
    #: bounds of ``z``
    lower: FloatArray = field(init=False)
    upper: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.index = [NAMES.index(n) for n in self.names]
        sc = self.scales or {}
        self.scale = np.array([sc.get(n) or self.nominal.scale_of(n) for n in self.names])
        lo = np.array([SPEC_BY_NAME[n].bounds[0] for n in self.names])
        hi = np.array([SPEC_BY_NAME[n].bounds[1] for n in self.names])
        self.lower, self.upper = lo / self.scale, hi / self.scale

    def z_of(self, params: ParameterSet) -> FloatArray:
        """The scaled free values of ``params``."""
        return np.array([params[n] for n in self.names]) / self.scale

    def affine(self) -> tuple[FloatArray, FloatArray]:
        """``(fixed, sel)``: the full vector is ``fixed + sel @ z`` (numeric arrays).

        ``fixed`` is the nominal vector with the free entries zeroed, ``sel`` (parameters x
        free) holds each free parameter's scale; a graph built with both as inputs serves
        every free set of the same size (see :meth:`.datasets.TraceData.residual_functions`).
        """
        sel = np.zeros((len(NAMES), len(self.names)))
        keep = np.ones(len(NAMES))
        for j, i in enumerate(self.index):
            sel[i, j] = self.scale[j]
            keep[i] = 0.0
        return keep * self.nominal.vector(), sel

    def full_vector(self, z: Any) -> Any:
        """MX or numeric full parameter vector for scaled ``z``."""
        if isinstance(z, (ca.MX, ca.SX)):
            fixed, sel = self.affine()
            return ca.DM(fixed) + ca.DM(sel) @ z
        p = self.nominal.vector().copy()
        p[self.index] = np.asarray(z) * self.scale
        return p

    def params_of(self, z: Any) -> ParameterSet:
        """The nominal set with the free parameters at scaled ``z``."""
        return self.nominal.replace(**dict(zip(self.names, np.asarray(z) * self.scale)))
