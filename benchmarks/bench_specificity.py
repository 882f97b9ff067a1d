"""Specificity of the diagnosis: clean plants, no withheld effect, verdict "none"?

Usage: ``PYTHONPATH=. python3 benchmarks/bench_specificity.py [--draws N] [--kinds mix,fleet]
[--jobs J] [--out FILE.json] [--seed S] [--fleet-actuators A] [--fleet-days D]``

Each draw is a plant of :mod:`benchmarks.independent_plant` (written separately from the
library: numpy/scipy) with no effect switched on, whose damper R, initial contraction k0,
valve conductance C and spring K_S (the baseline's free set,
``identification.diagnosis.cases.BASELINE_FREE["traces"]``) each lie 10-20 % away from the
library's nominal set, as a real actuator's would: per parameter a random sign and a
magnitude uniform in [10 %, 20 %], from ``numpy.random.default_rng(seed + j)`` for plant
``j`` (base seed :data:`SEED`, fixed in this file before any draw was simulated or
diagnosed, not to be changed after looking at an outcome). Sensor noise: white Gaussian,
the blind benchmark's :data:`benchmarks.blind_cases.MIX_NOISE` (0.02 deg, 0.5 kPa per
pressure, 2 N per muscle force; the synthetic fleet's noise is the same).

Two log kinds:

``mix``
    draw ``i``: plant ``i`` on the blind benchmark's ten experiments
    (:func:`benchmarks.blind_cases.mix_experiments`: five exhaust pulses, two
    deflate-then-fill tests, three random sequences), 2 ms samples, noise seed ``seed + i``;
``fleet``
    draw ``i``: day ``i % D`` of actuator ``i // D`` (``D =`` :data:`FLEET_DAYS`; actuator
    ``a`` is plant ``a``, the mix kind's draw ``a``), one fleet day
    (:func:`pam_app.synth_fleet.daily_log`: two exhaust pulses of 0.3 and 0.9 s, one
    deflate-then-fill, one random sequence), 5 ms samples
    (:data:`pam_app.synth_fleet.SAMPLE_S`), as ``pam synth-fleet`` logs a day; the random
    sequence and the noise of seed ``seed +`` :data:`FLEET_OFFSET` ``+ i``. A clean fleet
    of ``N / D`` actuators logging ``D`` days each.

Each log is diagnosed by :func:`identification.diagnosis.diagnose` at the default settings,
as ``pam diagnose`` would (``--jobs`` worker processes; the fleet's ``diagnose`` job runs
the same settings on one). Recorded per draw: the plant's four values, the verdict, the
selected effects, every candidate of the ranking with its rule's scores (``cv_ratio``,
``cv_ci95``, ``improvement``, ``rule``, ...), the baseline's fitted parameters, the times.
Summary: the share of draws with verdict "none" per kind with its 95 % Wilson interval
(target: at least 95 %), the effects falsely selected and how often, the median time per
diagnosis.

The fleet's flags on the clean days: ``pam fleet --job diagnose`` records each day's
verdict (a day with a verdict other than "none" is a flagged day) and the baseline's
parameters with their standard errors; its report flags an actuator's parameter when the
daily estimates drift (:func:`pam_app.fleet_report.trend_test`: a slope with p < 0.001 or
a clear change point, by at least 2 % of the typical value). The fleet kind's diagnoses
are such records (the fleet's ``diagnose`` job runs these settings on one process), so the
report's analysis (:func:`pam_app.fleet_report.analyze`) runs on them: every flag is false.
``--identify-fleet A`` (default 0: off) also runs ``pam fleet`` itself
(:func:`pam_app.fleet.run_fleet`, its default ``identify`` job with the fleet's free set,
one worker) on ``A`` clean actuators of ``D`` days (new day seeds, ``seed +``
:data:`IDENTIFY_OFFSET` ``+ i``) and counts its report's flags.

Prints a line per draw and a summary; ``--out`` writes the records (after every draw, so a
run stopped early keeps what it did).
"""
import argparse
import datetime
import json
import math
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.blind_cases import DT_S, MIX_NOISE, mix_experiments  # noqa: E402
from benchmarks.blind_diagnosis import experiments_of  # noqa: E402
from benchmarks.independent_plant import IndependentPlant, write_trace_csv  # noqa: E402
from identification.diagnosis import DiagnosisSettings, diagnose  # noqa: E402
from identification.diagnosis.cases import BASELINE_FREE  # noqa: E402
from pam_app.synth_fleet import SAMPLE_S as FLEET_SAMPLE_S  # noqa: E402
from pam_app.synth_fleet import START_DATE, daily_log  # noqa: E402
from pam_casadi import ActuatorModel, default_parameters  # noqa: E402

