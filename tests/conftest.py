"""Shared fixtures: the parameter sets, the model, the paper's tables."""
import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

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
