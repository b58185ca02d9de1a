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


def _numpydoc_template_once():
    """numpydoc (1.x) builds a Jinja environment and compiles its docstring template again for every
    docstring it renders (``docscrape_sphinx.get_doc_object``: 15 % of this build); render them all
    with the one template it compiles for the builder, the same pages. Left as it is where numpydoc's
    internals are not the ones this was written for."""
    import os

    from numpydoc import docscrape_sphinx as ds
    from numpydoc import numpydoc as nd

    names = ("get_doc_object_orig", "BuiltinTemplateLoader", "FileSystemLoader", "SandboxedEnvironment",
             "SphinxClassDoc", "SphinxFunctionDoc", "SphinxObjDoc")
    if nd.get_doc_object is not ds.get_doc_object or not all(hasattr(ds, n) for n in names):
        return
    templates = {}

    def get_doc_object(obj, what=None, doc=None, config=None, builder=None):
        config = {} if config is None else config
        if id(builder) not in templates:
            dirs = [os.path.join(os.path.dirname(ds.__file__), "templates")]
            if builder is not None:
                loader = ds.BuiltinTemplateLoader()
                loader.init(builder, dirs=dirs)
            else:
                loader = ds.FileSystemLoader(dirs)
            templates[id(builder)] = ds.SandboxedEnvironment(loader=loader).get_template("numpydoc_docstring.rst")
        config["template"] = templates[id(builder)]
        return ds.get_doc_object_orig(obj, what=what, doc=doc, config=config, class_doc=ds.SphinxClassDoc,
                                      func_doc=ds.SphinxFunctionDoc, obj_doc=ds.SphinxObjDoc)

    nd.get_doc_object = get_doc_object


def setup(app):
    app.connect("autodoc-process-docstring", _escape_abs, priority=100)
    _numpydoc_template_once()
