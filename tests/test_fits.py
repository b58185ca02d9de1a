"""Mode fits that cannot mistake one mode for another, and the reference they are compared with.

Every simulated fit here is checked against the exact root of the model simulated
(``analyze``'s net root, the z-domain root of a sampled loop, the open-loop root).
Tolerances: 5 % on a flexible mode's damping ratio and 2 % on the nutation time
constant, as the issue states them, not widened. The simulations are
deterministic, so the fits' standard errors are far below those tolerances
(1e-9 to 1e-3 of the value) and a max(5 %, 3 sigma) tolerance is not needed; for
the linear model, whose exact root *is* the reference, the error must also lie
within 3 stated standard errors. Where a test shows the old extrema fit
(:func:`dualspin.core.fit.fit_decay`, what ``simulate`` used before) failing on
the same signal, it proves the test would have failed on the old code.
"""

from __future__ import annotations

import inspect
import json
import math

import numpy as np
import pytest

from dualspin import analyze, load_example
from dualspin.config import design_from_dict, to_toml
from dualspin.core import nonlinear as nl
from dualspin.core.fit import DecayFit, fit_decay, fit_mode
from dualspin.simulate import SimOptions, exact_reference, simulate

from . import forkcli


def _vehicle(frequency="1.3 Hz", effective_inertia=10.0, zeta=0.002, **extra):
    """An SI dual-spin vehicle: nutation at 3.44 rad/s beside one payload mode."""
    raw = {"name": "two excited modes",
           "vehicle": {"Ixx": 1400.0, "Iyy": 1350.0, "Izz_payload": 150.0, "Izz_rotor": 900.0,
                       "Ixz_payload": 40.0, "spin_rate": "50 rpm"},
           "controller": {"gain": 17.0, "stages": [{"type": "lead", "tau": "4 s"},
                                                   {"type": "integral", "omega": "0.05 rad/s"},
                                                   {"type": "lowpass2", "omega": "6 rad/s", "zeta": 0.7}]},
           "flex_modes": [{"frequency": frequency, "effective_inertia": effective_inertia, "zeta": zeta}]}
    return design_from_dict(raw | extra)


@pytest.fixture(scope="module")
def both():
    """Nutation (874.7 s) and a 1.3 Hz mode (0.163 % net, the loop drives it slightly), both stable."""
    d = _vehicle()
    return d, analyze(d.vehicle, d.controller)


@pytest.fixture(scope="module")
def driven():
    """A 2.2 Hz mode with no structural damping that the loop drives unstable (it grows beside nutation)."""
    d = _vehicle("2.2 Hz", 30.0, 0.0)
    return d, analyze(d.vehicle, d.controller)


def _digital():
    raw = json.loads(json.dumps(load_example("paper_despin").raw))
    raw["controller"]["sample_time"] = "0.1 s"
    return design_from_dict(raw)


# --- simulated fits against the exact roots --------------------------------------------------

