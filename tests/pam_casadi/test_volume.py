import numpy as np
import pytest

from pam_casadi.params import volume_geometry
from pam_casadi.volume import VolumeGeometry, volume, volume_rate

REFERENCE = [1.6e-4, -6.4e-4, 5.5e-4, 0.8e-4]


def test_rest_volume_is_the_paper_value(params):
    v0 = volume(0.0, params.volume_coefficients())
    assert v0 == pytest.approx(np.pi * 0.02 ** 2 * 0.25 / 4)  # cylinder 20 mm x 250 mm
    assert v0 * 1e3 == pytest.approx(0.079, abs=0.001)        # "about 0.079 dm3"


def test_cubic_equals_braid_geometry(rng):
    geo = VolumeGeometry(0.25, 0.02, np.radians(25.0))
    b = geo.l0_m / np.cos(geo.alpha0_rad)                       # thread length
    n_turns = b * np.sin(geo.alpha0_rad) / (np.pi * geo.d0_m)   # D0 = b sin(a0) / (n pi)
    for k in rng.uniform(0, 0.3, 20):
        length = geo.l0_m * (1 - k)
        direct = length * (b ** 2 - length ** 2) / (4 * np.pi * n_turns ** 2)
        assert volume(k, geo.coefficients) == pytest.approx(direct, rel=1e-12)


def test_volume_rate_is_derivative(rng):
    c = volume_geometry().coefficients
    for k in rng.uniform(0, 0.25, 10):
        h = 1e-6
        fd = (volume(k + h, c) - volume(k - h, c)) / (2 * h)
        assert volume_rate(k, 1.0, c) == pytest.approx(fd, rel=1e-8)


def test_close_to_public_reimplementation(params):
    k = np.linspace(0, 0.2, 21)
    ours = volume(k, params.volume_coefficients())
    ref = volume(k, REFERENCE)
    assert np.max(np.abs(ours / ref - 1)) < 0.05


def test_braid_angle_reproduces_force_at_zero_contraction():
    geo = volume_geometry()
    a0 = geo.alpha0_rad
    area = np.pi * 0.02 ** 2 / 4 * (3 * np.cos(a0) ** 2 - 1) / np.sin(a0) ** 2
    # datasheet: 1515 N at 600 kPa and k = 0
    assert area * 600e3 == pytest.approx(1515, rel=0.01)
