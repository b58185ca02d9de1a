"""``dualspin ARGV`` as a process of its own, without paying for a fresh interpreter each time.

A test of the command line runs ``python -m dualspin.cli ARGV`` and checks its exit status, stdout,
stderr and files. Most of such a process's time is not the command: a fresh interpreter imports
numpy, scipy, pint, numba, matplotlib and python-control (0.3 s for ``analyze``, 2-3 s for ``tune``
or ``report``), and the suite starts a few hundred of them.

:func:`run` instead sends the command line to a *fork server*: one interpreter per test process,
started with the same environment, that has imported :mod:`dualspin.cli` and the libraries its
commands import (:data:`PRELOAD`) and then forks a child per command. The child is a process of its
own, as ``python -m dualspin.cli`` would be: its own stdin, stdout and stderr (files), working
folder, argv, signal dispositions, exit status (a signal's as a negative status), atexit handlers,
and nothing it does reaches the server or the next command. It differs from a fresh interpreter
only in what is done before the fork: the modules above are imported (the same modules a fresh
process imports, with the same environment), and numba's compiler is set up (a trivial function compiled: LLVM, the
typing and target registries, 0.4 s of a child's first compiled call). Nothing of the numba cache
is loaded in the server and no parallel function runs there (that starts the kernels' thread pool,
which is not fork-safe: a forked child then hangs in its first parallel region), so each child
loads the kernels it uses from the cache, as a fresh process does.

What needs a fresh interpreter starts one (``subprocess``) and does not use this: start-up time and
imports (``tests/test_startup.py``), signals sent to a running command, peak memory, a first
compilation into an empty numba cache. :func:`run` itself starts a fresh interpreter when the
environment differs from the server's (variables that a library reads when it is imported, such as
``NUMBA_CACHE_DIR``, would not take effect; ``PYTHONWARNINGS``, ``DUALSPIN_DEBUG`` and pytest's
``PYTEST_CURRENT_TEST`` may differ, the child applies them), and always with ``DUALSPIN_TEST_FRESH_PROCESS=1``.
"""

from __future__ import annotations

import atexit
import json
import locale
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# what the commands import between them (their lazy imports): imported once in the server
PRELOAD = ["numpy", "scipy.linalg", "scipy.optimize", "scipy.integrate", "scipy.signal", "scipy.stats",
           "pint", "numba", "control", "matplotlib", "matplotlib.pyplot", "tomllib",
           "dualspin", "dualspin.cli", "dualspin.analysis", "dualspin.sweep", "dualspin.montecarlo",
           "dualspin.simulate", "dualspin.design", "dualspin.report", "dualspin.plots", "dualspin.paper",
           "dualspin.sampled", "dualspin.tdmc", "dualspin.scenario", "dualspin.output", "dualspin.margins",
           "dualspin.core.kernels", "dualspin.core.nonlinear", "dualspin.core.floquet"]

_SERVER = r'''
import atexit, importlib, json, os, signal, sys, traceback
for name in json.loads(sys.argv[1]):
    try:
        importlib.import_module(name)
    except Exception:
        pass
from dualspin.cli import main
import numba
numba.njit(lambda x: x + 1)(1)     # numba's compiler set up (LLVM, typing, registries): no cache, no thread
import warnings
base_env, base_filters = dict(os.environ), list(warnings.filters)
ctl_in, ctl_out = sys.stdin.buffer, sys.stdout.buffer

def child(req):
    for fd, path, flags in ((0, req["stdin"], os.O_RDONLY),
                            (1, req["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC),
                            (2, req["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)):
        f = os.open(path, flags, 0o644)
        os.dup2(f, fd)
        os.close(f)
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    if req["env"].get("PYTHONWARNINGS") != base_env.get("PYTHONWARNINGS"):
        import warnings
        warnings.filters[:] = base_filters
        options = [o for o in req["env"].get("PYTHONWARNINGS", "").split(",") if o]
        sys.warnoptions[:] = options
        warnings._processoptions(options)
    sys.argv = [req["argv0"], *req["argv"]]
    try:
        code = main(req["argv"])
    except SystemExit as e:
        code = e.code
    except BaseException:
        traceback.print_exc()
        code = 1
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    try:
        atexit._run_exitfuncs()
    except BaseException:
        pass
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except BaseException:
            code = 120
    os._exit(code & 0xFF)

for line in ctl_in:
    req = json.loads(line)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        try:
            child(req)
        finally:
            os._exit(1)
    ctl_out.write((json.dumps({"pid": pid}) + "\n").encode())
    ctl_out.flush()
    _, status = os.waitpid(pid, 0)
    ctl_out.write((json.dumps({"status": os.waitstatus_to_exitcode(status)}) + "\n").encode())
    ctl_out.flush()
'''