@pytest.mark.parametrize("model", ["linear", "nonlinear"])
@pytest.mark.parametrize("duration", [300.0, 1500.0])
def test_flex_mode_fit_beside_an_excited_nutation(both, model, duration):
    d, a = both
    nut, mode = a.nutation, a.flex_modes[0]
    assert nut.stable and mode.stable and mode.verdict["loop_effect"] == "drives"
    r = simulate(d, SimOptions(model=model, duration=duration))
    f = r.flex_fits[0]
    exact = mode.damping_ratio_net_exact
    assert f.damping_ratio == pytest.approx(exact, rel=0.05)
    assert f.frequency == pytest.approx(mode.net.root.imag, rel=0.005)      # fitted, not copied
    assert f.frequency != mode.net.root.imag
    assert f.warning is None
    if model == "linear":
        assert abs(f.damping_ratio - exact) <= 3 * f.damping_ratio_sigma
    # and the nutation beside it
    assert r.tau_fit == pytest.approx(nut.tau_net_exact, rel=0.02)
    # the old extrema fit on the same q(t) reads the nutation's beat: off by more than 5 %
    old = fit_decay(r.t, r.modal[:, 0], f.t_start)
    assert abs(old.damping_ratio / exact - 1) > 0.05
    out = r.to_dict()
    assert out["flex_fits"][0]["sigma"] == out["flex_fits"][0]["damping_ratio_sigma"] > 0
    assert out["reference"]["flex_relative_difference"][0] == pytest.approx(f.damping_ratio / exact - 1)


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
def test_nutation_fit_beside_a_driven_growing_mode(driven, model):
    d, a = driven
    mode = a.flex_modes[0]
    assert mode.verdict["loop_effect"] == "drives" and not mode.stable
    r = simulate(d, SimOptions(model=model, duration=900.0))
    q = np.abs(r.modal[:, 0])
    assert q[-500:].max() > 100 * q[:500].max()                 # the mode grows beside the nutation
    nf = r.nutation_fit
    assert nf.tau == pytest.approx(a.nutation.tau_net_exact, rel=0.02)
    assert nf.frequency == pytest.approx(a.nutation.net.root.imag, rel=0.005)
    assert nf.warning is None
    # the growing mode is measured too, on q
    assert r.flex_fits[0].damping_ratio == pytest.approx(mode.damping_ratio_net_exact, rel=0.05)
    # the old extrema fit of omega_x reads the growing mode instead
    old = fit_decay(r.t, r.omega[:, 0], nf.t_start)
    assert abs(old.tau / a.nutation.tau_net_exact - 1) > 0.02 or abs(old.frequency / nf.frequency - 1) > 0.05


def test_unexcited_nutation_is_flagged_not_taken_from_the_driven_mode(driven):
    d, a = driven
    r = simulate(d, SimOptions(model="linear", duration=900.0, nutation_rate=0.0))
    nf = r.nutation_fit
    # only the modal displacement excites the nutation, through the coupling: measured at the
    # nutation's frequency and flagged
    assert "not excited by the initial condition" in nf.warning
    assert nf.frequency == pytest.approx(a.nutation.net.root.imag, rel=0.005)
    assert r.to_dict()["nutation_fit"]["warning"] == nf.warning
    old = fit_decay(r.t, r.omega[:, 0], nf.t_start)               # the old fit: the flexible mode
    assert old.frequency == pytest.approx(a.flex_modes[0].net.root.imag, rel=0.01)


def test_nothing_fitted_when_nothing_is_excited():
    r = simulate(load_example("paper_despin"), SimOptions(model="linear", duration=300.0, nutation_rate=0.0))
    assert r.nutation_fit is None and r.tau_fit is None
    assert "not excited" in r.fit_failures["nutation"]
    out = r.to_dict()
    assert out["tau_fit_s"] is None and out["nutation_fit"]["tau_s"] is None
    assert "not excited" in out["nutation_fit"]["warning"]
    assert out["reference"]["relative_difference"] is None


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
def test_reference_of_a_digital_loop_is_the_z_domain_root(model):
    d = _digital()
    a = analyze(d.vehicle, d.controller)
    z = a.sampled["modes"][0]
    r = simulate(d, SimOptions(model=model, duration=900.0), analysis=a)
    ref = r.to_dict()["reference"]
    assert "z-domain" in ref["model"]
    assert ref["tau_s"] == pytest.approx(z["tau_net_exact_s"], rel=1e-9)
    assert r.tau_fit == pytest.approx(ref["tau_s"], rel=0.01)
    assert abs(ref["relative_difference"]) < 0.01
    assert ref["relative_difference"] == pytest.approx(r.tau_fit / ref["tau_s"] - 1)
    # the continuous root, the old reference, is 8 % away
    assert abs(r.tau_fit / a.nutation.tau_net_exact - 1) > 0.05


