"""The one named parameter set: name, unit, nominal value and source, in one table.

Every model function takes the parameters as one symbolic vector built from this table
(:meth:`ParameterSet.symbols`), so identification can free any subset by name. Values are
SI inside the code; the JSON file (``pam params --json``) uses the keys the project agreed
on, where pressures are in kPa and the polynomials are lists/objects.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from . import force as force_mod
from . import force_laws
from ._typing import FloatArray
from .errors import DataError, InputError
from .paths import data_file
from .results import JsonResult
from .volume import D0_M, VolumeGeometry, braid_angle_from_datasheet

if TYPE_CHECKING:
    from .data import Columns


@dataclass(frozen=True)
class ParamSpec:
    """One row of the parameter table.

    Attributes
    ----------
    name : str
        Key in the symbolic vector (SI units).
    unit : str
        Unit of the value in the vector.
    description : str
        What it is.
    source : str
        Where its nominal value comes from.
    bounds : (float, float)
        Physical range of the value (a fit's bounds, the effects' checks).
    """

    name: str
    unit: str
    description: str
    source: str
    bounds: tuple[float, float] = (-np.inf, np.inf)


_VOLUME_NAMES = ["V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3"]

SPECS = [
    ParamSpec("l0_m", "m", "rest length of each muscle", "paper Table 2", (0.05, 1.0)),
    ParamSpec("k0", "-", "initial contraction of both muscles (fraction)", "paper Table 2 (10.8 %)",
              (0.0, 0.25)),
    ParamSpec("k0_offset", "-", "muscle 2's initial contraction minus muscle 1's "
              "(mounting asymmetry)", "0: the paper assumes symmetric mounting", (-0.05, 0.05)),
    ParamSpec("J_kgm2", "kg m2", "moment of inertia of arm and load", "paper Table 2",
              (1e-3, 10.0)),
    ParamSpec("r_m", "m", "chain-gear radius (lever of each muscle force)",
              "least squares of k2 - k0 = r theta / l0 over paper Table 4", (0.005, 0.1)),
    ParamSpec("R_m2s", "m2 s", "damping coefficient of eq. (5), F_D = -R P dk/dt",
              "paper Table 2", (0.0, 0.01)),
    ParamSpec("C_m3_per_s_pa", "m3/(s Pa)", "effective sonic conductance of each valve",
              "Matrix 821 datasheet 2.6167e-9; calibrated preset: fitted to Table 4's p2 column",
              (1e-12, 1e-7)),
    ParamSpec("b_critical", "-", "critical pressure ratio of each valve",
              "Matrix 821 datasheet / paper Table 2 (0.433)", (0.05, 0.95)),
    ParamSpec("K_S_N", "N", "linear spring added to each muscle's static force, "
              "K_S (k0 - k), N per unit contraction",
              "0 in the datasheet preset; calibrated preset: fitted to Table 4's angle column",
              (-5e3, 2e4)),
    ParamSpec("force_scale", "-", "scale of the static force surface (1 = datasheet)",
              "1: the datasheet surface", (0.3, 2.0)),
    ParamSpec("force_scale_per_mpa", "1/MPa", "pressure-dependent part of the force scale, "
              "F_S = (force_scale + force_scale_per_mpa p[MPa]) F(k, p) + K_S (k0 - k)",
              "0: the datasheet surface", (-1.0, 1.0)),
    ParamSpec("T0_K", "K", "reference temperature of the normal flow", "ISO 6358 (20 degC)",
              (200.0, 400.0)),
    ParamSpec("T1_K", "K", "upstream air temperature (isothermal model)", "room temperature",
              (200.0, 400.0)),
    ParamSpec("p_supply_pa", "Pa", "absolute supply pressure",
              "600 kPa gauge: the MAS-20's maximum operating pressure (not in the paper)",
              (2e5, 1.2e6)),
    ParamSpec("p_atm_pa", "Pa", "atmospheric pressure (exhaust and normal-flow reference)",
              "standard atmosphere", (5e4, 1.2e5)),
    ParamSpec("polytropic_n", "-", "polytropic exponent of the pressure dynamics",
              "1: isothermal, eq. (7)-(8)", (1.0, 1.67)),
    ParamSpec("dead_volume_m3", "m3", "tube and fitting volume added to each muscle", "0",
              (0.0, 2e-3)),
    ParamSpec("friction_nm", "N m", "Coulomb friction torque of the joint (smooth sign)",
              "0: the paper neglects friction", (0.0, 20.0)),
    ParamSpec("friction_speed_rad_s", "rad/s", "speed scale of the friction's smooth sign, "
              "T_f = friction_nm tanh(omega / friction_speed) (the presliding range; bounded "
              "below so the arm at rest stays non-stiff: J w_f / T_f > 0.1 ms up to 5 N m)",
              "0.05 rad/s", (5e-3, 1.0)),
    ParamSpec("leak_C_m3_per_s_pa", "m3/(s Pa)", "sonic conductance of a leak from each "
              "muscle to the atmosphere (always open)", "0: no leak", (0.0, 1e-9)),
    ParamSpec("supply_droop_pa", "Pa", "drop of the supply pressure per filling valve "
              "(p_supply - droop (fill1 + fill2))", "0: stiff supply", (0.0, 2e5)),
    ParamSpec("load_torque_nm", "N m", "external load torque T_L of eq. (14)",
              "0: horizontal arm, no load", (-50.0, 50.0)),
    ParamSpec("valve_delay_s", "s", "transport delay from a valve command to the valve "
              "moving (both valves)", "0: the paper's valves switch at once", (0.0, 0.2)),
    ParamSpec("valve1_flow_scale", "-", "scale of valve 1's flow (its conductance relative to "
              "C_m3_per_s_pa): q1 -> valve1_flow_scale q1, eq. (6)",
              "1: both valves as the datasheet", (0.2, 5.0)),
    ParamSpec("valve2_flow_scale", "-", "scale of valve 2's flow (its conductance relative to "
              "C_m3_per_s_pa): q2 -> valve2_flow_scale q2, eq. (6)",
              "1: both valves as the datasheet", (0.2, 5.0)),
    ParamSpec("p1_sensor_offset_pa", "Pa", "offset of muscle 1's pressure sensor "
              "(reads p1 + offset)", "0: ideal sensor", (-5e4, 5e4)),
    ParamSpec("p2_sensor_offset_pa", "Pa", "offset of muscle 2's pressure sensor",
              "0: ideal sensor", (-5e4, 5e4)),
    ParamSpec("hysteresis_n", "N", "amplitude of the rate-independent force hysteresis of "
              "each muscle (Dahl model; used by the hysteresis model variant only)",
              "0: the paper's model has none", (0.0, 300.0)),
    ParamSpec("hysteresis_width", "-", "contraction change over which the hysteresis force "
              "builds up after a reversal (Dahl model)", "0.002 (0.2 % contraction)",
              (1e-4, 0.05)),
    ParamSpec("force_law_braid", "-", "static force law: 0 = eq. (3) polynomial, 1 = braid "
              "law (JSON key force_law: 'polynomial' / 'braid'; see pam_casadi.force_laws)",
              "0 (polynomial) in the datasheet and calibrated presets"),
    ParamSpec("braid_alpha0_rad", "rad", "braid law: rest braid angle",
              "datasheet F(0, p); measured preset: fitted to data/festo20_plateaus.csv",
              (0.2, 0.9)),
    ParamSpec("braid_mu", "-", "braid law: contraction gain (Tondu-Lopez epsilon)",
              "1 (ideal braid); measured preset: fitted", (0.5, 2.0)),
    ParamSpec("braid_K_el_N", "N", "braid law: passive elastic force per unit contraction",
              "0 (ideal braid); measured preset: fitted", (-2e4, 2e4)),
    ParamSpec("braid_p_th_pa", "Pa", "braid law: threshold pressure before the braid "
              "carries load", "0 (ideal braid); measured preset: fitted", (-2e5, 3e5)),
    ParamSpec("braid_l_end_m", "m", "braid law: length near the end caps that does not "
              "work, force x (1 - l_end / L0)", "0 (ideal braid); measured preset: fitted",
              (-0.05, 0.08)),
    ParamSpec("braid_g_per_mpa", "1/MPa", "braid law: pressure-dependent correction, "
              "force x (1 + g p[MPa])", "0 (ideal braid); measured preset: fitted", (-1.0, 1.0)),
] + [
    ParamSpec(n, "m3", f"coefficient {c} of V = a k^3 + b k^2 + c k + d, eq. (9)",
              "ideal braid geometry, D0 = 20 mm, l0, braid angle from datasheet F(0, p)")
    for n, c in zip(_VOLUME_NAMES, "abcd")
] + [
    ParamSpec(n, f"N/kPa^{j}", f"coefficient of k^{i} p^{j} in eq. (3) (k fraction, p kPa gauge)",
              "least squares on the FESTO datasheet points")
    for n, (i, j) in zip(force_mod.COEFFICIENT_NAMES, force_mod.EXPONENTS)
] + [
    ParamSpec("F_min_n", "N", "lower limit of the static force approximator", "paper (0 N)"),
    ParamSpec("F_max_n", "N", "upper limit of the static force approximator", "paper (1200 N)"),
]
#: Amplitude-dependent damper, appended so every earlier index stays.
SPECS += [
    ParamSpec("R_quad_m2s2", "m2 s2", "quadratic (velocity-squared) damping of each muscle, "
              "F_D = -P (R dk/dt + R_quad |dk/dt| dk/dt): the turbulent pressure loss of "
              "the air the braid pushes through its port and fittings",
              "0: the paper's linear eq. (5)", (0.0, 1.0)),
    ParamSpec("R_exhaust_factor", "-", "damping while the muscle extends (dk/dt < 0, its "
              "volume grows: exhausting side) relative to contracting: R -> R (1 + f) for "
              "dk/dt < 0 (filling/exhausting asymmetry, paper Figs. 17-18)",
              "0: symmetric, eq. (5)", (-0.9, 10.0)),
    # the valve's flow form, appended likewise
    ParamSpec("subsonic_index_m", "-", "subsonic index m of the valves' flow function, "
              "phi = [1 - ((r - b)/(1 - b))^2]^m (ISO 6358-2:2013; pam_casadi.valve)",
              "0.5: ISO 6358-1 and the paper's eq. (6)", (0.2, 2.0)),
    # the air's heat exchange, appended likewise
    ParamSpec("heat_time_s", "s", "time constant of the heat exchange between each "
              "muscle's air and its walls, Q = m c_v (T_w - T) / tau (used by the thermal "
              "model variant only; the other variants are isothermal, or polytropic_n)",
              "0.5 s (not used by the paper's isothermal model)", (0.005, 100.0)),
    # the bladder's own stiffness, likewise
    ParamSpec("bladder_stiffness_n", "N", "passive elasticity: the rubber bladder's own "
              "stiffness E = pi D0 t G of a neo-Hookean tube on the braid's geometry, "
              "force -E dW/dk (pam_casadi.muscle.bladder_force)",
              "0: the force law carries the bladder it was fitted with", (0.0, 500.0)),
    ParamSpec("hysteresis_pressure_driven", "-", "what drives the hysteresis states: 0 = the "
              "muscle's contraction (Dahl in k, candidate hysteresis), 1 = its pressure (a "
              "branch difference of loading vs unloading, candidate force_hysteresis)",
              "0 (contraction)", (0.0, 1.0)),
    ParamSpec("hysteresis_p_width_pa", "Pa", "pressure change over which the pressure-driven "
              "hysteresis force builds up after a reversal (Dahl model in p)",
              "20 kPa", (1e3, 2e5)),
    ParamSpec("supply_line_volume_m3", "m3", "volume of the supply line between its inlet "
              "restriction and the filling valves (used by the line model variant only)",
              "0.5 l (not used by the paper's model)", (1e-4, 5e-3)),
    ParamSpec("supply_line_droop_pa", "Pa", "the supply line's settled sag below the source "
              "with one choked filling valve open: it sets the line's ISO 6358 inlet "
              "(used by the line model variant only; bounded below so the line's time "
              "constant stays above milliseconds)", "20 kPa", (2e3, 2e5)),
    ParamSpec("friction_breakaway_nm", "N m", "Stribeck excess of the joint's friction at "
              "rest over its sliding level: T_f = (friction_nm + T_b exp(-|omega| / "
              "omega_s)) tanh(omega / friction_speed) (the Tustin form)",
              "0: Coulomb friction only", (0.0, 20.0)),
    ParamSpec("friction_stribeck_speed_rad_s", "rad/s", "speed omega_s over which the "
              "Stribeck excess decays", "0.1 rad/s", (0.01, 2.0)),
    ParamSpec("supply_line_index_m", "-", "subsonic index m of the supply line's inlet "
              "restriction, phi = [1 - ((r - b)/(1 - b))^2]^m (ISO 6358-2): 0.5 an orifice, "
              "1 a flow proportional to the sag near the source (a laminar line, a "
              "regulator's linear droop; used by the line model variant only)",
              "0.5: an ISO 6358-1 orifice", (0.3, 1.5)),
    # the hysteresis' reversal shape (a Maxwell-slip plant's branches start
    # elastic after a reversal, not at Dahl's doubled slope)
    ParamSpec("hysteresis_beta", "-", "reversal shape of the hysteresis law, Bouc-Wen beta "
              "with gamma = 1 - beta and exponent 1: slope (1 + (2 beta - 1) |z| / H) H / "
              "width right after a reversal at |z| = H, (1 - |z| / H) H / width while "
              "loading; 1 = Dahl (twice the slope after a reversal), 0.5 = elastic until "
              "z = 0; within [0.25, 1]: [-H, H] is invariant for every beta >= 0, but the "
              "smooth |rate| lets the force creep past H at slow rates, where above 1 it "
              "runs away (no saturation) and below 0.5 it does once past H / (1 - 2 beta)",
              "1: Dahl", (0.25, 1.0)),
]
NAMES = [s.name for s in SPECS]
SPEC_BY_NAME = {s.name: s for s in SPECS}

#: The keys of the JSON parameter file that map one-to-one onto a vector entry.
_JSON_SCALARS = {
    "force_scale": "force_scale", "force_scale_per_mpa": "force_scale_per_mpa",
    "l0_m": "l0_m", "k0": "k0", "k0_offset": "k0_offset", "J_kgm2": "J_kgm2", "r_m": "r_m",
    "R_m2s": "R_m2s", "C_m3_per_s_pa": "C_m3_per_s_pa", "K_S_N": "K_S_N",
    "b_critical": "b_critical", "T0_K": "T0_K", "T1_K": "T1_K",
    "polytropic_n": "polytropic_n", "dead_volume_m3": "dead_volume_m3",
    "load_torque_nm": "load_torque_nm", "friction_nm": "friction_nm",
    "friction_speed_rad_s": "friction_speed_rad_s", "leak_C_m3_per_s_pa": "leak_C_m3_per_s_pa",
    "supply_droop_pa": "supply_droop_pa", "valve_delay_s": "valve_delay_s",
    "valve1_flow_scale": "valve1_flow_scale", "valve2_flow_scale": "valve2_flow_scale",
    "p1_sensor_offset_pa": "p1_sensor_offset_pa", "p2_sensor_offset_pa": "p2_sensor_offset_pa",
    "hysteresis_n": "hysteresis_n", "hysteresis_width": "hysteresis_width",
    "braid_alpha0_rad": "braid_alpha0_rad", "braid_mu": "braid_mu",
    "braid_K_el_N": "braid_K_el_N", "braid_l_end_m": "braid_l_end_m",
    "braid_g_per_mpa": "braid_g_per_mpa",
    "R_quad_m2s2": "R_quad_m2s2", "R_exhaust_factor": "R_exhaust_factor",
    "subsonic_index_m": "subsonic_index_m", "heat_time_s": "heat_time_s",
    "bladder_stiffness_n": "bladder_stiffness_n",
    "hysteresis_pressure_driven": "hysteresis_pressure_driven",
    "hysteresis_p_width_pa": "hysteresis_p_width_pa",
    "supply_line_volume_m3": "supply_line_volume_m3",
    "supply_line_droop_pa": "supply_line_droop_pa",
    "friction_breakaway_nm": "friction_breakaway_nm",
    "friction_stribeck_speed_rad_s": "friction_stribeck_speed_rad_s",
    "supply_line_index_m": "supply_line_index_m",
    "hysteresis_beta": "hysteresis_beta",
}
_JSON_KPA = {"p_supply_kpa": "p_supply_pa", "p_atm_kpa": "p_atm_pa"}
REQUIRED_JSON_KEYS = (list(_JSON_SCALARS) + list(_JSON_KPA)
                      + ["volume_poly_m3", "force_poly", "force_limits_n"])
_OPTIONAL_JSON_KEYS = {"k0_offset", "dead_volume_m3", "load_torque_nm", "force_scale",
                       "force_scale_per_mpa", "friction_nm", "friction_speed_rad_s",
                       "leak_C_m3_per_s_pa", "supply_droop_pa", "valve_delay_s",
                       "valve1_flow_scale", "valve2_flow_scale",
                       "p1_sensor_offset_pa", "p2_sensor_offset_pa", "hysteresis_n",
                       "hysteresis_width", "braid_alpha0_rad", "braid_mu", "braid_K_el_N",
                       "braid_l_end_m", "braid_g_per_mpa", "R_quad_m2s2",
                       "R_exhaust_factor", "subsonic_index_m", "heat_time_s",
                       "bladder_stiffness_n", "hysteresis_pressure_driven",
                       "hysteresis_p_width_pa", "supply_line_volume_m3",
                       "supply_line_droop_pa", "friction_breakaway_nm",
                       "friction_stribeck_speed_rad_s", "supply_line_index_m",
                       "hysteresis_beta"}
#: keys of the force-law choice (optional; without them the file means eq. (3))
_FORCE_LAW_KEYS = ("force_law", "braid_p_th_kpa")
_OPTIONAL_DEFAULTS = {"force_scale": 1.0, "friction_speed_rad_s": 0.05,
                      "valve1_flow_scale": 1.0, "valve2_flow_scale": 1.0,
                      "hysteresis_width": 0.002, "braid_alpha0_rad": 0.4398,
                      "braid_mu": 1.0, "subsonic_index_m": 0.5, "heat_time_s": 0.5,
                      "hysteresis_p_width_pa": 2e4, "supply_line_volume_m3": 5e-4,
                      "supply_line_droop_pa": 2e4, "friction_stribeck_speed_rad_s": 0.1,
                      "supply_line_index_m": 0.5, "hysteresis_beta": 1.0}

#: Experiment settings of the paper (not model parameters).
P0_KPA = 548.0  # initial gauge pressure of both muscles, Table 2
PAPER_F0_N = 695.8  # initial force, Table 2


@dataclass
class ParameterSet(JsonResult):
    """Values of every parameter in :data:`SPECS`, SI, in vector order.

    Attributes
    ----------
    values : dict
        Name -> float.
    meta : dict
        Anything else carried along in the JSON file (fit reports, provenance).
    """

    values: dict[str, float]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [n for n in NAMES if n not in self.values]
        if missing:
            raise KeyError(f"parameter set lacks {missing}")

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def vector(self) -> FloatArray:
        """Values as a numpy vector in :data:`NAMES` order."""
        return np.array([self.values[n] for n in NAMES], dtype=float)

    def replace(self, **changes: float) -> ParameterSet:
        """A copy with some values changed (by vector name)."""
        unknown = set(changes) - set(NAMES)
        if unknown:
            raise KeyError(f"unknown parameter(s) {sorted(unknown)}; known: {NAMES}")
        vals = dict(self.values)
        vals.update({k: float(v) for k, v in changes.items()})
        return ParameterSet(vals, dict(self.meta))

    def scale_of(self, name: str) -> float:
        """Typical magnitude of a parameter, for scaling fits: |value|, else its bounds."""
        v = abs(self.values[name])
        if v > 0:
            return v
        lo, hi = SPEC_BY_NAME[name].bounds
        span = max(abs(x) for x in (lo, hi) if np.isfinite(x)) if np.isfinite([lo, hi]).any() \
            else 1.0
        return 0.1 * span

    def force_coefficients(self) -> list[float]:
        """The 21 coefficients of eq. (3), :data:`pam_casadi.force.COEFFICIENT_NAMES` order."""
        return [self.values[n] for n in force_mod.COEFFICIENT_NAMES]

    def volume_coefficients(self) -> list[float]:
        """``[a, b, c, d]`` of the volume cubic, eq. (9) [m3]."""
        return [self.values[n] for n in _VOLUME_NAMES]

    # -- JSON ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The parameter file's JSON schema as a dict (kPa where the key says so)."""
        out: dict[str, Any] = {k: self.values[v] for k, v in _JSON_SCALARS.items()}
        out["p_atm_kpa"] = self.values["p_atm_pa"] / 1e3
        out["p_supply_kpa"] = (self.values["p_supply_pa"] - self.values["p_atm_pa"]) / 1e3
        out["volume_poly_m3"] = self.volume_coefficients()
        out["force_poly"] = {
            "k_unit": "fraction", "p_unit": "kPa",
            "coefficients": {n: self.values[n] for n in force_mod.COEFFICIENT_NAMES},
        }
        out["force_limits_n"] = [self.values["F_min_n"], self.values["F_max_n"]]
        out["force_law"] = force_laws.law_name(self)
        out["braid_p_th_kpa"] = self.values["braid_p_th_pa"] / 1e3
        out["units"] = {k: SPEC_BY_NAME[v].unit for k, v in _JSON_SCALARS.items()}
        out["units"].update({k: "kPa (gauge)" if k == "p_supply_kpa" else "kPa (absolute)"
                             for k in _JSON_KPA})
        out["units"]["braid_p_th_kpa"] = "kPa (gauge)"
        out.update({k: v for k, v in self.meta.items() if k not in _FORCE_LAW_KEYS})
        return out

    def save(self, path: Path | str, force: bool = False) -> None:
        """Write the parameter file (:meth:`to_json` with a path); refuse to overwrite an
        existing file unless ``force``."""
        self.to_json(path, force=force)


