"""``pam diagnose`` on data whose effect is withheld from it.

Each dataset is written by ``pam_app.synth`` to a neutrally named CSV (only the trace
columns: no metadata) and diagnosed by ``pam diagnose`` in a separate process, so nothing
but the file reaches the diagnosis. Which effect goes into which file comes from a seeded
shuffle of the effect library: a diagnosis that learnt the name any other way than from the
data could not follow the shuffle.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from pam_app.trials import trial_effect, write_plant
from pam_casadi.effects import draw, key_quantities

#: every test here runs whole diagnoses in subprocesses: ``pytest -m diagnosis``
pytestmark = pytest.mark.diagnosis
#: trials diagnosed here; every effect of the library, trial by trial, is
#: ``benchmarks/bench_diagnosis.py --sweep`` (the same trials, about a minute each)
N_TRIALS = 1
_write_plant = write_plant


def _diagnose(path, tmp_path, *extra):
    out = tmp_path / (path.stem + "_diagnosis.json")
    proc = subprocess.run([sys.executable, "-m", "pam_app.cli", "diagnose", str(path),
                           "--json", str(out), *extra], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(out.read_text()), proc


def _check_recovered(name, true_values, entry):
    want = key_quantities(name, true_values)
    got = key_quantities(name, entry["values"])
    for w, g in zip(want, got):
        assert g == pytest.approx(w, rel=0.3), f"{name}: fitted {g}, true {w}"


@pytest.mark.parametrize("i", range(N_TRIALS))
def test_withheld_effect_is_ranked_first(i, params, tmp_path):
    name, values = trial_effect(i)
    path = _write_plant(tmp_path / f"plant_{i}.csv", params, {name: values}, seed=i)
    res, proc = _diagnose(path, tmp_path)
    assert res["verdict"] == name, (values, res["ranking"][:3])
    first = res["ranking"][0]
    assert first["effect"] == name and first["significant"]
    _check_recovered(name, values, first)
    # the held-out error cut 3x, unless the effect leaves less than that to cut: then the
    # model with it must reach the noise floor in every signal (damping asymmetry: its
    # plant's baseline misfit is ~2x the noise in the angle and forces, 1x in pressures)
    floor = res["noise_floor"]
    at_floor = not floor["remains"] and all(
        v["ratio"] <= floor["ratio_threshold"] for v in floor["signals"].values())
    assert first["improvement"] >= 3.0 or at_floor, (first, floor)
    # no model cuts the held-out error past the noise: the cut stays under the one a model
    # at the floor would show (10 %: the floor is an estimate from the same data)
    assert first["improvement"] <= 1.1 * floor["reachable_improvement"], (first, floor)
    assert set(res["baseline"]["holdout_rmse"]) >= {"theta_deg", "p1_kpa", "p2_kpa"}
    assert {"signal", "phase", "share"} <= set(res["localization"][0])


#: one direction of the steady-state pair and of the pressure-curve pair (the dissipation
#: pair is told apart both ways below, from the angle and the pressures alone)
LOOK_ALIKES = [("dead_volume", "force_scale"), ("polytropic", "leakage")]


@pytest.mark.parametrize("true,look_alike", LOOK_ALIKES)
def test_look_alikes_are_told_apart(true, look_alike, params, tmp_path):
    """Both change the same thing (steady states; dissipation; the pressure curves); the
    data of one must select it, and leave the other insignificant once it is in."""
    values = draw(true, np.random.default_rng(len(true) + 3 * len(look_alike)))
    path = _write_plant(tmp_path / "plant.csv", params, {true: values}, seed=5)
    res, _ = _diagnose(path, tmp_path, "--effects", f"{look_alike},{true}")
    assert res["selected"] == [true], res["ranking"]
    other = next(r for r in res["ranking"] if r["effect"] == look_alike)
    assert not other["significant"] and other["relative_to"] == [true]


def test_two_effects_both_in_the_top_three(params, tmp_path):
    """Dead volume plus valve delay: forward selection adds the stronger, then finds the
    other once it is in (scored singly, a look-alike can push the delay down)."""
    rng = np.random.default_rng(11)
    effects = {"dead_volume": draw("dead_volume", rng), "valve_delay": draw("valve_delay", rng)}
    path = _write_plant(tmp_path / "plant_two.csv", params, effects, seed=11)
    # the pair among look-alikes of both (pressure curves, timing, steady states)
    res, _ = _diagnose(path, tmp_path, "--effects", "dead_volume,valve_delay,force_scale,"
                       "polytropic,leakage,supply_droop")
    top3 = [r["effect"] for r in res["ranking"][:3]]
    assert set(effects) <= set(top3), res["ranking"][:4]
    assert set(effects) <= set(res["selected"])
    for name in effects:  # the model with both: its fitted values
        _check_recovered(name, effects[name], {"values": res["how_far"]["values"][name]})


@pytest.mark.parametrize("true,look_alike", [("hysteresis", "coulomb_friction"),
                                             ("coulomb_friction", "hysteresis")])
def test_dissipation_look_alikes_without_force_gauges(true, look_alike, params, tmp_path):
    """Hysteresis in the muscles and friction in the joint, told apart from the angle and
    the pressures alone (the paper's Table 3 has no forces either)."""
    from pam_casadi.data import TRACE_COLUMNS, load_traces, write_csv
    values = draw(true, np.random.default_rng(9))
    full = _write_plant(tmp_path / "full.csv", params, {true: values}, seed=3)
    traces = load_traces(full)
    keep = [c for c in TRACE_COLUMNS if not c.startswith("force")]
    cols = {c: np.concatenate([np.asarray(d[c]) for d in traces.values()]) for c in keep[1:]}
    cols["experiment"] = np.concatenate([np.array([n] * len(d["t_s"]), dtype=object)
                                         for n, d in traces.items()])
    path = tmp_path / "plant.csv"
    write_csv(path, keep, cols)
    res, _ = _diagnose(path, tmp_path, "--effects", f"{look_alike},{true}")
    assert "force1_n" not in res["data"]["signals"]
    assert res["selected"] == [true], res["ranking"]
    _check_recovered(true, values, {"values": res["how_far"]["values"][true]})


def test_sparse_regression_flags_an_effect_outside_the_candidates(params, tmp_path):
    """A supply droop, with only dead volume and friction as candidates: whatever is
    selected, the residual pressure rates keep structure, on the filling-valve feature."""
    path = _write_plant(tmp_path / "plant.csv", params, {"supply_droop": [40.0]}, seed=2)
    res, _ = _diagnose(path, tmp_path, "--effects", "dead_volume,coulomb_friction",
                       "--report", str(tmp_path / "r.md"))
    flags = {u["target"]: u for u in res["sparse_regression"]["unexplained"]}
    assert "fill" in flags["pressure_rate_pa_s"]["terms"]
    assert res["verdict_caveat"] and "outside the library" in res["verdict_caveat"]
    assert "Caveat" in (tmp_path / "r.md").read_text()