def test_open_loop_reference_is_the_open_loop_root():
    raw = load_example("paper_despin").raw | {"passive": {"time_constant": "-300 s"}}
    d = design_from_dict(raw)
    n = analyze(d.vehicle, d.controller).nutation.to_dict()
    r = simulate(d, SimOptions(model="linear", duration=200.0, controller=False))
    ref = r.to_dict()["reference"]
    assert "open-loop" in ref["model"]
    assert ref["tau_s"] == pytest.approx(-1 / n["open_root_re"])
    assert abs(ref["relative_difference"]) < 0.01 and ref["tau_s"] < 0
    assert n["tau_net_exact_s"] > 0                       # the closed-loop root would be the wrong sign


def test_reference_names_the_damper_and_uses_the_net_root():
    raw = load_example("paper_despin").raw | {
        "damper": {"mass": "5 kg", "position": ["0 m", "1.5 m", "0.8 m"], "axis": [1, 0, 0],
                   "stiffness": "9 N/m", "damping": "4 N*s/m"}}
    d = design_from_dict(raw)
    a = analyze(d.vehicle, d.controller)
    ref = exact_reference(d, SimOptions(model="linear"), a)
    assert "damper" in ref.model
    assert ref.roots["nutation"] == a.nutation.net.root


# --- the command line ----------------------------------------------------------------------

def _cli(tmp_path, design, *args):
    f = tmp_path / "d.toml"
    f.write_text(to_toml(design.raw))
    return forkcli.run(["simulate", str(f), *args], check=True)


def test_simulate_json_keeps_its_keys_and_adds_reference_and_warnings(tmp_path, both):
    d, a = both
    out = json.loads(_cli(tmp_path, d, "--model", "linear", "--duration", "300", "--json").stdout)
    for k in ("model", "tau_fit_s", "flex_damping_fit", "momentum_drift", "flex_fits", "nutation_fit",
              "tau_fit_sigma_s", "flex_damping_fit_sigma", "warnings", "analysis", "reference"):
        assert k in out
    for k in ("frequency_rad_s", "damping_ratio", "sigma", "warning", "damping_ratio_sigma", "tau_s"):
        assert k in out["flex_fits"][0]
    ref = out["reference"]
    for k in ("model", "tau_s", "flex_damping", "relative_difference", "flex_relative_difference"):
        assert k in ref
    assert ref["tau_s"] == pytest.approx(a.nutation.tau_net_exact)
    assert ref["flex_damping"][0] == pytest.approx(a.flex_modes[0].damping_ratio_net_exact)
    assert abs(ref["flex_relative_difference"][0]) < 0.05


def test_simulate_text_quotes_the_reference_the_fitted_frequency_and_warnings(tmp_path, driven):
    text = _cli(tmp_path, _digital(), "--model", "linear").stdout
    assert "reference: the exact z-domain root of the sampled loop" in text
    assert "vs the exact root" not in text
    text = _cli(tmp_path, driven[0], "--model", "linear", "--nutation-rate", "0").stdout
    f = driven[1].nutation.net.root.imag
    assert f"at {f:.4g}"[:-1] in text                          # the fitted nutation frequency
    assert "warning: the nutation was not excited by the initial condition" in text


# --- the fit itself, on known signals --------------------------------------------------------

S_NUT, S_MODE = complex(-0.0011432, 3.44209), complex(-0.0137566, 8.464257)


def _two_modes(t, a_nut=1e-4, a_mode=1e-3):
    return (a_nut * np.exp(S_NUT.real * t) * np.cos(S_NUT.imag * t)
            + a_mode * np.exp(S_MODE.real * t) * np.cos(S_MODE.imag * t + 0.3) + 1e-5 * np.exp(-0.05 * t))


def _zeta(s):
    return -s.real / abs(s)


