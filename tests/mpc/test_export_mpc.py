"""C export of the valve controller: the generated QP is the Python RTI's, the
C step gives the Python RTI step's solution and valve codes, the C filter is the Python
EKF, the whole C step (filter, prediction through the valve delay, predictive hold,
rounding) gives mpc.Controller's codes sample by sample, the C closed loop on the exported
plant reproduces the Python closed loop of ``pam mpc``.

Built once per module at -O1 (-Wall -Werror), in the slow tier (with the -O2 build); the
default tier checks what is written without compiling it.
"""
import ctypes
import re
import shutil
import subprocess

import numpy as np
import pytest

from mpc import Controller, LoopSettings, OcpSettings, Reference, RtiOCP, run_closed_loop
from mpc.estimator import ExtendedKalmanFilter
from mpc.export_c import FILES, export_mpc_c, fill
from mpc.loop import SimulatedPlant
from mpc.ocp import HOLD
from pam_app.cli import main
from pam_casadi.errors import PamError
from pam_casadi.measurement import Sensors

CC = shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None or shutil.which("make") is None
                              or shutil.which("ld") is None,
                              reason="no gcc/make/ld on this machine: C controller not compiled")
TARGETS = (-10.0, -25.0, -5.0)
LINE = re.compile(r"target_deg=(\S+) steady_error_deg=(\S+) switches=(\d+)")


def build(folder, opt="-O1", target="all"):
    res = subprocess.run(["make", "-C", str(folder), "-j2", f"CC={CC}",
                          f"CFLAGS={opt} -Wall -Werror", target], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-3000:]


@pytest.fixture(scope="module")
def settings():
    return OcpSettings()


@pytest.fixture(scope="module")
def rti(params, settings):
    return RtiOCP(params, settings)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, params, settings):
    folder = tmp_path_factory.mktemp("mpc_c")
    export_mpc_c(folder, params, settings)
    if CC is not None and shutil.which("make") is not None:
        build(folder)
    return folder


def load(folder):
    so = ctypes.CDLL(str(folder / "libpam_mpc.so"))
    so.pam_mpc_mem_size.restype = ctypes.c_long
    so.pam_mpc_rti.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, _D, _D, _D]
    so.pam_mpc_control.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, _D]
    so.pam_mpc_control_d.argtypes = [ctypes.c_void_p, _D, _D, ctypes.c_double, _D]
    so.pam_mpc_step.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, _D]
    so.pam_mpc_qp_data.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, _D, _D]
    so.pam_mpc_qp_dense.argtypes = [ctypes.c_void_p] + [_D] * 7
    so.pam_mpc_set_disturbance.argtypes = [ctypes.c_void_p, _D]
    so.pam_mpc_ekf_update.argtypes = [ctypes.c_void_p, _D]
    so.pam_mpc_sent.argtypes = [ctypes.c_void_p, _D]
    so.pam_mpc_set_delay.argtypes = [ctypes.c_void_p, ctypes.c_double]
    so.pam_mpc_filter_state.argtypes = [ctypes.c_void_p, _D, _D]
    return so


@pytest.fixture(scope="module")
def lib(exported):
    if CC is None:
        pytest.skip("no gcc")
    return load(exported)


#: the controller's model with a valve delay (two valve segments in every filter sample)
DELAY_S = 0.013


@pytest.fixture(scope="module")
def delayed(params):
    return params.replace(valve_delay_s=DELAY_S)


@pytest.fixture(scope="module")
def lib_delay(tmp_path_factory, delayed, settings):
    """The controller exported with a valve delay of 13 ms."""
    if CC is None or shutil.which("make") is None:
        pytest.skip("no gcc/make")
    folder = tmp_path_factory.mktemp("mpc_c_delay")
    export_mpc_c(folder, delayed, settings)
    build(folder, target="libpam_mpc.so")
    return load(folder)


_D = ctypes.POINTER(ctypes.c_double)


def _p(a):
    return None if a is None else np.ascontiguousarray(a, float).ctypes.data_as(_D)


def random_disturbance(rng):
    """Load torque [N m] and the two valves' flow scales, as an EKF might estimate them."""
    return np.array([rng.uniform(-1.5, 1.5), rng.uniform(0.6, 1.5), rng.uniform(0.6, 1.5)])


