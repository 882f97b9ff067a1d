"""The independent test plant: the library's nominal model with no effect, each effect in
its physical direction, stepwise = batch, and no import of the library."""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pam_casadi
from benchmarks import blind_cases
from benchmarks.independent_plant import (
    EFFECTS,
    IndependentPlant,
    draw,
    key_magnitude,
    write_rest_table,
    write_trace_csv,
)
from pam_casadi.data import load_traces

PLANT_SOURCE = Path(__file__).resolve().parents[2] / "benchmarks" / "independent_plant.py"
QUIET = {k: 0.0 for k in blind_cases.MIX_NOISE}


@pytest.fixture(scope="module")
def pj():
    return pam_casadi.default_parameters().to_dict()


def pulse(plant, t_open, t_end=2.5, muscle=2, **kw):
    v = ([0, 0], [-1, 0]) if muscle == 2 else ([-1, 0], [0, 0])
    return plant.simulate([0.0, t_open], *v, t_end, **kw)


def test_nominal_matches_library(pj):
    params = pam_casadi.default_parameters()
    tr = pam_casadi.Simulator("cvodes").simulate(pam_casadi.ValveSchedule.pulse(0.5), 2.0,
                                                 params=params)
    c = pulse(IndependentPlant(pj), 0.5, 2.0)
    assert np.allclose(c["t_s"], tr.t_s)
    assert np.max(np.abs(c["theta_deg"] - tr.y["theta_deg"])) < 0.01
    for s in ("p1_kpa", "p2_kpa"):
        assert np.max(np.abs(c[s] - tr.y[s])) < 0.1
    for s in ("force1_n", "force2_n"):
        assert np.max(np.abs(c[s] - tr.y[s])) < 0.1


def test_nominal_matches_library_on_a_mixed_schedule(pj):
    params = pam_casadi.default_parameters()
    sched = pam_casadi.ValveSchedule([0.0, 0.3, 0.8, 1.1], [1, -1, 0, 0], [-1, 0, 1, 0])
    tr = pam_casadi.Simulator("cvodes").simulate(sched, 2.0, params=params)
    c = IndependentPlant(pj).simulate(sched.t_s, sched.valve1, sched.valve2, 2.0)
    assert np.array_equal(c["valve1"], tr.valve1) and np.array_equal(c["valve2"], tr.valve2)
    assert np.max(np.abs(c["theta_deg"] - tr.y["theta_deg"])) < 0.01
    assert np.max(np.abs(c["p2_kpa"] - tr.y["p2_kpa"])) < 0.1


def test_refuses_library_effect_parameters(pj):
    with pytest.raises(ValueError, match="friction_nm"):
        IndependentPlant({**pj, "friction_nm": 1.0})
    with pytest.raises(ValueError, match="unknown effect"):
        IndependentPlant(pj, {"coulomb_friction": {}})


def test_draws_lie_in_their_ranges(pj):
    rng = np.random.default_rng(3)
    for name, spec in EFFECTS.items():
        for _ in range(5):
            s = draw(name, rng)
            assert set(s) == set(spec["settings"])
            for k, (_, lo, hi) in spec["settings"].items():
                v = abs(s[k]) if name in ("sensor_offset", "load_torque") else s[k]
                if not (name == "stribeck_friction" and k == "static_nm"):
                    assert lo - 1e-12 <= v <= hi + 1e-12, (name, k, v)
    fr = draw("stribeck_friction", rng)
    assert 1.2 <= fr["static_nm"] / fr["coulomb_nm"] <= 2.0


def overshoot(c):
    th = c["theta_deg"]
    return th[-1] - th.min()    # the swing beyond the final angle (theta moves negative)


def test_friction_reduces_overshoot(pj):
    fr = {"coulomb_nm": 1.5, "static_nm": 2.5, "stribeck_speed_rad_s": 0.1,
          "viscous_nm_s": 0.1}
    nom = pulse(IndependentPlant(pj), 0.3)
    f = pulse(IndependentPlant(pj, {"stribeck_friction": fr}), 0.3)
    assert overshoot(f) < 0.8 * overshoot(nom)
    plant = IndependentPlant(pj, {"stribeck_friction": fr})
    # well above the Stribeck speed the torque is the Coulomb level plus the viscous part
    assert plant.friction(3.0) == pytest.approx(1.5 + 0.3, rel=1e-6)
    assert plant.friction(0.03) > 2.0 and plant.friction(-3.0) == pytest.approx(-1.8)