def symbols() -> tuple[ca.SX, dict[str, ca.SX]]:
    """Symbolic parameter vector and a dict name -> its SX element.

    Returns
    -------
    p : casadi.SX
        Column vector of :data:`NAMES`.
    named : dict
        Name -> scalar SX.
    """
    p = ca.SX.sym("p", len(NAMES))
    return p, {n: p[i] for i, n in enumerate(NAMES)}


def _load_datasheet() -> Columns:
    """The built-in FESTO datasheet points."""
    from .data import load_datasheet
    return load_datasheet(data_file("festo_20mm_datasheet_points.csv"))


def force_fit() -> force_mod.ForceFit:
    """Fit of eq. (3) to the built-in datasheet points (see :mod:`pam_casadi.force`)."""
    ds = _load_datasheet()
    return force_mod.fit_polynomial(ds["contraction"], ds["pressure_kpa"], ds["force_n"])


def volume_geometry(l0_m: float = 0.25) -> VolumeGeometry:
    """Braid geometry of the MAS-20 from the datasheet (see :mod:`pam_casadi.volume`)."""
    ds = _load_datasheet()
    alpha0 = braid_angle_from_datasheet(ds["contraction"], ds["pressure_kpa"], ds["force_n"])
    return VolumeGeometry(l0_m, D0_M, alpha0)