def random_case(params, rng, n):
    """A state inside the working range, a reference, the previous weights and (half the
    time) a relaxed warm start."""
    pa, ps = params["p_atm_pa"], params["p_supply_pa"]
    x = np.array([np.radians(rng.uniform(-40, 40)), rng.uniform(-3, 3), rng.uniform(pa, ps),
                  rng.uniform(pa, ps)])
    ref = float(rng.uniform(-40, 40))
    if rng.random() < 0.25:   # near the target and slow: the deadband's cases
        x[0], x[1] = np.radians(ref + rng.uniform(-0.5, 0.5)), rng.uniform(-0.03, 0.03)
    w_prev = np.r_[np.eye(3)[rng.integers(3)], np.eye(3)[rng.integers(3)]]
    u_bar = None
    if rng.random() < 0.5:
        f = rng.dirichlet(np.ones(3), (2, n))
        u_bar = np.array([f[0, :, 0], f[0, :, 2], f[1, :, 0], f[1, :, 2]])
    return x, ref, w_prev, u_bar


@pytest.mark.slow
@needs_cc
def test_c_qp_is_the_condensed_qp(params, rti, lib, rng):
    """The hand-written condensing of pam_mpc.c (over the generated stage functions) gives
    RtiOCP.condensed_qp's QP, 200 random cases, to 1e-9 (relative to each array's
    largest entry)."""
    n, nv = rti.s.n, 4 * len(rti.blocks)
    nc = 2 * len(rti.blocks) + 3 * n
    mem = ctypes.create_string_buffer(lib.pam_mpc_mem_size())
    lib.pam_mpc_init(mem)
    out = {k: np.zeros(sz) for k, sz in (("h", nv * nv), ("g", nv), ("a", nc * nv),
                                         ("lba", nc), ("uba", nc), ("lbx", nv), ("ubx", nv))}
    worst = 0.0
    for i in range(200):
        x, ref, w_prev, u_bar = random_case(params, rng, n)
        lin = rti.condensed_qp(x, ref, w_prev, u_bar)
        ub = None if u_bar is None else u_bar.ravel(order="F")
        assert lib.pam_mpc_qp_data(mem, _p(x), ref, _p(w_prev), _p(ub)) == 0, i
        lib.pam_mpc_qp_dense(mem, *(_p(out[k]) for k in ("h", "g", "a", "lba", "uba", "lbx",
                                                        "ubx")))
        for key, a in out.items():
            b = np.asarray(lin["qp"][key], float).ravel(order="F")
            fin = np.isfinite(b)
            np.testing.assert_array_equal(np.isfinite(a), fin, err_msg=key)
            scale = max(1.0, float(np.max(np.abs(b[fin]), initial=0.0)))
            err = float(np.max(np.abs(a[fin] - b[fin]), initial=0.0)) / scale
            worst = max(worst, err)
            assert err <= 1e-9, (i, key, err)
    print(f"max scaled |QP_C - QP_Python| over 200 cases: {worst:.3g}")

@pytest.mark.slow

def test_delay_set_at_run_time_is_bounded(lib):
    mem = ctypes.create_string_buffer(lib.pam_mpc_mem_size())
    lib.pam_mpc_init(mem)
    assert lib.pam_mpc_set_delay(mem, 0.02) == 0
    assert lib.pam_mpc_set_delay(mem, 0.5) == 1 and lib.pam_mpc_set_delay(mem, -1e-3) == 1
    assert lib.pam_mpc_set_delay(mem, float("nan")) == 1

@pytest.mark.slow

def test_mem_under_64_kB(lib):
    """All the controller's memory (state, QP data, solver and generated-code work)."""
    assert lib.pam_mpc_mem_size() < 65536


