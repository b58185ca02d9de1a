"""Issue 14, item 4: the time-domain Monte Carlo (``montecarlo --simulate``, :mod:`dualspin.tdmc`).

* each sample's run is the run ``dualspin simulate`` makes of that sample's design (same initial
  state, parameters, output grid, fit), linear and nonlinear, with a damper and a flexible mode;
* the fitted tau against each sample's exact root: to the fit's round-off for the linear model, and
  for the nonlinear model within the amplitude effect, which falls as the square of the amplitude;
* requirements: parsed strictly, P(fail) counted from the per-sample rows, the worst samples;
* the metrics: a torque limit below the loop's demand saturates (peak at the limit, time in
  saturation), far above it changes nothing;
* results identical on any number of workers and on Dask (skipped without dask);
* the JSON validates against ``montecarlo.schema.json`` (which names every key); the CLI's errors.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from dualspin import load_example, tdmc
from dualspin.config import design_from_dict, load
from dualspin.errors import ConfigError
from dualspin.output import dumps

IXZ = "vehicle.Ixz_payload=normal(30, 3) slug*ft**2"
SPIN = "vehicle.spin_rate=normal(70, 2) rpm"
NUT = "initial.nutation_rate=uniform(0.002, 0.008) rad/s"

DAMPER_TOML = """name = "example 1 with a payload damper and a flexible mode"
[vehicle]
Ixx = "1000 slug*ft**2"
Iyy = "1000 slug*ft**2"
Izz_payload = "100 slug*ft**2"
Izz_rotor = "200 slug*ft**2"
Ixz_payload = "30 slug*ft**2"
spin_rate = "70 rpm"
[controller]
gain = "0.6 ft*lbf/deg"
stages = [
  { type = "lead", tau = "3 s" },
  { type = "integral", omega = "0.1 rad/s" },
  { type = "lowpass2", omega = "5 rad/s", zeta = 0.7 },
  { type = "lowpass2", omega = "8 rad/s", zeta = 0.4 },
]
[[flex_modes]]
frequency = "2 Hz"
effective_inertia = "2 slug*ft**2"
zeta = 0.01
[damper]
mass = 5.0
position = [0.0, 1.0, 0.5]
axis = [1.0, 0.0, 0.0]
stiffness = 30.0
damping = 1.0
"""


@pytest.fixture(scope="module")
def despin():
    return load_example("paper_despin")


def _disps(d, *texts):
    return [tdmc.parse_disperse(d, t) for t in texts]


def _chunk(d, disps, opt, n=8, index=0, seed=1, at=()):
    values, cols, _ = tdmc._td_chunk(d, disps, seed, index, n, opt, tuple(at))
    return values, cols


# --- the runs are simulate's ------------------------------------------------------------------------

@pytest.mark.parametrize("model", tdmc.MODELS)
def test_a_sample_is_the_simulate_run_of_its_design(model, tmp_path):
    """One drawn sample against ``simulate`` of the design with the drawn value written in (a damper
    and a flexible mode on board): the same initial state and parameters (nonlinear), fitted tau,
    exact root and peak torque."""
    from dualspin.simulate import SimOptions, simulate

    f = tmp_path / "damper.toml"
    f.write_text(DAMPER_TOML)
    d = load(f)
    values, cols = _chunk(d, _disps(d, IXZ), tdmc.TDOptions(model=model, rtol=1e-10, atol=1e-13,
                                                             samples_per_period=24, duration=300.0), n=1)
    raw = dict(d.raw, vehicle=dict(d.raw["vehicle"], Ixz_payload=float(values["vehicle.Ixz_payload"][0])))
    r = simulate(design_from_dict(raw), SimOptions(model=model, duration=300.0, rtol=1e-10, atol=1e-13))
    assert cols["tau_fit_s"][0] == pytest.approx(r.tau_fit, rel=1e-9)
    assert cols["nutation.tau_net_exact_s"][0] == pytest.approx(r.reference.compare(r)["tau_s"], rel=1e-9)
    # the peak is refined between samples: never below the largest sample, and within the most a sample
    # at 24 per period can miss, 1 - cos(pi/24) = 0.86 %
    peak = np.max(np.abs(r.torque))
    assert peak * (1 - 1e-12) <= cols["peak_motor_torque_n_m"][0] <= peak / math.cos(math.pi / 24)
    if model == "nonlinear":
        from dualspin.params import make_batch

        b = make_batch(d, values)
        Y0, params = tdmc.initial_state(d, b, values, np.full(1, 0.005), np.full(1, 1e-3))
        np.testing.assert_array_equal(Y0[0], r.state0)
        for name in ("J", "delta", "Ac", "Cc", "dampers"):
            np.testing.assert_array_equal(getattr(params[0], name), getattr(r.params, name), err_msg=name)


def test_the_cone_angle_is_the_figures_for_a_rigid_vehicle(despin):
    """Without modes or dampers the payload-frame transverse momentum is (J omega)_xy, so the cone angle
    of :func:`dualspin.core.attitude.cone_angle` is the one the simulation's figure draws."""
    from dualspin.plots import cone_angle_deg
    from dualspin.simulate import SimOptions, simulate

    values, cols = _chunk(despin, _disps(despin, "vehicle.Ixz_payload=normal(30, 1e-9) slug*ft**2"),
                          tdmc.TDOptions(rtol=1e-10, atol=1e-13, samples_per_period=24, duration=200.0), n=1)
    r = simulate(despin, SimOptions(duration=200.0))
    cone = cone_angle_deg(r, despin.vehicle.inertia_matrix())
    assert cols["peak_cone_angle_deg"][0] == pytest.approx(float(np.max(cone)), rel=1e-6)
    assert cols["peak_cone_angle_deg"][0] == pytest.approx(
        math.degrees(math.atan2(despin.vehicle.Ixx * 0.005, despin.vehicle.rotor_momentum)), rel=1e-3)


