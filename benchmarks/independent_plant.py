r"""A test plant written separately from ``pam_casadi``: the paper's actuator plus effects
whose laws differ in form from the library's.

The plant reads only the parameter JSON dictionary that ``pam params --json`` prints and
imports nothing from ``pam_casadi``, ``identification``, ``mpc`` or ``pam_app``; the
nominal equations come from :mod:`benchmarks.scipy_reference` (the project's other
independent copy of eqs. (1)-(14)). With no effect switched on it is the library's nominal
model; each effect below is off unless named in ``effects`` with a settings dict.

Nominal model (state ``theta`` [rad], ``omega`` [rad/s], ``P1, P2`` [Pa abs])::

    k1 = k0 - r theta / l0,   k2 = k0 + dk0 + r theta / l0,   dk2/dt = -dk1/dt = r omega / l0
    F_i = F_S(k_i, P_i) - R P_i dk_i/dt                       (eqs. 3, 5; F_S with K_S spring)
    J domega/dt = (F2 - F1) r - T_L - T_f(omega)              (eq. 14)
    dP_i/dt = n (p_a sum_j q_ij - P_i dV_i/dt) / V_i          (eqs. 8-10, n = polytropic_n)
    q = a C p_up sqrt(T0 / T_up) phi(p_down / p_up)           (eq. 6, ISO 6358, signed)

with ``a`` the valve path's opening (1 or 0 without ``valve_lag``), the fill path from the
supply and the exhaust path to the atmosphere.

Effects (other forms than :mod:`pam_casadi.effects`):

``stribeck_friction``
    ``T_f = [T_c + (T_s - T_c) exp(-(omega/omega_s)^2)] tanh(omega/omega_e) + b_v omega``
    with ``omega_e =`` :data:`FRICTION_SPEED_RAD_S` (0.01 rad/s; library: Coulomb, or the
    Tustin form ``(T_c + T_b exp(-|omega|/omega_s)) tanh(omega/omega_f)`` without a
    viscous part, an exponential decay instead of this Gaussian one).
``hysteresis``
    Bouc-Wen in each muscle's force vs contraction: ``F_i -> F_i - z_i``, ``w = z/H``,
    ``dz/dt = (H/delta) [k' - beta |k'| |w|^(n-1) w - gamma k' |w|^n]``, ``|k'|`` smoothed
    as ``sqrt(k'^2 + eps^2) - eps`` (eps = :data:`K_DOT_EPS`); ``z`` saturates at
    ``H (beta + gamma)^(-1/n)`` (library: Dahl, n = 1, no shape parameters).
``valve_lag``
    each path's opening ``a`` follows its command after ``dead_time_s`` with
    ``da/dt = (c(t - t_d) - a) / tau_s``, ``c`` = 1 for the commanded path, else 0
    (library: a pure delay).
``supply_line``
    a line pressure state ``P_L``: ``V_L dP_L/dt = p_a [G_L (P_src - P_L) - q_fill1 -
    q_fill2]``, the filling valves draw from ``P_L``; ``G_L = C (P_src - d) / d`` so that one
    choked filling valve settles the line ``d = droop_kpa`` below the source (library: a
    static droop per open filling valve).
``laminar_leak``
    ``q_leak = -G (P_i - p_a)`` from each muscle (library: an ISO 6358 orifice).
``thermal``
    air temperature ``T_i`` of each muscle a state, open-system energy balance with
    ``Q = m c_v (T_w - T)/tau``, ``T_w = T1_K``, mass flow ``p_a q / (R T0)``::

        dP/dt = gamma (p_a sum_j q_j T_up,j / T0 - P dV/dt) / V + P (T_w - T) / (T tau)
        dT/dt = T (dP/dt / P + dV/dt / V - p_a sum_j q_j T / (T0 P V))

    (P V = m R T; inflow enters at the upstream temperature, outflow leaves at ``T``; the
    valve flow uses ``sqrt(T0 / T_up)``, eq. (6)). At constant volume and no flow ``T``
    and ``P`` relax to ``T_w`` with the time constant ``tau``. Replaces ``polytropic_n``.
``bladder``
    the rubber bladder's own stiffness, Mooney-Rivlin on the plant's own braid geometry
    (rest angle ``alpha0_rad``): ``F_i -> F_i - A_w dW/dk``, ``W = C10 (I1 - 3) + C01
    (I2 - 3)`` with ``I1 = lz^2 + lt^2 + lr^2``, ``I2 = lz^-2 + lt^-2 + lr^-2``, ``lz = 1 - k``,
    ``lt = sin(a)/sin(a0)``, ``cos a = lz cos a0``, ``lr = 1/(lz lt)``; settings
    ``stiffness_n = A_w G`` (wall section times the small-strain shear modulus ``G = 2 (C10
    + C01)``) and ``c01_share = C01 / (C10 + C01)`` (library: neo-Hookean, ``C01 = 0``, on
    the force law's rest angle). ``dW/dk`` by central differences.
``branch_hysteresis``
    Maxwell-slip hysteresis of each muscle's force against its pressure: three elasto-slip
    elements ``z_ij`` (slip forces ``H (0.5, 0.3, 0.2)``, pressure widths ``w (0.5, 1, 2)``),
    ``dz/dt = (H_j / w_j) dP/dt [1 - (max(0, z sign(dP/dt)) / H_j)^20]`` (elastic, then
    slipping at ``+-H_j``), ``F_i -> F_i - sum_j z_ij`` (library: one Dahl element in
    pressure, exponential build-up).
``load_torque``, ``sensor_offset``, ``conductance_scale``, ``force_scale``
    a constant torque ``T_L`` [N m]; pressure readings shifted by ``p1_kpa, p2_kpa``; each
    valve's ``C`` times ``valve1, valve2``; the whole static force ``F_S`` (polynomial and
    ``K_S`` spring) times ``scale``.

Integration: scipy ``solve_ivp`` (LSODA, ``rtol`` :data:`RTOL`, absolute tolerances
:data:`ATOL` per state kind), restarted at every valve-command arrival (command time plus
the dead time). Readings: angle [deg], gauge pressures [kPa] plus offsets, each muscle's
total tension [N], each plus seeded white Gaussian noise.
"""
import csv
import math

