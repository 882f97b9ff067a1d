"""C export: compiles with -Wall -Werror, matches the Python model, example matches pam simulate."""
import os
import re
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from pam_app.cli import main
from pam_casadi import Simulator, ValveSchedule, initial_state
from pam_casadi.export import export_c, max_relative_error, model_functions

CC = shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None or shutil.which("make") is None,
                              reason="no gcc/make on this machine: C export not compiled")


def build(folder, target="all", opt="-O0"):
    """``make`` with warnings as errors; the fast tier compiles at -O0 (a third of the
    time), the slow tier at the Makefile's -O2 too (:func:`test_optimised_build_is_clean`)."""
    res = subprocess.run(["make", "-C", str(folder), f"CC={CC}", f"CFLAGS={opt} -Wall -Werror",
                          target], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-3000:]


@pytest.fixture(scope="module")
def exported(tmp_path_factory, params):
    folder = tmp_path_factory.mktemp("cexport")
    export_c(folder, params)
    build(folder)
    return folder


def random_inputs(params, rng, n):
    pa, ps = params["p_atm_pa"], params["p_supply_pa"]
    x = np.column_stack([np.radians(rng.uniform(-45, 45, n)), rng.uniform(-5, 5, n),
                         rng.uniform(pa, ps, n), rng.uniform(pa, ps, n)]).T
    u = rng.integers(-1, 2, (2, n)).astype(float)
    w = np.vstack([rng.dirichlet(np.ones(3), n).T, rng.dirichlet(np.ones(3), n).T])
    dt = rng.uniform(1e-5, 2e-3, n)
    return x, u, w, dt


@needs_cc
def test_library_matches_python(exported, params, rng):
    lib = str(exported / "libpam_model.so")
    x, u, w, dt = random_inputs(params, rng, 1000)
    pv = params.vector()
    for f in model_functions(params):
        c = ca.external(f.name(), lib)
        second = w if "relaxed" in f.name() else u
        args = [x, second, pv] + ([dt] if "step" in f.name() else [])
        worst = 0.0
        fm, cm = f.map(1000), c.map(1000)
        a, b = np.array(cm(*args)), np.array(fm(*args))
        worst = max_relative_error(a, b)
        assert worst <= 1e-12, f"{f.name()}: max relative error {worst:.3g}"


@pytest.mark.slow
@needs_cc
def test_example_matches_pam_simulate(exported, params, tmp_path, capsys):
    out = subprocess.run([str(exported / "example_main")], capture_output=True, text=True,
                         check=True).stdout.strip()
    m = re.fullmatch(r"theta_deg=(\S+) p1_kpa=(\S+) p2_kpa=(\S+)", out)
    assert m, out
    c_theta, c_p1, c_p2 = map(float, m.groups())
    csv = tmp_path / "sim.csv"
    assert main(["simulate", "--method", "rk4", "--t-open", "0.5", "--duration", "3",
                 "--csv", str(csv)]) == 0
    capsys.readouterr()
    last = dict(zip(csv.read_text().splitlines()[0].split(","),
                    csv.read_text().splitlines()[-1].split(",")))
    # the CSV keeps 10 significant digits
    assert c_theta == pytest.approx(float(last["theta_deg"]), abs=1e-7)
    assert c_p1 == pytest.approx(float(last["p1_kpa"]), abs=1e-6)
    assert c_p2 == pytest.approx(float(last["p2_kpa"]), abs=1e-6)
    tr = Simulator("rk4", dt_out=1e-3).simulate(ValveSchedule.pulse(0.5), 3.0,
                                                 initial_state(params), params)
    assert c_theta == pytest.approx(tr.y["theta_deg"][-1], abs=1e-8)


@needs_cc
@pytest.mark.slow
def test_optimised_build_is_clean(exported, tmp_path, params, rng):
    """At -O2 gcc also warns about what only its optimiser sees; the result must not move."""
    export_c(tmp_path, params)
    build(tmp_path, "libpam_model.so", opt="-O2")
    x, u, _, dt = random_inputs(params, rng, 200)
    a = np.array(ca.external("pam_step", str(tmp_path / "libpam_model.so")).map(200)(
        x, u, params.vector(), dt))
    b = np.array(ca.external("pam_step", str(exported / "libpam_model.so")).map(200)(
        x, u, params.vector(), dt))
    assert max_relative_error(a, b) <= 1e-12


@needs_cc
@pytest.mark.slow
def test_baked_export(tmp_path, params, rng):
    export_c(tmp_path, params, baked=True, substeps=2)
    build(tmp_path, "libpam_model.so")
    header = (tmp_path / "pam_model.h").read_text()
    assert "#define PAM_BAKED 1" in header and "2 classical RK4 sub-step" in header
    x, u, _, dt = random_inputs(params, rng, 200)
    step = ca.external("pam_step", str(tmp_path / "libpam_model.so"))
    ref = [f for f in model_functions(params, substeps=2) if f.name() == "pam_step"][0]
    a = np.array(step.map(200)(x, u, dt))
    b = np.array(ref.map(200)(x, u, params.vector(), dt))
    assert max_relative_error(a, b) <= 1e-12


def test_header_documents_every_input(tmp_path, params):
    export_c(tmp_path, params)
    h = (tmp_path / "pam_model.h").read_text()
    for frag in ("theta [rad]", "p1 [Pa, absolute]", "-1 exhaust, 0 hold, +1 fill",
                 "p[ 4] r_m", "PAM_PARAMS_INIT", "fill1, hold1, exhaust1"):
        assert frag in h
    mk = (tmp_path / "Makefile").read_text()
    assert "CC ?=" in mk and "$(CFLAGS)" in mk


def test_cli_refuses_non_empty_folder_and_bad_params(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    rc = main(["export-c", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "not empty" in err and (tmp_path / "keep.txt").read_text() == "mine"
    bad = tmp_path / "p.json"
    bad.write_text("[1, 2")
    rc = main(["export-c", "--out", str(tmp_path / "new"), "--params", str(bad)])
    assert rc == 2 and "p.json" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "new")
