"""Blind diagnoses on the independent plants.

Usage: ``python3 benchmarks/blind_diagnosis.py [--cases N] [--jobs J] [--out FILE.json]
[--seed S] [--seed-2 S2]``

Each case of :func:`benchmarks.blind_cases.build_cases` (seed 12, fixed before any
outcome was seen) is simulated by the separately written plant
(:mod:`benchmarks.independent_plant`: its own friction, hysteresis, valve, supply, leak and
thermal laws, numpy/scipy, not the library's model) on the ten-experiment mix set and
diagnosed by :func:`identification.diagnosis.diagnose` with the default settings, as
``pam diagnose`` would. Checked per case:

* ``first``: the true effect's library counterpart is the verdict (two effects: both
  selected); for the case without an effect: nothing selected;
* ``no_false``: nothing selected that the plant does not have;
* ``magnitude``: the key magnitude within 25 % of the plant's, where the forms are
  comparable (:data:`benchmarks.blind_cases.COMPARABLE`; how each is compared:
  ``EFFECTS[name]["key"]``);
* ``cut3``: the held-out weighted error cut at least 3x; ``cut3_or_floor``: that, or the
  selected model within the noise floor's 1.2x in every signal (the plant's effect then
  left less than 3x to cut); ``reachable``: the cut a model at the noise floor in every
  signal would show (the diagnosis' ``reachable_improvement``: the baseline's held-out
  weighted RMS over the same residuals at the floor); ``cut3_where_reachable``: the 3x
  cut in the cases whose reachable cut is at least 3x (elsewhere no model can show it);
* effects the library has no candidate for are expected to end in "unexplained structure
  remains" with nothing false selected (since the ``thermal`` candidate every drawn
  effect has a counterpart).

Prints one line per case and a summary; ``--out`` writes every diagnosis' findings.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.blind_cases import SEED, SEED_2, build_cases, simulate_case  # noqa: E402
from benchmarks.independent_plant import BLADDER_KEY_CONTRACTIONS, EFFECTS  # noqa: E402
from identification.diagnosis import DiagnosisSettings, diagnose  # noqa: E402
from identification.diagnosis.candidates import CANDIDATES  # noqa: E402
from pam_casadi import ActuatorModel, default_parameters  # noqa: E402
from pam_casadi.experiment import Experiment  # noqa: E402
from pam_casadi.muscle import bladder_force  # noqa: E402

#: relative magnitude error allowed where the forms are comparable
MAGNITUDE_TOL = 0.25
#: held-out cut required
CUT = 3.0
#: the per-case checks, in the order printed
KEYS = ("first", "no_false", "magnitude", "cut3", "cut3_or_floor", "cut3_where_reachable")


def _r2(x):
    return None if x is None else round(x, 2)


def experiments_of(cols):
    """The simulated columns as :class:`Experiment` objects (as a trace file gives them)."""
    return [Experiment.from_columns(name, c) for name, c in cols.items()]


def library_key(effect, values, params):
    """The library's counterpart of the plant's key magnitude from the fitted ``values`` of
    ``effect``: the first value, but for the bladder its force, RMS over the plant's
    comparison contractions, by the library's own law on ``params``' rest angle."""
    if effect == "passive_elasticity":
        prm = params.replace(bladder_stiffness_n=float(values[0]))
        force = [float(bladder_force(k, prm)) for k in BLADDER_KEY_CONTRACTIONS]
        return float(np.sqrt(np.mean(np.square(force))))
    return float(values[0])


def check_case(case, result, params=None):
    """The case's checks (see the module docstring) from a diagnosis result dict
    (``params``: the nominal set the diagnosis started from, default
    :func:`pam_casadi.default_parameters`)."""
    params = default_parameters() if params is None else params
    expected = [EFFECTS[k["effect"]]["key"][1] for k in case["keys"]]
    in_library = [e for e in expected if e in CANDIDATES]
    selected = list(result["selected"])
    unexplained = bool((result.get("noise_floor") or {}).get("remains"))
    out = {"expected": expected, "selected": selected, "unexplained": unexplained}
    if not expected:
        out["first"] = not selected
    elif len(expected) == 1:
        out["first"] = (selected[:1] == expected if in_library
                        else unexplained)
    else:
        out["first"] = all(e in selected for e in in_library) and (
            len(in_library) == len(expected) or unexplained)
    out["no_false"] = all(s in expected for s in selected)
    mags = []
    values = (result.get("how_far") or {}).get("values", {})
    for k in case["keys"]:
        lib = EFFECTS[k["effect"]]["key"][1]
        if k["comparable"] and lib in values:
            got = library_key(lib, values[lib], params)
            mags.append({"effect": k["effect"], "true": k["value"], "fitted": got,
                         "rel_error": abs(got - k["value"]) / abs(k["value"]),
                         "fitted_values": list(values[lib])})
    out["magnitudes"] = mags
    out["magnitude"] = all(m["rel_error"] <= MAGNITUDE_TOL for m in mags)
    imp = (result.get("how_far") or {}).get("improvement")
    out["improvement"] = imp
    out["cut3"] = (imp is not None and imp >= CUT) if in_library else None
    # an effect whose misfit is under 3x the noise leaves less than that to cut: then
    # the selected model reaching the floor in every signal is all the data can show
    floor = result.get("noise_floor") or {}
    out["at_floor"] = bool(selected) and bool(floor.get("signals")) and not floor.get(
        "remains") and all(v["ratio"] <= floor["ratio_threshold"]
                           for v in floor["signals"].values())
    out["cut3_or_floor"] = (bool(out["cut3"]) or out["at_floor"]) if in_library else None
    # the cut a model at the noise floor would show: where under 3x no model can cut 3x
    out["reachable"] = floor.get("reachable_improvement")
    out["cut3_where_reachable"] = (bool(out["cut3"]) if in_library and out["reachable"]
                                   and out["reachable"] >= CUT else None)
    return out


def run_case(case, params, params_json, jobs=None):
    """Simulate and diagnose one case; ``(result, checks, seconds)``."""
    t0 = time.perf_counter()
    cols = simulate_case(case, params_json)
    rep = diagnose(ActuatorModel(params), experiments_of(cols),
                   DiagnosisSettings(jobs=jobs), source=case["name"])
    result = rep.to_dict()
    return result, check_case(case, result, params), time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=None, help="first N cases only")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--out", metavar="JSON")
    ap.add_argument("--seed", type=int, default=SEED,
                    help=f"seed of the first round's draw (default {SEED}, the tested one)")
    ap.add_argument("--seed-2", type=int, default=SEED_2,
                    help=f"seed of the second round's draw (default {SEED_2})")
    a = ap.parse_args(argv)
    params = default_parameters()
    params_json = params.to_dict()
    cases = build_cases(params_json, a.seed, a.seed_2)[:a.cases]
    rows = []
    for case in cases:
        result, chk, dt = run_case(case, params, params_json, a.jobs)
        rows.append({"case": case, "checks": chk, "time_s": dt, "result": result})
        mags = ", ".join(f"{m['effect']} {m['fitted']:.3g} vs {m['true']:.3g} "
                         f"({100 * m['rel_error']:.0f} %)" for m in chk["magnitudes"])
        imp = chk["improvement"]
        flags = " ".join(f"{k}={'ok' if chk[k] else ('-' if chk[k] is None else 'MISS')}"
                         for k in KEYS)
        print(f"{case['name']:36s} selected {','.join(chk['selected']) or 'none':28s} "
              f"x{imp if imp is None else round(imp, 2)} (reachable x{_r2(chk['reachable'])}); "
              f"{mags or '-'}; "
              f"unexplained={chk['unexplained']}; {flags} ({dt:.0f} s)", flush=True)
    summary = {k: sum(bool(r["checks"][k]) for r in rows if r["checks"][k] is not None)
               for k in KEYS}
    summary["of"] = {k: sum(r["checks"][k] is not None for r in rows) for k in KEYS}
    print("summary: " + ", ".join(f"{k} {v}/{summary['of'][k]}" for k, v in summary.items()
                                  if k != "of"))
    if a.out:
        Path(a.out).write_text(json.dumps({"summary": summary, "rows": rows}, indent=1,
                                          default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