#: Base seed of the draws (draw i: ``default_rng(SEED + i)``), fixed before any outcome.
SEED = 2027
#: Offsets of the fleet days' seeds (fleet draw i: ``seed + FLEET_OFFSET + i``; the
#: ``--identify-fleet`` days: ``seed + IDENTIFY_OFFSET + i``).
FLEET_OFFSET, IDENTIFY_OFFSET = 1000, 2000
#: The plant parameters moved per draw: the baseline's free set.
MOVED = tuple(BASELINE_FREE["traces"])
#: Range of each parameter's relative distance from nominal.
SHIFT = (0.10, 0.20)
KINDS = ("mix", "fleet")
DRAWS = 40
#: Days each fleet actuator logs (five: the report's change-point test needs five).
FLEET_DAYS = 5
#: Target share of draws with verdict "none".
TARGET = 0.95


def draw_plant(i, nominal, seed=SEED):
    """Draw ``i``'s parameter JSON: each of :data:`MOVED` times ``1 +- U(SHIFT)``; also
    the relative shifts."""
    rng = np.random.default_rng(seed + i)
    shift = {}
    for name in MOVED:
        sign = float(rng.choice([-1.0, 1.0]))
        shift[name] = sign * float(rng.uniform(*SHIFT))
    plant = nominal.replace(**{n: nominal[n] * (1.0 + s) for n, s in shift.items()})
    return plant.to_dict(), shift


def log_of(kind, seed):
    """``({name: (t_cmd, valve1, valve2, t_end)}, sample period)`` of a log kind."""
    if kind == "mix":
        return mix_experiments(), DT_S
    if kind == "fleet":
        return ({n: (list(s.t_s), list(s.valve1), list(s.valve2), float(d))
                 for n, (s, d) in daily_log(seed).items()}, FLEET_SAMPLE_S)
    raise ValueError(f"log kind must be one of {', '.join(KINDS)}, not {kind!r}")


def simulate_log(plant_json, kind, seed):
    """The clean plant's noisy columns ``{experiment: columns}`` on a log kind."""
    exps, dt = log_of(kind, seed)
    plant = IndependentPlant(plant_json, {}, MIX_NOISE, seed)
    return {n: plant.simulate(t, v1, v2, t_end, dt) for n, (t, v1, v2, t_end) in exps.items()}


def _scores(entry):
    keep = ("effect", "cv_ratio", "cv_ci95", "improvement", "rule", "significant",
            "cv_best_signal", "at_bound", "converged", "values", "screened_after")
    return {k: entry[k] for k in keep if k in entry}


def fleet_day(i, days=FLEET_DAYS):
    """Fleet draw ``i``: ``(actuator, day, date)``."""
    a, d = divmod(i, days)
    return a, d, (START_DATE + datetime.timedelta(days=d)).isoformat()


def fleet_parameters(result):
    """A day's parameter table as ``pam fleet --job diagnose`` records it: the baseline's,
    then the selected effects' (value, standard error, 95 % interval, determined)."""
    pars = dict(result["baseline"]["params"])
    pars.update((result.get("how_far") or {}).get("parameters") or {})
    return {n: {k: u[k] for k in ("value", "std_error", "ci95", "determined")}
            for n, u in pars.items()}


