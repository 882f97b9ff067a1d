"""Figures (matplotlib, headless-safe: the Agg backend, files only)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

if TYPE_CHECKING:
    from .simulate import Trace


def _save(fig: Figure, path: Path | str) -> Path | str:
    """Write ``fig`` to ``path`` and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trace_plot(trace: Trace, path: Path | str, title: str = "",
               measured: Mapping[str, ArrayLike] | None = None) -> Path | str:
    """Angle, pressures and forces of one trace; optional measured trace dict overlaid."""
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    ax[0].plot(trace.t_s, trace.y["theta_deg"], label="model")
    ax[1].plot(trace.t_s, trace.y["p1_kpa"], label="p1 model")
    ax[1].plot(trace.t_s, trace.y["p2_kpa"], label="p2 model")
    ax[2].plot(trace.t_s, trace.y["force1_n"], label="F1")
    ax[2].plot(trace.t_s, trace.y["force2_n"], label="F2")
    if measured is not None:
        ax[0].plot(measured["t_s"], measured["theta_deg"], "k.", ms=2, label="measured")
        ax[1].plot(measured["t_s"], measured["p1_kpa"], "k.", ms=2, label="measured")
        ax[1].plot(measured["t_s"], measured["p2_kpa"], "k.", ms=2)
    ax[0].set_ylabel("theta [deg]")
    ax[1].set_ylabel("gauge pressure [kPa]")
    ax[2].set_ylabel("muscle force [N]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    ax[0].set_title(title)
    return _save(fig, path)


def response_family(traces: Mapping[str, Trace], key: str, ylabel: str, path: Path | str,
                    title: str,
                    finals: Mapping[str, Sequence[tuple[float, str]]] | None = None) -> Path | str:
    """One signal for several experiments (the paper's Figs. 8-16)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, tr in traces.items():
        line, = ax.plot(tr.t_s, tr.y[key], label=label)
        if finals and label in finals:
            for value, style in finals[label]:
                ax.axhline(value, color=line.get_color(), ls=style, lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def relative_errors(t_open: ArrayLike, errors: Mapping[str, tuple[ArrayLike, ArrayLike]],
                    path: Path | str, title: str) -> Path | str:
    """Relative errors of predicted steady-state values against T0 (the paper's Fig. 7)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, (ours, paper) in errors.items():
        line, = ax.plot(t_open, ours, "o-", label=f"{label} (ours)")
        ax.plot(t_open, paper, "x--", color=line.get_color(), label=f"{label} (paper model)")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("valve opening T0 [s]")
    ax.set_ylabel("relative error vs measured [%]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


def force_surface(ds: Mapping[str, Any], coefficients: Sequence[float], path: Path | str,
                  limits: tuple[float, float] = (0, 1200)) -> Path | str:
    """Datasheet points and the fitted polynomial (the paper's Figs. 3-4)."""
    from .force import polynomial
    fig, ax = plt.subplots(figsize=(7, 4.5))
    k = np.linspace(-0.04, 0.25, 200)
    for p in np.unique(ds["pressure_kpa"]):
        sel = ds["pressure_kpa"] == p
        line, = ax.plot(ds["contraction"][sel] * 100, ds["force_n"][sel], "o", ms=3)
        f = np.clip(polynomial(k, p, coefficients), *limits)
        ax.plot(k * 100, f, "-", color=line.get_color(), lw=1, label=f"{p:g} kPa")
    ax.set_xlabel("contraction [%]")
    ax.set_ylabel("static force [N]")
    ax.set_title("FESTO MAS-20 datasheet (dots) and eq. (3) fit, limited to [0, 1200] N")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)
