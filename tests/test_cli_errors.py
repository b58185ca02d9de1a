"""Bad input through the command line (docs/reference.md, "Command line").

Every bad configuration must give exit status 2, exactly one line on stderr that
names the offending key, no traceback, and nothing on stdout. Each bad config is a
packaged example with one value altered, so that the rest of the file is known-good.

Also: ``dualspin analyze EXAMPLE --json`` prints strict JSON with the contract keys (docs/reference.md).
"""

from __future__ import annotations

import json
import math
import os
import re
from importlib import resources
from pathlib import Path

import pytest

from dualspin.cli import main

from . import forkcli

DATA = resources.files("dualspin") / "data"
DESPIN = (DATA / "paper_despin.toml").read_text(encoding="utf-8")
POINTING = (DATA / "paper_pointing.toml").read_text(encoding="utf-8")
BASES = {"despin": DESPIN, "pointing": POINTING}
EXAMPLES = ("paper_despin", "paper_pointing", "paper_pointing_no_notch")

STAGES_DESPIN = """stages = [
  { type = "lead", tau = "3 s" },                         # 1 + tau s
  { type = "integral", omega = "0.1 rad/s" },             # 1 + omega_B/s
  { type = "lowpass2", omega = "5 rad/s", zeta = 0.7 },   # omega_1, xi_1
  { type = "lowpass2", omega = "8 rad/s", zeta = 0.4 },   # omega_2, xi_2
]"""


def mutate(text: str, *edits: tuple[str, str]) -> str:
    """Apply ``(old, new)`` replacements; each ``old`` must occur exactly once, so a
    change to the example files cannot silently turn a case into a no-op."""
    for old, new in edits:
        assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in the base config"
        text = text.replace(old, new)
    return text


def append(text: str, extra: str) -> str:
    return text.rstrip("\n") + "\n\n" + extra + "\n"


def names_key(line: str, key: str) -> bool:
    """``key`` occurs in ``line`` as a whole dotted token (``controller`` does not match
    inside ``controller.gain``, nor ``vehicle.Ixx`` inside ``vehicle.Ixx_foo``)."""
    return re.search(rf"(?<![\w.]){re.escape(key)}(?![\w.])", line) is not None


