"""One muscle: static spring, pressure-dependent damper, and pressure dynamics."""

from . import force as force_mod
from .volume import volume, volume_rate


def static_force(k, p_abs, prm, k_ref, smooth=False):
    """Spring force of one muscle [N]: eq. (3), limited, plus the linear spring K_S.

    ``F_S = (s0 + s1 p_gauge/1000) lim(F(k, p_gauge)) + K_S (k_ref - k)`` with ``lim`` the
    clip to ``[F_min, F_max]`` (hard, or smooth when ``smooth``), ``p_gauge`` in kPa, and
    ``s0 = force_scale`` (1), ``s1 = force_scale_per_mpa`` (0): a low-dimensional correction
    of the datasheet surface that identification can free.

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
    coeffs = [prm[n] for n in force_mod.COEFFICIENT_NAMES]
    raw = force_mod.polynomial(k, p_kpa, coeffs)
    limit = force_mod.smooth_limit if smooth else force_mod.hard_limit
    scale = prm["force_scale"] + prm["force_scale_per_mpa"] * p_kpa / 1e3
    return scale * limit(raw, prm["F_min_n"], prm["F_max_n"]) + prm["K_S_N"] * (k_ref - k)


def damper_force(k_dot, p_abs, prm):
    """Damper force, eq. (5): ``F_D = -R P dk/dt`` [N], P absolute [Pa], dk/dt [1/s].

    It acts against the contraction velocity, so it only removes energy.
    """
    return -prm["R_m2s"] * p_abs * k_dot


def tension(k, k_dot, p_abs, prm, k_ref, smooth=False):
    """Total pulling force of one muscle [N]: spring plus damper, eq. (1)."""
    return static_force(k, p_abs, prm, k_ref, smooth) + damper_force(k_dot, p_abs, prm)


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


def muscle_volume(k, prm):
    """Air volume of one muscle including the dead volume [m3]."""
    coeffs = [prm[n] for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")]
    return volume(k, coeffs) + prm["dead_volume_m3"]
