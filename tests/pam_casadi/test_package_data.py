"""The built-in data and the C templates are package data, found through
importlib.resources without the repository around the package."""
import fnmatch
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

from pam_casadi import paths

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("pam_casadi", "identification", "mpc", "pam_app")


def _config():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _builtin_files():
    """Every file of the repository's data/ and pam_casadi/fmi/ (what must be shipped)."""
    data = sorted(p.name for p in (ROOT / "data").iterdir() if p.is_file())
    fmi = sorted(str(p.relative_to(ROOT / "pam_casadi")) for p in
                 (ROOT / "pam_casadi" / "fmi").rglob("*") if p.is_file())
    return data, fmi


def _install_as_configured(site):
    """Lay the packages out in ``site`` as the build does: modules, and the package data
    that pyproject.toml's package-dir and package-data select."""
    cfg = _config()
    package_dir = cfg.get("package-dir", {})
    for pkg in cfg["packages"]:
        src = ROOT / package_dir.get(pkg, pkg.replace(".", "/"))
        dest = site / pkg.replace(".", "/")
        dest.mkdir(parents=True, exist_ok=True)
        for f in src.glob("*.py"):
            shutil.copy2(f, dest / f.name)
        for pattern in cfg.get("package-data", {}).get(pkg, []):
            for f in src.glob(pattern):
                (dest / f.relative_to(src)).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, dest / f.relative_to(src))


def test_the_build_maps_every_builtin_file_into_the_package():
    cfg = _config()
    data, fmi = _builtin_files()
    assert cfg["package-dir"] == {"pam_casadi.data_files": "data"}
    pdata = cfg["package-data"]
    for name in data:
        assert any(fnmatch.fnmatch(name, g) for g in pdata["pam_casadi.data_files"]), name
    for rel in fmi:
        assert any(fnmatch.fnmatch(rel, g) for g in pdata["pam_casadi"]), rel
    assert not {p.split(".")[0] for p in cfg["packages"]} - set(PACKAGES)


def test_lookup_finds_every_file_in_an_installed_layout(tmp_path):
    site, elsewhere = tmp_path / "site-packages", tmp_path / "elsewhere"
    elsewhere.mkdir()
    _install_as_configured(site)
    assert not (site / "data").exists()
    data, fmi = _builtin_files()
    code = (
        "import json\n"
        "from pam_casadi import paths\n"
        "from pam_casadi.params import default_parameters\n"
        "default_parameters('calibrated'); default_parameters('measured')\n"
        f"data = [str(paths.data_file(n)) for n in {data!r}]\n"
        f"fmi = [str(paths.template_file(*r.split('/')[1:])) for r in {fmi!r}]\n"
        "print(json.dumps({'dir': str(paths.data_dir()), 'names': paths.data_files(),\n"
        "                  'data': data, 'fmi': fmi}))\n")
    env = {**os.environ, "PYTHONPATH": str(site)}
    res = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    pkg = site / "pam_casadi"
    assert got["dir"] == str(pkg / "data_files")
    assert got["names"] == [n for n in data if n.endswith((".csv", ".json"))]
    for path in got["data"] + got["fmi"]:
        assert Path(path).is_file() and Path(path).is_relative_to(pkg), path


def test_checkout_lookup_is_the_repository_data_folder():
    assert paths.data_dir() in (ROOT / "data", Path(str(paths._package_root())) / "data_files")
    assert set(paths.data_files()) == {p.name for p in (ROOT / "data").glob("*.*")
                                       if p.suffix in (".csv", ".json")}
    with pytest.raises(FileNotFoundError, match="nope.csv not found"):
        paths.data_file("nope.csv")


@pytest.mark.slow
def test_the_wheel_ships_the_data_and_no_generic_top_level_name(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    for d in PACKAGES + ("data",):
        shutil.copytree(ROOT / d, src / d, ignore=shutil.ignore_patterns("__pycache__"))
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                          str(tmp_path / "dist"), str(src)], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr
    (wheel,) = (tmp_path / "dist").glob("pam_casadi-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == set(PACKAGES)
    data, fmi = _builtin_files()
    for name in data:
        assert f"pam_casadi/data_files/{name}" in names, name
    for rel in fmi:
        assert f"pam_casadi/{rel}" in names, rel
    assert any(n.endswith(".dist-info/licenses/LICENSE") or n.endswith(".dist-info/LICENSE")
               for n in names)


def test_the_model_package_ships_its_type_hints():
    """PEP 561: ``py.typed`` marks the package's annotations as its interface for type
    checkers, and the build ships it."""
    assert (ROOT / "pam_casadi" / "py.typed").is_file()
    assert "py.typed" in _config()["package-data"]["pam_casadi"]
