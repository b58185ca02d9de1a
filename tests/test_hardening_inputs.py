"""Hardened inputs (issue 10, input part): no input makes dualspin crash, hang or lie.

Every case must end in exit status 2 with exactly one line on stderr that names the
key or option: no traceback, never "internal error" (exit 1), nothing that runs for
minutes. Ranges are the one table ``dualspin.units.KINDS`` (docs/reference.md,
"Representable ranges"). Cases that used to hang run in a subprocess with a timeout.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

from dualspin.cli import main
from dualspin.config import design_from_dict, load
from dualspin.errors import ConfigError
from dualspin.units import KINDS, MAX_QUANTITY_CHARS, MAX_STAGES, cli_quantity, parse_quantity

from . import forkcli
from .conftest import cpu_seconds

DATA = resources.files("dualspin") / "data"
DESPIN = (DATA / "paper_despin.toml").read_text(encoding="utf-8")
POINTING = (DATA / "paper_pointing.toml").read_text(encoding="utf-8")
LEAD = '{ type = "lead", tau = "3 s" },'
TIMEOUT = 60          # s; the bounded cases take well under a second


def mutate(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in the base config"
    return text.replace(old, new)


def names_key(line: str, key: str) -> bool:
    return re.search(rf"(?<![\w.]){re.escape(key)}(?![\w.])", line) is not None


def run(argv, capsys):
    """``main(argv)`` -> (status, stdout, stderr); argparse errors exit through SystemExit."""
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err: str, key: str, *parts: str) -> str:
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    line = lines[0]
    assert "Traceback" not in err and "internal error" not in line, line
    assert names_key(line, key), f"{key!r} not named in {line!r}"
    for p in parts:
        assert p in line, f"{p!r} not in {line!r}"
    return line


def run_subprocess(argv, cwd) -> tuple[int, str]:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    try:
        p = forkcli.run(argv, timeout=TIMEOUT, cwd=cwd, env=env)
    except subprocess.TimeoutExpired:
        pytest.fail(f"dualspin {' '.join(argv)[:80]} did not finish in {TIMEOUT} s")
    return p.returncode, p.stderr


def write(tmp_path: Path, text: str) -> str:
    f = tmp_path / "bad.toml"
    f.write_text(text, encoding="utf-8")
    return str(f)


# ---------------------------------------------------------------- 1. quantity strings

@pytest.mark.parametrize("value", ["2**2**2**2**2 rpm", "10**10**10 rpm", "9**9**9rpm", "9^9^9 rpm",
                                   "((9**99)**99)**99 rpm", "9⁹⁹⁹⁹⁹⁹⁹⁹ rpm", "9**99999999 rpm"])
def test_power_towers_are_refused_without_hanging(tmp_path, value):
    f = write(tmp_path, mutate(DESPIN, 'spin_rate = "70 rpm"', f'spin_rate = "{value}"'))
    rc, err = run_subprocess(["analyze", f], tmp_path)
    assert_one_line_error(rc, err, "vehicle.spin_rate")
    assert "power" in err or "exponent" in err


def test_power_tower_on_the_command_line_is_refused(tmp_path):
    rc, err = run_subprocess(["sweep", "paper_despin", "--vary", "vehicle.spin_rate=10**10**10rpm:120rpm:3"],
                             tmp_path)
    assert_one_line_error(rc, err, "vehicle.spin_rate", "chained powers")


@pytest.mark.parametrize("value", ["10**400 rpm", "(10**99)*(10**99)*(10**99)*(10**99) rpm", "1e400 rpm"])
def test_overflowing_quantity_is_a_clean_error(tmp_path, capsys, value):
    f = write(tmp_path, mutate(DESPIN, 'spin_rate = "70 rpm"', f'spin_rate = "{value}"'))
    rc, _, err = run(["analyze", f], capsys)
    assert_one_line_error(rc, err, "vehicle.spin_rate")


def test_long_quantity_is_refused_before_pint_and_quoted_short(tmp_path):
    long = "1" * 100_000 + " rpm"
    f = write(tmp_path, mutate(DESPIN, 'spin_rate = "70 rpm"', f'spin_rate = "{long}"'))
    rc, err = run_subprocess(["analyze", f], tmp_path)
    line = assert_one_line_error(rc, err, "vehicle.spin_rate", f"at most {MAX_QUANTITY_CHARS} characters")
    assert len(line) < 400                     # a short prefix, not the 100 kB string


def test_complex_quantity_is_refused():
    with pytest.raises(ConfigError, match="too complex"):
        parse_quantity("*".join(["1"] * 60) + " s", "t", "time")
    with pytest.raises(ConfigError, match="too long"):
        cli_quantity("1" * 300, "--duration", "time")


def test_dimensionless_key_refuses_units_pint_calls_dimensionless(tmp_path, capsys):
    f = write(tmp_path, mutate(POINTING, "zeta = 0.0 ", 'zeta = "0.012 deg" '))
    rc, _, err = run(["analyze", f], capsys)
    assert_one_line_error(rc, err, "flex_modes.0.zeta", "deg")
    for bad in ("0.1 rad", "1 rpm*s", "3 turn"):
        with pytest.raises(ConfigError, match="plain number"):
            parse_quantity(bad, "zeta", "dimensionless")


def test_dimensionless_key_accepts_percent_and_plain_numbers():
    import tomllib

    raw = tomllib.loads(mutate(POINTING, "zeta = 0.0 ", 'zeta = "1.2 %" '))
    assert design_from_dict(raw).vehicle.flex_modes[0].zeta == pytest.approx(0.012)
    assert parse_quantity("0.5", "zeta", "dimensionless") == 0.5
    assert parse_quantity("1.2 percent", "zeta", "dimensionless") == pytest.approx(0.012)


# ---------------------------------------------------------------- 2. representable ranges

STAGES_200 = " ".join(['{ type = "lowpass1", omega = "50 rad/s" },'] * 200)

RANGE_CASES = [
    ("gain-1e308", DESPIN, ('gain = "0.6 ft*lbf/deg"', "gain = 1e308"), "controller.gain"),
    ("spin-5e-324", DESPIN, ('spin_rate = "70 rpm"', "spin_rate = 5e-324"), "vehicle.spin_rate"),
    ("Ixz-1e308", DESPIN, ('Ixz_payload = "30 slug*ft**2"', "Ixz_payload = 1e308"), "vehicle.Ixz_payload"),
    ("delay-1e300", DESPIN, (LEAD, LEAD + ' { type = "delay", time = 1e300 },'), "controller.stages.1.time"),
    ("delay-1e300-string", DESPIN, (LEAD, LEAD + ' { type = "delay", time = "1e300 s" },'),
     "controller.stages.1.time"),
    ("200-lowpass1", DESPIN, (LEAD, LEAD + " " + STAGES_200), "controller.stages"),
    ("frequency-1e300", POINTING, ('frequency = "15.547 Hz"', 'frequency = "1e300 Hz"'),
     "flex_modes.0.frequency"),
]


@pytest.mark.parametrize("base,edit,key", [c[1:] for c in RANGE_CASES], ids=[c[0] for c in RANGE_CASES])
def test_out_of_range_configuration_values(tmp_path, capsys, base, edit, key):
    rc, out, err = run(["analyze", write(tmp_path, mutate(base, *edit))], capsys)
    line = assert_one_line_error(rc, err, key)
    assert ("representable range" in line) or ("at most" in line), line
    assert out == ""


def test_range_limits_themselves_load(tmp_path):
    """The stated ends of the ranges are accepted (the range is not off by one)."""
    import tomllib

    for old, new in [('gain = "0.6 ft*lbf/deg"', "gain = 1e12"), ('spin_rate = "70 rpm"', "spin_rate = 1e-9"),
                     ('spin_rate = "70 rpm"', "spin_rate = 1e8")]:
        design_from_dict(tomllib.loads(mutate(DESPIN, old, new)))
    stages = " ".join(['{ type = "lowpass1", omega = "50 rad/s" },'] * 12)     # 4 + 12 = MAX_STAGES
    d = design_from_dict(tomllib.loads(mutate(DESPIN, LEAD, LEAD + " " + stages)))
    assert len(d.controller.stages) == MAX_STAGES


def test_disperse_of_huge_uniform_range(capsys):
    rc, _, err = run(["montecarlo", "paper_despin", "--samples", "10",
                      "--disperse", "vehicle.Ixz_payload=uniform(-1e308,1e308)"], capsys)
    assert_one_line_error(rc, err, "vehicle.Ixz_payload", "representable range")


def test_sweep_to_huge_spin_rate(capsys):
    rc, out, err = run(["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:1e308:3"], capsys)
    assert_one_line_error(rc, err, "vehicle.spin_rate", "representable range")
    assert out == ""


def test_free_range_in_file_unit_is_checked(capsys):
    rc, _, err = run(["tune", "paper_despin", "--free", "controller.gain=0.1:1e300", "--maxiter", "1"], capsys)
    assert_one_line_error(rc, err, "controller.gain", "representable range")


def test_ranges_are_one_table_and_documented():
    doc = (Path(__file__).parents[1] / "docs" / "reference.md").read_text(encoding="utf-8")
    assert "### Representable ranges" in doc
    section = doc.split("### Representable ranges", 1)[1].split("\n## ", 1)[0]
    for kind, k in KINDS.items():
        row = next((ln for ln in section.splitlines() if ln.startswith(f"| {kind} |")), None)
        assert row is not None, f"kind {kind} missing from the ranges table"
        m = re.search(r"\| ([0-9.e+-]+) to ([0-9.e+-]+) [^|]*\|$", row)
        assert m and (float(m.group(1)), float(m.group(2))) == (k.lo, k.hi), (kind, row)


# ---------------------------------------------------------------- 3. models

def test_passive_on_single_axis_body_is_an_error(tmp_path, capsys):
    text = POINTING.rstrip("\n") + '\n\n[passive]\ntime_constant = "100 s"\n'
    rc, _, err = run(["analyze", write(tmp_path, text)], capsys)
    assert_one_line_error(rc, err, "passive", "single-axis")


@pytest.mark.parametrize("nest", ["array", "inline-table"])
def test_deeply_nested_toml_is_one_line(tmp_path, capsys, nest):
    n = 5000
    value = "[" * n + "]" * n if nest == "array" else "{a=" * n + "1" + "}" * n
    f = write(tmp_path, f"x = {value}\n")
    rc, _, err = run(["analyze", f], capsys)
    assert_one_line_error(rc, err, f, "invalid TOML")
    with pytest.raises(ConfigError, match="nested too deeply"):
        load(f)


# ---------------------------------------------------------------- 4. command line

@pytest.mark.parametrize("argv", [
    ["montecarlo", "paper_despin", "--samples", "10", "--disperse", "vehicle.spin_rate=uniform(60rpm,80rpm)"],
    ["tune", "paper_despin", "--free", "controller.gain=0.1:3", "--maxiter", "1"],
    ["notch", "paper_pointing", "--band", "10Hz:30Hz"],
], ids=["montecarlo", "tune", "notch"])
def test_negative_seed(capsys, argv):
    rc, _, err = run(argv + ["--seed", "-1"], capsys)
    assert_one_line_error(rc, err, "--seed")


@pytest.mark.parametrize("c", ["gain_margin>=..", "gain_margin>=e", "gain_margin>=-", "gain_margin>=1e999",
                               "gain_margin>=+.e"])
def test_malformed_gain_margin_constraint(capsys, c):
    rc, _, err = run(["tune", "paper_despin", "--free", "controller.gain=0.1:3", "--maxiter", "1",
                      "--constraint", c], capsys)
    assert_one_line_error(rc, err, "--constraint", "dB")


@pytest.mark.parametrize("band", ["0Hz:10Hz", "10Hz:5Hz", "-5Hz:10Hz"])
def test_notch_band_needs_positive_increasing(capsys, band):
    rc, _, err = run(["notch", "paper_pointing", "--band", band], capsys)
    assert_one_line_error(rc, err, "--band")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_simulate_mode_amplitude_must_be_finite(capsys, value):
    rc, _, err = run(["simulate", "paper_pointing", "--model", "linear", f"--mode-amplitude={value}"], capsys)
    assert_one_line_error(rc, err, "--mode-amplitude", "finite")


@pytest.mark.parametrize("argv", [
    ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:3", "--csv", ""],
    ["simulate", "paper_despin", "--model", "linear", "--duration", "10", "--csv", ""],
], ids=["sweep", "simulate"])
def test_empty_csv_path(tmp_path, capsys, argv, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run(argv, capsys)
    assert_one_line_error(rc, err, "--csv")
    assert list(tmp_path.iterdir()) == []


def _peak_rss_while_running(argv, cwd, cpu):
    """Run ``dualspin argv`` until it has used ``cpu`` seconds of CPU (user and system, all its
    threads: the same work on a busy machine as on an idle one) or ends, then SIGTERM it; returns
    (peak resident set size in bytes from the kernel's VmHWM, return code, stderr)."""
    return _peaks_while_running([argv], cwd, cpu)[0]


def _peaks_while_running(argvs, cwd, cpu):
    """:func:`_peak_rss_while_running` of several commands at once, side by side: a list of
    (peak, return code, stderr), one per command."""
    import signal
    import time
    procs = [subprocess.Popen([sys.executable, "-m", "dualspin.cli", *argv], cwd=cwd, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for argv in argvs]
    peaks = [0] * len(procs)
    sent = [False] * len(procs)                   # one SIGTERM each: a second one would end the clean-up
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 600:
            running = 0
            for i, p in enumerate(procs):
                if p.poll() is not None or sent[i]:
                    continue
                try:
                    with open(f"/proc/{p.pid}/status") as f:
                        for line in f:
                            if line.startswith("VmHWM:"):
                                peaks[i] = max(peaks[i], int(line.split()[1]) * 1024)
                    used = cpu_seconds(p.pid)
                except FileNotFoundError:         # ended (and reaped) between the poll and the read
                    continue
                if used < cpu:
                    running += 1
                else:
                    p.send_signal(signal.SIGTERM)
                    sent[i] = True
            if not running:
                break
            time.sleep(0.2)
        for i, p in enumerate(procs):
            if p.poll() is None and not sent[i]:
                p.send_signal(signal.SIGTERM)
        errs = [p.communicate(timeout=60)[1] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    return [(peak, p.returncode, err) for peak, p, err in zip(peaks, procs, errs)]


GB = 1 << 30


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc")
def test_billion_point_sweep_streams_in_bounded_memory(tmp_path):
    """A 10^9-point axis is generated chunk by chunk (it used to be built whole: over 4 GB in 12 s):
    8 CPU-s into the run (about 5 s on 2 idle cores), writing CSV as it goes, the peak RSS is under
    1 GB; SIGTERM leaves nothing."""
    out = tmp_path / "big.csv"
    peak, rc, err = _peak_rss_while_running(["sweep", "paper_despin", "--vary",
                                             "vehicle.spin_rate=20rpm:120rpm:1000000000", "--csv", str(out)],
                                            tmp_path, cpu=8.0)
    assert rc == 143 and err.endswith("dualspin: interrupted\n") and "Traceback" not in err, err
    assert 0 < peak < GB, peak
    assert os.listdir(tmp_path) == []


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc")
def test_monte_carlo_of_1e8_samples_streams_in_bounded_memory(tmp_path):
    """10^8 samples (and 10^12) are drawn chunk by chunk and summarised as they come (percentiles by
    a sketch beyond 10^6): the peak RSS 8 CPU-s in (about 2.5 x 10^7 samples) is under 1 GB (it used
    to build every task up front and keep every sample). The two runs go side by side."""
    runs = _peaks_while_running([["montecarlo", "paper_despin", "--samples", samples, "--closed-form",
                                  "--disperse", "vehicle.Ixz_payload=normal(30,3) slug*ft**2"]
                                 for samples in ("100000000", "1000000000000")], tmp_path, cpu=8.0)
    for peak, rc, err in runs:
        assert rc == 143 and err.endswith("dualspin: interrupted\n") and "Traceback" not in err, err
        assert 0 < peak < GB, peak

@pytest.mark.parametrize("stage, key", [
    ('{ type = "biquad", omega_num = "80 rad/s", zeta_num = 0.3, omega_den = "160 rad/s", zeta_den = 0.0 }',
     "controller.stages.4.zeta_den"),
    ('{ type = "lowpass2", omega = "80 rad/s", zeta = 0 }', "controller.stages.4.zeta"),
    ('{ type = "tf", num = [1.0], den = [0.01, 0.0, 1.0] }', "controller.stages.4.den")])
def test_undamped_controller_poles_are_refused(tmp_path, stage, key):
    """Found by the fuzz suite: a stage with poles on the imaginary axis made the margins divide by
    zero (an internal error). A zero on the axis (a true notch, zeta_num = 0) stays allowed."""
    text = open(dualspin_example("paper_pointing")).read().replace(
        '  { type = "biquad", omega_num = "80 rad/s", zeta_num = 0.3, omega_den = "160 rad/s", zeta_den = 0.6 },',
        '  { type = "biquad", omega_num = "80 rad/s", zeta_num = 0.3, omega_den = "160 rad/s", zeta_den = 0.6 },\n  '
        + stage + ",")
    f = tmp_path / "c.toml"
    f.write_text(text)
    rc, err = run_subprocess(["analyze", str(f)], tmp_path)
    assert_one_line_error(rc, err, key, "imaginary axis")
    f.write_text(text.replace(stage, '{ type = "biquad", omega_num = "80 rad/s", zeta_num = 0.0, '
                                     'omega_den = "80 rad/s", zeta_den = 0.5 }'))
    rc, err = run_subprocess(["analyze", str(f), "--json"], tmp_path)
    assert rc == 0, err



def dualspin_example(name):
    from importlib.resources import files
    return files("dualspin").joinpath(f"data/{name}.toml")
