"""Sphinx configuration of the omm_axes documentation.

Sphinx, not mkdocs: the docstrings are numpydoc (shapes, dtypes, units, the paper's equation numbers in
numbered References) and use Sphinx roles (:func:, :mod:, :class:), which autodoc + numpydoc render as
written; numpydoc makes each docstring's citation labels unique, so the many ``.. [1]`` do not collide.
MyST parses the Markdown pages and includes validation/results/*.md verbatim. furo is a light theme.

Two parts of the site are written at build time (by :mod:`_ext.generate`, into ``docs/_generated``, which
is not tracked): the API reference, from the ``__all__`` of the public packages and the modules of
``omm_axes.core`` and ``omm_axes.models`` as they are found, and the validation results, one page per
``validation/results/*.md`` with its figures. Nothing there is copied by hand, so it cannot go stale.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS))

import omm_axes  # noqa: E402

project = "omm_axes"
author = "omm_axes developers"
copyright = "omm_axes developers"
release = version = omm_axes.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "_ext.generate",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "README.md", "examples", "_generated/**.part.md", "_generated/*.part.md"]
templates_path: list[str] = []

html_theme = "furo"
html_title = f"omm_axes {release}"
html_static_path: list[str] = []

# MyST: ```{directive} fences, $...$ maths, anchors for the headings of the included results files.
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

# autodoc: members in source order, signatures as written; numpydoc renders the sections.
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": False}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# The results files start at any heading level (some with ###, written to be pasted under a section of the
# report), which MyST reports as a jump in levels; they are included as measured, so that is not an error.
# Module docstrings list their References without citing each one in the text (numpydoc's layout), which
# docutils reports as unreferenced citations.
suppress_warnings = ["myst.header", "ref.citation"]
