"""pam identify / predict --force-map on the built-in measurements of real muscles."""
import csv
import json

import numpy as np
import pytest

from identification.force_map import fit_law, refit_force_map, write_measured_law
from pam_app.cli import main
from pam_casadi import default_parameters, force_laws, isometric
from pam_casadi.data import load_force_map
from pam_casadi.errors import DataError
from pam_casadi.paths import data_file


@pytest.fixture(scope="module")
def force_map():
    return load_force_map(data_file("festo20_plateaus.csv"))


@pytest.fixture(scope="module")
def refit(force_map):
    return refit_force_map(force_map, default_parameters("datasheet"), "length")


def test_braid_law_beats_datasheet_twice_on_each_held_out_length(refit):
    assert len(refit.folds) == 4  # every rest length held out in turn
    for fold in refit.folds:
        for branch in ("inflate", "exhaust"):
            assert fold["braid"][branch] * 2 <= fold["datasheet"][branch], fold["held_out"]
        assert not fold["braid_on_bound"]


def test_refit_beats_datasheet_on_all_points(refit):
    ds, br = refit.overall["datasheet"], refit.overall["braid"]
    assert br["all"] < ds["all"] / 3
    assert refit.fits["polynomial"].values.keys() >= {"a00", "a05"}


def test_recovers_a_known_braid_law(force_map):
    # synthetic forces from an independent numpy formula of the braid law
    true = {"braid_alpha0_rad": 0.46, "braid_mu": 0.9, "braid_K_el_N": 1500.0,
            "braid_p_th_pa": 6e4, "braid_l_end_m": 0.02, "braid_g_per_mpa": 0.05}
    k, p, l0 = force_map["contraction"], force_map["pressure_kpa"] * 1e3, force_map["rest_length_m"]
    a0 = true["braid_alpha0_rad"]
    f = (np.pi * 0.02 ** 2 / 4 * (p - 6e4) * (3 * np.cos(a0) ** 2 * (1 - 0.9 * k) ** 2 - 1)
         / np.sin(a0) ** 2 * (1 - 0.02 / l0) * (1 + 0.05 * p / 1e6) - 1500.0 * k)
    keep = f > 50  # away from the slack floor
    data = {c: force_map[c][keep] for c in ("contraction", "pressure_kpa", "rest_length_m")}
    data["force_n"] = f[keep]
    lf = fit_law("braid", data, np.arange(keep.sum()), default_parameters("datasheet"))
    for n, v in true.items():
        assert lf.values[n] == pytest.approx(v, rel=1e-4, abs=1e-6), n


@pytest.mark.parametrize("structure", ["braid+bladder", "braid+branch"])
def test_recovers_a_known_bladder_or_branch_difference(force_map, structure):
    """The structures of the diagnosis: forces from an independent numpy formula of the
    braid law plus the neo-Hookean bladder (energy written from the braid's geometry) or
    plus a settled branch force -+H (inflate: -H, exhaust: +H)."""
    a0, e, h = 0.46, 40.0, 8.0
    k, p, l0 = force_map["contraction"], force_map["pressure_kpa"] * 1e3, force_map["rest_length_m"]
    f = (np.pi * 0.02 ** 2 / 4 * (p - 6e4) * (3 * np.cos(a0) ** 2 * (1 - 0.9 * k) ** 2 - 1)
         / np.sin(a0) ** 2 * (1 - 0.02 / l0) * (1 + 0.05 * p / 1e6) - 1500.0 * k)
    if structure == "braid+bladder":
        def energy(kk):
            lz = 1 - kk
            lt = np.sin(np.arccos(lz * np.cos(a0))) / np.sin(a0)
            return 0.5 * (lz ** 2 + lt ** 2 + 1 / (lz * lt) ** 2 - 3)
        f = f - e * (energy(k + 1e-6) - energy(k - 1e-6)) / 2e-6
        key, want = "bladder_stiffness_n", e
    else:
        f = f - h * np.where(force_map["phase"] == "inflate", 1.0, -1.0)
        key, want = "hysteresis_n", h
    keep = f > 50  # away from the slack floor
    data = {c: force_map[c][keep] for c in ("contraction", "pressure_kpa", "rest_length_m",
                                            "phase")}
    data["force_n"] = f[keep]
    lf = fit_law(structure, data, np.arange(keep.sum()), default_parameters("datasheet"))
    assert lf.values[key] == pytest.approx(want, rel=1e-4)
    assert lf.values["braid_mu"] == pytest.approx(0.9, rel=1e-4)
    assert not lf.on_bound


