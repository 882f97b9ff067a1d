"""The noise floor of the data, and how much of a model's held-out error lies above it.

A model that explains the data leaves held-out residuals at the sensors' noise; what lies
above it is structure the model does not have. The floor is estimated from the data
themselves, not from the fit's assumed sigma:

* traces: from each signal's high-frequency content at the full sampling rate. For white
  noise of standard deviation ``s`` the second difference ``y[k+1] - 2 y[k] + y[k-1]`` has
  standard deviation ``sqrt(6) s``, while a smooth signal's is far smaller; the median
  absolute second difference over 0.6745 (robust to the few samples at valve switches),
  over ``sqrt(6)``, median over the experiments; above it, the scatter between repeated
  experiments of one valve schedule (:func:`trace_replicate_floor`);
* steady tables: the reading resolution the fit assumes (``STEADY_SIGMA``), above it the
  scatter between rows of one opening time (:func:`steady_replicate_floor`);
* isometric pressure series and pulse tables: the pressure channel's count, above it the
  pulse-to-pulse scatter of the rise and the drift between repeated tests
  (:func:`rise_floor_layers`, :func:`series_floor_layers`);
* force maps: the force channel's count, above it the scatter between repeated tests of
  one configuration and branch (:func:`replicate_scatter`).

A layer the data do not measure (no repeats) is named as such in the report.

Where a floor has layers (reading resolution, then pulse-to-pulse scatter, then
test-to-test scatter), :func:`floor_layers` splits a model's held-out mean square among
them and the structure above the last one: which part of what remains is repeatability
and which is the model's.

The share of a signal's held-out mean square above the floor is
``1 - floor^2 / RMSE^2``; :data:`RATIO` decides when that is "structure".
"""
from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.experiment import Experiment

from .._typing import FloatArray
from ..datasets import STEADY_SIGMA
from ..heat_exchange import Series
from .cases import Evaluation

#: held-out RMSE / noise floor above which a signal has unexplained structure (at 1.2,
#: 31 % of its mean square is not noise)
RATIO = 1.2


def second_difference_noise(y: ArrayLike) -> float | None:
    """Robust white-noise standard deviation of a uniformly sampled signal (see module)."""
    v = np.asarray(y, float)
    v = v[np.isfinite(v)]
    if v.size < 5:
        return None
    d2 = v[2:] - 2.0 * v[1:-1] + v[:-2]
    return float(np.median(np.abs(d2)) / 0.6745 / np.sqrt(6.0))


def trace_floor(experiments: Sequence[Experiment], signals: Iterable[str]
                ) -> dict[str, float | None]:
    """Signal -> noise floor [the signal's unit] of trace experiments (median over them)."""
    out: dict[str, float | None] = {}
    for s in signals:
        vals = [v for e in experiments
                if (v := second_difference_noise(e.signal(s))) is not None]
        out[s] = float(np.median(vals)) if vals else None
    return out


def schedule_key(e: Experiment) -> tuple[Any, ...]:
    """What makes two trace experiments repeats of one protocol: the same valve commands
    at the same times over the same span (to 0.1 ms)."""
    sch = e.schedule
    return (tuple(np.round(sch.t_s, 4)), tuple(sch.valve1), tuple(sch.valve2),
            round(float(e.duration_s), 4))


def trace_replicate_floor(experiments: Sequence[Experiment], signals: Iterable[str]
                          ) -> dict[str, float | None]:
    """Signal -> the scatter between repeated experiments of one valve schedule
    (:func:`schedule_key`; :func:`replicate_scatter` of the readings against time), None
    where the set holds no repeats or the signal is not measured in them."""
    ids: dict[tuple[Any, ...], int] = {}
    keys = [ids.setdefault(schedule_key(e), len(ids)) for e in experiments]
    out: dict[str, float | None] = {}
    if len(ids) == len(experiments):
        return {s: None for s in signals}   # no two experiments share a schedule
    for s in signals:
        x, y, g, test = [], [], [], []
        for i, (e, k) in enumerate(zip(experiments, keys)):
            v = e.signal(s)
            if v is None or not np.isfinite(v).any():
                continue
            ok = np.isfinite(v)
            x.append(e.t_s[ok])
            y.append(np.asarray(v, float)[ok])
            g += [(k,)] * int(ok.sum())
            test.append(np.full(int(ok.sum()), i))
        out[s] = (replicate_scatter(np.concatenate(x), np.concatenate(y), g,
                                    np.concatenate(test)) if x else None)
    return out