# --- tau fitted against the exact root ---------------------------------------------------------------

def test_linear_fits_equal_the_exact_roots(despin):
    """The linear model propagated exactly: each fitted tau is its sample's exact net root to the
    fit's own error (a noise-free exponential: about 1e-10 relative), and so are the medians."""
    opt = tdmc.TDOptions(model="linear")
    rows = []
    r = tdmc.run(despin, _disps(despin, IXZ, SPIN, NUT), 24, 5, opt, chunk=12, workers=1,
                 sink=lambda i0, v, c: rows.append(c))
    rel = np.concatenate([c["tau_fit_relative_difference"] for c in rows])
    sigma = np.concatenate([c["tau_fit_error_s"] / c["tau_fit_s"] for c in rows])
    assert np.all(np.abs(rel) < 1e-9) and np.all(sigma < 1e-9)
    out = r.to_dict()
    assert abs(out["median_tau_relative_difference"]) < 1e-9
    assert out["fit_failures"] == out["incomplete_runs"] == 0


def test_nonlinear_fits_agree_within_the_amplitude_effect(despin):
    """The nonlinear runs: median fitted tau within 0.5 % of the median exact root (the issue's
    criterion), each sample within 1e-4 (the nonlinear model departs from its small-amplitude limit,
    the exact root, by about 2.5e-5 at 0.005 rad/s), and that departure vanishes with the amplitude,
    at least in proportion to it (odd orders are allowed: with Ixz^P the flip omega_x -> -omega_x is
    no symmetry): 8 times smaller initial rates, more than 5 times smaller departures."""
    opt = tdmc.TDOptions(model="nonlinear")
    _, big = _chunk(despin, _disps(despin, IXZ, SPIN, "initial.nutation_rate=uniform(0.0079, 0.008) rad/s"), opt)
    _, small = _chunk(despin, _disps(despin, IXZ, SPIN, "initial.nutation_rate=uniform(0.00099, 0.001) rad/s"), opt)
    assert np.median(big["tau_fit_s"]) == pytest.approx(np.median(big["nutation.tau_net_exact_s"]), rel=5e-3)
    assert np.all(np.abs(big["tau_fit_relative_difference"]) < 1e-4)
    ratio = np.abs(big["tau_fit_relative_difference"]) / np.abs(small["tau_fit_relative_difference"])
    assert np.all(ratio > 5)
    # the integration error of the defaults is far below that departure (the fit's error bar)
    _, fine = _chunk(despin, _disps(despin, IXZ, SPIN, "initial.nutation_rate=uniform(0.0079, 0.008) rad/s"),
                     tdmc.TDOptions(rtol=1e-11, atol=1e-14, samples_per_period=24))
    err = np.abs(big["tau_fit_s"] / fine["tau_fit_s"] - 1)
    assert np.all(err < 0.05 * np.abs(fine["tau_fit_relative_difference"]))


