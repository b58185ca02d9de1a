"""Units and configuration: pint at the boundary, dotted paths, packaged examples,
and the controller stages that are not used by the paper's examples (``tf``, ``delay``,
``Controller.from_system``).

Conversion factors are derived by hand from the exact definitions
1 ft = 0.3048 m, 1 lbf = 4.4482216152605 N (0.45359237 kg * 9.80665 m/s^2),
1 slug = 1 lbf s^2/ft, 1 rev = 2 pi rad.
"""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path

import control
import numpy as np
import pytest

from dualspin.compensators import Controller, Stage
from dualspin.config import (
    EXAMPLES,
    design_from_dict,
    get_path,
    load,
    load_example,
    set_path,
)
from dualspin.errors import ConfigError, ControllerError, DualSpinError
from dualspin.units import parse_quantity

FT = 0.3048                      # m, exact
LBF = 0.45359237 * 9.80665       # N, exact: 4.4482216152605
FT_LBF = LBF * FT                # N m = 1.3558179483314004
SLUG_FT2 = (LBF / FT) * FT**2    # kg m^2: slug = lbf s^2/ft, so slug ft^2 = lbf ft s^2
TWO_PI = 2 * math.pi

DATA = resources.files("dualspin") / "data"
ROOT = Path(__file__).resolve().parents[1]


def test_hand_constants():
    """Sanity of the hand-derived factors against the values quoted in the brief."""
    assert LBF == pytest.approx(4.4482216152605, rel=1e-15)
    assert FT_LBF == pytest.approx(1.3558179483314004, rel=1e-15)
    assert SLUG_FT2 == pytest.approx(1.3558179483314004, rel=1e-15)


def _raw(name="paper_despin") -> dict:
    return tomllib.loads((DATA / f"{name}.toml").read_text(encoding="utf-8"))


def _pointing_with_frequency(freq) -> dict:
    d = _raw("paper_pointing")
    d["flex_modes"][0]["frequency"] = freq
    return d


# --- units -----------------------------------------------------------------------

@pytest.mark.parametrize("spelling, hz", [
    ("15.547 Hz", 15.547),
    (f"{15.547 * TWO_PI!r} rad/s", 15.547),       # the same frequency as an angular rate
    (f"{15.547 * 60!r} rpm", 15.547),            # revolutions per minute
    ("15.547 hertz", 15.547),
    ("1 kHz", 1000.0),
    ("1 kilohertz", 1000.0),
    ("2 MHz", 2e6),
    ("500 mHz", 0.5),
    (15.547, 15.547),                            # bare number: Hz for `frequency`
    (16, 16.0),
])
def test_flex_frequency_spellings(spelling, hz):
    """pint's Hz trap: stock pint takes 1 Hz = 1 rad/s; dualspin's registry redefines
    hertz so that every spelling gives the same frequency in Hz."""
    mode = design_from_dict(_pointing_with_frequency(spelling)).vehicle.flex_modes[0]
    assert mode.frequency == pytest.approx(hz, rel=1e-12)
    assert mode.omega == pytest.approx(hz * TWO_PI, rel=1e-12)


def test_frequency_hz_and_rad_s_agree():
    a = design_from_dict(_pointing_with_frequency("15.547 Hz")).vehicle.flex_modes[0]
    b = design_from_dict(_pointing_with_frequency(f"{15.547 * TWO_PI} rad/s")).vehicle.flex_modes[0]
    assert a.frequency == pytest.approx(b.frequency, rel=1e-12)
    # the trap would give a factor of 2 pi between them
    assert not math.isclose(a.frequency, 15.547 * TWO_PI, rel_tol=1e-3)


@pytest.mark.parametrize("spelling, rad_s", [
    ("70 rpm", 70 * TWO_PI / 60),
    ("70 revolution/minute", 70 * TWO_PI / 60),
    ("1 Hz", TWO_PI),              # an angular rate in Hz: 1 rev/s = 2 pi rad/s
    ("7 rad/s", 7.0),
    ("360 deg/s", TWO_PI),
    (7.0, 7.0),                    # bare number: rad/s
])
def test_spin_rate_spellings(spelling, rad_s):
    d = _raw()
    d["vehicle"]["spin_rate"] = spelling
    assert design_from_dict(d).vehicle.spin_rate == pytest.approx(rad_s, rel=1e-12)


