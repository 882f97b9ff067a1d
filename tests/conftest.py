"""Shared fixtures: the parameter sets, the model, the paper's tables."""
import os

# Two test workers on two cores (pyproject's addopts): one BLAS thread each, set before
# numpy loads OpenBLAS; the subprocesses of the CLI tests inherit it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import csv  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from identification.heat_exchange import VOLUME_LAW  # noqa: E402
from identification.pulses import RIG_SENSOR_OFFSET_KPA, volume_coefficients  # noqa: E402
from pam_casadi import build_model, default_parameters  # noqa: E402
from pam_casadi.data import load_steady_table  # noqa: E402
from pam_casadi.paths import data_file  # noqa: E402


@pytest.fixture(scope="session")
def params():
    """The calibrated built-in parameter set."""
    return default_parameters()


@pytest.fixture(scope="session")
def datasheet_params():
    return default_parameters("datasheet")


@pytest.fixture(scope="session")
def model():
    return build_model()


@pytest.fixture(scope="session")
def table3():
    return load_steady_table(data_file("table3_measured.csv"))


@pytest.fixture(scope="session")
def table4():
    return load_steady_table(data_file("table4_paper_model.csv"))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


PA, T0 = 101325.0, 293.15


def _independent_series(l0, k, tau, n_pulses=22, ms=10.0, c=6e-9, p_sup=PA + 6.2e5,
                        v_dead=3e-5, b=0.433, m=0.9, gamma=1.4, dt_read=0.04, seed=0,
                        leak_c=0.0, n_exhaust=0, out_ms=40.0, c_out=4e-9):
    """Readings of a rigid muscle filled by inlet pulses every 0.5 s, written here apart
    from the model: states R m and R m T (mass and internal energy), ideal gas,
    ``Q = m c_v (T_w - T) / tau``, ISO 6358 inflow at the wall's temperature
    (``tau=None``: isothermal air, ``gamma`` 1 and no heat term); ``leak_c``: an orifice
    to the atmosphere (ISO 6358 with the ideal index 0.5, sonic below ``b``), the air
    leaving at the muscle's temperature. ``n_exhaust`` outlet openings of ``out_ms``
    every 0.5 s follow the pulses (an orifice ``c_out`` like the leak's). Rows
    ``(t, pulse_ms, exhaust_ms, reading)``; a command's row carries the reading before it."""
    vol = np.polyval(volume_coefficients(VOLUME_LAW, l0, 0.44), k) + v_dead
    rng = np.random.default_rng(seed)

    def rhs(open_, out=False):
        def f(_, y):
            rm, rmt = y
            temp = rmt / rm
            p = rmt / vol
            r = p / p_sup
            phi = 1.0 if r <= b else max(1 - ((r - b) / (1 - b)) ** 2, 0.0) ** m
            q = c * p_sup * phi if open_ else 0.0
            drm = PA * q / T0
            ra = min(PA / p, 1.0)
            phi_out = 1.0 if ra <= b else max(1 - ((ra - b) / (1 - b)) ** 2, 0.0) ** 0.5
            drm_out = (PA * (leak_c + (c_out if out else 0.0)) * p * phi_out
                       * np.sqrt(T0 / temp) / T0)
            if tau is None:
                return [drm - drm_out, T0 * (drm - drm_out)]
            return [drm - drm_out, gamma * (T0 * drm - temp * drm_out)
                    + rm * (T0 - temp) / tau]
        return f
    p0 = PA + 1.2e5
    y = [p0 * vol / T0, p0 * vol]
    rows = []
    for i in range(n_pulses + n_exhaust):
        tc = 0.5 * i
        filling = i < n_pulses
        w = (ms if filling else out_ms) / 1e3
        rows.append((tc, ms if filling else 0.0, 0.0 if filling else out_ms,
                     (y[1] / vol - PA) / 1e3 + RIG_SENSOR_OFFSET_KPA))
        for a, b_, on in ((tc, tc + 0.015, False), (tc + 0.015, tc + 0.015 + w, True),
                          (tc + 0.015 + w, tc + 0.5, False)):
            t_read = [t for t in np.arange(tc + dt_read, tc + 0.5 - 1e-9, dt_read) if a < t < b_]
            sol = solve_ivp(rhs(on and filling, on and not filling), (a, b_), y,
                            t_eval=t_read + [b_], rtol=1e-10, atol=[1e-9, 1e-6])
            for t, e in zip(sol.t[:-1], sol.y[1][:-1]):
                rows.append((t, 0.0, 0.0, (e / vol - PA) / 1e3 + RIG_SENSOR_OFFSET_KPA
                             + rng.normal(0, 0.3)))
            y = list(sol.y[:, -1])  # the state at the segment's end, b_
    return rows


