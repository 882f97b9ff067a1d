"""The diagnosis as a Markdown report and plots (matplotlib, files only)."""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pam_casadi import plots

from .cases import UNITS, Evaluation


def _f(x: float | None, digits: int = 3) -> str:
    """A number with ``digits`` significant digits, ``-`` for None."""
    return "-" if x is None else f"{x:.{digits}g}"


def _baseline_lines(result: Mapping[str, Any]) -> list[str]:
    """The report's baseline section."""
    b = result["baseline"]
    lines = [f"# pam diagnose: {result['data']['path']}", "",
             f"Data: {result['data']['kind']}; training {result['split']['unit']} units "
             f"{result['split']['train']}, held out {result['split']['holdout']}.", ""]
    for note in result["scope"]["notes"]:
        lines.append(f"- Scope: {note}")
    lines += ["", "## Baseline (the nominal model refitted)", "",
              f"Free: {', '.join(b['free'])}.", "",
              "| signal | held-out RMSE |", "| --- | --- |"]
    lines += [f"| {s} [{UNITS[s]}] | {_f(v)} |" for s, v in b["holdout_rmse"].items()
              if v is not None]
    lines += ["", "## Where the error lies", "", result["where"], "",
              "| signal | phase | share |", "| --- | --- | --- |"]
    lines += [f"| {d['signal']} | {d['phase']} | {100 * d['share']:.1f} % |"
              for d in result["localization"][:8]]
    lines += ["", "| signal | region | share |", "| --- | --- | --- |"]
    lines += [f"| {d['signal']} | {d['region']} | {100 * d['share']:.1f} % |"
              for d in result["regions"][:6]]
    return lines


