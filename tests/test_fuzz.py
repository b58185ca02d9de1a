"""The project's fuzz suite: generated configurations and command lines never crash dualspin.

Every generated input must end in one of two ways:

* exit 0, and with ``--json`` a strict JSON document (no NaN or Infinity tokens);
* exit 2 with exactly one line on stderr, ``dualspin: error: KEY: message``, naming the key
  (a dotted configuration key, or the option) — never a traceback, never exit 1 (an internal
  error), never a hang (each command runs under an alarm).

Configurations start from a valid vehicle (the paper's examples or a generated physical vehicle of
:mod:`tests.vehicles`) and receive 1-4 hostile edits: values at and beyond the representable
ranges, NaN and infinities, wrong types, units of the wrong dimension, power towers and long
strings, deleted and unknown keys, random stages, modes and tables. Command lines mix valid and
malformed options of every command, with small workloads where they are valid.

The default run uses a fixed seed and a small budget (``FUZZ_CONFIGS`` / ``FUZZ_ARGV``); the run
marked ``slow`` covers 2,000 configurations and 300 command lines (``pytest -m slow
tests/test_fuzz.py``). Both are part of the README's test command.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import os
import re
import signal

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

import dualspin
from dualspin.cli import main
from dualspin.config import to_toml

from .vehicles import damper_config, random_config

FUZZ_CONFIGS, FUZZ_ARGV = 120, 40           # default run
SLOW_CONFIGS, SLOW_ARGV = 2000, 300         # the slow run
ALARM_S = 60                                # a command that runs longer is a hang

EXAMPLES = ["paper_despin", "paper_pointing", "paper_pointing_no_notch"]


def _base(i: int) -> dict:
    if i < len(EXAMPLES):
        return copy.deepcopy(dualspin.load_example(EXAMPLES[i]).raw)
    if i < len(EXAMPLES) + 3:
        return damper_config(i - len(EXAMPLES))
    return random_config(i)


NUMBERS = st.sampled_from([0, -1, 1, 0.5, 1e-300, 5e-324, 1e300, 1e308, -1e308, 2**63, 10**400 // 10**300,
                           float("nan"), float("inf"), -float("inf"), 1e-12, 3.0, 100.0, 1e6])
STRINGS = st.sampled_from([
    "", " ", "abc", "1", "-5 rpm", "70 rpm", "10 Hz", "0 Hz", "1e308 rpm", "1e-320 s", "nan rpm", "inf s",
    "30 slug*ft**2", "-30 slug*ft**2", "3 m", "2 kg", "0.012 deg", "5 %", "150 %", "1e400 rpm",
    "2**2**2**2**2 rpm", "10**400 rpm", "9**9**9 rpm", "((((1)))) s", "1 / 0 s", "1 rpm rpm",
    "x" * 5000, "1" * 300 + " rpm", "$\\frac{$", "<script>", "1 dimensionless", "3 rad/s/s",
    "0.1 ft*lbf/deg", "1e308 ft*lbf/deg", "10 s", "-10 s", "1e300 s", "0.004 s", "0.7"])
VALUES = st.one_of(NUMBERS, STRINGS, st.booleans(), st.builds(list), st.builds(dict), st.builds(lambda: [1, 2]),
                   st.builds(lambda: {"a": 1}),
                   st.sampled_from([(1.0, 0.0, 100.0), (1.0, 0.0), (0.0,), (1e308, 1.0), (1.0, 2.0, 1.0)]).map(list), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True))
STAGE_TYPES = ["lead", "leadlag", "integral", "lowpass1", "lowpass2", "biquad", "delay", "tf", "notch", "x"]
STAGE_KEYS = ["tau", "omega", "zeta", "omega_num", "zeta_num", "omega_den", "zeta_den", "time", "tau1", "tau2",
              "num", "den"]
TOP_KEYS = {"vehicle": ["Ixx", "Iyy", "Izz_payload", "Izz_rotor", "Ixz_payload", "spin_rate", "mass"],
            "controller": ["gain", "stages", "sample_time", "compute_delay", "prewarp"],
            "passive": ["time_constant"],
            "damper": ["mass", "position", "axis", "stiffness", "damping", "frequency"]}


FACTORS = st.sampled_from([0.0, 1e-6, 0.01, 0.1, 0.5, 0.9, 0.999, 1.0, 1.001, 1.1, 2.0, 10.0, 100.0, 1e6, -1.0])


def _scaled(value, factor):
    """A number, or the number of a quantity string, times ``factor`` (None if it has none)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return value * factor
    if isinstance(value, str):
        m = re.match(r"^\s*([-+0-9.eE]+)(.*)$", value)
        if m:
            try:
                return f"{float(m.group(1)) * factor!r}{m.group(2)}"
            except ValueError:
                return None
    return None