# (id, base, text transform, key the message must name, other substrings it must hold)
CASES = [
    ("negative-Ixx", "despin",
     lambda t: mutate(t, ('Ixx = "1000 slug*ft**2"', 'Ixx = "-1000 slug*ft**2"')),
     "vehicle.Ixx", ["positive"]),
    ("zero-Izz_payload", "despin",
     lambda t: mutate(t, ('Izz_payload = "100 slug*ft**2"', 'Izz_payload = "0 slug*ft**2"')),
     "vehicle.Izz_payload", ["positive"]),
    ("zero-Izz_payload-single-axis", "pointing",
     lambda t: mutate(t, ('Izz_payload = "35 slug*ft**2"', 'Izz_payload = 0')),
     "vehicle.Izz_payload", []),
    # r = 400^2 / (100 * 1000) = 1.6 >= 1
    ("Ixz-makes-r-ge-1", "despin",
     lambda t: mutate(t, ('Ixz_payload = "30 slug*ft**2"', 'Ixz_payload = "400 slug*ft**2"')),
     "vehicle.Ixz_payload", ["r ", "1.6"]),
    # r = 317^2 / (100 * 1000) = 1.00489, just above 1
    ("Ixz-makes-r-just-above-1", "despin",
     lambda t: mutate(t, ('Ixz_payload = "30 slug*ft**2"', 'Ixz_payload = "-317 slug*ft**2"')),
     "vehicle.Ixz_payload", ["r "]),
    ("zero-spin-rate", "despin",
     lambda t: mutate(t, ('spin_rate = "70 rpm"', 'spin_rate = "0 rpm"')),
     "vehicle.spin_rate", []),
    ("negative-spin-rate", "despin",
     lambda t: mutate(t, ('spin_rate = "70 rpm"', 'spin_rate = "-70 rpm"')),
     "vehicle.spin_rate", []),
    ("improper-controller-lead-only", "despin",
     lambda t: mutate(t, (STAGES_DESPIN, 'stages = [ { type = "lead", tau = "3 s" } ]')),
     "controller.stages", ["proper"]),
    ("improper-tf-stage", "despin",
     lambda t: mutate(t, (STAGES_DESPIN, 'stages = [ { type = "tf", num = [1, 2, 3], den = [1, 3] } ]')),
     "controller.stages", ["proper"]),
    ("unknown-stage-type", "despin",
     lambda t: mutate(t, ('type = "integral"', 'type = "integrator"')),
     "controller.stages.1.type", ["integrator"]),
    ("stage-type-not-a-string", "despin",
     lambda t: mutate(t, ('type = "integral"', 'type = ["integral"]')),
     "controller.stages.1.type", []),
    ("stage-missing-type", "despin",
     lambda t: mutate(t, ('{ type = "integral", omega = "0.1 rad/s" }', '{ omega = "0.1 rad/s" }')),
     "controller.stages.1.type", ["missing"]),
    ("stage-missing-key", "despin",
     lambda t: mutate(t, ('{ type = "lowpass2", omega = "5 rad/s", zeta = 0.7 }',
                          '{ type = "lowpass2", omega = "5 rad/s" }')),
     "controller.stages.2.zeta", []),
    ("stage-unknown-key", "despin",
     lambda t: mutate(t, ('{ type = "lead", tau = "3 s" }', '{ type = "lead", tau = "3 s", tua = 1 }')),
     "controller.stages.0.tua", ["unknown"]),
    ("stage-not-a-table", "despin",
     lambda t: mutate(t, ('{ type = "lead", tau = "3 s" },', '3,')),
     "controller.stages.0", []),
    ("negative-lowpass2-zeta", "despin",
     lambda t: mutate(t, ("zeta = 0.7 }", "zeta = -0.7 }")),
     "controller.stages.2.zeta", []),
    ("zero-lead-tau", "despin",
     lambda t: mutate(t, ('tau = "3 s"', 'tau = "0 s"')),
     "controller.stages.0.tau", []),
    ("negative-delay", "despin",
     lambda t: mutate(t, (STAGES_DESPIN, STAGES_DESPIN[:-1] + '  { type = "delay", time = "-5 ms" },\n]')),
     "controller.stages.4.time", []),
    ("tf-empty-num", "despin",
     lambda t: mutate(t, (STAGES_DESPIN, 'stages = [ { type = "tf", num = [], den = [1, 3] } ]')),
     "controller.stages.0.num", []),
    ("tf-zero-den", "despin",
     lambda t: mutate(t, (STAGES_DESPIN, 'stages = [ { type = "tf", num = [1], den = [0, 0] } ]')),
     "controller.stages.0.den", []),
    ("tf-coefficient-with-unit", "despin",
     lambda t: mutate(t, (STAGES_DESPIN, 'stages = [ { type = "tf", num = [1], den = [1, "3 s"] } ]')),
     "controller.stages.0.den.1", []),
    ("stages-not-an-array", "despin",
     lambda t: mutate(t, (STAGES_DESPIN, 'stages = "lead"')),
     "controller.stages", []),
    ("zero-gain", "despin",
     lambda t: mutate(t, ('gain = "0.6 ft*lbf/deg"', 'gain = "0 ft*lbf/deg"')),
     "controller.gain", []),
    ("missing-gain", "despin",
     lambda t: mutate(t, ('gain = "0.6 ft*lbf/deg"          # Kp\n', '')),
     "controller.gain", ["missing"]),
    ("unknown-controller-key", "despin",
     lambda t: mutate(t, ('gain = "0.6 ft*lbf/deg"', 'gian = "0.6 ft*lbf/deg"')),
     "controller.gian", ["unknown"]),
    ("unknown-vehicle-key", "despin",
     lambda t: mutate(t, ("[vehicle]\n", '[vehicle]\nIzz = "100 slug*ft**2"\n')),
     "vehicle.Izz", ["unknown"]),
    ("unknown-top-level-table", "despin",
     lambda t: append(t, "[rotor]\nIzz = 1.0"),
     "rotor", ["unknown"]),
    ("misspelled-flex-modes-table", "pointing",
     lambda t: mutate(t, ("[[flex_modes]]", "[[flex_mode]]")),
     "flex_mode", ["unknown"]),
    ("flex-modes-not-an-array", "pointing",
     lambda t: mutate(t, ("[[flex_modes]]", "[flex_modes]")),
     "flex_modes", []),
    ("Ixx-wrong-dimension", "despin",
     lambda t: mutate(t, ('Ixx = "1000 slug*ft**2"', 'Ixx = "10 s"')),
     "vehicle.Ixx", ["dimension"]),
    ("gain-wrong-dimension", "despin",
     lambda t: mutate(t, ('gain = "0.6 ft*lbf/deg"', 'gain = "3 kg"')),
     "controller.gain", ["dimension"]),
    ("spin-rate-wrong-dimension", "despin",
     lambda t: mutate(t, ('spin_rate = "70 rpm"', 'spin_rate = "70 m/s"')),
     "vehicle.spin_rate", ["dimension"]),
    ("tau-wrong-dimension", "despin",
     lambda t: mutate(t, ('tau = "3 s"', 'tau = "3 rpm"')),
     "controller.stages.0.tau", ["dimension"]),
    ("flex-frequency-wrong-dimension", "pointing",
     lambda t: mutate(t, ('frequency = "15.547 Hz"', 'frequency = "15.547 s"')),
     "flex_modes.0.frequency", ["dimension"]),
    ("unparsable-quantity", "despin",
     lambda t: mutate(t, ('Ixx = "1000 slug*ft**2"', 'Ixx = "1000 slugz*ft**2"')),
     "vehicle.Ixx", ["slugz"]),
    ("unparsable-quantity-syntax", "despin",
     lambda t: mutate(t, ('Iyy = "1000 slug*ft**2"', 'Iyy = "1000 slug*ft**"')),
     "vehicle.Iyy", []),
    ("empty-quantity-string", "despin",
     lambda t: mutate(t, ('spin_rate = "70 rpm"', 'spin_rate = ""')),
     "vehicle.spin_rate", []),
    ("boolean-quantity", "despin",
     lambda t: mutate(t, ('Ixx = "1000 slug*ft**2"', "Ixx = true")),
     "vehicle.Ixx", []),
    ("non-finite-quantity", "despin",
     lambda t: mutate(t, ('Ixx = "1000 slug*ft**2"', "Ixx = inf")),
     "vehicle.Ixx", ["finite"]),
    ("date-quantity", "despin",
     lambda t: mutate(t, ('Ixx = "1000 slug*ft**2"', "Ixx = 1975-01-01")),
     "vehicle.Ixx", []),
    ("partial-rotor-keys-no-Izz_rotor", "despin",
     lambda t: mutate(t, ('Izz_rotor = "200 slug*ft**2"     # rotor spin-axis inertia\n', "")),
     "vehicle.Izz_rotor", ["missing"]),
    ("partial-rotor-keys-spin-rate-only", "pointing",
     lambda t: mutate(t, ("[vehicle]\n", '[vehicle]\nspin_rate = "70 rpm"\n')),
     "vehicle.Ixx", ["missing"]),
    ("Ixz-on-single-axis-body", "pointing",
     lambda t: mutate(t, ("[vehicle]\n", '[vehicle]\nIxz_payload = "1 slug*ft**2"\n')),
     "vehicle.Ixz_payload", []),
    ("missing-vehicle", "despin",
     lambda t: t.split("[vehicle]")[0] + "[controller]" + t.split("[controller]")[1],
     "vehicle", ["missing"]),
    ("flex-negative-effective-inertia", "pointing",
     lambda t: mutate(t, ('effective_inertia = "4.55 slug*ft**2"', 'effective_inertia = "-4.55 slug*ft**2"')),
     "flex_modes.0.effective_inertia", []),
    ("flex-effective-inertia-equals-Izz_payload", "pointing",
     lambda t: mutate(t, ('effective_inertia = "4.55 slug*ft**2"', 'effective_inertia = "35 slug*ft**2"')),
     "flex_modes.0.effective_inertia", []),
    ("flex-effective-inertia-exceeds-Izz_payload", "pointing",
     lambda t: mutate(t, ('effective_inertia = "4.55 slug*ft**2"', 'effective_inertia = "50 slug*ft**2"')),
     "flex_modes.0.effective_inertia", []),
    ("flex-zero-frequency", "pointing",
     lambda t: mutate(t, ('frequency = "15.547 Hz"', 'frequency = "0 Hz"')),
     "flex_modes.0.frequency", []),
    ("flex-zeta-ge-1", "pointing",
     lambda t: mutate(t, ("zeta = 0.0 ", "zeta = 1.5 ")),
     "flex_modes.0.zeta", []),
    ("flex-missing-frequency", "pointing",
     lambda t: mutate(t, ('frequency = "15.547 Hz"', "")),
     "flex_modes.0.frequency", ["missing"]),
    ("flex-unknown-key", "pointing",
     lambda t: mutate(t, ('frequency = "15.547 Hz"', 'frequency = "15.547 Hz"\nomega = "97 rad/s"')),
     "flex_modes.0.omega", ["unknown"]),
    ("second-flex-mode-bad", "pointing",
     lambda t: append(t, '[[flex_modes]]\nfrequency = "-3 Hz"\neffective_inertia = "1 slug*ft**2"'),
     "flex_modes.1.frequency", []),
    ("passive-zero-time-constant", "despin",
     lambda t: append(t, '[passive]\ntime_constant = "0 s"'),
     "passive.time_constant", []),
    ("passive-wrong-dimension", "despin",
     lambda t: append(t, '[passive]\ntime_constant = "600 kg"'),
     "passive.time_constant", ["dimension"]),
    ("passive-missing-time-constant", "despin",
     lambda t: append(t, "[passive]\n"),
     "passive.time_constant", ["missing"]),
    ("missing-controller", "despin",
     lambda t: mutate(t, ("[controller]", "[controler]")).split("[controler]")[0],
     "controller", ["missing"]),
    ("name-not-a-string", "despin",
     lambda t: mutate(t, ('name = "Slafer & Marbach (1975) example 1: despin control system (Fig. 5)"',
                          "name = 3")),
     "name", []),
]


