"""The fleet report, from the result files alone: ``fleet.csv``, ``fleet.md``, plots.

Trend test, per actuator and parameter, on the daily estimates ``y_i +- s_i`` (days
``x_i`` since the actuator's first log; undetermined estimates left out):

- *slope*: weighted least squares of ``y = a + b x`` with weights ``1 / s_i^2``. Its
  standard error is the one the daily standard errors imply, scaled up by the Birge ratio
  ``sqrt(chi2 / (n - 2))`` when the scatter is larger than they say; 95 % interval and
  p-value from Student's t with ``n - 2`` degrees of freedom.
- *change point*: a mean shift between two consecutive days (a step: tube change) or a
  hinge (flat, then linear from a day on: a leak that starts), each location with at least
  two days on either side, the one with the least weighted chi2. It is *clear* when it
  beats the straight line by ``chi2_line - chi2_cp >= 13.8 s^2`` (the chi-square(1) value
  at p = 0.0002, about p < 0.001 after the few locations tried; ``s^2 = max(1, chi2_cp /
  (n - 3))``).
- *flagged*: a slope with p < 0.001 or a clear change point, and a change over the days
  seen of at least :data:`RELEVANT` of the parameter's typical magnitude (its median
  estimate, or its scale in the parameter table where that is near zero).

Ranking: each actuator's drift from its own first days (last estimate against the weighted
mean of the first two days, largest change among the parameters that moved by at least 3
standard errors, in % of the typical magnitude), and its distance from the fleet (last
estimate against the fleet's median of last estimates, in % and in robust z = distance /
(1.4826 MAD)).
"""
from __future__ import annotations

import json
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from pam_casadi.data import write_csv
from pam_casadi.errors import PamError
from pam_casadi.io import write_text_safely
from pam_casadi.params import NAMES, SPEC_BY_NAME, default_parameters

from ._types import Echo, Record

if TYPE_CHECKING:
    from matplotlib.axes import Axes

FloatArray: TypeAlias = NDArray[np.float64]
#: ``{actuator: {parameter: (days, values, standard errors, dates)}}``
Series: TypeAlias = dict[str, dict[str, tuple[FloatArray, FloatArray, FloatArray, list[str]]]]

FIRST = ["actuator", "date", "job", "status", "verdict"]
#: A change smaller than this fraction of the typical magnitude is not flagged.
RELEVANT = 0.02
P_SLOPE = 1e-3
CHI2_CP = 13.8
SIGNALS = ["theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n", "p1_final_kpa",
           "p2_final_kpa", "k2_final_percent", "theta_final_deg"]


def load_records(out: Path | str) -> list[Record]:
    """Every result record in ``out/results``, sorted by actuator and date."""
    folder = Path(out) / "results"
    if not folder.is_dir():
        raise PamError(f"{out}: no results/ folder (run `pam fleet MANIFEST --out {out}`)")
    recs = []
    for f in sorted(folder.glob("*.json")):
        try:
            rec = json.loads(f.read_text())
        except (OSError, ValueError) as e:
            raise PamError(f"{f}: unreadable result file: {e}") from None
        if not isinstance(rec, dict) or not {"actuator", "date", "status"} <= set(rec):
            raise PamError(f"{f}: not a fleet result file")
        recs.append(rec)
    if not recs:
        raise PamError(f"{folder}: no result files")
    return sorted(recs, key=lambda r: (r["actuator"], r["date"]))


