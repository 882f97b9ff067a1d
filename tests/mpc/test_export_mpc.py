"""C export of the valve controller (issue 15): the generated QP is the Python RTI's, the
C step gives the Python RTI step's solution and valve codes, the C closed loop on the
exported plant reproduces the Python closed loop.

Built once per module at -O1 (-Wall -Werror); the -O2 build is the slow tier's.
"""
import ctypes
import re
import shutil
import subprocess

import numpy as np
import pytest

from mpc import Controller, LoopSettings, OcpSettings, Reference, RtiOCP, run_closed_loop
from mpc.export_c import export_mpc_c
from mpc.loop import SimulatedPlant
from pam_app.cli import main
from pam_casadi.errors import PamError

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


@pytest.fixture(scope="module")
def lib(exported):
    if CC is None:
        pytest.skip("no gcc")
    so = ctypes.CDLL(str(exported / "libpam_mpc.so"))
    so.pam_mpc_mem_size.restype = ctypes.c_long
    so.pam_mpc_rti.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, _D, _D, _D]
    so.pam_mpc_control.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, _D]
    so.pam_mpc_qp_data.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, _D, _D]
    so.pam_mpc_qp_dense.argtypes = [ctypes.c_void_p] + [_D] * 7
    return so


_D = ctypes.POINTER(ctypes.c_double)


def _p(a):
    return None if a is None else np.ascontiguousarray(a, float).ctypes.data_as(_D)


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


def test_mem_under_64_kB(lib):
    """All the controller's memory (state, QP data, solver and generated-code work)."""
    assert lib.pam_mpc_mem_size() < 65536


@needs_cc
def test_c_rti_matches_python_on_200_cases(params, rti, lib, rng):
    """One real-time iteration: the C relaxed solution equals the Python (qpOASES) one
    within 1e-6 (the inputs are in [0, 1], so this is the scaled error)."""
    n = rti.s.n
    mem = ctypes.create_string_buffer(lib.pam_mpc_mem_size())
    lib.pam_mpc_init(mem)
    worst, u_new = 0.0, np.zeros(4 * n)
    for i in range(200):
        x, ref, w_prev, u_bar = random_case(params, rng, n)
        sol = rti.solve(x, ref, w_prev, None if u_bar is None else {"u": u_bar})
        assert sol.success, sol.status
        ub = None if u_bar is None else u_bar.ravel(order="F")
        rc = lib.pam_mpc_rti(mem, _p(x), ref, _p(w_prev), _p(ub), _p(u_new))
        assert rc == 0, f"case {i}: C QP failed ({rc})"
        worst = max(worst, float(np.max(np.abs(u_new - sol.raw["u"].ravel(order="F")))))
    print(f"max |u_C - u_Python| over 200 cases: {worst:.3g}")
    assert worst <= 1e-6, worst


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


def _compare(c_err, c_sw, result):
    py_err = [s["steady_error_deg"] for s in result.steps]
    py_sw = (result.switches["valve1"], result.switches["valve2"])
    for a, b in zip(c_err, py_err):
        assert abs(a - b) <= 0.05, (c_err, py_err)
    for a, b in zip(c_sw, py_sw):
        assert abs(a - b) <= max(1, 0.05 * b), (c_sw, py_sw)


@needs_cc
def test_c_closed_loop_reproduces_python_noise_free(params, settings, exported):
    """Noise-free on both sides: the C loop (exported RK4 plant) and run_closed_loop (the
    CVODES plant, scheme rti, the ``none`` estimator the C step has): steady errors within
    0.05 deg, switches within 5 %."""
    c_err, c_sw, last, _ = run_example(exported, "--noise-deg", "0", "--noise-kpa", "0")
    res = run_closed_loop(params, params, Reference.steps_of(list(TARGETS), 2.0), settings,
                          LoopSettings(noise_deg=0.0, noise_kpa=0.0, estimator="none"),
                          progress=None,
                          scheme="rti")
    print(f"C {c_err} {c_sw}; Python {[st['steady_error_deg'] for st in res.steps]} "
          f"{res.switches}")
    _compare(c_err, c_sw, res)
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
    """The reference run of `pam mpc` (0.05 deg, 1 kPa noise), the same noise sequence on
    both sides (the example's PRNG replayed in Python)."""
    c_err, c_sw, _, _ = run_example(exported)
    res = run_closed_loop(params, _SameNoisePlant(params, settings.dt),
                          Reference.steps_of(list(TARGETS), 2.0), settings,
                          LoopSettings(estimator="none"),
                          progress=None, scheme="rti")
    print(f"C {c_err} {c_sw}; Python {[st['steady_error_deg'] for st in res.steps]} "
          f"{res.switches}")
    _compare(c_err, c_sw, res)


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


def test_refuses_a_valve_delay(params, tmp_path):
    with pytest.raises(PamError, match="valve_delay_s"):
        export_mpc_c(tmp_path / "c", params.replace(valve_delay_s=0.01))
