"""Net damping everywhere and verdicts from the numbers (one model, one answer).

A prolate SI vehicle with a dedamper (passive time constant -900 s) and a 1.2 Hz
reflector mode whose loop phase is 154 deg (outside 180-360 deg: the loop drives
it, only structural damping keeps it stable).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualspin import analyze
from dualspin import montecarlo as mc
from dualspin import sweep as sw
from dualspin.cli import main
from dualspin.config import design_from_dict, set_path
from dualspin.report import render_html
from dualspin.review import build_review
from dualspin.textout import verdict_summary

PROLATE = {
    "name": "prolate SI vehicle with a dedamper",
    "vehicle": {"Ixx": "1400 kg*m**2", "Iyy": "1350 kg*m**2", "Izz_payload": "150 kg*m**2",
                "Izz_rotor": "900 kg*m**2", "Ixz_payload": "40 kg*m**2", "spin_rate": "50 rpm"},
    "controller": {"gain": "17 N*m/rad", "stages": [
        {"type": "lead", "tau": "4 s"}, {"type": "integral", "omega": "0.05 rad/s"},
        {"type": "lowpass2", "omega": "6 rad/s", "zeta": 0.7}]},
    "flex_modes": [{"frequency": "1.2 Hz", "effective_inertia": "20 kg*m**2", "zeta": 0.004}],
    "passive": {"time_constant": "-2000 s"},
}


@pytest.fixture(scope="module")
def prolate():
    return design_from_dict(PROLATE)


@pytest.fixture(scope="module")
def prolate_analysis(prolate):
    return analyze(prolate.vehicle, prolate.controller)


def test_net_and_loop_only_columns_differ_by_the_dedamper(prolate_analysis):
    n = prolate_analysis.nutation.to_dict()
    # loop only: damped; with the -2000 s dedamper: the net rate is the loop's minus 1/2000 (to first order)
    assert n["tau_exact_s"] > 0
    net_rate, loop_rate = 1 / n["tau_net_exact_s"], 1 / n["tau_exact_s"]
    assert net_rate == pytest.approx(loop_rate - 1 / 2000, rel=0.03)
    assert n["tau_net_closed_form_s"] == pytest.approx(1 / (1 / n["tau_closed_form_s"] - 1 / 2000), rel=1e-12)
    assert n["stable"] == (n["tau_net_exact_s"] > 0)


def test_loop_effect_is_the_sign_of_the_loop_contribution(prolate, prolate_analysis):
    f = prolate_analysis.flex_modes[0].to_dict()
    assert not 180 < f["phase_deg"] < 360                       # 154 deg: outside the damping band
    v = f["verdict"]
    assert v["stable"] and v["loop_effect"] == "drives" and v["limited_by"] == "structural damping"
    # the loop's contribution, loop on vs loop off, is negative: the net root decays more slowly than the
    # open-loop (structurally damped) root
    assert f["net_root"]["re"] > f["open_root_re"]
    # and the nutation: damped by the loop, but the dedamper is stronger? (depends on the numbers: read them)
    n = prolate_analysis.nutation.to_dict()
    assert n["verdict"]["loop_effect"] == ("damps" if n["loop_rate_per_s"] > 0 else "drives")


def test_gain_advice_follows_the_exact_root_locus(prolate):
    a = analyze(prolate.vehicle, prolate.controller)
    for k, mode in enumerate(a.modes):
        advice = " ".join(mode.verdict["advice"])
        up = "raising the loop gain increases" in advice
        assert up or "lowering the loop gain increases" in advice
        g = prolate.controller.gain
        factor = 1.05 if up else 0.95
        d2 = design_from_dict(set_path(prolate.raw, "controller.gain", g * factor))
        m2 = analyze(d2.vehicle, d2.controller).modes[k]
        assert -m2.net.root.real > -mode.net.root.real, (mode.name, advice)


def test_report_headline_agrees_with_its_bullets_when_the_loop_drives(prolate):
    review = build_review(prolate, simulate_model="linear")
    page = render_html(review)
    label, f = review.verdicts[1]
    head, bullets = verdict_summary(label, f)
    assert "STABLE" in head and "DRIVES" in head and "structural damping" in head
    assert "damped by the loop" not in head
    assert not any("raising the loop gain" in b for b in bullets)     # raising it would destabilise
    assert any("lowering the loop gain" in b for b in bullets)
    import html
    assert html.escape(head) in page
    for b in bullets:
        assert html.escape(b) in page


def test_sweep_finds_the_net_stability_boundary_of_a_dedamped_vehicle(prolate):
    """Loop damping grows with Ixz^2; below some Ixz the dedamper wins: only the net column changes sign."""
    axis = sw.parse_vary(prolate, "vehicle.Ixz_payload=5kg*m**2:60kg*m**2:56")
    r = sw.sweep(prolate, [axis], exact=True)
    net = [b for b in r.boundaries if b["result"] == "nutation.damping_ratio_net_exact"]
    loop = [b for b in r.boundaries if b["result"] == "nutation.damping_ratio_exact"]
    assert len(net) == 1 and not loop
    x = net[0]["crossing"]
    # the crossing is where the exact net root crosses the axis
    for dx, stable in ((-0.5, False), (0.5, True)):
        d = design_from_dict(set_path(prolate.raw, "vehicle.Ixz_payload", x + dx))
        assert analyze(d.vehicle, d.controller).nutation.stable is stable


def test_montecarlo_ranks_worst_cases_by_net_damping(prolate):
    disp = mc.parse_disperse(prolate, "vehicle.Ixz_payload=uniform(2 kg*m**2, 60 kg*m**2)")
    r = mc.run(prolate, [disp], 400, seed=4, chunk=128)
    worst = r.worst["nutation"]
    assert len(worst) == mc.N_WORST
    z = [w["damping_ratio_net_exact"] for w in worst]
    assert z == sorted(z)
    assert z[0] <= r.percentiles["nutation.damping_ratio_net_exact"]["1"]
    # the loop-only ranking would pick other samples: the least net-damped is not the least loop-damped
    # here, it is the one with the least Ixz (the dedamper dominates)
    assert worst[0]["vehicle.Ixz_payload"] == pytest.approx(min(w["vehicle.Ixz_payload"] for w in worst))
    d = design_from_dict(set_path(prolate.raw, "vehicle.Ixz_payload", worst[0]["vehicle.Ixz_payload"]))
    assert analyze(d.vehicle, d.controller).nutation.damping_ratio_net_exact == pytest.approx(z[0], rel=1e-9)


def test_montecarlo_text_lists_five_least_net_damped_samples(tmp_path, capsys):
    from dualspin.config import to_toml
    f = tmp_path / "v.toml"
    f.write_text(to_toml(PROLATE), encoding="utf-8")
    assert main(["montecarlo", str(f), "--samples", "200", "--disperse",
                 "vehicle.Ixz_payload=uniform(2 kg*m**2, 60 kg*m**2)", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert main(["montecarlo", str(f), "--samples", "200", "--disperse",
                 "vehicle.Ixz_payload=uniform(2 kg*m**2, 60 kg*m**2)"]) == 0
    out = capsys.readouterr().out
    assert "5 least net-damped samples, nutation:" in out
    for w in js["worst"]["nutation"]:
        assert f"(sample {w['index']})" in out
    assert len(js["worst"]["nutation"]) == 5


def test_first_order_disagreement_is_said(prolate):
    """At the edge of the Gyrostat condition the closed form and the exact root can disagree: the verdict says so."""
    d = design_from_dict(set_path(PROLATE, "passive.time_constant", "-900 s"))
    n = analyze(d.vehicle, d.controller).nutation.to_dict()
    assert n["tau_net_closed_form_s"] > 0 and not n["stable"]    # Eq. 23 met to first order, not exactly
    assert any("first-order theory" in a for a in n["verdict"]["advice"])
    m = analyze(*(lambda x: (x.vehicle, x.controller))(design_from_dict(PROLATE))).nutation.to_dict()
    assert not any("first-order theory" in a for a in m["verdict"]["advice"])


def test_verdict_of_an_uncoupled_mode():
    d = design_from_dict(set_path(PROLATE, "vehicle.Ixz_payload", 0.0))
    n = analyze(d.vehicle, d.controller).nutation.to_dict()
    v = n["verdict"]
    assert v["loop_effect"] == "none"
    assert not v["stable"] and v["limited_by"] == "passive dedamping"     # the dedamper alone
    assert np.isclose(n["net_root"]["re"], n["open_root_re"])


def test_open_loop_root_is_an_eigenvalue_of_the_plant(prolate):
    """The loop-open reference of ``loop_effect`` is a root of the plant alone (its state matrix), with the
    one-dipole shortcut (nutation only) and with Newton (nutation and a mode)."""
    from dualspin.core.plant import state_matrices
    from dualspin.params import one_point

    single = design_from_dict({k: v for k, v in PROLATE.items() if k != "flex_modes"})
    for d in (single, prolate):
        a = analyze(d.vehicle, d.controller)
        A, _, _ = state_matrices(one_point(d.vehicle, d.controller).plant)
        lam = np.linalg.eigvals(A[0])
        for m in a.modes:
            s = complex(m.data["open_root_re"], m.data["open_root_im"])
            assert np.min(np.abs(lam - s)) < 1e-9 * abs(s), (d.name, m.name)