def run_draw(i, kind, nominal=None, jobs=None, seed=SEED):
    """Simulate and diagnose draw ``i`` on log ``kind``; the draw's record."""
    nominal = default_parameters() if nominal is None else nominal
    where = {}
    if kind == "fleet":
        a, d, date = fleet_day(i)
        plant_json, shift = draw_plant(a, nominal, seed)
        log_seed = seed + FLEET_OFFSET + i
        where = {"actuator": a, "day": d, "date": date}
    else:
        plant_json, shift = draw_plant(i, nominal, seed)
        log_seed = seed + i
    t0 = time.perf_counter()
    cols = simulate_log(plant_json, kind, log_seed)
    t_sim = time.perf_counter() - t0
    rep = diagnose(ActuatorModel(nominal), experiments_of(cols), DiagnosisSettings(jobs=jobs),
                   source=f"{kind}_{i:02d}")
    r = rep.to_dict()
    return {"draw": i, "kind": kind, "seed": log_seed, **where,
            "plant": {n: plant_json[n] for n in MOVED}, "shift": shift,
            "verdict": r["verdict"], "selected": list(r["selected"]),
            "ranking": [_scores(e) for e in r["ranking"]],
            "failed": r["failed"],
            "unexplained": bool((r.get("noise_floor") or {}).get("remains")),
            "noise_floor_ratio": {k: v["ratio"] for k, v in
                                  ((r.get("noise_floor") or {}).get("signals") or {}).items()},
            "baseline": {n: {"value": u["value"], "std_error": u["std_error"]}
                         for n, u in r["baseline"]["params"].items()},
            "baseline_holdout_rms_weighted": r["baseline"]["holdout_rms_weighted"],
            "fleet_parameters": fleet_parameters(r),
            "time_s": r["timing"]["total_s"], "simulation_s": t_sim}


def fleet_trends(rows):
    """The fleet report's trend flags on the fleet kind's days (``pam fleet --job
    diagnose`` records): ``{"actuators", "series_tested", "flags", "p_values"}``."""
    from pam_app.fleet_report import analyze
    recs = [{"actuator": f"A{r['actuator']:02d}", "date": r["date"], "status": "ok",
             "parameters": r["fleet_parameters"]} for r in rows if r["kind"] == "fleet"]
    return _flags(analyze(recs), len(recs))


def _flags(analysis, n_days):
    trends = analysis["trends"]
    flags = [{"actuator": act, "parameter": p, "reason": t["reason"]}
             for act, pars in trends.items() for p, t in pars.items() if t["flagged"]]
    return {"actuator_days": n_days, "actuators": len(trends),
            "series_tested": sum(t["n"] >= 3 for p in trends.values() for t in p.values()),
            "flags": flags,
            "flagged_actuators": sorted({f["actuator"] for f in flags}),
            # not flags: the report's "largest change from its first days" (>= 3 s.e.)
            "changes_beyond_3se": {r["actuator"]: r["own"] for r in analysis["ranking"]
                                   if r["own"]["parameter"]},
            "p_values": {act: {p: t["p_value"] for p, t in pars.items()}
                         for act, pars in trends.items()}}


def wilson(k, n, z=1.959964):
    """Wilson score 95 % interval of ``k`` successes in ``n`` trials."""
    if n == 0:
        return (None, None)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def summarize(rows):
    """Per kind: share of verdict "none" with its interval, false selections, times."""
    out = {}
    for kind in dict.fromkeys(r["kind"] for r in rows):
        rs = [r for r in rows if r["kind"] == kind]
        k = sum(r["verdict"] == "none" for r in rs)
        false = Counter(e for r in rs for e in r["selected"])
        by_effect = {}
        for e in false:
            hits = [next(s for s in r["ranking"] if s["effect"] == e)
                    for r in rs if e in r["selected"]]
            by_effect[e] = {"count": false[e],
                            "draws": [r["draw"] for r in rs if e in r["selected"]],
                            "cv_ratio_median": statistics.median(h["cv_ratio"] for h in hits),
                            "improvement_median": statistics.median(h["improvement"]
                                                                    for h in hits)}
        lo, hi = wilson(k, len(rs))
        out[kind] = {"draws": len(rs), "none": k, "share_none": k / len(rs),
                     "wilson95": [lo, hi], "meets_target": k / len(rs) >= TARGET,
                     "false_selections": by_effect,
                     "unexplained": sum(r["unexplained"] for r in rs),
                     "unexplained_draws": [r["draw"] for r in rs if r["unexplained"]],
                     "median_time_s": statistics.median(r["time_s"] for r in rs),
                     "median_simulation_s": statistics.median(r["simulation_s"] for r in rs)}
    return out