# --- requirements --------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, metric, op, limit, at", [
    ("cone_angle_deg<=0.1 at 600s", "cone_angle_deg", "<=", 0.1, 600.0),
    ("cone_angle_deg <= 0.1 deg at 10 min", "cone_angle_deg", "<=", 0.1, 600.0),
    ("tau_fit_s<=300", "tau_fit_s", "<=", 300.0, None),
    ("tau_fit_s < 5 min", "tau_fit_s", "<", 300.0, None),
    ("peak_motor_torque_n_m<0.5", "peak_motor_torque_n_m", "<", 0.5, None),
    ("peak_motor_torque_n_m <= 1 ft*lbf", "peak_motor_torque_n_m", "<=", 1.3558179483314004, None),
    ("peak_cone_angle_deg>0.2", "peak_cone_angle_deg", ">", 0.2, None),
    ("settling_time_s>=100 s", "settling_time_s", ">=", 100.0, None),
])
def test_requirements_parse(text, metric, op, limit, at):
    r = tdmc.parse_requirement(text)
    assert (r.metric, r.op, r.at) == (metric, op, at)
    assert r.limit == pytest.approx(limit, rel=1e-12)


@pytest.mark.parametrize("text", [
    "", "cone_angle_deg<=0.1", "tau_fit_s<=300 at 5s", "foo_s<=1", "tau_fit_s=<3", "tau_fit_s<=abc",
    "tau_fit_s<=inf", "cone_angle_deg<=0.1 at -5s", "tau_fit_s<=3 kg", "peak_cone_angle_deg<=0.1 rad/s",
    "tau_fit_s<=300 and more", "tau_fit_s", "<=300",
])
def test_bad_requirements_are_errors_naming_require(text):
    with pytest.raises(ConfigError) as e:
        tdmc.parse_requirement(text)
    assert e.value.key == "--require" and "\n" not in str(e.value)


@pytest.mark.parametrize("module", ["dualspin.tdmc", "dualspin.core.attitude"])
def test_the_docstring_examples_run(module):
    import doctest
    import importlib

    r = doctest.testmod(importlib.import_module(module))
    assert r.failed == 0 and r.attempted > 0, r


def test_a_failed_measurement_fails_and_tau_compares_decay_rates():
    cols = {"tau_fit_s": np.array([100.0, 400.0, -50.0, np.nan, np.inf]),
            "peak_motor_torque_n_m": np.array([0.1, 0.6, np.nan, 0.2, 0.5])}
    assert tdmc.parse_requirement("tau_fit_s<=300").failed(cols).tolist() == [False, True, True, True, True]
    assert tdmc.parse_requirement("tau_fit_s>=300").failed(cols).tolist() == [True, False, False, True, False]
    assert tdmc.parse_requirement("peak_motor_torque_n_m<0.5").failed(cols).tolist() == [False, True, True, False, True]


def test_p_fail_and_the_worst_samples_come_from_the_rows(despin):
    reqs = [tdmc.parse_requirement(x) for x in ("cone_angle_deg<=0.02 at 300s", "tau_fit_s<=135",
                                                "peak_motor_torque_n_m<0.45")]
    rows = []
    r = tdmc.run(despin, _disps(despin, IXZ, NUT), 30, 2, tdmc.TDOptions(model="linear"), reqs, chunk=8,
                 workers=1, sink=lambda i0, v, c: rows.append({**v, **c}))
    cols = {k: np.concatenate([x[k] for x in rows]) for k in rows[0]}
    out = r.to_dict()
    for req, x, bad in ((reqs[0], cols["cone_angle_deg_at_300s"], cols["cone_angle_deg_at_300s"] > 0.02),
                        (reqs[1], cols["tau_fit_s"], cols["tau_fit_s"] > 135),
                        (reqs[2], cols["peak_motor_torque_n_m"], cols["peak_motor_torque_n_m"] >= 0.45)):
        assert 0 < bad.sum() < 30, req.text           # the case discriminates
        assert out["p_fail"][req.text] == bad.sum() / 30
        worst = out["worst_samples"][req.text]
        assert [w["index"] for w in worst] == list(np.argsort(-x, kind="stable")[:5])
        for w in worst:
            i = w["index"]
            assert w["nutation.tau_exact_s"] == cols["nutation.tau_exact_s"][i]
            assert w["vehicle.Ixz_payload"] == cols["vehicle.Ixz_payload"][i]
    # the cone angle at 300 s lies between the samples around it
    assert np.all(cols["cone_angle_deg_at_300s"] <= cols["peak_cone_angle_deg"])