def steady_replicate_floor(table: Mapping[str, Any], signals: Iterable[str]
                           ) -> dict[str, float | None]:
    """Signal -> the scatter between rows of a steady table with the same opening time
    (repeats of one experiment), None without such rows."""
    t_open = np.round(np.asarray(table["t_open_s"], float), 6)
    rows = np.arange(t_open.size)
    out: dict[str, float | None] = {}
    for s in signals:
        y = np.asarray(table[s], float)
        ok = np.isfinite(y)
        out[s] = replicate_scatter(np.zeros(int(ok.sum())), y[ok], list(zip(t_open[ok])),
                                   rows[ok])
    return out


#: names of the floor layers of each kind of data (:func:`floor_layers`)
TRACE_NOISE_LAYER = "sensor noise (high-frequency content of the traces)"
TRACE_REPEAT_LAYER = "scatter between repeated experiments of one valve schedule"
STEADY_READING_LAYER = "reading resolution assumed for the table"
STEADY_REPEAT_LAYER = "scatter between repeated rows of one opening time"


def steady_floor(signals: Iterable[str]) -> dict[str, float]:
    """Signal -> the reading resolution a steady table's fit assumes."""
    return {s: float(STEADY_SIGMA[s]) for s in signals if s in STEADY_SIGMA}


#: the rig's pressure channel: kPa per count of its 10-bit ADC (festo20 data README)
PRESSURE_COUNT_KPA = 0.7654


#: degree of the smooth curve of a rise against the pressure before it (pulse tables and
#: the rises read off pressure series)
SCATTER_DEGREE = 3


def series_rises(data: Mapping[str, Any], series: Sequence[Series]
                 ) -> dict[str, FloatArray]:
    """The rise of each inlet pulse of pressure series, read off the data: the first
    fitted reading after the command minus the reading just before it [kPa].

    Returns
    -------
    dict
        ``rest_length_m``, ``contraction``, ``pulse_ms``, ``test``, ``p_before_kpa``,
        ``p_after_kpa`` (a pulse table's columns, :func:`identification.pulses.
        scatter_residuals` takes it), one entry per pulse with both readings.
    """
    t, p = data["t_s"], data["pressure_kpa"]
    rows: list[tuple[float, float, float, float, float, float]] = []
    for s in series:
        ft = t[s.fit_rows]
        for tc, width, before in s.commands:
            after = np.searchsorted(ft, tc, side="right")
            nxt = [c for c, _, _ in s.commands if c > tc]
            if before < 0 or after >= ft.size or (nxt and ft[after] >= nxt[0]):
                continue
            p0, p1 = p[before], p[s.fit_rows[after]]
            if np.isfinite(p0) and np.isfinite(p1):
                rows.append((s.rest_length_m, s.contraction, 1e3 * width, s.test, p0, p1))
    a = np.array(rows, float).reshape(-1, 6)
    return dict(zip(("rest_length_m", "contraction", "pulse_ms", "test", "p_before_kpa",
                     "p_after_kpa"), a.T))


