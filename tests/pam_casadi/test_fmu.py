"""FMU export checked by an independent client (FMPy): validation, ME with FMPy's CVODE and
CS against ``Simulator("cvodes")``, parameters through ``start_values``, rejected inputs."""
import ctypes
import logging
import shutil
import subprocess
import zipfile

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from pam_casadi import PamError, Simulator  # noqa: E402
from pam_casadi.experiments import exhaust_pulse, random_sequences  # noqa: E402
from pam_casadi.export import max_relative_error  # noqa: E402
from pam_casadi.fmu import MODEL_IDENTIFIER, export_fmu, input_table  # noqa: E402
from pam_casadi.params import NAMES, SPEC_BY_NAME  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler: the FMU binary cannot be built")

DT_OUT = 1e-3
SIGNALS = ["theta_deg", "p1_kpa", "p2_kpa", "force1_n", "force2_n"]
#: (theta [deg], pressures [kPa]) tolerances against the simulator, per FMI type
TOLERANCES = {"ModelExchange": (0.01, 0.1), "CoSimulation": (0.05, 0.5)}
ME_RTOL = 1e-8  # FMPy's CVODE: atol = rtol * nominal (1 rad, 1 rad/s, 1e5 Pa)


@pytest.fixture(scope="module")
def fmu(tmp_path_factory, params):
    """One FMU (ME + CS) of the calibrated set, for the whole module."""
    return export_fmu(tmp_path_factory.mktemp("fmu") / "actuator.fmu", params)


valve_input = input_table


def run_fmu(path, fmi_type, schedule, t_end, **kw):
    """Simulate with FMPy; results at the output grid (after the event at a switch)."""
    opts = {"relative_tolerance": ME_RTOL} if fmi_type == "ModelExchange" else {}
    res = simulate_fmu(str(path), fmi_type=fmi_type, stop_time=t_end, output_interval=DT_OUT,
                       input=valve_input(schedule, t_end), output=SIGNALS, **opts, **kw)
    grid = np.arange(int(round(t_end / DT_OUT)) + 1) * DT_OUT
    i = np.searchsorted(res["time"], grid + 1e-9, side="right") - 1
    np.testing.assert_allclose(res["time"][i], grid, atol=1e-9)
    return grid, {name: res[name][i] for name in SIGNALS}


def assert_close(fmu_y, ref, fmi_type):
    tol_deg, tol_kpa = TOLERANCES[fmi_type]
    err = {name: float(np.max(np.abs(fmu_y[name] - ref.y[name]))) for name in SIGNALS}
    assert err["theta_deg"] < tol_deg, err
    assert err["p1_kpa"] < tol_kpa and err["p2_kpa"] < tol_kpa, err


def test_fmpy_validation_passes(fmu):
    assert validate_fmu(str(fmu)) == []
    names = set(zipfile.ZipFile(fmu).namelist())
    assert {"modelDescription.xml", "documentation/index.html", "sources/pam_fmu.c",
            "sources/pam_fmu_model.c", "sources/fmi2Functions.h",
            f"binaries/linux64/{MODEL_IDENTIFIER}.so"} <= names


def test_interface(fmu, params):
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "2.0" and md.modelExchange and md.coSimulation
    assert md.description and md.unitDefinitions
    var = {v.name: v for v in md.modelVariables}
    for name in ("valve1", "valve2"):
        v = var[name]
        assert (v.type, v.causality, v.variability, v.min, v.max) == \
            ("Integer", "input", "discrete", "-1", "1")
    units = {"theta_deg": "deg", "p1_kpa": "kPa", "p2_kpa": "kPa", "force1_n": "N",
             "force2_n": "N"}
    for name, unit in units.items():
        assert (var[name].causality, var[name].type, var[name].unit) == ("output", "Real", unit)
    states = [d.variable.derivative.name for d in md.derivatives]
    assert states == ["theta_rad", "omega_rad_s", "p1_pa", "p2_pa"]
    assert [var[s].unit for s in states] == ["rad", "rad/s", "Pa", "Pa"]
    for name in NAMES:
        v = var[name]
        assert (v.causality, v.variability) == ("parameter", "tunable"), name
        assert float(v.start) == params[name], name
        assert SPEC_BY_NAME[name].description in v.description
        assert v.unit or SPEC_BY_NAME[name].unit == "-", name
    assert [float(var[n].start) for n in ("theta0_deg", "p1_0_kpa", "p2_0_kpa")] == \
        [0.0, 548.0, 548.0]
    assert float(var["cs_step_s"].start) == 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["me", "cs"])
