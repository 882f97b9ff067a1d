"""Diagnosis of measured muscle tables: force maps and pulse tables (raw pressure series go
through the one diagnosis pipeline, :func:`._diagnose.diagnose` with ``series=``).

The candidates here are structures of the one model that a static or isometric test can
tell apart, each fitted on all rest lengths but one and scored on the one held out
(:func:`identification.force_map.refit_force_map`, :func:`identification.pulses.
refit_pulses`):

* force map: the parameter file's static force law as it is (the baseline) against eq. (3)
  refitted, the braid law refitted, and the braid law with either new candidate of the
  effects library: the bladder's passive elasticity (``passive_elasticity``) or a static
  branch difference of loading against unloading (``force_hysteresis``, settled: +-H);
* pulse table: the paper's structure (geometric volume, no dead volume, ISO 6358-1) against
  every volume law with either flow form.

The rule, on whole rest lengths as the units (the experiment-level rule of the trace
diagnosis, :mod:`.rank`, with the units there are): a candidate is accepted when it cuts
the pooled held-out RMSE by at least :data:`PRACTICAL_GAIN` (10 %), improves more than half
of the held-out rest lengths, and no fitted constant of any fold sits on a bound. The
verdict is the accepted candidate with the lowest pooled held-out RMSE.

What remains is judged against the data's own repeatability, in layers
(:func:`.noise_floor.floor_layers`): the reading resolution of the rig's channel (force:
its 1.74 N count, ``1.74 / sqrt(12)``; pressure: its 0.77 kPa count, ``0.77 / sqrt(12)``
per reading, ``sqrt(2)`` that for a rise), the pulse-to-pulse scatter of a pulse table
(:func:`identification.pulses.scatter_residuals`), and the scatter of repeated tests of
one protocol (:func:`.noise_floor.replicate_scatter`: a force map's tests of one
configuration and branch at equal pressure; the drift of a pulse table's tests of one
configuration and pulse width, their smooth curves compared). The floor is the top layer the data
measure; when the verdict's held-out RMSE is at least :data:`RATIO` times it,
"unexplained structure remains", and the report gives each layer's share of the held-out
mean square: which part of what remains is repeatability and which is structure.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from pam_casadi.params import ParameterSet

from .._typing import Columns
from ..force_map import LawFit
from .noise_floor import (
    PRESSURE_COUNT_KPA,
    RATIO,
    floor_layers,
    replicate_scatter,
    rise_floor_layers,
)
from .rank import PRACTICAL_GAIN

#: the rig's force channel: N per ADC count (source README; the pressure channel's:
#: :data:`.noise_floor.PRESSURE_COUNT_KPA`)
FORCE_COUNT_N = 1.7444
KINDS = ("force_map", "pulses")
#: the force map's candidate structures (:func:`identification.force_map.fit_law`)
STRUCTURES = ("polynomial", "braid", "braid+bladder", "braid+branch")


def _verdict(baseline: Mapping[str, Any], candidates: Mapping[str, Mapping[str, Any]]
             ) -> tuple[list[dict[str, Any]], str]:
    """Apply the rule to ``candidates`` (name -> {"pooled", "folds": [rmse per length],
    "on_bound": [...]}) against ``baseline`` (same keys)."""
    rows: list[dict[str, Any]] = []
    for name, c in candidates.items():
        gain = baseline["pooled"] / c["pooled"] if c["pooled"] else np.inf
        better = sum(cf < bf for cf, bf in zip(c["folds"], baseline["folds"]))
        reasons = []
        if gain < 1 + PRACTICAL_GAIN:
            reasons.append(f"held-out RMSE cut x{gain:.2f} < x{1 + PRACTICAL_GAIN:.2f}")
        if better * 2 <= len(c["folds"]):
            reasons.append(f"better on {better} of {len(c['folds'])} rest lengths")
        if c["on_bound"]:
            reasons.append("on a bound: " + ", ".join(c["on_bound"]))
        rows.append({"candidate": name, "holdout_rmse": c["pooled"], "gain": float(gain),
                     "lengths_improved": int(better), "n_lengths": len(c["folds"]),
                     "accepted": not reasons, "why_not": reasons})
    rows.sort(key=lambda r: r["holdout_rmse"])
    accepted = [r for r in rows if r["accepted"]]
    return rows, (accepted[0]["candidate"] if accepted else "none")


def _remains(rmse_value: float, layers: Sequence[tuple[str, float | None]], unit: str
             ) -> dict[str, Any]:
    """How far ``rmse_value`` lies above the floor's top layer, and each layer's share of
    its mean square (``layers``: :func:`.noise_floor.floor_layers`; all in ``unit``)."""
    split = floor_layers(rmse_value, layers)
    floor = split["floor"]
    ratio = rmse_value / floor if floor else np.inf
    return {"floor": float(floor), "unit": unit, "ratio": float(ratio),
            "ratio_threshold": RATIO, "remains": bool(ratio >= RATIO),
            "share_above_floor": split["structure_share"], "source": split["source"],
            "layers": split["layers"]}


def force_map_scatter_n(data: Columns) -> float | None:
    """The force map's test-to-test scatter [N] (:func:`.noise_floor.replicate_scatter`
    of the force against the pressure, within each configuration and branch); None
    without a ``test`` column or repeated tests."""
    if "test" not in data:
        return None
    phase = data["phase"] if "phase" in data else np.full(len(data["force_n"]), "")
    group = list(zip(data["rest_length_m"], data["contraction"], phase))
    return replicate_scatter(data["pressure_kpa"], data["force_n"], group, data["test"])


def pulse_floor_layers(data: Mapping[str, Any]) -> list[tuple[str, float | None]]:
    """The pulse table's floor layers [kPa] (:func:`.noise_floor.rise_floor_layers`) on the
    pulses the candidates are fitted to and scored on; a rise is two readings."""
    from identification.pulses import usable_rows
    rows = usable_rows(data)
    cols = ("rest_length_m", "contraction", "pulse_ms", "test", "p_before_kpa",
            "p_after_kpa")
    table = {c: data[c][rows] for c in cols if c in data}
    return rise_floor_layers(table, PRESSURE_COUNT_KPA / np.sqrt(12), rises=2)


def diagnose_force_map(data: Columns, nominal: ParameterSet) -> dict[str, Any]:
    """The force map's structures ranked on held-out rest lengths (see module docstring)."""
    from identification.force_map import (
        BRAID_STRUCTURES,
        branch_rmse,
        holdout_groups,
        predict,
        refit_force_map,
    )
    res = refit_force_map(data, None, "length", "braid", STRUCTURES)
    groups = dict(holdout_groups(data, "length"))
    weights = [f["n_points"] for f in res.folds]

    def pooled(per_fold: Sequence[Any]) -> float:
        return float(np.sqrt(sum(r ** 2 * w for r, w in zip(per_fold, weights)) / sum(weights)))
    # the baseline is the file's law as it is (nothing fitted): the same on every fold
    base = [branch_rmse(data, groups[f["held_out"]], predict(nominal, data,
                                                             groups[f["held_out"]]))["all"]
            for f in res.folds]
    baseline: dict[str, Any] = {"name": "the parameter file's force law, unchanged",
                                "folds": base, "pooled": pooled(base), "on_bound": []}
    cands: dict[str, dict[str, Any]] = {}
    for name in STRUCTURES:
        folds = [f[name]["all"] for f in res.folds]
        cands[name] = {"pooled": pooled(folds), "folds": folds,
                       "on_bound": sorted({b for f in res.folds for b in f[name + "_on_bound"]})}
    rows, verdict = _verdict(baseline, cands)
    layers = [("reading resolution (the force channel's count)",
               float(FORCE_COUNT_N / np.sqrt(12))),
              ("scatter between repeated tests of one configuration and branch",
               force_map_scatter_n(data))]
    best = cands[verdict]["pooled"] if verdict != "none" else baseline["pooled"]
    nf = _remains(best, layers, "N")
    return {"kind": "force_map", "unit": "rest length", "n_points": len(data["force_n"]),
            "baseline": baseline, "ranking": rows, "verdict": verdict,
            "noise_floor": nf, "floor_source": nf["source"],
            "rmse_by_region": res.failures,
            "branch_difference_n": res.hysteresis,
            "branch_difference_mean_n": branch_difference_by_contraction(res.hysteresis),
            "fitted": {name: _extras(BRAID_STRUCTURES[name], res.fits[name])
                       for name in STRUCTURES if BRAID_STRUCTURES.get(name)}}