# -- the table ---------------------------------------------------------------------------------
def fleet_table(records: Sequence[Record]) -> tuple[list[str], list[dict[str, Any]]]:
    """``(columns, rows)`` of ``fleet.csv``: the first columns :data:`FIRST`, then each
    fitted parameter with its standard error and 95 % interval, held-out RMSE per signal,
    effect sizes, the error of a failed row."""
    pars = [n for n in NAMES if any(n in (r.get("parameters") or {}) for r in records)]
    sig = [s for s in SIGNALS if any((r.get("holdout_rmse") or {}).get(s) is not None
                                      for r in records)]
    eff = sorted({e for r in records for e in (r.get("effects") or {})})
    cols = list(FIRST)
    for p in pars:
        cols += [p, f"{p}_std_error", f"{p}_ci95_low", f"{p}_ci95_high"]
    cols += [f"holdout_rmse_{s}" for s in sig] + [f"effect_{e}" for e in eff] + ["error"]
    rows = []
    for r in records:
        row: dict[str, Any] = {c: None for c in cols}
        row.update(actuator=r["actuator"], date=r["date"], job=r.get("job", ""),
                   status=r["status"], verdict=r.get("verdict") or "",
                   error=(r.get("error") or "").replace("\n", " ").replace(",", ";"))
        for p, u in (r.get("parameters") or {}).items():
            if p in pars:
                ci = u.get("ci95") or (None, None)
                row.update({p: u["value"], f"{p}_std_error": u.get("std_error"),
                            f"{p}_ci95_low": ci[0], f"{p}_ci95_high": ci[1]})
        for s, v in (r.get("holdout_rmse") or {}).items():
            if s in sig:
                row[f"holdout_rmse_{s}"] = v
        for e, v in (r.get("effects") or {}).items():
            row[f"effect_{e}"] = v if not isinstance(v, list) else v[0]
        rows.append(row)
    return cols, rows


# -- trend test ----------------------------------------------------------------------------------
def _wls(x: FloatArray, y: FloatArray, w: FloatArray,
         design: FloatArray) -> tuple[FloatArray, float, FloatArray]:
    a = design * np.sqrt(w)[:, None]
    coef, *_ = np.linalg.lstsq(a, y * np.sqrt(w), rcond=None)
    res = y - design @ coef
    return np.asarray(coef, float), float(np.sum(w * res ** 2)), a


def change_point(x: ArrayLike, y: ArrayLike, se: ArrayLike) -> dict[str, Any] | None:
    """Best step or hinge (see the module docstring): dict or None (fewer than 5 days)."""
    x, y, se = (np.asarray(v, float) for v in (x, y, se))
    n = x.size
    w = 1 / se ** 2
    best: dict[str, Any] | None = None
    for k in range(2, n - 1):  # step: days [0, k) and [k, n)
        d = np.column_stack([np.ones(n), (np.arange(n) >= k).astype(float)])
        coef, chi2, _ = _wls(x, y, w, d)
        if best is None or chi2 < best["chi2"]:
            best = {"kind": "step", "index": k, "at_day": float(x[k]), "chi2": chi2,
                    "size": float(coef[1])}
    for j in range(1, n - 2):  # hinge: flat to day j, linear after
        d = np.column_stack([np.ones(n), np.maximum(0.0, x - x[j])])
        coef, chi2, _ = _wls(x, y, w, d)
        if best is None or chi2 < best["chi2"]:
            best = {"kind": "hinge", "index": j, "at_day": float(x[j]), "chi2": chi2,
                    "size": float(coef[1] * (x[-1] - x[j])), "slope_after": float(coef[1])}
    return best


