"""Shared fixtures and builders for the dualspin test suite."""

from __future__ import annotations

import math
import os
import re

# The compiled kernels run on OpenMP threads (numba's "omp" layer), which by default spin while they
# wait. The suite runs several processes at once (xdist workers and the ``dualspin`` processes they
# start), each with a thread per core: spinning threads then take the cores from the working ones
# (two notch designs side by side took 13 s each instead of 4 s). Waiting threads sleep instead; set
# before anything loads OpenMP, and inherited by the workers and every subprocess. Results are the same.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# BLAS on one thread, as ``dualspin`` sets it for its own process (src/dualspin/cli.py): the tests that
# call the library in the worker processes run as the command does (a second BLAS thread took
# z_roots' 10 x 10 solves from 12 us to 3 ms each on this busy machine). Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import signal  # noqa: E402

# A suite started in the background by a non-interactive shell (``make test &``) inherits SIGINT
# ignored, and so would every process it starts (an ignored signal stays ignored across exec): the
# tests of Ctrl-C would then see a command that never hears it. A handler here (the interpreter's
# own) is reset to the default in each process started from now on, the xdist workers included.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import pytest  # noqa: E402

from dualspin import Controller, DualSpinVehicle, FlexMode, load_example

from . import forkcli

SLUG_FT2 = 1.3558179483314004           # kg m^2 per slug ft^2 (by definition of slug and ft)
FT_LBF = 1.3558179483314004             # N m per ft lbf
RPM = 2 * math.pi / 60                  # rad/s per rpm
DEG = math.pi / 180


@pytest.fixture(scope="session")
def despin():
    return load_example("paper_despin")


@pytest.fixture(scope="session")
def pointing():
    return load_example("paper_pointing")


@pytest.fixture(scope="session")
def pointing_no_notch():
    return load_example("paper_pointing_no_notch")


class CliRun:
    """One ``python -m dualspin.cli ARGV`` process: ``returncode``, ``stdout``, ``stderr`` (as
    ``subprocess.run`` gives them), its wall time ``seconds`` and ``out``, the folder ``{out}`` stood for."""

    def __init__(self, p, seconds: float, out):
        self.returncode, self.stdout, self.stderr = p.returncode, p.stdout, p.stderr
        self.args, self.seconds, self.out = p.args, seconds, out


@pytest.fixture(scope="session")
def shared_cli(tmp_path_factory):
    """``run(*argv, timeout=..., fresh=False)``: ``dualspin ARGV`` in a process of its own (cwd: the
    repository; forked by :mod:`tests.forkcli`, or with ``fresh`` a new interpreter: a run whose
    time is checked), run once for all the tests that check the same command (same argv): a
    :class:`CliRun`. ``{out}`` in an
    argument is replaced by a fresh folder of the run's own (``CliRun.out``). Tests that share a run
    carry the same ``xdist_group`` so that they meet on one worker; a test that checks the run's time
    is marked ``timing``, and so is every test that may start that run."""
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    runs: dict[tuple, CliRun] = {}

    def run(*argv, timeout: float = 300, fresh: bool = False) -> CliRun:
        argv = tuple(str(a) for a in argv)
        if argv not in runs:
            out = tmp_path_factory.mktemp("cli")
            args = [a.replace("{out}", str(out)) for a in argv]
            t0 = time.perf_counter()
            if fresh:
                p = subprocess.run([sys.executable, "-m", "dualspin.cli", *args], capture_output=True, text=True,
                                   timeout=timeout, cwd=root)
            else:
                p = forkcli.run(args, timeout=timeout, cwd=root)
            runs[argv] = CliRun(p, time.perf_counter() - t0, out)
        return runs[argv]

    return run


_PROGRESS_LINE = re.compile(r"(?m)^[^\n:]+: +[\d.]+ % \(\d+/\d+, [\d.]+ s\)\n")


def without_progress(stderr: str) -> str:
    """``stderr`` without its progress lines (``NAME: 12.5 % (k/n, 1.2 s)``, written to a pipe after
    1 s of a long run: how many there are depends on the machine's load, the rest does not)."""
    return _PROGRESS_LINE.sub("", stderr)


def cpu_seconds(pid: int) -> float:
    """User and system CPU time of the process ``pid`` (all its threads), from /proc: the work it
    has done, the same on a busy machine as on an idle one."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


_PEAK_PARENT = ("import json, resource, subprocess, sys; p = subprocess.run(json.loads(sys.argv[1]), "
                "capture_output=True, text=True); print(json.dumps([p.returncode, p.stdout, p.stderr, "
                "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss]))")


def run_with_peak(*argv, timeout: float = 600):
    """``dualspin ARGV`` in a fresh interpreter under a small parent of its own, whose RUSAGE_CHILDREN
    is the command's alone: (return code, stdout, stderr, peak RSS in kB)."""
    import json
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "dualspin.cli", *map(str, argv)]
    r = subprocess.run([sys.executable, "-c", _PEAK_PARENT, json.dumps(cmd)], capture_output=True, text=True,
                       timeout=timeout, check=True)
    return tuple(json.loads(r.stdout))


