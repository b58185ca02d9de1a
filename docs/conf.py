"""Sphinx configuration of the dualspin documentation (``make docs``)."""

import sys
from pathlib import Path

import dualspin

sys.path.insert(0, str(Path(__file__).parent))     # _cli_parser, the parser for the CLI reference
from _cli_parser import escape_abs  # noqa: E402

project = "dualspin"
author = "dualspin developers"
copyright = "the dualspin developers (MIT licence)"
version = release = dualspin.__version__

extensions = [
    "myst_parser",                       # the Markdown pages (theory.md, reference.md, sampled-data.md, ...)
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",                          # numpydoc-style docstrings
    "sphinx.ext.mathjax",
    "sphinxarg.ext",                     # the CLI reference from dualspin.cli.build_parser
    "matplotlib.sphinxext.plot_directive",   # the examples gallery, executed at build time
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "examples/*.toml"]
root_doc = "index"
html_theme = "alabaster"
html_title = f"dualspin {release}"
html_static_path = []

myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3                 # "#net-damping-..." links into the Markdown pages

autosummary_generate = True
autodoc_default_options = {"members": True, "undoc-members": False}
autodoc_typehints = "none"               # signatures carry the annotations already; numpydoc shows the types

# Docstrings across the package are numpydoc-flavoured but not all are numpydoc-complete:
# render them without validating their sections, and without numpydoc's own member listings
# (autodoc lists the members).
numpydoc_validation_checks = set()
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

plot_include_source = True
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]
plot_rcparams = {"figure.autolayout": True}


# The docstrings write absolute values as |x| (|s_o|, |H(s_o)|), which reStructuredText would read
# as substitution references; escape such pairs so that they print as written (the CLI's help
# strings likewise, in _cli_parser).
def _escape_abs(app, what, name, obj, options, lines):
    lines[:] = [escape_abs(line) for line in lines]


def setup(app):
    app.connect("autodoc-process-docstring", _escape_abs, priority=100)
