"""Muscle volume V(k), the cubic of eq. (9), and its rate, eq. (10).

The paper gives no coefficients. They are derived here from the ideal braided-muscle
(McKibben) geometry, in which the braid threads keep their length ``b`` and wind ``n``
times around the muscle. With braid angle ``alpha`` (between thread and muscle axis),
length ``L = b cos(alpha)`` and diameter ``D = b sin(alpha) / (n pi)``, the volume of the
cylinder is

    V = pi D^2 L / 4 = L (b^2 - L^2) / (4 pi n^2),

which is *exactly* a cubic in ``k`` for ``L = l0 (1 - k)``:

    V(k) / V0 = [(beta - 1) + (3 - beta) k - 3 k^2 + k^3] / (beta - 1),
    beta = b^2 / l0^2 = 1 / cos^2(alpha0),   V0 = pi D0^2 l0 / 4.

``D0`` = 20 mm (MAS-20 inner diameter) and ``l0`` = 250 mm give ``V0`` = 0.0785 dm3, the
paper's rest volume "about 0.079 dm3". The rest braid angle ``alpha0`` is not published;
it follows from the datasheet through the same ideal geometry (Chou & Hannaford 1996):
the force at zero contraction is ``F(0, p) = p (pi D0^2 / 4) (3 cos^2 alpha0 - 1) /
sin^2 alpha0``, and the slope ``F(0, p) / p`` is fitted to the datasheet points at k = 0.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ._typing import Expr
from .errors import InputError

D0_M = 0.020  # [m] inner diameter of the MAS-20 (the "20" in its name)
#: The public re-implementation's cubic ``[a, b, c, d]`` [m3] for a 0.25 m muscle.
REFERENCE_COEFFICIENTS_M3: list[float] = [1.6e-4, -6.4e-4, 5.5e-4, 0.8e-4]


@dataclass
class VolumeGeometry:
    """Braided-cylinder geometry of one muscle and the cubic it implies.

    Attributes
    ----------
    l0_m : float
        Rest length [m].
    d0_m : float
        Rest inner diameter [m].
    alpha0_rad : float
        Rest braid angle [rad].
    """

    l0_m: float
    d0_m: float
    alpha0_rad: float

    @property
    def rest_volume_m3(self) -> float:
        """``V0 = pi D0^2 l0 / 4`` [m3]."""
        return float(np.pi * self.d0_m ** 2 * self.l0_m / 4.0)

    @property
    def coefficients(self) -> list[float]:
        """``[a, b, c, d]`` of eq. (9), ``V = a k^3 + b k^2 + c k + d`` [m3], k a fraction."""
        beta = float(1.0 / np.cos(self.alpha0_rad) ** 2)
        v0 = self.rest_volume_m3
        s = v0 / (beta - 1.0)
        return [s * 1.0, s * -3.0, s * (3.0 - beta), s * (beta - 1.0)]


def braid_angle_from_datasheet(k: ArrayLike, p_kpa: ArrayLike, force_n: ArrayLike,
                               d0_m: float = D0_M) -> float:
    """Rest braid angle [rad] from the datasheet force at zero contraction.

    Fits ``F = p * A_eff`` through the origin to the points with ``k = 0`` and ``p > 0``,
    then solves ``A_eff = (pi D0^2/4)(3 cos^2 a0 - 1)/sin^2 a0`` for ``a0``.
    """
    k, p, f = (np.asarray(v, float) for v in (k, p_kpa, force_n))
    sel = (np.abs(k) < 1e-12) & (p > 0)
    if sel.sum() < 1:
        raise InputError("datasheet has no points at zero contraction")
    p_pa = p[sel] * 1e3
    a_eff = float(p_pa @ f[sel] / (p_pa @ p_pa))  # [m2]
    g = a_eff / (np.pi * d0_m ** 2 / 4.0)
    cos2 = (1.0 + g) / (3.0 + g)
    return float(np.arccos(np.sqrt(cos2)))


def volume(k: Expr, coefficients: Sequence[Expr]) -> Expr:
    """Muscle volume, eq. (9): ``V = a k^3 + b k^2 + c k + d`` [m3].

    Parameters
    ----------
    k : float, array or casadi.SX
        Contraction [-].
    coefficients : sequence of 4
        ``[a, b, c, d]`` [m3].
    """
    a, b, c, d = coefficients
    return ((a * k + b) * k + c) * k + d


def volume_rate(k: Expr, k_dot: Expr, coefficients: Sequence[Expr]) -> Expr:
    """Rate of muscle volume, eq. (10): ``dV/dt = (3 a k^2 + 2 b k + c) dk/dt`` [m3/s]."""
    a, b, c, _ = coefficients
    return (3 * a * k ** 2 + 2 * b * k + c) * k_dot