def trend_test(x: ArrayLike, y: ArrayLike, se: ArrayLike, typical: float) -> dict[str, Any]:
    """Slope with interval, change point, flag (see the module docstring).

    Parameters
    ----------
    x : array_like
        Days since the first log.
    y, se : array_like
        Daily estimates and their standard errors (> 0).
    typical : float
        The parameter's typical magnitude (relevance threshold :data:`RELEVANT` of it).
    """
    x, y, se = (np.asarray(v, float) for v in (x, y, se))
    n = x.size
    out: dict[str, Any] = {"n": int(n), "slope_per_day": None, "slope_se": None,
                           "slope_ci95": None, "p_value": None, "birge": None,
                           "change_point": None, "flagged": False, "reason": "",
                           "typical": typical}
    if n < 3 or np.ptp(x) == 0:
        out["reason"] = "fewer than three days"
        return out
    se = np.maximum(se, 1e-12 * max(abs(typical), 1e-300))
    w = 1 / se ** 2
    coef, chi2, a = _wls(x, y, w, np.column_stack([np.ones(n), x]))
    cov = np.linalg.inv(a.T @ a)
    dof = n - 2
    birge = max(1.0, math.sqrt(chi2 / dof))
    sb = math.sqrt(cov[1, 1]) * birge
    b = float(coef[1])
    tq = float(stats.t.ppf(0.975, dof))
    p = float(2 * stats.t.sf(abs(b) / sb, dof)) if sb > 0 else 0.0
    out.update(slope_per_day=b, slope_se=sb, slope_ci95=[b - tq * sb, b + tq * sb],
               p_value=p, birge=birge, chi2_line=chi2)
    rel_slope = abs(b) * np.ptp(x) / typical
    reasons = []
    if p < P_SLOPE and rel_slope >= RELEVANT:
        reasons.append(f"slope {b:.3g}/day (p = {p:.1g})")
    if n >= 5:
        cp = change_point(x, y, se)
        assert cp is not None  # five days or more
        s2 = max(1.0, cp["chi2"] / max(n - 3, 1))
        cp["clear"] = bool(chi2 - cp["chi2"] >= CHI2_CP * s2
                           and abs(cp["size"]) / typical >= RELEVANT)
        out["change_point"] = cp
        if cp["clear"]:
            reasons.append(f"{cp['kind']} at day {cp['at_day']:g} ({cp['size']:+.3g})")
    out["flagged"] = bool(reasons)
    out["reason"] = "; ".join(reasons)
    return out


def _typical(name: str, values: FloatArray) -> float:
    med = float(np.median(np.abs(values))) if len(values) else 0.0
    scale = default_parameters().scale_of(name)
    return med if med > 0.1 * scale else scale


def _series(records: Sequence[Record]) -> Series:
    """``{actuator: {param: (days, values, se, dates)}}`` of the determined ok estimates."""
    import datetime
    out: dict[str, dict[str, list[tuple[datetime.date, float, float]]]] = {}
    for r in records:
        if r["status"] != "ok":
            continue
        out.setdefault(r["actuator"], {})
        for p, u in (r.get("parameters") or {}).items():
            if u.get("std_error") and u["std_error"] > 0 and u.get("determined", True):
                out[r["actuator"]].setdefault(p, []).append(
                    (datetime.date.fromisoformat(r["date"]), u["value"], u["std_error"]))
    series = {}
    for act, pars in out.items():
        first = min(d for v in pars.values() for d, _, _ in v)
        series[act] = {p: (np.array([(d - first).days for d, _, _ in v], float),
                           np.array([y for _, y, _ in v]), np.array([s for _, _, s in v]),
                           [d.isoformat() for d, _, _ in v])
                       for p, v in pars.items()}
    return series


def analyze(records: Sequence[Record]) -> dict[str, Any]:
    """Trend tests per actuator and parameter, and the ranking."""
    series = _series(records)
    trends: dict[str, dict[str, dict[str, Any]]] = {}
    for act, pars in series.items():
        trends[act] = {}
        for p, (x, y, s, dates) in pars.items():
            t = trend_test(x, y, s, _typical(p, y))
            if t["change_point"]:
                t["change_point"]["date"] = dates[t["change_point"]["index"]]
            trends[act][p] = t
    return {"trends": trends, "ranking": _ranking(series)}