import numpy as np
from scipy.integrate import solve_ivp

from benchmarks.scipy_reference import ReferenceModel

#: Regularisation speed of the friction's sign, tanh(omega / omega_e) [rad/s].
FRICTION_SPEED_RAD_S = 0.01
#: Smoothing of |dk/dt| in the Bouc-Wen law [1/s].
K_DOT_EPS = 1e-4
#: Relative tolerance of solve_ivp.
RTOL = 1e-8
#: Absolute tolerances by state kind (units of the state).
ATOL = {"theta": 1e-9, "omega": 1e-7, "p": 1e-3, "z": 1e-5, "a": 1e-9, "pl": 1e-3,
        "T": 1e-6}
#: Maxwell-slip elements of ``branch_hysteresis``: shares of the slip force, of the width.
SLIP_SHARES = (0.5, 0.3, 0.2)
SLIP_WIDTHS = (0.5, 1.0, 2.0)
#: Steepness of the elements' smooth saturation.
SLIP_EXPONENT = 20
#: Step of the central difference of the bladder's strain energy [-].
BLADDER_STEP = 1e-6
#: Gauge pressure [Pa] at which a laminar leak and the library's orifice leak are matched.
LEAK_MATCH_GAUGE_PA = 3e5
#: Contractions [-] over which a bladder's force is compared with the library's: those the
#: muscles pass in the mix experiments (theta from -35 to +2 deg about k0 = 10.8 %).
BLADDER_KEY_CONTRACTIONS = np.linspace(0.04, 0.18, 29)