def _extras(extra: Sequence[str], lf: LawFit) -> dict[str, dict[str, Any]]:
    """The new candidates' constants ``extra`` of a braid structure fitted to all points,
    with their standard errors, and the braid law's contraction gain and passive term."""
    assert lf.uncertainty is not None  # a braid-law fit has its uncertainty analysis
    par = lf.uncertainty["parameters"]
    return {n: {"value": lf.values[n], "std_error": par[n]["std_error"],
                "on_bound": n in lf.on_bound}
            for n in list(extra) + ["braid_mu", "braid_K_el_N"]}


def branch_difference_by_contraction(table: Sequence[Mapping[str, Any]]
                                     ) -> dict[str, float | None]:
    """Mean of the measured ``F_exhaust - F_inflate`` [N] (the force map's hysteresis
    table) at ``k = 0`` and at ``k > 0``: a static branch difference of one sign cannot
    describe both when they differ in sign."""
    out: dict[str, float | None] = {}
    tests: tuple[tuple[str, Callable[[float], bool]], ...] = (("k = 0", lambda k: k == 0),
                                                             ("k > 0", lambda k: k > 0))
    for label, sel in tests:
        v = [x for r in table if sel(r["contraction"]) for x in r["at_kpa"].values()
             if x is not None]
        out[label] = float(np.mean(v)) if v else None
    return out