def rise_floor_layers(table: Mapping[str, Any], reading_kpa: float, rises: int
                      ) -> list[tuple[str, float | None]]:
    """The floor layers [kPa] of data made of inlet pulses (a pulse table, or the rises
    read off pressure series): the reading resolution (``reading_kpa`` per reading,
    ``sqrt(rises)`` readings), with the pulse-to-pulse scatter of the rise about a smooth
    curve of the pressure before it (:func:`identification.pulses.scatter_residuals`,
    pooled), with the drift between repeated tests of one configuration and pulse width
    (their smooth curves compared, :func:`replicate_scatter`; None without repeats)."""
    from ..pulses import scatter_residuals
    reading = float(np.sqrt(rises) * reading_kpa)
    res = scatter_residuals(table, np.arange(len(table["p_before_kpa"])), SCATTER_DEGREE)
    pulse = (float(np.sqrt(np.mean(np.concatenate(list(res.values())) ** 2))) if res
             else None)
    between = None
    if "test" in table and pulse is not None:
        group = list(zip(table["rest_length_m"], table["contraction"], table["pulse_ms"]))
        drift = replicate_scatter(table["p_before_kpa"],
                                  table["p_after_kpa"] - table["p_before_kpa"], group,
                                  table["test"], degree=SCATTER_DEGREE)
        between = None if drift is None else float(np.hypot(pulse, drift))
    return [(READING_LAYER, reading), (PULSE_LAYER, pulse), (REPEAT_LAYER, between)]


READING_LAYER = "reading resolution (the pressure channel's count)"
PULSE_LAYER = "pulse-to-pulse scatter of the rise within a test"
REPEAT_LAYER = "drift between repeated tests of one protocol"


def series_floor_layers(data: Mapping[str, Any], series: Sequence[Series]
                        ) -> list[tuple[str, float | None]]:
    """The floor layers of isometric pressure series [kPa per reading].

    Each series is simulated pulse by pulse from the reading before each pulse, so a
    pulse whose rise differs from its neighbours' by ``e`` (the valve's opening, the
    supply's ripple) offsets every reading after it by about ``e``: the pulse-to-pulse
    scatter of the rises read off the data (:func:`series_rises`) is a floor of the
    readings, and so is the drift between repeated tests (:func:`rise_floor_layers`).
    The reading resolution is one reading's: ``0.77 / sqrt(12)`` kPa.
    """
    layers = rise_floor_layers(series_rises(data, series), PRESSURE_COUNT_KPA / np.sqrt(12),
                               rises=1)
    return layers


def series_floor(signals: Iterable[str],
                 layers: Sequence[tuple[str, float | None]] | None = None
                 ) -> tuple[dict[str, float], str]:
    """Signal -> noise floor of an isometric pressure series [kPa], and its source: the
    top measured layer of ``layers`` (:func:`series_floor_layers`: the rig's pulse-to-
    pulse scatter, the drift between repeats), else the pressure channel's count,
    ``0.77 / sqrt(12)`` per reading."""
    top = floor_layers(1.0, layers) if layers else None
    if top and top["floor"]:
        return {s: top["floor"] for s in signals}, top["source"]
    floor = {s: PRESSURE_COUNT_KPA / np.sqrt(12) for s in signals}
    return floor, "the pressure channel's count (0.77 kPa / sqrt(12) per reading)"


