"""Cross-validated choice of the free set (``pam identify --select``).

Candidates are nested free sets (:data:`CANDIDATES`, smallest first), each with the force
surface freed as the identification's ``force_poly`` says. Every candidate is fitted on
every fold's training rows and scored on its held-out rows:

- **row folds**: the steady rows dealt round-robin into ``n_row_folds`` folds (rows
  ``j, j + K, j + 2K, ...``: every fold spans the whole range of openings, an
  interpolation check);
- **extrapolation fold** (tables of at least eight rows): the shortest two thirds of the
  openings fitted, the longest third predicted;
- **experiment folds** (trace data): one experiment held out per fold.

A fold's score is the held-out RMSE of each column divided by its measurement standard
deviation (:data:`.datasets.STEADY_SIGMA`, the same weights the fit uses), root-mean-
squared over the columns: 1 means "within the noise". A candidate's score is the mean over
folds, with its standard error. **One-standard-error rule** (Hastie, Tibshirani &
Friedman, *Elements of Statistical Learning*, sec. 7.10): among the candidates with no
fitted parameter on a bound in any fold (a bound is a failure of the structure, not a
result) and no failed fit, the smallest whose mean score is within one standard error of
the best mean wins: a smaller set that predicts as well is preferred.
"""
from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pam_casadi.errors import PamError, SolverError
from pam_casadi.model import ActuatorModel
from pam_casadi.results import JsonResult

from ._identify import IdentifySettings, identify
from ._typing import Columns, FloatArray, IntArray
from .datasets import STEADY_SIGMA
from .problem import resolve_free
from .report import bounds_hit

_log = logging.getLogger(__name__)

#: Candidate free sets (before the force surface is added), smallest first. Each adds one
#: physical group to the last: the valve's effective conductance and the mounting spring;
#: the mounting geometry (initial contraction, gear radius); the dead volume and the
#: mounting asymmetry; the damper (which steady rows cannot see: a control candidate).
CANDIDATES = {
    "valve+spring": ["C_m3_per_s_pa", "K_S_N"],
    "+geometry": ["C_m3_per_s_pa", "K_S_N", "k0", "r_m"],
    "+volume,asymmetry": ["C_m3_per_s_pa", "K_S_N", "k0", "r_m", "dead_volume_m3",
                          "k0_offset"],
    "default": ["R_m2s", "k0", "C_m3_per_s_pa", "dead_volume_m3", "r_m", "k0_offset",
                "K_S_N"],
}


@dataclass
class Selection(JsonResult):
    """Result of :func:`select_free_set`.

    Attributes
    ----------
    rows : list of dict
        Per candidate: ``name``, ``free``, ``fold_scores`` (per fold, ``inf`` where the fit
        failed), ``mean``, ``se``, ``extrapolation`` (the extrapolation fold's score),
        ``on_bound`` (fold name -> parameters on a bound), ``failed`` (fold names).
    folds : list of dict
        ``name`` and the 1-based held-out ``rows``.
    chosen : str
        The winning candidate's name.
    threshold : float
        Best admissible mean plus its standard error.
    """

    rows: list[dict[str, Any]]
    folds: list[dict[str, Any]]
    chosen: str | None
    threshold: float
    rule: str = field(default="one-standard-error")

    @property
    def free(self) -> list[str]:
        """The chosen free set; :class:`PamError` when no candidate is admissible."""
        if self.chosen is None:
            raise PamError("model selection: every candidate failed a fold or put a "
                           "parameter on a bound, a failure of the model structure (see the "
                           "table above)")
        return next(r["free"] for r in self.rows if r["name"] == self.chosen)

    def to_dict(self) -> dict[str, Any]:
        """The selection in JSON types (``inf`` scores as None)."""
        clean = _finite_or_none
        return {"rule": self.rule, "chosen": self.chosen, "threshold": clean(self.threshold),
                "folds": self.folds,
                "candidates": [{**r, "fold_scores": [clean(s) for s in r["fold_scores"]],
                                "mean": clean(r["mean"]), "se": clean(r["se"]),
                                "extrapolation": clean(r["extrapolation"])}
                               for r in self.rows]}

    def report(self) -> str:
        """Markdown table of every candidate's fold scores, and the choice."""
        f = _score_cell
        lines = ["## model selection (cross-validated, one-standard-error rule)", "",
                 "Folds: " + "; ".join(f"{d['name']} holds out rows {d['rows']}"
                                       for d in self.folds) + ".", "",
                 "Score: held-out RMSE per column / its sigma, RMS over the columns, mean "
                 "over folds (1 = within the measurement noise).", "",
                 "| candidate | free | " + " | ".join(d["name"] for d in self.folds)
                 + " | mean +- se | on a bound |",
                 "| --- | --- | " + " | ".join("---" for _ in self.folds) + " | --- | --- |"]
        for r in self.rows:
            ob = "; ".join(f"{k}: {', '.join(v)}" for k, v in r["on_bound"].items()) or "-"
            mark = " **(chosen)**" if r["name"] == self.chosen else ""
            lines.append(f"| {r['name']}{mark} | {len(r['free'])} | "
                         + " | ".join(f(s) for s in r["fold_scores"])
                         + f" | {f(r['mean'])} +- {f(r['se'])} | {ob} |")
        if self.chosen is None:
            return "\n".join(lines + ["", "**No admissible candidate**: every one failed a "
                                       "fold or put a parameter on a bound, a failure of "
                                       "the model structure, not a result."]) + "\n"
        lines += ["", f"Chosen: **{self.chosen}**, the smallest admissible candidate with a "
                  f"mean score within one standard error of the best ({self.threshold:.2f})."
                  " A candidate with a parameter on a bound or a failed fit in any fold is "
                  "not admissible (a failure of the model structure)."]
        return "\n".join(lines) + "\n"


