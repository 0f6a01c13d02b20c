"""Sphinx configuration of rangeguard's Python API reference (docs/api/README.md says how to build it).

The reference is generated from the installed package's docstrings (autodoc): build it in the
environment where ``pip install .`` put rangeguard. scripts/build-api-docs runs it with warnings as
errors and adds the Doxygen C++ reference under ``cpp/`` of the same output folder.
"""

import re
import sys

import rangeguard

# rangeguard.se3 is a submodule of the compiled extension, whose __name__ is the extension's, not
# rangeguard.se3: make it importable under its public name for autodoc.
sys.modules.setdefault("rangeguard.se3", rangeguard.se3)

# nanobind's functions (type nb_func) are callables that the inspect module does not count as routines,
# so autodoc would skip every module-level function of the extension (solve_qp, is_success, the se3
# functions, ...). Count them as routines; their signatures come from the first docstring lines.
from sphinx.util import inspect as _sphinx_inspect  # noqa: E402

_isroutine = _sphinx_inspect.isroutine


def _isroutine_or_nanobind(obj):
    return _isroutine(obj) or type(obj).__name__ in ("nb_func", "nb_method")


_sphinx_inspect.isroutine = _isroutine_or_nanobind

project = "rangeguard"
author = "rangeguard developers"
copyright = "rangeguard developers"
release = rangeguard.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
]

root_doc = "index"
source_suffix = {".rst": "restructuredtext"}
exclude_patterns = ["README.md", "Doxyfile", "_build"]
templates_path = []

# autodoc: the public API is each module's __all__; members in source order; type hints in the
# description (they would make the signatures of the nanobind functions unreadable)
autodoc_default_options = {
    "members": True,
    "undoc-members": True,
    "show-inheritance": True,
    "member-order": "bysource",
}
autodoc_typehints = "description"
autodoc_docstring_signature = True
autoclass_content = "both"

html_theme = "alabaster"  # ships with Sphinx
html_theme_options = {
    "description": "Task-space CBF safety filter for velocity-driven robot arms",
    "fixed_sidebar": True,
}
html_title = f"rangeguard {release}"
html_static_path = []
html_show_sourcelink = False
html_copy_source = False


# nanobind gives a bound property no docstring of its own but its getter's signature,
# "(self) -> numpy.ndarray[dtype=float64, shape=(*, *), order='F']"; show it as the property's type
# (a literal) instead of parsing it as reStructuredText.
_GETTER_SIGNATURE = re.compile(r"^\(self\)\s*->\s*(.+)$")


def _property_type(app, what, name, obj, options, lines):
    text = [ln for ln in lines if ln.strip()]
    if what in ("property", "attribute") and len(text) == 1:
        m = _GETTER_SIGNATURE.match(text[0].strip())
        if m:
            lines[:] = [f"Type: ``{m.group(1)}``"]


def setup(app):
    app.connect("autodoc-process-docstring", _property_type)