def _write_case(tmp_path: Path, base: str, transform) -> Path:
    text = transform(BASES[base])
    assert text != BASES[base]
    f = tmp_path / "bad.toml"
    f.write_text(text, encoding="utf-8")
    return f


def _assert_one_line_error(rc, out: str, err: str, *needles: str, key: str | None = None) -> str:
    assert rc == 2, f"exit status {rc}, stderr: {err!r}"
    assert out == "", f"something on stdout: {out!r}"
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, f"stderr is not one line: {err!r}"
    assert err.endswith("\n") and err.count("\n") == 1
    line = lines[0]
    assert line.startswith("dualspin: error:"), line
    if key is not None:
        assert names_key(line, key), f"{key!r} not named in {line!r}"
    for n in needles:
        assert n in line, f"{n!r} not in {line!r}"
    return line


@pytest.mark.parametrize("case_id, base, transform, key, needles", CASES, ids=[c[0] for c in CASES])
def test_bad_config_in_process(tmp_path, capsys, case_id, base, transform, key, needles):
    f = _write_case(tmp_path, base, transform)
    rc = main(["analyze", str(f)])
    cap = capsys.readouterr()
    _assert_one_line_error(rc, cap.out, cap.err, *needles, key=key)


@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_bad_config_json_flag_same_error(tmp_path, capsys, json_flag):
    """--json does not change how bad input is reported (no JSON on stdout)."""
    f = _write_case(tmp_path, "despin", CASES[0][2])
    rc = main(["analyze", str(f), *json_flag])
    cap = capsys.readouterr()
    _assert_one_line_error(rc, cap.out, cap.err, key="vehicle.Ixx")


