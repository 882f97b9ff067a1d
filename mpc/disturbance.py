"""The controller's model with disturbance states, discretised once for estimator and OCP.

Offset-free MPC needs a disturbance model that the estimator can observe and the
prediction can use. Here the disturbances are parameters of the one actuator model,
estimated as states (random walks) and handed to the OCP as parameters:

* ``load_torque_nm`` ``T_L`` [N m]: the external torque of eq. (14),
  ``J d(omega)/dt = (F2 - F1) r - T_L - T_f``. As an estimated state it absorbs every
  static torque mismatch (force surface, spring, friction at rest, load);
* ``valve1_flow_scale``, ``valve2_flow_scale`` ``s_i`` [-]: each valve's flow relative
  to the model's conductance, ``q_i -> s_i q_i`` in eq. (6) (a conductance bias per muscle;
  it also absorbs part of a dead volume's slower pressure response).

With ``d = [T_L, s_1, s_2]`` and the augmented state ``z = [x; d]`` (7 entries) the
discrete model of one sample of length ``dt`` is

    x_{k+1} = F(F(x_k, w_a, d_k, h_a), w_b, d_k, dt - h_a),      d_{k+1} = d_k,

where ``F(x, w, d, h)`` is RK4 (``substeps`` steps) of the relaxed smooth model
(:func:`pam_casadi.simulate.rk4_step_function`) over ``h`` seconds with mode weights
``w``, and ``w_a`` (for ``h_a``) and ``w_b`` are the valve codes acting before and after a
command arrives inside the sample (the valve delay, :class:`pam_casadi.measurement.ValveLine`:
with commands ``dt`` apart at most one arrives inside a sample).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.actuator import code_to_weights
from pam_casadi.params import NAMES
from pam_casadi.simulate import rk4_step_function

from ._types import Disturbance, FloatArray, Segment

if TYPE_CHECKING:
    from pam_casadi.measurement import ValveLine
    from pam_casadi.params import ParameterSet

#: The disturbances: parameters of the model estimated as states, in this order.
DISTURBANCE_NAMES = ("load_torque_nm", "valve1_flow_scale", "valve2_flow_scale")
#: Units of :data:`DISTURBANCE_NAMES`.
DISTURBANCE_UNITS = ("N m", "-", "-")


def weights(codes: Sequence[float]) -> FloatArray:
    """The six mode weights of valve codes ``(valve1, valve2)``."""
    return np.r_[code_to_weights(codes[0]), code_to_weights(codes[1])]


def acting_segments(line: ValveLine, t0: float, t1: float) -> list[Segment]:
    """What the valves do over ``[t0, t1]`` after the commands sent on ``line``.

    Parameters
    ----------
    line : pam_casadi.measurement.ValveLine
    t0, t1 : float
        Start and end [s].

    Returns
    -------
    list of (numpy.ndarray, float)
        ``(w, h)``: the mode weights (6) and how long they act [s], in time order.
    """
    if t1 - t0 <= 1e-12:
        return []
    sched = line.applied_over(t0, t1)
    return [(weights(c), b - a) for a, b, c in sched.segments(t1 - t0) if b - a > 1e-12]


class DisturbanceModel:
    """The relaxed smooth actuator model with the disturbances of :data:`DISTURBANCE_NAMES`
    as inputs (see the module docstring).

    Parameters
    ----------
    params : ParameterSet
        The controller's model; its own values of the disturbances are the nominal ones.
    substeps : int
        RK4 steps per call of :attr:`advance` (any ``h``).

    Attributes
    ----------
    advance : casadi.Function
        ``(x[4], w[6], d[3], h) -> x_next[4]``: RK4 over ``h`` [s].
    interval : casadi.Function
        ``(z[7], w_a[6], w_b[6], h_a, h_b) -> (z_next[7], A[7x7])``: one sample of the
        augmented model (two segments) and its Jacobian ``A = dz_next/dz``.
    nominal : numpy.ndarray
        ``d`` of ``params``.
    """

    params: ParameterSet
    nominal: FloatArray
    parameters: ca.Function
    advance: ca.Function
    interval: ca.Function

    names: tuple[str, ...] = DISTURBANCE_NAMES
    units: tuple[str, ...] = DISTURBANCE_UNITS
    n_d: int = len(DISTURBANCE_NAMES)

    def __init__(self, params: ParameterSet, substeps: int = 2) -> None:
        self.params = params
        self.nominal = np.array([float(params[n]) for n in self.names])
        x, w, d, h = ca.SX.sym("x", 4), ca.SX.sym("w", 6), ca.SX.sym("d", self.n_d), ca.SX.sym("h")
        pv = ca.SX(ca.DM(params.vector()))
        for j, name in enumerate(self.names):
            pv[NAMES.index(name)] = d[j]
        #: the parameter vector of the model with disturbances ``d``
        self.parameters = ca.Function("pam_p_of_d", [d], [pv])
        rk4 = rk4_step_function(int(substeps), smooth=True, relaxed=True)
        self.advance = ca.Function("pam_advance", [x, w, d, h], [rk4(x, w, pv, h)],
                                   ["x", "w", "d", "h"], ["x_next"])
        z, wa, wb, ha, hb = (ca.SX.sym("z", 4 + self.n_d), ca.SX.sym("w_a", 6),
                             ca.SX.sym("w_b", 6), ca.SX.sym("h_a"), ca.SX.sym("h_b"))
        xz, dz = z[:4], z[4:]
        x_next = self.advance(self.advance(xz, wa, dz, ha), wb, dz, hb)
        z_next = ca.vertcat(x_next, dz)
        self.interval = ca.Function("pam_interval", [z, wa, wb, ha, hb],
                                    [z_next, ca.jacobian(z_next, z)],
                                    ["z", "w_a", "w_b", "h_a", "h_b"], ["z_next", "A"])

    def of(self, disturbance: Disturbance) -> FloatArray:
        """``d`` as a vector: None -> nominal; a dict by name (missing names nominal)."""
        if disturbance is None:
            return self.nominal.copy()
        if isinstance(disturbance, dict):
            return np.array([float(disturbance.get(n, v)) for n, v in
                             zip(self.names, self.nominal)])
        return np.asarray(disturbance, float).ravel()

    def named(self, d: ArrayLike) -> dict[str, float]:
        """``d`` as a dict name -> value."""
        return {n: float(v) for n, v in zip(self.names, np.asarray(d, float).ravel())}

    def propagate(self, x: ArrayLike, segments: Iterable[Segment],
                  d: Disturbance = None) -> FloatArray:
        """State after ``segments`` (``[(w, h), ...]``, :func:`acting_segments`) [SI]."""
        dv = self.of(d)
        x = np.asarray(x, float)
        for w, h in segments:
            x = np.array(self.advance(x, w, dv, h)).ravel()
        return x

    def sample(self, z: ArrayLike, segments: Iterable[Segment],
               dt: float) -> tuple[FloatArray, FloatArray]:
        """One sample of the augmented model over ``dt`` under ``segments`` (covering
        ``dt``): ``(z_next, A)``, :attr:`interval` over the segments two at a time, the
        Jacobians chained."""
        segs = list(segments) or [(weights((0, 0)), dt)]
        if len(segs) % 2:
            segs.append((segs[-1][0], 0.0))
        z, a = np.asarray(z, float), np.eye(4 + self.n_d)
        for (wa, ha), (wb, hb) in zip(segs[::2], segs[1::2]):
            zn, ak = self.interval(z, wa, wb, ha, hb)
            z, a = np.array(zn).ravel(), np.array(ak) @ a
        return z, a


def true_disturbance(ctrl_params: ParameterSet, plant_params: ParameterSet) -> dict[str, float]:
    """The disturbances of a plant as the controller's model sees them, where known.

    ``T_L`` is the plant's load torque (what it lumps in besides, e.g. a force-surface
    mismatch, is not known); ``s_i`` the plant's valve conductance relative to the
    controller's, ``s_i,plant C_plant / C_ctrl``.

    Returns
    -------
    dict
        Name -> value.
    """
    c = plant_params["C_m3_per_s_pa"] / ctrl_params["C_m3_per_s_pa"]
    return {"load_torque_nm": float(plant_params["load_torque_nm"]),
            "valve1_flow_scale": float(plant_params["valve1_flow_scale"] * c),
            "valve2_flow_scale": float(plant_params["valve2_flow_scale"] * c)}
