"""Isometric pressure series as a measurement set a fit can use (:func:`.fit.fit`).

A series is one test of a muscle clamped at a fixed length and filled by inlet pulses
(:func:`pam_casadi.data.load_pressure_series`); its simulation is
:mod:`.heat_exchange`'s, pulse by pulse, each pulse started from the plateau just read.
This set puts it behind the same interface as :class:`.datasets.TraceData` and
:class:`.datasets.SteadyData`, so the diagnosis fits and scores a series with the
library's candidate effects as it does traces and tables.

The residual of reading ``j`` of series ``s`` is ``(y_j(p, zn) - m_j) / sigma``, with the
full parameter vector ``p`` (the muscle's volume law set by the series' rest length) and
the set's nuisance parameters ``zn``:

* ``lost_opening`` (no unit of its own): the rig valve's lost opening per pulse (its
  opening lag minus its closing lag) ``t_lost = LOST_RANGE_S tanh(zn)`` [s], a constant
  of the rig fitted with every model, held at the training fit's value on held-out series;
* ``<series>:temp0`` (thermal variant): the series' initial air temperature relative to
  the wall's, ``T0/T_w - 1 = TEMP_MID + TEMP_HALF tanh(zn)`` (the air is still warm from
  the pulses before the first one fitted); both maps keep the nuisances inside a physical
  range without bounds.

Each residual carries the plateau it lies on (the readings after one inlet command): the
diagnosis splits a series' residuals into each plateau's level (set by the pulse that
starts it) and the shape within it (the relaxation after the pulse), see
:func:`cell_components`.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.actuator import build_model
from pam_casadi.params import NAMES, ParameterSet

from ._typing import FloatArray, IntArray, JacobianFunction, Label, ResidualFunction
from .heat_exchange import (
    VOLUME_LAW,
    Series,
    SeriesPlan,
    plan_series,
    plateau_of_rows,
    simulate_plan,
)
from .problem import FreeParameters
from .pulses import volume_coefficients

#: the reading's standard deviation [kPa] (the residual weight 1/sigma): one count of the
#: rig's pressure channel is 0.77 kPa
SERIES_SIGMA_KPA = 1.0
SIGNAL = "pressure_kpa"
#: range of the lost opening [s] (the rig's 5 ms pulses must open)
LOST_RANGE_S = 5e-3
#: middle and half range of the initial relative air temperature
TEMP_MID, TEMP_HALF = 0.0, 0.3
_VOLUME_INDEX = [NAMES.index(n) for n in ("V_a_m3", "V_b_m3", "V_c_m3", "V_d_m3")]
#: RK4 steps per interval between readings (at most 40 ms) where the holds are not exact
#: (a leak): 20 ms steps, within 1e-3 of the exact relaxation down to tau = 0.04 s
LEAK_HOLD_SUBSTEPS = 2
#: residual graphs built so far, one per series and structure: key -> (r, J, labels)
_GRAPHS: dict[tuple[Any, ...], tuple[Any, Any, list[Label]]] = {}
_GRAPH_CACHE_SIZE = 256


def cell_components(signal: str, resid: ArrayLike, segments: ArrayLike | None = None
                    ) -> dict[str, FloatArray]:
    """The parts of one unit's residuals of ``signal`` the diagnosis scores apart.

    Without ``segments``: the residuals as they are (``{signal: r}``). With a segment
    (plateau) per residual, two orthogonal parts whose squares add up to ``sum(r**2)``::

        level_i  = sqrt(n_i) mean(r over plateau i)      (one value per plateau)
        within_j = r_j - mean(r over the plateau of j)

    named ``"<signal>: plateau level"`` and ``"<signal>: within plateau"``.
    """
    r = np.asarray(resid, float)
    if segments is None:
        return {signal: r}
    seg = np.asarray(segments)
    ok = np.isfinite(r)
    level: list[float] = []
    within = np.full(r.shape, np.nan)
    for s in np.unique(seg[ok]):
        sel = ok & (seg == s)
        m = r[sel].mean()
        level.append(np.sqrt(sel.sum()) * m)
        within[sel] = r[sel] - m
    return {f"{signal}: plateau level": np.array(level), f"{signal}: within plateau": within}


@dataclass
class SeriesData:
    """Pressure series of isometric muscles (:class:`.heat_exchange.Series`).

    Attributes
    ----------
    data : dict
        Columns of :func:`pam_casadi.data.load_pressure_series`.
    series : list of Series
        The series this set uses (:func:`.heat_exchange.prepare`).
    thermal : bool
        The thermal variant (air temperature states, ``heat_time_s``) or eq. (8).
    sigma : float
        Reading standard deviation [kPa].
    lost_opening_s : float or None
        The lost opening, fixed [s]; None: fitted (a nuisance parameter).
    name : str
    weight : float
    """

    data: Mapping[str, Any]
    series: list[Series]
    thermal: bool = False
    sigma: float = SERIES_SIGMA_KPA
    lost_opening_s: float | None = None
    name: str = "series"
    weight: float = 1.0

    def variant(self, hysteresis: bool = False, thermal: bool = False, line: bool = False
                ) -> SeriesData:
        """The same series for the model variant (only ``thermal`` applies)."""
        return replace(self, thermal=bool(thermal))

    def subset(self, labels: Iterable[str]) -> SeriesData:
        """The series named in ``labels`` (in this set's order)."""
        keep = set(labels)
        return replace(self, series=[s for s in self.series if s.label in keep])

    def with_lost_opening(self, value: float | None) -> SeriesData:
        """The same set with the lost opening fixed at ``value`` [s]."""
        return replace(self, lost_opening_s=None if value is None else float(value))

    def names(self) -> list[str]:
        """The series' labels."""
        return [s.label for s in self.series]

    def plan(self, s: Series) -> SeriesPlan:
        """The plateaus of series ``s`` (:func:`plan_series`), made once per set."""
        plans = self.__dict__.setdefault("_plans", {})
        if s.label not in plans:
            plans[s.label] = plan_series(s, self.data)
        return plans[s.label]

    def signals(self) -> list[str]:
        """The one signal: the pressure reading."""
        return [SIGNAL]

    def n_units(self) -> int:
        """Number of series."""
        return len(self.series)

    def n_measured(self) -> int:
        """Number of fitted readings."""
        return int(sum(len(s.fit_rows) for s in self.series))

    def same_structure(self, delay_a: float, delay_b: float) -> bool:
        """Always: the valve's delay is not part of the series' simulation."""
        return True

    def nuisance_names(self) -> list[str]:
        """The lost opening (unless fixed), then each series' initial temperature
        (thermal variant)."""
        names: list[str] = [] if self.lost_opening_s is not None else ["lost_opening"]
        if self.thermal:
            names += [f"{s.label}:temp0" for s in self.series]
        return names

    def segments(self) -> dict[str, IntArray]:
        """Label -> plateau index of each of its fitted readings."""
        return {s.label: plateau_of_rows(s, self.data["t_s"]) for s in self.series}

    @staticmethod
    def _with_volume(p: Any, s: Series, alpha0: float) -> Any:
        """``p`` with the volume law of the series' rest length (MX or numeric); the braid
        angle ``alpha0`` [rad] sets it."""
        m = np.zeros(len(NAMES))
        m[_VOLUME_INDEX] = 1.0
        v = np.zeros(len(NAMES))
        v[_VOLUME_INDEX] = volume_coefficients(VOLUME_LAW, s.rest_length_m, float(alpha0))
        if isinstance(p, ca.MX):
            return p * ca.DM(1 - m) + ca.DM(v)
        return np.asarray(p, float).ravel() * (1 - m) + v

    def _nuisance_index(self, j: int) -> list[int]:
        """Columns of the nuisance vector series ``j`` depends on."""
        shared: list[int] = [0] if self.lost_opening_s is None else []
        return shared + ([len(shared) + j] if self.thermal else [])

    def _series_values(self, zn_j: Any) -> tuple[Any, Any]:
        """``(t_lost, temp0)`` of one series from its nuisance entries (MX or numeric)."""
        tanh = ca.tanh if isinstance(zn_j, ca.MX) else np.tanh
        k = 0
        if self.lost_opening_s is None:
            t_lost, k = LOST_RANGE_S * tanh(zn_j[0]), 1
        else:
            t_lost = self.lost_opening_s
        temp0 = TEMP_MID + TEMP_HALF * tanh(zn_j[k]) if self.thermal else 0.0
        return t_lost, temp0

    def _graphs(self, j: int, n_z: int, alpha0: float, exact: bool
                ) -> tuple[Any, Any, list[Label]]:
        """Series ``j``'s ``(z, zn_j, fixed, sel) -> r_j`` and its Jacobian in
        ``(z, zn_j)``, and its labels; the full vector is ``fixed + sel @ z``."""
        s = self.series[j]
        key = self._key(s, n_z) + (float(alpha0), bool(exact))
        if key in _GRAPHS:
            _GRAPHS[key] = _GRAPHS.pop(key)  # most recently used last
            return _GRAPHS[key]
        n_p = build_model().n_p
        z = ca.MX.sym("z", n_z)
        zn = ca.MX.sym("zn", len(self._nuisance_index(j)))
        fixed, sel = ca.MX.sym("fixed", n_p), ca.MX.sym("sel", n_p, n_z)
        t_lost, temp0 = self._series_values(zn)
        p = self._with_volume(fixed + ca.mtimes(sel, z), s, alpha0)
        y = simulate_plan(self.plan(s), s, self.data, self.thermal, p, t_lost, temp0, exact,
                          LEAK_HOLD_SUBSTEPS)
        meas = self.data["pressure_kpa"][s.fit_rows]
        r = self.weight / self.sigma * (y - ca.DM(meas))
        labels = [(s.label, SIGNAL, int(g)) for g in plateau_of_rows(s, self.data["t_s"])]
        inputs = [z, zn, fixed, sel]
        rf = ca.Function("r_series", inputs, [r])
        jf = ca.Function("J_series", inputs, [ca.densify(ca.jacobian(r, ca.vertcat(z, zn)))])
        while len(_GRAPHS) >= _GRAPH_CACHE_SIZE:
            _GRAPHS.pop(next(iter(_GRAPHS)))
        _GRAPHS[key] = (rf, jf, labels)
        return _GRAPHS[key]

    def _key(self, s: Series, n_z: int) -> tuple[Any, ...]:
        """What series ``s``'s graph is built from, as a hashable key."""
        return (id(self.data), s.label, s.start, s.fit_rows.tobytes(), tuple(s.commands),
                bool(self.thermal), int(n_z), self.lost_opening_s is None,
                self.lost_opening_s, float(self.sigma), float(self.weight))

    @staticmethod
    def exact_holds(params: ParameterSet, free: Sequence[str] = ()) -> bool:
        """Whether the holds can use the closed-valve solution: no leak, and none free."""
        return "leak_C_m3_per_s_pa" not in free and params["leak_C_m3_per_s_pa"] == 0.0

    def residual_functions(self, problem: FreeParameters) -> tuple[
            ResidualFunction, JacobianFunction, list[Label]]:
        """``(z, zn) -> r`` and ``(z, zn) -> (dr/dz, dr/dzn)``, and the labels: one graph
        per series (its residuals depend on its own nuisances and the shared ones)."""
        if "braid_alpha0_rad" in problem.names:
            raise ValueError("braid_alpha0_rad cannot be free in a series fit: it sets the "
                             "volume law of each rest length")
        n_z = len(problem.names)
        alpha0 = problem.nominal["braid_alpha0_rad"]
        exact = self.exact_holds(problem.nominal, problem.names)
        graphs = [self._graphs(j, n_z, alpha0, exact) for j in range(len(self.series))]
        index = [self._nuisance_index(j) for j in range(len(self.series))]
        labels = [lab for g in graphs for lab in g[2]]
        n_zn = len(self.nuisance_names())
        fixed, sel = problem.affine()

        def r(zz: FloatArray, nn: FloatArray) -> FloatArray:
            nn = np.asarray(nn, float)
            return np.concatenate([np.array(g[0](zz, nn[ix], fixed, sel)).ravel()
                                   for g, ix in zip(graphs, index)])

        def jac(zz: FloatArray, nn: FloatArray) -> tuple[FloatArray, FloatArray]:
            nn = np.asarray(nn, float)
            jz, jn = [], []
            for g, ix in zip(graphs, index):
                j = np.array(g[1](zz, nn[ix], fixed, sel))
                jz.append(j[:, :n_z])
                block = np.zeros((j.shape[0], n_zn))
                block[:, ix] = j[:, n_z:]
                jn.append(block)
            return np.vstack(jz), np.vstack(jn)

        return r, jac, labels

    def predictions(self, params: ParameterSet, nuisance: ArrayLike | None = None
                    ) -> dict[str, FloatArray]:
        """Readings [kPa] per series label at its fitted rows, for ``params`` and the
        nuisance vector ``nuisance`` (zeros if None)."""
        n = len(self.nuisance_names())
        zn = np.zeros(n) if nuisance is None else np.asarray(nuisance, float)
        pv = np.asarray(params.vector(), float)
        exact = self.exact_holds(params)
        out = {}
        for j, s in enumerate(self.series):
            t_lost, temp0 = self._series_values(zn[self._nuisance_index(j)])
            pv_s = self._with_volume(pv, s, params["braid_alpha0_rad"])
            out[s.label] = simulate_plan(self.plan(s), s, self.data, self.thermal, pv_s,
                                         float(t_lost), float(temp0), exact,
                                         LEAK_HOLD_SUBSTEPS)
        return out