def _ranking(series: Series) -> list[dict[str, Any]]:
    last: dict[str, dict[str, tuple[float, float]]] = {}
    own: dict[str, dict[str, Any]] = {}
    for act, pars in series.items():
        best: dict[str, Any] = {"parameter": None, "change_percent": 0.0, "z": 0.0}
        for p, (_, y, s, _) in pars.items():
            if y.size < 2:
                continue
            k = min(2, y.size - 1)
            w = 1 / s[:k] ** 2
            base, base_se = float(np.sum(w * y[:k]) / w.sum()), float(1 / math.sqrt(w.sum()))
            d = y[-1] - base
            z = abs(d) / math.hypot(s[-1], base_se)
            rel = 100 * abs(d) / _typical(p, y)
            if z >= 3 and rel > best["change_percent"]:
                best = {"parameter": p, "change_percent": rel, "z": z, "change": float(d)}
            last.setdefault(p, {})[act] = (y[-1], _typical(p, y))
        own[act] = best
    fleet: dict[str, dict[str, Any]] = {
        act: {"parameter": None, "distance_percent": 0.0, "robust_z": 0.0} for act in series}
    for p, vals in last.items():
        if len(vals) < 3:
            continue
        v = np.array([a for a, _ in vals.values()])
        med = float(np.median(v))
        mad = 1.4826 * float(np.median(np.abs(v - med)))
        for act, (val, typ) in vals.items():
            rel = 100 * abs(val - med) / typ
            rz = abs(val - med) / mad if mad > 0 else 0.0
            if rel > fleet[act]["distance_percent"]:
                fleet[act] = {"parameter": p, "distance_percent": rel, "robust_z": rz}
    order = sorted(series, key=lambda a: (-own[a]["change_percent"],
                                          -fleet[a]["distance_percent"]))
    return [{"actuator": a, "own": own[a], "fleet": fleet[a]} for a in order]


# -- plots and text ------------------------------------------------------------------------------
def parameter_plot(records: Sequence[Record], param: str, path: Path | str,
                   flagged: Collection[str] = ()) -> None:
    """One parameter over time per actuator, with its 95 % interval (headless)."""
    import datetime

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    _draw(ax, records, param, flagged, datetime)
    fig.autofmt_xdate()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw(ax: Axes, records: Sequence[Record], param: str, flagged: Collection[str],
          datetime: ModuleType) -> None:
    acts = sorted({r["actuator"] for r in records})
    unit = SPEC_BY_NAME[param].unit
    for act in acts:
        pts = [(datetime.date.fromisoformat(r["date"]), r["parameters"][param])
               for r in records if r["actuator"] == act and r["status"] == "ok"
               and param in (r.get("parameters") or {})]
        if not pts:
            continue
        d = [a for a, _ in pts]
        v = np.array([u["value"] for _, u in pts])
        ci = [u.get("ci95") or [u["value"], u["value"]] for _, u in pts]
        err = np.abs(np.array([[c[0] for c in ci], [c[1] for c in ci]]) - v)
        hot = act in flagged
        ax.errorbar(d, v, yerr=err, marker="o", ms=4 if hot else 3, capsize=2,
                    lw=2 if hot else 0.8, alpha=1 if hot else 0.6,
                    label=act + (" (drift)" if hot else ""))
    import matplotlib.dates as mdates
    days = sorted({datetime.date.fromisoformat(r["date"]) for r in records})
    if len(days) <= 10:
        ax.set_xticks(days)
    ax.xaxis.set_major_formatter(mdates.DateFormatter("%m-%d"))
    ax.set_title(param)
    ax.set_ylabel(f"{param} [{unit}]")
    ax.legend(fontsize=7, ncol=2)


