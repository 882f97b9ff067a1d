"""Errors that the command line reports as one clear message, without a traceback.

``pam`` exits with status 2 for :class:`PamError` (bad input: :class:`DataError` naming the
file, row and column, :class:`InputError` naming the argument or value) and 3 for
:class:`SolverError` (a solver that failed or did not converge). Any other exception is a
bug: status 1.
"""
from __future__ import annotations

import io
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class PamError(Exception):
    """Base class: an error the user can act on, reported without a traceback."""


class DataError(PamError):
    """Bad input data, naming the file and, where known, the row and column.

    Parameters
    ----------
    path : str or pathlib.Path
        The file that holds the bad data.
    message : str
        What is wrong.
    row : int, optional
        1-based data row (the header is row 0), as a spreadsheet shows it minus one.
    column : str, optional
        Column name.
    """

    path: str
    row: int | None
    column: str | None

    def __init__(self, path: Path | str, message: str, row: int | None = None,
                 column: str | None = None) -> None:
        self.path = str(path)
        self.row = row
        self.column = column
        where = self.path
        if row is not None:
            where += f", row {row}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {message}")


class InputError(PamError, ValueError):
    """A bad argument or value (an option, a setting, a schedule): the message names it.

    Also a :class:`ValueError`, so code that catches the builtin keeps working.
    """


class SolverError(PamError):
    """A numerical solver failed; the message says what was tried."""


class NoRestStateError(SolverError):
    """The rest-state rootfinder found no torque balance in the muscles' range (e.g. a slack
    muscle): the parameters give the arm no rest state there."""


@contextmanager
def solver_dump_withheld() -> Iterator[None]:
    """Hold back what CasADi writes to the standard error stream while the block runs: on a
    failure it prints the failing function's inputs there (hundreds of numbers) before
    raising, and the exception already says what failed. Both routes are held: file
    descriptor 2 (its C++ code) and ``sys.stderr`` (its Python printing hook). If the block
    raises, the held text is dropped; if it succeeds, it is written to the standard error
    stream after all (warnings are not lost).
    """
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no usable descriptor 2 (an embedding host): hold sys.stderr only
        saved = None
    py_err, held_py = sys.stderr, io.StringIO()
    with tempfile.TemporaryFile() as held_fd:
        if saved is not None:
            os.dup2(held_fd.fileno(), 2)
        sys.stderr = held_py
        failed = False
        try:
            yield
        except BaseException:
            failed = True
            raise
        finally:
            sys.stderr = py_err
            if saved is not None:
                os.dup2(saved, 2)
                os.close(saved)
            if not failed:
                held_fd.seek(0)
                text = held_fd.read().decode(errors="replace") + held_py.getvalue()
                if text:
                    sys.stderr.write(text)
                    sys.stderr.flush()