def test_packaged_spin_rate_is_70_rpm():
    assert load_example("paper_despin").vehicle.spin_rate == pytest.approx(70 * TWO_PI / 60, rel=1e-12)


@pytest.mark.parametrize("spelling, si", [
    ("0.6 ft*lbf/deg", 0.6 * FT_LBF * 180 / math.pi),
    ("0.6 lbf*ft/degree", 0.6 * FT_LBF * 180 / math.pi),
    ("5 N*m/rad", 5.0),
    ("5 N*m", 5.0),                # radian is dimensionless: a torque per radian
    (5, 5.0),                      # bare number: N m/rad
])
def test_gain_spellings(spelling, si):
    d = _raw()
    d["controller"]["gain"] = spelling
    c = design_from_dict(d).controller
    assert c.gain == pytest.approx(si, rel=1e-12)
    # the gain is the DC factor of the rational part of G (lead/lowpass stages have unity
    # DC gain, the integral stage's (1 + w/s) times s has s-> 0 limit w = 0.1 rad/s)
    assert c.num[-1] / c.den[-2] == pytest.approx(si * 0.1, rel=1e-9)


def test_packaged_gain():
    assert load_example("paper_despin").controller.gain == pytest.approx(
        0.6 * 1.3558179483314004 * 180 / math.pi, rel=1e-12)


@pytest.mark.parametrize("spelling, si", [
    ("100 slug*ft**2", 135.58179483314),
    ("100 slug*ft^2", 100 * SLUG_FT2),
    ("100 slug * foot ** 2", 100 * SLUG_FT2),
    ("100 lbf*ft*s**2", 100 * SLUG_FT2),
    ("2 kg*m**2", 2.0),
    ("2000 g*m**2", 2.0),
    (150, 150.0),                  # bare number: kg m^2
    (150.5, 150.5),
])
def test_inertia_spellings(spelling, si):
    d = _raw()
    d["vehicle"]["Izz_payload"] = spelling
    assert design_from_dict(d).vehicle.Izz_payload == pytest.approx(si, rel=1e-12)


def test_bare_numbers_are_si_everywhere():
    d = {
        "vehicle": {"Ixx": 1000, "Iyy": 1200.0, "Izz_payload": 100, "Izz_rotor": 200,
                    "Ixz_payload": 30, "spin_rate": 7.0},
        "controller": {"gain": 5, "stages": [{"type": "lead", "tau": 3},
                                             {"type": "lowpass1", "omega": 4}]},
        "flex_modes": [{"frequency": 2, "effective_inertia": 1.5, "zeta": 0.01}],
        "passive": {"time_constant": -600},
    }
    des = design_from_dict(d)
    v = des.vehicle
    assert (v.Ixx, v.Iyy, v.Izz_payload, v.Izz_rotor, v.Ixz_payload, v.spin_rate) == (
        1000.0, 1200.0, 100.0, 200.0, 30.0, 7.0)
    assert v.flex_modes[0].frequency == 2.0 and v.flex_modes[0].omega == pytest.approx(2 * TWO_PI)
    assert v.flex_modes[0].effective_inertia == 1.5 and v.flex_modes[0].zeta == 0.01
    assert v.passive.time_constant == -600.0
    # G = 5 (1 + 3 s) 4/(s + 4) = (60 s + 20)/(s + 4)
    assert np.allclose(des.controller.num, [60.0, 20.0])
    assert np.allclose(des.controller.den, [1.0, 4.0])
    # the default source-less name
    assert des.name == ""


def test_parse_quantity_time_and_dimensionless():
    assert parse_quantity("10 ms", "k", "time") == pytest.approx(0.01, rel=1e-15)
    assert parse_quantity("2 min", "k", "time") == pytest.approx(120.0, rel=1e-15)
    assert parse_quantity("0.7", "k", "dimensionless") == pytest.approx(0.7)
    assert parse_quantity("10 deg", "k", "angle") == pytest.approx(10 * math.pi / 180, rel=1e-15)