def _write(path, series):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rest_length_m", "contraction", "test", "t_s", "pulse_ms", "pressure_kpa"])
        for (l0, k, test), rows in series.items():
            for t, pm, _, p in rows:
                w.writerow([l0, k, test, f"{t:.4f}", pm, f"{p:.4f}"])
    return path


def _write_commands(path, series):
    """The rig's raw format: 0/1 valve commands, a row where each command rises (the
    reading before it) and one, unread, where it falls."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rest_length_m", "contraction", "test", "t_s", "inlet_cmd", "outlet_cmd",
                    "pressure_kpa"])
        for (l0, k, test), rows in series.items():
            times = {round(t, 6) for t, *_ in rows}
            falls = [(t + (pm + em) / 1e3, 0.0, 0.0, np.nan) for t, pm, em, _ in rows
                     if (pm > 0 or em > 0) and round(t + (pm + em) / 1e3, 6) not in times]
            for t, pm, em, p in sorted(rows + falls, key=lambda r: r[0]):
                w.writerow([l0, k, test, f"{t:.4f}", int(pm > 0), int(em > 0),
                            "" if np.isnan(p) else f"{p:.4f}"])
    return path


@pytest.fixture(scope="session")
def synthetic_series(tmp_path_factory):
    """``(tau, path)``: raw pressure series of three isometric muscles filled by inlet
    pulses, from :func:`_independent_series` with heat-exchange time ``tau``."""
    tau = 0.6
    # three muscles, each with both pulse widths as on the rig (they separate C from the
    # lost opening, also with one muscle held out)
    series = {}
    for j, (l0, k) in enumerate(((0.2, 0.0), (0.3, 0.05), (0.4, 0.1))):
        series[(l0, k, 1)] = _independent_series(l0, k, tau, n_pulses=22, seed=2 * j + 1)
        series[(l0, k, 2)] = _independent_series(l0, k, tau, n_pulses=32, ms=5.0, seed=2 * j + 2)
    return tau, _write(tmp_path_factory.mktemp("hx") / "series.csv", series)


@pytest.fixture(scope="session")
def independent_series_plants(tmp_path_factory):
    """Name -> path of raw pressure series of two isometric muscles (both pulse widths
    each) from :func:`_independent_series`: ``thermal`` (tau 0.5 s), ``isothermal``, and
    ``leak`` (isothermal air, an orifice of 5e-12 m3/(s Pa): the plateaus fall as after a
    pulse's heating, but without relaxing)."""
    plants = {"thermal": {"tau": 0.5}, "isothermal": {"tau": None},
              "leak": {"tau": None, "leak_c": 5e-12}}
    out = {}
    folder = tmp_path_factory.mktemp("series_plants")
    for name, kw in plants.items():
        series = {}
        for j, (l0, k) in enumerate(((0.2, 0.0), (0.3, 0.05), (0.4, 0.1))):
            series[(l0, k, 1)] = _independent_series(l0, k, n_pulses=16, seed=10 * j + 1, **kw)
            series[(l0, k, 2)] = _independent_series(l0, k, n_pulses=24, ms=5.0,
                                                     seed=10 * j + 2, **kw)
        out[name] = _write(folder / f"{name}.csv", series)
    return out


@pytest.fixture(scope="session")
def exhausted_series_plants(tmp_path_factory):
    """Name -> path of the separately written series plants (:func:`_independent_series`)
    filled and then emptied by outlet openings, in the rig's raw command format:
    ``thermal`` (tau 0.5 s), ``isothermal`` and ``leak`` (isothermal air, an orifice of
    5e-12 m3/(s Pa) to atmosphere)."""
    plants = {"thermal": {"tau": 0.5}, "isothermal": {"tau": None},
              "leak": {"tau": None, "leak_c": 5e-12}}
    folder = tmp_path_factory.mktemp("exhausted_plants")
    out = {}
    for name, kw in plants.items():
        series = {}
        for j, (l0, k) in enumerate(((0.2, 0.0), (0.3, 0.05), (0.4, 0.1))):
            series[(l0, k, 1)] = _independent_series(l0, k, n_pulses=16, n_exhaust=10,
                                                     seed=10 * j + 1, **kw)
            series[(l0, k, 2)] = _independent_series(l0, k, n_pulses=24, ms=5.0, n_exhaust=10,
                                                     out_ms=60.0, seed=10 * j + 2, **kw)
        out[name] = _write_commands(folder / f"{name}.csv", series)
    return out
