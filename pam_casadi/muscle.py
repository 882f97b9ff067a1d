"""One muscle: static spring, pressure-dependent damper, and pressure dynamics."""
from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from . import force as force_mod
from . import force_laws
from ._typing import Expr, ParamLookup
from .volume import volume, volume_rate

#: Width of the smooth pull-only floor on the total tension [N].
PULL_ONLY_WIDTH_N = 5.0


def pull_only(force: Expr, smooth: bool = False, width: float = PULL_ONLY_WIDTH_N) -> Expr:
    """A muscle only pulls: ``max(F, 0)`` (hard, for simulation) or the softplus
    ``s log(1 + exp(F / s))`` with ``s = width`` [N] (smooth, for optimisers; within
    ``s ln 2`` of the hard form at 0 and equal to it to machine precision beyond ~40 s)."""
    if not smooth:
        return ca.fmax(force, 0)
    z = force / width
    return width * (ca.fmax(z, 0) + ca.log1p(ca.exp(-ca.fabs(z))))


def _limited_law(k: Expr, p_kpa: Expr, l0_m: Expr, prm: ParamLookup, smooth: bool) -> Expr:
    """The selected force law, limited to ``[F_min, F_max]`` and scaled [N]."""
    raw = force_laws.raw_force(k, p_kpa, l0_m, prm)
    limit = force_mod.smooth_limit if smooth else force_mod.hard_limit
    scale = prm["force_scale"] + prm["force_scale_per_mpa"] * p_kpa / 1e3
    return scale * limit(raw, prm["F_min_n"], prm["F_max_n"])


#: Floor of the squared stretches in :func:`bladder_energy` (guards 1/(a b) far outside
#: the braid's range: b reaches it near k = -0.1, where the braid locks at full length).
_STRETCH_FLOOR = 0.05


def bladder_energy(k: Expr, alpha0: Expr) -> Expr:
    """Strain energy of the bladder per unit ``E`` [-], neo-Hookean thin tube whose
    stretches follow the braid (numeric or CasADi)::

        W = (lz^2 + lt^2 + 1/(lz lt)^2 - 3) / 2,   lz = 1 - k,
        lt^2 = (1 - (1 - k)^2 cos^2 a0) / sin^2 a0

    (axial stretch ``lz``, hoop stretch ``lt = D/D0`` from the inextensible braid of rest
    angle ``a0``, incompressible rubber: radial stretch ``1/(lz lt)``). ``W = 0`` and
    ``dW/dk = 0`` at the rest length ``k = 0``.
    """
    trig = ca if isinstance(alpha0, (ca.SX, ca.MX, ca.DM)) else np
    c2 = trig.cos(alpha0) ** 2
    a = (1 - k) ** 2
    b = (1 - a * c2) / (1 - c2)
    if trig is ca or isinstance(k, (ca.SX, ca.MX, ca.DM)):
        a, b = ca.fmax(a, _STRETCH_FLOOR), ca.fmax(b, _STRETCH_FLOOR)
    else:
        a, b = np.maximum(a, _STRETCH_FLOOR), np.maximum(b, _STRETCH_FLOOR)
    return 0.5 * (a + b + 1 / (a * b) - 3)


def bladder_force(k: Expr, prm: ParamLookup) -> Expr:
    """Passive elasticity: the rubber bladder's own pull [N], ``F_b = -E dW/dk``
    (:func:`bladder_energy`; ``E = bladder_stiffness_n = pi D0 t G`` [N], the bladder's
    wall section times its shear modulus, on the braid's rest angle ``braid_alpha0_rad``).

    The energy the bladder stores grows as the muscle contracts (the hoop stretch) and as
    it is pulled beyond its rest length (the axial stretch), so it pulls below ``k = 0``
    and pushes (opposes contraction) above it. Independent of pressure: it is what is
    left of the force at low pressure, and it changes fastest at small contraction, where
    the hoop stretch starts (``dW/dk`` rises from 0 to most of its plateau within the
    first few percent). 0 with ``E = 0`` (the default): the force law carries the bladder
    of the muscles it was fitted to.

    Closed form of the derivative, with ``a = lz^2``, ``b = lt^2`` (so ``da/dk = -2 lz``,
    ``db/dk = 2 lz cot^2 a0``)::

        dW/dk = (da + db - (b da + a db) / (a b)^2) / 2
    """
    c2 = ca.cos(prm["braid_alpha0_rad"]) ** 2
    lz = 1 - k
    a = ca.fmax(lz ** 2, _STRETCH_FLOOR)
    b = ca.fmax((1 - lz ** 2 * c2) / (1 - c2), _STRETCH_FLOOR)
    da = -2 * lz
    db = 2 * lz * c2 / (1 - c2)
    dw = 0.5 * (da + db - (b * da + a * db) / (a * b) ** 2)
    return -prm["bladder_stiffness_n"] * dw