@pytest.mark.parametrize("value, kind", [
    ("3 kg", "gain"), ("10 s", "inertia"), ("1 m", "frequency"), ("2 s", "angular_rate"),
    ("1 Hz", "time"), ("not a unit", "time"), ("", "time"), (True, "time"), ([1], "time"),
    (None, "time"), (float("nan"), "time"), ("inf s", "time"),
])
def test_parse_quantity_errors_name_the_key(value, kind):
    with pytest.raises(ConfigError) as ei:
        parse_quantity(value, "some.key", kind)
    assert ei.value.key == "some.key"
    assert str(ei.value).startswith("some.key: ")
    assert "\n" not in str(ei.value)
    assert isinstance(ei.value, ValueError)


# --- dotted paths ----------------------------------------------------------------

def test_get_path():
    raw = load_example("paper_despin").raw
    assert get_path(raw, "controller.stages.0.tau") == "3 s"
    assert get_path(raw, "controller.stages.2.zeta") == 0.7
    assert get_path(raw, "vehicle.spin_rate") == "70 rpm"
    assert get_path(raw, "controller.gain") == "0.6 ft*lbf/deg"
    assert get_path(_raw("paper_pointing"), "flex_modes.0.frequency") == "15.547 Hz"
    assert get_path(raw, "vehicle") is raw["vehicle"]


def test_set_path_changes_the_model_and_copies():
    raw = load_example("paper_despin").raw
    before = copy.deepcopy(raw)

    d = set_path(raw, "controller.stages.0.tau", "2 s")
    assert get_path(d, "controller.stages.0.tau") == "2 s"
    assert raw == before, "set_path must not modify its input"
    lead = design_from_dict(d).controller.stages[0]
    assert lead.type == "lead" and lead.params["tau"] == 2.0

    d = set_path(raw, "vehicle.spin_rate", "35 rpm")
    assert design_from_dict(d).vehicle.spin_rate == pytest.approx(35 * TWO_PI / 60, rel=1e-12)
    assert raw == before

    d = set_path(_raw("paper_pointing"), "flex_modes.0.frequency", "10 Hz")
    assert design_from_dict(d).vehicle.flex_modes[0].frequency == pytest.approx(10.0, rel=1e-12)

    # a new key in an existing table is allowed (documented), e.g. passive damping
    d = set_path(raw, "vehicle.Ixz_payload", 0)
    assert design_from_dict(d).vehicle.r == 0.0
    d = set_path({**raw, "passive": {}}, "passive.time_constant", "-600 s")
    assert design_from_dict(d).vehicle.passive.time_constant == -600.0


@pytest.mark.parametrize("path", [
    "vehicle.nope",
    "nosuch",
    "nosuch.table.x",
    "controller.stages.9.tau",
    "controller.stages.x",
    "flex_modes.0.frequency",          # paper_despin has no flex modes
    "vehicle.Ixx.0",                   # a string value is not a container
    "vehicle.Ixx.units",
    "controller.stages.0.tau.0",
    "controller..gain",                # malformed
    ".vehicle",
    "",
])
def test_get_path_nonexistent(path):
    raw = load_example("paper_despin").raw
    with pytest.raises(ConfigError) as ei:
        get_path(raw, path)
    assert isinstance(ei.value, DualSpinError)
    if path:
        assert path in str(ei.value)


@pytest.mark.parametrize("path", [
    "nosuch.table.x",
    "controller.stages.9.tau",
    "controller.stages.4",             # one past the end of the list
    "controller.stages.name",
    "flex_modes.0.frequency",
    "vehicle.Ixx.0",
    "vehicle.Ixx.units",
    "controller..gain",
])
def test_set_path_nonexistent(path):
    raw = load_example("paper_despin").raw
    before = copy.deepcopy(raw)
    with pytest.raises(ConfigError) as ei:
        set_path(raw, path, 1.0)
    assert path in str(ei.value)
    assert raw == before


# --- packaged examples -------------------------------------------------------------