def test_measured_preset_is_the_refit(tmp_path):
    rec = write_measured_law(tmp_path / "law.json")
    with open(data_file("force_law_measured.json")) as fh:
        stored = json.load(fh)
    for n, v in rec["values"].items():
        assert stored["values"][n] == pytest.approx(v, rel=1e-6)

@pytest.mark.slow

def test_cli_identify_and_predict_keep_the_input_columns(tmp_path, capsys):
    src = tmp_path / "map.csv"
    with open(data_file("festo20_plateaus.csv")) as fh:
        rows = list(csv.reader(fh))
    # columns reordered and a subset of rows: the output follows the input
    order = [5, 4, 0, 1, 3, 2]
    with open(src, "w", newline="") as fh:
        w = csv.writer(fh)
        for r in rows[:1] + rows[1::7]:
            w.writerow([r[i] for i in order])
    out = tmp_path / "fm.json"
    assert main(["identify", "--force-map", str(src), "--holdout", "0.397",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "L0 = 0.397 m" in text and "braid law" in text
    pred = tmp_path / "pred.csv"
    assert main(["predict", "--params", str(out), "--force-map", str(src), "--out",
                 str(pred)]) == 0
    with open(pred) as fh:
        got = list(csv.reader(fh))
    with open(src) as fh:
        given = list(csv.reader(fh))
    assert got[0] == given[0] and len(got) == len(given)
    fi = given[0].index("force_n")
    from pam_casadi.params import load_parameters
    prm = load_parameters(out)
    assert force_laws.law_name(prm) == "braid"
    r = given[3]
    h = given[0]
    expect = isometric.evaluate(prm, [float(r[h.index("contraction")])],
                                 [float(r[h.index("pressure_kpa")])],
                                 [float(r[h.index("rest_length_m")])])[0]
    assert float(got[3][fi]) == pytest.approx(expect, rel=1e-8)
    assert [g[:fi] for g in got[1:]] == [g[:fi] for g in given[1:]]

@pytest.mark.slow

def test_cli_writes_and_uses_the_braid_law_with_the_bladder(tmp_path, capsys):
    """``--force-law braid+bladder``: the file carries the braid law and the bladder's
    stiffness, and ``pam predict`` uses both (no other force)."""
    out, pred = tmp_path / "fm.json", tmp_path / "pred.csv"
    src = data_file("festo20_plateaus.csv")
    assert main(["identify", "--force-map", str(src), "--holdout", "none", "--force-law",
                 "braid+bladder", "--out", str(out)]) == 0
    assert "braid law + the bladder's passive elasticity" in capsys.readouterr().out
    from pam_casadi.params import load_parameters
    prm = load_parameters(out)
    assert force_laws.law_name(prm) == "braid" and prm["bladder_stiffness_n"] > 0
    assert main(["predict", "--params", str(out), "--force-map", str(src), "--out",
                 str(pred)]) == 0
    data = load_force_map(src)
    got = load_force_map(pred)["force_n"]
    without = isometric.evaluate(prm.replace(bladder_stiffness_n=0.0), data["contraction"],
                                 data["pressure_kpa"], data["rest_length_m"])
    want = isometric.evaluate(prm, data["contraction"], data["pressure_kpa"],
                              data["rest_length_m"])
    assert got == pytest.approx(want, rel=1e-6, abs=1e-6)
    assert np.sqrt(np.mean((got - data["force_n"]) ** 2)) < np.sqrt(
        np.mean((without - data["force_n"]) ** 2))


def test_bad_force_map_names_row_and_column(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("rest_length_m,contraction,pressure_kpa,force_n,phase\n"
                   "0.2,0.05,300,400,inflate\n0.2,0.05,300,400,deflate\n")
    with pytest.raises(DataError, match="row 2.*phase|phase.*row 2"):
        load_force_map(bad)
