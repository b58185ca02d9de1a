"""The README's commands and code run as written; .ci/run calls the README's test command."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()

# the commands' runs are shared with the tests that check the same command (conftest.shared_cli:
# test_paper's reproduce, test_design's notch, test_report's report), which meet on one worker
pytestmark = pytest.mark.xdist_group("cli-shared")


def _commands():
    return [line[2:].split("#")[0].strip() for line in README.splitlines() if line.startswith("$ dualspin")]


def _timed(cmd):
    """``dualspin reproduce`` is timed by test_paper on the same (shared) run: whichever starts it runs
    alone; the two meet in a group of their own, which the suite runs last (tests/conftest.py)."""
    if cmd != "dualspin reproduce":
        return cmd
    return pytest.param(cmd, marks=[pytest.mark.timing, pytest.mark.xdist_group("reproduce-timed")])


@pytest.mark.parametrize("cmd", [_timed(c) for c in _commands()])
def test_readme_command_runs(cmd, shared_cli):
    args = shlex.split(cmd)[1:]
    args = ["{out}/" + a if a.startswith("out/") else a for a in args]
    p = shared_cli(*args, timeout=120, fresh=args == ["reproduce"])    # timed by test_paper: a new interpreter
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip()


def test_readme_python_block_runs():
    block = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    ns: dict = {}
    import os
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        exec(compile(block, "README.md", "exec"), ns)
    finally:
        os.chdir(cwd)
    assert abs(ns["a"].nutation.tau_exact - 131.0) < 0.5


def test_quick_start_is_two_make_commands_and_ci_runs_the_test_one():
    quick = README.split("## Quick start", 1)[1].split("```console", 1)[1].split("```", 1)[0]
    cmds = [line.split("#")[0].strip() for line in quick.strip().splitlines()]
    assert cmds == ["make demo", "make test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "make test" in ci
    mk = (ROOT / "Makefile").read_text()
    assert re.search(r"^demo:.*\n(\t.*\n)*\t.*dualspin reproduce", mk, re.M)
    assert re.search(r"^test:.*\n(\t.*\n)*\t.*pytest", mk, re.M)


def test_examples_directory_matches_package_data():
    for name in ("paper_despin", "paper_pointing", "paper_pointing_no_notch"):
        ex = (ROOT / "examples" / f"{name}.toml").read_text()
        pkg = (ROOT / "src" / "dualspin" / "data" / f"{name}.toml").read_text()
        assert ex == pkg
