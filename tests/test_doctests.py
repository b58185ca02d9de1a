"""The docstrings' examples are real doctests: run them on the public API's modules."""

from __future__ import annotations

import doctest
import importlib
import pydoc

import pytest

import dualspin

MODULES = ["dualspin", "dualspin.analysis", "dualspin.config", "dualspin.compensators", "dualspin.results",
           "dualspin.hardware", "dualspin.vehicle", "dualspin.tdmc", "dualspin.core.attitude"]


@pytest.mark.parametrize("name", MODULES)
def test_doctests_pass(name):
    mod = importlib.import_module(name)
    r = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert r.failed == 0 and r.attempted > 0, r


@pytest.mark.parametrize("obj", ["analyze", "load", "load_example", "design_from_dict", "closed_loop_eigenvalues",
                                 "mode_roots", "Controller.from_stages", "Controller.from_system", "Analysis",
                                 "NutationResult", "FlexModeResult", "LoopResult"])
def test_public_api_has_numpydoc_examples(obj):
    target = dualspin
    for part in obj.split("."):
        target = getattr(target, part)
    doc = target.__doc__ or ""
    assert "Examples\n" in doc and ">>> " in doc, obj
    if callable(target) and not isinstance(target, type):
        assert all(f"{s}\n" in doc for s in ("Parameters", "Returns", "Raises")), obj
    assert len(pydoc.render_doc(target, renderer=pydoc.plaintext).splitlines()) > 5


def test_help_of_analyze_is_more_than_one_line():
    assert len(pydoc.render_doc(dualspin.analyze, renderer=pydoc.plaintext).splitlines()) > 20