def example1_vehicle(**kw) -> DualSpinVehicle:
    """The paper's example-1 vehicle in SI, built by hand (not from the TOML)."""
    p = dict(Ixx=1000 * SLUG_FT2, Iyy=1000 * SLUG_FT2, Izz_payload=100 * SLUG_FT2,
             Izz_rotor=200 * SLUG_FT2, Ixz_payload=30 * SLUG_FT2, spin_rate=70 * RPM)
    p.update(kw)
    return DualSpinVehicle(**p)


def example1_controller(gain_scale: float = 1.0, delay: float = 0.0) -> Controller:
    """Fig. 5: Kp (1 + 3 s)(1 + 0.1/s) 5^2/(s^2+7s+25) 8^2/(s^2+6.4s+64), built by hand."""
    stages = [{"type": "lead", "tau": 3.0}, {"type": "integral", "omega": 0.1},
              {"type": "lowpass2", "omega": 5.0, "zeta": 0.7},
              {"type": "lowpass2", "omega": 8.0, "zeta": 0.4}]
    if delay:
        stages.append({"type": "delay", "time": delay})
    return Controller.from_stages(gain_scale * 0.6 * FT_LBF / DEG, stages)


def pointing_vehicle(zeta=0.0, frequency=15.547, delta2=4.55) -> DualSpinVehicle:
    return DualSpinVehicle(Izz_payload=35 * SLUG_FT2,
                           flex_modes=(FlexMode(frequency, delta2 * SLUG_FT2, zeta),))


# --- running the suite in parallel (``make test``: pytest-xdist, ``-n auto --dist loadgroup``) ---------
#
# * Scheduling: the tests of one module go to one worker (an ``xdist_group`` named after the module is
#   added to every test that has none), so that module-scoped fixtures (a CLI run checked by several
#   tests, a simulation, a Sphinx build) are computed once; a test marked ``slow`` is a unit of its
#   own, so that it runs beside its module's other tests. The units are sent longest first: by the
#   durations of the last runs (``.pytest_cache``, written at the end of each run), else ``slow``
#   before the rest and bigger modules before smaller ones; the units with a ``timing`` test last
#   (it waits for the other worker's running test: at the end of the run, a short one).
# * ``timing``: a test whose check depends on the machine's load runs alone: a wall-time bound near
#   the run's own time (``reproduce`` under 5 s), a signal sent a fixed time into a run. A check made
#   load-free is not marked: peak memory read after a given CPU time of the command (not after so many
#   seconds), a bound many times the run's time, a CPU-time bound, stderr read without its progress
#   lines (``without_progress``). Every other test holds a shared lock while it runs (setup, call
#   and teardown), a timing test the exclusive one (behind a turnstile, so that it is not starved),
#   so nothing of this run runs beside it and its figure means what it meant in a serial run.
# * The numba cache is filled before the workers start (``_warm_numba_cache``).
# * A test of the command line runs ``dualspin ARGV`` as a process of its own forked from a
#   pre-imported interpreter (:mod:`tests.forkcli`, one per worker): a fresh interpreter where the
#   test checks what a fresh one does (start-up, wall time, memory, signals, a first compilation).
# * Checked for xdist: every test writes under its own ``tmp_path`` (the README's and the shared runs'
#   outputs too), no test binds a fixed port (the Dask tests start LocalClusters on free ports and
#   try closed ones), hypothesis' example database (``.hypothesis/``, the fuzz tests use none) is
#   safe for several processes, and each worker has its own RUSAGE_CHILDREN (its own children).
# * Without xdist (``pytest tests/test_fuzz.py``) none of this applies: one process, collection order.

import fcntl  # noqa: E402
import tempfile  # noqa: E402

_DURATIONS_KEY = "dualspin/durations"
_SLOW_GUESS_S = 60.0            # a slow test never seen before: schedule it early
_TEST_GUESS_S = 0.5             # any other test never seen before


def _worker_input(config):
    return getattr(config, "workerinput", None)


class _XdistController:
    """Hooks of the xdist controller: hand the workers the durations of the last runs and the folder
    of this run's locks (removed at the end)."""

    def __init__(self, durations):
        self.durations = durations
        self.locks = tempfile.mkdtemp(prefix="dualspin-pytest-locks-")

    def pytest_configure_node(self, node):
        node.workerinput["dualspin_durations"] = self.durations
        node.workerinput["dualspin_locks"] = self.locks

    def pytest_unconfigure(self, config):
        import shutil
        shutil.rmtree(self.locks, ignore_errors=True)


