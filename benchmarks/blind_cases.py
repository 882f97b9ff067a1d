"""Blind-test cases for the diagnosis: plants from
:mod:`benchmarks.independent_plant` with effects drawn at random, and their trace CSVs.

The cases are drawn once from ``numpy.random.default_rng(SEED)`` with ``SEED = 12`` (the
issue's number), fixed in this file before any case was simulated or diagnosed and not to
be changed after looking at an outcome. The draw, in this order:

1. each of :data:`DIAGNOSABLE` alone (its settings from
   :func:`benchmarks.independent_plant.draw`);
2. two two-effect cases, each a pair of distinct effects chosen from :data:`DIAGNOSABLE`
   by the generator, both drawn;
3. one case with no effect;
4. three more singles, effects chosen by the generator without replacement, drawn anew;
5. the second round (the library's ``passive_elasticity`` and ``force_hysteresis``
   candidates): each of :data:`DIAGNOSABLE_2` alone, twice, drawn from
   ``default_rng(SEED_2)`` (``SEED_2 = 122``: the second draw; fixed, like ``SEED``,
   before any of its cases was simulated), appended so that every earlier case stays.

Each case lists its effect names, the drawn settings and, per effect, the key magnitude
to compare with the library's candidate (:func:`benchmarks.independent_plant.key_magnitude`,
``EFFECTS[name]["key"]`` says how), with whether the forms are comparable.

The data: the ten-experiment ``mix`` set built here from its definition (muscle 2's exhaust
pulses of :data:`MIX_T_OPEN_S`, 2.5 s each; the two deflate-then-fill tests; three random
sequences of :data:`SCHEDULE_SEED`), sampled every :data:`DT_S` with :data:`MIX_NOISE`.
"""
import numpy as np

from benchmarks.independent_plant import (
    EFFECTS,
    IndependentPlant,
    draw,
    key_magnitude,
    write_trace_csv,
)

#: Seed of the case draw: the issue's number, fixed before any outcome was seen.
SEED = 12
#: Seed of the three random valve sequences of the mix set (the same for every case).
SCHEDULE_SEED = 0
#: Effects a diagnosis could meet, each drawn alone.
DIAGNOSABLE = ("stribeck_friction", "hysteresis", "valve_lag", "supply_line", "laminar_leak",
               "thermal")
#: The second round's effects, each drawn alone twice (seed :data:`SEED_2`).
DIAGNOSABLE_2 = ("bladder", "branch_hysteresis")
SEED_2 = 122
#: Effects whose key magnitude has a library counterpart of comparable form (thermal: since
#: the library's ``thermal`` candidate, the same heat-exchange time constant; bladder: the
#: same small-strain stiffness; branch hysteresis: the same settled branch force).
COMPARABLE = {"stribeck_friction", "hysteresis", "valve_lag", "supply_line", "laminar_leak",
              "thermal", "bladder", "branch_hysteresis"}
MIX_T_OPEN_S = (0.1, 0.4, 0.7, 1.0, 1.3)
DEFLATE_FILL = ((0.76, 0.28), (0.92, 0.16))
FILL_START_S = 1.5
SETTLE_S = 1.5
DT_S = 2e-3
MIX_NOISE = {"theta_deg": 0.02, "p1_kpa": 0.5, "p2_kpa": 0.5, "force1_n": 2.0,
             "force2_n": 2.0}


def mix_experiments(seed=SCHEDULE_SEED):
    """The ten experiments: ``{name: (t_cmd, valve1, valve2, t_end)}`` [s, codes, s].

    Exhaust pulses of muscle 2 from the set-up for each T0 (2.5 s); deflate-then-fill:
    exhaust muscle 2 for T_od, hold, fill it from 1.5 s for T_oi, then 1.5 s more; random
    sequences: 2-5 rows (the first at 0, the others at times uniform in (0.05, 1.2) s on
    the 2 ms grid) of codes uniform in {-1, 0, 1}, both valves hold from 1.2 s, 1.5 s more.
    """
    out = {f"exhaust_{t:g}": ([0.0, t], [0, 0], [-1, 0], 2.5) for t in MIX_T_OPEN_S}
    for td, ti in DEFLATE_FILL:
        t_fill = FILL_START_S
        out[f"deflate_{td:g}_fill_{ti:g}"] = ([0.0, td, t_fill, t_fill + ti], [0, 0, 0, 0],
                                              [-1, 0, 1, 0], t_fill + ti + SETTLE_S)
    rng = np.random.default_rng(seed)
    for i in range(3):
        n = int(rng.integers(2, 6))
        t = np.unique(np.round(np.r_[0.0, rng.uniform(0.05, 1.2, n - 1)] / DT_S) * DT_S)
        v1, v2 = rng.integers(-1, 2, t.size), rng.integers(-1, 2, t.size)
        out[f"random_{i + 1}"] = (list(np.r_[t, 1.2]), list(np.r_[v1, 0]),
                                  list(np.r_[v2, 0]), 1.2 + SETTLE_S)
    return out


