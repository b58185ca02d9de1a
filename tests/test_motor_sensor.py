"""The despin motor and the azimuth sensor (``[motor]``, ``[sensor]``, :mod:`dualspin.hardware`).

* configuration: units, absent tables = ideal parts, errors that name the key (exit 2, one line);
* the analysis's saturation check: the torque the linear loop demands at the stated nutation, against
  the torque amplitude a simulation of the same loop applies;
* the nonlinear model: a limit far above the demand changes nothing (1e-9); a limit below it slows the
  decay, and the cone angle then falls on a straight line (not an exponential) at the slope the
  saturation's describing function predicts; the motor lag equals a first-order lowpass stage; viscous
  and Coulomb friction are balanced by the loop; the slew limit holds; the sensor's bias, noise
  (seeded) and quantization.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import dualspin
from dualspin.analysis import analyze, loop_torque_demand
from dualspin.cli import main
from dualspin.config import design_from_dict, load_example
from dualspin.errors import ConfigError, ModelError
from dualspin.hardware import Motor, Sensor

from . import forkcli

FT_LBF = 1.3558179483314004


def _raw(**tables) -> dict:
    """The paper's example 1 as a table, with ``tables`` added (``motor={...}``)."""
    import tomllib
    from importlib import resources

    d = tomllib.loads((resources.files("dualspin") / "data" / "paper_despin.toml").read_text("utf-8"))
    d.update(tables)
    return d


def _design(**tables):
    return design_from_dict(_raw(**tables), "paper_despin.toml")


# --- configuration ------------------------------------------------------------------------------

def test_tables_parse_with_units_and_absent_means_ideal():
    d = _design(motor={"torque_limit": "2 ft*lbf", "friction_viscous": "0.01 N*m*s/rad", "time_constant": "50 ms",
                       "rate_limit": "3 N*m/s", "friction_coulomb": 0.02, "coulomb_rate": "0.5 deg/s"},
                sensor={"sample_time": "0.05 s", "noise": "0.01 deg", "quantization": "1 mrad", "bias": "-0.1 deg",
                        "seed": 11})
    m, s = d.motor, d.sensor
    assert m.torque_limit == pytest.approx(2 * FT_LBF, rel=1e-15)
    assert (m.friction_viscous, m.time_constant, m.rate_limit, m.friction_coulomb) == (0.01, 0.05, 3.0, 0.02)
    assert m.coulomb_rate == pytest.approx(math.radians(0.5), rel=1e-15)
    assert s.noise == pytest.approx(math.radians(0.01), rel=1e-15) and s.quantization == pytest.approx(1e-3)
    assert s.bias == pytest.approx(-math.radians(0.1), rel=1e-15) and s.seed == 11 and s.sample_time == 0.05
    base = load_example("paper_despin")
    assert base.motor is None and base.sensor is None and base.acquisition is None
    assert Motor().is_ideal and Sensor().is_ideal and not Motor(torque_limit=1.0).is_ideal
    assert m.core() == (m.torque_limit, 3.0, 0.01, 0.02, m.coulomb_rate, 0.05)


BAD = [   # (tables, key named, a word of the message)
    ({"motor": {"torque_limit": "-1 N*m"}}, "motor.torque_limit", "positive"),
    ({"motor": {"torque_limit": "1 s"}}, "motor.torque_limit", "torque"),
    ({"motor": {"torque_limit": 1, "rate_limit": "5 N*m/s"}}, "motor.rate_limit", "time_constant"),
    ({"motor": {"friction_viscous": -0.1}}, "motor.friction_viscous", ">= 0"),
    ({"motor": {"coulomb_rate": 0}}, "motor.coulomb_rate", "positive"),
    ({"motor": {"limit": 1}}, "motor.limit", "unknown key"),
    ({"motor": 3}, "motor", "table"),
    ({"sensor": {"noise": "0.01 deg"}}, "sensor.noise", "sensor.sample_time"),
    ({"sensor": {"quantization": "0.01 deg"}}, "sensor.quantization", "sensor.sample_time"),
    ({"sensor": {"sample_time": "0.1 s", "noise": "-1 deg"}}, "sensor.noise", ">= 0"),
    ({"sensor": {"seed": -3}}, "sensor.seed", "integer"),
    ({"sensor": {"seed": 1.5}}, "sensor.seed", "integer"),
    ({"acquisition": {"handover_rate": "-1 deg/s"}}, "acquisition.handover_rate", "positive"),
    ({"acquisition": {"rate_gain": "1 N*m"}}, "acquisition.rate_gain", "torque per angular rate"),
]


