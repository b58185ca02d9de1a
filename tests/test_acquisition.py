"""The despin acquisition (``dualspin simulate CONFIG --scenario acquisition``, :mod:`dualspin.scenario`):
the paper's example 1 vehicle starts all-spun, the motor despins the payload under its torque limit and
hands over to the pointing loop. The angular momentum is conserved through the manoeuvre (the motor is
internal); the despin time is the rigid single-axis estimate; the rotor ends at the nominal spin rate;
bad input names its key."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dualspin.cli import main
from dualspin.config import design_from_dict
from dualspin.errors import ConfigError
from dualspin.hardware import Acquisition
from dualspin.scenario import acquire, all_spun_state
from dualspin.simulate import SimOptions

from . import forkcli

LIMIT = 20.0        # N m: a fast despin of example 1 (the loop's own demand at 0.005 rad/s is ~0.34 N m)


def _raw(**tables) -> dict:
    import tomllib
    from importlib import resources

    d = tomllib.loads((resources.files("dualspin") / "data" / "paper_despin.toml").read_text("utf-8"))
    d.update(tables)
    return d


@pytest.fixture(scope="module")
def design():
    return design_from_dict(_raw(motor={"torque_limit": LIMIT}), "paper_despin.toml")


@pytest.fixture(scope="module")
def run(design):
    return acquire(design, SimOptions(duration=650.0))


def test_momentum_is_conserved_through_the_manoeuvre(run):
    assert run.despin_time_s is not None
    assert run.sim.momentum_drift < 1e-9
    assert run.sim.t[-1] == pytest.approx(650.0, abs=0.1)


def test_the_all_spun_start_has_the_nominal_momentum(design, run):
    """|H| = Izz^R Omega (the despun vehicle's), about the principal axis tilted from the payload z axis."""
    v = design.vehicle
    H0 = np.linalg.norm(run.sim.momentum[0])
    assert H0 == pytest.approx(v.rotor_momentum, rel=1e-12)
    assert run.sim.omega[0, 2] == pytest.approx(run.sim.rotor_rate[0], rel=1e-15)     # spun together
    assert run.sim.cone_angle_deg[0] == pytest.approx(math.degrees(run.tilt), rel=1e-9)
    # without Ixz: Omega_0 = h / (Izz^P + Izz^R), no tilt
    raw = _raw(motor={"torque_limit": LIMIT})
    raw["vehicle"]["Ixz_payload"] = 0.0
    v0 = design_from_dict(raw).vehicle
    w, ws, tilt = all_spun_state(v0)
    assert tilt == 0 and ws == pytest.approx(v0.rotor_momentum / (v0.Izz_payload + v0.Izz_rotor), rel=1e-14)


def test_the_despin_time_is_the_saturated_then_linear_rate_loop(design, run):
    """Izz^P w' = clip(-K w, +-T_L): at the limit down to w = T_L / K, then exponential (time constant
    Izz^P / K) down to the hand-over rate: the rigid single-axis estimate (no Ixz coupling, hence 5 %)."""
    v, acq = design.vehicle, Acquisition()
    K = acq.gain(v.Izz_payload, abs(v.s_o))
    w0 = run.sim.omega[0, 2]
    estimate = v.Izz_payload * (w0 - LIMIT / K) / LIMIT + v.Izz_payload / K * math.log(LIMIT / K / acq.handover_rate)
    assert run.despin_time_s == pytest.approx(estimate, rel=0.05)
    assert run.rate_gain == K


def test_the_rotor_ends_at_the_nominal_spin_with_the_payload_held(design, run):
    """H is conserved: with the payload despun and the nutation damped, Izz^R w_s = h, so the rotor
    ends at the nominal spin rate and the momentum exchanged is Izz^R (Omega - w_s(0))."""
    v = design.vehicle
    assert run.sim.cone_angle_deg[-1] < 0.5
    assert run.sim.rotor_rate[-1] == pytest.approx(v.spin_rate, rel=1e-4)
    assert run.momentum_exchanged == pytest.approx(v.Izz_rotor * (v.spin_rate - run.sim.rotor_rate[0]), rel=1e-3)
    assert run.final_pointing_error_deg < 0.5
    assert run.sim.peak_cone_angle_deg > math.degrees(run.tilt)     # the despin raises a nutation
    # the rate loop ran at the limit, and the torque never exceeded it
    assert run.sim.peak_motor_torque <= LIMIT * (1 + 1e-12)
    assert run.sim.saturation_time_s > 0.3 * run.despin_time_s


def test_the_json_text_csv_and_figure(tmp_path):
    import tomlkit

    f = tmp_path / "acq.toml"
    f.write_text(tomlkit.dumps(_raw(motor={"torque_limit": f"{LIMIT} N*m"}, acquisition={"handover_rate": "2 deg/s"})),
                 "utf-8")
    png, csv = tmp_path / "acq.png", tmp_path / "acq.csv"
    p = forkcli.run(["simulate", str(f), "--scenario", "acquisition", "--duration", "200", "--json", "--plot", str(png),
                     "--csv", str(csv)], timeout=120)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    for key in ("despin_time_s", "peak_cone_angle_deg", "final_pointing_error_deg", "momentum_drift",
                "momentum_exchanged_n_m_s"):
        assert isinstance(out[key], float), key
    assert out["scenario"] == "acquisition" and out["handover_rate_rad_s"] == pytest.approx(math.radians(2))
    assert png.stat().st_size > 10_000 and csv.read_text().startswith("t_s,")
    import jsonschema
    from importlib import resources

    schema = json.loads((resources.files("dualspin") / "data" / "schema" / "simulate.schema.json").read_text())
    jsonschema.validate(out, schema)
    text = forkcli.run(["simulate", str(f), "--scenario", "acquisition", "--duration", "100"], timeout=120).stdout
    assert "despin time" in text and "momentum exchanged" in text and "final pointing error" in text


BAD = [   # (tables, argv extra, key)
    ({}, [], "motor.torque_limit"),
    ({"motor": {"friction_viscous": 0.01}}, [], "motor.torque_limit"),
    ({"motor": {"torque_limit": 5}}, ["--model", "linear"], "--model"),
    ({"motor": {"torque_limit": 5}}, ["--nutation-rate", "0.01"], "--nutation-rate"),
    ({"motor": {"torque_limit": 5}}, ["--open-loop"], "--open-loop"),
    ({"motor": {"torque_limit": 5}, "acquisition": {"rate_gain": -1}}, [], "acquisition.rate_gain"),
    ({"motor": {"torque_limit": 5}, "acquisition": {"handover": 1}}, [], "acquisition.handover"),
]


@pytest.mark.parametrize("tables,extra,key", BAD, ids=[f"{b[2]}-{i}" for i, b in enumerate(BAD)])
def test_bad_input_is_one_line_naming_the_key(tables, extra, key, tmp_path, capsys):
    import tomlkit

    f = tmp_path / "bad.toml"
    f.write_text(tomlkit.dumps(_raw(**tables)), "utf-8")
    assert main(["simulate", str(f), "--scenario", "acquisition", *extra]) == 2
    err = capsys.readouterr()
    assert err.out == "" and len(err.err.strip().splitlines()) == 1 and key in err.err


def test_a_single_axis_body_has_no_acquisition(capsys):
    with pytest.raises(ConfigError, match="dual-spin"):
        from dualspin.config import load_example

        d = load_example("paper_pointing")
        acquire(design_from_dict(dict(d.raw, motor={"torque_limit": 1.0})))


def test_a_motor_too_weak_to_hold_the_payload_says_pointing_was_lost():
    """A prolate SI vehicle with dampers on both bodies, passive damping and a 2 N m motor: after the
    hand-over the saturated loop cannot hold the payload through the nutation left by the despin;
    the result says when pointing was lost (the error passed 162 deg) instead of quoting a final
    pointing error as if it held, and says why the momentum drifts ([passive] is an external torque)."""
    raw = {"vehicle": {"Ixx": "900 kg*m**2", "Iyy": "860 kg*m**2", "Izz_payload": "150 kg*m**2",
                       "Izz_rotor": "420 kg*m**2", "Ixz_payload": "18 kg*m**2", "spin_rate": "55 rpm"},
           "controller": {"gain": "120 N*m/rad", "stages": [{"type": "lead", "tau": "2.5 s"},
                                                            {"type": "integral", "omega": "0.08 rad/s"},
                                                            {"type": "lowpass2", "omega": "7 rad/s", "zeta": 0.6}]},
           "dampers": [{"body": "payload", "mass": "2 kg", "position": ["0.9 m", "0 m", "0.6 m"], "axis": [0, 0, 1],
                        "stiffness": "700 N/m", "damping": "8 N*s/m"},
                       {"body": "rotor", "mass": "0.5 kg", "position": ["1.1 m", "0 m", "0 m"], "axis": [0, 0, 1],
                        "stiffness": "400 N/m", "damping": "3 N*s/m"}],
           "passive": {"payload_time_constant": "3000 s"},
           "motor": {"torque_limit": "2 N*m"}}
    r = acquire(design_from_dict(raw), SimOptions(duration=700.0))
    assert r.despin_time_s is not None
    lost = r.pointing_lost_at_s
    assert lost is not None and lost > r.despin_time_s
    assert np.max(np.abs(r.pointing_error_deg)) > 162
    assert any("lost the payload" in w or "lost the azimuth" in w for w in r.warnings)
    d = r.to_dict()
    assert d["pointing_lost_at_s"] == lost and d["momentum_note"] and d["momentum_drift"] > 1e-6


def test_the_held_example_has_no_lost_pointing_and_no_momentum_note(run):
    d = run.to_dict()
    assert d["pointing_lost_at_s"] is None and d["momentum_note"] is None