EFFECTS = {
    "stribeck_friction": {
        "description": "Stribeck plus viscous joint friction, "
                       "[T_c + (T_s - T_c) exp(-(w/w_s)^2)] tanh(w/0.01) + b_v w",
        "settings": {"coulomb_nm": ("N m", 0.5, 2.5), "static_nm": ("N m", 0.6, 5.0),
                     "stribeck_speed_rad_s": ("rad/s", 0.05, 0.3),
                     "viscous_nm_s": ("N m s/rad", 0.02, 0.2)},
        "key": ("coulomb_nm", "stribeck_friction",
                "library friction_nm [N m] (the sliding level of its Tustin-form Stribeck "
                "law) vs the Coulomb (sliding) level T_c")},
    "hysteresis": {
        "description": "Bouc-Wen force hysteresis vs contraction in each muscle",
        "settings": {"amplitude_n": ("N", 10.0, 40.0), "width": ("-", 0.001, 0.005),
                     "n": ("-", 1.0, 3.0), "beta": ("-", 0.5, 0.9),
                     "gamma": ("-", 0.1, 0.5)},
        "key": ("amplitude_n", "hysteresis",
                "library hysteresis_n [N] vs the Bouc-Wen saturation H (beta + gamma)^(-1/n)")},
    "valve_lag": {
        "description": "valve opening: dead time plus first-order lag of each path",
        "settings": {"dead_time_s": ("s", 0.003, 0.02), "tau_s": ("s", 0.002, 0.02)},
        "key": ("dead_time_s", "valve_delay",
                "library valve_delay_s [s] vs dead_time_s + tau_s (the lag's mean delay)")},
    "supply_line": {
        "description": "supply line with volume, fed by a stiff source through a resistance",
        "settings": {"droop_kpa": ("kPa", 10.0, 60.0), "volume_l": ("l", 0.1, 1.0)},
        "key": ("droop_kpa", "supply_line",
                "library supply_line's settled droop [kPa] vs the plant's, both the line's "
                "sag with one choked filling valve open (the inlet laws differ: the "
                "library's an ISO 6358 orifice, the plant's laminar)")},
    "laminar_leak": {
        "description": "laminar leak of each muscle, q = -G (P - p_a)",
        "settings": {"G_m3_per_s_pa": ("m3/(s Pa)", 6e-12, 2.5e-11)},
        "key": ("G_m3_per_s_pa", "leakage",
                "library leak_C_m3_per_s_pa vs the orifice C of equal flow at 300 kPa gauge")},
    "thermal": {
        "description": "air temperature states, heat exchange with the walls",
        "settings": {"tau_s": ("s", 0.2, 1.5), "gamma": ("-", 1.4, 1.4)},
        "key": ("tau_s", "thermal",
                "the library's thermal heat_time_s [s], directly (the same form of heat "
                "exchange; not comparable with the polytropic exponent)")},
    "bladder": {
        "description": "Mooney-Rivlin bladder on the plant's own braid angle",
        "settings": {"stiffness_n": ("N", 10.0, 40.0), "c01_share": ("-", 0.2, 0.6),
                     "alpha0_rad": ("rad", 0.38, 0.48)},
        "key": ("stiffness_n", "passive_elasticity",
                "the bladder's force [N], RMS over the contractions the experiments pass "
                "(4-18 %): the library's (neo-Hookean, its fitted E on the force law's rest "
                "angle) vs the plant's (Mooney-Rivlin on its own rest angle); the material "
                "constants E and A_w G are not comparable across two rest geometries")},
    "branch_hysteresis": {
        "description": "Maxwell-slip hysteresis of each muscle's force vs its pressure",
        "settings": {"amplitude_n": ("N", 5.0, 25.0), "width_kpa": ("kPa", 5.0, 30.0)},
        "key": ("amplitude_n", "force_hysteresis",
                "library hysteresis_n [N] (pressure-driven, settled +-H) vs the elements' "
                "total slip force H")},
    "load_torque": {
        "description": "constant external torque T_L",
        "settings": {"torque_nm": ("N m", -2.0, 2.0)},
        "key": ("torque_nm", "load_torque_nm", "the library parameter load_torque_nm, directly")},
    "sensor_offset": {
        "description": "pressure sensor offsets",
        "settings": {"p1_kpa": ("kPa", 5.0, 15.0), "p2_kpa": ("kPa", 5.0, 15.0)},
        "key": ("p1_kpa", "sensor_offset", "library sensor_offset values [kPa], directly")},
    "conductance_scale": {
        "description": "per-valve factor on the sonic conductance C",
        "settings": {"valve1": ("-", 0.8, 1.2), "valve2": ("-", 0.8, 1.2)},
        "key": ("valve2", "C_m3_per_s_pa", "the library's C over its nominal (one C for both)")},
    "force_scale": {
        "description": "factor on the whole static force (polynomial and K_S spring)",
        "settings": {"scale": ("-", 0.85, 1.15)},
        "key": ("scale", "force_scale",
                "library force_scale s0 (scales the polynomial only) vs the factor")},
}

#: Library-effect parameters the plant does not implement (its own effects replace them).
_LIBRARY_EFFECT_PARAMS = ("friction_nm", "leak_C_m3_per_s_pa", "supply_droop_pa",
                          "valve_delay_s", "p1_sensor_offset_pa", "p2_sensor_offset_pa",
                          "hysteresis_n", "bladder_stiffness_n")
NOISE_SIGNALS = ("theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n")
TRACE_HEADER = ("experiment", "t_s", "valve1", "valve2") + NOISE_SIGNALS