@pytest.mark.parametrize("tables,key,word", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_tables_name_the_key(tables, key, word):
    with pytest.raises((ConfigError, ModelError)) as e:     # a ModelError for a non-physical value
        _design(**tables)
    assert e.value.key == key and word in str(e.value)


def test_a_digital_controller_samples_the_sensor_at_its_own_rate():
    raw = _raw(sensor={"noise": "0.01 deg"})
    raw["controller"]["sample_time"] = "0.1 s"
    assert design_from_dict(raw).sensor.period(0.1) == 0.1        # noise with a digital controller: fine
    raw["sensor"]["sample_time"] = "0.05 s"
    with pytest.raises(ConfigError, match="sensor.sample_time"):
        design_from_dict(raw)


def test_the_cli_says_one_line_naming_the_key(tmp_path):
    import tomlkit

    f = tmp_path / "bad.toml"
    f.write_text(tomlkit.dumps(_raw(motor={"torque_limit": 1, "rate_limit": 5})), "utf-8")
    p = forkcli.run(["simulate", str(f), "--duration", "10"], timeout=60)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "motor.rate_limit" in lines[0] and "Traceback" not in p.stderr


# --- the analysis's saturation check --------------------------------------------------------------

def test_analyze_reports_the_demand_and_null_without_a_motor(capsys):
    d = _design(motor={"torque_limit": "0.1 N*m"})
    a = analyze(d.vehicle, d.controller, motor=d.motor, nutation_rate=0.005)
    m = a.to_dict()["motor"]
    assert m["saturates"] is True and m["torque_limit_n_m"] == 0.1 and m["nutation_rate_rad_s"] == 0.005
    # linear in the amplitude, and the same function the analysis calls
    half = analyze(d.vehicle, d.controller, motor=d.motor, nutation_rate=0.0025).motor.demand
    assert half == pytest.approx(m["demand_n_m"] / 2, rel=1e-12)
    assert m["demand_n_m"] == loop_torque_demand(d.controller, d.vehicle.Izz_payload, d.vehicle.Ixz_payload,
                                                 0.005, a.nutation.net.root.imag)
    assert analyze(d.vehicle, d.controller).to_dict()["motor"] is None
    big = _design(motor={"torque_limit": "10 N*m"})
    assert analyze(big.vehicle, big.controller, motor=big.motor).motor.saturates is False
    assert main(["analyze", "paper_despin"]) == 0
    assert "MOTOR" not in capsys.readouterr().out


def test_analyze_text_and_json_through_the_cli(tmp_path, capsys):
    import tomlkit

    f = tmp_path / "m.toml"
    f.write_text(tomlkit.dumps(_raw(motor={"torque_limit": "0.1 N*m"})), "utf-8")
    assert main(["analyze", str(f), "--nutation-rate", "0.3 deg/s"]) == 0
    text = capsys.readouterr().out
    assert "saturates: the loop asks" in text and "from simulation (dualspin simulate)" in text
    assert main(["analyze", str(f), "--json", "--nutation-rate", "0.0001"]) == 0
    m = json.loads(capsys.readouterr().out)["motor"]
    assert m["saturates"] is False and m["nutation_rate_rad_s"] == 0.0001
    assert main(["analyze", str(f), "--nutation-rate", "2 s"]) == 2
    assert "--nutation-rate" in capsys.readouterr().err


def _amplitude_at(t, x, w, t0, t1):
    """Complex-demodulated amplitude of x at frequency w over [t0, t1) (a whole number of periods)."""
    n = int((t1 - t0) * w / (2 * math.pi))
    t1 = t0 + n * 2 * math.pi / w
    m = (t >= t0) & (t < t1)
    return abs(2 * np.mean(x[m] * np.exp(-1j * w * t[m])))


def test_the_demand_is_the_torque_amplitude_the_loop_applies():
    """The analysis's number against the simulated loop: the torque amplitude at the nutation
    frequency over the omega_x amplitude of the same stretch (the linear run: an ideal motor)."""
    from dualspin.simulate import SimOptions, simulate

    d = _design(motor={"torque_limit": "100 N*m"})
    a = analyze(d.vehicle, d.controller, motor=d.motor, nutation_rate=1.0)
    w = a.nutation.net.root.imag
    r = simulate(load_example("paper_despin"), SimOptions(model="linear", duration=400.0))     # ideal parts
    for t0 in (100.0, 250.0):       # past the loop's own transients
        ratio = _amplitude_at(r.t, r.torque, w, t0, t0 + 100) / _amplitude_at(r.t, r.omega[:, 0], w, t0, t0 + 100)
        assert ratio == pytest.approx(a.motor.demand, rel=0.01)


def test_a_linear_run_with_a_motor_says_the_parts_are_ideal():
    from dualspin.simulate import HardwareModelWarning, SimOptions, simulate

    d = _design(motor={"torque_limit": "0.1 N*m"})
    with pytest.warns(HardwareModelWarning):
        r = simulate(d, SimOptions(model="linear", duration=200.0))
    base = simulate(load_example("paper_despin"), SimOptions(model="linear", duration=200.0))
    assert np.array_equal(r.omega, base.omega)          # the linear model: ideal parts
    assert r.saturation_time_s > 0 and any("would saturate" in w for w in r.warnings)
    assert r.to_dict()["saturation_time_s"] == r.saturation_time_s
    assert base.saturation_time_s == 0.0


# --- the nonlinear model -------------------------------------------------------------------------

DUR = 300.0


def _nl(d, duration=DUR, **kw):
    from dualspin.simulate import SimOptions, simulate

    return simulate(d, SimOptions(model="nonlinear", duration=duration, **kw))


@pytest.fixture(scope="module")
def ideal():
    return _nl(load_example("paper_despin"))


def test_a_limit_far_above_the_demand_changes_nothing(ideal):
    d = _design(motor={"torque_limit": "1e4 N*m"})
    r = _nl(d)
    assert r.saturation_time_s == 0
    assert np.max(np.abs(r.omega - ideal.omega)) <= 1e-9 * np.max(np.abs(ideal.omega[:, :2]))
    assert np.max(np.abs(r.torque - ideal.torque)) <= 1e-9 * np.max(np.abs(ideal.torque))
    assert np.max(np.abs(r.commanded_torque - r.torque)) == 0.0
    assert r.peak_motor_torque == pytest.approx(ideal.peak_motor_torque, rel=1e-9)


def _quasi_linear_rate(d, N: float) -> float:
    """Decay rate (1/s) of the nutation envelope of the loop whose torque is N times the commanded one:
    the exact net root of the design with the controller gain scaled by N."""
    c = d.controller
    scaled = dualspin.Controller.from_stages(c.gain * N, c.stages)
    return -analyze(d.vehicle, scaled).nutation.net.root.real


def _describing_function(delta: float) -> float:
    """Gain of the fundamental of a saturation clip(x, +-T_L) driven by a sinusoid of amplitude A,
    delta = T_L / A (Gelb & Vander Velde 1968, ch. 2): 1 for delta >= 1."""
    if delta >= 1:
        return 1.0
    return (2 / math.pi) * (math.asin(delta) + delta * math.sqrt(1 - delta * delta))


@pytest.fixture(scope="module")
def saturated():
    d = _design(motor={"torque_limit": "0.05 N*m"})      # the loop asks ~0.34 N m at 0.005 rad/s
    return d, _nl(d, duration=900.0)


def test_below_the_demand_the_decay_slows_and_the_cone_falls_on_a_line(saturated, ideal):
    """While saturated the torque's fundamental is held at (4/pi) T_L whatever the amplitude, so the
    amplitude falls at a constant rate (describing function; Gelb & Vander Velde 1968): a straight
    line, not an exponential. Fit both to the cone angle over the saturated stretch."""
    d, r = saturated
    assert r.saturation_time_s > 100
    cone, t = r.cone_angle_deg, r.t
    # the decay slows: at 200 s the saturated cone is larger than the unlimited one
    j = np.searchsorted(ideal.t, 200.0)
    assert cone[np.searchsorted(t, 200.0)] > 1.5 * ideal.cone_angle_deg[j]
    sat = np.abs(r.commanded_torque) > d.motor.torque_limit
    end = t[np.flatnonzero(sat)[-1]]          # the last saturated sample
    m = (t >= 20.0) & (t <= end - 20.0)       # the saturated stretch, past the start's transient
    tt, cc = t[m], cone[m]
    line = np.polyfit(tt, cc, 1)
    res_line = np.sqrt(np.mean((np.polyval(line, tt) - cc) ** 2))
    ex = np.polyfit(tt, np.log(cc), 1)
    res_exp = np.sqrt(np.mean((np.exp(np.polyval(ex, tt)) - cc) ** 2))
    assert res_line < 0.25 * res_exp, (res_line, res_exp)
    # the slope, from the describing function: the saturation passes the fundamental N(T_L / A) A of a
    # command of amplitude A (a gain N), so the loop is the linear loop with gain N G. Its command per
    # unit nutation rate is k(N) = loop_torque_demand(N G) / N (the analysis's formula, the theta_z of
    # the loop with N G), so at amplitude a: N = N(T_L / (k(N) a)), solved by fixed-point iteration;
    # that loop's exact root decays the amplitude at sigma(N): d a/dt = -sigma(N) a, and the cone angle
    # (proportional to a: tan(cone) = Ixx a / h) at d(cone)/dt ~ -cone sigma(N).
    v, G = d.vehicle, d.controller
    w = analyze(v, G).nutation.net.root.imag
    tm = 0.5 * (tt[0] + tt[-1])
    cone_m = float(np.polyval(line, tm))
    amp = math.tan(math.radians(cone_m)) * v.rotor_momentum / v.Ixx       # omega_T amplitude at mid-stretch
    N = 1.0
    for _ in range(50):
        k = loop_torque_demand(lambda s: N * G(s), v.Izz_payload, v.Ixz_payload, 1.0, w) / N
        N = _describing_function(d.motor.torque_limit / (k * amp))
    assert 0.1 < N < 0.7            # well inside saturation
    predicted = -cone_m * _quasi_linear_rate(d, N)
    assert line[0] == pytest.approx(predicted, rel=0.05), (line[0], predicted, N)


def test_the_motor_lag_is_a_first_order_lowpass_stage():
    """T_m = T_c / (1 + tau_m s): the same loop as a lowpass1 stage of omega = 1/tau_m in the controller."""
    tau = 0.2
    d = _design(motor={"time_constant": tau})
    raw = _raw()
    raw["controller"]["stages"].append({"type": "lowpass1", "omega": 1 / tau})
    staged = design_from_dict(raw)
    r, s = _nl(d, duration=200.0), _nl(staged, duration=200.0)
    assert np.max(np.abs(r.omega - s.omega)) <= 1e-7 * np.max(np.abs(s.omega[:, :2]))
    assert np.max(np.abs(r.torque - s.torque)) <= 1e-6 * np.max(np.abs(s.torque))
    assert r.momentum_drift < 1e-10


def test_the_slew_limit_holds():
    d = _design(motor={"time_constant": 0.05, "rate_limit": "0.2 N*m/s"})
    r = _nl(d, duration=60.0)
    slope = np.abs(np.diff(r.torque)) / np.diff(r.t)
    assert np.max(slope) <= 0.2 * (1 + 1e-6)
    assert np.max(slope) > 0.19          # and it is reached (the loop asks more)


@pytest.mark.parametrize("motor", [{"friction_viscous": "0.002 N*m*s/rad"},
                                   {"friction_coulomb": "0.05 N*m", "coulomb_rate": "0.01 rad/s"}])
def test_friction_is_balanced_by_the_loop(motor):
    """The rotor drags the payload (w_rel = w_s - w_z ~ the spin rate): at rest the loop's torque
    cancels the friction (integral action), T_m = -T_f, and the momentum stays conserved."""
    d = _design(motor=motor)
    r = _nl(d, duration=600.0, nutation_rate=0.0)
    w_rel = r.rotor_rate[-1] - r.omega[-1, 2]
    Tf = float(d.motor.friction(w_rel))
    assert abs(Tf) > 0.01
    assert r.commanded_torque[-1] == pytest.approx(-Tf, rel=1e-3)
    assert abs(r.torque[-1]) < 1e-3 * abs(Tf)        # applied (motor + friction) on the payload: ~0
    assert r.momentum_drift < 1e-10


def test_a_sensor_bias_is_held_by_the_loop():
    """The loop drives the measured azimuth psi + bias to zero: the payload settles at -bias."""
    bias = math.radians(0.2)
    d = _design(sensor={"bias": bias})
    r = _nl(d, duration=400.0, nutation_rate=0.0)
    assert r.azimuth[-1] == pytest.approx(-bias, rel=1e-3)


def test_sensor_noise_is_seeded_and_quantization_applies():
    base = {"sample_time": "0.05 s", "noise": "0.02 deg", "quantization": "0.01 deg"}
    a = _nl(_design(sensor=dict(base, seed=1)), duration=60.0)
    b = _nl(_design(sensor=dict(base, seed=1)), duration=60.0)
    c = _nl(_design(sensor=dict(base, seed=2)), duration=60.0)
    assert np.array_equal(a.omega, b.omega) and not np.array_equal(a.omega, c.omega)
    s = Sensor(0.05, math.radians(0.02), math.radians(0.01), 0.0, 1)
    assert np.array_equal(s.noise_samples(5), s.noise_samples(50)[:5])
    q = s.quantize(np.array([0.0, 1.2e-4, -2.6e-4]))
    assert np.allclose(q / s.quantization, np.round(q / s.quantization), atol=1e-12)


def test_a_sampled_sensor_is_the_loop_with_half_a_sample_of_delay(ideal):
    """A clean sensor sampled every T and held: for w T << 1 the zero-order hold is a delay of T/2
    (its phase at w is -w T/2; Franklin, Powell & Workman, *Digital Control of Dynamic Systems*,
    1998, sec. 6.2): the fitted tau is the exact root of the loop with a delay stage of T/2."""
    T = 0.05
    r = _nl(_design(sensor={"sample_time": T}))
    raw = _raw()
    raw["controller"]["stages"].append({"type": "delay", "time": T / 2})
    delayed = design_from_dict(raw)
    tau = analyze(delayed.vehicle, delayed.controller).nutation.tau_net_exact
    assert r.tau_fit == pytest.approx(tau, rel=1e-3)
    assert abs(r.tau_fit / ideal.tau_fit - 1) > 0.03       # and the sampling does change the decay


def test_a_digital_loop_saturates_its_held_command_and_reads_the_noisy_sensor():
    raw = _raw(motor={"torque_limit": "0.1 N*m"}, sensor={"noise": "0.01 deg", "seed": 4})
    raw["controller"]["sample_time"] = "0.1 s"
    d = design_from_dict(raw)
    r = _nl(d, duration=120.0)
    assert "sampled-data" in r.model and r.saturation_time_s > 10
    assert np.max(np.abs(r.commanded_torque)) > 0.15                      # the loop asks more ...
    assert r.peak_motor_torque == pytest.approx(0.1, rel=1e-6)            # ... the motor gives the limit
    raw["sensor"]["seed"] = 5
    assert not np.array_equal(_nl(design_from_dict(raw), duration=120.0).omega, r.omega)


def test_the_schemas_name_the_tables_and_the_new_keys(capsys):
    import jsonschema
    from importlib import resources

    from dualspin import config

    def schema(name):
        return json.loads((resources.files("dualspin") / "data" / "schema" / f"{name}.schema.json").read_text())

    defs = schema("config")["$defs"]
    assert set(defs["motor"]["properties"]) == set(config.MOTOR_KEYS)
    assert set(defs["sensor"]["properties"]) == set(config.SENSOR_KEYS)
    assert set(defs["acquisition"]["properties"]) == set(config.ACQUISITION_KEYS)
    d = _design(motor={"torque_limit": "0.1 N*m"})
    jsonschema.validate(analyze(d.vehicle, d.controller, motor=d.motor).to_dict(), schema("analyze"))
    with pytest.raises(jsonschema.ValidationError):       # a wrong motor section fails
        bad = analyze(d.vehicle, d.controller, motor=d.motor).to_dict()
        bad["motor"]["saturates"] = "yes"
        jsonschema.validate(bad, schema("analyze"))
    props = schema("simulate")["properties"]
    for key in ("peak_cone_angle_deg", "peak_motor_torque_n_m", "rms_motor_torque_n_m", "saturation_time_s", "motor"):
        assert key in props


@pytest.mark.parametrize("tables", [{"motor": {"time_constant": "0.15 s"}},
                                    {"sensor": {"sample_time": "0.1 s"}}])
def test_the_reference_is_the_loop_the_run_flies(tables, ideal):
    """A motor lag or a sampled sensor changes the loop's phase at the nutation frequency: the
    simulation's reference adds them (hardware.linear_equivalent) and the fitted tau agrees with it
    to 1 %, while the ideal loop's root is off by more than that (so the check could fail)."""
    d = _design(**tables)
    r = _nl(d)
    ref = r.reference
    assert ("motor lag" in ref.model) == ("motor" in tables) and ("hold" in ref.model) == ("sensor" in tables)
    tau_ref = -1.0 / ref.roots["nutation"].real
    assert r.tau_fit == pytest.approx(tau_ref, rel=0.01)
    tau_ideal = -1.0 / ideal.reference.roots["nutation"].real
    assert abs(r.tau_fit / tau_ideal - 1.0) > 0.03


def test_a_noisy_sensor_is_named_when_a_mode_does_not_decay():
    """With a noisy, quantised sensor the loop holds the flexible mode at a floor: the fit's warning
    says the decay is not exponential and names the sensor as the cause; without the noise the same
    run fits the reference root (so the diagnosis is the sensor's)."""
    import tomllib
    from pathlib import Path

    from dualspin.simulate import SimOptions, simulate

    raw = tomllib.loads((Path(__file__).resolve().parents[1] / "docs" / "examples" / "satellite.toml").read_text())
    clean = simulate(design_from_dict(raw | {"sensor": {"sample_time": "0.02 s"}}),
                     SimOptions(model="nonlinear", duration=600.0))
    f = clean.fits["flex_modes.0"]
    assert f.ok and "sensor" not in (f.warning or "")
    noisy = simulate(design_from_dict(raw | {"sensor": {"sample_time": "0.02 s", "noise": "0.01 deg",
                                                          "quantization": "0.002 deg"}}),
                     SimOptions(model="nonlinear", duration=600.0))
    w = noisy.fits["flex_modes.0"].warning or ""
    assert "not exponential" in w and "sensor's noise" in w, w


def test_analyze_says_which_linear_parts_it_leaves_to_the_simulation(capsys):
    """analyze is of the configured G(s): with a motor lag and a sampled sensor it says they are not
    in it (text and JSON), where simulate's reference adds them; with ideal parts it says nothing."""
    import tomllib
    from importlib import resources

    d = tomllib.loads((resources.files("dualspin") / "data" / "paper_despin.toml").read_text("utf-8"))
    d.update(motor={"torque_limit": "5 N*m", "time_constant": "0.05 s"}, sensor={"sample_time": "0.1 s"})
    from pathlib import Path
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        from dualspin.config import to_toml
        f = Path(tmp) / "hw.toml"
        f.write_text(to_toml(d))
        assert main(["analyze", str(f)]) == 0
        text = capsys.readouterr().out
        assert "the motor lag (0.05 s) and the sensor's hold as a 0.05 s delay are not in it" in text
        assert main(["analyze", str(f), "--json"]) == 0
        m = json.loads(capsys.readouterr().out)["motor"]
        assert m["not_in_this_analysis"] == ["the motor lag (0.05 s)", "the sensor's hold as a 0.05 s delay"]
    assert main(["analyze", "paper_despin"]) == 0
    assert "not in it" not in capsys.readouterr().out