def spring_force(k: Expr, p_abs: Expr, prm: ParamLookup, k_ref: Expr,
                 smooth: bool = False) -> Expr:
    """Spring force of one muscle before the pull-only floor [N].

    ``F_S = (s0 + s1 p_gauge/1000) lim(F(k, p_gauge)) + K_S (k_ref - k) + F_b(k)`` with
    ``F_b`` the bladder's passive elasticity (:func:`bladder_force`, 0 by default), ``F`` the
    static force law the parameter vector selects (eq. (3) or the braid law,
    :mod:`pam_casadi.force_laws`), ``lim`` the clip to ``[F_min, F_max]`` (hard, or smooth
    when ``smooth``), ``p_gauge`` in kPa, and ``s0 = force_scale`` (1),
    ``s1 = force_scale_per_mpa`` (0): a low-dimensional correction that identification
    can free.

    Parameters
    ----------
    k : casadi.SX
        Contraction [-].
    p_abs : casadi.SX
        Absolute muscle pressure [Pa].
    prm : dict
        Name -> SX of the parameter vector (:func:`pam_casadi.params.symbols`).
    k_ref : casadi.SX
        The muscle's initial contraction, where the K_S spring is relaxed [-].
    """
    p_kpa = (p_abs - prm["p_atm_pa"]) / 1e3
    return (_limited_law(k, p_kpa, prm["l0_m"], prm, smooth) + prm["K_S_N"] * (k_ref - k)
            + bladder_force(k, prm))


def static_force(k: Expr, p_abs: Expr, prm: ParamLookup, k_ref: Expr,
                 smooth: bool = False) -> Expr:
    """Static (zero-speed) tension of one muscle [N]: :func:`spring_force`, never negative
    (:func:`pull_only`)."""
    return pull_only(spring_force(k, p_abs, prm, k_ref, smooth), smooth)


def isometric_force(k: Expr, p_kpa: Expr, l0_m: Expr, prm: ParamLookup, smooth: bool = False,
                    branch: Expr = 0.0) -> Expr:
    """Static force of a muscle of rest length ``l0_m`` [m] held at contraction ``k`` with
    gauge pressure ``p_kpa`` [kPa] (an isometric test): the limited, scaled law, never
    negative, without the actuator's mounting spring ``K_S`` (with the bladder's own
    stiffness, :func:`bladder_force`: it belongs to the muscle).

    ``branch``: +1 on the loading (inflate) branch, -1 on the unloading (exhaust) branch,
    0 unknown. With the pressure-driven hysteresis (``hysteresis_pressure_driven = 1``) a
    plateau reached by a pressure change of several ``hysteresis_p_width_pa`` carries its
    settled hysteresis force ``z = branch H``: ``F = max(F_law + F_b - z, 0)``. (The
    contraction-driven hysteresis does not move at fixed contraction.)
    """
    z = branch * prm["hysteresis_n"] * prm["hysteresis_pressure_driven"]
    return pull_only(_limited_law(k, p_kpa, l0_m, prm, smooth) + bladder_force(k, prm) - z,
                     smooth)


#: Velocity scale of the smooth |dk/dt| in the quadratic damper [1/s].
DAMPER_SMOOTH_RATE = 1e-3


def damper_force(k_dot: Expr, p_abs: Expr, prm: ParamLookup) -> Expr:
    """Damper force [N], P absolute [Pa], dk/dt [1/s]::

        F_D = -P (1 + f [dk/dt < 0]) (R dk/dt + R_quad |dk/dt| dk/dt)

    With ``R_quad = R_quad_m2s2 = 0`` and ``f = R_exhaust_factor = 0`` (the defaults)
    this is the paper's eq. (5), ``F_D = -R P dk/dt``. ``R_quad``: the velocity-squared
    loss of a turbulent restriction (the air the braid displaces through the muscle's port
    and fittings); it makes the relative damping grow with the amplitude, which a linear
    damper cannot (its relative overshoot is the same at every amplitude). ``f``: the
    damping while the muscle extends differs from contracting (filling/exhausting
    asymmetry). ``|dk/dt|`` is smooth, ``sqrt(dk/dt^2 + 1e-6)``. It always opposes the
    contraction velocity (every factor is >= 0 within the bounds), so it only removes
    energy.
    """
    speed = ca.sqrt(k_dot ** 2 + DAMPER_SMOOTH_RATE ** 2)
    asym = 1 + prm["R_exhaust_factor"] * (k_dot < 0)
    return -p_abs * asym * (prm["R_m2s"] * k_dot + prm["R_quad_m2s2"] * speed * k_dot)


def tension(k: Expr, k_dot: Expr, p_abs: Expr, prm: ParamLookup, k_ref: Expr,
            smooth: bool = False, hysteresis_force: Expr = 0.0) -> Expr:
    """Total pulling force of one muscle [N]: spring plus damper, eq. (1), less the
    hysteresis force ``z`` [N] of the hysteresis variant, never negative (a slack muscle
    carries no load; :func:`pull_only`, hard or smooth)."""
    return pull_only(spring_force(k, p_abs, prm, k_ref, smooth)
                     + damper_force(k_dot, p_abs, prm) - hysteresis_force, smooth)