def test_missing_file(tmp_path, capsys):
    f = tmp_path / "does_not_exist.toml"
    rc = main(["analyze", str(f)])
    cap = capsys.readouterr()
    _assert_one_line_error(rc, cap.out, cap.err, str(f), "not found")


def test_missing_file_unknown_example_name(tmp_path, capsys, monkeypatch):
    """A bare name that is neither a file nor a packaged example is a missing file."""
    monkeypatch.chdir(tmp_path)
    rc = main(["analyze", "paper_despin_typo"])
    cap = capsys.readouterr()
    _assert_one_line_error(rc, cap.out, cap.err, "paper_despin_typo")


def test_directory_as_config(tmp_path, capsys):
    rc = main(["analyze", str(tmp_path)])
    cap = capsys.readouterr()
    _assert_one_line_error(rc, cap.out, cap.err, str(tmp_path))


def test_not_utf8(tmp_path, capsys):
    f = tmp_path / "latin1.toml"
    f.write_bytes(DESPIN.replace("example 1", "exemple \xe9").encode("latin-1"))
    rc = main(["analyze", str(f)])
    cap = capsys.readouterr()
    _assert_one_line_error(rc, cap.out, cap.err, str(f))


@pytest.mark.parametrize("old, new", [
    ('Ixx = "1000 slug*ft**2"', 'Ixx = "1000 slug*ft**2'),   # unterminated string
    ("[controller]", "[controller"),                       # unterminated table header
    ('Iyy = "1000 slug*ft**2"', 'Ixx = "1000 slug*ft**2"'),  # duplicate key
], ids=["unterminated-string", "unterminated-header", "duplicate-key"])
def test_invalid_toml(tmp_path, capsys, old, new):
    f = tmp_path / "broken.toml"
    f.write_text(mutate(DESPIN, (old, new)), encoding="utf-8")
    rc = main(["analyze", str(f)])
    cap = capsys.readouterr()
    line = _assert_one_line_error(rc, cap.out, cap.err, str(f), "TOML")
    # the line number of the defect is reported
    expected = 1 + DESPIN.splitlines().index(next(l for l in DESPIN.splitlines() if l.startswith(old)))
    assert re.search(rf"\bline {expected}\b", line), line


