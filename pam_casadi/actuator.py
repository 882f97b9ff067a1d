"""The antagonistic actuator, (x, u, p) -> dx/dt, built once in CasADi SX.

State ``x = [theta (rad), omega (rad/s), p1 (Pa abs), p2 (Pa abs)]``.
Input ``u = [valve1, valve2]``, each -1 (exhaust), 0 (hold) or +1 (fill); relaxed input
``w = [fill1, hold1, exhaust1, fill2, hold2, exhaust2]``, mode weights that sum to one per
valve. The integer codes map onto weights through polynomials that are exact on {-1, 0, 1}:
``fill = u (u + 1) / 2``, ``exhaust = u (u - 1) / 2``, ``hold = 1 - u^2``, so both forms are
the same CasADi expression.

Kinematics and signs (consistent with Table 3, where exhausting muscle 2 drives theta
negative, muscle 1 contracts and muscle 2 extends)::

    k1 = k0 - r theta / l0,            k2 = k0 + dk0 + r theta / l0,
    T  = (F2 - F1) r,                  J d(omega)/dt = T - T_L           (eq. 14)

with ``F_i`` the tension of muscle ``i`` (static spring plus damper, eqs. 1-5).

The *hysteresis variant* (``build_model(hysteresis=True)``, for the unmodelled-effects
library) adds one state per muscle, the hysteresis force ``z_i`` [N] of a Dahl model,
rate-independent (it depends on the contraction path, not on time)::

    F_i -> max(F_i - z_i, 0),  dz_i/dt = (H dk_i/dt - |dk_i/dt| z_i) / delta,

so ``z_i`` tends to ``H sign(dk_i/dt)`` within a contraction change ``delta`` after each
reversal (``H = hysteresis_n``, ``delta = hysteresis_width``); with ``H = 0`` it stays 0.
``hysteresis_beta`` (1 by default: Dahl) makes it a Bouc-Wen law of exponent 1, whose
branch after a reversal starts less steep (:func:`hysteresis_rate`).
With ``hysteresis_pressure_driven = 1`` the same states follow the muscle's pressure instead
(:func:`hysteresis_rate`): a static branch difference of loading against unloading.

The *thermal variant* (8 states) adds each muscle's air temperature, the *line variant* (7
states, 9 with the thermal ones) the supply line's pressure (:func:`line_rate`); both carry
the hysteresis states (:func:`variant_flags`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from . import muscle, valve
from ._typing import Expr, FloatArray, ParamLookup
from .errors import PamError
from .measurement import pressure_reading_kpa
from .params import NAMES, symbols

STATE_NAMES = ["theta_rad", "omega_rad_s", "p1_pa", "p2_pa"]
HYSTERESIS_STATE_NAMES = ["z1_n", "z2_n"]
THERMAL_STATE_NAMES = ["temp1_rel", "temp2_rel"]
LINE_STATE_NAMES = ["line_rel_pa"]
#: speed scale of the smooth |dk/dt| in the hysteresis law [1/s]
_K_DOT_SMOOTH = 1e-3
#: pressure-rate scale of the smooth |dp/dt| in the pressure-driven hysteresis [Pa/s]
_P_DOT_SMOOTH = 1e3
#: force scale of the smooth |z| in the hysteresis law's reversal shape [N]
_Z_SMOOTH = 1e-3
INPUT_NAMES = ["valve1", "valve2"]
WEIGHT_NAMES = ["fill1", "hold1", "exhaust1", "fill2", "hold2", "exhaust2"]
OUTPUT_NAMES = ["theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n", "k1", "k2"]


def contraction_rates(omega: Expr, prm: ParamLookup) -> tuple[Expr, Expr]:
    """``dk1/dt, dk2/dt`` [1/s] at arm speed ``omega`` [rad/s] (numeric or symbolic)."""
    k_dot = prm["r_m"] * omega / prm["l0_m"]
    return -k_dot, k_dot


def code_to_weights(u: Expr) -> list[Expr]:
    """Mode weights ``[fill, hold, exhaust]`` of one valve code, exact for u in {-1, 0, 1}."""
    return [u * (u + 1) / 2, 1 - u ** 2, u * (u - 1) / 2]


def contractions(theta: Expr, prm: ParamLookup) -> tuple[Expr, Expr]:
    """``k1, k2`` [-] of the two muscles at arm angle ``theta`` [rad]."""
    s = prm["r_m"] * theta / prm["l0_m"]
    return prm["k0"] - s, prm["k0"] + prm["k0_offset"] + s


def valve_arguments(prm: ParamLookup) -> tuple[Expr, Expr, Expr, Expr, float, Expr]:
    """The valve's constants for :func:`pam_casadi.valve.signed_flow`: conductance, critical
    ratio, reference and upstream temperature, laminar start, subsonic index."""
    return (prm["C_m3_per_s_pa"], prm["b_critical"], prm["T0_K"], prm["T1_K"],
            valve.LAMINAR_RATIO, prm["subsonic_index_m"])


def _valve_flows(p_abs: Expr, prm: ParamLookup, p_supply: Expr) -> tuple[Expr, Expr]:
    """Normal flows [m3/s] of the fill path (supply -> muscle) and the exhaust path
    (muscle -> atmosphere) fully open, eq. (6), each upstream at ``T1_K``."""
    args = valve_arguments(prm)
    return (valve.signed_flow(p_supply, p_abs, *args),
            valve.signed_flow(p_abs, prm["p_atm_pa"], *args))


def muscle_inflow(p_abs: Expr, w_fill: Expr, w_exhaust: Expr, prm: ParamLookup,
                  p_supply: Expr | None = None, flow_scale: Expr = 1.0) -> Expr:
    """Net normal volume flow into a muscle [m3/s] from its 3/3 valve, eq. (6).

    Fill: supply upstream, muscle downstream. Exhaust: muscle upstream, atmosphere
    downstream. Flow reverses if the pressures cross. A leak of conductance
    ``leak_C_m3_per_s_pa`` to the atmosphere is always open (0 by default).
    ``flow_scale`` [-] multiplies the valve's flow (not the leak's): the valve's own
    conductance is ``flow_scale C`` (``valve1_flow_scale`` / ``valve2_flow_scale``).
    """
    p_supply = prm["p_supply_pa"] if p_supply is None else p_supply
    q_fill, q_exhaust = _valve_flows(p_abs, prm, p_supply)
    # the leak joins the same two ports as the exhaust valve and eq. (6) is linear in the
    # conductance, so it is the exhaust flow scaled by C_leak / C (the critical ratio is
    # taken as the valve's)
    leak = prm["leak_C_m3_per_s_pa"] / prm["C_m3_per_s_pa"]
    return flow_scale * (w_fill * q_fill - w_exhaust * q_exhaust) - leak * q_exhaust


def muscle_flows(p_abs: Expr, temp_rel: Expr, w_fill: Expr, w_exhaust: Expr, prm: ParamLookup,
                 p_supply: Expr, flow_scale: Expr = 1.0) -> list[tuple[Expr, Expr]]:
    """The flows of :func:`muscle_inflow` one by one, for the thermal variant: a list of
    ``(q [m3/s], T_in [K])``, signed into the muscle, with the temperature of the air each
    brings in. Air leaving the muscle is upstream at its own temperature
    ``T = T1_K (1 + temp_rel)``, so its eq. (6) flow carries ``sqrt(T0 / T)``: the
    ``T1_K``-upstream flow times ``sqrt(T1_K / T)``."""
    q_fill, q_exhaust = _valve_flows(p_abs, prm, p_supply)
    t_wall = prm["T1_K"]
    warm = 1 / ca.sqrt(1 + temp_rel)  # sqrt(T_w / T)
    q_fill = ca.if_else(q_fill >= 0, q_fill, q_fill * warm)
    q_out = ca.if_else(q_exhaust >= 0, q_exhaust * warm, q_exhaust)  # muscle -> atmosphere
    leak = prm["leak_C_m3_per_s_pa"] / prm["C_m3_per_s_pa"]
    return [(flow_scale * w_fill * q_fill, t_wall), (-flow_scale * w_exhaust * q_out, t_wall),
            (-leak * q_out, t_wall)]


def line_inlet_arguments(prm: ParamLookup) -> tuple[Expr, Expr, Expr, float, Expr]:
    """The line inlet's constants for :func:`pam_casadi.valve.signed_flow` after its
    conductance: the valves' critical ratio and temperatures, the inlet's own subsonic
    index ``supply_line_index_m`` (0.5: an orifice; 1: flow proportional to the sag near
    the source, ``phi ~ 2 (1 - r) / (1 - b)``, as a laminar line or a regulator's droop)."""
    return (prm["b_critical"], prm["T0_K"], prm["T1_K"], valve.LAMINAR_RATIO,
            prm["supply_line_index_m"])


def line_inlet_conductance(prm: ParamLookup) -> Expr:
    """Sonic conductance [m3/(s Pa)] of the supply line's inlet (the line variant): the
    ISO 6358-2 restriction (subsonic index ``supply_line_index_m``) from the source
    ``P_s = p_supply_pa`` into the line that lets one choked filling valve (conductance
    ``C``) settle the line ``d = supply_line_droop_pa`` below the source,
    ``C_L P_s phi(1 - d / P_s) = C (P_s - d)``."""
    ps, d = prm["p_supply_pa"], prm["supply_line_droop_pa"]
    phi = valve.flow_function(1 - d / ps, prm["b_critical"], valve.LAMINAR_RATIO,
                              prm["supply_line_index_m"])
    return prm["C_m3_per_s_pa"] * (ps - d) / (ps * phi)


def line_rate(line_rel: Expr, drawn: Expr, prm: ParamLookup) -> Expr:
    """Rate [Pa/s] of the supply line's pressure relative to the source (the line variant),
    an isothermal volume ``V_L = supply_line_volume_m3`` fed through its inlet
    (:func:`line_inlet_conductance`) and drawn by the filling valves::

        dP_L/dt = p_a (q_in(P_s -> P_L) - q_drawn) / V_L,   P_L = P_s + line_rel

    with normal flows [m3/s] (``q_drawn`` signed: a muscle above the line refills it).
    """
    ps = prm["p_supply_pa"]
    q_in = valve.signed_flow(ps, ps + line_rel, line_inlet_conductance(prm),
                             *line_inlet_arguments(prm))
    return prm["p_atm_pa"] * (q_in - drawn) / prm["supply_line_volume_m3"]


def variant_flags(n_x: int) -> tuple[bool, bool, bool]:
    """``(hysteresis, thermal, line)`` of a state vector of ``n_x`` entries: 4 (none), 6
    (hysteresis), 7 (hysteresis, supply line), 8 (hysteresis, thermal), 9 (all three); the
    thermal and line variants carry the hysteresis states (0 while ``hysteresis_n = 0``)."""
    if n_x not in (4, 6, 7, 8, 9):
        raise ValueError(f"no model variant has {n_x} states")
    return n_x >= 6, n_x >= 8, n_x in (7, 9)


def state_count(hysteresis: bool = False, thermal: bool = False, line: bool = False) -> int:
    """Number of states of a variant (see :func:`variant_flags`)."""
    if not (hysteresis or thermal or line):
        return 4
    return 6 + 2 * bool(thermal) + bool(line)


def supply_pressure(w: Expr, prm: ParamLookup) -> Expr:
    """Supply pressure seen by the filling valves [Pa]: it droops by ``supply_droop_pa``
    per open filling valve (a supply line with resistance; 0 by default)."""
    return prm["p_supply_pa"] - prm["supply_droop_pa"] * (w[0] + w[3])


def friction_torque(omega: Expr, prm: ParamLookup) -> Expr:
    """Friction torque of the joint [N m]: Coulomb with a Stribeck excess at low speed (the
    Tustin form), smooth sign::

        T_f = (T_c + T_b exp(-|omega| / omega_s)) tanh(omega / omega_f)

    ``T_c = friction_nm`` the sliding level, ``T_b = friction_breakaway_nm`` the excess at
    rest (static friction ``T_c + T_b``), ``omega_s = friction_stribeck_speed_rad_s``,
    ``omega_f = friction_speed_rad_s`` the smooth sign's width (the presliding range);
    ``T_b = 0`` (the default) is Coulomb friction alone.
    """
    level = prm["friction_nm"] + prm["friction_breakaway_nm"] * ca.exp(
        -ca.fabs(omega) / prm["friction_stribeck_speed_rad_s"])
    return level * ca.tanh(omega / prm["friction_speed_rad_s"])


def friction_rate(prm: ParamLookup) -> Expr:
    """Largest rate [1/s] at which the joint's friction acts on the arm's speed: the slope
    of :func:`friction_torque` at rest over the inertia::

        lambda_f = (T_c + T_b) / (omega_f J)

    The arm's speed relaxes through the presliding range at this rate; far above the
    pneumatic dynamics' own rates it makes the equations stiff.
    """
    return (prm["friction_nm"] + prm["friction_breakaway_nm"]) / (
        prm["friction_speed_rad_s"] * prm["J_kgm2"])


def hysteresis_rate(z: Expr, k_dot: Expr, prm: ParamLookup, p_dot: Expr = 0.0) -> Expr:
    """Hysteresis force rate [N/s] (smooth |.|) of a Bouc-Wen law with exponent 1, driven
    by the contraction or by the pressure (``d = hysteresis_pressure_driven``, 0 or 1)::

        dz/dt = (1 - d) g(k_dot) / delta + d g(p_dot) / w_p,
        g(v) = H v - beta |v| z - (1 - beta) v |z|

    ``beta = hysteresis_beta`` sets the reversal shape, not the amplitude (``z -> +-H``
    for every beta): while loading (``v z > 0``) ``g = H v (1 - |z| / H)``; right after a
    reversal (``v z < 0``) ``g = H v (1 + (2 beta - 1) |z| / H)``: ``beta = 1`` (the
    default) is Dahl's law, twice the loading slope at the reversal; ``beta = 0.5`` starts
    elastic (slope ``H / delta`` until ``z`` crosses 0), as the first elements of a
    Maxwell-slip (Prandtl-Ishlinskii) model do.

    Driven by the contraction (``d = 0``): the braid's friction as the muscle moves.
    Driven by the pressure (``d = 1``, ``w_p = hysteresis_p_width_pa``): after a pressure
    change of a few ``w_p`` the force sits on a static branch, ``z = +H`` while filled
    (loading), ``-H`` after exhausting (unloading), and stays there while the pressure
    holds, even at fixed contraction (the branch difference ``2 H`` of an isometric test).
    """
    amp, beta = prm["hysteresis_n"], prm["hysteresis_beta"]
    abs_z = ca.sqrt(z * z + _Z_SMOOTH ** 2)

    def g(v: Expr, abs_v: Expr) -> Expr:
        return amp * v - beta * abs_v * z - (1 - beta) * v * abs_z

    by_k = g(k_dot, k_dot * ca.tanh(k_dot / _K_DOT_SMOOTH)) / prm["hysteresis_width"]
    by_p = g(p_dot, p_dot * ca.tanh(p_dot / _P_DOT_SMOOTH)) / prm["hysteresis_p_width_pa"]
    d = prm["hysteresis_pressure_driven"]
    return (1 - d) * by_k + d * by_p


def rhs(x: ca.SX, w: ca.SX, prm: ParamLookup,
        smooth: bool = False) -> tuple[ca.SX, dict[str, Expr]]:
    """Right-hand side dx/dt [rad/s, rad/s^2, Pa/s, Pa/s] for mode weights ``w``.

    ``x`` of 6 entries carries the hysteresis forces ``z1, z2`` [N] (their rates [N/s]
    are appended to ``dx``); of 8 entries, also the air temperatures relative to the
    wall's, ``T1 / T_w - 1, T2 / T_w - 1`` [-] (the thermal variant:
    :func:`pam_casadi.muscle.thermal_rates` replaces eq. (8)); of 7 or 9 entries, last the
    supply line's pressure relative to the source, ``P_L - P_s`` [Pa] (the line variant,
    :func:`line_rate`: the filling valves draw from the line, less the static droop of
    :func:`supply_pressure`).

    Returns
    -------
    dx : casadi.SX
    extra : dict
        Forces, contractions and torque, for outputs.
    """
    theta, omega, p1, p2 = x[0], x[1], x[2], x[3]
    k1, k2 = contractions(theta, prm)
    k1_dot, k2_dot = contraction_rates(omega, prm)
    hysteresis, thermal, line = variant_flags(x.numel())
    z1, z2 = (x[4], x[5]) if hysteresis else (0.0, 0.0)
    f1 = muscle.tension(k1, k1_dot, p1, prm, prm["k0"], smooth, z1)
    f2 = muscle.tension(k2, k2_dot, p2, prm, prm["k0"] + prm["k0_offset"], smooth, z2)
    torque = (f2 - f1) * prm["r_m"]
    omega_dot = (torque - prm["load_torque_nm"] - friction_torque(omega, prm)) / prm["J_kgm2"]
    # the line variant: the filling valves draw from the line (less any static droop)
    ps = supply_pressure(w, prm) + (x[x.numel() - 1] if line else 0)
    if thermal:
        rates = [muscle.thermal_rates(p, x[6 + i], k, k_dot, muscle_flows(
                     p, x[6 + i], w[3 * i], w[3 * i + 2], prm, ps,
                     prm[f"valve{i + 1}_flow_scale"]), prm)
                 for i, (p, k, k_dot) in enumerate(((p1, k1, k1_dot), (p2, k2, k2_dot)))]
        (p1_dot, t1_dot), (p2_dot, t2_dot) = rates
        q1 = q2 = ca.SX(0)  # (the flows are in the rates; not an output of this variant)
    else:
        q1 = muscle_inflow(p1, w[0], w[2], prm, ps, prm["valve1_flow_scale"])
        q2 = muscle_inflow(p2, w[3], w[5], prm, ps, prm["valve2_flow_scale"])
        p1_dot = muscle.pressure_rate(p1, k1, k1_dot, q1, prm)
        p2_dot = muscle.pressure_rate(p2, k2, k2_dot, q2, prm)
    dx = ca.vertcat(omega, omega_dot, p1_dot, p2_dot)
    if hysteresis:
        dx = ca.vertcat(dx, hysteresis_rate(x[4], k1_dot, prm, p1_dot),
                        hysteresis_rate(x[5], k2_dot, prm, p2_dot))
    if thermal:
        dx = ca.vertcat(dx, t1_dot, t2_dot)
    if line:
        drawn = sum(w[3 * i] * prm[f"valve{i + 1}_flow_scale"] * _valve_flows(p, prm, ps)[0]
                    for i, p in enumerate((p1, p2)))
        dx = ca.vertcat(dx, line_rate(x[x.numel() - 1], drawn, prm))
    return dx, {"force1": f1, "force2": f2, "k1": k1, "k2": k2, "torque": torque,
                "q1": q1, "q2": q2}


@dataclass
class ModelFunctions:
    """The CasADi functions of the actuator, all built from the same SX expressions.

    Attributes
    ----------
    ode : casadi.Function
        ``(x[4], u[2], p[np]) -> dx[4]``, integer valve codes.
    ode_relaxed : casadi.Function
        ``(x[4], w[6], p[np]) -> dx[4]``, mode weights.
    outputs : casadi.Function
        ``(x[4], p[np]) -> y[7]``: theta_deg, p1_kpa, p2_kpa (gauge), force1_n,
        force2_n (each muscle's total tension, spring plus damper, eqs. 1-5: what a force
        gauge in series with the muscle reads), k1, k2.
    static_torque : casadi.Function
        ``(theta, p1, p2, p) -> T`` [N m] at zero speed.
    air_content : casadi.Function
        ``(x, p) -> [P1 V1^n, P2 V2^n]``, conserved while a valve holds.
    supply_flow : casadi.Function
        ``(x, w, p) -> q`` [m3/s, normal]: air drawn from the supply by the filling valves
        (never negative: a muscle above supply pressure does not refill the supply).
    smooth : bool
        Whether the force limit is the smooth one.
    n_x : int
        4, or 6 for the hysteresis variant (states ``z1, z2`` [N] appended), or 8 for the
        thermal variant (``z1, z2`` and the relative air temperatures ``T1/T_w - 1,
        T2/T_w - 1`` appended); 7 or 9 with the supply line's ``P_L - P_s`` [Pa] last.

    The outputs' pressures are what the sensors read (the sensor edge,
    :func:`pam_casadi.measurement.pressure_reading_kpa`: gauge pressure plus
    ``p1_sensor_offset_pa`` / ``p2_sensor_offset_pa``, 0 by default).
    """

    ode: ca.Function
    ode_relaxed: ca.Function
    outputs: ca.Function
    static_torque: ca.Function
    air_content: ca.Function
    supply_flow: ca.Function
    smooth: bool
    n_x: int = 4

    n_u: ClassVar[int] = 2
    n_w: ClassVar[int] = 6
    n_p: ClassVar[int] = len(NAMES)


@lru_cache(maxsize=None)
def build_model(smooth: bool = False, hysteresis: bool = False, thermal: bool = False,
                line: bool = False) -> ModelFunctions:
    """Build (once per flag combination) the :class:`ModelFunctions`.

    Parameters
    ----------
    smooth : bool
        Use the smooth force limit (for optimisers) instead of the paper's hard clip.
    hysteresis : bool
        The variant with Dahl force hysteresis (6 states, see the module docstring).
    thermal : bool
        The variant with the air temperature of each muscle as a state (8 states: it
        carries the hysteresis states too, which stay 0 while ``hysteresis_n = 0``).
    line : bool
        The variant with the supply line's pressure as a state (7 states, or 9 with the
        thermal ones; it carries the hysteresis states too).
    """
    n_x = state_count(hysteresis, thermal, line)
    x = ca.SX.sym("x", n_x)
    u = ca.SX.sym("u", 2)
    w = ca.SX.sym("w", 6)
    p, prm = symbols()
    dx_w, extra = rhs(x, w, prm, smooth)
    weights_of_u = ca.vertcat(*code_to_weights(u[0]), *code_to_weights(u[1]))
    # common subexpressions (each valve flow's ISO 6358 constants, the volumes) once: the
    # same operations on the same values, fewer of them
    dx_u = ca.cse(ca.substitute(dx_w, w, weights_of_u))
    dx_w = ca.cse(dx_w)
    ode_relaxed = ca.Function("pam_ode_relaxed", [x, w, p], [dx_w], ["x", "w", "p"], ["dx"])
    ode = ca.Function("pam_ode", [x, u, p], [dx_u], ["x", "u", "p"], ["dx"])

    k1, k2 = extra["k1"], extra["k2"]
    y = ca.vertcat(x[0] * 180 / np.pi, pressure_reading_kpa(x[2], prm, 1),
                   pressure_reading_kpa(x[3], prm, 2), extra["force1"], extra["force2"], k1, k2)
    outputs = ca.Function("pam_outputs", [x, p], [y], ["x", "p"], ["y"])

    th, pa, pb = ca.SX.sym("theta"), ca.SX.sym("p1"), ca.SX.sym("p2")
    ka, kb = contractions(th, prm)
    t_static = (muscle.static_force(kb, pb, prm, prm["k0"] + prm["k0_offset"], smooth)
                - muscle.static_force(ka, pa, prm, prm["k0"], smooth)) * prm["r_m"] \
        - prm["load_torque_nm"]
    static_torque = ca.Function("pam_static_torque", [th, pa, pb, p], [t_static])

    n = prm["polytropic_n"]
    content = ca.vertcat(x[2] * muscle.muscle_volume(k1, prm) ** n,
                         x[3] * muscle.muscle_volume(k2, prm) ** n)
    air_content = ca.Function("pam_air_content", [x, p], [content])
    args = valve_arguments(prm)

    def positive(q: Expr) -> Expr:
        if not smooth:
            return ca.fmax(q, 0)
        eps = 1e-6  # [m3/s]: softplus width, for optimisers (about 0.06 normal l/min)
        return eps * (ca.fmax(q / eps, 0) + ca.log1p(ca.exp(-ca.fabs(q / eps))))

    drawn = sum(w[i] * prm[f"valve{v}_flow_scale"]
                * positive(valve.signed_flow(prm["p_supply_pa"], x[j], *args))
                for v, i, j in ((1, 0, 2), (2, 3, 3)))
    supply_flow = ca.Function("pam_supply_flow", [x, w, p], [drawn], ["x", "w", "p"], ["q"])
    return ModelFunctions(ode, ode_relaxed, outputs, static_torque, air_content, supply_flow,
                         smooth, n_x)


def initial_state(params: ParamLookup, p1_kpa: float = 548.0, p2_kpa: float | None = None,
                  theta_deg: float = 0.0, n_x: int = 4) -> FloatArray:
    """State vector at rest: angle [deg], gauge pressures [kPa] -> SI absolute (true
    pressures, not sensor readings); ``n_x = 6`` appends zero hysteresis forces, ``8``
    also the air at the wall's temperature (relative temperatures 0)."""
    p2_kpa = p1_kpa if p2_kpa is None else p2_kpa
    pa = params["p_atm_pa"]
    x = [np.radians(theta_deg), 0.0, pa + p1_kpa * 1e3, pa + p2_kpa * 1e3]
    return np.array(x + [0.0] * (n_x - 4))


#: Contractions a state may have: a FESTO muscle contracts up to 25 % and is not made to be
#: stretched; a few percent either side are allowed for mounting and overshoot.
CONTRACTION_RANGE = (-0.05, 0.30)


def check_state(x: ArrayLike, params: ParamLookup, what: str = "state") -> FloatArray:
    """Refuse a physically impossible state: absolute pressures must be positive and each
    muscle's contraction within :data:`CONTRACTION_RANGE`.

    Raises
    ------
    PamError
        Naming the quantity, its value and its range.
    """
    x = np.asarray(x, float).ravel()
    if not np.all(np.isfinite(x)):
        raise PamError(f"{what}: not finite ({x})")
    for i in (2, 3):
        if x[i] <= 0:
            raise PamError(f"{what}: muscle {i - 1} pressure {(x[i] - params['p_atm_pa']) / 1e3:g}"
                           " kPa gauge is below vacuum")
    lo, hi = CONTRACTION_RANGE
    for i, k in enumerate(contractions(x[0], params), start=1):
        if not lo <= k <= hi:
            raise PamError(f"{what}: theta = {np.degrees(x[0]):g} deg puts muscle {i} at "
                           f"{100 * k:.1f} % contraction, outside [{100 * lo:g}, {100 * hi:g}] %")
    return x


def pad_state(x0: ArrayLike, n_x: int) -> FloatArray:
    """A 4-state vector extended with zero hysteresis forces (and, to 8, air at the wall's
    temperature; the line at the source's pressure) to ``n_x`` entries."""
    x0 = np.asarray(x0, float).ravel()
    return np.r_[x0, np.zeros(n_x - x0.size)] if x0.size < n_x else x0