@pytest.mark.slow
@needs_cc
def test_c_rti_matches_python_on_200_cases(params, rti, lib, rng):
    """One real-time iteration: the C relaxed solution equals the Python (qpOASES) one
    within 1e-6 (the inputs are in [0, 1], so this is the scaled error); half the cases
    with random disturbance estimates (load torque, flow scales)."""
    n = rti.s.n
    mem = ctypes.create_string_buffer(lib.pam_mpc_mem_size())
    lib.pam_mpc_init(mem)
    worst, u_new = 0.0, np.zeros(4 * n)
    for i in range(200):
        x, ref, w_prev, u_bar = random_case(params, rng, n)
        d = random_disturbance(rng) if i % 2 else None
        sol = rti.solve(x, ref, w_prev, None if u_bar is None else {"u": u_bar}, d)
        assert sol.success, sol.status
        ub = None if u_bar is None else u_bar.ravel(order="F")
        lib.pam_mpc_set_disturbance(mem, _p(d))
        rc = lib.pam_mpc_rti(mem, _p(x), ref, _p(w_prev), _p(ub), _p(u_new))
        assert rc == 0, f"case {i}: C QP failed ({rc})"
        worst = max(worst, float(np.max(np.abs(u_new - sol.raw["u"].ravel(order="F")))))
    print(f"max |u_C - u_Python| over 200 cases: {worst:.3g}")
    assert worst <= 1e-6, worst


@pytest.mark.slow
@needs_cc
def test_c_valve_codes_match_python_controller(params, settings, lib, rng):
    """The whole controller step (RTI, deadband, rounding) from a fresh start on 200
    random states and references: the same valve codes as mpc.Controller."""
    ctrl = Controller(params, settings, scheme="rti")
    mem = ctypes.create_string_buffer(lib.pam_mpc_mem_size())
    u, holds = np.zeros(2), 0
    for i in range(200):
        x, ref, _, _ = random_case(params, rng, settings.n)
        ctrl.reset()
        codes = ctrl.make_step(x, ref)
        lib.pam_mpc_init(mem)
        lib.pam_mpc_control(mem, _p(x), ref, _p(u))
        assert tuple(int(v) for v in u) == codes, f"case {i}: x={x}, ref={ref}"
        holds += ctrl.deadband_holds
    assert holds > 10   # the deadband was exercised


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("which", ["lib", "lib_delay", "set_delay"])
def test_c_controller_with_disturbances_matches_python(request, params, delayed, settings,
                                                        which, rng):
    """The controller step with disturbance estimates (the predictive hold, cancellation of
    opposed weights, the prediction through a valve delay: exported, or set at run time
    by pam_mpc_set_delay) from a fresh start on 200 random states, disturbances and
    references: mpc.Controller's valve codes."""
    lib = request.getfixturevalue("lib_delay" if which == "lib_delay" else "lib")
    model = params if which == "lib" else delayed
    ctrl = Controller(model, settings, scheme="rti")
    mem = ctypes.create_string_buffer(lib.pam_mpc_mem_size())
    u, holds, moves = np.zeros(2), 0, 0
    for i in range(200):
        x, ref, _, _ = random_case(model, rng, settings.n)
        d = random_disturbance(rng)
        if i % 3 == 0:   # at rest with both valves held, near the target: the hold's cases
            for _ in range(100):
                x = np.array(ctrl.ocp.problem.step_d(x, HOLD, d)).ravel()
            ref = float(np.degrees(x[0]) + rng.uniform(-0.4, 0.4))
        ctrl.reset()
        codes = ctrl.make_step(x, ref, disturbance=d)
        lib.pam_mpc_init(mem)
        if which == "set_delay":
            assert lib.pam_mpc_set_delay(mem, DELAY_S) == 0
        lib.pam_mpc_control_d(mem, _p(x), _p(d), ref, _p(u))
        assert tuple(int(v) for v in u) == codes, f"case {i}: x={x}, d={d}, ref={ref}"
        holds += ctrl.deadband_holds
        moves += codes != (0, 0)
    assert holds > 10 and moves > 100   # both the predictive hold and the QP were exercised


def _filter_state(lib, mem):
    z, p = np.zeros(7), np.zeros(49)
    lib.pam_mpc_filter_state(mem, _p(z), _p(p))
    return z, p.reshape(7, 7, order="F")