def test_one_kind_only_validates(params, tmp_path, kind, caplog, capsys):
    with caplog.at_level(logging.INFO, logger="pam_casadi.fmu"):
        path = export_fmu(tmp_path / f"{kind}.fmu", params, kind=kind)
    assert capsys.readouterr().out == ""  # the stages are log records, nothing is printed
    assert any(r.getMessage().startswith(f"wrote {path} (FMI 2.0, {kind},")
               for r in caplog.records)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert (md.modelExchange is not None, md.coSimulation is not None) == \
        (kind == "me", kind == "cs")


def test_wrapper_compiles_without_warnings(fmu, tmp_path):
    cc = shutil.which("gcc") or shutil.which("cc")
    zipfile.ZipFile(fmu).extractall(tmp_path)
    res = subprocess.run([cc, "-fsyntax-only", "-Wall", "-Wextra", "-Werror", "-I",
                          str(tmp_path / "sources"), str(tmp_path / "sources" / "pam_fmu.c")],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-3000:]


def test_me_derivatives_are_the_model_functions(fmu, params, model, rng, tmp_path):
    """fmi2GetDerivatives and the outputs equal ``build_model().ode`` / ``.outputs`` at
    random states and valve codes (the same generated functions, to rounding)."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Model
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    m = FMU2Model(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path / "x")),
                  modelIdentifier=md.modelExchange.modelIdentifier)
    m.instantiate()
    m.setupExperiment(startTime=0.0)
    m.enterInitializationMode()
    m.exitInitializationMode()
    m.enterContinuousTimeMode()
    pa, ps, pv = params["p_atm_pa"], params["p_supply_pa"], params.vector()
    try:
        for _ in range(20):
            x = np.r_[np.radians(rng.uniform(-40, 40)), rng.uniform(-3, 3),
                      rng.uniform(pa, ps, 2)]
            u = rng.integers(-1, 2, 2)
            m.setInteger([vr["valve1"], vr["valve2"]], [int(c) for c in u])
            xc, dx = (ctypes.c_double * 4)(*x), (ctypes.c_double * 4)()
            m.setContinuousStates(xc, 4)
            m.getDerivatives(dx, 4)
            y = m.getReal([vr[n] for n in SIGNALS])
            assert max_relative_error(list(dx), np.array(model.ode(x, u, pv)).ravel()) < 1e-12
            assert max_relative_error(y, np.array(model.outputs(x, pv)).ravel()[:5]) < 1e-12
    finally:
        m.terminate()
        m.freeInstance()


@pytest.mark.parametrize("fmi_type", ["ModelExchange", "CoSimulation"])
def test_paper_exhaust_matches_pam_simulate(fmu, params, fmi_type):
    schedule, t_end = exhaust_pulse(0.5)
    ref = Simulator("cvodes", dt_out=DT_OUT).simulate(schedule, t_end, params=params)
    _, y = run_fmu(fmu, fmi_type, schedule, t_end)
    assert_close(y, ref, fmi_type)
    assert y["theta_deg"][-1] < -5  # it moved: the comparison is not of two constants


@pytest.mark.parametrize("fmi_type", ["ModelExchange", "CoSimulation"])
def test_random_sequence_matches_pam_simulate(fmu, params, fmi_type):
    (schedule, t_end), = random_sequences(1, seed=14).values()
    assert len(schedule.t_s) >= 3
    ref = Simulator("cvodes", dt_out=DT_OUT).simulate(schedule, t_end, params=params)
    _, y = run_fmu(fmu, fmi_type, schedule, t_end)
    assert_close(y, ref, fmi_type)


@pytest.mark.parametrize("fmi_type", ["ModelExchange", "CoSimulation"])
def test_start_values_change_the_result_as_params_do(fmu, params, fmi_type):
    schedule, t_end = exhaust_pulse(0.5, duration=1.5)
    c2 = 2 * params["C_m3_per_s_pa"]
    ref = Simulator("cvodes", dt_out=DT_OUT).simulate(
        schedule, t_end, params=params.replace(C_m3_per_s_pa=c2))
    nominal = Simulator("cvodes", dt_out=DT_OUT).simulate(schedule, t_end, params=params)
    _, y = run_fmu(fmu, fmi_type, schedule, t_end, start_values={"C_m3_per_s_pa": c2})
    assert_close(y, ref, fmi_type)
    assert np.max(np.abs(ref.y["p2_kpa"] - nominal.y["p2_kpa"])) > 10  # a real change


def test_cs_is_the_rk4_of_pam_simulate(fmu, params):
    """Whole communication steps of 1 ms = ten RK4 steps of 0.1 ms: the same numbers as
    ``Simulator("rk4")`` (switches on the grid), to rounding."""
    schedule, t_end = exhaust_pulse(0.5, duration=1.0)
    ref = Simulator("rk4", dt_out=DT_OUT, rk4_dt=1e-4).simulate(schedule, t_end, params=params)
    _, y = run_fmu(fmu, "CoSimulation", schedule, t_end)
    for name in SIGNALS:
        np.testing.assert_allclose(y[name], ref.y[name], rtol=1e-9, atol=1e-9, err_msg=name)


def test_cs_shortens_the_last_rk4_step(fmu, params):
    """cs_step_s = 0.3 ms does not divide 1 ms: three steps and one of 0.1 ms."""
    schedule, t_end = exhaust_pulse(0.5, duration=1.0)
    ref = Simulator("cvodes", dt_out=DT_OUT).simulate(schedule, t_end, params=params)
    _, y = run_fmu(fmu, "CoSimulation", schedule, t_end, start_values={"cs_step_s": 3e-4})
    assert_close(y, ref, "CoSimulation")


@pytest.fixture
def slave(fmu, tmp_path):
    """An initialised Co-Simulation instance, its value references and its log messages
    (our own logger callback, kept alive here; FMPy's ``simulate_fmu(logger=...)`` leaves a
    dangling callback behind in its logging proxy)."""
    from ctypes import util

    from fmpy import extract
    from fmpy.fmi2 import (
        FMU2Slave,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    md = read_model_description(str(fmu))
    messages = []
    libc = ctypes.CDLL(util.find_library("c"))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, cat, msg: messages.append(msg.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path / "x")),
                  modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate(callbacks=callbacks)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    yield s, {v.name: v.valueReference for v in md.modelVariables}, messages
    s.terminate()
    s.freeInstance()


def test_out_of_range_valve_is_rejected(fmu, slave):
    """valve2 = 2: fmi2SetInteger returns fmi2Error (FMPy raises), logs why, sets nothing."""
    schedule, t_end = exhaust_pulse(0.5, duration=0.1)
    bad = valve_input(schedule, t_end)
    bad["valve2"][0] = 2
    for fmi_type in ("ModelExchange", "CoSimulation"):
        with pytest.raises(Exception, match="fmi2SetInteger"):
            simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=t_end, output_interval=DT_OUT,
                         input=bad)
    s, vr, messages = slave
    with pytest.raises(Exception, match="fmi2SetInteger"):
        s.setInteger([vr["valve1"], vr["valve2"]], [1, 2])
    assert any("valve2 = 2 rejected" in m for m in messages), messages
    assert s.getInteger([vr["valve1"], vr["valve2"]]) == [0, 0]  # nothing set or clamped
    s.setInteger([vr["valve2"]], [-1])
    assert s.getInteger([vr["valve2"]]) == [-1]


def test_fixed_parameter_and_valve_delay_are_guarded(slave, params, tmp_path):
    s, vr, messages = slave
    with pytest.raises(FMICallException):
        s.setReal([vr["p1_0_kpa"]], [300.0])  # fixed: only before initialization
    with pytest.raises(FMICallException):
        s.setReal([vr["valve_delay_s"]], [0.01])
    assert any("fixed parameter" in m for m in messages)
    s.setReal([vr["C_m3_per_s_pa"]], [2e-9])  # tunable
    assert s.getReal([vr["C_m3_per_s_pa"]]) == [2e-9]
    with pytest.raises(PamError, match="valve_delay_s"):
        export_fmu(tmp_path / "d.fmu", params.replace(valve_delay_s=0.01))


def test_refuses_to_overwrite_and_fails_cleanly(fmu, params, tmp_path, monkeypatch):
    before = fmu.read_bytes()
    with pytest.raises(PamError, match="exists"):
        export_fmu(fmu, params)
    assert fmu.read_bytes() == before
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(PamError, match="compiler"):
        export_fmu(tmp_path / "a.fmu", params)
    assert list(tmp_path.iterdir()) == []
    for kwargs, match in (({"fmi": "3"}, "FMI"), ({"kind": "sim"}, "kind"),
                          ({"cs_step_s": 0.0}, "cs-step")):
        with pytest.raises(PamError, match=match):
            export_fmu(tmp_path / "a.fmu", params, **kwargs)
