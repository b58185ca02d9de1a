"""Passive damping and the Gyrostat condition (Eqs. 20-23); structural damping of modes."""

from __future__ import annotations

import math

import pytest

from dualspin import PassiveDamping, analyze, load_example

from .conftest import SLUG_FT2, example1_controller, example1_vehicle, pointing_vehicle


@pytest.mark.parametrize("tau_p", [600.0, 150.0, -400.0, -250.0])
def test_tau_net_eq21_matches_exact_root_with_damper(tau_p):
    """Eq. (21) on the closed form against the exact root with the equivalent damper in the model."""
    v = example1_vehicle(passive=PassiveDamping(tau_p))
    n = analyze(v, example1_controller()).nutation.to_dict()
    expect = 1 / (1 / n["tau_closed_form_s"] + 1 / tau_p)
    assert n["tau_net_s"] == pytest.approx(expect, rel=1e-12)
    # first order in r and in 1/(omega_n tau): agreement to about 1 %
    assert n["tau_net_exact_s"] == pytest.approx(n["tau_net_s"], rel=0.015)
    # the despin-loop-only numbers do not move with the damper
    assert n["tau_exact_s"] == pytest.approx(analyze(example1_vehicle(), example1_controller())
                                             .nutation.tau_exact, rel=1e-10)


def test_gyrostat_needs_the_loop_to_dominate_the_dedamper():
    """Eq. (23): stable iff |1/tau_dcs| > |1/tau_passive| (tau_dcs ~ 131 s here)."""
    ok = example1_vehicle(passive=PassiveDamping(-300.0))
    bad = example1_vehicle(passive=PassiveDamping(-100.0))
    assert ok.is_gyrostat and bad.is_gyrostat        # Izz_rotor = 200 < I_T = 1000 slug ft^2
    a_ok = analyze(ok, example1_controller()).nutation.to_dict()
    a_bad = analyze(bad, example1_controller()).nutation.to_dict()
    assert a_ok["gyrostat_condition_met"] and a_ok["stable"]
    assert not a_bad["gyrostat_condition_met"] and not a_bad["stable"]
    # without the loop (Ixz = 0: no coupling path) the dedamper wins
    none = analyze(example1_vehicle(Ixz_payload=0.0, passive=PassiveDamping(-300.0)), example1_controller())
    assert not none.nutation.stable
    assert none.nutation.to_dict()["tau_net_exact_s"] == pytest.approx(-300.0, rel=1e-9)


def test_structural_damping_adds_to_the_interaction():
    """Sec. IV: structural damping enters like a passive damper (Eq. 20)."""
    c = load_example("paper_pointing").controller
    f = analyze(pointing_vehicle(zeta=0.005), c).flex_modes[0].to_dict()
    f0 = analyze(pointing_vehicle(zeta=0.0), c).flex_modes[0].to_dict()
    assert f["tau_structural_s"] == pytest.approx((1 - f["rho"]) / (0.005 * 2 * math.pi * 15.547), rel=1e-12)
    assert f["damping_ratio_exact"] > f0["damping_ratio_exact"] + 0.004
    assert f["damping_ratio_closed_form"] == pytest.approx(f["damping_ratio_exact"], rel=0.05)
    # uncoupled (delta_f^2 = 0): exactly the structural damping, whatever the loop
    u = analyze(pointing_vehicle(zeta=0.005, delta2=0.0), c).flex_modes[0].to_dict()
    assert u["damping_ratio_exact"] == pytest.approx(0.005, rel=1e-9)


def test_single_axis_body_has_no_nutation(pointing):
    a = analyze(pointing.vehicle, pointing.controller)
    assert a.nutation is None and a.to_dict()["nutation"] is None
    assert pointing.vehicle.Izz_payload == pytest.approx(35 * SLUG_FT2)