def _ranking_lines(result: Mapping[str, Any]) -> list[str]:
    """The report's ranking section: every candidate's scores, the rule."""
    lines = ["", "## Which effect", "",
             f"**Verdict: {result['verdict']}**"
             + (f" (selected in order: {', '.join(result['selected'])})"
                if len(result["selected"]) > 1 else ""), "",
             *([f"Caveat: {result['verdict_caveat']}.", ""] if result.get("verdict_caveat")
               else []),
             "| rank | effect | added to | values | CV RMS ratio (95 %) | units "
             "improved | held-out improvement | cell it helps most: CV (95 %), held out | "
             "significant |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for i, r in enumerate(result["ranking"]):
        vals = ", ".join(f"{v:.4g}" for v in r["values"])
        if r.get("at_bound"):
            vals += " (on a bound: " + ", ".join(r["at_bound"]) + ")"
        if not r.get("converged", True):
            vals += " (fit not converged)"
        base = ", ".join(r["relative_to"]) or "baseline"
        why = "" if r["significant"] else " (" + ", ".join(
            k.replace("_", " ") for k, ok in r["rule"].items() if not ok) + ")"
        cell = r.get("cv_best_cell")
        cell_text = "-"
        if cell:
            lo, hi = r["cv_ci95_per_cell"][cell]
            held = r["holdout_improvement_per_cell"].get(cell)
            cell_text = (f"{cell}: x{r['cv_ratio_per_cell'][cell]:.3g} ({lo:.3g}-{hi:.3g}), "
                         + (f"x{held:.3g}" if held is not None else "-"))
        lines.append(f"| {i + 1} | {r['effect']} | {base} | {vals} | x{r['cv_ratio']:.3g} "
                     f"({r['cv_ci95'][0]:.3g}-{r['cv_ci95'][1]:.3g}) | "
                     f"{r['cv_units_improved']}/{r['cv_units']} | x{r['improvement']:.3g} | "
                     f"{cell_text} | {'yes' if r['significant'] else 'no' + why} |")
    lines += ["", "Rule: " + result["criteria"]["significant"]]
    if result.get("failed"):
        lines += ["", "Fits that failed: " + "; ".join(f"{k} ({v})"
                                                      for k, v in result["failed"].items())]
    if result["scope"]["not_tested"]:
        lines += ["", "Not tested on these data: " + "; ".join(
            f"{k} ({v})" for k, v in result["scope"]["not_tested"].items()) + "."]
    return lines


def _how_far_lines(hf: Mapping[str, Any] | None) -> list[str]:
    """The report's "how far" section: held-out RMSE before and after the effects."""
    if not hf:
        return []
    lines = ["", "## How far it shrinks", "", f"Model with {', '.join(hf['effects'])}.", "",
             "| signal | baseline | with the effect(s) | ratio |", "| --- | --- | --- | --- |"]
    for s, v in hf["holdout_rmse_before"].items():
        a = hf["holdout_rmse_after"].get(s)
        if v is None or a is None:
            continue
        lines.append(f"| {s} [{UNITS[s]}] | {v:.3g} | {a:.3g} | x{v / a:.3g} |")
    cells = {c: v for c, v in (hf.get("holdout_rms_per_cell") or {}).items()
             if c not in hf["holdout_rmse_before"]}
    if cells:
        lines += ["", "| cell | held-out weighted RMS, baseline | with the effect(s) | ratio |",
                  "| --- | --- | --- | --- |"]
        lines += [f"| {c} | {v['before']:.3g} | {v['after']:.3g} | "
                  f"x{v['before'] / v['after']:.3g} |" for c, v in cells.items()]
    lines += ["", "| parameter | value | 95 % interval | unit |", "| --- | --- | --- | --- |"]
    for n, p in hf["parameters"].items():
        ci = p["ci95"]
        ci_s = "not determined" if ci is None else f"[{ci[0]:.4g}, {ci[1]:.4g}]"
        lines.append(f"| {n} | {p['value']:.4g} | {ci_s} | {p['unit']} |")
    return lines


def _sparse_and_trend_lines(result: Mapping[str, Any]) -> list[str]:
    """The sparse regression's and the error trends' lines of the report."""
    lines: list[str] = []
    sr = result.get("sparse_regression")
    if sr and sr.get("baseline"):
        lines += ["", "## Sparse regression of the baseline's residual rates", ""]
        for k, v in sr["baseline"]["targets"].items():
            terms = ", ".join(f"{t['feature']} ({t['coefficient']:.3g})" for t in v["terms"])
            lines.append(f"- {k}: R^2 {v['r2']:.2f}; terms: {terms or 'none'}")
        for fl in sr.get("unexplained", []):
            lines.append(f"- Left after the selected effects: {fl['target']} R^2 "
                         f"{fl['r2']:.2f} on {', '.join(fl['terms'])}: structure the "
                         "candidate library does not cover")
    if result.get("trend"):
        lines += ["", "## Trends over the opening time (held-out rows)", ""]
        for t in result["trend"]:
            lines.append(f"- {t['model']}: {t['signal']} error slope {t['slope_per_s']:.3g} "
                         f"{t['unit']}/s, correlation {t['correlation']:.2f}")
    return lines


def _reachable_line(u: Mapping[str, Any], hf: Mapping[str, Any] | None) -> list[str]:
    """What the data leave to cut, against what the selected effects cut."""
    reach = u.get("reachable_improvement")
    if not reach:
        return []
    text = (f"With every signal at the noise floor above, the baseline's held-out weighted "
            f"RMS would be cut x{reach:.3g} (about the most any model can show on these "
            f"data: the floor is an estimate)")
    if hf:
        text += f"; the selected effects cut it x{hf['improvement']:.3g}"
    return ["", text + "."]


def _noise_floor_lines(u: Mapping[str, Any] | None, hf: Mapping[str, Any] | None = None
                      ) -> list[str]:
    if not u:
        return []
    lines = ["", "## What remains", "",
             (f"**{u['verdict'][0].upper() + u['verdict'][1:]}.**" if u.get("verdict") else
              "The held-out error of " + " + ".join(u["model"]) + " is at the noise floor "
              f"(every signal below {u['ratio_threshold']:g}x it): nothing left to explain "
              "at this noise."), "",
             f"Noise floor from {u['source']}."] + _reachable_line(u, hf) + ["",
             "| signal | held-out RMSE | noise floor | ratio | above the floor | mostly in |",
             "| --- | --- | --- | --- | --- | --- |"]
    for s, r in u["signals"].items():
        lines.append(f"| {s} [{UNITS[s]}] | {r['rmse']:.3g} | {r['floor']:.3g} | "
                     f"{r['ratio']:.2f} | {100 * r['structured_share']:.0f} % | "
                     f"{r['phase'] or '-'} |")
    for s, split in (u.get("layers") or {}).items():
        parts = [f"{r['name']} {100 * r['share']:.0f} %" for r in split["layers"]
                 if r["share"] is not None]
        missing = [r["name"] for r in split["layers"] if r["floor"] is None]
        lines += ["", f"Of {s}'s held-out mean square: " + ", ".join(parts)
                  + f"; structure above the floor {100 * split['structure_share']:.0f} %"
                  + (f" (not measured by these data: {'; '.join(missing)})" if missing
                     else "") + "."]
    w = u.get("whiteness_lag1") or {}
    if w.get("final"):
        lines += ["", "Lag-1 autocorrelation of the held-out residuals (0: white), baseline "
                  "-> final: " + ", ".join(
                      f"{s} {w['baseline'].get(s, float('nan')):.2f} -> {v:.2f}"
                      for s, v in w["final"].items() if v is not None) + "."]
    return lines


def _balance_lines(balance: Mapping[str, Any] | None) -> list[str]:
    """The rest states' static balance (steady tables), of the final model if any."""
    if not balance:
        return []
    from .subsystem import markdown_lines
    which = "final" if balance.get("final") else "baseline"
    return ["", f"## Where it lies: mechanics or air ({which} model)", "",
            *markdown_lines(balance[which])]


def _relaxation_lines(relax: Mapping[str, Any] | None) -> list[str]:
    """The sign test of heat exchange against a leak (pressure series)."""
    if not relax:
        return []
    agree = {True: "The selected effects agree with it.",
             False: "The selected effects do not carry it.", None: ""}[relax.get("agrees")]
    return ["", "## While the valves are closed: heat exchange or a leak", "",
            relax["sentence"] + (" " + agree if agree else ""),
            f"(Each closed interval from {relax['settle_s']:g} s after its command to the "
            f"next; only commands that moved the pressure by at least "
            f"{relax['min_step_kpa']:g} kPa; intervals by a bootstrap over the series.)"]


def markdown(result: Mapping[str, Any]) -> str:
    """The report text of a diagnosis result (the JSON's content, for a person): the
    sentence that says where the gap lies first."""
    head = result.get("headline")
    lines = (_baseline_lines(result)[:2] + ([f"**{head}**", ""] if head else [])
             + _baseline_lines(result)[2:] + _ranking_lines(result)
             + _how_far_lines(result["how_far"]) + _noise_floor_lines(result.get("noise_floor"),
                                                                result["how_far"])
             + _balance_lines(result.get("rest_state_balance"))
             + _relaxation_lines(result.get("relaxation"))
             + _sparse_and_trend_lines(result)
             + ["", f"Total time {result['timing']['total_s']:.1f} s."])
    return "\n".join(lines) + "\n"


def localization_plot(result: Mapping[str, Any], path: Path | str) -> Any:
    """Bar chart of the baseline's held-out error shares by signal and phase."""
    import matplotlib.pyplot as plt
    loc = result["localization"][:10]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.barh([f"{d['signal']} / {d['phase']}" for d in loc][::-1],
            [100 * d["share"] for d in loc][::-1])
    ax.set_xlabel("share of held-out weighted squared error [%]")
    ax.set_title("Where the baseline misses")
    ax.grid(alpha=0.3, axis="x")
    return plots._save(fig, path)


def ranking_plot(result: Mapping[str, Any], path: Path | str) -> Any:
    """Bar chart of the candidates' held-out improvement (the significant ones green)."""
    import matplotlib.pyplot as plt
    rk = result["ranking"]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    colors = ["tab:green" if r["significant"] else "0.6" for r in rk]
    ax.barh([r["effect"] for r in rk][::-1], [r["improvement"] for r in rk][::-1],
            color=colors[::-1])
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("held-out RMS improvement (x; green: significant)")
    ax.set_title("Candidate effects")
    ax.grid(alpha=0.3, axis="x")
    return plots._save(fig, path)


def response_plot(before: Evaluation, after: Evaluation | None, label_after: str,
                  path: Path | str, kind: str) -> Any:
    """Measured, baseline and augmented responses of the held-out part."""
    import matplotlib.pyplot as plt
    if kind == "steady":
        sig = list(before.cells[0]["meas"])
        fig, ax = plt.subplots(2, 2, figsize=(9, 6.5))
        t = [c["t_open_s"] for c in before.cells]
        for a, s in zip(ax.ravel(), sig):
            a.plot(t, [c["meas"][s][0] for c in before.cells], "ko", label="measured")
            a.plot(t, [c["pred"][s][0] for c in before.cells], "s", mfc="none",
                   label="baseline")
            if after is not None:
                a.plot(t, [c["pred"][s][0] for c in after.cells], "^", label=label_after)
            a.set_xlabel("t_open [s]")
            a.set_ylabel(f"{s} [{UNITS[s]}]")
            a.grid(alpha=0.3)
        ax[0, 0].legend(fontsize=8)
        return plots._save(fig, path)
    cells = before.cells[:4]
    sig = [s for s in ("theta_deg", "p1_kpa", "p2_kpa") if s in cells[0]["meas"]]
    fig, ax = plt.subplots(len(cells), len(sig), figsize=(3.6 * len(sig), 2.4 * len(cells)),
                           squeeze=False)
    for i, c in enumerate(cells):
        for j, s in enumerate(sig):
            a = ax[i, j]
            a.plot(c["t_s"], c["meas"][s], ".", color="0.3", ms=2, label="measured")
            a.plot(c["t_s"], c["pred"][s], "-", label="baseline")
            if after is not None:
                a.plot(after.cells[i]["t_s"], after.cells[i]["pred"][s], "--", label=label_after)
            a.set_ylabel(f"{s} [{UNITS[s]}]", fontsize=8)
            a.grid(alpha=0.3)
            if j == 0:
                a.set_title(c["name"], fontsize=8, loc="left")
    ax[0, 0].legend(fontsize=7)
    for a in ax[-1]:
        a.set_xlabel("t [s]")
    return plots._save(fig, path)