def gear_radius_from_table4(l0_m: float = 0.25, k0: float = 0.108) -> float:
    """Gear radius [m] from Table 4: least squares of ``k2 - k0 = r theta / l0`` (no intercept)."""
    from .data import load_steady_table
    t4 = load_steady_table(data_file("table4_paper_model.csv"))
    theta = np.radians(t4["theta_final_deg"])
    dk = t4["k2_final_percent"] / 100.0 - k0
    return float(l0_m * (dk @ theta) / (theta @ theta))


def datasheet_parameters() -> ParameterSet:
    """Parameters from the paper and datasheets alone, before any calibration."""
    l0, k0 = 0.25, 0.108
    vals = {
        "l0_m": l0, "k0": k0, "k0_offset": 0.0, "J_kgm2": 0.1143,
        "r_m": gear_radius_from_table4(l0, k0), "R_m2s": 0.0007,
        "C_m3_per_s_pa": 2.6167e-9, "b_critical": 0.433, "K_S_N": 0.0,
        "T0_K": 293.15, "T1_K": 293.15, "p_atm_pa": 101325.0,
        "p_supply_pa": 101325.0 + 600e3, "polytropic_n": 1.0, "dead_volume_m3": 0.0,
        "load_torque_nm": 0.0, "F_min_n": 0.0, "F_max_n": 1200.0,
        "force_scale": 1.0, "force_scale_per_mpa": 0.0, "friction_nm": 0.0,
        "friction_speed_rad_s": 0.05, "leak_C_m3_per_s_pa": 0.0, "supply_droop_pa": 0.0,
        "valve_delay_s": 0.0, "valve1_flow_scale": 1.0, "valve2_flow_scale": 1.0,
        "p1_sensor_offset_pa": 0.0, "p2_sensor_offset_pa": 0.0,
        "hysteresis_n": 0.0, "hysteresis_width": 0.002,
        "R_quad_m2s2": 0.0, "R_exhaust_factor": 0.0, "subsonic_index_m": 0.5,
        "heat_time_s": 0.5, "bladder_stiffness_n": 0.0,
        "hysteresis_pressure_driven": 0.0, "hysteresis_p_width_pa": 2e4,
        "supply_line_volume_m3": 5e-4, "supply_line_droop_pa": 2e4,
        "friction_breakaway_nm": 0.0, "friction_stribeck_speed_rad_s": 0.1,
        "supply_line_index_m": 0.5, "hysteresis_beta": 1.0,
    }
    # the braid law, inactive here, at the ideal braid with the datasheet's rest angle
    vals.update({"force_law_braid": 0.0, "braid_mu": 1.0, "braid_K_el_N": 0.0,
                 "braid_p_th_pa": 0.0, "braid_l_end_m": 0.0, "braid_g_per_mpa": 0.0,
                 "braid_alpha0_rad": volume_geometry(l0).alpha0_rad})
    vals.update(zip(_VOLUME_NAMES, volume_geometry(l0).coefficients))
    vals.update(zip(force_mod.COEFFICIENT_NAMES, force_fit().coefficients))
    return ParameterSet({n: float(vals[n]) for n in NAMES}, {"preset": "datasheet"})


