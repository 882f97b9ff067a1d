"""What the pressure does while both valves are closed: the sign test of heat exchange
against a leak, model-free, on the readings of a pressure series.

After an inlet pulse the air pushed in has been compressed nearly adiabatically: as it
cools to the wall's temperature at constant volume its pressure falls. After an outlet
opening the air left has expanded and is cold: as it warms, the pressure recovers. A leak
to atmosphere makes the pressure fall after both; a leak from the supply through a closed
inlet makes it rise after both. So the pair of signs tells the air's heat exchange from a
leak, which a fit of the inflation phase alone cannot always do (both make a plateau
fall).

For every closed interval that follows a command, from :data:`SETTLE_S` after it (the
flow's ringing is over) to the next command, the relative change of the absolute pressure

    change = (p_last - p_first) / (p_first + p_atm)        [%, readings in gauge kPa]

with ``p_atm`` the reading at atmosphere taken off (:data:`identification.pulses.
RIG_SENSOR_OFFSET_KPA` on the rig's files). Only intervals whose command moved the
pressure by at least :data:`MIN_STEP_KPA` in its own direction count: at the supply
pressure, with a stalled outlet or a valve that did not open, there is no heat to
exchange. The median change per phase comes with a 95 % interval by a bootstrap over the
series (whole tests resampled), so that one drifting test cannot decide it.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .._typing import FloatArray
from ..pulses import RIG_SENSOR_OFFSET_KPA

#: readings this long after a command are past the flow's ringing [s] (source README:
#: the ringing after a valve event is over by about 100 ms)
SETTLE_S = 0.1
#: an interval counts when its command moved the pressure this much [kPa] (two counts of
#: the rig's pressure channel)
MIN_STEP_KPA = 1.5
#: shortest window of readings an interval needs [s]
MIN_WINDOW_S = 0.1
#: bootstrap resamples of the series, and the generator's fixed seed
N_BOOT = 2000
SEED = 0
PHASES = ("after inlet pulses", "after outlet openings")


def relaxations(data: Mapping[str, Any], p_atm_kpa: float,
                offset_kpa: float = RIG_SENSOR_OFFSET_KPA) -> list[dict[str, Any]]:
    """Every closed interval after a command that moved the pressure, of every series.

    Parameters
    ----------
    data : dict
        Columns of :func:`pam_casadi.data.load_pressure_series` (``pulse_ms``,
        ``exhaust_ms``, ``t_s``, ``pressure_kpa``, ``_series``).
    p_atm_kpa : float
        Atmospheric pressure [kPa absolute] (the parameter set's ``p_atm_pa``).
    offset_kpa : float
        The sensor's reading at atmosphere [kPa].

    Returns
    -------
    list of dict
        ``series`` (its index), ``phase`` (one of :data:`PHASES`), ``t_s`` (the command's
        time), ``step_kpa`` (what the command did), ``change_percent`` (see the module
        docstring), ``window_s``.
    """
    t, p = data["t_s"], data["pressure_kpa"]
    inlet = data["pulse_ms"]
    outlet = data.get("exhaust_ms", np.zeros(len(t)))
    out: list[dict[str, Any]] = []
    for j, (*_, rows) in enumerate(data["_series"]):
        ok = rows[np.isfinite(p[rows])]
        cmd = rows[(inlet[rows] > 0) | (outlet[rows] > 0)]
        for c, nxt in zip(cmd, list(cmd[1:]) + [None]):
            t_end = t[rows[-1]] + 1e-9 if nxt is None else t[nxt]
            win = ok[(t[ok] >= t[c] + SETTLE_S) & (t[ok] < t_end)]
            before = ok[t[ok] < t[c]]
            if win.size < 3 or before.size == 0 or t[win[-1]] - t[win[0]] < MIN_WINDOW_S:
                continue
            filling = inlet[c] > 0
            step = float(p[win[0]] - p[before[-1]])
            if (step if filling else -step) < MIN_STEP_KPA:
                continue
            first, last = float(p[win[0]]), float(p[win[-1]])
            out.append({"series": j, "phase": PHASES[0] if filling else PHASES[1],
                        "t_s": float(t[c]), "step_kpa": step,
                        "change_percent": 100.0 * (last - first)
                        / (first - offset_kpa + p_atm_kpa),
                        "window_s": float(t[win[-1]] - t[win[0]])})
    return out


def _median_interval(values_by_series: list[FloatArray]) -> tuple[float, float, float]:
    """Median of the pooled values, and its 95 % interval by resampling whole series."""
    pooled = np.concatenate(values_by_series)
    med = float(np.median(pooled))
    if len(values_by_series) < 2:
        return med, float("nan"), float("nan")
    rng = np.random.default_rng(SEED)
    boot = np.empty(N_BOOT)
    for b in range(N_BOOT):
        pick = rng.integers(0, len(values_by_series), len(values_by_series))
        boot[b] = np.median(np.concatenate([values_by_series[i] for i in pick]))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return med, float(lo), float(hi)


def _sign(lo: float, hi: float) -> int:
    """+1 or -1 when the interval excludes zero, else 0."""
    if np.isfinite(lo) and lo > 0:
        return 1
    if np.isfinite(hi) and hi < 0:
        return -1
    return 0


def relaxation_summary(data: Mapping[str, Any], p_atm_kpa: float,
                       offset_kpa: float = RIG_SENSOR_OFFSET_KPA) -> dict[str, Any] | None:
    """The median change per phase with its interval, and what the pair of signs says
    (arguments as :func:`relaxations`).

    Returns
    -------
    dict or None
        ``phases``: phase -> ``{n_intervals, n_series, median_percent, ci95_percent}``;
        ``reading``: ``"heat exchange"``, ``"leak to atmosphere"``, ``"inflow leak"`` or
        ``"not decided"``; ``sentence``. None when no interval qualifies.
    """
    rel = relaxations(data, p_atm_kpa, offset_kpa)
    if not rel:
        return None
    phases: dict[str, Any] = {}
    signs: dict[str, int] = {}
    for ph in PHASES:
        by_series = [np.array([r["change_percent"] for r in rel
                               if r["phase"] == ph and r["series"] == j])
                     for j in sorted({r["series"] for r in rel if r["phase"] == ph})]
        if not by_series:
            continue
        med, lo, hi = _median_interval(by_series)
        phases[ph] = {"n_intervals": int(sum(v.size for v in by_series)),
                      "n_series": len(by_series), "median_percent": med,
                      "ci95_percent": [lo, hi]}
        signs[ph] = _sign(lo, hi)
    fill, empty = signs.get(PHASES[0]), signs.get(PHASES[1])
    words = "; ".join(f"{ph} the pressure changes by {v['median_percent']:+.2f} % "
                      f"(median of {v['n_intervals']} intervals; 95 % interval "
                      f"{v['ci95_percent'][0]:+.2f} to {v['ci95_percent'][1]:+.2f} %)"
                      for ph, v in phases.items())
    if fill == -1 and empty == 1:
        reading = "heat exchange"
        why = ("the mirror image the air's heat exchange makes; a leak would make the "
               "pressure fall after both")
    elif fill == -1 and empty == -1:
        reading, why = "leak to atmosphere", "it falls after both: a leak, not heat exchange"
    elif fill == 1 and empty == 1:
        reading, why = "inflow leak", "it rises after both: air leaks in, not heat exchange"
    else:
        reading = "not decided"
        why = ("without outlet openings the sign cannot tell heat exchange from a leak"
               if empty is None else "the signs do not decide between heat exchange and a "
               "leak")
    return {"phases": phases, "reading": reading,
            "sentence": f"While the valves are closed, {words}: {why}.",
            "settle_s": SETTLE_S, "min_step_kpa": MIN_STEP_KPA}