@pytest.mark.slow
@needs_cc
def test_c_filter_matches_python_ekf(delayed, lib_delay, rng):
    """The C filter (pam_mpc_ekf.c) against mpc.ExtendedKalmanFilter over 300 samples of
    random valve codes on a plant with a load, other valves and the model's 13 ms delay
    (two valve segments in each sample): state and covariance agree to 1e-9 (relative to
    each state's scale, ZSCALE)."""
    from mpc.estimator import Z_SCALE
    plant = SimulatedPlant(delayed.replace(load_torque_nm=0.4, C_m3_per_s_pa=0.8 * delayed[
        "C_m3_per_s_pa"]), 0.02, Sensors(seed=3))
    ekf = ExtendedKalmanFilter(delayed)
    mem = ctypes.create_string_buffer(lib_delay.pam_mpc_mem_size())
    lib_delay.pam_mpc_init(mem)
    y, u, worst_z, worst_p = plant.reset(), None, 0.0, 0.0
    for k in range(300):
        ekf.make_step(y, u)
        lib_delay.pam_mpc_ekf_update(mem, _p([y["theta_deg"], y["p1_kpa"], y["p2_kpa"]]))
        z, pc = _filter_state(lib_delay, mem)
        worst_z = max(worst_z, float(np.max(np.abs(z - ekf.z) / Z_SCALE)))
        worst_p = max(worst_p, float(np.max(np.abs(pc - ekf.P)) / np.max(np.abs(ekf.P))))
        u = tuple(int(c) for c in rng.integers(-1, 2, 2)) if k % 5 == 0 else u
        lib_delay.pam_mpc_sent(mem, _p(u))
        y = plant.step(u, 0.02)
    print(f"max |z_C - z_Python| / ZSCALE {worst_z:.3g}, max rel |P_C - P_Python| {worst_p:.3g}")
    assert worst_z <= 1e-9 and worst_p <= 1e-9
    assert abs(ekf.disturbance["load_torque_nm"]) > 0.1   # the filter had work to do


@pytest.mark.slow
@needs_cc
def test_c_step_matches_python_sample_by_sample(delayed, settings, lib_delay):
    """The whole C step (pam_mpc_step: filter, prediction through the 13 ms valve delay,
    predictive hold, QP, rounding) and the Python ExtendedKalmanFilter + Controller fed
    the same noisy readings of a plant unlike the model (load, weaker valves): the same
    valve codes at every one of 200 samples (-10 then -20 deg)."""
    plant = SimulatedPlant(delayed.replace(load_torque_nm=0.4, C_m3_per_s_pa=0.8 * delayed[
        "C_m3_per_s_pa"]), settings.dt, Sensors(seed=4))
    ekf, ctrl = ExtendedKalmanFilter(delayed), Controller(delayed, settings, scheme="rti")
    mem = ctypes.create_string_buffer(lib_delay.pam_mpc_mem_size())
    lib_delay.pam_mpc_init(mem)
    y, u, uc, kinds = plant.reset(), None, np.zeros(2), set()
    for k in range(200):
        ref = -10.0 if k < 100 else -20.0
        x_hat = ekf.make_step(y, u)
        u = ctrl.make_step(x_hat, ref, k * settings.dt, ekf.disturbance)
        status = lib_delay.pam_mpc_step(mem, _p([y["theta_deg"], y["p1_kpa"], y["p2_kpa"]]),
                                        ref, _p(uc))
        assert tuple(int(c) for c in uc) == u, f"sample {k}: C {uc}, Python {u}"
        kinds.add(status)
        y = plant.step(u, settings.dt)
    assert {0, 1} <= kinds   # solved and held


