"""Fixtures of the MPC tests: small problems built once per module."""
import pytest

from mpc import OcpSettings, RelaxedOCP


@pytest.fixture(scope="module")
def ocp(params):
    """The relaxed OCP over 0.3 s (15 intervals) on the calibrated model."""
    return RelaxedOCP(params, OcpSettings(horizon_s=0.3))