def spring_force_branches(pj, effects):
    """Muscle 1's force less its damper vs its contraction, on opening and closing
    strokes of an exhaust-then-fill of muscle 2 (valve 1 holds: a one-valued curve
    without hysteresis); returns the mean branch difference [N]."""
    plant = IndependentPlant(pj, effects)
    plant.reset()
    k, f, kd = [], [], []
    for i in range(500):
        code = -1 if i < 80 else (1 if 250 <= i < 330 else 0)
        plant.step((0, code), 0.005)
        (k1, _), (kd1, _), (f1, _) = plant.tensions(plant.x)
        k.append(k1)
        kd.append(kd1)
        f.append(f1 + plant.ref.R * plant.x[2] * kd1)
    k, f, kd = map(np.array, (k, f, kd))
    up, down = kd > 0.02, kd < -0.02
    grid = np.linspace(max(k[up].min(), k[down].min()), min(k[up].max(), k[down].max()), 20)
    iu, idn = np.argsort(k[up]), np.argsort(k[down])
    return float(np.mean(np.interp(grid, k[down][idn], f[down][idn])
                         - np.interp(grid, k[up][iu], f[up][iu])))

@pytest.mark.slow

def test_hysteresis_makes_a_loop(pj):
    h = {"amplitude_n": 25.0, "width": 0.002, "n": 2.0, "beta": 0.7, "gamma": 0.3}
    assert abs(spring_force_branches(pj, {})) < 1.0
    width = spring_force_branches(pj, {"hysteresis": h})
    assert 1.5 * 25.0 < width < 2.05 * 25.0     # extending above contracting, by about 2 H
    assert key_magnitude("hysteresis", h, pj) == pytest.approx(25.0)


def test_hysteresis_path_dependence(pj):
    """The rest angle after the same pulse differs with the hysteresis, by the friction-like
    band the force offset opens."""
    h = {"amplitude_n": 25.0, "width": 0.002, "n": 1.5, "beta": 0.6, "gamma": 0.4}
    nom = pulse(IndependentPlant(pj), 0.4)
    hy = pulse(IndependentPlant(pj, {"hysteresis": h}), 0.4)
    assert abs(hy["theta_deg"][-1] - nom["theta_deg"][-1]) > 0.2


def test_bladder_is_relaxed_at_rest_length_and_stiffens_with_the_hoop_stretch(pj):
    """Mooney-Rivlin bladder: no force at the rest length, a pull below it, a push above;
    with C01 = 0 and the braid's own angle its small-strain stiffness is the neo-Hookean
    E (2 cot^2 a0 per unit E: d2W/dk2 at k = 0 of (lz^2 + lt^2 + lr^2 - 3) / 2)."""
    b = {"stiffness_n": 30.0, "c01_share": 0.0, "alpha0_rad": 0.44}
    plant = IndependentPlant(pj, {"bladder": b})
    assert plant.bladder_force(0.0) == pytest.approx(0.0, abs=1e-6)
    assert plant.bladder_force(-0.02) > 0 > plant.bladder_force(0.02)
    h = 1e-4
    slope = (plant.bladder_force(h) - plant.bladder_force(-h)) / (2 * h)
    # a = lz^2 (a' = -2, a'' = 2), b = lt^2 (b' = 2q, b'' = -2q, q = cot^2 a0), u = a b
    # (u' = 2q - 2, u'' = 2 - 10q): W'' = (a'' + b'' + 2u'^2 - u'') / 2 = 4q + 4(q - 1)^2
    q = 1 / math.tan(0.44) ** 2
    assert slope == pytest.approx(-30.0 * (4 * q + 4 * (q - 1) ** 2), rel=1e-3)
    # the second invariant's share changes the shape, not the small-strain stiffness
    mr = IndependentPlant(pj, {"bladder": dict(b, c01_share=0.5)})
    assert (mr.bladder_force(h) - mr.bladder_force(-h)) / (2 * h) == pytest.approx(slope,
                                                                                 rel=1e-3)
    assert mr.bladder_force(0.2) != pytest.approx(plant.bladder_force(0.2), rel=1e-3)