def draw(name, rng):
    """Settings of effect ``name`` at a random plausible magnitude.

    Each setting is uniform over its ``EFFECTS[name]["settings"]`` range, except:
    ``stribeck_friction`` ``static_nm = coulomb_nm * U(1.2, 2.0)``; ``hysteresis``
    ``gamma = 1 - beta`` (so the saturation is the amplitude); ``sensor_offset`` and
    ``load_torque`` a random sign on each value (magnitudes from the ranges; the torque's
    magnitude uniform in [0.5, 2] N m).
    """
    spec = EFFECTS[name]["settings"]
    out = {s: float(rng.uniform(lo, hi)) for s, (_, lo, hi) in spec.items()}
    if name == "stribeck_friction":
        out["static_nm"] = out["coulomb_nm"] * float(rng.uniform(1.2, 2.0))
    elif name == "hysteresis":
        out["gamma"] = 1.0 - out["beta"]
    elif name == "sensor_offset":
        out = {s: float(rng.choice([-1, 1])) * v for s, v in out.items()}
    elif name == "load_torque":
        out["torque_nm"] = float(rng.choice([-1, 1]) * rng.uniform(0.5, 2.0))
    return out


def key_magnitude(name, settings, params_json):
    """The magnitude to compare with the library's candidate (``EFFECTS[name]["key"]``),
    in the library's units (friction N m, hysteresis N, delay s, droop kPa, leak
    m3/(s Pa), thermal s, bladder force N, offsets kPa, factors -)."""
    s = settings
    if name == "hysteresis":
        return s["amplitude_n"] * (s["beta"] + s["gamma"]) ** (-1.0 / s["n"])
    if name == "valve_lag":
        return s["dead_time_s"] + s["tau_s"]
    if name == "laminar_leak":
        ref = ReferenceModel(params_json)
        p_up = ref.pa + LEAK_MATCH_GAUGE_PA
        return s["G_m3_per_s_pa"] * LEAK_MATCH_GAUGE_PA / (p_up * ref.phi(ref.pa / p_up))
    if name == "bladder":
        plant = IndependentPlant(params_json, {"bladder": s})
        force = [plant.bladder_force(k) for k in BLADDER_KEY_CONTRACTIONS]
        return float(np.sqrt(np.mean(np.square(force))))
    return s[EFFECTS[name]["key"][0]]


def _check_effects(effects):
    effects = dict(effects or {})
    for name, settings in effects.items():
        if name not in EFFECTS:
            raise ValueError(f"unknown effect {name!r}; known: {', '.join(EFFECTS)}")
        missing = set(EFFECTS[name]["settings"]) - set(settings)
        if missing:
            raise ValueError(f"effect {name}: settings {sorted(missing)} missing")
    return effects


def _abs_smooth(x):
    """``sqrt(x^2 + eps^2) - eps``: |x| without a kink, zero at zero [1/s]."""
    return math.sqrt(x * x + K_DOT_EPS * K_DOT_EPS) - K_DOT_EPS