def replicate_scatter(x: ArrayLike, y: ArrayLike, group: Sequence[Any], test: ArrayLike,
                      degree: int | None = None) -> float | None:
    """The scatter of repeated tests of one protocol [unit of ``y``].

    Within each group (same configuration and protocol: rest length, contraction, branch
    or pulse width), each test's ``y(x)`` is compared with the mean of the other tests'
    curves interpolated at its ``x`` (inside their range); the RMS of these deviations
    times ``sqrt((n - 1) / n)`` (a deviation from the mean of ``n - 1`` others has
    ``n / (n - 1)`` times one test's variance) estimates one test's standard deviation
    about the protocol's mean: the pulse-to-pulse scatter and the drift between repeats
    together, what no deterministic model can undercut.

    With ``degree``, each test's curve is instead a least-squares polynomial of that
    degree in ``x`` (tests with fewer than ``degree + 3`` points left out), and the curves
    are compared at each test's points: the drift between repeats alone, without the
    point-to-point scatter about each test's own curve (linear interpolation between
    noisy points would average part of that scatter away).

    Parameters
    ----------
    x, y : array_like
        The abscissa within a test (pressure, the pressure before a pulse, time) and the
        reading compared (force, rise, pressure).
    group : sequence of hashable
        The protocol key of each point.
    test : array_like
        The test (repeat) each point belongs to.
    degree : int, optional
        Compare smooth curves of this degree instead of the readings.

    Returns
    -------
    float or None
        None without any group of two or more tests.
    """
    xv, yv = np.asarray(x, float), np.asarray(y, float)
    tv = np.asarray(test)
    keys = np.asarray([hash(g) for g in group])
    dev: list[FloatArray] = []
    weights: list[float] = []
    for key in np.unique(keys):
        sel = np.flatnonzero(keys == key)
        tests = np.unique(tv[sel])
        if len(tests) < 2:
            continue
        curves: dict[Any, tuple[FloatArray, FloatArray, Any]] = {}
        for t in tests:
            r = sel[tv[sel] == t]
            order = np.argsort(xv[r])
            xt, yt = xv[r][order], yv[r][order]
            if degree is None:
                curves[t] = (xt, yt, None)
            elif xt.size >= degree + 3:
                curves[t] = (xt, yt, np.polyfit(xt, yt, degree))
        n = len(curves)
        if n < 2:
            continue
        for t, (xt, yt, c) in curves.items():
            if c is not None:
                yt = np.polyval(c, xt)
            others = np.array([_curve_at(xt, cu) for u, cu in curves.items() if u != t])
            with warnings.catch_warnings():   # a point outside every other test's range
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(others, axis=0) if len(others) > 1 else others[0]
            ok = np.isfinite(mean)
            dev.append(yt[ok] - mean[ok])
            weights.extend([(n - 1) / n] * int(ok.sum()))
    d = np.concatenate(dev) if dev else np.zeros(0)
    if not d.size:
        return None
    return float(np.sqrt(np.sum(d ** 2 * np.asarray(weights)) / d.size))


def _curve_at(x: FloatArray, curve: tuple[FloatArray, FloatArray, Any]) -> FloatArray:
    """A test's curve (points, or a polynomial over their range) at ``x``; NaN outside."""
    xu, yu, c = curve
    v = np.interp(x, xu, yu) if c is None else np.polyval(c, x)
    return np.where((x >= xu[0]) & (x <= xu[-1]), v, np.nan)


def floor_layers(rmse_value: float, layers: Sequence[tuple[str, float | None]]
                 ) -> dict[str, Any]:
    """Split a held-out mean square among the layers of the floor and the structure above.

    ``layers`` are cumulative floors in increasing order, ``[(name, f_1), (name, f_2),
    ...]`` (each the whole floor up to that layer: reading resolution, then with the
    pulse-to-pulse scatter, then with the test-to-test scatter; None where the data do
    not measure it). Layer ``i`` holds ``(f_i^2 - f_(i-1)^2) / RMSE^2`` of the mean
    square, the structure ``1 - f_last^2 / RMSE^2`` (each clipped to what is left).

    Returns
    -------
    dict
        ``floor`` (the top measured layer), ``source`` (its name), ``layers``: per layer
        ``name``, ``floor``, ``share``; ``structure_share``; ``ratio`` (RMSE / floor).
    """
    rows: list[dict[str, Any]] = []
    prev2, left = 0.0, 1.0
    top: float | None = None
    source: str | None = None
    ms = rmse_value ** 2 if rmse_value else 0.0
    for name, f in layers:
        if f is None or not np.isfinite(f):
            rows.append({"name": name, "floor": None, "share": None})
            continue
        f2 = max(f ** 2, prev2)
        share = min(left, (f2 - prev2) / ms) if ms else 0.0
        rows.append({"name": name, "floor": float(np.sqrt(f2)), "share": float(share)})
        left -= share
        prev2, top, source = f2, float(np.sqrt(f2)), name
    return {"floor": top, "source": source, "layers": rows,
            "structure_share": float(max(0.0, left)) if ms else 0.0,
            "ratio": float(rmse_value / top) if top else float("inf")}


