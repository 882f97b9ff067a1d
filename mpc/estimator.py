"""State estimate of the closed loop from the angle and pressure readings.

The angle and both pressures are measured (:func:`pam_casadi.measurement.state_from_readings`
takes the sensor offsets of the controller's model off); the speed is not. It is the
controller model's one-step prediction, corrected by the angle innovation:

    omega_k = omega_pred,k + L (theta_meas,k - theta_pred,k) / dt,

with ``x_pred,k = F(x_est,k-1, w(u_k-1))`` (RK4 with ``substeps`` steps of the relaxed
smooth model, the OCP's discretisation) and ``L`` the speed gain. At the first sample
(no prediction yet) the speed is 0 (the plant starts at rest).
"""
from dataclasses import dataclass

import numpy as np

from pam_casadi.actuator import code_to_weights
from pam_casadi.errors import PamError
from pam_casadi.measurement import state_from_readings
from pam_casadi.simulate import rk4_step_function

from .ocp import params_of


@dataclass
class EstimatorSettings:
    """Tuning of :class:`Estimator`.

    Attributes
    ----------
    dt : float
        Sample period [s] (the control interval).
    speed_gain : float
        Correction gain ``L`` [-] of the speed by the angle innovation (0: pure prediction,
        1: the innovation taken in full over one sample).
    substeps : int
        RK4 steps of the one-step prediction.
    """

    dt: float = 0.02
    speed_gain: float = 0.5
    substeps: int = 2

    def validate(self):
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise PamError(f"the estimator's sample period must be > 0 s, got {self.dt}")
        if not (np.isfinite(self.speed_gain) and 0 <= self.speed_gain <= 2):
            raise PamError(f"speed_gain must be within [0, 2], got {self.speed_gain}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise PamError(f"substeps must be a whole number >= 1, got {self.substeps}")
        return self


class Estimator:
    """Angle and pressures measured, speed from prediction plus angle innovation.

    Parameters
    ----------
    model : ActuatorModel or ParameterSet
        The controller's model (its parameters, sensor offsets included).
    settings : EstimatorSettings, optional

    Examples
    --------
    >>> est = Estimator(model, EstimatorSettings(dt=0.02))      # doctest: +SKIP
    >>> x_hat = est.make_step(sim.reset(x0))                    # doctest: +SKIP
    >>> x_hat = est.make_step(sim.make_step(u), u)              # doctest: +SKIP
    """

    def __init__(self, model, settings=None):
        self.params = params_of(model)
        self.settings = (settings or EstimatorSettings()).validate()
        self._step = rk4_step_function(self.settings.substeps, smooth=True, relaxed=True)
        self._pv = self.params.vector()
        self.reset()

    def reset(self):
        """Forget the previous estimate (the next speed is 0)."""
        self.x = None

    def predict(self, x, codes):
        """The one-step prediction ``F(x, w(codes))`` [SI] over ``dt``."""
        w = np.r_[code_to_weights(codes[0]), code_to_weights(codes[1])]
        return np.array(self._step(np.asarray(x, float), w, self._pv,
                                   self.settings.dt)).ravel()

    def make_step(self, readings, applied=None):
        """State estimate [rad, rad/s, Pa, Pa] from this sample's ``readings``.

        Parameters
        ----------
        readings : dict
            ``theta_deg`` [deg], ``p1_kpa``, ``p2_kpa`` [kPa, sensor readings].
        applied : (int, int), optional
            The valve codes sent since the previous sample (None at the first sample).
        """
        meas = state_from_readings(readings["theta_deg"], readings["p1_kpa"],
                                   readings["p2_kpa"], self.params)
        if self.x is None or applied is None:
            omega = 0.0
        else:
            x_pred = self.predict(self.x, applied)
            omega = x_pred[1] + self.settings.speed_gain * (meas[0] - x_pred[0]) / self.settings.dt
        self.x = np.array([meas[0], omega, meas[2], meas[3]])
        return self.x.copy()
