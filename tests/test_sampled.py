"""Sampled-data controllers: exact z-domain roots, the sampled closed form, simulation, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualspin import ConfigError, analyze, load_example
from dualspin.config import design_from_dict, set_path
from dualspin.sampled import AliasingWarning, exact_z_roots, sampled_closed_form
from dualspin.simulate import SimOptions, simulate

from . import forkcli


def _sampled(T, delay=None, base="paper_despin", prewarp=None):
    raw = set_path(load_example(base).raw, "controller.sample_time", f"{T} s")
    if delay is not None:
        raw = set_path(raw, "controller.compute_delay", f"{delay} s")
    if prewarp is not None:
        raw = set_path(raw, "controller.prewarp", prewarp)
    return design_from_dict(raw)


@pytest.fixture(scope="module")
def continuous_tau():
    d = load_example("paper_despin")
    return analyze(d.vehicle, d.controller).nutation.tau_exact


def _z_tau(d):
    s = exact_z_roots(d.vehicle, d.controller, d.controller.sampling)[1]["nutation"]
    return -1.0 / s.real


@pytest.mark.parametrize("T", [0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2])
def test_sampled_closed_form_matches_exact_z_roots(T):
    d = _sampled(T)
    assert d.vehicle.omega_n * T < 0.5
    tau = _z_tau(d)
    cf = sampled_closed_form(d.vehicle, d.controller, d.controller.sampling, 0)
    assert cf == pytest.approx(tau, rel=0.05)


def test_exact_z_domain_tau_converges_to_continuous(continuous_tau):
    Ts = [0.2, 0.1, 0.05, 0.01, 0.001, 0.0005]
    errs = [abs(_z_tau(_sampled(T)) / continuous_tau - 1) for T in Ts]
    assert errs[4] < 0.01                              # within 1 % at T = 1 ms
    assert all(a > b for a, b in zip(errs, errs[1:]))  # monotone convergence as T -> 0
    assert errs[-1] < 0.6 * errs[-2]                   # first order in T


def test_z_root_is_an_eigenvalue_and_matches_the_sampled_simulation():
    d = _sampled(0.1, delay=0.05)
    a = analyze(d.vehicle, d.controller).to_dict()["sampled"]
    assert a["closed_loop_stable"] and a["compute_delay_s"] == 0.05
    r = simulate(d, SimOptions(model="linear", duration=600.0))
    assert "sampled" in r.model
    assert r.tau_fit == pytest.approx(a["modes"][0]["tau_exact_s"], rel=0.01)
    assert r.momentum_drift < 1e-9


def test_prewarp_moves_the_discrete_controller_phase():
    w = load_example("paper_despin").vehicle.omega_n
    plain, warped = _sampled(0.2), _sampled(0.2, prewarp=f"{w} rad/s")
    assert _z_tau(plain) != pytest.approx(_z_tau(warped), rel=1e-6)


def test_flexible_mode_near_nyquist_warns():
    d = _sampled(0.02, base="paper_pointing")              # mode ~105 rad/s, Nyquist 157 rad/s
    out = analyze(d.vehicle, d.controller).to_dict()["sampled"]
    assert len(out["warnings"]) == 1 and "Nyquist" in out["warnings"][0]
    from dualspin.sampled import check_nyquist
    with pytest.warns(AliasingWarning):
        check_nyquist(d.vehicle, d.controller.sampling)
    far = _sampled(0.001, base="paper_pointing")
    assert analyze(far.vehicle, far.controller).to_dict()["sampled"]["warnings"] == []


def test_nutation_above_nyquist_is_an_error():
    d = _sampled(3.0)
    with pytest.raises(ConfigError) as e:
        analyze(d.vehicle, d.controller)
    assert e.value.key == "controller.sample_time"


@pytest.mark.parametrize("edit,key", [
    ({"sample_time": "3 s"}, "controller.sample_time"),
    ({"sample_time": "-1 s"}, "controller.sample_time"),
    ({"sample_time": "0.1 s", "compute_delay": "0.2 s"}, "controller.compute_delay"),
    ({"compute_delay": "0.01 s"}, "controller.compute_delay"),
    ({"sample_time": "0.1 s", "prewarp": "100 rad/s"}, "controller.prewarp"),
    ({"sample_time": "0.1 kg"}, "controller.sample_time"),
])
def test_bad_sampling_input_is_one_line(tmp_path, edit, key):
    from dualspin.config import to_toml
    raw = load_example("paper_despin").raw
    raw = raw | {"controller": raw["controller"] | edit}
    f = tmp_path / "s.toml"
    f.write_text(to_toml(raw))
    p = forkcli.run(["analyze", str(f)])
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in p.stderr


def test_no_sampling_means_no_sampled_section():
    d = load_example("paper_despin")
    assert analyze(d.vehicle, d.controller).to_dict()["sampled"] is None
    assert math.isfinite(np.pi)


def test_nonlinear_vehicle_with_the_digital_loop_matches_z_roots():
    d = _sampled(0.1, delay=0.05)
    a = analyze(d.vehicle, d.controller).to_dict()["sampled"]["modes"][0]
    r = simulate(d, SimOptions(model="nonlinear", duration=600.0))
    assert r.model == "nonlinear (sampled-data controller)"
    assert r.tau_fit == pytest.approx(a["tau_exact_s"], rel=0.01)
    assert r.momentum_drift < 1e-9