def test_bladder_key_is_its_force_and_meets_the_library_on_a_common_geometry(pj):
    """The bladder's key magnitude is its force's RMS over the compared contractions; a
    neo-Hookean plant bladder (C01 = 0) on the library's rest angle with A_w G = E has the
    library's force there (two codes, one law), and a plant on a smaller rest angle needs a
    smaller E for the same force (why the material constants are not what is compared)."""
    from benchmarks.blind_diagnosis import library_key
    from benchmarks.independent_plant import BLADDER_KEY_CONTRACTIONS
    params = pam_casadi.default_parameters()
    b = {"stiffness_n": 30.0, "c01_share": 0.0, "alpha0_rad": params["braid_alpha0_rad"]}
    plant = IndependentPlant(pj, {"bladder": b})
    rms = math.sqrt(np.mean([plant.bladder_force(k) ** 2 for k in BLADDER_KEY_CONTRACTIONS]))
    assert key_magnitude("bladder", b, pj) == pytest.approx(rms, rel=1e-12)
    assert library_key("passive_elasticity", [30.0], params) == pytest.approx(rms, rel=1e-5)
    smaller = key_magnitude("bladder", dict(b, alpha0_rad=0.39), pj)
    assert smaller > 1.1 * rms       # the same A_w G pulls harder on a smaller rest angle


def test_branch_hysteresis_saturates_at_the_slip_force(pj):
    """Maxwell-slip elements in pressure: elastic at first (slope H_j / w_j), then slipping
    at +-H_j; the sum settles at +-H after a monotone change of several widths."""
    h = {"amplitude_n": 12.0, "width_kpa": 10.0}
    plant = IndependentPlant(pj, {"branch_hysteresis": h})
    z = [0.0, 0.0, 0.0]
    rate = 1e5  # Pa/s
    for _ in range(4000):  # 0.4 s at 1e5 Pa/s: 40 kPa up, explicit Euler of the rates
        z = [zi + 1e-4 * r for zi, r in zip(z, plant._slip_rates(z, rate))]
    assert sum(z) == pytest.approx(12.0, rel=0.01)
    first = plant._slip_rates([0.0, 0.0, 0.0], rate)
    assert first[0] == pytest.approx(12.0 * 0.5 / (0.5 * 1e4) * rate)
    back = plant._slip_rates(z, -rate)
    assert all(r < 0 for r in back)  # unloading leaves the slip at once: elastic again


def first_drop(c, kpa=1.0):
    return c["t_s"][np.argmax(c["p2_kpa"] < c["p2_kpa"][0] - kpa)]


def test_valve_lag_later_and_slower(pj):
    lag = {"dead_time_s": 0.01, "tau_s": 0.015}
    nom = pulse(IndependentPlant(pj), 0.3, 0.5, dt_out=1e-4)
    lg = pulse(IndependentPlant(pj, {"valve_lag": lag}), 0.3, 0.5, dt_out=1e-4)
    assert np.all(lg["p2_kpa"][lg["t_s"] <= 0.01] == pytest.approx(548.0, abs=1e-6))
    delay = first_drop(lg) - first_drop(nom)
    assert 0.01 < delay < 0.01 + 0.015 + 0.002
    def rate(c, t):   # pressure change rate [kPa/s] at t
        i = np.searchsorted(c["t_s"], t)
        return (c["p2_kpa"][i + 1] - c["p2_kpa"][i]) / 1e-4
    # the opening builds up over tau: 5 ms after the arrival the flow is well below full
    assert abs(rate(lg, 0.015)) < 0.5 * abs(rate(nom, 0.0))
    def drop(c, t):
        return 548.0 - c["p2_kpa"][np.searchsorted(c["t_s"], t)]
    assert drop(lg, 0.025) < 0.4 * drop(nom, 0.025)
    assert key_magnitude("valve_lag", lag, pj) == pytest.approx(0.025)


