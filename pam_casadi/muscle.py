"""One muscle: static spring, pressure-dependent damper, and pressure dynamics."""
import casadi as ca

from . import force as force_mod
from . import force_laws
from .volume import volume, volume_rate

#: Width of the smooth pull-only floor on the total tension [N].
PULL_ONLY_WIDTH_N = 5.0


def pull_only(force, smooth=False, width=PULL_ONLY_WIDTH_N):
    """A muscle only pulls: ``max(F, 0)`` (hard, for simulation) or the softplus
    ``s log(1 + exp(F / s))`` with ``s = width`` [N] (smooth, for optimisers; within
    ``s ln 2`` of the hard form at 0 and equal to it to machine precision beyond ~40 s)."""
    if not smooth:
        return ca.fmax(force, 0)
    z = force / width
    return width * (ca.fmax(z, 0) + ca.log1p(ca.exp(-ca.fabs(z))))


def _limited_law(k, p_kpa, l0_m, prm, smooth):
    raw = force_laws.raw_force(k, p_kpa, l0_m, prm)
    limit = force_mod.smooth_limit if smooth else force_mod.hard_limit
    scale = prm["force_scale"] + prm["force_scale_per_mpa"] * p_kpa / 1e3
    return scale * limit(raw, prm["F_min_n"], prm["F_max_n"])


def spring_force(k, p_abs, prm, k_ref, smooth=False):
    """Spring force of one muscle before the pull-only floor [N].

    ``F_S = (s0 + s1 p_gauge/1000) lim(F(k, p_gauge)) + K_S (k_ref - k)`` with ``F`` the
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
    return _limited_law(k, p_kpa, prm["l0_m"], prm, smooth) + prm["K_S_N"] * (k_ref - k)


def static_force(k, p_abs, prm, k_ref, smooth=False):
    """Static (zero-speed) tension of one muscle [N]: :func:`spring_force`, never negative
    (:func:`pull_only`)."""
    return pull_only(spring_force(k, p_abs, prm, k_ref, smooth), smooth)


def isometric_force(k, p_kpa, l0_m, prm, smooth=False):
    """Static force of a muscle of rest length ``l0_m`` [m] held at contraction ``k`` with
    gauge pressure ``p_kpa`` [kPa] (an isometric test): the limited, scaled law, never
    negative, without the actuator's mounting spring ``K_S``."""
    return pull_only(_limited_law(k, p_kpa, l0_m, prm, smooth), smooth)


#: Velocity scale of the smooth |dk/dt| in the quadratic damper [1/s].
DAMPER_SMOOTH_RATE = 1e-3


def damper_force(k_dot, p_abs, prm):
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


def tension(k, k_dot, p_abs, prm, k_ref, smooth=False, hysteresis_force=0.0):
    """Total pulling force of one muscle [N]: spring plus damper, eq. (1), less the
    hysteresis force ``z`` [N] of the hysteresis variant, never negative (a slack muscle
    carries no load; :func:`pull_only`, hard or smooth)."""
    return pull_only(spring_force(k, p_abs, prm, k_ref, smooth)
                     + damper_force(k_dot, p_abs, prm) - hysteresis_force, smooth)


def pressure_rate(p_abs, k, k_dot, q_in, prm):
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


def thermal_rates(p_abs, temp_rel, k, k_dot, flows, prm):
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


def muscle_volume(k, prm):
    """Air volume of one muscle including the dead volume [m3]."""
    coeffs = [prm[n] for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")]
    return volume(k, coeffs) + prm["dead_volume_m3"]