def floor_rms(evaluation: Evaluation, floor: Mapping[str, float | None]) -> float | None:
    """The pooled weighted held-out RMS ``evaluation`` would have with every signal's
    residuals at its noise floor (same signals, samples and weights)::

        rms_floor^2 = sum_s SSE_s (f_s / RMSE_s)^2 / n

    ``SSE_s``: the signal's sum of squared weighted residuals, ``f_s`` its floor, ``RMSE_s``
    its RMSE in its unit. ``evaluation.rms / rms_floor`` of the baseline estimates the
    largest held-out cut a model can show on these data (what the data leave to explain;
    an estimate, as the floor is: a right model may come out a few per cent past it).
    Signals without a finite held-out residual are left out; None where a measured signal
    has no floor (or no error at all).
    """
    sse, n = 0.0, 0
    for s, r in evaluation.rmse.items():
        parts = [c["resid"][s] for c in evaluation.cells if s in c["resid"]]
        res = np.concatenate(parts) if parts else np.zeros(0)
        res = res[np.isfinite(res)]
        if r is None or not np.isfinite(r) or res.size == 0:
            continue  # not measured on the held-out part
        f = floor.get(s)
        if not f or not r:
            return None
        sse += float(np.sum(res ** 2)) * (f / r) ** 2
        n += res.size
    return float(np.sqrt(sse / n)) if n else None


def _phase_of_excess(localization: Sequence[Mapping[str, Any]] | None, signal: str
                     ) -> str | None:
    """The phase holding the largest share of ``signal``'s held-out error, if known."""
    rows = [r for r in (localization or []) if r["signal"] == signal]
    return max(rows, key=lambda r: r["share"])["phase"] if rows else None


def assess(holdout_rmse: Mapping[str, float | None], floor: Mapping[str, float | None],
           localization: Sequence[Mapping[str, Any]] | None = None,
           source: str = "high-frequency content") -> dict[str, Any]:
    """Whether a model's held-out error stays above the noise floor, where, and how much.

    Parameters
    ----------
    holdout_rmse : dict
        Signal -> held-out RMSE of the model (None where not measured).
    floor : dict
        Signal -> noise floor (:func:`trace_floor`, :func:`steady_floor`).
    localization : list of dict, optional
        The localisation's shares (:func:`.localize.localize_traces`: ``signal``,
        ``phase``, ``share``) of the model assessed.

    Returns
    -------
    dict
        ``floor`` and ``source``; ``signals``: per signal ``rmse``, ``floor``, ``ratio``,
        ``structured_share`` (of its held-out mean square), ``phase`` (where most of its
        error is); ``remains`` (a signal's ratio at least :data:`RATIO`),
        ``structured_share`` (of the whole held-out mean square, each signal in units of
        its floor), ``worst`` (the signal with the largest ratio).
    """
    rows: dict[str, dict[str, Any]] = {}
    num, den = 0.0, 0.0
    for s, r in holdout_rmse.items():
        f = floor.get(s)
        if r is None or not f:
            continue
        ratio = r / f
        share = max(0.0, 1.0 - 1.0 / ratio ** 2)
        rows[s] = {"rmse": float(r), "floor": float(f), "ratio": float(ratio),
                   "structured_share": float(share),
                   "phase": _phase_of_excess(localization, s)}
        num += ratio ** 2 - min(ratio ** 2, 1.0)
        den += ratio ** 2
    worst = max(rows, key=lambda s: rows[s]["ratio"]) if rows else None
    return {"floor": floor, "source": source, "ratio_threshold": RATIO, "signals": rows,
            "remains": bool(worst and rows[worst]["ratio"] >= RATIO),
            "structured_share": float(num / den) if den else 0.0, "worst": worst}
