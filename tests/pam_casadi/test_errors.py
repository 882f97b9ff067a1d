"""Solver failures reach the user as one message: CasADi's dump of the failing function's
inputs (written by its C++ code to file descriptor 2) is held back, warnings are not."""
import os

import pytest

from pam_casadi import default_parameters
from pam_casadi.data import load_steady_table
from pam_casadi.errors import SolverError, solver_dump_withheld
from pam_casadi.paths import data_file
from pam_casadi.steady import predict_steady_table


def test_held_text_dropped_on_failure(capfd):
    with pytest.raises(RuntimeError):
        with solver_dump_withheld():
            os.write(2, b"Input 0 (y0): [1, 2, 3]\n")
            raise RuntimeError("rootfinder process failed")
    assert "Input 0" not in capfd.readouterr().err


def test_held_text_passed_on_after_success(capfd):
    with solver_dump_withheld():
        os.write(2, b"a warning worth seeing\n")
    assert "a warning worth seeing" in capfd.readouterr().err


def test_failed_steady_prediction_is_one_message(capfd):
    # a load torque no pressure can balance: no rest state in the muscles' range
    table = load_steady_table(data_file("table3_measured.csv"))
    with pytest.raises(SolverError, match="rootfinder did not converge"):
        predict_steady_table(table, default_parameters().replace(load_torque_nm=40.0))
    err = capfd.readouterr().err
    assert "Input 0" not in err and "map15" not in err