class IndependentPlant:
    """The actuator with effects, simulated by solve_ivp.

    Parameters
    ----------
    params_json : dict
        The parameter JSON dictionary (``ParameterSet.to_dict()``).
    effects : dict, optional
        ``{effect name: settings dict}`` (see :data:`EFFECTS`).
    noise : dict, optional
        Standard deviations of the readings, ``{"theta_deg": .., "p1_kpa": .., "p2_kpa":
        .., "force1_n": .., "force2_n": ..}`` (missing: noiseless).
    seed : int
        Seed of the noise generator.
    """

    def __init__(self, params_json, effects=None, noise=None, seed=0):
        bad = [k for k in _LIBRARY_EFFECT_PARAMS if params_json.get(k, 0.0) != 0.0]
        if bad:
            raise ValueError(f"parameters {bad} are library effects, not implemented here: "
                             "switch the plant's own effects on through `effects`")
        self.ref = ReferenceModel(params_json)
        self.effects = _check_effects(effects)
        self.noise = dict(noise or {})
        unknown = set(self.noise) - set(NOISE_SIGNALS)
        if unknown:
            raise ValueError(f"unknown noise signals {sorted(unknown)}")
        self.rng = np.random.default_rng(seed)
        self.Tw = float(params_json["T1_K"])
        self._layout()
        self._setup_effects()
        self.reset()

    # -- set-up ---------------------------------------------------------------------------
    def _layout(self):
        """State layout: core [theta, omega, P1, P2], then each effect's block."""
        kinds = ["theta", "omega", "p", "p"]
        self.idx = {}
        for name, kind, size in (("hysteresis", "z", 2), ("valve_lag", "a", 4),
                                 ("supply_line", "pl", 1), ("thermal", "T", 2),
                                 ("branch_hysteresis", "z", 2 * len(SLIP_SHARES))):
            if name in self.effects:
                self.idx[name] = len(kinds)
                kinds += [kind] * size
        self.atol = np.array([ATOL[k] for k in kinds])
        self.n_x = len(kinds)

    def _setup_effects(self):
        e, r = self.effects, self.ref
        lag = e.get("valve_lag", {})
        self.dead = float(lag.get("dead_time_s", 0.0))
        scale = e.get("conductance_scale", {})
        self.cscale = (scale.get("valve1", 1.0), scale.get("valve2", 1.0))
        self.fscale = e.get("force_scale", {}).get("scale", 1.0)
        self.t_load = r.tl + e.get("load_torque", {}).get("torque_nm", 0.0)
        off = e.get("sensor_offset", {})
        self.offsets = (off.get("p1_kpa", 0.0), off.get("p2_kpa", 0.0))
        self.g_leak = e.get("laminar_leak", {}).get("G_m3_per_s_pa", 0.0)
        if "supply_line" in e:
            d = e["supply_line"]["droop_kpa"] * 1e3
            self.g_line = r.C * (r.ps - d) / d
            self.v_line = e["supply_line"]["volume_l"] * 1e-3

    def rest_state(self, theta_deg=0.0, p1_kpa=548.0, p2_kpa=548.0, omega_rad_s=0.0):
        """Full state at rest: angle [deg], true gauge pressures [kPa]; hysteresis forces 0,
        valves closed, the line at source pressure, the air at the wall temperature."""
        r = self.ref
        x = np.zeros(self.n_x)
        x[:4] = [math.radians(theta_deg), omega_rad_s, r.pa + 1e3 * p1_kpa, r.pa + 1e3 * p2_kpa]
        if "supply_line" in self.idx:
            x[self.idx["supply_line"]] = r.ps
        if "thermal" in self.idx:
            x[self.idx["thermal"]:self.idx["thermal"] + 2] = self.Tw
        return x

    # -- physics --------------------------------------------------------------------------
    def friction(self, om):
        """Joint friction torque [N m] at speed ``om`` [rad/s] (0 unless switched on)."""
        f = self.effects.get("stribeck_friction")
        if f is None:
            return 0.0
        level = f["coulomb_nm"] + (f["static_nm"] - f["coulomb_nm"]) * \
            math.exp(-(om / f["stribeck_speed_rad_s"]) ** 2)
        return level * math.tanh(om / FRICTION_SPEED_RAD_S) + f["viscous_nm_s"] * om

    def flow(self, p_from, p_to, t_from, t_to, conductance):
        """Normal volume flow from ``p_from`` to ``p_to`` [m3/s], eq. (6) with the upstream
        temperature; returns ``(q, T_up)``, ``q`` negative when reversed."""
        if p_from >= p_to:
            return conductance * p_from * math.sqrt(self.ref.T0 / t_from) * \
                self.ref.phi(p_to / p_from), t_from
        q, t_up = self.flow(p_to, p_from, t_to, t_from, conductance)
        return -q, t_up

    def _muscle_flows(self, i, p, temp, a_fill, a_exh, p_line):
        """Signed flows into muscle ``i`` with their upstream temperatures, and the fill
        flow (drawn from the supply) [m3/s, K]."""
        c = self.ref.C * self.cscale[i]
        q_fill, t_fill = self.flow(p_line, p, self.Tw, temp, a_fill * c)
        q_exh, t_exh = self.flow(p, self.ref.pa, temp, self.Tw, a_exh * c)
        q_leak = self.g_leak * (p - self.ref.pa)
        t_leak = temp if q_leak >= 0 else self.Tw
        return [(q_fill, t_fill), (-q_exh, t_exh), (-q_leak, t_leak)], q_fill

    def _pressure_rates(self, p, temp, v, v_dot, flows):
        """``(dP/dt [Pa/s], dT/dt [K/s])`` of one muscle (dT/dt 0 without ``thermal``)."""
        pa, t0 = self.ref.pa, self.ref.T0
        th = self.effects.get("thermal")
        if th is None:
            return self.ref.n * (pa * sum(q for q, _ in flows) - p * v_dot) / v, 0.0
        g, tau = th["gamma"], th["tau_s"]
        p_dot = g * (pa * sum(q * tu for q, tu in flows) / t0 - p * v_dot) / v \
            + p * (self.Tw - temp) / (temp * tau)
        m_rate = pa * sum(q for q, _ in flows) * temp / (t0 * p * v)  # dm/dt / m [1/s]
        return p_dot, temp * (p_dot / p + v_dot / v - m_rate)

    def bladder_force(self, k):
        """The bladder's pull [N] at contraction ``k`` (0 unless ``bladder`` is on)."""
        b = self.effects.get("bladder")
        if b is None:
            return 0.0
        c0 = math.cos(b["alpha0_rad"])
        s0 = math.sin(b["alpha0_rad"])
        w10, w01 = (1 - b["c01_share"]) / 2, b["c01_share"] / 2  # C10 / G, C01 / G

        def energy(kk):
            lz = 1 - kk
            lt = math.sin(math.acos(lz * c0)) / s0
            lr = 1 / (lz * lt)
            return (w10 * (lz ** 2 + lt ** 2 + lr ** 2 - 3)
                    + w01 * (lz ** -2 + lt ** -2 + lr ** -2 - 3))
        h = BLADDER_STEP
        return -b["stiffness_n"] * (energy(k + h) - energy(k - h)) / (2 * h)

    def _slip_rates(self, z, p_dot):
        """Rates [N/s] of one muscle's Maxwell-slip elements at pressure rate ``p_dot``."""
        h = self.effects["branch_hysteresis"]
        sign = 1.0 if p_dot >= 0 else -1.0
        out = []
        for zj, share, width in zip(z, SLIP_SHARES, SLIP_WIDTHS):
            hj, wj = h["amplitude_n"] * share, h["width_kpa"] * 1e3 * width
            load = max(0.0, zj * sign) / hj
            out.append(hj / wj * p_dot * max(0.0, 1 - load ** SLIP_EXPONENT))
        return out

    def _hysteresis_rate(self, z, k_dot):
        """Bouc-Wen ``dz/dt`` [N/s] of one muscle at contraction rate ``k_dot`` [1/s]."""
        h = self.effects["hysteresis"]
        w = z / h["amplitude_n"]
        aw = abs(w)
        shape = h["beta"] * _abs_smooth(k_dot) * aw ** (h["n"] - 1) * w \
            + h["gamma"] * k_dot * aw ** h["n"]
        return h["amplitude_n"] / h["width"] * (k_dot - shape)

    def tensions(self, x):
        """Muscle contractions, rates and total tensions ``(k, k_dot, F)`` (pairs) [-, 1/s, N]:
        static force (times ``force_scale``) plus damper, less the hysteresis force."""
        r = self.ref
        th, om, p1, p2 = x[0], x[1], x[2], x[3]
        k = (r.k0 - r.r * th / r.l0, r.k0 + r.dk0 + r.r * th / r.l0)
        kd = (-r.r * om / r.l0, r.r * om / r.l0)
        k_ref = (r.k0, r.k0 + r.dk0)
        f = [self.fscale * r.static_force(k[i], p, k_ref[i]) + self.bladder_force(k[i])
             - r.R * p * kd[i] for i, p in enumerate((p1, p2))]
        if "hysteresis" in self.idx:
            j = self.idx["hysteresis"]
            f = [f[0] - x[j], f[1] - x[j + 1]]
        if "branch_hysteresis" in self.idx:
            j, m = self.idx["branch_hysteresis"], len(SLIP_SHARES)
            f = [f[0] - sum(x[j:j + m]), f[1] - sum(x[j + m:j + 2 * m])]
        return k, kd, f

    def openings(self, x, u):
        """Fill and exhaust openings ``((f1, e1), (f2, e2))`` and their rates."""
        target = [(1.0 if c == 1 else 0.0, 1.0 if c == -1 else 0.0) for c in u]
        if "valve_lag" not in self.idx:
            return target, []
        j, tau = self.idx["valve_lag"], self.effects["valve_lag"]["tau_s"]
        a = x[j:j + 4]
        flat = [target[0][0], target[0][1], target[1][0], target[1][1]]
        return ((a[0], a[1]), (a[2], a[3])), [(c - ai) / tau for c, ai in zip(flat, a)]

    def rhs(self, t, x, u):
        """``dx/dt`` for the valve codes ``u`` that have arrived (units of the states)."""
        r, idx = self.ref, self.idx
        k, kd, f = self.tensions(x)
        om_dot = ((f[1] - f[0]) * r.r - self.t_load - self.friction(x[1])) / r.J
        ops, a_dot = self.openings(x, u)
        p_line = x[idx["supply_line"]] if "supply_line" in idx else r.ps
        temps = x[idx["thermal"]:idx["thermal"] + 2] if "thermal" in idx else (self.Tw,) * 2
        dp, dT, drawn = [], [], 0.0
        for i in (0, 1):
            flows, q_fill = self._muscle_flows(i, x[2 + i], temps[i], *ops[i], p_line)
            drawn += q_fill
            v = r.V(k[i])
            pr, tr = self._pressure_rates(x[2 + i], temps[i], v, r.dV(k[i]) * kd[i], flows)
            dp.append(pr)
            dT.append(tr)
        dx = [x[1], om_dot] + dp
        if "hysteresis" in idx:
            dx += [self._hysteresis_rate(x[idx["hysteresis"] + i], kd[i]) for i in (0, 1)]
        dx += a_dot
        if "supply_line" in idx:
            dx.append(r.pa * (self.g_line * (r.ps - p_line) - drawn) / self.v_line)
        if "thermal" in idx:
            dx += dT
        if "branch_hysteresis" in idx:
            j, m = idx["branch_hysteresis"], len(SLIP_SHARES)
            for i in (0, 1):
                dx += self._slip_rates(x[j + i * m:j + (i + 1) * m], dp[i])
        return dx

    # -- readings -------------------------------------------------------------------------
    def readings(self, x, noisy=True):
        """What the sensors read at state ``x``: angle [deg], gauge pressures plus offsets
        [kPa], total tensions [N], with noise when ``noisy``."""
        _, _, f = self.tensions(x)
        out = {"theta_deg": math.degrees(x[0]),
               "p1_kpa": (x[2] - self.ref.pa) / 1e3 + self.offsets[0],
               "p2_kpa": (x[3] - self.ref.pa) / 1e3 + self.offsets[1],
               "force1_n": f[0], "force2_n": f[1]}
        return self._add_noise(out) if noisy else out

    def _add_noise(self, values):
        out = {}
        for name, v in values.items():
            v = np.asarray(v, float)
            s = self.noise.get(name, 0.0)
            out[name] = v + s * self.rng.standard_normal(v.shape) if s > 0 else v
        return {k: (float(v) if v.ndim == 0 else v) for k, v in out.items()}

    # -- integration ----------------------------------------------------------------------
    def _integrate(self, x, t0, t1, sends, t_eval=None):
        """Integrate from ``t0`` to ``t1`` for commands ``sends`` = ``(times, codes)``
        (codes an N x 2 array), restarting at each arrival (send time plus dead time).

        Returns the state at ``t1`` and the states at ``t_eval`` (n_x x len).
        """
        times, codes = sends
        arrivals = np.asarray(times, float) + self.dead
        cuts = [t0] + [float(a) for a in arrivals if t0 + 1e-12 < a < t1 - 1e-12] + [t1]
        t_eval = np.asarray([] if t_eval is None else t_eval, float)
        out = np.full((self.n_x, t_eval.size), np.nan)
        x = np.asarray(x, float)
        for a, b in zip(cuts[:-1], cuts[1:]):
            i = np.searchsorted(arrivals, a + 1e-12, side="right") - 1
            u = (int(codes[i][0]), int(codes[i][1])) if i >= 0 else (0, 0)
            sel = (t_eval >= a - 1e-12) & (t_eval <= b + 1e-12)
            pts = np.clip(t_eval[sel], a, b)
            sol = solve_ivp(self.rhs, (a, b), x, method="LSODA", rtol=RTOL, atol=self.atol,
                            t_eval=np.r_[pts, b] if pts.size == 0 or pts[-1] < b else pts,
                            args=(u,))
            if not sol.success:
                raise RuntimeError(f"solve_ivp failed on [{a:g}, {b:g}] s: {sol.message}")
            out[:, sel] = sol.y[:, :pts.size]
            x = sol.y[:, -1]
        return x, out

    def simulate(self, t_cmd, valve1, valve2, t_end, dt_out=1e-3, x0=None):
        """Simulate a command schedule; readings at ``0, dt_out, ..., t_end``.

        Parameters
        ----------
        t_cmd, valve1, valve2 : array_like
            Command rows (strictly increasing times [s], codes -1/0/+1 holding until the
            next row; both valves hold before the first row).
        t_end, dt_out : float
            Duration and sample period [s].
        x0 : dict or array_like, optional
            ``{"theta_deg", "p1_kpa", "p2_kpa"}`` (true gauge pressures, at rest), or a
            full state vector; default the paper's set-up (0 deg, 548 kPa both).

        Returns
        -------
        dict
            Columns ``t_s, valve1, valve2`` (commands in force at each sample),
            ``theta_deg, p1_kpa, p2_kpa, force1_n, force2_n`` (readings).
        """
        t_cmd = np.atleast_1d(np.asarray(t_cmd, float))
        codes = np.column_stack([np.atleast_1d(valve1), np.atleast_1d(valve2)]).astype(int)
        if np.any(np.diff(t_cmd) <= 0) or not np.all(np.isin(codes, (-1, 0, 1))):
            raise ValueError("t_cmd must increase strictly and codes be -1, 0 or +1")
        if x0 is None or isinstance(x0, dict):
            x0 = self.rest_state(**(x0 or {}))
        elif np.size(x0) != self.n_x:
            raise ValueError(f"x0 must be a dict or a state of {self.n_x} entries")
        n = int(round(t_end / dt_out))
        t = np.round(np.arange(n + 1) * dt_out, 12)
        _, states = self._integrate(x0, 0.0, float(t[-1]), (t_cmd, codes), t)
        rows = [self.readings(states[:, j], noisy=False) for j in range(t.size)]
        cols = self._add_noise({s: np.array([r[s] for r in rows]) for s in NOISE_SIGNALS})
        i = np.searchsorted(t_cmd, t + 1e-12, side="right") - 1
        v = np.where(i[:, None] >= 0, codes[np.clip(i, 0, None)], 0)
        return {"t_s": t, "valve1": v[:, 0], "valve2": v[:, 1], **cols}

    # -- stepwise -------------------------------------------------------------------------
    def reset(self, theta_deg=0.0, p1_kpa=548.0, p2_kpa=548.0):
        """Start a stepwise run at rest (true gauge pressures [kPa]); returns the readings."""
        self.t = 0.0
        self.x = self.rest_state(theta_deg, p1_kpa, p2_kpa)
        self._sent_t, self._sent_codes = [], []
        return {"t_s": 0.0, **self.readings(self.x)}

    def step(self, codes, dt):
        """Send ``codes = (valve1, valve2)`` now, advance ``dt`` [s]; returns the readings.

        A command still in its dead time keeps acting across step boundaries as it would
        in :meth:`simulate` (commands are kept with their send times).
        """
        codes = (int(codes[0]), int(codes[1]))
        if not set(codes) <= {-1, 0, 1} or not dt > 0:
            raise ValueError("codes must be -1, 0 or +1 and dt > 0")
        if self._sent_t and self.t - self._sent_t[-1] < 1e-12:
            self._sent_codes[-1] = codes   # a second command at the same time replaces it
        else:
            self._sent_t.append(self.t)
            self._sent_codes.append(codes)
        self.x, _ = self._integrate(self.x, self.t, self.t + dt,
                                    (self._sent_t, self._sent_codes))
        self.t += dt
        return {"t_s": self.t, **self.readings(self.x)}


