"""Static force laws F(k, p) of one muscle, selected in the parameter vector.

Two laws share one expression, ``F = (1 - w) F_poly + w F_braid`` with the selector
``w = force_law_braid`` (0 or 1; the JSON key ``force_law`` is ``"polynomial"`` or
``"braid"``), so every function built from the parameter vector uses the law the file says
and a fit can free either law's parameters by name.

- ``polynomial``: the paper's eq. (3), 21 coefficients (:mod:`pam_casadi.force`).
- ``braid``: ideal-braid geometry (Chou & Hannaford 1996) with Tondu & Lopez's contraction
  gain, a threshold pressure, a pressure-dependent correction, an end-cap loss and a
  passive elastic term, six parameters::

      F = A0 (p - p_th) [3 cos^2(a0) (1 - mu k)^2 - 1] / sin^2(a0)
            (1 - l_end / L0) (1 + g p[MPa]) - K_el k

  ``A0 = pi D0^2 / 4`` with D0 = 20 mm (the MAS-20's diameter), ``p`` gauge, ``L0`` the
  muscle's rest length. ``a0`` is the rest braid angle, ``mu >= 1`` makes the muscle reach
  zero force before the ideal braid's 54.7 deg, ``p_th`` is the pressure the rubber needs
  before the braid carries load, ``l_end`` the length near the end caps that does not
  work (short muscles lose force), ``K_el`` the rubber's resistance to contraction.

Both laws give the raw force; :mod:`pam_casadi.muscle` limits it and keeps the total
tension non-negative (a muscle only pulls).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import force as force_mod
from ._typing import Expr, ParamLookup
from .volume import D0_M

LAWS = ("polynomial", "braid")
#: Vector names of the braid law's parameters (SI), in :func:`braid_force` order.
BRAID_NAMES = ["braid_alpha0_rad", "braid_mu", "braid_K_el_N", "braid_p_th_pa",
               "braid_l_end_m", "braid_g_per_mpa"]
SELECTOR = "force_law_braid"


def braid_force(k: Expr, p_gauge_pa: Expr, l0_m: Expr, alpha0: Expr, mu: Expr, k_el: Expr,
                p_th: Expr, l_end: Expr, g: Expr, d0_m: float = D0_M) -> Expr:
    """The braid law's raw force [N] (numeric or CasADi), see the module docstring.

    Parameters
    ----------
    k : float, array or casadi.SX
        Contraction [-].
    p_gauge_pa : float, array or casadi.SX
        Gauge pressure [Pa].
    l0_m : float or casadi.SX
        Rest length of the muscle [m].
    alpha0, mu, k_el, p_th, l_end, g :
        Rest braid angle [rad], contraction gain [-], passive stiffness [N], threshold
        pressure [Pa], end-cap length [m], pressure correction [1/MPa].
    """
    area = np.pi * d0_m ** 2 / 4.0
    trig = ca if isinstance(alpha0, (ca.SX, ca.MX, ca.DM)) else np
    cos_a, sin_a = trig.cos(alpha0), trig.sin(alpha0)
    shape = (3.0 * cos_a ** 2 * (1.0 - mu * k) ** 2 - 1.0) / sin_a ** 2
    return area * (p_gauge_pa - p_th) * shape * (1.0 - l_end / l0_m) \
        * (1.0 + g * p_gauge_pa / 1e6) - k_el * k


def raw_force(k: Expr, p_kpa: Expr, l0_m: Expr, prm: ParamLookup) -> Expr:
    """Raw static force [N] of the law the parameter vector selects (not yet limited).

    Parameters
    ----------
    k : casadi.SX or float
        Contraction [-].
    p_kpa : casadi.SX or float
        Gauge pressure [kPa].
    l0_m : casadi.SX or float
        The muscle's rest length [m] (only the braid law uses it).
    prm : dict
        Name -> value or SX of the parameter vector.
    """
    poly = force_mod.polynomial(k, p_kpa, [prm[n] for n in force_mod.COEFFICIENT_NAMES])
    braid = braid_force(k, p_kpa * 1e3, l0_m, *[prm[n] for n in BRAID_NAMES])
    w = prm[SELECTOR]
    return (1 - w) * poly + w * braid


def law_name(params: ParamLookup) -> str:
    """``"polynomial"`` or ``"braid"`` for a :class:`~pam_casadi.params.ParameterSet`."""
    return LAWS[int(round(params[SELECTOR]))]