@pytest.mark.parametrize("duration", [300.0, 1500.0])
def test_each_of_two_damped_sinusoids_is_recovered(duration):
    t = np.linspace(0, duration, int(duration * 32) + 1)
    x = _two_modes(t)
    fm = fit_mode(t, x, S_MODE.imag, [S_NUT.imag])
    fn = fit_mode(t, x, S_NUT.imag, [S_MODE.imag])
    assert fm.rate == pytest.approx(-S_MODE.real, rel=1e-6) and fm.warning is None
    assert fm.frequency == pytest.approx(S_MODE.imag, rel=1e-9)
    assert fn.rate == pytest.approx(-S_NUT.real, rel=1e-6) and fn.warning is None
    assert fm.damping_ratio == pytest.approx(_zeta(S_MODE), rel=1e-6)
    assert abs(fit_decay(t, x).damping_ratio / _zeta(S_MODE) - 1) > 0.05        # the extrema fit cannot


def test_a_growing_mode_is_fitted_from_where_it_is_large():
    t = np.linspace(0, 600, 24001)
    x = 1e-6 * np.exp(0.0074 * t) * np.cos(15.47 * t) + 1e-3 * np.exp(-0.001 * t) * np.cos(3.44 * t)
    f = fit_mode(t, x, 15.47, [3.44])
    assert f.rate == pytest.approx(-0.0074, rel=1e-6) and f.damping_ratio < 0 and f.tau < 0


def test_standard_errors_are_honest_with_noise():
    """200 noisy realisations: the spread of the fitted rate matches the stated standard error."""
    rng = np.random.default_rng(7)
    t = np.linspace(0, 200, 8001)
    clean = np.exp(-0.02 * t) * np.cos(3.0 * t) + 0.5 * np.exp(-0.01 * t) * np.cos(7.0 * t + 0.3)
    fits = [fit_mode(t, clean + 0.01 * rng.standard_normal(t.size), 7.0, [3.0], noise=0.0) for _ in range(200)]
    rates = np.array([f.rate for f in fits])
    stated = np.mean([f.rate_sigma for f in fits])
    assert rates.mean() == pytest.approx(0.01, abs=3 * stated / math.sqrt(200) + 1e-6)
    assert 0.7 < rates.std() / stated < 1.4
    zs = np.array([f.damping_ratio for f in fits])
    assert 0.7 < zs.std() / np.mean([f.damping_ratio_sigma for f in fits]) < 1.4


def test_unexcited_mode_is_not_fitted_onto_another():
    t = np.linspace(0, 300, 9601)
    x = 1e-3 * np.exp(-0.01 * t) * np.cos(8.46 * t)              # only the flexible mode
    f = fit_mode(t, x, 3.44, [8.46])                              # look for nutation
    assert not f.ok and "not excited" in f.warning
    assert f.to_dict()["damping_ratio"] is None and f.to_dict()["warning"] == f.warning
    assert not fit_mode(t, np.zeros_like(t), 3.44).ok


def test_two_modes_within_the_filter_band_warn():
    t = np.linspace(0, 100, 4001)
    x = np.exp(-0.01 * t) * np.cos(8.0 * t) + np.exp(-0.02 * t) * np.cos(8.05 * t)
    f = fit_mode(t, x, 8.0, [8.05])
    assert f.warning is not None and "within the filter band" in f.warning


def test_a_fitted_frequency_far_from_the_expected_one_warns():
    t = np.linspace(0, 300, 12001)
    f = fit_mode(t, np.exp(-0.01 * t) * np.cos(8.46 * t), 9.5)
    assert f.ok and f.frequency == pytest.approx(8.46, rel=1e-6)
    assert "far from the expected" in f.warning