# --- the same, for real, in a subprocess -------------------------------------

def _run(*args, cwd=None):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return forkcli.run(args, cwd=cwd, env=env, timeout=300)


@pytest.mark.parametrize("case_id", ["Ixz-makes-r-ge-1", "unknown-stage-type", "flex-effective-inertia-equals-Izz_payload",
                                     "unparsable-quantity"])
def test_bad_config_subprocess(tmp_path, case_id):
    _, base, transform, key, needles = next(c for c in CASES if c[0] == case_id)
    f = _write_case(tmp_path, base, transform)
    p = _run("analyze", str(f), "--json")
    _assert_one_line_error(p.returncode, p.stdout, p.stderr, *needles, key=key)


def test_missing_file_subprocess(tmp_path):
    f = tmp_path / "nope.toml"
    p = _run("analyze", str(f))
    _assert_one_line_error(p.returncode, p.stdout, p.stderr, str(f))


def test_invalid_toml_subprocess(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text(DESPIN + "\n[vehicle\n", encoding="utf-8")
    p = _run("analyze", str(f))
    _assert_one_line_error(p.returncode, p.stdout, p.stderr, str(f), "TOML")


# --- analyze --json on the packaged examples ------------------------------------

NUTATION_KEYS = {"r", "frequency_rad_s", "root_frequency_rad_s", "gain", "phase_deg",
                 "tau_published_s", "tau_closed_form_s", "tau_exact_s", "damping_ratio_exact",
                 "stable", "tau_net_s"}
FLEX_KEYS = {"frequency_hz", "rho", "gain", "phase_deg", "tau_published_s", "tau_closed_form_s",
             "tau_exact_s", "damping_ratio_published", "damping_ratio_closed_form",
             "damping_ratio_exact", "stable"}
LOOP_KEYS = {"closed_loop_stable", "gain_margin_db", "phase_margin_deg", "crossover_rad_s"}


def _strict_loads(text: str):
    def bad(c):
        raise ValueError(f"non-strict JSON constant {c}")
    return json.loads(text, parse_constant=bad)


def _check_number(x, what):
    assert x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)
                         and math.isfinite(x)), f"{what} = {x!r}"


