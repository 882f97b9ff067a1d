"""Type aliases of the control package (annotations only)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import TypeAlias, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: An array of floats (states [SI], mode weights, angles [deg], ...).
FloatArray: TypeAlias = NDArray[np.float64]
#: Disturbances as the controller and the estimators take them: by name
#: (``load_torque_nm``, ``flow_scale_1``, ``flow_scale_2``), as an array in that order, or
#: None for the model's own values.
Disturbance: TypeAlias = Union[Mapping[str, float], ArrayLike, None]
#: What the valves do for a while: the six mode weights and how long they act [s].
Segment: TypeAlias = tuple[FloatArray, float]
#: A warm start of the next solve (:meth:`mpc.ocp.RelaxedOCP.shift`, :meth:`mpc.rti.RtiOCP.shift`).
Warm: TypeAlias = dict[str, FloatArray]