def test_supply_line_sags_and_recovers(pj):
    line = {"droop_kpa": 40.0, "volume_l": 0.5}
    sched = ([0.0, 0.76, 1.5, 1.78], [0, 0, 0, 0], [-1, 0, 1, 0], 3.3)
    nom = IndependentPlant(pj).simulate(*sched)
    sl = IndependentPlant(pj, {"supply_line": line}).simulate(*sched)
    i_end = np.searchsorted(nom["t_s"], 1.78)
    assert sl["p2_kpa"][i_end] < nom["p2_kpa"][i_end] - 2.0       # slower filling
    plant = IndependentPlant(pj, {"supply_line": line})
    plant.reset()
    j = plant.idx["supply_line"]
    ps, line_p = plant.ref.ps, []
    for i in range(330):
        plant.step((0, -1 if i < 76 else (1 if 150 <= i < 178 else 0)), 0.01)
        line_p.append(plant.x[j])
    line_p = np.array(line_p)
    assert ps - line_p.min() > 0.3 * 40e3                       # it sags while filling
    assert ps - line_p[-1] < 0.01 * 40e3                        # and recovers after
    # the calibration: one choked filling valve holds the line at the source less the droop
    x = plant.rest_state(p2_kpa=50.0)
    x[j] = ps - 40e3
    assert plant.rhs(0.0, x, (0, 1))[j] == pytest.approx(0.0, abs=1e-3)


def test_laminar_leak_rate_proportional_to_gauge_pressure(pj):
    g = 1.5e-11
    plant = IndependentPlant(pj, {"laminar_leak": {"G_m3_per_s_pa": g}})
    rates = []
    for p0 in (548.0, 300.0):
        plant.reset(p1_kpa=p0, p2_kpa=p0)
        r = plant.step((0, 0), 0.02)
        rates.append((r["p2_kpa"] - p0) / 0.02)
        assert abs(r["theta_deg"]) < 1e-9           # symmetric: the volumes stay put
    v0 = plant.ref.V(plant.ref.k0)
    assert rates[0] == pytest.approx(-plant.ref.pa * g * 548e3 / v0 / 1e3, rel=0.01)
    assert rates[0] / rates[1] == pytest.approx(548.0 / 300.0, rel=0.01)
    # the key: the orifice conductance of equal flow at 300 kPa gauge
    c_eq = key_magnitude("laminar_leak", {"G_m3_per_s_pa": g}, pj)
    assert c_eq * (plant.ref.pa + 3e5) == pytest.approx(g * 3e5)


def test_thermal_recovers_at_constant_volume(pj):
    tau = 0.5
    plant = IndependentPlant(pj, {"thermal": {"tau_s": tau, "gamma": 1.4}})
    plant.reset()
    plant.step((-1, -1), 0.1)                      # both exhaust: the arm stays at 0
    p_close = plant.readings(plant.x, noisy=False)["p1_kpa"]
    p = [plant.step((0, 0), 0.2)["p1_kpa"] for _ in range(3)]
    assert abs(plant.readings(plant.x)["theta_deg"]) < 1e-9
    assert p_close < p[0] < p[1] < p[2]            # the pressure rises after closing
    assert (p[2] - p[1]) / (p[1] - p[0]) == pytest.approx(math.exp(-0.2 / tau), rel=1e-3)
    j = plant.idx["thermal"]
    p_iso = (plant.x[2] * plant.Tw / plant.x[j] - plant.ref.pa) / 1e3
    p_inf = p[2] + (p[2] - p[1]) * math.exp(-0.2 / tau) / (1 - math.exp(-0.2 / tau))
    assert p_inf == pytest.approx(p_iso, abs=0.05)          # toward the isothermal value
    nom = IndependentPlant(pj)
    nom.reset()
    assert nom.step((-1, -1), 0.1)["p1_kpa"] > p_close     # the fast exhaust cools the air


def test_sensor_offset_shifts_readings_exactly(pj):
    off = {"p1_kpa": 7.5, "p2_kpa": -12.0}
    nom = pulse(IndependentPlant(pj, noise={"p1_kpa": 0.5}, seed=4), 0.3, 1.0)
    so = pulse(IndependentPlant(pj, {"sensor_offset": off}, {"p1_kpa": 0.5}, 4), 0.3, 1.0)
    assert np.allclose(so["p1_kpa"] - nom["p1_kpa"], 7.5, atol=1e-9)
    assert np.allclose(so["p2_kpa"] - nom["p2_kpa"], -12.0, atol=1e-9)
    assert np.array_equal(so["theta_deg"], nom["theta_deg"])