def _check_analysis_json(obj, example: str):
    assert isinstance(obj, dict)
    assert {"nutation", "flex_modes", "loop"} <= obj.keys()
    vehicle_toml = (DATA / f"{example}.toml").read_text(encoding="utf-8")
    dual_spin = "spin_rate" in vehicle_toml
    if dual_spin:
        n = obj["nutation"]
        assert isinstance(n, dict)
        assert NUTATION_KEYS <= n.keys(), NUTATION_KEYS - n.keys()
        for k in NUTATION_KEYS - {"stable"}:
            _check_number(n[k], f"nutation.{k}")
        assert isinstance(n["stable"], bool)
        assert 0 <= n["phase_deg"] < 360
        assert 0 <= n["r"] < 1
        # r = Ixz^2/(Izz_payload Ixx) = 30^2/(100*1000) for paper_despin; units cancel
        if example == "paper_despin":
            assert n["r"] == pytest.approx(30.0**2 / (100.0 * 1000.0), rel=1e-12)
            # omega_n = Izz_rotor * spin / I_T = 200/1000 * 70 rpm
            assert n["frequency_rad_s"] == pytest.approx(0.2 * 70 * 2 * math.pi / 60, rel=1e-12)
            assert n["root_frequency_rad_s"] == pytest.approx(
                n["frequency_rad_s"] / math.sqrt(1 - n["r"]), rel=1e-12)
    else:
        assert obj["nutation"] is None
    modes = obj["flex_modes"]
    assert isinstance(modes, list)
    assert len(modes) == vehicle_toml.count("[[flex_modes]]")
    for i, m in enumerate(modes):
        assert FLEX_KEYS <= m.keys(), FLEX_KEYS - m.keys()
        for k in FLEX_KEYS - {"stable"}:
            _check_number(m[k], f"flex_modes.{i}.{k}")
        assert isinstance(m["stable"], bool)
        assert 0 <= m["phase_deg"] < 360
        if example.startswith("paper_pointing"):
            assert m["frequency_hz"] == pytest.approx(15.547, rel=1e-12)
            assert m["rho"] == pytest.approx(4.55 / 35, rel=1e-12)   # delta_f^2 / Izz_payload
        # damping_ratio_published = 1/(tau_published omega_f) (docs/reference.md)
        if m["tau_published_s"] is not None:
            assert m["damping_ratio_published"] == pytest.approx(
                1 / (m["tau_published_s"] * 2 * math.pi * m["frequency_hz"]), rel=1e-9)
    loop = obj["loop"]
    assert isinstance(loop, dict)
    assert LOOP_KEYS <= loop.keys(), LOOP_KEYS - loop.keys()
    assert isinstance(loop["closed_loop_stable"], bool)
    for k in LOOP_KEYS - {"closed_loop_stable"}:
        _check_number(loop[k], f"loop.{k}")


@pytest.mark.parametrize("example", EXAMPLES)
def test_analyze_json_packaged_examples(capsys, example):
    rc = main(["analyze", example, "--json"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert cap.err == ""
    _check_analysis_json(_strict_loads(cap.out), example)


@pytest.mark.parametrize("example", EXAMPLES)
def test_analyze_json_example_files(capsys, example):
    """The same via the path of the examples/ file, as the README would run it."""
    path = Path(__file__).resolve().parents[1] / "examples" / f"{example}.toml"
    rc = main(["analyze", str(path), "--json"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    _check_analysis_json(_strict_loads(cap.out), example)


def test_analyze_json_subprocess(tmp_path):
    p = _run("analyze", "paper_pointing_no_notch", "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    _check_analysis_json(_strict_loads(p.stdout), "paper_pointing_no_notch")


@pytest.mark.parametrize("argv", [["analyze"], ["analyze", "x.toml", "--bogus"], ["frobnicate"], []])
def test_usage_errors_are_one_line(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "error:" in err


def test_internal_errors_are_one_line_without_traceback(monkeypatch, capsys):
    import dualspin.analysis

    def boom(*a, **k):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(dualspin.analysis, "analyze", boom)
    monkeypatch.delenv("DUALSPIN_DEBUG", raising=False)
    assert main(["analyze", "paper_despin"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "internal error" in err and "Traceback" not in err
