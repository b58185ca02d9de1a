"""Time simulation against the analysis: the simulated decay matches the exact roots."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from dualspin import analyze, load_example
from dualspin.config import design_from_dict, set_path
from dualspin.core.fit import fit_decay
from dualspin.simulate import SensorModelWarning, SimOptions, simulate

from . import forkcli

MODELS = ["linear", "nonlinear"]


@pytest.fixture(scope="module")
def despin():
    return load_example("paper_despin")


@pytest.mark.parametrize("model", MODELS)
def test_example1_nutation_decay_matches_exact_root(despin, model):
    r = simulate(despin, SimOptions(model=model, duration=900.0, nutation_rate=0.005))
    tau = analyze(despin.vehicle, despin.controller).nutation.tau_exact
    assert r.tau_fit == pytest.approx(tau, rel=0.02)
    assert r.nutation_fit.tau_sigma < 0.01 * tau
    # the motor torque is internal: inertial angular momentum is conserved
    assert r.momentum_drift < 1e-9
    assert r.to_dict()["model"] == model


@pytest.mark.parametrize("model", MODELS)
def test_no_decay_without_the_loop_or_without_product_of_inertia(despin, model):
    off = simulate(despin, SimOptions(model=model, duration=300.0, controller=False))
    assert abs(off.nutation_fit.rate) < 1e-6               # tau_exact would be ~131 s: rate 7.6e-3
    d0 = design_from_dict(set_path(despin.raw, "vehicle.Ixz_payload", 0.0))
    uncoupled = simulate(d0, SimOptions(model=model, duration=300.0))
    assert abs(uncoupled.nutation_fit.rate) < 1e-6
    if model == "linear":
        assert np.allclose(uncoupled.torque, 0.0, atol=1e-12)   # nothing for the loop to see
    else:   # only the second-order kinematic coupling of the coning payload reaches the sensor
        coupled = simulate(despin, SimOptions(model=model, duration=300.0))
        assert np.max(np.abs(uncoupled.torque)) < 0.01 * np.max(np.abs(coupled.torque))


@pytest.mark.parametrize("model", MODELS)
def test_gyrostat_dedamper_needs_the_loop(despin, model):
    """Izz_rotor (200) < I_T (1000 slug ft^2): a rotor-side dedamper destabilises; the loop
    restores stability when Eq. 23 says so, with tau_net as Eq. 21 predicts."""
    for tp, expect_stable in ((-300.0, True), (-100.0, False)):
        d = design_from_dict(despin.raw | {"passive": {"time_constant": f"{tp} s"}})
        n = analyze(d.vehicle, d.controller).nutation.to_dict()
        assert n["gyrostat"] and n["gyrostat_condition_met"] == expect_stable == n["stable"]
        closed = simulate(d, SimOptions(model=model, duration=300.0))
        assert (closed.tau_fit > 0) == expect_stable
        assert closed.tau_fit == pytest.approx(n["tau_net_exact_s"], rel=0.01)
        assert closed.tau_fit == pytest.approx(n["tau_net_s"], rel=0.03)      # Eq. 21, first order
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            opened = simulate(d, SimOptions(model=model, duration=200.0, controller=False))
        assert opened.tau_fit < 0                                             # unstable without the loop
        assert opened.tau_fit == pytest.approx(tp, rel=0.02)


def _pointing(zeta, delta2, notch=True):
    base = load_example("paper_pointing" if notch else "paper_pointing_no_notch").raw
    raw = set_path(set_path(base, "flex_modes.0.zeta", zeta), "flex_modes.0.effective_inertia", f"{delta2} slug*ft**2")
    return design_from_dict(raw)


def test_example2_modal_damping_matches_exact_root():
    """Fig. 10: 0.5 % structural damping; coupled closed-loop damping vs the exact root, uncoupled 0.5 %."""
    d = _pointing(0.005, 4.55)
    r = simulate(d, SimOptions(model="linear"))
    exact = analyze(d.vehicle, d.controller).flex_modes[0].exact.damping_ratio
    assert r.flex_fits[0].damping_ratio == pytest.approx(exact, rel=0.03)
    assert r.flex_fits[0].damping_ratio > 0.009          # the loop adds about 0.48 % (paper: to 1.2 %)
    u = simulate(_pointing(0.005, 0.0), SimOptions(model="linear"))
    assert u.flex_fits[0].damping_ratio == pytest.approx(0.005, rel=0.01)
    assert r.to_dict()["flex_damping_fit"] == [r.flex_fits[0].damping_ratio]


def test_nonlinear_dual_spin_with_flexible_mode_and_damper(despin):
    """Nonlinear model with a payload mode and a physical damper: momentum conserved, modes decay."""
    raw = despin.raw | {"flex_modes": [{"frequency": "2 Hz", "effective_inertia": "3 slug*ft**2", "zeta": 0.01}],
                        "damper": {"mass": "5 kg", "position": ["0 m", "1.5 m", "0.8 m"], "axis": [1, 0, 0],
                                   "stiffness": "9 N/m", "damping": "4 N*s/m"}}
    d = design_from_dict(raw)
    r = simulate(d, SimOptions(model="nonlinear", duration=300.0))
    assert r.momentum_drift < 1e-9
    assert r.damper is not None and np.max(np.abs(r.damper)) > 0
    undamped = simulate(design_from_dict(despin.raw | {"flex_modes": raw["flex_modes"]}),
                        SimOptions(model="nonlinear", duration=300.0))
    # the damper adds nutation damping on top of the loop's
    assert 0 < r.tau_fit < undamped.tau_fit
    assert r.flex_fits[0] is not None and r.flex_fits[0].damping_ratio > 0.005


def test_large_initial_nutation_warns_not_crashes(despin):
    with pytest.warns(SensorModelWarning):
        r = simulate(despin, SimOptions(model="nonlinear", duration=50.0, nutation_rate=3.0))
    assert r.warnings and r.t[-1] > 0


@pytest.mark.parametrize("kw,key", [({"duration": -1.0}, "--duration"), ({"duration": 1e9}, "--duration"),
                                    ({"rtol": 1e-30}, "--rtol"), ({"atol": 0.0}, "--atol"),
                                    ({"rtol": 0.5}, "--rtol"), ({"model": "quantum"}, "--model")])
def test_bad_options_name_the_option(despin, kw, key):
    from dualspin import ConfigError
    with pytest.raises(ConfigError) as e:
        simulate(despin, SimOptions(**kw))
    assert e.value.key == key


def test_decay_fit_recovers_a_known_damped_sinusoid():
    t = np.linspace(0, 60, 6001)
    x = 0.3 * np.exp(-t / 17.0) * np.cos(2.2 * t + 0.4)
    f = fit_decay(t, x)
    assert f.tau == pytest.approx(17.0, rel=1e-4)
    assert f.frequency == pytest.approx(2.2, rel=1e-3)
    zeta = (1 / 17.0) / math.hypot(1 / 17.0, 2.2)
    assert f.damping_ratio == pytest.approx(zeta, rel=1e-3)
    assert fit_decay(t[:10], x[:10]) is None


@pytest.mark.parametrize("damper,key", [
    ({"mass": "3000 kg"}, "damper.mass"),              # more than the vehicle inertia can hold
    ({"stiffness": "-1 N/m"}, "damper.stiffness"),
    ({"axis": [0, 0, 0]}, "damper.axis"),
    ({"position": ["1 m", "2 m"]}, "damper.position"),
    ({"damping": "3 kg"}, "damper.damping"),
])
def test_bad_damper_is_a_one_line_error(tmp_path, damper, key):

    from dualspin.config import to_toml
    base = {"mass": "5 kg", "position": ["0 m", "1.5 m", "0.8 m"], "axis": [1, 0, 0],
            "stiffness": "9 N/m", "damping": "4 N*s/m"}
    f = tmp_path / "d.toml"
    f.write_text(to_toml(load_example("paper_despin").raw | {"damper": base | damper}))
    p = forkcli.run(["simulate", str(f), "--model", "linear"])
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in p.stderr


@pytest.mark.parametrize("args,key", [(["--duration", "-5"], "--duration"), (["--duration", "5 kg"], "--duration"),
                                      (["--rtol", "1e-30"], "--rtol"), (["--nutation-rate", "1 m"], "--nutation-rate")])
def test_bad_simulate_options_exit_2(args, key):
    p = forkcli.run(["simulate", "paper_despin", *args])
    assert p.returncode == 2 and key in p.stderr and len(p.stderr.strip().splitlines()) == 1
