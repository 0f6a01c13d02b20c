"""Sphinx configuration of rangeguard's Python API reference (docs/api/README.md says how to build it).

The reference is generated from the installed package's docstrings (autodoc): build it in the
environment where ``pip install .`` put rangeguard. scripts/build-api-docs runs it with warnings as
errors and adds the Doxygen C++ reference under ``cpp/`` of the same output folder.
"""

import rangeguard

project = "rangeguard"
author = "rangeguard developers"
copyright = "rangeguard developers"
release = rangeguard.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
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
napoleon_google_docstring = True
napoleon_numpy_docstring = True

html_theme = "alabaster"  # ships with Sphinx
html_theme_options = {
    "description": "Task-space CBF safety filter for velocity-driven robot arms",
    "fixed_sidebar": True,
}
html_title = f"rangeguard {release}"
html_static_path = []
html_show_sourcelink = False
html_copy_source = False
