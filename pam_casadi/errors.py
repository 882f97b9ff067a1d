"""Errors that the command line reports as one clear message (exit status 2)."""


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

    def __init__(self, path, message, row=None, column=None):
        self.path = str(path)
        self.row = row
        self.column = column
        where = self.path
        if row is not None:
            where += f", row {row}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {message}")


class SolverError(PamError):
    """A numerical solver failed; the message says what was tried."""
