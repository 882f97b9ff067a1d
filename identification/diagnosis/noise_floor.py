"""The noise floor of the data, and how much of a model's held-out error lies above it.

A model that explains the data leaves held-out residuals at the sensors' noise; what lies
above it is structure the model does not have. The floor is estimated from the data
themselves, not from the fit's assumed sigma:

* traces: from each signal's high-frequency content at the full sampling rate. For white
  noise of standard deviation ``s`` the second difference ``y[k+1] - 2 y[k] + y[k-1]`` has
  standard deviation ``sqrt(6) s``, while a smooth signal's is far smaller; the median
  absolute second difference over 0.6745 (robust to the few samples at valve switches),
  over ``sqrt(6)``, median over the experiments;
* steady tables: no repeated or high-rate data, so the floor is the reading resolution
  the fit assumes (``STEADY_SIGMA``), and the report says so.

The share of a signal's held-out mean square above the floor is
``1 - floor^2 / RMSE^2``; :data:`RATIO` decides when that is "structure".
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pam_casadi.experiment import Experiment

from ..datasets import STEADY_SIGMA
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


def steady_floor(signals: Iterable[str]) -> dict[str, float]:
    """Signal -> the reading resolution a steady table's fit assumes."""
    return {s: float(STEADY_SIGMA[s]) for s in signals if s in STEADY_SIGMA}


#: the rig's pressure channel: kPa per count of its 10-bit ADC (festo20 data README)
PRESSURE_COUNT_KPA = 0.7654


def series_floor(signals: Iterable[str]) -> tuple[dict[str, float], str]:
    """Signal -> noise floor of an isometric pressure series [kPa], and its source: the
    pressure channel's count, ``0.77 / sqrt(12)`` per reading (the series hold no
    repeated protocol to measure a scatter from)."""
    floor = {s: PRESSURE_COUNT_KPA / np.sqrt(12) for s in signals}
    return floor, "the pressure channel's count (0.77 kPa / sqrt(12) per reading)"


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