# Before the workers start, the controller runs these commands in one process so that numba's
# on-disk cache holds every compiled kernel: in a fresh clone each worker, and each ``dualspin``
# process of the first minute, would otherwise compile them again (about 20 s each, at once). With a
# warm cache (numba's own index says so) it costs one import. A failure here is ignored: the tests
# report it.
_WARM_UP = [
    ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:300",
     "--vary", "vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:300", "--exact", "--csv", "{tmp}/w.csv"],
    ["sweep", "paper_pointing", "--vary", "flex_modes.0.frequency=5Hz:60Hz:300",
     "--vary", "controller.gain=40ft*lbf/deg:120ft*lbf/deg:300", "--exact"],
    ["simulate", "paper_despin", "--model", "nonlinear", "--duration", "20"],
    ["montecarlo", "paper_despin", "--samples", "100000", "--disperse", "vehicle.Ixz_payload=normal(30,3) slug*ft**2"],
]
_WARM_CODE = ("import json, sys\nfrom dualspin.core import kernels, nonlinear\n"
              "if kernels.is_cached() and nonlinear.is_cached():\n    sys.exit(0)\n"
              "from dualspin.cli import main\n"
              "for argv in json.loads(sys.argv[1]):\n    main(argv)\n")


def _warm_numba_cache():
    import json
    import subprocess
    import sys

    with tempfile.TemporaryDirectory() as tmp:
        argvs = [[a.replace("{tmp}", tmp) for a in argv] for argv in _WARM_UP]
        p = subprocess.Popen([sys.executable, "-c", _WARM_CODE, json.dumps(argvs)], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=dict(os.environ, PYTHONWARNINGS="ignore"))
        try:
            p.wait(timeout=600)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def pytest_configure(config):
    config._dualspin_durations = {}
    config._dualspin_locks = None
    wi = _worker_input(config)
    workers = getattr(config.option, "numprocesses", None) or 0
    if wi is None and workers and config.pluginmanager.hasplugin("xdist"):
        cache = getattr(config, "cache", None)
        config.pluginmanager.register(_XdistController(cache.get(_DURATIONS_KEY, {}) if cache else {}),
                                      "dualspin-xdist-controller")
        if workers > 1 and not config.option.collectonly and not os.environ.get("NUMBA_DISABLE_JIT"):
            _warm_numba_cache()
    if wi is not None and wi.get("dualspin_locks"):
        folder = wi["dualspin_locks"]
        config._dualspin_locks = (open(os.path.join(folder, "turnstile"), "a+"),
                                  open(os.path.join(folder, "lock"), "a+"))


def _group(item) -> str | None:
    mark = item.get_closest_marker("xdist_group")
    if mark is None:
        return None
    return str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(session, config, items):
    wi = _worker_input(config)
    if wi is None:
        return
    for item in items:
        if _group(item) is None and item.get_closest_marker("slow") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
    # longest units first, those with a timing test last (it waits for the other worker's test to end:
    # at the end that is a short one); the order within a unit is kept (its module fixtures stay contiguous)
    known = wi.get("dualspin_durations") or {}
    cost, first, timed = {}, {}, set()
    for i, item in enumerate(items):
        unit = _group(item) or item.nodeid
        guess = _SLOW_GUESS_S if item.get_closest_marker("slow") else _TEST_GUESS_S
        cost[unit] = cost.get(unit, 0.0) + float(known.get(item.nodeid, guess))
        first.setdefault(unit, i)
        if item.get_closest_marker("timing"):
            timed.add(unit)
    order = {id(item): (unit in timed, -cost[unit], first[unit], i)
             for i, item in enumerate(items) for unit in [_group(item) or item.nodeid]}
    items.sort(key=lambda item: order[id(item)])


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    locks = item.config._dualspin_locks
    if locks is None:
        yield
        return
    turnstile, lock = locks
    alone = item.get_closest_marker("timing") is not None
    fcntl.flock(turnstile, fcntl.LOCK_EX)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
    finally:
        if not alone:
            fcntl.flock(turnstile, fcntl.LOCK_UN)
    try:
        yield
    finally:
        fcntl.flock(lock, fcntl.LOCK_UN)
        if alone:
            fcntl.flock(turnstile, fcntl.LOCK_UN)


def pytest_runtest_logreport(report):
    # on the controller (or a serial run): the time each test took, setup + call + teardown
    config = _CONFIG[0]
    if config is not None and _worker_input(config) is None:
        d = config._dualspin_durations
        d[report.nodeid] = d.get(report.nodeid, 0.0) + report.duration


_CONFIG = [None]


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    _CONFIG[0] = session.config


def pytest_sessionfinish(session, exitstatus):
    config = session.config
    cache = getattr(config, "cache", None)
    if cache is None or _worker_input(config) is not None or not config._dualspin_durations:
        return
    known = cache.get(_DURATIONS_KEY, {})
    known.update({k: round(v, 3) for k, v in config._dualspin_durations.items()})
    cache.set(_DURATIONS_KEY, known)
