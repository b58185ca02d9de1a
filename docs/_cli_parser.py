"""The ``dualspin`` argument parser for sphinx-argparse (docs/cli.rst).

sphinx-argparse renders help strings as reStructuredText, where ``|s_o|`` would be a substitution
reference; this returns :func:`dualspin.cli.build_parser` with such pipes escaped in every help
and description, so they print as written.
"""

import argparse
import re

from dualspin.cli import build_parser

_ABS = re.compile(r"(?<![\\|`])\|(?=[^\s|])([^|\n`]*?[^\s\\|])\|(?![|_`])")


def escape_abs(text):
    """``|x|`` -> ``\\|x\\|`` (absolute values, not substitution references)."""
    return _ABS.sub(r"\\|\1\\|", text) if isinstance(text, str) else text


def parser() -> argparse.ArgumentParser:
    p = build_parser()
    todo = [p]
    while todo:
        q = todo.pop()
        q.description = escape_abs(q.description)
        for a in q._actions:
            a.help = escape_abs(a.help)
            if isinstance(a, argparse._SubParsersAction):
                todo.extend(a.choices.values())
                for c in a._choices_actions:
                    c.help = escape_abs(c.help)
    return p