# --- metrics ------------------------------------------------------------------------------------------

def test_a_torque_limit_below_the_demand_saturates_and_far_above_changes_nothing(despin):
    disps = _disps(despin, IXZ, "initial.nutation_rate=uniform(0.006, 0.008) rad/s")
    opt = tdmc.TDOptions(duration=600.0)
    _, free = _chunk(despin, disps, opt, n=4)
    lim = 0.5 * float(np.min(free["peak_motor_torque_n_m"]))
    raw = dict(despin.raw)
    low = design_from_dict(dict(raw, motor={"torque_limit": lim}))
    high = design_from_dict(dict(raw, motor={"torque_limit": 1e3}))
    _, sat = _chunk(low, _disps(low, IXZ, "initial.nutation_rate=uniform(0.006, 0.008) rad/s"), opt, n=4)
    _, same = _chunk(high, _disps(high, IXZ, "initial.nutation_rate=uniform(0.006, 0.008) rad/s"), opt, n=4)
    assert np.all(free["saturation_time_s"] == 0) and np.all(same["saturation_time_s"] == 0)
    for k in ("tau_fit_s", "peak_motor_torque_n_m", "peak_cone_angle_deg", "settling_time_s"):
        np.testing.assert_allclose(same[k], free[k], rtol=1e-9, err_msg=k)
    assert np.all(sat["saturation_time_s"] > 0)
    assert np.all(sat["peak_motor_torque_n_m"] <= lim * (1 + 1e-9))
    assert np.all(np.isfinite(free["settling_time_s"]))
    assert np.all(sat["settling_time_s"] > free["settling_time_s"])         # a saturated loop damps slower


def test_settling_time_is_where_the_cone_stays_below_the_threshold(despin):
    opt = tdmc.TDOptions(model="linear", settle_cone_deg=0.05)
    rows = []
    tdmc.run(despin, _disps(despin, IXZ), 6, 3, opt, [tdmc.parse_requirement("cone_angle_deg<=1 at 300s")],
             chunk=6, workers=1, sink=lambda i0, v, c: rows.append(c))
    c = rows[0]
    ts = c["settling_time_s"]
    assert np.all((ts > 0) & np.isfinite(ts))
    # exponential decay of the cone angle from its peak: settling ~ tau ln(peak / threshold)
    np.testing.assert_allclose(ts, c["tau_fit_s"] * np.log(c["peak_cone_angle_deg"] / 0.05), rtol=0.05)


# --- reproducibility ------------------------------------------------------------------------------------

def test_results_are_identical_on_any_number_of_workers(despin):
    disps = _disps(despin, IXZ, SPIN, NUT)
    reqs = [tdmc.parse_requirement("tau_fit_s<=135")]
    opt = tdmc.TDOptions(duration=200.0)
    one = tdmc.run(despin, disps, 20, 9, opt, reqs, chunk=7, workers=1).to_dict()
    two = tdmc.run(despin, disps, 20, 9, opt, reqs, chunk=7, workers=2).to_dict()
    assert dumps(one) == dumps(two)
    other = tdmc.run(despin, disps, 20, 10, opt, reqs, chunk=7, workers=1).to_dict()
    assert dumps(other) != dumps(one)           # the seed matters


def test_results_are_identical_on_dask(despin):
    pytest.importorskip("dask.distributed")
    from dualspin.distributed import close, connect

    disps = _disps(despin, IXZ, NUT)
    opt = tdmc.TDOptions(duration=200.0)
    local = tdmc.run(despin, disps, 12, 4, opt, chunk=6, workers=1).to_dict()
    client = connect("local")
    try:
        remote = tdmc.run(despin, disps, 12, 4, opt, chunk=6, client=client).to_dict()
    finally:
        close(client)
    assert dumps(local) == dumps(remote)


# --- JSON, text and errors through the command line --------------------------------------------------

MC = ["montecarlo", "paper_despin", "--simulate", "nonlinear", "--duration", "300", "--samples", "6", "--chunk", "3",
      "--workers", "1", "--disperse", IXZ, "--disperse", NUT, "--require", "cone_angle_deg<=0.05 at 200s",
      "--require", "peak_motor_torque_n_m<0.45"]


