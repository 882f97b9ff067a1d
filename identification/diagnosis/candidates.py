"""The candidate effects a diagnosis tries: which parameters each frees, where it starts.

Every candidate is an effect of :data:`pam_casadi.effects.EFFECTS`, switched on in the one
model by freeing its parameters (``hysteresis`` and ``force_hysteresis`` also select the
model's 6-state variant, ``thermal`` its 8-state variant, ``supply_line`` its line
variant). Two candidates that free the same parameter with another law (``hysteresis`` in
contraction, ``force_hysteresis`` in pressure; ``coulomb_friction`` and
``stribeck_friction``) exclude each other: once one is selected the other is no longer
tried.
A steady-state table (settled final values after exhaust pulses) cannot show effects that
act only while the arm moves or a valve fills; those are left out of its scope, by name.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pam_casadi.effects import EFFECTS
from pam_casadi.errors import PamError
from pam_casadi.params import ParameterSet


@dataclass(frozen=True)
class Candidate:
    """One effect as the diagnosis fits it.

    Attributes
    ----------
    effect : str
        Name in :data:`pam_casadi.effects.EFFECTS`.
    free : tuple
        Parameter-vector names freed together with the baseline's.
    start : dict
        Start values (SI) of ``free``: small but inside the bounds, so the fit sees a
        gradient even when the true value is zero.
    kinds : tuple
        Data the effect is visible in: ``"traces"``, ``"steady"``, ``"series"``.
    needs : tuple
        Signals without which it cannot be told (any one of them).
    hysteresis : bool
        Whether it needs the model's hysteresis states.
    thermal : bool
        Whether it needs the model's thermal states (the air temperatures).
    scale : dict
        Typical magnitude of each free parameter (the fit's scaling), from the effect's
        plausible range.
    line : bool
        Whether it needs the model's supply-line state.
    other_starts : dict
        Data kind -> further starts of ``free`` (SI, a tuple of dicts) where the fit can
        stop in a local optimum near the first start; the fit with the lowest cost is
        kept.
    switch : dict
        Parameters set, not freed, to switch the model's law for the effect (the
        pressure-driven hysteresis states of ``force_hysteresis``).
    """

    effect: str
    free: tuple[str, ...]
    start: dict[str, float]
    kinds: tuple[str, ...] = ("traces",)
    needs: tuple[str, ...] = ()
    hysteresis: bool = False
    scale: dict[str, float] | None = None
    thermal: bool = False
    switch: dict[str, float] | None = None
    line: bool = False
    other_starts: dict[str, tuple[dict[str, float], ...]] = field(default_factory=dict)

    def effect_values(self, params: ParameterSet) -> list[Any]:
        """The fitted effect in the units ``pam synth --effect`` takes (see EFFECTS)."""
        v = params
        if self.effect == "sensor_offset":
            return [v["p1_sensor_offset_pa"] / 1e3, v["p2_sensor_offset_pa"] / 1e3]
        if self.effect == "supply_droop":
            return [v["supply_droop_pa"] / 1e3]
        if self.effect == "supply_line":
            return [v["supply_line_droop_pa"] / 1e3, v["supply_line_volume_m3"] * 1e3,
                    v["supply_line_index_m"]]
        if self.effect == "hysteresis":
            return [v["hysteresis_n"], v["hysteresis_width"]]
        if self.effect == "force_hysteresis":
            return [v["hysteresis_n"], v["hysteresis_p_width_pa"] / 1e3, v["hysteresis_beta"]]
        return [v[n] for n in EFFECTS[self.effect].params]


PRESSURES = ("p1_kpa", "p2_kpa", "p1_final_kpa", "p2_final_kpa", "pressure_kpa")

CANDIDATES = {c.effect: c for c in [
    Candidate("dead_volume", ("dead_volume_m3",), {"dead_volume_m3": 5e-6},
              ("traces", "steady"), scale={"dead_volume_m3": 5e-5}),
    Candidate("valve_delay", ("valve_delay_s",), {"valve_delay_s": 1e-3},
              scale={"valve_delay_s": 0.02}),
    Candidate("coulomb_friction", ("friction_nm",), {"friction_nm": 0.05},
              scale={"friction_nm": 1.0}),
    Candidate("hysteresis", ("hysteresis_n",), {"hysteresis_n": 2.0}, hysteresis=True,
              scale={"hysteresis_n": 20.0}),
    Candidate("polytropic", ("polytropic_n",), {"polytropic_n": 1.05},
              ("traces", "steady", "series"),
              scale={"polytropic_n": 1.0}),
    Candidate("leakage", ("leak_C_m3_per_s_pa",), {"leak_C_m3_per_s_pa": 5e-13},
              ("traces", "series"), scale={"leak_C_m3_per_s_pa": 1e-11}),
    Candidate("mounting_asymmetry", ("k0_offset",), {"k0_offset": 0.0}, ("traces", "steady"),
              scale={"k0_offset": 0.01}),
    Candidate("force_scale", ("force_scale", "force_scale_per_mpa"),
              {"force_scale": 1.0, "force_scale_per_mpa": 0.0}, ("traces", "steady"),
              scale={"force_scale": 1.0, "force_scale_per_mpa": 0.2}),
    Candidate("supply_droop", ("supply_droop_pa",), {"supply_droop_pa": 1e3},
              scale={"supply_droop_pa": 3e4}),
    Candidate("sensor_offset", ("p1_sensor_offset_pa", "p2_sensor_offset_pa"),
              {"p1_sensor_offset_pa": 0.0, "p2_sensor_offset_pa": 0.0},
              ("traces", "steady", "series"), needs=PRESSURES,
              scale={"p1_sensor_offset_pa": 1e4, "p2_sensor_offset_pa": 1e4}),
    # "off" is the isothermal model: the start is a fast heat exchange (nearly isothermal)
    # on a series a second start at a slow exchange: from the fast one the fit can stop
    # where the air relaxes within the pulse's blind time, a local optimum
    Candidate("thermal", ("heat_time_s",), {"heat_time_s": 0.05}, ("traces", "series"),
              thermal=True, scale={"heat_time_s": 0.5},
              other_starts={"series": ({"heat_time_s": 0.5},)}),
    Candidate("damping_asymmetry", ("R_exhaust_factor",), {"R_exhaust_factor": 0.05},
              scale={"R_exhaust_factor": 1.0}),
    Candidate("passive_elasticity", ("bladder_stiffness_n",), {"bladder_stiffness_n": 1.0},
              ("traces", "steady"), scale={"bladder_stiffness_n": 30.0}),
    # with its build-up width free: a branch that settles within a few kPa and one that
    # needs tens of kPa are the same amplitude seen through another width; and its
    # reversal shape (Bouc-Wen beta, 1 = Dahl): elasto-slip elements start elastic after
    # a reversal, at half Dahl's slope
    Candidate("force_hysteresis", ("hysteresis_n", "hysteresis_p_width_pa", "hysteresis_beta"),
              {"hysteresis_n": 2.0, "hysteresis_p_width_pa": 2e4, "hysteresis_beta": 1.0},
              hysteresis=True,
              scale={"hysteresis_n": 20.0, "hysteresis_p_width_pa": 2e4,
                     "hysteresis_beta": 0.5},
              switch={"hysteresis_pressure_driven": 1.0}),
    # the inlet's index free: an orifice (0.5) and a laminar line or a regulator's linear
    # droop (1) refill the line differently at small sags, which sets the fitted droop
    Candidate("supply_line",
              ("supply_line_droop_pa", "supply_line_volume_m3", "supply_line_index_m"),
              {"supply_line_droop_pa": 5e3, "supply_line_volume_m3": 5e-4,
               "supply_line_index_m": 0.5}, line=True,
              scale={"supply_line_droop_pa": 3e4, "supply_line_volume_m3": 5e-4,
                     "supply_line_index_m": 0.5}),
    # with the sign's width free (the presliding range: a sharper sign than the default
    # 0.05 rad/s); the Stribeck speed stays at its default (0.1 rad/s): with the excess
    # near zero it is undetermined, and a free one would wander to a bound
    Candidate("stribeck_friction",
              ("friction_nm", "friction_breakaway_nm", "friction_speed_rad_s"),
              {"friction_nm": 0.05, "friction_breakaway_nm": 0.05,
               "friction_speed_rad_s": 0.05},
              scale={"friction_nm": 1.0, "friction_breakaway_nm": 1.0,
                     "friction_speed_rad_s": 0.05}),
]}


def scales_of(effects: Iterable[str]) -> dict[str, float]:
    """The fit scales of the parameters of ``effects``."""
    out: dict[str, float] = {}
    for e in effects:
        out.update(CANDIDATES[e].scale or {})
    return out
assert set(CANDIDATES) == set(EFFECTS)


def parse_candidates(spec: str | None) -> list[str]:
    """``--effects`` (comma list, or None for all) -> list of names; unknown names fail."""
    if spec is None or spec.strip() in ("", "all"):
        return list(CANDIDATES)
    names = [s.strip() for s in spec.split(",") if s.strip()]
    unknown = [n for n in names if n not in CANDIDATES]
    if unknown:
        raise PamError(f"--effects: unknown effect(s) {', '.join(unknown)}; known: "
                       + ", ".join(CANDIDATES))
    return list(dict.fromkeys(names))


#: why a steady-state table of exhaust pulses cannot show an effect
STEADY_BLIND = {
    "valve_delay": "a delayed pulse lasts as long, so it ends in the same rest state",
    "coulomb_friction": "acts only while the arm moves, and the table's rest states come "
                        "from the frictionless torque balance (rest='simulated' tests it)",
    "stribeck_friction": "acts only while the arm moves, and the table's rest states come "
                         "from the frictionless torque balance (rest='simulated' tests it)",
    "hysteresis": "its rest state depends on the path, and the table's rest states come "
                  "from the torque balance (rest='simulated' tests it)",
    "leakage": "with a leak there is no rest state to compare: the muscles drain",
    "supply_droop": "acts only while a valve fills; the table's pulses only exhaust",
    "thermal": "the steady-state solver settles isothermal rest states (the air back at the "
               "wall's temperature); the pulse's own heat exchange is not modelled there",
    "damping_asymmetry": "the damper does not act in a rest state",
    "supply_line": "acts only while a valve fills; the table's pulses only exhaust",
    "force_hysteresis": "its rest state depends on the path; on the table's rows both "
                        "pressures fall (muscle 2 exhausted, muscle 1 expanding with its "
                        "valve closed), so both muscles end on the unloading branch and "
                        "equal branch forces cancel in the torque balance "
                        "(rest='simulated' tests it)",
}


_CLAMPED = "the muscle is clamped (isometric): nothing moves"
_NO_FORCE = ("a pressure series reads no force and no angle: the force law does not act "
             "on the air of a clamped muscle")
#: why an isometric pressure series (inlet pulses into a clamped muscle) cannot show an
#: effect, or cannot tell it from the series' baseline
SERIES_BLIND = {
    "dead_volume": "part of the series' baseline: the rig's tubing and fittings are a "
                   "constant of the rig, fitted with its valve and supply",
    "valve_delay": "a delayed pulse lasts as long, and the readings within the sensor's "
                   "blind time after a command (where a delay would show) are left out",
    "coulomb_friction": _CLAMPED, "stribeck_friction": _CLAMPED,
    "damping_asymmetry": _CLAMPED, "hysteresis": _NO_FORCE, "force_hysteresis": _NO_FORCE,
    "force_scale": _NO_FORCE, "passive_elasticity": _NO_FORCE,
    "mounting_asymmetry": "an isometric rig has no antagonist and no mounting spring",
    "supply_droop": "with one valve filling at a time, a droop per filling valve is a "
                    "lower supply pressure, which the baseline fits",
    "supply_line": "the series simulation has no supply-line state (the line's refilling "
                   "between pulses 0.5 s apart is not modelled there)",
}


#: effects whose rest state depends on the path: they act on a steady table whose rest
#: states are simulated (``rest="simulated"``), not on the torque balance
PATH_DEPENDENT = ("coulomb_friction", "stribeck_friction", "hysteresis", "force_hysteresis")


def applicable(names: Iterable[str], kind: str, signals: Sequence[str],
               rest: str = "balance") -> tuple[list[str], dict[str, str]]:
    """Split ``names`` into those the data can show and ``{name: reason}`` for the rest
    (``rest``: how a steady table's rest states are predicted)."""
    ok: list[str] = []
    skipped: dict[str, str] = {}
    blind = SERIES_BLIND if kind == "series" else STEADY_BLIND
    for n in names:
        c = CANDIDATES[n]
        path_ok = kind == "steady" and rest == "simulated" and n in PATH_DEPENDENT
        if kind not in c.kinds and not path_ok:
            skipped[n] = blind.get(n, f"not visible in {kind} data")
        elif c.needs and not any(s in signals for s in c.needs):
            skipped[n] = "needs a measured pressure"
        else:
            ok.append(n)
    return ok, skipped
