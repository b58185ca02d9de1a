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


def _commands():
    return [line[2:].split("#")[0].strip() for line in README.splitlines() if line.startswith("$ dualspin")]


@pytest.mark.parametrize("cmd", _commands())
def test_readme_command_runs(cmd, tmp_path):
    args = shlex.split(cmd)[1:]
    args = [str(tmp_path / a) if a.startswith("out/") else a for a in args]
    p = subprocess.run([sys.executable, "-m", "dualspin.cli", *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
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
