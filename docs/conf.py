"""Sphinx configuration of dqlqr's documentation site.

Build (from the repository's root; warnings are errors, cross-references nitpicky):

    pip install -e ".[docs]"
    sphinx-build -W --keep-going -n -b html docs docs/_build/html
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# the checkout's code, also when another dqlqr is installed; and the local extensions
sys.path[:0] = [str(ROOT / "src"), str(ROOT / "cli"), str(DOCS / "_ext")]
# ... and in the notebooks' kernels, which are processes of their own
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(ROOT / "src"), str(ROOT / "cli"), *filter(None, [os.environ.get("PYTHONPATH")])]
)
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: BLAS threads only cost

import dqlqr  # noqa: E402

project = "dqlqr"
author = "the dqlqr authors"
copyright = "the dqlqr authors, BSD-3-Clause"
release = version = dqlqr.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax copied into the site: equations render offline too
    "numpydoc",
    "myst_nb",  # MyST Markdown pages and the notebooks (it includes myst_parser)
    "sphinx_click",
    "typer_click",  # _ext/typer_click.py: sphinx-click on Typer's own click
    "api_aliases",  # _ext/api_aliases.py: dqlqr.plan and dqlqr.planner.plan are one object
]

# Four kinds of page; the how-to and explanation folders are globbed by their index pages, so a
# new page there appears without editing an index.
root_doc = "index"
# "--cold" stays two hyphens (options are everywhere in these pages), quotes stay straight
smartquotes = False
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints", "_ext"]
# the globs may match nothing today (every page is listed by name before them): not an error
suppress_warnings = ["toc.empty_glob"]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}

myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

# Notebooks: executed at build time (see reference/notebooks.md for why); an error fails the build.
nb_execution_mode = "force"
nb_execution_in_temp = True  # a fresh folder each: the build writes nothing into the repository
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
# The notebooks' kernels log a warning of their own on startup (the loopback TCP transport
# jupyter_client uses is unencrypted), which is not the build's: they run with a config of their
# own (an IPython directory made for the build) that logs errors only.
_IPYTHONDIR = Path(tempfile.mkdtemp(prefix="dqlqr-docs-ipython-"))
(_IPYTHONDIR / "profile_default").mkdir()
(_IPYTHONDIR / "profile_default" / "ipython_kernel_config.py").write_text(
    'c.IPKernelApp.log_level = "ERROR"\n'
)
os.environ["IPYTHONDIR"] = str(_IPYTHONDIR)

# API: numpydoc for the docstrings as they are
autodoc_member_order = "bysource"
# the optional extras' modules (Crocoddyl, Dask, MuJoCo) are documented where they are not installed
autodoc_mock_imports = [
    m for m in ("crocoddyl", "distributed", "dask", "mujoco") if importlib.util.find_spec(m) is None
]
autodoc_inherit_docstrings = False  # not Crocoddyl's C++ docstrings on dqlqr.ocp's overrides
autodoc_typehints = "none"  # the numpydoc sections carry the types, with their shapes and units
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False

# Cross-references outside this site (no network at build time: no intersphinx inventories).
nitpicky = True
# Another project's names (numpy.ndarray, :mod:`qpsolvers`) are shown as written, without a link
# (no network at build time, so no intersphinx inventories): docs/_ext/api_aliases.py. These are
# the unqualified type names of the docstrings and signatures, and private names (the source's).
nitpick_ignore_regex = [
    (r"py:.*", r"(.*\.)?_[A-Za-z].*"),
    (
        r"py:class",
        r"(Array|ArrayLike|NDArray|Path|PathLike|Any|Callable|Sequence|Mapping|"
        r"Iterable|Iterator|optional|callable|array|array_like|ndarray|float|int|str|bool|dict|"
        r"list|tuple|None|object)",
    ),
]

html_theme = "pydata_sphinx_theme"
html_title = f"dqlqr {release}"
# figures of the pages may live in docs/_static (or beside their page)
html_static_path = ["_static"] if (DOCS / "_static").is_dir() else []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_show_sourcelink = False