def test_load_packaged_example_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)            # no file of that name here
    d = load("paper_despin")
    assert d.vehicle.has_nutation
    assert d.vehicle.Ixx == pytest.approx(1000 * SLUG_FT2, rel=1e-12)
    assert d.vehicle.Izz_rotor == pytest.approx(200 * SLUG_FT2, rel=1e-12)
    assert d.vehicle.Ixz_payload == pytest.approx(30 * SLUG_FT2, rel=1e-12)
    assert [s.type for s in d.controller.stages] == ["lead", "integral", "lowpass2", "lowpass2"]
    assert d.name.startswith("Slafer & Marbach (1975) example 1")
    assert d.raw == _raw("paper_despin")


def test_load_prefers_an_existing_file(tmp_path, monkeypatch):
    """A file in the working directory named like an example is loaded as a file."""
    monkeypatch.chdir(tmp_path)
    text = (DATA / "paper_pointing.toml").read_text(encoding="utf-8")
    Path("paper_despin").write_text(text, encoding="utf-8")
    assert not load("paper_despin").vehicle.has_nutation


@pytest.mark.parametrize("name", EXAMPLES)
def test_every_example_loads(name):
    d = load_example(name)
    assert d.name
    single_axis = name.startswith("paper_pointing")
    assert d.vehicle.has_nutation is not single_axis
    assert len(d.vehicle.flex_modes) == (1 if single_axis else 0)


def test_unknown_example_name():
    with pytest.raises(ConfigError):
        load_example("paper_despin_typo")


def test_examples_dir_equals_package_data():
    ex = {p.name: p.read_bytes() for p in (ROOT / "examples").glob("*.toml")}
    data = {p.name: p.read_bytes() for p in DATA.iterdir() if p.name.endswith(".toml")}
    assert set(ex) == set(data) == {f"{n}.toml" for n in EXAMPLES}
    for name in data:
        assert ex[name] == data[name], f"examples/{name} differs from src/dualspin/data/{name}"


# --- tf and delay stages ----------------------------------------------------------

def _design_with_stages(stages, gain=2.0):
    d = _raw()
    d["controller"] = {"gain": gain, "stages": stages}
    return design_from_dict(d)


def _same_tf(a: control.TransferFunction, b: control.TransferFunction, rel=1e-10):
    w = np.logspace(-3, 3, 61)
    ga = np.array([complex(a(1j * x)) for x in w])
    gb = np.array([complex(b(1j * x)) for x in w])
    np.testing.assert_allclose(ga, gb, rtol=rel, atol=0)


def test_tf_stage_alone():
    c = _design_with_stages([{"type": "tf", "num": [1, 2], "den": [1, 3]}]).controller
    _same_tf(c.tf, 2.0 * control.tf([1, 2], [1, 3]))
    assert np.allclose(c.num, [2.0, 4.0]) and np.allclose(c.den, [1.0, 3.0])
    assert c.delay == 0.0
    assert c.stages[0].type == "tf" and c.stages[0].params == {"num": [1.0, 2.0], "den": [1.0, 3.0]}


def test_tf_stage_unnormalised_den_and_leading_zeros():
    """den = [2, 6] is the same G as [1, 3] / 2; leading zero coefficients are dropped."""
    c = _design_with_stages([{"type": "tf", "num": [0, 1, 2], "den": [2, 6]}]).controller
    _same_tf(c.tf, 2.0 * control.tf([1, 2], [2, 6]))
    assert c.den[0] == 1.0


def test_tf_stage_in_series_with_others():
    stages = [{"type": "lead", "tau": "0.5 s"},
              {"type": "tf", "num": [1, 2], "den": [1, 3]},
              {"type": "lowpass2", "omega": "4 rad/s", "zeta": 0.5},
              {"type": "integral", "omega": 0.2}]
    c = _design_with_stages(stages, gain="3 N*m/rad").controller
    s = control.tf("s")
    expected = 3.0 * (1 + 0.5 * s) * control.tf([1, 2], [1, 3]) * 16 / (s**2 + 4 * s + 16) * (1 + 0.2 / s)
    _same_tf(c.tf, expected)
    assert c.dc_type == 1