def diagnose_pulses(data: Mapping[str, Any], nominal: ParameterSet) -> dict[str, Any]:
    """The pulse table's volume laws and flow forms ranked on held-out rest lengths."""
    from identification.pulses import refit_pulses
    res = refit_pulses(data, None)

    def rec(name: str) -> dict[str, Any]:
        r = res["laws"][name]
        return {"pooled": r["length"]["rmse_kpa"],
                "folds": [f["rmse_kpa"] for f in r["length"]["folds"]],
                "on_bound": sorted({b for f in r["length"]["folds"] for b in f["on_bound"]})}
    base_name = "geometric"  # the paper's: geometric volume, no dead volume, ISO 6358-1
    baseline: dict[str, Any] = dict(rec(base_name), name=base_name)
    cands = {n: rec(n) for n in res["laws"] if n != base_name}
    rows, verdict = _verdict(baseline, cands)
    best = cands[verdict]["pooled"] if verdict != "none" else baseline["pooled"]
    nf = _remains(best, pulse_floor_layers(data), "kPa")
    return {"kind": "pulses", "unit": "rest length", "n_points": res["n_rows"],
            "baseline": baseline, "ranking": rows, "verdict": verdict,
            "noise_floor": nf, "floor_source": nf["source"]}


def diagnose_measured(kind: str, data: Mapping[str, Any], nominal: ParameterSet
                      ) -> dict[str, Any]:
    """The diagnosis of one measured table (``kind`` in :data:`KINDS`), as a JSON dict."""
    run: dict[str, Callable[[Any, ParameterSet], dict[str, Any]]] = {
        "force_map": diagnose_force_map, "pulses": diagnose_pulses}
    return run[kind](data, nominal)


def markdown(res: Mapping[str, Any], source: str) -> str:
    """Report of :func:`diagnose_measured`."""
    lines = [f"# pam diagnose {source} ({res['kind'].replace('_', ' ')})", "",
             f"{res['n_points']} points; each {res['unit']} held out in turn. Rule: a "
             f"candidate is accepted when it cuts the pooled held-out RMSE by at least "
             f"{100 * PRACTICAL_GAIN:.0f} %, improves more than half of the held-out "
             f"{res['unit']}s and has nothing on a bound.", "",
             f"Baseline ({res['baseline']['name']}): held-out RMSE "
             f"{res['baseline']['pooled']:.3g}", "",
             "| candidate | held-out RMSE | gain | improved | accepted | why not |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in res["ranking"]:
        lines.append(f"| {r['candidate']} | {r['holdout_rmse']:.3g} | x{r['gain']:.2f} | "
                     f"{r['lengths_improved']}/{r['n_lengths']} | "
                     f"{'yes' if r['accepted'] else 'no'} | {'; '.join(r['why_not']) or '-'} |")
    lines += ["", f"**Verdict: {res['verdict']}**"]
    nf = res.get("noise_floor")
    if nf:
        lines.append(f"\nNoise floor ({res['floor_source']}): {nf['floor']:.3g} {nf['unit']}; "
                     f"the verdict's held-out RMSE is {nf['ratio']:.2f}x it"
                     + (f": **unexplained structure remains** ({100 * nf['share_above_floor']:.0f} "
                        "% of the held-out squared error above the floor)."
                        if nf["remains"] else ": nothing left above it."))
        parts = [f"{r['name']} {100 * r['share']:.0f} %" for r in nf.get("layers", [])
                 if r["share"] is not None]
        missing = [r["name"] for r in nf.get("layers", []) if r["floor"] is None]
        lines.append("Of the verdict's held-out mean square: " + ", ".join(parts)
                     + f", structure above the floor {100 * nf['share_above_floor']:.0f} %"
                     + (f" (not measured by these data: {'; '.join(missing)})"
                        if missing else "") + ".")
    if res.get("rmse_by_region") and res["verdict"] != "none":
        regs = {k: v.get(res["verdict"]) for k, v in res["rmse_by_region"].items()
                if v.get(res["verdict"]) is not None}
        worst = sorted(regs, key=lambda k: -regs[k])[:3]
        lines.append("\nWhere the verdict's law misses most (RMSE on all points, refitted to "
                     "all): " + ", ".join(f"{k} {regs[k]:.0f} N" for k in worst) + ".")
    for name, vals in (res.get("fitted") or {}).items():
        lines.append(f"\n{name} fitted to all points: " + ", ".join(
            f"{n} = {v['value']:.4g} +- {v['std_error']:.2g}"
            + (" (on its bound)" if v["on_bound"] else "") for n, v in vals.items()) + ".")
    bd = res.get("branch_difference_mean_n")
    if bd:
        lines.append("\nMeasured branch difference F_exhaust - F_inflate at equal pressure, "
                     "mean: " + ", ".join(f"{k} {v:+.1f} N" for k, v in bd.items()
                                          if v is not None)
                     + (" (of opposite signs: a constant static branch difference, "
                        "force_hysteresis, cannot describe it)"
                        if all(v is not None for v in bd.values())
                        and np.sign(bd["k = 0"]) != np.sign(bd["k > 0"]) else "") + ".")
    return "\n".join(lines) + "\n"