def _line(r):
    top = r["ranking"][0] if r["ranking"] else None
    best = (f"best {top['effect']} cv x{top['cv_ratio']:.3f} "
            f"[{top['cv_ci95'][0]:.3f}, {top['cv_ci95'][1]:.3f}] held-out "
            f"x{top['improvement']:.3f} fails "
            + (",".join(k for k, v in top["rule"].items() if not v) or "-")) if top else "-"
    shift = " ".join(f"{n.split('_')[0]}{100 * s:+.0f}%" for n, s in r["shift"].items())
    day = f" A{r['actuator']:02d} day {r['day'] + 1}" if "actuator" in r else ""
    return (f"{r['kind']:5s} #{r['draw']:02d}{day} ({shift}): verdict {r['verdict']:18s} "
            f"selected {','.join(r['selected']) or '-'}; {best} "
            f"({r['time_s']:.0f} s + {r['simulation_s']:.0f} s sim)")


def summary_text(summary):
    lines = []
    for kind, s in summary.items():
        lo, hi = s["wilson95"]
        false = "; ".join(f"{e} {v['count']}x (draws {v['draws']}, median cv x"
                          f"{v['cv_ratio_median']:.3f}, held-out x{v['improvement_median']:.3f})"
                          for e, v in s["false_selections"].items()) or "none"
        lines.append(f"{kind}: verdict none in {s['none']}/{s['draws']} = "
                     f"{100 * s['share_none']:.1f} % (Wilson 95 % {100 * lo:.1f}-{100 * hi:.1f} %;"
                     f" target >= {100 * TARGET:.0f} %: "
                     f"{'met' if s['meets_target'] else 'MISSED'});"
                     f" false selections: {false}; 'unexplained structure remains' in "
                     f"{s['unexplained']} (draws {s['unexplained_draws']}); median "
                     f"{s['median_time_s']:.1f} s per diagnosis "
                     f"(+ {s['median_simulation_s']:.1f} s simulation)")
    return "\n".join(lines)


def fleet_text(f, label):
    """One line on a clean fleet's flags."""
    flags = "; ".join(f"{x['actuator']} {x['parameter']} ({x['reason']})" for x in f["flags"])
    return (f"{label}: {f['actuator_days']} clean actuator-days of {f['actuators']} "
            f"actuators, {f['series_tested']} parameter series of three days or more "
            "tested, "
            f"{len(f['flags'])} flagged by the trend test" + (": " + flags if flags else "")
            + "; the report's largest change from the first days beyond 3 s.e.: "
            + (", ".join(f"{a} {o['parameter']} {o['change_percent']:.2g} % ({o['z']:.1f} "
                         "s.e.)" for a, o in f["changes_beyond_3se"].items()) or "none")
            + (f"; failed rows: {f['failed']}" if f.get("failed") else ""))


def report(rows, identify=None):
    """The summary (per kind), the fleet's flags; and their text."""
    out, text = {}, []
    if rows:
        out["summary"] = summarize(rows)
        text.append(summary_text(out["summary"]))
    if any(r["kind"] == "fleet" for r in rows):
        out["fleet_diagnose"] = fleet_trends(rows)
        days = sum(r["kind"] == "fleet" for r in rows)
        flagged = sum(r["kind"] == "fleet" and r["verdict"] != "none" for r in rows)
        text.append(f"fleet days with a verdict other than none: {flagged}/{days}")
        text.append(fleet_text(out["fleet_diagnose"], "pam fleet --job diagnose trends"))
    if identify:
        out["fleet_identify"] = identify
        text.append(fleet_text(identify, "pam fleet (identify) trends")
                    + f" ({identify['fleet_wall_s']:.0f} s)")
    return out, "\n".join(text)


def summarize_files(paths):
    """Print the draws and the summary of ``--out`` files, their rows pooled."""
    rows, identify = [], None
    for p in paths:
        d = json.loads(Path(p).read_text())
        rows += d.get("rows", [])
        identify = d.get("fleet_identify") or identify
    for r in rows:
        print(_line(r))
    print(report(rows, identify)[1])
    return 0