CALIBRATION_FILE = "calibration.json"
#: The braid force law fitted to the built-in isometric measurements (data/README.md).
MEASURED_FORCE_FILE = "force_law_measured.json"
PRESETS = ("calibrated", "datasheet", "measured")


def measured_force_parameters(base: ParameterSet | None = None) -> ParameterSet:
    """``base`` (default the datasheet set) with the braid force law measured on real
    20 mm FESTO muscles (``data/force_law_measured.json``, written by
    ``pam identify --force-map data/festo20_plateaus.csv``) selected, and its force limit."""
    base = base or datasheet_parameters()
    with open(data_file(MEASURED_FORCE_FILE)) as f:
        rec = json.load(f)
    out = base.replace(force_law_braid=1.0, **rec["values"])
    out.meta = {"preset": "measured", "force_law_source": {
        "file": "data/" + MEASURED_FORCE_FILE, "source": rec["source"],
        "fitted": sorted(rec["values"])}}
    return out


def measured_start_parameters() -> ParameterSet:
    """The start of ``pam identify --start measured``: the measured braid force law
    (:func:`measured_force_parameters`) on the calibrated set's actuator quantities (the
    valve's effective conductance and the mounting spring fitted to Table 4,
    ``data/calibration.json``) instead of the datasheet's.

    Why not the ``measured`` preset itself: with the datasheet conductance (2.6e-9, 2.2x
    the effective 1.19e-9) muscle 2 exhausts in Table 3's longer openings to below the
    braid law's threshold pressure (77 kPa), where the measured law's passive term
    ``-K_el k`` makes its tension negative; the pull-only floor then leaves both muscles
    slack at rest, the settling torque is flat (zero on an interval of angles) and the
    rest angle's sensitivity (implicit function theorem) does not exist: the first
    Jacobian of the fit fails. With the effective conductance and mounting spring the
    muscles stay taut on every row of Table 3.
    """
    out = measured_force_parameters(default_parameters("calibrated"))
    out.meta = {**out.meta, "preset": "measured-start",
                "actuator_quantities": {"file": "data/" + CALIBRATION_FILE,
                                        "values": ["C_m3_per_s_pa", "K_S_N"]}}
    return out


