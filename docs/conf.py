"""Sphinx configuration of the pam-casadi documentation.

Build: ``python3 -m sphinx -W --keep-going -b html docs docs/_build/html`` from the
repository root. Markdown pages (myst-parser), the API reference from the packages'
numpydoc docstrings (autosummary over each package's ``__all__``), and the example gallery
(sphinx-gallery), executed at every build with matplotlib's Agg backend.
"""
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))          # the packages from this tree, installed or not
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

project = "pam-casadi"
author = "the pam-casadi authors"
copyright = "2026, the pam-casadi authors"
try:
    from importlib.metadata import version as _version
    release = _version("pam-casadi")
except Exception:  # a source tree that was never installed
    release = "0.1.0"
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.json", "auto_examples/*.md5"]
templates_path = ["_templates"]

# -- Markdown -----------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# -- API reference ------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"           # the numpydoc sections carry the types
numpydoc_show_class_members = False  # the class template lists the members itself
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()

# -- Example gallery ----------------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",     # the plot_ scripts run at build time
    "ignore_pattern": r"quickstart\.py", # run by the tests; shown on the getting-started page
    "within_subsection_order": "FileNameSortKey",
    "download_all_examples": False,
    "remove_config_comments": True,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reset_modules": ("matplotlib",),
    "show_memory": False,
    "abort_on_example_error": True,
}

# -- HTML ---------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"pam-casadi {release}"
html_static_path = []


# -- API pages, written from each package's __all__ at every build -------------------------
API_PACKAGES = {
    "pam_casadi": "The model: parameters, the actuator's equations, simulation, the "
                  "measurement edges.",
    "identification": "Fits of the parameter set to measurements, uncertainty, diagnosis.",
    "mpc": "Valve schedules, rounding, estimators, the model predictive controller.",
}
#: pam_app has no ``__all__``: its job modules are its public face (the ``pam`` command)
APP_MODULES = ["cli", "reproduce", "calibrate", "synth", "synth_fleet", "identify", "diagnose",
               "mpc_jobs", "fleet", "fleet_report", "trials"]


def _write_api_pages():
    import importlib
    out = Path(__file__).resolve().parent / "api"
    out.mkdir(exist_ok=True)
    for name, blurb in API_PACKAGES.items():
        pkg = importlib.import_module(name)
        lines = [f"``{name}``", "=" * (len(name) + 4), "", blurb, "",
                 f".. automodule:: {name}", "   :no-members:", "",
                 f".. currentmodule:: {name}", "", ".. autosummary::",
                 "   :toctree: generated", "   :nosignatures:", ""]
        lines += [f"   {n}" for n in pkg.__all__]
        _write(out / f"{name}.rst", "\n".join(lines) + "\n")
    lines = ["``pam_app``", "===========", "",
             "The jobs behind the ``pam`` command, one module each (the package exports no "
             "names of its own).", "",
             ".. toctree::", "   :maxdepth: 1", ""]
    lines += [f"   pam_app/{m}" for m in APP_MODULES]
    _write(out / "pam_app.rst", "\n".join(lines) + "\n")
    (out / "pam_app").mkdir(exist_ok=True)
    for m in APP_MODULES:
        title = f"``pam_app.{m}``"
        _write(out / "pam_app" / f"{m}.rst",
               f"{title}\n{'=' * len(title)}\n\n.. automodule:: pam_app.{m}\n   :members:\n")


def _write(page, text):
    """Write ``text`` to ``page`` unless it already holds it (keeps Sphinx's cache)."""
    if not page.exists() or page.read_text() != text:
        page.write_text(text)


_write_api_pages()

_SUBSTITUTION = re.compile(r"(?<![\\`|])\|(\w+)\|(?![`|_])")


def _escape_bars(app, what, name, obj, options, lines):
    """Docstrings write absolute values as ``|x|``; reST would read a substitution."""
    lines[:] = [_SUBSTITUTION.sub(r"\\|\1\\|", line) for line in lines]


def _skip_type_aliases(app, what, name, obj, skip, options):
    """Module-level type aliases (``Task = dict[str, Any]``) are annotations, not API
    members: autodoc would document them as classes with a signature it cannot format."""
    import typing
    if what == "module" and typing.get_origin(obj) is not None:
        return True
    return None


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)
    app.connect("autodoc-skip-member", _skip_type_aliases)