def run_example(folder, *args):
    out = subprocess.run([str(folder / "example_mpc"), *args], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    steps = [LINE.fullmatch(s) for s in out[:3]]
    assert all(steps), out
    sw = dict(re.findall(r"(\w+)=(\S+)", out[3]))
    last = dict(re.findall(r"(\w+)=(\S+)", out[-1]))
    assert set(last) == {"median_step_us", "max_step_us", "ram_bytes"}, out[-1]
    return ([float(m.group(2)) for m in steps],
            (int(sw["switches_valve1"]), int(sw["switches_valve2"])), last, out)


NOISE_FREE = {"noise_deg": 0.0, "noise_kpa": 0.0}


def python_loop(params, plant, settings, **loop):
    """run_closed_loop on the example's reference (scheme rti, LoopSettings(**loop))."""
    return run_closed_loop(params, plant, Reference.steps_of(list(TARGETS), 2.0), settings,
                           LoopSettings(**loop), scheme="rti")


def _compare(c_err, c_sw, result):
    print(f"C {c_err} {c_sw}; Python {[st['steady_error_deg'] for st in result.steps]} "
          f"{result.switches}")
    py_err = [s["steady_error_deg"] for s in result.steps]
    py_sw = (result.switches["valve1"], result.switches["valve2"])
    for a, b in zip(c_err, py_err):
        assert abs(a - b) <= 0.05, (c_err, py_err)
    for a, b in zip(c_sw, py_sw):
        assert abs(a - b) <= max(1, 0.05 * b), (c_sw, py_sw)


@pytest.mark.slow
@needs_cc
def test_c_closed_loop_reproduces_python_noise_free(params, settings, exported):
    """Noise-free on both sides: the C loop (exported RK4 plant) and run_closed_loop (the
    CVODES plant, scheme rti, the default EKF of `pam mpc`): steady errors within
    0.05 deg, switches within 5 %."""
    c_err, c_sw, last, _ = run_example(exported, "--noise-deg", "0", "--noise-kpa", "0")
    _compare(c_err, c_sw, python_loop(params, params, settings, **NOISE_FREE))
    assert int(last["ram_bytes"]) > 0 and float(last["max_step_us"]) > 0


class _XorShift:
    """The example's PRNG (xorshift64*, Box-Muller), bit for bit."""

    MASK = (1 << 64) - 1

    def __init__(self, seed=0):
        self.state = (0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D * seed) & self.MASK

    def uniform(self):
        s = self.state
        s ^= s >> 12
        s = (s ^ (s << 25)) & self.MASK
        s ^= s >> 27
        self.state = s
        return (((s * 2685821657736338717) & self.MASK) >> 11) * (1.0 / 9007199254740992.0) \
            + 0.5 / 9007199254740992.0

    def normal(self):
        a, b = self.uniform(), self.uniform()
        return np.sqrt(-2.0 * np.log(a)) * np.cos(2.0 * np.pi * b)


class _SameNoisePlant(SimulatedPlant):
    """The loop's plant with the example's noise sequence (0.05 deg, 1 kPa)."""

    def __init__(self, params, dt):
        super().__init__(params, dt, None)
        self.rng = _XorShift()

    def _noisy(self, y):
        y = dict(y)
        for key, sd in (("theta_deg", 0.05), ("p1_kpa", 1.0), ("p2_kpa", 1.0)):
            y[key] += sd * self.rng.normal()
        return y

    def reset(self, x0=None):
        return self._noisy(super().reset(x0))

    def step(self, u, dt):
        return self._noisy(super().step(u, dt))


def test_prng_replica_is_in_range():
    r = _XorShift()
    v = [r.uniform() for _ in range(1000)]
    assert 0 < min(v) and max(v) < 1 and abs(np.mean(v) - 0.5) < 0.05


@needs_cc
@pytest.mark.slow
def test_c_closed_loop_reproduces_python_with_the_same_noise(params, settings, exported):
    """The reference run of `pam mpc` (0.05 deg, 1 kPa noise, EKF), the same noise sequence
    on both sides (the example's PRNG replayed in Python)."""
    c_err, c_sw, _, _ = run_example(exported)
    _compare(c_err, c_sw, python_loop(params, _SameNoisePlant(params, settings.dt), settings))


@needs_cc
@pytest.mark.slow
def test_c_closed_loop_on_a_plant_unlike_its_model(params, settings, exported):
    """Offset-free in C: a plant with a 0.5 N m load, 25 % weaker valves and a 10 ms valve
    delay the model does not have (example_mpc --plant): the C loop's steady errors stay
    within 0.5 deg and reproduce the Python loop on the same plant
    (noise-free) within 0.05 deg and 5 % of the switches."""
    c = params["C_m3_per_s_pa"]
    plant = params.replace(load_torque_nm=0.5, C_m3_per_s_pa=0.75 * c, valve_delay_s=0.01)
    c_err, c_sw, _, _ = run_example(exported, "--noise-deg", "0", "--noise-kpa", "0",
                                    "--plant", "load_torque_nm=0.5",
                                    "--plant", f"C_m3_per_s_pa={0.75 * c!r}",
                                    "--plant", "valve_delay_s=0.01")
    assert max(c_err) <= 0.5, c_err
    _compare(c_err, c_sw, python_loop(params, plant, settings, **NOISE_FREE))


@needs_cc
@pytest.mark.slow
def test_speed_only_export_reproduces_python(params, settings, tmp_path):
    """`--estimator none`: the C loop and run_closed_loop with the speed-only estimate,
    noise-free."""
    export_mpc_c(tmp_path, params, settings, estimator="none")
    build(tmp_path)
    assert "#define PAM_MPC_EKF 0" in (tmp_path / "pam_mpc.h").read_text()
    c_err, c_sw, _, _ = run_example(tmp_path, "--noise-deg", "0", "--noise-kpa", "0")
    _compare(c_err, c_sw, python_loop(params, params, settings, estimator="none", **NOISE_FREE))


@needs_cc
@pytest.mark.slow
def test_optimised_build_is_clean(exported, tmp_path):
    folder = tmp_path / "o2"
    shutil.copytree(exported, folder)
    subprocess.run(["make", "-C", str(folder), "clean"], check=True, capture_output=True)
    build(folder, "-O2 -pedantic")


def test_cli_writes_the_controller_folder(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["export-c", "--mpc", "--out", str(out), "--horizon", "0.3"]) == 0
    text = capsys.readouterr().out
    assert "example_mpc" in text
    header = (out / "pam_mpc.h").read_text()
    assert "#define PAM_MPC_N 15" in header and "pam_mpc_step" in header
    assert "malloc" not in (out / "pam_mpc.c").read_text()
    assert "malloc" not in (out / "pam_mpc_gen.c").read_text()


def test_cli_refuses_dynamics_options_with_mpc(tmp_path, capsys):
    assert main(["export-c", "--mpc", "--baked", "--out", str(tmp_path / "c")]) != 0
    assert "--baked" in capsys.readouterr().err


def test_delay_and_filter_are_in_the_header(delayed, tmp_path):
    export_mpc_c(tmp_path / "c", delayed)
    header = (tmp_path / "c" / "pam_mpc.h").read_text()
    assert f"#define PAM_MPC_DELAY_S {DELAY_S!r}" in header
    assert "#define PAM_MPC_EKF 1" in header and "PAM_MPC_EKF_ZSCALE" in header


def test_templates_are_filled(params, tmp_path):
    """Every file of both variants is written from the package's templates, no ``${...}``
    field left unfilled."""
    for estimator in ("ekf", "none"):
        files = export_mpc_c(tmp_path / estimator, params, estimator=estimator)
        assert sorted(f.name for f in files) == sorted(FILES)
        for f in files:
            assert "${" not in f.read_text(), f.name
    with pytest.raises(KeyError):
        fill("pam_mpc_data.h.in")


def test_refuses_an_unknown_estimator(params, tmp_path):
    with pytest.raises(PamError, match="estimator"):
        export_mpc_c(tmp_path / "c", params, estimator="mhe")
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
@needs_cc
def test_example_refuses_an_unknown_plant_parameter(exported):
    res = subprocess.run([str(exported / "example_mpc"), "--plant", "no_such=1"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "no_such" in res.stderr


def test_cli_estimator_choice(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["export-c", "--mpc", "--estimator", "none", "--out", str(out)]) == 0
    assert "#define PAM_MPC_EKF 0" in (out / "pam_mpc.h").read_text()
    assert main(["export-c", "--estimator", "none", "--out", str(tmp_path / "d")]) == 2
    assert "--estimator" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


@pytest.mark.slow
@needs_cc
def test_bad_reading_holds_and_the_filter_predicts(params, lib):
    """A reading that is not finite: both valves hold (PAM_MPC_BAD_INPUT), the filter
    keeps its prediction (finite, moved on by one sample) and the next good reading is used
    as usual."""
    mem = ctypes.create_string_buffer(lib.pam_mpc_mem_size())
    lib.pam_mpc_init(mem)
    u, y = np.zeros(2), np.array([0.0, 447.0, 447.0])
    for _ in range(5):
        assert lib.pam_mpc_step(mem, _p(y), -10.0, _p(u)) in (0, 1, 2)
    z_before, _ = _filter_state(lib, mem)
    assert lib.pam_mpc_step(mem, _p([np.nan, 447.0, 447.0]), -10.0, _p(u)) == 4
    assert tuple(u) == (0.0, 0.0)
    z_after, p_after = _filter_state(lib, mem)
    assert np.all(np.isfinite(z_after)) and np.all(np.isfinite(p_after))
    assert not np.array_equal(z_after, z_before)   # the prior of the held sample
    assert lib.pam_mpc_step(mem, _p(y), -10.0, _p(u)) in (0, 1, 2)
    assert np.all(np.isfinite(_filter_state(lib, mem)[0]))
