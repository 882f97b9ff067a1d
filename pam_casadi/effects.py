"""Unmodelled effects of the real plant, each off by default, switched into the same model.

Every effect is a set of parameters of the one CasADi model (:mod:`pam_casadi.params`), so
a fit can free them like any other: ``valve_delay`` moves the valve switches of a simulation
(:func:`pam_casadi.simulate.trace_function` keeps it differentiable), ``sensor_offset``
adds to the pressures the outputs report, ``hysteresis`` (a rate-independent Dahl force
hysteresis in contraction) and ``force_hysteresis`` (the same states driven by the pressure:
a static branch difference of loading against unloading) switch the model to its 6-state
variant and ``thermal`` (the air's heat
exchange with the walls) to its 8-state variant, ``supply_line`` (the supply line's
pressure a state) to its line variant.

Each entry: name -> (description, value units, the parameters it sets, plausible range).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import PamError
from .params import SPEC_BY_NAME, ParameterSet


@dataclass(frozen=True)
class Effect:
    """One unmodelled effect: the parameters its values set, in which units, and the
    magnitudes a random draw takes.

    Attributes
    ----------
    name, description : str
    units : str
        Units of the values, comma-separated per value.
    params : tuple of str
        Parameter-vector names set by the values, in order.
    plausible : (float, float)
        Range of the first value for random draws.
    n_values : int
        Most values the effect takes.
    to_si : float or tuple of float
        Factor from each value's unit to its parameter's SI unit.
    """

    name: str
    description: str
    units: str
    params: tuple[str, ...]           # parameter-vector names set by the values (in order)
    plausible: tuple[float, float]    # (low, high) of the first value, for random draws
    n_values: int = 1
    #: factor from the value's unit to the parameter's SI unit (kPa -> Pa: 1e3), or one
    #: per value
    to_si: float | tuple[float, ...] = 1.0

    def changes(self, values: Sequence[float]) -> dict[str, float]:
        """Parameter-vector changes for ``values`` (in :attr:`units`), checked against each
        parameter's physical range (:data:`pam_casadi.params.SPECS` bounds).

        A second value left out repeats the first where both are of one kind (the two
        sensor offsets), and takes its "off" value otherwise (no pressure dependence of
        the force scale; the hysteresis keeps its nominal build-up width).
        ``force_hysteresis`` also switches the hysteresis states to the pressure.
        """
        values = list(values)
        if self.name == "sensor_offset" and len(values) == 1:
            values = values * 2
        out: dict[str, float] = {}
        factors = (self.to_si if isinstance(self.to_si, tuple)
                   else (self.to_si,) * len(self.params))
        for p, value, f in zip(self.params, values, factors):
            v = float(value) * f
            lo, hi = SPEC_BY_NAME[p].bounds
            if not (np.isfinite(v) and lo <= v <= hi):
                raise PamError(f"effect {self.name}: {p} = {v:g} {SPEC_BY_NAME[p].unit} is "
                               f"outside its physical range [{lo:g}, {hi:g}]")
            out[p] = v
        if self.name == "force_scale" and len(values) == 1:
            out["force_scale_per_mpa"] = 0.0
        if self.name == "force_hysteresis":
            out["hysteresis_pressure_driven"] = 1.0
        return out


EFFECTS = {e.name: e for e in [
    Effect("dead_volume", "tube and fitting volume added to each muscle", "m3",
           ("dead_volume_m3",), (2e-5, 1.5e-4)),
    Effect("valve_delay", "transport delay of the valve commands", "s", ("valve_delay_s",),
           (0.005, 0.04)),
    Effect("coulomb_friction", "joint friction torque, smooth sign", "N m", ("friction_nm",),
           (0.5, 2.5)),
    Effect("polytropic", "pressure-dynamics exponent between 1 (isothermal) and 1.4", "-",
           ("polytropic_n",), (1.1, 1.4)),
    Effect("leakage", "leak orifice from each muscle to the atmosphere", "m3/(s Pa)",
           ("leak_C_m3_per_s_pa",), (5e-12, 2e-11)),
    Effect("mounting_asymmetry", "offset between the muscles' initial contractions", "-",
           ("k0_offset",), (-0.02, 0.02)),
    Effect("force_scale", "pressure-dependent scaling of the static force, "
           "s0 + s1 p[MPa] (values: s0[,s1])", "-, 1/MPa",
           ("force_scale", "force_scale_per_mpa"), (0.85, 1.15), 2),
    Effect("supply_droop", "supply pressure sagging per filling valve", "kPa",
           ("supply_droop_pa",), (10.0, 60.0), to_si=1e3),
    Effect("sensor_offset", "pressure sensor offsets (values: p1[,p2])", "kPa",
           ("p1_sensor_offset_pa", "p2_sensor_offset_pa"), (5.0, 15.0), 2, to_si=1e3),
    Effect("hysteresis", "rate-independent force hysteresis in the muscles, Dahl model "
           "(values: amplitude[,width]: force [N], contraction change of build-up [-])",
           "N, -", ("hysteresis_n", "hysteresis_width"), (10.0, 40.0), 2),
    # the second round, after the ten above (pam_app.trials keeps their order)
    Effect("thermal", "air temperature of each muscle a state, heat exchange with the walls "
           "of time constant tau (nearly adiabatic while a valve flows fast)", "s",
           ("heat_time_s",), (0.2, 1.5)),
    Effect("damping_asymmetry", "damping while a muscle extends relative to contracting "
           "(filling/exhausting asymmetry): R -> R (1 + f) for dk/dt < 0", "-",
           ("R_exhaust_factor",), (0.5, 3.0)),
    # the third round, after the second (pam_app.trials keeps their order)
    Effect("passive_elasticity", "the rubber bladder's own stiffness E (neo-Hookean tube "
           "on the braid): pressure-independent force -E dW/dk, pulling below the rest "
           "length, opposing contraction above it", "N", ("bladder_stiffness_n",),
           (10.0, 40.0)),
    Effect("force_hysteresis", "static branch difference of each muscle's force, loading "
           "(filled) against unloading (exhausted): the hysteresis states driven by the "
           "pressure, z -> +-H (a Bouc-Wen law in p, Dahl's by default; values: H [N][, "
           "the build-up width [kPa], nominal 20 kPa[, the reversal shape beta, 1 = "
           "Dahl]])", "N, kPa, -",
           ("hysteresis_n", "hysteresis_p_width_pa", "hysteresis_beta"), (5.0, 25.0), 3,
           to_si=(1.0, 1e3, 1.0)),
    Effect("supply_line", "supply line with its own volume, fed through an ISO 6358 inlet "
           "restriction (values: settled droop with one choked filling valve [kPa], line "
           "volume [l][, the inlet's subsonic index (0.5 orifice, 1 laminar)])", "kPa, l, -",
           ("supply_line_droop_pa", "supply_line_volume_m3", "supply_line_index_m"),
           (10.0, 60.0), 3, to_si=(1e3, 1e-3, 1.0)),
    # the fifth round, after the fourth (pam_app.trials keeps their order)
    Effect("stribeck_friction", "joint friction with a Stribeck excess at low speed, "
           "(T_c + T_b exp(-|w| / 0.1 rad/s)) tanh(w / w_f) (values: sliding level T_c "
           "[N m][, excess T_b [N m][, the sign's width w_f [rad/s]]])", "N m, N m, rad/s",
           ("friction_nm", "friction_breakaway_nm", "friction_speed_rad_s"), (0.5, 2.5), 3),
]}


def draw(name: str, rng: np.random.Generator) -> list[float]:
    """Values of effect ``name`` at a random, physically plausible magnitude.

    Each is uniform over the effect's ``plausible`` range; signed effects get a random
    sign. ``force_scale`` draws its pressure dependence s1 (0.2-0.4 per MPa, either sign)
    with s0 = 1 - 0.3 s1 (the scale is 1 near 300 kPa: a pure pressure dependence, the
    paper's suspicion); ``sensor_offset`` draws both sensors' offsets independently;
    ``supply_line`` its volume uniform in 0.1-1 l; ``stribeck_friction`` its excess
    0.2-1 times the sliding level and its sign's width uniform in 0.01-0.05 rad/s.
    """
    eff = EFFECTS[name]
    lo, hi = eff.plausible
    if name == "force_scale":
        s1 = rng.choice([-1, 1]) * rng.uniform(0.2, 0.4)
        return [float(1 - 0.3 * s1), float(s1)]
    if name == "sensor_offset":
        return [float(rng.choice([-1, 1]) * rng.uniform(lo, hi)) for _ in range(2)]
    if name == "mounting_asymmetry":
        return [float(rng.choice([-1, 1]) * rng.uniform(0.005, hi))]
    if name == "supply_line":
        return [float(rng.uniform(lo, hi)), float(rng.uniform(0.1, 1.0))]
    if name == "stribeck_friction":
        t_c = float(rng.uniform(lo, hi))
        return [t_c, t_c * float(rng.uniform(0.2, 1.0)), float(rng.uniform(0.01, 0.05))]
    return [float(rng.uniform(lo, hi))]


def key_quantities(name: str, values: Sequence[float]) -> list[float]:
    """The quantities a diagnosis must recover: each effect's departure from "off"
    (n - 1 for the polytropic exponent, the pressure slope s1 for the force scale)."""
    if name == "polytropic":
        return [values[0] - 1.0]
    if name == "force_scale":
        return [values[1] if len(values) > 1 else 0.0]
    if name == "sensor_offset":
        return [values[0], values[1] if len(values) > 1 else values[0]]
    return [values[0]]


def parse_effect(spec: str) -> tuple[str, list[float]]:
    """``NAME=VALUE[,VALUE]`` -> (name, [values]); errors name the known effects."""
    if "=" not in spec:
        raise PamError(f"--effect '{spec}': write NAME=VALUE[,VALUE]; effects: "
                       + ", ".join(EFFECTS))
    name, vals = spec.split("=", 1)
    name = name.strip()
    if name not in EFFECTS:
        raise PamError(f"unknown effect '{name}'; known: {', '.join(EFFECTS)}")
    try:
        values = [float(v) for v in vals.split(",") if v.strip()]
    except ValueError:
        raise PamError(f"--effect {name}: '{vals}' is not a number list") from None
    eff = EFFECTS[name]
    if not values or len(values) > eff.n_values:
        raise PamError(f"--effect {name} takes 1 to {eff.n_values} value(s) [{eff.units}]")
    if not all(np.isfinite(values)):
        raise PamError(f"--effect {name}: values must be finite")
    eff.changes(values)  # physically impossible values are refused here, where they enter
    return name, values


@dataclass
class PlantEffects:
    """The effects switched on in a synthetic plant, and how they change a simulation."""

    values: dict[str, list[float]]   # name -> list of values

    def __post_init__(self) -> None:
        for name, vals in self.values.items():
            if name not in EFFECTS:
                raise PamError(f"unknown effect '{name}'; known: {', '.join(EFFECTS)}")
            EFFECTS[name].changes(vals)  # refuses physically impossible values

    def apply_to(self, params: ParameterSet) -> ParameterSet:
        """Parameter set with the parameter-type effects switched on."""
        changes: dict[str, float] = {}
        for name, vals in self.values.items():
            changes.update(EFFECTS[name].changes(vals))
        return params.replace(**changes) if changes else params

    @property
    def needs_hysteresis_states(self) -> bool:
        """Whether the plant must be simulated with the 6-state hysteresis variant."""
        return "hysteresis" in self.values or "force_hysteresis" in self.values

    @property
    def needs_line_states(self) -> bool:
        """Whether the plant must be simulated with the supply-line variant."""
        return "supply_line" in self.values

    @property
    def needs_thermal_states(self) -> bool:
        """Whether the plant must be simulated with the 8-state thermal variant."""
        return "thermal" in self.values