def test_simple_effects_directions(pj):
    nom = pulse(IndependentPlant(pj), 0.3, 1.5)
    lt = pulse(IndependentPlant(pj, {"load_torque": {"torque_nm": 2.0}}), 0.3, 1.5)
    assert lt["theta_deg"][-1] < nom["theta_deg"][-1] - 0.3      # a torque against theta
    cs = pulse(IndependentPlant(pj, {"conductance_scale": {"valve1": 1.0, "valve2": 0.8}}),
               0.3, 1.5)
    assert cs["p2_kpa"][-1] > nom["p2_kpa"][-1] + 5.0            # less air let out
    fs = IndependentPlant(pj, {"force_scale": {"scale": 1.1}}).reset()
    assert fs["force1_n"] == pytest.approx(1.1 * IndependentPlant(pj).reset()["force1_n"])


def test_noise_is_seeded(pj):
    noise = {"theta_deg": 0.02, "p1_kpa": 0.5}
    a = pulse(IndependentPlant(pj, noise=noise, seed=1), 0.2, 0.5)
    b = pulse(IndependentPlant(pj, noise=noise, seed=1), 0.2, 0.5)
    c = pulse(IndependentPlant(pj), 0.2, 0.5)
    assert np.array_equal(a["p1_kpa"], b["p1_kpa"])
    assert 0.4 < np.std(a["p1_kpa"] - c["p1_kpa"]) < 0.6
    assert np.array_equal(a["p2_kpa"], c["p2_kpa"])


def test_step_equals_simulate(pj):
    effects = {"valve_lag": {"dead_time_s": 0.013, "tau_s": 0.008},
               "thermal": {"tau_s": 0.6, "gamma": 1.4},
               "hysteresis": {"amplitude_n": 20.0, "width": 0.003, "n": 1.0, "beta": 0.5,
                              "gamma": 0.5}}
    rng = np.random.default_rng(5)
    codes = np.repeat(rng.integers(-1, 2, (8, 2)), 10, axis=0)   # 80 steps of 10 ms
    codes[-30:] = 0
    t = np.arange(len(codes)) * 0.01
    batch = IndependentPlant(pj, effects).simulate(t, codes[:, 0], codes[:, 1], 0.8, 0.01)
    plant = IndependentPlant(pj, effects)
    plant.reset()
    steps = [plant.step(c, 0.01) for c in codes]
    for s, tol in (("theta_deg", 1e-4), ("p1_kpa", 2e-3), ("p2_kpa", 2e-3), ("force2_n", 1e-2)):
        assert np.max(np.abs(np.array([r[s] for r in steps]) - batch[s][1:])) < tol, s