def test_delay_stage():
    stages = [{"type": "lowpass1", "omega": "5 rad/s"}, {"type": "delay", "time": "10 ms"}]
    c = _design_with_stages(stages).controller
    assert c.delay == pytest.approx(0.01, rel=1e-15)
    # the rational part is unaffected by the delay
    _same_tf(c.tf, 2.0 * control.tf([5], [1, 5]))
    # G(s) includes exp(-s T)
    w = np.array([0.1, 1.0, 10.0, 100.0])
    expected = 2.0 * 5 / (1j * w + 5) * np.exp(-1j * w * 0.01)
    np.testing.assert_allclose(c(1j * w), expected, rtol=1e-12)


def test_delays_add():
    stages = [{"type": "delay", "time": "10 ms"}, {"type": "lowpass1", "omega": 5},
              {"type": "delay", "time": 0.005}]
    assert _design_with_stages(stages).controller.delay == pytest.approx(0.015, rel=1e-12)


def test_zero_delay_is_allowed():
    c = _design_with_stages([{"type": "delay", "time": "0 s"}]).controller
    assert c.delay == 0.0


def test_stage_constructor_rejects_unknown_type():
    with pytest.raises(ControllerError):
        Stage("wobble", {})


# --- Controller.from_system --------------------------------------------------------

def test_from_system_transfer_function():
    sys = control.tf([3, 1], [2, 3, 5])
    c = Controller.from_system(sys)
    _same_tf(c.tf, sys)
    assert c.delay == 0.0
    assert c.den[0] == 1.0


def test_from_system_with_delay():
    c = Controller.from_system(control.tf([1], [1, 1]), delay=0.02)
    assert c.delay == 0.02
    np.testing.assert_allclose(c(2j), np.exp(-2j * 0.02) / (2j + 1), rtol=1e-12)


def test_from_system_state_space():
    A = [[0.0, 1.0], [-4.0, -1.0]]
    B = [[0.0], [1.0]]
    C = [[2.0, 0.5]]
    D = [[0.3]]
    sys = control.ss(A, B, C, D)
    c = Controller.from_system(sys)
    # independent evaluation: C (sI - A)^-1 B + D
    for s in (0.5j, 1j, 3 + 2j, 20j):
        g = (np.array(C) @ np.linalg.solve(s * np.eye(2) - np.array(A), np.array(B)) + np.array(D))[0, 0]
        assert complex(c(s)) == pytest.approx(complex(g), rel=1e-10)


@pytest.mark.parametrize("sys", [
    control.ss([[-1.0]], [[1.0, 0.0]], [[1.0]], [[0.0, 0.0]]),          # 2 inputs
    control.ss([[-1.0]], [[1.0]], [[1.0], [2.0]], [[0.0], [0.0]]),      # 2 outputs
    control.tf([[[1], [1]]], [[[1, 1], [1, 2]]]),                       # 1x2 transfer matrix
], ids=["ss-2-inputs", "ss-2-outputs", "tf-1x2"])
def test_from_system_rejects_mimo(sys):
    with pytest.raises(ControllerError, match="SISO"):
        Controller.from_system(sys)


@pytest.mark.parametrize("sys", [
    control.tf([1], [1, -0.5], dt=0.1),
    control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.01),
], ids=["tf-dt-0.1", "ss-dt-0.01"])
def test_from_system_takes_discrete_time_as_a_digital_controller(sys):
    """A discrete system is a digital controller at its dt (tests/test_notebook_api.py has the details)."""
    c = Controller.from_system(sys)
    assert c.sampling is not None and c.sampling.sample_time == sys.dt


def test_from_system_rejects_discrete_time_without_a_sample_time():
    with pytest.raises(ControllerError, match="sample time"):
        Controller.from_system(control.tf([1], [1, -0.5], True))


@pytest.mark.parametrize("obj", [np.array([1.0, 2.0]), 3.0, "s+1"])
def test_from_system_rejects_non_systems(obj):
    with pytest.raises(ControllerError):
        Controller.from_system(obj)


def test_from_system_rejects_improper():
    with pytest.raises(ControllerError, match="proper"):
        Controller.from_system(control.tf([1, 0, 0], [1, 1]))


def test_controller_error_is_a_value_error():
    assert issubclass(ControllerError, ValueError)
    assert issubclass(ConfigError, ValueError)