def _keys(effects, params_json):
    return [{"effect": name, "setting": EFFECTS[name]["key"][0],
             "library": EFFECTS[name]["key"][1], "how": EFFECTS[name]["key"][2],
             "value": float(key_magnitude(name, s, params_json)),
             "comparable": name in COMPARABLE} for name, s in effects.items()]


def build_cases(params_json, seed=SEED, seed_2=SEED_2):
    """The blind cases, drawn as the module docstring says (``seed``, ``seed_2``: another
    draw of the same design, for a check on magnitudes no test was written against).

    Returns
    -------
    list of dict
        ``{"name", "effects": {effect: settings}, "keys": [{"effect", "setting",
        "library", "how", "value", "comparable"}]}``.
    """
    rng = np.random.default_rng(seed)
    groups = [[name] for name in DIAGNOSABLE]
    groups += [sorted(rng.choice(DIAGNOSABLE, 2, replace=False)) for _ in range(2)]
    groups.append([])
    groups += [[str(n)] for n in rng.choice(DIAGNOSABLE, 3, replace=False)]
    n_first = len(groups)
    rng_2 = np.random.default_rng(seed_2)
    groups += [[name] for _ in range(2) for name in DIAGNOSABLE_2]
    cases = []
    for i, group in enumerate(groups):
        gen = rng if i < n_first else rng_2
        effects = {str(name): draw(str(name), gen) for name in group}
        label = "+".join(effects) or "none"
        cases.append({"name": f"case{i + 1:02d}_{label}", "effects": effects,
                      "keys": _keys(effects, params_json)})
    return cases


def simulate_case(case, params_json, experiments=None, noise=None, seed=None):
    """``{experiment: columns}`` of the case's plant (noise :data:`MIX_NOISE` unless given;
    the noise seed defaults to the case's number)."""
    experiments = mix_experiments() if experiments is None else experiments
    seed = int(case["name"][4:6]) if seed is None else seed
    plant = IndependentPlant(params_json, case["effects"], MIX_NOISE if noise is None
                             else noise, seed)
    return {name: plant.simulate(t, v1, v2, t_end, DT_S)
            for name, (t, v1, v2, t_end) in experiments.items()}


def write_case(path, case, params_json, experiments=None):
    """Simulate the case on the mix set (``experiments``, default :func:`mix_experiments`)
    and write the trace CSV at ``path``; returns the columns."""
    cols = simulate_case(case, params_json, experiments)
    write_trace_csv(path, cols)
    return cols


def visibility(case, params_json, experiments=None, nominal=None):
    """How far the case's noise-free data lie from the nominal plant's, in noise std
    (:data:`MIX_NOISE`): RMS difference per signal, over all experiments and per
    experiment.

    A case counts as visible when in at least one experiment one signal lies 3 std or
    more (RMS) from nominal: held out, that experiment's error is then at least
    sqrt(1 + 3^2) = 3.2 times the noise floor, so a 3x cut is possible. ``nominal``
    (noise-free nominal columns) may be passed to save its simulation.

    Returns
    -------
    dict
        ``{"overall": {signal: ratio}, "per_experiment": {name: {signal: ratio}},
        "best": (experiment, signal, ratio)}``.
    """
    quiet = {k: 0.0 for k in MIX_NOISE}
    nominal = nominal or simulate_case({"name": "case00", "effects": {}}, params_json,
                                       experiments, quiet)
    cols = simulate_case(case, params_json, experiments, quiet)
    diff = {e: {s: cols[e][s] - nominal[e][s] for s in MIX_NOISE} for e in cols}

    def rms(d, s):
        return float(np.sqrt(np.mean(d ** 2)) / MIX_NOISE[s])

    overall = {s: rms(np.concatenate([diff[e][s] for e in diff]), s) for s in MIX_NOISE}
    per = {e: {s: rms(d[s], s) for s in MIX_NOISE} for e, d in diff.items()}
    best = max(((e, s, v) for e in per for s, v in per[e].items()), key=lambda r: r[2])
    return {"overall": overall, "per_experiment": per, "best": best}


def main():
    """Print the cases and their visibility (RMS difference from nominal / noise std)."""
    import json
    import sys
    if len(sys.argv) < 2:
        raise SystemExit("usage: python -m benchmarks.blind_cases PARAMS.json "
                         "(from `pam params --json`)")
    with open(sys.argv[1]) as fh:
        params_json = json.load(fh)
    quiet = {k: 0.0 for k in MIX_NOISE}
    nominal = simulate_case({"name": "case00", "effects": {}}, params_json, None, quiet)
    for case in build_cases(params_json):
        vis = visibility(case, params_json, None, nominal)
        keys = ", ".join(f"{k['effect']} {k['value']:.4g} vs {k['library']}"
                         for k in case["keys"])
        over = vis["overall"]
        print(f"{case['name']}: {keys or '-'}; overall {max(over.values()):.1f} std "
              f"({max(over, key=over.get)}), best {vis['best'][2]:.1f} std "
              f"({vis['best'][0]} {vis['best'][1]})")


if __name__ == "__main__":
    main()