def test_plant_imports_nothing_of_the_library():
    text = PLANT_SOURCE.read_text() + (PLANT_SOURCE.parent / "scipy_reference.py").read_text()
    for pkg in ("pam_casadi", "identification", "mpc", "pam_app"):
        assert f"import {pkg}" not in text and f"from {pkg}" not in text
    code = ("import sys, benchmarks.independent_plant, benchmarks.blind_cases; "
            "bad = [m for m in sys.modules if m.split('.')[0] in "
            "('pam_casadi', 'identification', 'mpc', 'pam_app', 'casadi')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    root = PLANT_SOURCE.parents[1]
    r = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_blind_cases_drawn_as_documented(pj):
    cases = blind_cases.build_cases(pj)
    assert cases == blind_cases.build_cases(pj)          # the seed is fixed
    assert len(cases) >= 12
    groups = [tuple(c["effects"]) for c in cases]
    for name in blind_cases.DIAGNOSABLE:
        assert (name,) in groups
    assert sum(len(g) == 2 for g in groups) == 2 and groups.count(()) == 1
    for c in cases:
        assert [k["effect"] for k in c["keys"]] == list(c["effects"])
        for k in c["keys"]:
            assert np.isfinite(k["value"]) and k["value"] > 0 and k["how"]


def test_write_case_is_a_trace_csv(pj, tmp_path):
    case = blind_cases.build_cases(pj)[2]
    exps = dict(list(blind_cases.mix_experiments().items())[-4:])
    blind_cases.write_case(tmp_path / "c.csv", case, pj, exps)
    traces = load_traces(tmp_path / "c.csv")
    assert list(traces) == list(exps)
    r = traces["random_1"]
    assert r["t_s"][1] - r["t_s"][0] == pytest.approx(blind_cases.DT_S)
    assert np.all(r["valve1"][r["t_s"] >= 1.2] == 0)
    assert 0.3 < np.std(np.diff(r["p1_kpa"][r["t_s"] > 2.0])) / math.sqrt(2) < 0.7


def test_write_trace_csv_round_trip(pj, tmp_path):
    c = pulse(IndependentPlant(pj), 0.2, 0.3)
    write_trace_csv(tmp_path / "t.csv", {"e": c})
    back = load_traces(tmp_path / "t.csv")["e"]
    for s in ("t_s", "theta_deg", "p2_kpa", "force1_n"):
        assert np.allclose(back[s], c[s], rtol=1e-9, atol=1e-9)
    assert np.array_equal(back["valve2"], c["valve2"])


def test_mix_set_definition():
    exps = blind_cases.mix_experiments()
    assert len(exps) == 10
    assert exps["exhaust_0.7"] == ([0.0, 0.7], [0, 0], [-1, 0], 2.5)
    t, v1, v2, t_end = exps["deflate_0.92_fill_0.16"]
    assert t == [0.0, 0.92, 1.5, 1.66] and v2 == [-1, 0, 1, 0]
    assert t_end == pytest.approx(3.16)
    for i in (1, 2, 3):
        t, v1, v2, t_end = exps[f"random_{i}"]
        assert 3 <= len(t) <= 6 and t[-1] == 1.2 and v1[-1] == v2[-1] == 0
        assert t_end == pytest.approx(2.7)


@pytest.mark.slow
def test_every_case_differs_visibly_from_nominal(pj):
    nominal = blind_cases.simulate_case({"name": "case00", "effects": {}}, pj, None, QUIET)
    for case in blind_cases.build_cases(pj):
        vis = blind_cases.visibility(case, pj, None, nominal)
        if case["effects"]:
            assert vis["best"][2] >= 3.0, (case["name"], vis["best"])
            assert max(vis["overall"].values()) >= 2.0, (case["name"], vis["overall"])
        else:
            assert max(vis["overall"].values()) == 0.0


@pytest.mark.slow
def test_rest_table_of_a_sticking_arm(pj, tmp_path, params, table3):
    """The plant's rest-state table: without effects it is the library's torque balance
    (to 0.05 deg and 0.1 kPa, the rows' own initial pressures); with Stribeck friction
    (sliding 1.5, static 2.5 N m) the arm sticks 0.8-1.9 deg short of it, more on the longer
    swings."""
    from pam_casadi.data import load_steady_table
    from pam_casadi.steady import predict_steady_table
    t_opens = np.round(np.arange(0.1, 1.55, 0.1), 2)
    clean = np.array(write_rest_table(tmp_path / "c.csv", IndependentPlant(pj), t_opens,
                                      noise=(0, 0, 0), seed=5))
    pred = predict_steady_table(load_steady_table(tmp_path / "c.csv"), params)
    np.testing.assert_allclose(clean[:, 6], pred["theta_final_deg"], atol=0.05)
    np.testing.assert_allclose(clean[:, 3:5], np.column_stack(
        [pred["p1_final_kpa"], pred["p2_final_kpa"]]), atol=0.1)
    rough = IndependentPlant(pj, {"stribeck_friction": {
        "coulomb_nm": 1.5, "static_nm": 2.5, "stribeck_speed_rad_s": 0.1,
        "viscous_nm_s": 0.05}})
    held = np.array(write_rest_table(tmp_path / "f.csv", rough, t_opens, noise=(0, 0, 0),
                                     seed=5))
    short = held[:, 6] - clean[:, 6]
    assert np.all((short > 0.7) & (short < 2.0)) and short[-1] > 2 * short[1]
