"""``notch`` designs a notch: the families' rules, the loop's guard rails, and the whole result.

Each family is parameterised so that it cannot turn into something else (``phase`` and ``gain``:
zeros and poles at one frequency with the zeros less damped, so the stage's gain is 1 at 0 and
infinity and at most 1 anywhere; ``leadlag``: a general biquad with a cap on the gain it adds
above the band). Every rule is checked here on the written configuration, independently of the
tuner: by the stage's own frequency response and by ``analyze``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dualspin import analyze, load
from dualspin.config import design_from_dict, set_path
from dualspin.design import BAND_POINTS
from dualspin.margins import rigid_loop_margins

from . import forkcli

ORIGINAL_CROSSOVER = rigid_loop_margins(load("paper_pointing_no_notch").vehicle.Izz_payload,
                                        load("paper_pointing_no_notch").controller).crossover_rad_s


def _cli(*args):
    return forkcli.run(args, timeout=300)


def _stage_response(stage, w):
    from dualspin.compensators import stage_polynomials
    num, den = stage_polynomials(stage.type, stage.params)
    return np.abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w))


@pytest.fixture(scope="module")
def phase_notch(tmp_path_factory):
    out = tmp_path_factory.mktemp("notch") / "n.toml"
    p = _cli("notch", "paper_pointing_no_notch", "--band", "10Hz:14Hz", "--json", "-o", str(out))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout), load(out)


def test_phase_notch_is_a_notch(phase_notch):
    res, d = phase_notch
    st = d.controller.stages[-1]
    assert st.type == "notch"
    assert st.params["zeta_num"] < st.params["zeta_den"]
    w = np.geomspace(1e-4, 1e6, 20001)
    g = _stage_response(st, w)
    assert g[0] == pytest.approx(1.0, abs=1e-9) and g[-1] == pytest.approx(1.0, abs=1e-6)
    assert np.all(g <= 1.0 + 1e-12)                         # a notch never adds gain
    z, p = res["notch"]["zeros_hz"], res["notch"]["poles_hz"]
    assert z[0]["frequency_hz"] == pytest.approx(st.params["omega"] / (2 * math.pi), rel=1e-9)
    assert z[0]["damping_ratio"] == pytest.approx(st.params["zeta_num"], rel=1e-6)
    assert all(q["damping_ratio"] > 0 for q in p)


def test_phase_notch_keeps_the_loop_and_damps_the_band(phase_notch):
    res, d = phase_notch
    m = rigid_loop_margins(d.vehicle.Izz_payload, d.controller)
    assert len(m.crossovers_rad_s) == 1                     # exactly one gain crossover, as the original
    assert min(abs(x) for x in m.phase_margins_deg) >= 30.0 - 1e-6
    assert min(m.gain_margin_up_db, m.gain_margin_down_db) >= 6.0 - 1e-6
    assert ORIGINAL_CROSSOVER / 1.25 <= m.crossover_rad_s <= 1.25 * ORIGINAL_CROSSOVER
    assert res["after"]["crossovers_rad_s"] == pytest.approx(list(m.crossovers_rad_s), rel=1e-9)
    worst = math.inf
    for f in np.geomspace(10.0, 14.0, BAND_POINTS):           # the band points the tuner used, by analyze
        dd = design_from_dict(set_path(d.raw, "flex_modes.0.frequency", f"{float(f)!r} Hz"))
        a = analyze(dd.vehicle, dd.controller)
        assert a.flex_modes[0].stable and a.loop.closed_loop_stable, f
        worst = min(worst, a.flex_modes[0].damping_ratio_net_exact)
    assert worst == pytest.approx(res["after"]["metrics"]["band_worst_damping"], rel=1e-4)
    assert res["feasible"] and all(c.get("met", True) for c in res["constraints"])


def test_json_names_every_free_variable_and_constraint(phase_notch):
    res, _ = phase_notch
    assert list(res["free"]) == ["omega", "zeta_den", "depth"]
    assert all(set(f) >= {"value", "lo", "hi", "at_bound"} for f in res["free"].values())
    assert res["stage"]["type"] == "notch" and res["stage"]["zeros_hz"] == res["notch"]["zeros_hz"]
    assert res["crossovers_rad_s"] == res["after"]["crossovers_rad_s"]
    names = {c.get("name") for c in res["constraints"]}
    assert {"phase_margin", "gain_margin", "crossover", "crossovers", "band_worst_damping"} <= names
    for c in res["constraints"]:
        if "value" in c:
            assert c["value"] is not None and "limit" in c


def test_gain_family_attenuates_the_band(tmp_path):
    """Gain stabilisation needs structural damping to keep (an attenuated loop leaves the mode at its
    own damping): example 2 without its notch, with zeta = 0.5 %, over 25-40 Hz."""
    from dualspin.config import to_toml
    raw = set_path(load("paper_pointing_no_notch").raw, "flex_modes.0.zeta", 0.005)
    f = tmp_path / "damped.toml"
    f.write_text(to_toml(raw))
    p = _cli("notch", str(f), "--band", "25Hz:40Hz", "--family", "gain", "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    st = res["notch"]["stage"]
    assert st["type"] == "notch"
    d = design_from_dict(set_path(raw, "controller.stages", raw["controller"]["stages"] + [st]))
    stage = d.controller.stages[-1]
    assert 2 * math.pi * 25 <= stage.params["omega"] * (1 + 1e-6) <= 2 * math.pi * 40 * (1 + 1e-6)   # in the band
    g = _stage_response(stage, 2 * math.pi * np.geomspace(25, 40, BAND_POINTS))
    assert 20 * np.log10(g.max()) <= -6.0 + 1e-4                  # attenuated across the band
    assert res["after"]["metrics"]["band_worst_damping"] > 0.002


def test_leadlag_family_caps_the_gain_above_the_band(tmp_path):
    p = _cli("notch", "paper_pointing_no_notch", "--band", "10Hz:30Hz", "--family", "leadlag", "--max-hf-gain", "12",
             "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    st = res["notch"]["stage"]
    d = design_from_dict(set_path(load("paper_pointing_no_notch").raw, "controller.stages",
                                  load("paper_pointing_no_notch").raw["controller"]["stages"] + [st]))
    g = _stage_response(d.controller.stages[-1], 2 * math.pi * np.geomspace(30, 30e3, 200))
    assert 20 * np.log10(g.max()) <= 12.0 + 1e-3


def test_infeasible_notch_says_which_constraint_binds_with_digits():
    p = _cli("notch", "paper_pointing_no_notch", "--band", "20Hz:30Hz")
    assert p.returncode == 2
    line = p.stderr.strip().splitlines()[-1]
    assert "off by" in line or "short by" in line
    assert "needs" in line


def test_tune_reports_a_bound(tmp_path):
    """A gain range whose top is below the optimum: the result sits on the upper bound and says so."""
    p = _cli("tune", "paper_despin", "--free", "controller.gain=0.1:0.2", "--maxiter", "8", "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["free"]["controller.gain"]["at_bound"] == "upper"
    t = _cli("tune", "paper_despin", "--free", "controller.gain=0.1:0.2", "--maxiter", "8")
    assert "(AT UPPER BOUND)" in t.stdout


def test_robust_tune_worst_case_is_where_analyze_says(tmp_path):
    """``tune --over`` holds the objective over the box's corners and interior points; at the reported
    worst case, ``analyze`` of the written design gives the reported objective, and no other corner
    is worse."""
    out = tmp_path / "robust.toml"
    p = _cli("tune", "paper_despin", "--free", "controller.gain=0.1:3", "--free", "controller.stages.0.tau=0.3:10",
             "--over", "vehicle.spin_rate=60rpm:80rpm", "--over", "vehicle.Ixz_payload=20slug*ft**2:40slug*ft**2",
             "--constraint", "phase_margin>=30deg", "--maxiter", "20", "--json", "-o", str(out))
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    worst = res["after"]["worst_case"]
    assert set(worst) == {"vehicle.spin_rate", "vehicle.Ixz_payload"}
    d = load(out)

    def rate_at(spin, ixz):
        raw = set_path(set_path(d.raw, "vehicle.spin_rate", f"{spin!r} rad/s"), "vehicle.Ixz_payload", f"{ixz!r} kg*m**2")
        dd = design_from_dict(raw)
        return analyze(dd.vehicle, dd.controller).nutation.data["net_root_re"]

    at_worst = rate_at(worst["vehicle.spin_rate"], worst["vehicle.Ixz_payload"])
    assert at_worst == pytest.approx(res["after"]["objective"], rel=1e-6)
    rpm, slug = 2 * math.pi / 60, 1.3558179483314004
    for spin in (60 * rpm, 80 * rpm):
        for ixz in (20 * slug, 40 * slug):
            assert rate_at(spin, ixz) <= at_worst + 1e-12


PROLATE = """name = "prolate SI vehicle, 1.2 Hz reflector mode"
[vehicle]
Ixx = "1400 kg*m**2"
Iyy = "1350 kg*m**2"
Izz_payload = "150 kg*m**2"
Izz_rotor = "900 kg*m**2"
Ixz_payload = "40 kg*m**2"
spin_rate = "50 rpm"
[controller]
gain = "17 N*m/rad"
stages = [
  { type = "lead", tau = "4 s" },
  { type = "integral", omega = "0.05 rad/s" },
  { type = "lowpass2", omega = "6 rad/s", zeta = 0.7 },
]
[[flex_modes]]
frequency = "1.2 Hz"
effective_inertia = "20 kg*m**2"
zeta = 0.0
"""


@pytest.fixture(scope="module")
def prolate_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("prolate") / "prolate.toml"
    f.write_text(PROLATE)
    return f


def test_prolate_band_out_of_a_notchs_reach_names_the_lowpass_inside_it(prolate_file, tmp_path):
    """The loop's low-pass at 0.95 Hz lags it inside 0.8-2 Hz; a unit-gain notch only moves phase from
    below its frequency to above it, so no notch damps the whole band at PM >= 30 deg. ``notch``
    refuses (exit 2, nothing written), names the binding constraint and the stage to retune."""
    out = tmp_path / "n.toml"
    p = _cli("notch", str(prolate_file), "--band", "0.8Hz:2Hz", "--json", "-o", str(out))
    assert p.returncode == 2 and not out.exists()
    res = json.loads(p.stdout)
    assert not res["feasible"]
    assert any("band_worst_damping" in f for f in res["failed"])
    assert any("controller.stages.2" in w and "--free controller.stages.2.omega" in w for w in res["warnings"])


def test_prolate_notch_with_the_lowpass_free_damps_the_band_with_one_crossover(prolate_file, tmp_path):
    """``notch --free`` tunes the low-pass with the stage, adding at most ``--max-hf-gain`` above the
    band: one gain crossover, a stage whose gain is 1 at 0 and infinity and never above 1, the mode damped at every band frequency by ``analyze`` on
    the written file, whose crossover and margins are the ones ``notch`` printed."""
    out = tmp_path / "n.toml"
    p = _cli("notch", str(prolate_file), "--band", "0.8Hz:2Hz", "--free", "controller.stages.2.omega=3rad/s:60rad/s",
             "--max-hf-gain", "12", "--json", "-o", str(out))
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    d = load(out)
    st = d.controller.stages[-1]
    assert st.type == "notch" and st.params["zeta_num"] <= st.params["zeta_den"]
    g = _stage_response(st, np.geomspace(1e-4, 1e6, 20001))
    assert g[0] == pytest.approx(1.0, abs=1e-9) and g[-1] == pytest.approx(1.0, abs=1e-6) and g.max() <= 1 + 1e-12
    assert st.params["zeta_num"] / st.params["zeta_den"] < 0.5          # a real notch, not a stage near 1
    lp = d.controller.stages[2].params["omega"]
    orig = load(prolate_file).controller
    w = 2 * math.pi * np.geomspace(2.0, 2e4, 400)                       # above the band: the loop's added gain
    added = np.abs(d.controller(1j * w) / orig(1j * w))
    assert 20 * np.log10(added.max()) <= 12.0 + 1e-6
    assert 20 * np.log10(added.max()) == pytest.approx(res["after"]["metrics"]["hf_gain"], abs=0.05)
    assert lp == pytest.approx(res["free"]["controller.stages.2.omega"]["value"], rel=1e-6)
    m = rigid_loop_margins(d.vehicle.Izz_payload, d.controller)
    assert len(m.crossovers_rad_s) == 1
    assert res["after"]["crossovers_rad_s"] == pytest.approx(list(m.crossovers_rad_s), rel=1e-6)
    assert res["after"]["phase_margins_deg"] == pytest.approx(list(m.phase_margins_deg), rel=1e-6)
    assert min(abs(x) for x in m.phase_margins_deg) >= 30.0 - 1e-6
    assert min(m.gain_margin_up_db, m.gain_margin_down_db) >= 6.0 - 1e-6
    worst = math.inf
    for f in np.geomspace(0.8, 2.0, BAND_POINTS):
        dd = design_from_dict(set_path(d.raw, "flex_modes.0.frequency", f"{float(f)!r} Hz"))
        a = analyze(dd.vehicle, dd.controller)
        assert a.flex_modes[0].stable and a.loop.closed_loop_stable, f
        worst = min(worst, a.flex_modes[0].damping_ratio_net_exact)
    assert worst >= 2e-4
    assert worst == pytest.approx(res["after"]["metrics"]["band_worst_damping"], rel=1e-4)
