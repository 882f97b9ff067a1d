"""The actuator model as one object: parameters, CasADi functions and both edges.

``model = ActuatorModel(params)`` is what every part of the toolkit takes: the simulator
(:class:`pam_casadi.simulate.Simulator`), identification (``identification.identify``),
diagnosis and the controller (``mpc.Controller``). It carries no physics of its own: the
functions are those of :func:`pam_casadi.actuator.build_model`, the edges those of
:mod:`pam_casadi.measurement`.
"""
from __future__ import annotations

import numpy as np

from ._typing import FloatArray, Numbers
from .actuator import (
    HYSTERESIS_STATE_NAMES,
    INPUT_NAMES,
    LINE_STATE_NAMES,
    OUTPUT_NAMES,
    STATE_NAMES,
    THERMAL_STATE_NAMES,
    ModelFunctions,
    build_model,
    initial_state,
)
from .measurement import Actuation
from .params import NAMES, ParameterSet, default_parameters


class ActuatorModel:
    """The actuator: parameter set, model functions, actuation edge.

    Parameters
    ----------
    params : ParameterSet, optional
        Default: the calibrated built-in set.
    smooth : bool
        Smooth force limit (for optimisers) instead of the paper's hard clip.
    hysteresis : bool
        The 6-state variant with Dahl force hysteresis.
    thermal : bool
        The 8-state variant with each muscle's air temperature (heat exchange with the
        walls, :func:`pam_casadi.muscle.thermal_rates`); it carries the hysteresis states.
    line : bool
        The supply line's pressure a state (:func:`pam_casadi.actuator.line_rate`; 7
        states, 9 with ``thermal``); it carries the hysteresis states.

    Attributes
    ----------
    functions : pam_casadi.actuator.ModelFunctions
        ``ode``, ``ode_relaxed``, ``outputs``, ``static_torque``, ``air_content``,
        ``supply_flow`` (CasADi functions of ``(x, u or w, p)``).
    actuation : pam_casadi.measurement.Actuation
        The valve delay of ``params``.
    state_names, input_names, output_names : list of str
    """

    params: ParameterSet
    smooth: bool
    hysteresis: bool
    thermal: bool
    line: bool
    functions: ModelFunctions
    actuation: Actuation
    state_names: list[str]
    input_names: list[str]
    output_names: list[str]

    def __init__(self, params: ParameterSet | None = None, smooth: bool = False,
                 hysteresis: bool = False, thermal: bool = False, line: bool = False) -> None:
        if params is not None and not isinstance(params, ParameterSet):
            raise TypeError("params must be a ParameterSet (see pam_casadi.load_parameters)")
        self.params = params if params is not None else default_parameters()
        self.smooth = bool(smooth)
        self.thermal = bool(thermal)
        self.line = bool(line)
        self.hysteresis = bool(hysteresis) or self.thermal or self.line
        self.functions = build_model(self.smooth, self.hysteresis, self.thermal, self.line)
        self.actuation = Actuation.of(self.params)
        self.state_names = (STATE_NAMES + (HYSTERESIS_STATE_NAMES if self.hysteresis else [])
                            + (THERMAL_STATE_NAMES if self.thermal else [])
                            + (LINE_STATE_NAMES if self.line else []))
        self.input_names = list(INPUT_NAMES)
        self.output_names = list(OUTPUT_NAMES)

    def __repr__(self) -> str:
        preset = self.params.meta.get("preset", "custom")
        return (f"ActuatorModel(params={preset!r}, smooth={self.smooth}, "
                f"hysteresis={self.hysteresis}, thermal={self.thermal}, line={self.line})")

    @property
    def n_x(self) -> int:
        """Number of states of the variant (4, 6, 7, 8 or 9)."""
        return self.functions.n_x

    @property
    def p(self) -> FloatArray:
        """The parameter vector (numpy, :data:`pam_casadi.params.NAMES` order)."""
        return self.params.vector()

    def with_params(self, params: ParameterSet | None = None,
                    **changes: float) -> ActuatorModel:
        """The same model with another parameter set, or some values changed by name."""
        base = params if params is not None else self.params
        return ActuatorModel(base.replace(**changes) if changes else base, self.smooth,
                             self.hysteresis, self.thermal, self.line)

    def variant(self, smooth: bool | None = None, hysteresis: bool | None = None,
                thermal: bool | None = None, line: bool | None = None) -> ActuatorModel:
        """The same parameters with other model flags."""
        return ActuatorModel(self.params, self.smooth if smooth is None else smooth,
                             self.hysteresis if hysteresis is None else hysteresis,
                             self.thermal if thermal is None else thermal,
                             self.line if line is None else line)

    def initial_state(self, p1_kpa: float = 548.0, p2_kpa: float | None = None,
                      theta_deg: float = 0.0) -> FloatArray:
        """State at rest from gauge pressures [kPa] (true, not readings) and angle [deg]."""
        return initial_state(self.params, p1_kpa, p2_kpa, theta_deg, self.n_x)

    def rhs(self, x: Numbers, u: Numbers) -> FloatArray:
        """``dx/dt`` (numpy) at state ``x`` for valve codes ``u`` (-1, 0, +1)."""
        return np.array(self.functions.ode(x, u, self.p)).ravel()

    def outputs(self, x: Numbers) -> dict[str, float]:
        """Readings of state ``x`` as a dict (:data:`pam_casadi.actuator.OUTPUT_NAMES`)."""
        y = np.array(self.functions.outputs(x, self.p)).ravel()
        return dict(zip(self.output_names, (float(v) for v in y)))

    def parameter_names(self) -> list[str]:
        """The parameter vector's names, :data:`pam_casadi.params.NAMES`."""
        return list(NAMES)