@pytest.fixture(scope="module")
def cli_out():
    import contextlib
    import io

    from dualspin.cli import main

    outs = []
    for extra in (["--json"], []):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main(MC + extra) == 0
        outs.append(buf.getvalue())
    return json.loads(outs[0]), outs[1]


def test_the_json_validates_against_the_schema_which_names_every_key(cli_out):
    jsonschema = pytest.importorskip("jsonschema")
    from .test_schemas import _closed, _errors, _schema

    out = cli_out[0]
    s = _schema("montecarlo")
    for schema in (s, _closed(s)):
        assert _errors(jsonschema.Draft202012Validator(schema), out) == []
    broken = dict(out)
    del broken["p_fail"]
    assert _errors(jsonschema.Draft202012Validator(s), broken)
    assert set(out["p_fail"]) == {"cone_angle_deg<=0.05 at 200s", "peak_motor_torque_n_m<0.45"}
    assert {"tau_fit_s", "peak_cone_angle_deg", "peak_motor_torque_n_m", "saturation_time_s",
            "nutation.tau_exact_s"} <= set(out["percentiles"])


def test_the_text_output_has_units(cli_out):
    text = cli_out[1]
    assert "P(fail) cone_angle_deg<=0.05 at 200s:" in text
    assert re.search(r"peak despin motor torque \[N m\]: p1 [0-9.]+ N m", text)
    assert re.search(r"peak nutation cone half-angle \[deg\]: p1 [0-9.]+ deg", text)
    assert re.search(r"nutation.tau_exact_s [0-9.]+ s", text)            # the linear prediction beside
    assert "initial.nutation_rate, uniform, low 0.002 rad/s" in text


@pytest.mark.parametrize("args, key", [
    (["--require", "tau_fit_s<=300"], "--require"),                                           # needs --simulate
    (["--simulate", "nonlinear", "--require", "tau_fit_s<=3 kg"], "--require"),
    (["--simulate", "nonlinear", "--require", "cone_angle_deg<=0.1 at 2000s"], "--require"),  # after the end
    (["--simulate", "linear", "--disperse", "motor.torque_limit=uniform(0.1,0.2)"], "motor.torque_limit"),
    (["--simulate", "nonlinear", "--closed-form"], "--closed-form"),
    (["--simulate", "nonlinear", "--duration", "-5"], "--duration"),
    (["--simulate", "nonlinear", "--settle-cone", "-1"], "--settle-cone"),
    (["--simulate", "nonlinear", "--disperse", "initial.nutation_rate=normal(0.005, 2 kg)"], "initial.nutation_rate"),
    (["--simulate", "nonlinear", "--disperse", "motor.torque_limit=uniform(-1, -0.5)"], "motor.torque_limit"),
    (["--simulate", "nonlinear", "--rtol", "1"], "--rtol"),
])
def test_cli_errors_are_one_line_naming_the_key(args, key, capsys):
    from dualspin.cli import main

    assert main(["montecarlo", "paper_despin", "--samples", "4", "--disperse", IXZ] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err


def test_motor_and_sensor_dispersions_print_in_their_units(capsys):
    """Dispersed [motor]/[sensor] keys have display names and units (the text printed them through a
    registry that did not know them), and a dispersed torque limit changes the time in saturation."""
    from pathlib import Path

    from dualspin.cli import main

    ex = Path(__file__).resolve().parents[1] / "docs" / "examples" / "acquisition.toml"
    rc = main(["montecarlo", str(ex), "--simulate", "nonlinear", "--samples", "6", "--duration", "120",
               "--disperse", "motor.torque_limit=uniform(0.05N*m,0.5N*m)",
               "--disperse", "sensor.noise=uniform(0.001deg,0.01deg)", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    sat = out["percentiles"]["saturation_time_s"]
    assert sat["99"] > sat["1"]
    rc = main(["montecarlo", str(ex), "--simulate", "nonlinear", "--samples", "6", "--duration", "120",
               "--disperse", "motor.torque_limit=uniform(0.05N*m,0.5N*m)",
               "--disperse", "sensor.noise=uniform(0.001deg,0.01deg)"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "motor.torque_limit, uniform, low 0.05 N m, high 0.5 N m" in text
    assert re.search(r"sensor\.noise, uniform, low 0\.001 deg, high 0\.01 deg", text), text