class _Server:
    """The fork server of this process (:func:`run`), started on first use."""

    def __init__(self):
        self.env = dict(os.environ)
        self.proc = subprocess.Popen([sys.executable, "-c", _SERVER, json.dumps(PRELOAD)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=ROOT, env=self.env)
        self.folder = tempfile.mkdtemp(prefix="dualspin-forkcli-")
        self.lock = threading.Lock()
        self.count = 0

    def _line(self, timeout):
        out = self.proc.stdout
        ready, _, _ = select.select([out], [], [], timeout)
        if not ready:
            return None
        line = out.readline()
        if not line:
            raise RuntimeError("the fork server of tests/forkcli.py ended")
        return json.loads(line)

    def run(self, argv, cwd, env, stdin_text, timeout):
        with self.lock:
            self.count += 1
            base = os.path.join(self.folder, str(self.count))
            stdin = os.devnull
            if stdin_text is not None:
                stdin = base + ".in"
                Path(stdin).write_text(stdin_text)
            req = {"argv": argv, "cwd": str(cwd), "env": env, "stdin": stdin, "stdout": base + ".out", "stderr": base + ".err",
                   "argv0": str(ROOT / "src" / "dualspin" / "cli.py")}
            self.proc.stdin.write((json.dumps(req) + "\n").encode())
            self.proc.stdin.flush()
            pid = self._line(60)["pid"]
            done = self._line(timeout)
            timed_out = done is None
            if timed_out:
                os.kill(pid, signal.SIGKILL)
                done = self._line(60)
            enc = locale.getpreferredencoding(False)
            texts = []
            for path in (req["stdout"], req["stderr"]):
                with open(path, encoding=enc, errors="strict", newline=None) as f:
                    texts.append(f.read())
                os.unlink(path)
            if stdin_text is not None:
                os.unlink(stdin)
            args = [sys.executable, "-m", "dualspin.cli", *argv]
            if timed_out:
                raise subprocess.TimeoutExpired(args, timeout, output=texts[0], stderr=texts[1])
            return subprocess.CompletedProcess(args, done["status"], texts[0], texts[1])

    def close(self):
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except Exception:
            self.proc.kill()
        import shutil
        shutil.rmtree(self.folder, ignore_errors=True)


# variables read after start-up (the child sets them, and re-applies the warning filters of
# PYTHONWARNINGS as a fresh interpreter would); any other difference needs a fresh interpreter
RUNTIME_VARIABLES = {"PYTHONWARNINGS", "DUALSPIN_DEBUG", "PYTEST_CURRENT_TEST"}


def _same_start(env: dict, start: dict) -> bool:
    keys = (set(env) | set(start)) - RUNTIME_VARIABLES
    return all(env.get(k) == start.get(k) for k in keys)


_server: list = []


def _get(env: dict | None = None) -> _Server | None:
    """The running server; with ``env`` (this process's environment now) a new one when what a fresh
    interpreter would read at start-up has changed since the server started (a test that set a
    variable for the rest of the session)."""
    if _server and env is not None and not _same_start(env, _server[0].env):
        _server.pop().close()
    if not _server:
        _server.append(_Server())
    s = _server[0]
    return s if s.proc.poll() is None else None


atexit.register(lambda: _server and _server[0].close())


def run(args, *, cwd=None, env=None, input=None, timeout=300, check=False, fresh=False) -> subprocess.CompletedProcess:
    """``subprocess.run([sys.executable, "-m", "dualspin.cli", *args], capture_output=True, text=True,
    ...)`` by the fork server (module docstring): a CompletedProcess of the command's exit status,
    stdout and stderr; raises subprocess.TimeoutExpired after ``timeout`` s (the command killed), and
    with ``check`` CalledProcessError on a non-zero status. ``env`` (the whole environment, as for
    subprocess) other than this process's, ``fresh`` (a run whose wall time is checked), or
    ``DUALSPIN_TEST_FRESH_PROCESS=1`` runs a fresh interpreter instead."""
    args = [str(a) for a in args]
    env_now = dict(os.environ) if env is None else dict(env)
    server = None
    if not fresh and env_now.get("DUALSPIN_TEST_FRESH_PROCESS") != "1":
        server = _get(env_now if env is None else None)
    if server is None or not _same_start(env_now, server.env):
        p = subprocess.run([sys.executable, "-m", "dualspin.cli", *args], capture_output=True, text=True,
                           cwd=cwd, env=env, input=input, timeout=timeout)
    else:
        p = server.run(args, os.path.abspath(cwd or os.getcwd()), env_now, input, timeout)
    if check:
        p.check_returncode()
    return p