def _numeric_leaves(cfg, path=()):
    """Every (container, key) holding a number or a quantity string."""
    items = cfg.items() if isinstance(cfg, dict) else enumerate(cfg) if isinstance(cfg, list) else []
    for k, v in items:
        if isinstance(v, (dict, list)):
            yield from _numeric_leaves(v, path + (k,))
        elif _scaled(v, 1.0) is not None:
            yield cfg, k


@st.composite
def configs(draw):
    cfg = _base(draw(st.integers(0, 60)))
    for _ in range(draw(st.integers(1, 4))):
        what = draw(st.integers(0, 9))
        if draw(st.booleans()):      # a plausible edit: scale one number (valid values near the edges)
            leaves = list(_numeric_leaves(cfg))
            if leaves:
                box, k = draw(st.sampled_from(leaves))
                box[k] = _scaled(box[k], draw(FACTORS))
                continue
        table = draw(st.sampled_from(list(TOP_KEYS) + ["flex_modes", "name", "extra"]))
        if table == "flex_modes":
            modes = cfg.get("flex_modes")
            if not isinstance(modes, list):
                modes = cfg["flex_modes"] = []
            if what < 3 or not modes:
                modes.append({k: draw(VALUES) for k in draw(st.sets(st.sampled_from(
                    ["frequency", "effective_inertia", "zeta", "bogus"]), max_size=4))})
            elif what < 5:
                modes.extend(copy.deepcopy(modes[0]) for _ in range(draw(st.integers(1, 3))))  # repeated modes
            else:
                m = draw(st.sampled_from(modes))
                if isinstance(m, dict):
                    m[draw(st.sampled_from(["frequency", "effective_inertia", "zeta"]))] = draw(VALUES)
            if what == 9:
                cfg["flex_modes"] = draw(VALUES)
        elif table in ("name", "extra"):
            cfg[table] = draw(VALUES)
        else:
            t = cfg.get(table)
            if not isinstance(t, dict) or what == 0:
                cfg[table] = t = {} if what else draw(VALUES)
                if not isinstance(t, dict):
                    continue
            key = draw(st.sampled_from(TOP_KEYS[table] + ["bogus_key"]))
            if what == 1:
                t.pop(key, None)
            elif key == "stages" and what < 7:
                t["stages"] = [{"type": draw(st.sampled_from(STAGE_TYPES)),
                                **{k: draw(VALUES) for k in draw(st.sets(st.sampled_from(STAGE_KEYS), max_size=3))}}
                               for _ in range(draw(st.integers(0, 18)))]
            elif key in ("position", "axis"):
                t[key] = draw(st.lists(VALUES, max_size=4))
            else:
                t[key] = draw(VALUES)
    return copy.deepcopy(cfg)