def summary_plot(records: Sequence[Record], params: Sequence[str],
                 flagged_by_param: Mapping[str, Collection[str]], path: Path | str) -> None:
    """Several parameters side by side (the README's figure)."""
    import datetime

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(params)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
    for ax, p in zip(axes[0], params):
        _draw(ax, records, p, flagged_by_param.get(p, ()), datetime)
        ax.tick_params(axis="x", labelrotation=45, labelsize=7)
    fig.suptitle("pam fleet: daily estimates with 95 % intervals (thick: flagged drift)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v: float | None) -> str:
    return "" if v is None else f"{v:.4g}"


def markdown(records: Sequence[Record], analysis: Mapping[str, Any], plots: Sequence[str]) -> str:
    n_ok = sum(r["status"] == "ok" for r in records)
    lines = ["# pam fleet report", "",
             f"{len(records)} actuator-days of {len({r['actuator'] for r in records})} "
             f"actuators; {n_ok} ok, {len(records) - n_ok} failed. Jobs: "
             + ", ".join(sorted({r.get('job', '') for r in records})) + ".", "",
             "## Actuators needing attention", "",
             "| rank | actuator | flagged drifts | largest change from its first days | "
             "farthest from the fleet |", "| --- | --- | --- | --- | --- |"]
    tr = analysis["trends"]
    for i, rk in enumerate(analysis["ranking"], 1):
        a = rk["actuator"]
        fl = [f"{p}: {t['reason']}" for p, t in tr.get(a, {}).items() if t["flagged"]]
        o, f = rk["own"], rk["fleet"]
        own = (f"{o['parameter']} {o['change_percent']:.1f} % ({o['z']:.0f} s.e.)"
               if o["parameter"] else "none beyond 3 s.e.")
        fl_txt = "; ".join(fl) or "none"
        far = (f"{f['parameter']} {f['distance_percent']:.1f} % (robust z "
               f"{f['robust_z']:.1f})" if f["parameter"] else "")
        lines.append(f"| {i} | {a} | {fl_txt} | {own} | {far} |")
    lines += ["", "## Trend per actuator and parameter", "",
              "Slope per day with its 95 % interval (weighted least squares on the daily "
              "estimates, Birge-scaled), p-value, change point if clear. Test: see "
              "`pam_app/fleet_report.py`.", "",
              "| actuator | parameter | n | slope / day | 95 % interval | p | change point | "
              "flagged |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for a in sorted(tr):
        for p, t in tr[a].items():
            cp = t["change_point"]
            cp_txt = (f"{cp['kind']} from {cp['date']} ({cp['size']:+.3g})"
                      if cp and cp.get("clear") else "")
            ci = t["slope_ci95"] or [None, None]
            lines.append(f"| {a} | {p} | {t['n']} | {_fmt(t['slope_per_day'])} | "
                         f"[{_fmt(ci[0])}, {_fmt(ci[1])}] | {_fmt(t['p_value'])} | {cp_txt} | "
                         f"{'**yes**' if t['flagged'] else ''} |")
    failed = [r for r in records if r["status"] != "ok"]
    if failed:
        lines += ["", "## Failed rows", ""]
        lines += [f"- row {r.get('row')} ({r['actuator']} {r['date']}): {r.get('error')}"
                  for r in failed]
    lines += ["", "## Plots", ""] + [f"![{Path(p).stem}]({p})" for p in plots]
    return "\n".join(lines) + "\n"


def write_report(out: Path | str, echo: Echo | None = print) -> dict[str, Any]:
    """Rebuild ``fleet.csv``, ``fleet.md``, ``trends.json`` and ``plots/`` from the result
    files in ``out/results`` alone; returns the analysis."""
    out = Path(out)
    records = load_records(out)
    cols, rows = fleet_table(records)
    write_csv(out / "fleet.csv", cols, {c: [r[c] for r in rows] for c in cols}, force=True)
    analysis = analyze(records)
    (out / "plots").mkdir(exist_ok=True)
    flagged: dict[str, set[str]] = {}
    for a, pars in analysis["trends"].items():
        for p, t in pars.items():
            if t["flagged"]:
                flagged.setdefault(p, set()).add(a)
    pars = [n for n in NAMES if any(n in (r.get("parameters") or {}) for r in records)]
    plots = []
    for p in pars:
        rel = f"plots/{p}.png"
        parameter_plot(records, p, out / rel, flagged.get(p, ()))
        plots.append(rel)
    write_text_safely(out / "fleet.md", markdown(records, analysis, plots), force=True)
    write_text_safely(out / "trends.json", json.dumps(analysis, indent=1, default=float) + "\n",
                      force=True)
    if echo:
        echo(f"  wrote {out / 'fleet.csv'}, {out / 'fleet.md'}, {len(plots)} plots")
    return analysis
