"""Where the held-out error lies: by signal, phase, operating region, oscillation.

Every share is of the held-out sum of squared *weighted* residuals (residual / sigma), so
signals in different units add up. Phases of a trace sample (from the commands):

* ``valve open``: a valve fills or exhausts;
* ``transient``: both hold, and the measured angle has not yet settled;
* ``settled``: both hold and the angle stays within a band of its final value (3 noise
  standard deviations, at least 2 % of the experiment's angle range) from then on.

Operating regions: bands of the gauge pressure and of the contraction of the muscle the
signal belongs to (muscle 2 for the angle: the paper's tests exhaust it).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pam_casadi.actuator import contractions
from pam_casadi.params import ParameterSet

from .._typing import FloatArray
from .cases import UNITS, Evaluation

#: shares of the held-out error: ``signal``, ``phase`` (or ``region``), ``share``
Shares = list[dict[str, Any]]

PRESSURE_BANDS_KPA = [(-np.inf, 200.0), (200.0, 400.0), (400.0, np.inf)]
CONTRACTION_BANDS = [(-np.inf, 0.09), (0.09, 0.125), (0.125, np.inf)]
PHASES = ["valve open", "transient", "settled"]


def _band_name(lo: float, hi: float, unit: str, scale: float = 1.0) -> str:
    """A band's name, e.g. ``200-400 kPa`` or ``< 200 kPa``."""
    if not np.isfinite(lo):
        return f"< {hi * scale:g} {unit}"
    if not np.isfinite(hi):
        return f">= {lo * scale:g} {unit}"
    return f"{lo * scale:g}-{hi * scale:g} {unit}"


def _noise(x: FloatArray) -> float:
    """Robust white-noise standard deviation from second differences."""
    d = np.diff(x[np.isfinite(x)])
    return float(np.median(np.abs(np.diff(d))) / 0.6745 / np.sqrt(6)) if d.size > 3 else 0.0