def default_parameters(preset: str = "calibrated") -> ParameterSet:
    """The nominal parameter set.

    Parameters
    ----------
    preset : {"calibrated", "datasheet", "measured"}
        ``"datasheet"``: paper and datasheet values only. ``"measured"``: the datasheet
        set with the braid force law fitted to measured FESTO muscles (the start of
        ``pam identify``). ``"calibrated"`` (default): the
        same with the effective quantities fitted to Table 4 by ``pam calibrate``, read
        from ``data/calibration.json``.
    """
    base = datasheet_parameters()
    if preset == "datasheet":
        return base
    if preset == "measured":
        return measured_force_parameters(base)
    if preset != "calibrated":
        raise InputError(f"unknown preset {preset!r}: use 'calibrated', 'datasheet' or "
                         "'measured'")
    path = data_file(CALIBRATION_FILE)
    with open(path) as f:
        cal = json.load(f)
    out = base.replace(**cal["values"])
    out.meta = {"preset": "calibrated", "calibration": {
        "file": "data/" + CALIBRATION_FILE, "quantity": cal["quantity"],
        "fitted": sorted(cal["values"])}}
    return out


def _number(path: Path | str, key: str, value: object) -> float:
    """``value`` as a float, or a :class:`DataError` naming the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise DataError(path, f"key '{key}' must be a finite number, got {value!r}")
    return float(value)


def parameters_from_json_dict(d: object, path: Path | str = "<json>") -> ParameterSet:
    """Parse the agreed JSON schema into a :class:`ParameterSet`; errors name the key.

    Long on purpose: one check per key of the file format, each with its own message.
    """
    if not isinstance(d, dict):
        raise DataError(path, "the parameter file must hold one JSON object")
    missing = [k for k in REQUIRED_JSON_KEYS if k not in d and k not in _OPTIONAL_JSON_KEYS]
    if missing:
        raise DataError(path, f"missing key(s) {missing}; write a complete file with "
                        "`pam params --json > FILE` and edit it")
    vals: dict[str, float] = {}
    for k, v in _JSON_SCALARS.items():
        if k in d:
            vals[v] = _number(path, k, d[k])
        else:
            vals[v] = _OPTIONAL_DEFAULTS.get(k, 0.0)
    if "supply_line_index_m" not in d:
        # files from before the line inlet had its own index: it took the valves' (within
        # the inlet index's range)
        vals["supply_line_index_m"] = min(max(vals["subsonic_index_m"], 0.3), 1.5)
    vals["p_atm_pa"] = _number(path, "p_atm_kpa", d["p_atm_kpa"]) * 1e3
    # p_supply_kpa is gauge, like every pressure in the project's files.
    vals["p_supply_pa"] = _number(path, "p_supply_kpa", d["p_supply_kpa"]) * 1e3 + vals["p_atm_pa"]
    vp = d["volume_poly_m3"]
    if not isinstance(vp, list) or len(vp) != 4:
        raise DataError(path, "key 'volume_poly_m3' must be a list [a, b, c, d] (m3)")
    for n, x in zip(_VOLUME_NAMES, vp):
        vals[n] = _number(path, "volume_poly_m3", x)
    fp = d["force_poly"]
    if not isinstance(fp, dict) or not isinstance(fp.get("coefficients"), dict):
        raise DataError(path, "key 'force_poly' must be an object with 'coefficients'")
    if fp.get("k_unit", "fraction") != "fraction" or fp.get("p_unit", "kPa") != "kPa":
        raise DataError(path, "force_poly must use k_unit 'fraction' and p_unit 'kPa'")
    coeffs = fp["coefficients"]
    lacking = [n for n in force_mod.COEFFICIENT_NAMES if n not in coeffs]
    if lacking:
        raise DataError(path, f"force_poly.coefficients lacks {lacking}")
    for n in force_mod.COEFFICIENT_NAMES:
        vals[n] = _number(path, f"force_poly.coefficients.{n}", coeffs[n])
    fl = d["force_limits_n"]
    if not isinstance(fl, list) or len(fl) != 2:
        raise DataError(path, "key 'force_limits_n' must be a list [min, max] (N)")
    vals["F_min_n"], vals["F_max_n"] = (_number(path, "force_limits_n", x) for x in fl)
    law = d.get("force_law", "polynomial")
    if law not in force_laws.LAWS:
        raise DataError(path, f"key 'force_law' must be one of {list(force_laws.LAWS)}, "
                        f"got {law!r}")
    vals["force_law_braid"] = float(force_laws.LAWS.index(law))
    vals["braid_p_th_pa"] = _number(path, "braid_p_th_kpa", d.get("braid_p_th_kpa", 0.0)) * 1e3
    checks = [("l0_m", vals["l0_m"] > 0), ("J_kgm2", vals["J_kgm2"] > 0),
              ("r_m", vals["r_m"] > 0), ("C_m3_per_s_pa", vals["C_m3_per_s_pa"] > 0),
              ("b_critical", 0 < vals["b_critical"] < 1), ("R_m2s", vals["R_m2s"] >= 0),
              ("polytropic_n", 1 <= vals["polytropic_n"] <= 1.67),
              ("p_atm_kpa", vals["p_atm_pa"] > 0),
              ("p_supply_kpa", vals["p_supply_pa"] > vals["p_atm_pa"]),
              ("force_limits_n", vals["F_max_n"] > vals["F_min_n"]),
              ("dead_volume_m3", vals["dead_volume_m3"] >= 0),
              ("valve_delay_s", vals["valve_delay_s"] >= 0),
              ("valve1_flow_scale", vals["valve1_flow_scale"] > 0),
              ("valve2_flow_scale", vals["valve2_flow_scale"] > 0),
              ("hysteresis_n", vals["hysteresis_n"] >= 0),
              ("hysteresis_width", vals["hysteresis_width"] > 0),
              ("T1_K", vals["T1_K"] > 0), ("T0_K", vals["T0_K"] > 0),
              ("subsonic_index_m", 0 < vals["subsonic_index_m"] <= 2),
              ("heat_time_s", vals["heat_time_s"] > 0),
              ("bladder_stiffness_n", vals["bladder_stiffness_n"] >= 0),
              ("hysteresis_pressure_driven", vals["hysteresis_pressure_driven"] in (0.0, 1.0)),
              ("hysteresis_p_width_pa", vals["hysteresis_p_width_pa"] > 0),
              ("supply_line_volume_m3", vals["supply_line_volume_m3"] > 0),
              ("supply_line_droop_pa", 0 < vals["supply_line_droop_pa"]
               < vals["p_supply_pa"] - vals["p_atm_pa"]),
              ("friction_breakaway_nm", vals["friction_breakaway_nm"] >= 0),
              ("friction_stribeck_speed_rad_s", vals["friction_stribeck_speed_rad_s"] > 0),
              ("supply_line_index_m", 0.3 <= vals["supply_line_index_m"] <= 1.5),
              ("hysteresis_beta", 0.25 <= vals["hysteresis_beta"] <= 1)]
    for key, ok in checks:
        if not ok:
            raise DataError(path, f"key '{key}' is out of its physical range")
    known = set(REQUIRED_JSON_KEYS) | {"units"} | set(_FORCE_LAW_KEYS)
    meta = {k: v for k, v in d.items() if k not in known}
    return ParameterSet(vals, meta)


def load_parameters(path: Path | str) -> ParameterSet:
    """Read a parameter JSON file (``--params FILE``), with errors naming the file and key."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError as e:
        raise DataError(path, f"cannot read parameter file: {e.strerror}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise DataError(path, f"not valid JSON: {e.msg} (line {e.lineno}, column {e.colno})") \
            from None
    return parameters_from_json_dict(d, path)