def test_short_records_are_fitted_on_the_raw_signal_flagged_or_refused():
    def signal(t):
        return np.exp(-0.1 * t) * np.cos(3.0 * t) + 0.3 * np.exp(-0.02 * t)      # a slow real root too
    t = np.linspace(0, 1.5, 151)                                  # less than a cycle: refused
    f = fit_mode(t, signal(t), 3.0, [-0.02 + 0j])
    assert not f.ok and "too short" in f.warning
    t = np.linspace(0, 6, 601)                                    # 2.9 cycles: least squares, flagged
    f = fit_mode(t, signal(t), 3.0, [-0.02 + 0j], expected_rate=0.12)
    assert f.rate == pytest.approx(0.1, rel=1e-6) and "cycles" in f.warning and "least squares" in f.warning
    assert fit_decay(t, signal(t)) is None or abs(fit_decay(t, signal(t)).rate / 0.1 - 1) > 0.05
    t = np.linspace(0, 60, 6001)                                  # 29 cycles: filtered, clean; the
    f = fit_mode(t, signal(t), 3.0, [-0.02 + 0j])                 # 60 s allow a 76 dB filter only
    assert f.rate == pytest.approx(0.1, rel=1e-4) and f.warning is None and f.method == "demodulation"


def test_a_close_component_in_a_short_record_is_fitted_jointly():
    """Two roots 0.06 rad/s apart in a 50 s record (no filter separates them): the model's
    roots fitted jointly, the error inside the stated uncertainty (or at round-off)."""
    s1, s2 = complex(-0.0669, 1.5404), complex(-0.1165, 1.6024)
    t = np.linspace(0, 50, 2001)
    x = np.exp(s1.real * t) * np.cos(s1.imag * t) + 0.8 * np.exp(s2.real * t) * np.sin(s2.imag * t)
    f = fit_mode(t, x, s1.imag, [s2], expected_rate=-s1.real * 1.1)
    assert f.rate == pytest.approx(-s1.real, rel=1e-8) and "filter band" in f.warning
    assert abs(f.rate + s1.real) <= max(3 * f.rate_sigma, 1e-12)
    g = fit_mode(t, x, s1.imag, [s2.imag])                       # only its frequency given: still near
    assert g.rate == pytest.approx(-s1.real, rel=0.05)


def test_fit_mode_rejects_bad_input():
    t = np.linspace(0, 10, 101)
    with pytest.raises(ValueError):
        fit_mode(t, np.cos(t), 0.0)
    with pytest.raises(ValueError):
        fit_mode(t ** 1.1, np.cos(t), 1.0)


def test_decay_fit_dictionary_keeps_its_keys_and_adds_warning_and_sigma():
    d = DecayFit(0.01, 1e-4, 2.0, 10, 0.0, 100.0).to_dict()
    for k in ("tau_s", "tau_sigma_s", "rate_per_s", "rate_sigma_per_s", "frequency_rad_s", "damping_ratio",
              "damping_ratio_sigma", "n_extrema", "t_start_s", "t_end_s", "warning", "sigma"):
        assert k in d
    assert d["warning"] is None and d["sigma"] == d["damping_ratio_sigma"]


# --- the nonlinear model's named parameters and state layout ----------------------------------

def test_state_layout_names_every_block_once():
    L = nl.state_layout(2, 3, True)
    blocks = ["quaternion", "omega", "rotor_rate", "q", "qdot", "controller", "damper_u", "damper_udot"]
    idx = np.concatenate([np.arange(L.size)[L.span(b)] for b in blocks])
    assert np.array_equal(idx, np.arange(L.size))                 # contiguous, no overlap, nothing left
    assert L.size == 8 + 2 * 2 + 3 + 2 and nl.state_layout(2, 3, False).size == 15


def test_pack_takes_numbers_not_a_damper_object():
    assert "damper" not in inspect.signature(nl.pack).parameters
    P = nl.pack(np.eye(3), 1.0, [0.5], [0.01], [8.0], np.zeros((1, 1)), [1.0], 0.0, 1.0,
                damper_mass=2.0, damper_position=[0.0, 1.0, 0.5], damper_axis=[1.0, 0.0, 0.0],
                damper_stiffness=9.0, damper_damping=4.0)
    assert isinstance(P, nl.Params) and P.damper_mass == 2.0 and P.layout.has_damper
    assert P.layout == nl.state_layout(1, 1, True)
    assert P._replace(torque_held=3.0).torque_held == 3.0