def _finite_or_none(x: float) -> float | None:
    """``x`` as a float, None (JSON null) where it is not finite."""
    return None if not np.isfinite(x) else float(x)


def _score_cell(x: float) -> str:
    """A table cell of a fold score: ``failed`` where it is not finite."""
    return "failed" if not np.isfinite(x) else f"{x:.2f}"


def folds_for(t_open: Sequence[float] | FloatArray, n_row_folds: int = 3
              ) -> list[tuple[str, IntArray]]:
    """The folds of a steady table: ``[(name, 0-based held-out rows)]``."""
    n = len(t_open)
    if n < 2 * n_row_folds:
        raise PamError(f"--select needs at least {2 * n_row_folds} steady rows, got {n}")
    out = [(f"rows {j + 1}::{n_row_folds}", np.arange(j, n, n_row_folds))
           for j in range(n_row_folds)]
    if n >= 8:
        order = np.argsort(np.asarray(t_open, float), kind="stable")
        out.append(("extrapolation", np.sort(order[int(round(2 * n / 3)):])))
    return out


def fold_score(holdout_rmse: Mapping[str, float | None],
               sigma: Mapping[str, float] = STEADY_SIGMA) -> float:
    """RMS over the columns of held-out RMSE / sigma (``inf`` if a column is missing)."""
    v = [rm / sigma[c] for c in sigma if (rm := holdout_rmse.get(c)) is not None]
    return float(np.sqrt(np.mean(np.square(v)))) if v else float("inf")


def choose(rows: Sequence[Mapping[str, Any]]) -> tuple[str | None, float]:
    """Name of the one-standard-error winner among scored ``rows`` (smallest first)."""
    ok = [r for r in rows if not r["on_bound"] and not r["failed"]]
    if not ok:
        return None, float("inf")
    best = min(ok, key=lambda r: r["mean"])
    threshold = best["mean"] + best["se"]
    win = min((r for r in ok if r["mean"] <= threshold), key=lambda r: len(r["free"]))
    return win["name"], threshold


def select_free_set(model: ActuatorModel, steady: Columns, settings: IdentifySettings,
                    candidates: Mapping[str, Sequence[str]] | None = None,
                    n_row_folds: int = 3) -> Selection:
    """Score every candidate on every fold and choose by the one-standard-error rule.

    Parameters
    ----------
    model : ActuatorModel
        Start and fixed values.
    steady : dict
        Steady-state table.
    settings : IdentifySettings
        As for :func:`identification.identify` (``force_poly`` adds the force surface to
        every candidate); each fold is fitted from one start.
    """
    candidates = candidates or CANDIDATES
    folds = folds_for(steady["t_open_s"], n_row_folds)
    fit_settings = settings.fit.replace(n_starts=1)
    cv_settings = dataclasses.replace(settings, fit=fit_settings)
    rows = []
    for name, names in candidates.items():
        free = resolve_free(names, settings.force_poly)
        scores: list[float] = []
        on_bound: dict[str, list[str]] = {}
        failed: list[str] = []
        extra = float("nan")
        for fname, hold in folds:
            _log.info(f"  {name} ({len(free)} free), fold {fname} ...")
            try:
                res = identify(model, free=free, settings=cv_settings, steady=steady,
                               holdout_rows=hold, log_level=logging.DEBUG)
            except (PamError, SolverError, RuntimeError) as e:
                failed.append(fname)
                scores.append(float("inf"))
                _log.info(f"    failed: {str(e).splitlines()[0][:120]}")
                continue
            hit = bounds_hit(res.fit)
            if hit:
                on_bound[fname] = [f"{n} ({side} {bd:g})" for n, side, bd in hit]
            scores.append(fold_score(res.scores["steady"]["holdout"]["model"]))
            if fname == "extrapolation":
                extra = scores[-1]
        s = np.array(scores)
        mean = float(np.mean(s))
        se = float(np.std(s, ddof=1) / np.sqrt(len(s))) if np.all(np.isfinite(s)) \
            else float("inf")
        rows.append({"name": name, "free": free, "fold_scores": scores, "mean": mean,
                     "se": se, "extrapolation": extra, "on_bound": on_bound,
                     "failed": failed})
    chosen, threshold = choose(rows)
    return Selection(rows, [{"name": n, "rows": [int(r) + 1 for r in h]} for n, h in folds],
                     chosen, threshold)