def phase_of_samples(cell: Mapping[str, Any]) -> NDArray[np.object_]:
    """Phase label of each sample of one trace experiment (see module docstring)."""
    t = cell["t_s"]
    open_ = (cell["valve1"] != 0) | (cell["valve2"] != 0)
    ph = np.where(open_, "valve open", "transient").astype(object)
    th = cell["meas"].get("theta_deg")
    after = t >= cell["last_switch"]
    if th is None or not np.isfinite(th).any():
        ph[after & (t >= cell["last_switch"] + 0.5)] = "settled"
        return ph
    final = np.nanmean(th[-max(5, len(th) // 10):])
    band = max(3 * _noise(th), 0.02 * (np.nanmax(th) - np.nanmin(th)), 1e-6)
    outside = np.flatnonzero(np.abs(th - final) > band)
    t_settle = t[outside[-1]] if outside.size else t[0]
    ph[after & (t > t_settle) & ~open_] = "settled"
    return ph


def _region_of(cell: Mapping[str, Any], signal: str, params: ParameterSet
               ) -> tuple[FloatArray, FloatArray]:
    """Pressure [kPa] and contraction [-] of the muscle a trace signal belongs to."""
    muscle = 1 if signal in ("p1_kpa", "force1_n") else 2
    p = cell["meas"].get(f"p{muscle}_kpa")
    th = cell["meas"].get("theta_deg")
    n = len(cell["t_s"])
    p = np.full(n, np.nan) if p is None else p
    if th is None:
        return p, np.full(n, np.nan)
    return p, contractions(np.radians(th), params)[muscle - 1]


def localize_traces(evaluation: Evaluation, params: ParameterSet) -> tuple[Shares, Shares]:
    """Shares of the held-out weighted squared error (see module docstring)."""
    by_phase: dict[tuple[str, str], float] = {}
    by_region: dict[tuple[str, str], float] = {}
    total = 0.0
    for cell in evaluation.cells:
        ph = phase_of_samples(cell)
        for s, r in cell["resid"].items():
            r2 = np.where(np.isfinite(r), r ** 2, 0.0)
            total += r2.sum()
            for name in PHASES:
                key = (s, name)
                by_phase[key] = by_phase.get(key, 0.0) + r2[ph == name].sum()
            p, k = _region_of(cell, s, params)
            for lo, hi in PRESSURE_BANDS_KPA:
                key = (s, "pressure " + _band_name(lo, hi, "kPa"))
                by_region[key] = by_region.get(key, 0.0) + r2[(p >= lo) & (p < hi)].sum()
            for lo, hi in CONTRACTION_BANDS:
                key = (s, "contraction " + _band_name(lo, hi, "%", 100))
                by_region[key] = by_region.get(key, 0.0) + r2[(k >= lo) & (k < hi)].sum()
    total = max(total, 1e-300)
    loc = [{"signal": s, "phase": ph, "share": float(v / total)}
           for (s, ph), v in sorted(by_phase.items(), key=lambda kv: -kv[1])]
    reg = [{"signal": s, "region": rg, "share": float(v / total)}
           for (s, rg), v in sorted(by_region.items(), key=lambda kv: -kv[1]) if v > 0]
    return loc, reg


def localize_steady(evaluation: Evaluation) -> tuple[Shares, Shares]:
    """Shares for a steady-state table: by final-value column, and by opening-time band."""
    total = sum(float(np.nansum(r ** 2)) for c in evaluation.cells for r in c["resid"].values())
    total = max(total, 1e-300)
    loc: dict[str, float] = {}
    reg: dict[tuple[str, str], float] = {}
    t_all = np.array([c["t_open_s"] for c in evaluation.cells])
    edges = np.quantile(t_all, [1 / 3, 2 / 3]) if t_all.size >= 3 else [np.inf, np.inf]
    for c in evaluation.cells:
        t = c["t_open_s"]
        band = ("short" if t <= edges[0] else "middle" if t <= edges[1] else "long")
        for s, r in c["resid"].items():
            v = float(np.nansum(r ** 2))
            loc[s] = loc.get(s, 0.0) + v
            key = (s, f"opening time {band}")
            reg[key] = reg.get(key, 0.0) + v
    out = [{"signal": s, "phase": "settled", "share": v / total}
           for s, v in sorted(loc.items(), key=lambda kv: -kv[1])]
    regions = [{"signal": s, "region": rg, "share": v / total}
               for (s, rg), v in sorted(reg.items(), key=lambda kv: -kv[1])]
    return out, regions


def error_trend_with_opening_time(evaluation: Evaluation, signal: str
                                  ) -> dict[str, Any] | None:
    """Slope and correlation of the held-out residual of ``signal`` against opening time."""
    t = np.array([c["t_open_s"] for c in evaluation.cells])
    r = np.array([c["pred"][signal][0] - c["meas"][signal][0] for c in evaluation.cells])
    ok = np.isfinite(r)
    if ok.sum() < 3:
        return None
    slope, icpt = np.polyfit(t[ok], r[ok], 1)
    corr = float(np.corrcoef(t[ok], r[ok])[0, 1])
    return {"signal": signal, "slope_per_s": float(slope), "intercept": float(icpt),
            "correlation": corr, "unit": UNITS[signal]}


def oscillation(t: FloatArray, theta: FloatArray, t_from: float,
                guess_hz: float | None = None) -> dict[str, float] | None:
    """Frequency [Hz] and damping ratio of the angle's decaying oscillation after
    ``t_from``: least squares of ``c + A exp(-sigma t) cos(omega_d t + phi)``, started from
    the zero crossings of the (moving-average smoothed) deviation from the final value.
    None when no oscillation stands out of the noise."""
    from scipy.optimize import least_squares
    sel = (t >= t_from + 0.02) & np.isfinite(theta)
    t, th = t[sel] - t_from, theta[sel]
    if t.size < 20:
        return None
    final = np.mean(th[-max(5, th.size // 10):])
    dev = th - final
    noise = _noise(th) + 1e-6
    if np.max(np.abs(dev)) < 10 * noise:
        return None
    w = max(1, int(round(0.02 / max(np.median(np.diff(t)), 1e-6))))
    smooth = np.convolve(dev, np.ones(w) / w, mode="same") if w > 1 else dev
    sgn = np.sign(np.where(np.abs(smooth) > 2 * noise, smooth, 0.0))
    nz = np.flatnonzero(sgn)
    cross = [t[nz[k + 1]] for k in range(nz.size - 1) if sgn[nz[k]] != sgn[nz[k + 1]]]
    if guess_hz is None:
        if len(cross) < 2:
            return None
        guess_hz = 1.0 / (2 * np.median(np.diff(cross)))
    wd0 = 2 * np.pi * guess_hz
    a0 = dev[0]

    def res(q: FloatArray) -> FloatArray:
        c, a, sig, wd, ph = q
        return c + a * np.exp(-sig * t) * np.cos(wd * t + ph) - dev

    best = None
    for ph0 in (0.0, np.pi / 2, np.pi, -np.pi / 2):
        try:
            sol = least_squares(res, [0.0, abs(a0) + noise, 2.0, wd0, ph0],
                                bounds=([-np.inf, 0, 0, 0.2 * wd0, -10], [np.inf, np.inf, 200,
                                                                           5 * wd0, 10]))
        except ValueError:
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None or best.x[1] < 5 * noise:
        return None
    _, amp, sig, wd, _ = best.x
    wn = np.hypot(wd, sig)
    return {"frequency_hz": float(wd / (2 * np.pi)), "damping_ratio": float(sig / wn),
            "amplitude": float(amp)}


def oscillation_summary(evaluation: Evaluation) -> dict[str, Any]:
    """Measured versus model oscillation of each held-out experiment (where visible)."""
    rows = []
    for c in evaluation.cells:
        if "theta_deg" not in c["meas"]:
            continue
        t0 = c["last_switch"]
        p = oscillation(c["t_s"], c["pred"]["theta_deg"], t0)
        m = oscillation(c["t_s"], c["meas"]["theta_deg"], t0,
                        p["frequency_hz"] if p else None)
        if m and p:
            rows.append({"experiment": c["name"], "measured": m, "model": p})
    if not rows:
        return {"experiments": [], "frequency_ratio": None, "damping_ratio_ratio": None}
    fr = float(np.median([r["model"]["frequency_hz"] / r["measured"]["frequency_hz"]
                          for r in rows]))
    dr = float(np.median([r["model"]["damping_ratio"] / max(r["measured"]["damping_ratio"], 1e-6)
                          for r in rows]))
    return {"experiments": rows, "frequency_ratio": fr, "damping_ratio_ratio": dr}


def describe(localization: Sequence[Mapping[str, Any]], regions: Sequence[Mapping[str, Any]],
             osc: Mapping[str, Any] | None = None, trend: Mapping[str, Any] | None = None
             ) -> str:
    """The localisation in words."""
    if not localization:
        return "no held-out residual to localise"
    top = localization[0]
    by_signal: dict[str, float] = {}
    for d in localization:
        by_signal[d["signal"]] = by_signal.get(d["signal"], 0.0) + d["share"]
    s_top = max(by_signal, key=lambda s: by_signal[s])
    words = [f"Most of the held-out error is in {s_top} ({100 * by_signal[s_top]:.0f} % of "
             f"the weighted squared error); the largest single cell is {top['signal']} "
             f"while {top['phase']} ({100 * top['share']:.0f} %)."]
    if regions:
        r = regions[0]
        words.append(f"By operating region it concentrates in {r['signal']} at "
                     f"{r['region']} ({100 * r['share']:.0f} %).")
    if osc and osc.get("frequency_ratio"):
        fr, dr = osc["frequency_ratio"], osc["damping_ratio_ratio"]
        words.append(f"After the valves close the model oscillates at {fr:.2f}x the measured "
                     f"frequency with {dr:.2f}x its damping ratio.")
    if trend:
        words.append(f"The {trend['signal']} error grows with the opening time by "
                     f"{trend['slope_per_s']:.3g} {trend['unit']}/s (correlation "
                     f"{trend['correlation']:.2f}).")
    return " ".join(words)


def localize_series(evaluation: Evaluation) -> tuple[Shares, Shares]:
    """Shares for isometric pressure series: by cell of each series' readings (each
    plateau's level, which the pulse that starts it sets, and the shape within it, the
    relaxation after the pulse: :func:`identification.series_data.cell_components`), and
    by operating region (pressure band, rest length, contraction)."""
    from .rank import cells_of
    by_cell: dict[str, float] = {}
    by_region: dict[tuple[str, str], float] = {}
    total = 0.0
    several = {k: len({c[k] for c in evaluation.cells}) > 1
               for k in ("rest_length_m", "contraction")}
    for cell in evaluation.cells:
        for c, r in cells_of(cell["resid"], cell.get("segments")).items():
            by_cell[c] = by_cell.get(c, 0.0) + float(np.nansum(r ** 2))
        for s, r in cell["resid"].items():
            r2 = np.where(np.isfinite(r), r ** 2, 0.0)
            total += r2.sum()
            p = cell["meas"][s]
            for lo, hi in PRESSURE_BANDS_KPA:
                key = (s, "pressure " + _band_name(lo, hi, "kPa"))
                by_region[key] = by_region.get(key, 0.0) + r2[(p >= lo) & (p < hi)].sum()
            groups = [("rest_length_m", f"rest length {100 * cell['rest_length_m']:.1f} cm"),
                      ("contraction", f"contraction {100 * cell['contraction']:.1f} %")]
            for k, name in groups:
                if several[k]:
                    by_region[(s, name)] = by_region.get((s, name), 0.0) + r2.sum()
    total = max(total, 1e-300)
    loc = [{"signal": c.split(": ")[0], "phase": c.split(": ")[1] if ": " in c else "all",
            "share": float(v / total)}
           for c, v in sorted(by_cell.items(), key=lambda kv: -kv[1])]
    reg = [{"signal": s, "region": rg, "share": float(v / total)}
           for (s, rg), v in sorted(by_region.items(), key=lambda kv: -kv[1]) if v > 0]
    return loc, reg