def identify_fleet(actuators, days=FLEET_DAYS, nominal=None, seed=SEED, echo=print):
    """``actuators`` clean actuators (plant ``a`` each) of ``days`` fleet days through
    ``pam fleet`` (its default identify job, one worker) and its report's trend analysis."""
    from pam_app.fleet import run_fleet
    from pam_app.fleet_report import analyze, load_records
    nominal = default_parameters() if nominal is None else nominal
    with tempfile.TemporaryDirectory(prefix="pam_spec_fleet_") as tmp:
        tmp = Path(tmp)
        (tmp / "data").mkdir()
        lines = ["actuator,date,data"]
        for i in range(actuators * days):
            a, _, date = fleet_day(i, days)
            cols = simulate_log(draw_plant(a, nominal, seed)[0], "fleet",
                                seed + IDENTIFY_OFFSET + i)
            write_trace_csv(tmp / "data" / f"A{a:02d}_{date}.csv", cols)
            lines.append(f"A{a:02d},{date},data/A{a:02d}_{date}.csv")
        (tmp / "manifest.csv").write_text("\n".join(lines) + "\n")
        run = run_fleet(tmp / "manifest.csv", tmp / "out", job="identify", workers=1,
                        echo=echo, report=False)
        records = load_records(tmp / "out")
    out = _flags(analyze(records), len(records))
    out.update(failed=[r.get("error") for r in run["failed"]], fleet_wall_s=run["wall_s"])
    return out


def _write(path, out):
    """Write the records atomically (a run stopped while writing keeps the last file)."""
    tmp = Path(f"{path}.part")
    tmp.write_text(json.dumps(out, indent=1, default=float) + "\n")
    tmp.replace(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=DRAWS, help=f"per kind (default {DRAWS})")
    ap.add_argument("--kinds", default=",".join(KINDS), help="mix,fleet (default both)")
    ap.add_argument("--jobs", type=int, default=None, help="diagnosis worker processes")
    ap.add_argument("--out", metavar="JSON")
    ap.add_argument("--seed", type=int, default=SEED,
                    help=f"base seed (default {SEED}, the reported one)")
    ap.add_argument("--identify-fleet", type=int, default=0, metavar="A",
                    help=f"also run pam fleet (identify) on A clean actuators x {FLEET_DAYS} "
                         "days (default 0: off)")
    ap.add_argument("--summarize", nargs="+", metavar="JSON",
                    help="only print the lines and the summary of earlier --out files "
                         "(their rows pooled: e.g. one run per kind)")
    a = ap.parse_args(argv)
    if a.summarize:
        return summarize_files(a.summarize)
    kinds = [k for k in a.kinds.split(",") if k]
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        ap.error(f"--kinds: unknown {bad}; known: {', '.join(KINDS)}")
    nominal = default_parameters()
    head = {"seed": a.seed, "noise": MIX_NOISE, "moved": MOVED, "shift": SHIFT,
            "jobs": a.jobs, "fleet_days": FLEET_DAYS}
    rows, t0, n_all = [], time.perf_counter(), a.draws * len(kinds)
    print(f"specificity: {a.draws} draws x {kinds}, seed {a.seed}, jobs {a.jobs}", flush=True)
    for i in range(a.draws):  # kinds alternate, so a run cut short keeps both
        for kind in kinds:
            rows.append(run_draw(i, kind, nominal, a.jobs, a.seed))
            el = time.perf_counter() - t0
            print(_line(rows[-1]) + f" [{len(rows)}/{n_all}, elapsed {el / 60:.1f} min, "
                  f"ETA {el / len(rows) * (n_all - len(rows)) / 60:.0f} min]", flush=True)
            if a.out:
                _write(a.out, {**head, **report(rows)[0], "rows": rows})
    identify = None
    if a.identify_fleet > 0:
        print(f"pam fleet (identify): {a.identify_fleet} clean actuators x {FLEET_DAYS} days",
              flush=True)
        identify = identify_fleet(a.identify_fleet, FLEET_DAYS, nominal, a.seed,
                                  echo=lambda s: print(s, flush=True))
    out, text = report(rows, identify)
    print(text, flush=True)
    if a.out:
        _write(a.out, {**head, **out, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
