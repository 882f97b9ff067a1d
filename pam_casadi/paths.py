"""Where the built-in data live."""
from pathlib import Path

DATA_DIR = Path(__file__).resolve().parents[1] / "data"


def data_file(name):
    """Path of a file in the repository's ``data/`` folder.

    Raises
    ------
    FileNotFoundError
        With a message that says the package must be installed from a checkout
        (``pip install -e .``) so that ``data/`` is next to it.
    """
    path = DATA_DIR / name
    if not path.exists():
        raise FileNotFoundError(
            f"built-in data file {path} not found: install pam-casadi from a checkout "
            "with `pip install -e .` so that data/ sits beside the package")
    return path