def pressure_rate(p_abs: Expr, k: Expr, k_dot: Expr, q_in: Expr, prm: ParamLookup) -> Expr:
    """Muscle pressure rate, eq. (8), polytropic form [Pa/s].

    ``dP/dt = n (P_a q_in - P dV/dt) / (V(k) + V_dead)``, with ``q_in`` the net normal
    volume flow into the muscle [m3/s] and ``P_a`` the reference (atmospheric) pressure.
    ``n = 1`` is the paper's isothermal eq. (8).
    """
    coeffs = [prm[n] for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")]
    v = volume(k, coeffs) + prm["dead_volume_m3"]
    v_dot = volume_rate(k, k_dot, coeffs)
    return prm["polytropic_n"] * (prm["p_atm_pa"] * q_in - p_abs * v_dot) / v


#: Heat capacity ratio of air [-] (the thermal variant).
GAMMA_AIR = 1.4


def thermal_rates(p_abs: Expr, temp_rel: Expr, k: Expr, k_dot: Expr,
                  flows: Sequence[tuple[Expr, Expr]], prm: ParamLookup) -> tuple[Expr, Expr]:
    """Pressure and temperature rates of a muscle whose air exchanges heat with its walls
    (the thermal variant; open-system energy balance, ideal gas ``P V = m R T``).

    ``Q = m c_v (T_w - T) / tau`` with ``T_w = T1_K`` (the wall and supply temperature)
    and ``tau = heat_time_s``; mass flows ``p_a q / (R T0)`` from the normal flows ``q``;
    air that enters brings its upstream temperature, air that leaves takes ``T``::

        dP/dt = gamma (p_a sum_j q_j T_j / T0 - P dV/dt) / V + P (T_w - T) / (T tau)
        dT/dt = T (dP/dt / P + dV/dt / V - p_a sum_j q_j T / (T0 P V))

    Nearly adiabatic while a valve flows fast (``gamma``), relaxing to ``T_w`` at constant
    volume after it closes; ``tau -> 0`` is the isothermal eq. (8).

    Parameters
    ----------
    p_abs : casadi.SX
        Absolute pressure [Pa].
    temp_rel : casadi.SX
        Air temperature relative to the wall's, ``T / T_w - 1`` [-] (0: at the wall's).
    k, k_dot : casadi.SX
        Contraction [-] and its rate [1/s].
    flows : list of (casadi.SX, casadi.SX)
        Signed normal volume flows into the muscle [m3/s] with the temperature [K] of the
        air they bring in when positive.
    prm : dict
        Name -> SX of the parameter vector.

    Returns
    -------
    (casadi.SX, casadi.SX)
        ``dP/dt`` [Pa/s] and ``d(T/T_w)/dt`` [1/s].
    """
    t_wall = prm["T1_K"]
    temp = t_wall * (1 + temp_rel)
    v = muscle_volume(k, prm)
    v_dot = volume_rate(k, k_dot, [prm[n] for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")])
    pa, t0 = prm["p_atm_pa"], prm["T0_K"]
    enthalpy = sum(q * ca.if_else(q >= 0, t_in, temp) for q, t_in in flows)
    net = sum(q for q, _ in flows)
    p_dot = (GAMMA_AIR * (pa * enthalpy / t0 - p_abs * v_dot) / v
             + p_abs * (t_wall - temp) / (temp * prm["heat_time_s"]))
    temp_dot = temp * (p_dot / p_abs + v_dot / v - pa * net * temp / (t0 * p_abs * v))
    return p_dot, temp_dot / t_wall


def closed_hold(p_abs: Expr, temp_rel: Expr, dt: Expr,
                prm: ParamLookup) -> tuple[Expr, Expr]:
    """Pressure and temperature of a muscle's air after ``dt`` [s] at rest with its valve
    closed and no leak: the exact solution of :func:`thermal_rates` (and of eq. (8)) with
    no flow and ``dV/dt = 0``::

        dT/dt = (T_w - T) / tau   ->   T(dt) - T_w = (T - T_w) exp(-dt / tau)
        dP/dt = P (T_w - T) / (T tau) = P dT/dt / T   ->   P / T constant

    (the isothermal eq. (8) keeps ``P``: ``temp_rel`` stays 0).

    Parameters
    ----------
    p_abs : casadi.SX or float
        Absolute pressure [Pa].
    temp_rel : casadi.SX or float
        ``T / T_w - 1`` [-].
    dt : casadi.SX or float
        Hold time [s] (>= 0).
    prm : dict
        Name -> value of the parameter vector (``heat_time_s``).

    Returns
    -------
    (casadi.SX, casadi.SX)
        ``P`` [Pa] and ``T / T_w - 1`` after the hold.
    """
    temp_after = temp_rel * ca.exp(-dt / prm["heat_time_s"])
    return p_abs * (1 + temp_after) / (1 + temp_rel), temp_after


def muscle_volume(k: Expr, prm: ParamLookup) -> Expr:
    """Air volume of one muscle including the dead volume [m3]."""
    coeffs = [prm[n] for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")]
    return volume(k, coeffs) + prm["dead_volume_m3"]
