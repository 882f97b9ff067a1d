"""Where the built-in data and the C templates live.

The repository keeps its data in the top-level ``data/`` folder; the build maps that folder
into the package as ``pam_casadi/data_files`` (``[tool.setuptools.package-dir]`` in
``pyproject.toml``), so an installed wheel carries it as package data. Both are read through
:mod:`importlib.resources`: the package's own ``data_files`` when installed, else the
``data/`` folder beside the package in a checkout (an editable install or a run from the
source tree).
"""
from importlib import resources
from pathlib import Path

#: package-data folder that holds the repository's ``data/`` in an installed package
PACKAGE_DATA = "data_files"
#: the C sources and third-party headers of the FMU, package data of ``pam_casadi``
TEMPLATES = "fmi"


def _package_root() -> Path:
    """The folder of the ``pam_casadi`` package (a regular folder: pip installs unzipped)."""
    return Path(str(resources.files("pam_casadi")))


def data_dir() -> Path:
    """The folder of the built-in data files.

    Returns
    -------
    pathlib.Path
        ``pam_casadi/data_files`` of an installed package, or the checkout's ``data/``
        folder beside the package.

    Raises
    ------
    FileNotFoundError
        If neither exists (a broken installation).
    """
    root = _package_root()
    installed = root / PACKAGE_DATA
    if installed.is_dir():
        return installed
    checkout = root.parent / "data"
    if checkout.is_dir() and (root.parent / "pyproject.toml").is_file():
        return checkout
    raise FileNotFoundError(
        f"the built-in data folder is missing: neither {installed} (installed package) nor "
        f"{checkout} (checkout) exists; reinstall pam-casadi")


def data_files() -> list[str]:
    """Names of every built-in data file (CSV and JSON), sorted.

    Returns
    -------
    list of str
    """
    return sorted(p.name for p in data_dir().iterdir()
                  if p.is_file() and p.suffix in (".csv", ".json"))


def data_file(name: str) -> Path:
    """Path of one built-in data file.

    Parameters
    ----------
    name : str
        File name in the repository's ``data/`` folder, e.g. ``"table4_paper_model.csv"``.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    FileNotFoundError
        Naming the file and the folder searched.
    """
    folder = data_dir()
    path = folder / name
    if not path.is_file():
        raise FileNotFoundError(f"built-in data file {name} not found in {folder}; the "
                                f"files there: {', '.join(data_files())}")
    return path


def template_file(*parts: str) -> Path:
    """Path of a C source or header shipped with the package (``pam_casadi/fmi/...``).

    Parameters
    ----------
    *parts : str
        Path inside ``fmi/``, e.g. ``"pam_fmu.c"`` or ``"vendor", "fmi2Functions.h"``.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    FileNotFoundError
        If the package lacks the file (a broken installation).
    """
    path = Path(str(resources.files("pam_casadi").joinpath(TEMPLATES, *parts)))
    if not path.is_file():
        raise FileNotFoundError(f"template {'/'.join(parts)} missing from the package "
                                f"({path}); reinstall pam-casadi")
    return path