def _run(argv: list[str]) -> tuple[int, str, str]:
    """``dualspin argv`` in this process, under an alarm; (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()

    def alarm(signum, frame):
        raise TimeoutError(f"dualspin {' '.join(argv)[:200]} ran longer than {ALARM_S} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(ALARM_S)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(argv)
            except SystemExit as e:          # argparse's own usage errors
                rc = e.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return rc, out.getvalue(), err.getvalue()


PROGRESS = re.compile(r"^\w+: +\d+\.\d %|^dualspin: warning: ")
KEYLIKE = re.compile(r"^dualspin( \w+)?: error: (unrecognized arguments: --|argument [\w/-]+: |--[\w-]+[ :]|-o[ :]|[A-Za-z_]\w*(\.\w+)*: |CONFIG: |\S+\.\w+: |'?/)")


def _strict(text: str):
    def bad(x):
        raise ValueError(f"non-strict JSON constant {x}")
    return json.loads(text, parse_constant=bad)


def check_outcome(argv, rc, out, err):
    """The contract of the module docstring."""
    assert "Traceback" not in err and "Traceback" not in out, (argv, err[-2000:])
    lines = [x for x in err.splitlines() if not PROGRESS.match(x)]
    if rc == 0:
        if "--json" in argv:
            _strict(out)
        assert not any(": error:" in x for x in lines), (argv, err)
        assert not [x for x in lines if "Warning" in x], (argv, err)          # no numerical warning leaks
        return
    assert rc == 2, (argv, rc, err[-2000:])
    assert len(lines) == 1, (argv, err)
    names_file = any(a in lines[0] for a in argv if a and ("/" in a or a.endswith(".toml")))
    assert KEYLIKE.match(lines[0]) or names_file, (argv, lines[0])
    assert len(lines[0]) < 1000, (argv, lines[0])          # a long input is quoted short


_counter = iter(range(10**9))


def _config_case(tmp_path, cfg):
    f = tmp_path / f"fuzz{next(_counter)}.toml"
    try:
        text = to_toml(cfg)
    except Exception:                  # a structure TOML cannot hold: write it as JSON-ish TOML text
        text = json.dumps(cfg)
    f.write_text(text)
    argv = ["analyze", str(f), "--json"]
    check_outcome(argv, *_run(argv))


SPINS = ["vehicle.spin_rate=20rpm:120rpm:7", "vehicle.spin_rate=20rpm:120rpm:1", "vehicle.spin_rate=a:b:c",
         "vehicle.spin_rate=20rpm:1e308rpm:5", "vehicle.spin_rate=9**9**9rpm:1rpm:3", "vehicle.nope=1:2:3",
         "controller.gain=0.1:1:5:log", "controller.gain=-1:1:5:log", "flex_modes.0.frequency=5Hz:60Hz:9",
         "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:4", "=", "vehicle.spin_rate=1:2:3:cubic",
         "controller.stages.0.tau=1s:5s:6", "vehicle.spin_rate=20rpm:120rpm:-5", "passive.time_constant=1:2:3"]
DISPS = ["vehicle.Ixz_payload=normal(30,3) slug*ft**2", "controller.gain=uniform(0.1,1) ft*lbf/deg",
         "vehicle.spin_rate=normal(70rpm,-1rpm)", "vehicle.spin_rate=uniform(2,1) rpm", "x=normal(1,1)",
         "vehicle.Ixz_payload=uniform(-1e308,1e308) slug*ft**2", "vehicle.spin_rate=normal(nan,1)",
         "vehicle.spin_rate=gamma(1,2)", "flex_modes.0.zeta=uniform(0,0.02)"]
INTS = ["1", "0", "-1", "2", "7", "50", "abc", "1e3", "10**400", "", "3.5", "99999999999999999999999"]
FLOATS = ["1e-3", "0", "-1", "nan", "inf", "1e308", "0.01 rad/s", "5 s", "abc", "1e-12", "30", "1 min"]
PATHS = ["{tmp}/o.csv", "{tmp}/o.png", "{tmp}/o.txt", "{tmp}", "/", "/proc/x.csv", "/dev/null", "",
         "{tmp}/d/o.svg", "{tmp}/o.pdf", "{tmp}/$\\frac{{$.png"]
CONSTRAINTS = ["phase_margin>=30deg", "gain_margin>=..", "gain_margin>=e", "gain_margin>=-", "crossover<=x",
               "bogus>=1", "phase_margin>=1000deg", ">=", "gain_margin>=6dB"]


@st.composite
def command_lines(draw, tmp):
    config = draw(st.sampled_from(EXAMPLES + [f"{tmp}/missing.toml", f"{tmp}", "nope"]))
    cmd = draw(st.sampled_from(["analyze", "sweep", "montecarlo", "simulate", "tune", "notch", "report",
                                "reproduce", "bogus"]))
    path = lambda: draw(st.sampled_from(PATHS)).format(tmp=tmp)  # noqa: E731
    argv = [cmd] if cmd == "reproduce" else [cmd, config]
    opts = []
    if cmd == "analyze":
        opts += draw(st.sampled_from([[], ["--json"], ["--bogus"]]))
    elif cmd == "sweep":
        opts += ["--vary", draw(st.sampled_from(SPINS))]
        for o in draw(st.sets(st.sampled_from(["--exact", "--json", "--csv", "--plot", "--chunk", "--workers",
                                               "--y"]), max_size=4)):
            opts += [o] if o in ("--exact", "--json") else [o, path() if o in ("--csv", "--plot") else
                                                            draw(st.sampled_from(INTS + ["nutation.tau_exact_s"]))]
    elif cmd == "montecarlo":
        opts += ["--samples", draw(st.sampled_from(INTS[:6] + INTS[6:])), "--disperse", draw(st.sampled_from(DISPS))]
        for o in draw(st.sets(st.sampled_from(["--seed", "--closed-form", "--json", "--chunk", "--workers"]),
                              max_size=3)):
            opts += [o] if o in ("--closed-form", "--json") else [o, draw(st.sampled_from(INTS))]
    elif cmd == "simulate":
        opts += ["--duration", draw(st.sampled_from(["5", "10 s", "0", "-1", "nan", "1e308", "abc", "0.5 min"]))]
        for o in draw(st.sets(st.sampled_from(["--model", "--nutation-rate", "--mode-amplitude", "--open-loop",
                                               "--rtol", "--atol", "--json", "--csv", "--plot"]), max_size=4)):
            if o in ("--open-loop", "--json"):
                opts += [o]
            elif o == "--model":
                opts += [o, draw(st.sampled_from(["linear", "nonlinear", "exact"]))]
            elif o in ("--csv", "--plot"):
                opts += [o, path()]
            else:
                opts += [o, draw(st.sampled_from(FLOATS))]
    elif cmd == "tune":          # the error paths only: a valid tune is a minute of optimisation
        opts += ["--free", draw(st.sampled_from(["controller.gain=a:b", "nope=1:2", "controller.gain=2:1",
                                                 "controller.gain=-1:1"])),
                 "--constraint", draw(st.sampled_from(CONSTRAINTS))]
    elif cmd == "notch":
        opts += ["--band", draw(st.sampled_from(["0Hz:10Hz", "30Hz:10Hz", "a:b", "10Hz", "-1Hz:2Hz"]))]
        opts += draw(st.sampled_from([[], ["--mode", "7"], ["--mode", "x"], ["--constraint", "gain_margin>=.."]]))
    elif cmd == "report":
        opts += ["-o", draw(st.sampled_from(["{tmp}", "/proc/x.html", "{tmp}/nodir/r.html", ""])).format(tmp=tmp)]
        opts += draw(st.sampled_from([[], ["--locus", "nope"], ["--model", "quantum"]]))
    elif cmd == "reproduce":
        opts += draw(st.sampled_from([["--out", "/proc/x"], ["--out", "/"], ["--bogus"], ["--out", ""]]))
    return argv + opts


def _argv_case(argv):
    rc, out, err = _run(argv)
    if err.startswith("usage:"):
        # argparse's own errors: a usage line then one error line, status 2
        assert rc == 2 and err.rstrip().splitlines()[-1].startswith("dualspin"), (argv, err)
        return
    check_outcome(argv, rc, out, err)


FUZZ_SETTINGS = dict(deadline=None, derandomize=False, suppress_health_check=list(HealthCheck),
                     database=None)


@seed(20261214)
@settings(max_examples=FUZZ_CONFIGS, **FUZZ_SETTINGS)
@given(cfg=configs())
def test_fuzz_configurations(tmp_path_factory, cfg):
    _config_case(tmp_path_factory.mktemp("fz", numbered=True), cfg)


@pytest.mark.slow
@seed(7)
@settings(max_examples=SLOW_CONFIGS, **FUZZ_SETTINGS)
@given(cfg=configs())
def test_fuzz_configurations_long(tmp_path_factory, cfg):
    _config_case(tmp_path_factory.mktemp("fzl", numbered=True), cfg)


def _argv_test(tmp_path_factory, data):
    tmp = str(tmp_path_factory.mktemp("fa", numbered=True))
    cwd = os.getcwd()
    os.chdir(tmp)                    # reproduce and friends write beside themselves only in here
    try:
        _argv_case(data.draw(command_lines(tmp)))
    finally:
        os.chdir(cwd)


@seed(20261214)
@settings(max_examples=FUZZ_ARGV, **FUZZ_SETTINGS)
@given(data=st.data())
def test_fuzz_command_lines(tmp_path_factory, data):
    _argv_test(tmp_path_factory, data)


@pytest.mark.slow
@seed(11)
@settings(max_examples=SLOW_ARGV, **FUZZ_SETTINGS)
@given(data=st.data())
def test_fuzz_command_lines_long(tmp_path_factory, data):
    _argv_test(tmp_path_factory, data)