def write_trace_csv(path, experiments):
    """Write ``{name: columns}`` (:meth:`IndependentPlant.simulate` output) as the trace
    CSV that ``pam diagnose`` reads (header :data:`TRACE_HEADER`)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRACE_HEADER)
        for name, cols in experiments.items():
            for j in range(len(cols["t_s"])):
                w.writerow([name, f"{cols['t_s'][j]:.10g}", int(cols["valve1"][j]),
                            int(cols["valve2"][j])]
                           + [f"{cols[s][j]:.10g}" for s in NOISE_SIGNALS])


#: the header of a steady-state table (``pam diagnose`` reads it as one)
STEADY_HEADER = ["t_open_s", "p1_initial_kpa", "p2_initial_kpa", "p1_final_kpa",
                 "p2_final_kpa", "k2_final_percent", "theta_final_deg"]


def write_rest_table(path, plant, t_opens, settle_s=2.0, noise=(0.02, 0.5, 0.02),
                     p_initial_kpa=548.0, p_initial_spread_kpa=3.0, seed=0):
    """Write the steady-state table of exhaust pulses of muscle 2 as this plant makes it:
    each row from rest at 0 deg with initial pressures ``p_initial_kpa`` (+- a normal
    spread), muscle 2's valve open for its ``t_open_s``, the rest state read ``settle_s``
    after the valve closed (the plant's own dynamics: its friction holds the arm where it
    stops). ``noise``: standard deviations of theta [deg], the pressures [kPa] and k2 [%]
    readings. Returns the rows."""
    rng = np.random.default_rng(seed)
    r = plant.ref
    rows = []
    for t_open in t_opens:
        p1, p2 = p_initial_kpa + rng.normal(0, p_initial_spread_kpa, 2)
        out = plant.simulate([0.0, t_open], [0, 0], [-1, 0], t_open + settle_s, dt_out=0.01,
                             x0={"theta_deg": 0.0, "p1_kpa": p1, "p2_kpa": p2})
        theta = out["theta_deg"][-1]
        k2 = r.k0 + r.dk0 + r.r * math.radians(theta) / r.l0
        rows.append([t_open, p1, p2, out["p1_kpa"][-1] + rng.normal(0, noise[1]),
                     out["p2_kpa"][-1] + rng.normal(0, noise[1]),
                     100 * k2 + rng.normal(0, noise[2]), theta + rng.normal(0, noise[0])])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(STEADY_HEADER)
        w.writerows([[f"{v:.6g}" for v in row] for row in rows])
    return rows
