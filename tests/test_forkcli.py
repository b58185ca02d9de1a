"""The suite's fork server (``tests/forkcli.py``) runs a command as a fresh interpreter would: the same
exit status, stdout, stderr and files, in the folder asked for, the compiled kernels and integrator
included (loaded in the child: the server has set up numba's compiler but started no thread)."""

from __future__ import annotations

import os
import re

import pytest

from . import forkcli
from .conftest import without_progress

CASES = [
    ["analyze", "paper_despin", "--json"],
    ["analyze", "paper_pointing"],
    ["analyze", "nope.toml"],                                   # exit 2, one line on stderr
    ["simulate", "paper_despin", "--duration", "abc"],          # exit 2 naming the option
    ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:5", "--exact", "--csv", "s.csv"],
    ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:300",  # the compiled kernels on
     "--vary", "vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:300", "--exact"],  # every thread
    ["simulate", "paper_despin", "--model", "nonlinear", "--duration", "50", "--json"],  # compiled integrator
    ["tune"],                                                   # argparse's usage error, exit 2
    ["--version"],
]


@pytest.mark.parametrize("argv", CASES, ids=[" ".join(a[:2]) for a in CASES])
def test_forked_run_is_the_fresh_run(argv, tmp_path):
    runs = []
    for fresh in (True, False):
        cwd = tmp_path / ("fresh" if fresh else "forked")
        cwd.mkdir()
        p = forkcli.run(argv, cwd=cwd, fresh=fresh, timeout=120)
        files = {f.name: f.read_bytes() for f in cwd.iterdir()}
        out = re.sub(r", [\d.]+ s\n", "\n", p.stdout, count=1)          # the header's elapsed time
        out = re.sub(r'"wall_time_s": [\d.e+-]+', "", out)                # simulate's
        runs.append((p.returncode, out, without_progress(p.stderr), files))
    assert runs[0] == runs[1]


def test_the_server_is_used_and_a_different_start_environment_is_not(tmp_path):
    p = forkcli.run(["--version"])
    assert p.returncode == 0 and forkcli._server and forkcli._server[0].count >= 1
    n = forkcli._server[0].count
    forkcli.run(["--version"], env=dict(os.environ, PYTHONWARNINGS="ignore"))       # read at run time
    assert forkcli._server[0].count == n + 1
    forkcli.run(["--version"], env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path)))  # read at import
    assert forkcli._server[0].count == n + 1


def test_timeout_kills_the_command():
    import subprocess
    with pytest.raises(subprocess.TimeoutExpired):
        forkcli.run(["montecarlo", "paper_despin", "--samples", "100000000000", "--closed-form", "--disperse",
                     "vehicle.Ixz_payload=normal(30,3) slug*ft**2"], timeout=1.5)
    assert forkcli.run(["--version"]).returncode == 0        # the server serves the next command


def test_start_environment_comparison():
    base = {"PATH": "/bin", "NUMBA_CACHE_DIR": "/a"}
    assert forkcli._same_start({**base, "PYTEST_CURRENT_TEST": "x", "PYTHONWARNINGS": "ignore"}, base)
    assert not forkcli._same_start({**base, "NUMBA_CACHE_DIR": "/b"}, base)
    assert not forkcli._same_start({"PATH": "/bin"}, base)
