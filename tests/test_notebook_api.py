"""The notebook API: short reprs, HTML tables (rendered in headless Chromium), one attribute mechanism
for every mode, ``Analysis.plot()``, and discrete python-control controllers as digital loops."""

from __future__ import annotations

import dataclasses
import math
import warnings

import control
import numpy as np
import pytest

import dualspin
from dualspin import Controller, ControllerError, DualSpinVehicle, FlexMode, analyze, load_example
from dualspin.analysis import FlexModeResult, NutationResult, columns_of
from dualspin.compensators import Sampling, _mismatch, inverse_tustin
from dualspin.config import EXAMPLES
from dualspin.sampled import discrete_controller
from dualspin.textout import verdict_summary

from .browser import chromium
from .conftest import example1_controller, example1_vehicle



@pytest.fixture(scope="module")
def examples():
    return {n: analyze(d.vehicle, d.controller, d.name) for n, d in
            ((n, load_example(n)) for n in EXAMPLES)}


@pytest.fixture(scope="module")
def four_modes():
    modes = tuple(FlexMode(f, 0.05 * 135.58, 0.005) for f in (2.0, 5.5, 11.0, 23.0))
    v = example1_vehicle(flex_modes=modes)
    return analyze(v, example1_controller(), "four flexible modes " + "x" * 200)


# --- 1. repr -------------------------------------------------------------------------------------

def test_repr_is_short_and_carries_the_headline_numbers(examples, four_modes):
    for a in [*examples.values(), four_modes]:
        r = repr(a)
        assert r.startswith("<Analysis ") and r.endswith(">") and "\n" not in r
        assert len(r) < 600, r
        d = a.to_dict()
        if d["nutation"]:
            assert f"nutation tau {d['nutation']['tau_net_exact_s']:.3g} s" in r
        for i, f in enumerate(d["flex_modes"]):
            assert f"flex {i}: ζ {100 * f['damping_ratio_net_exact']:.3g} %" in r
            assert ("stable" if f["stable"] else "UNSTABLE") in r
        assert f"PM {d['loop']['phase_margin_deg']:.3g}°" in r
        for m in a.modes:
            assert len(repr(m)) < 200 and f"loop {m.verdict['loop_effect']}" in repr(m)
        assert len(repr(a.loop)) < 200
    assert len(four_modes.flex_modes) == 4 and "..." in repr(four_modes)          # the long name is cut


def test_repr_reads_the_result_data_never_recomputes(examples):
    a = examples["paper_despin"]
    n = dataclasses.replace(a.nutation, data={**a.nutation.data, "tau_net_exact_s": 12345.0, "stable": False})
    b = dataclasses.replace(a, nutation=n)
    assert "nutation tau 1.23e+04 s (UNSTABLE, loop damps)" in repr(b)
    assert "net tau 1.23e+04 s" in repr(n)


def test_repr_of_a_sampled_design():
    d = load_example("paper_despin")
    a = analyze(d.vehicle, dataclasses.replace(d.controller, sampling=Sampling(0.1)))
    assert repr(a).endswith("sampled T 0.1 s: stable>")
    assert "sampled, T = 0.1 s" in a._repr_html_()


# --- 2. HTML -------------------------------------------------------------------------------------

def test_html_is_escaped_and_uses_the_verdict_wording(examples):
    a = examples["paper_pointing_no_notch"]
    evil = dataclasses.replace(a, name='<script>alert("x")</script> & co')
    h = evil._repr_html_()
    assert "<script>" not in h and "&lt;script&gt;" in h and "&amp; co" in h
    f = a.flex_modes[0]
    head, bullets = verdict_summary(f.label, f.to_dict())
    import html as _html
    assert _html.escape(head) in h and all(_html.escape(b) in h for b in bullets)
    assert "UNSTABLE" in head
    one = f._repr_html_()
    assert one.count("<tr>") == 2 and _html.escape(head) in one


def test_html_renders_in_headless_chromium(examples, four_modes, tmp_path):
    a = dataclasses.replace(four_modes, name="<b>bold?</b>")
    page = tmp_path / "a.html"
    page.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'></head><body>" + a._repr_html_()
                    + examples["paper_pointing"].flex_modes[0]._repr_html_() + "</body></html>", encoding="utf-8")
    driver = chromium(tmp_path)
    try:
        driver.get(page.as_uri())
        tables = driver.find_elements("css selector", "table.dualspin-modes")
        assert len(tables) == 2 and all(t.is_displayed() for t in tables)
        rows = tables[0].find_elements("css selector", "tbody tr")
        cells = [[c.text for c in r.find_elements("tag name", "td")] for r in rows]
        assert [c[0] for c in cells] == [m.label for m in a.modes]
        n = a.nutation.to_dict()
        assert cells[0][7] == f"{n['tau_exact_s']:.5g}" and cells[0][13] == ("yes" if n["stable"] else "NO")
        assert [c[14] for c in cells] == [m.verdict["loop_effect"] for m in a.modes]
        head = [h.text for h in tables[0].find_elements("tag name", "th")]
        assert head[0] == "mode" and "τ exact [s]" in head
        assert len(tables[1].find_elements("css selector", "tbody tr")) == 1
        loop = driver.find_element("css selector", "table.dualspin-loop")
        assert loop.is_displayed() and "closed loop stable" in loop.text
        body = driver.find_element("tag name", "body").text
        assert "<b>bold?</b>" in body                                  # the name shown as text, not markup
        assert verdict_summary(a.nutation.label, n)[0] in body
        assert not [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    finally:
        driver.quit()


# --- 3. one attribute mechanism -------------------------------------------------------------------

NUTATION_ONLY = {"r", "frequency_rad_s", "tau_high_gain", "tau_low_gain", "tau_passive", "gyrostat_condition_met"}


def _same(x, y):
    return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))


def test_flex_modes_expose_every_per_mode_attribute_of_nutation(examples, four_modes):
    nut, flex = columns_of(NutationResult), columns_of(FlexModeResult)
    # every per-mode attribute of nutation: the flexible modes have it too, unless it is a nutation-only
    # quantity (a column that a flexible mode's row does not have)
    f_row = examples["paper_pointing"].flex_modes[0].to_dict()
    assert set(nut) - NUTATION_ONLY <= set(flex)
    assert all(nut[k] not in f_row for k in NUTATION_ONLY)
    for k in ("tau_exact", "damping_ratio_exact", "tau_net_exact", "damping_ratio_net_exact", "tau_closed_form",
              "tau_published", "tau_net", "stable", "coupling", "phase_deg", "gain"):
        assert k in nut and k in flex
    for cls in (NutationResult, FlexModeResult):
        props = {n for k in cls.__mro__ for n, v in vars(k).items() if isinstance(v, property)}
        assert props <= {"label"}, props                                # no second mechanism
    for a in [*examples.values(), four_modes]:
        for m in a.modes:
            d = m.to_dict()
            for attr, key in columns_of(type(m)).items():
                assert _same(getattr(m, attr), d[key]), (m.name, attr)
            assert m.verdict == d["verdict"] and m.stable == m.verdict["stable"]
    assert four_modes.nutation.tau_net == four_modes.nutation.to_dict()["tau_net_s"]


# --- 4. plot -------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["bode", "nichols", "locus"])
def test_plot_returns_a_figure(examples, kind):
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    fig = examples["paper_pointing"].plot(kind)
    try:
        assert isinstance(fig, Figure) and fig.axes and all(ax.has_data() for ax in fig.axes[:1])
    finally:
        plt.close(fig)


def test_plot_of_a_python_control_controller_and_a_bad_kind():
    import matplotlib.pyplot as plt

    d = load_example("paper_despin")
    a = analyze(d.vehicle, d.controller.tf)
    fig = a.plot("bode")
    assert len(fig.axes) == 2
    plt.close(fig)
    with pytest.raises(ValueError, match="kind must be"):
        a.plot("nyquist")


# --- 5. discrete python-control controllers ------------------------------------------------------

@pytest.mark.parametrize("name", EXAMPLES)
@pytest.mark.parametrize("T", [0.002, 0.01, 0.05, 0.2, 1.0])
def test_inverse_tustin_round_trip(name, T):
    C = load_example(name).controller
    Gz = control.sample_system(C.tf, T, method="tustin")
    c = Controller.from_system(Gz)
    assert c.sampling == Sampling(T) and c.dc_type == C.dc_type and c.den.size == C.den.size
    back = control.tf(discrete_controller(c, c.sampling))          # the analysis's own Tustin controller
    assert _mismatch((back.num[0][0], back.den[0][0]), (Gz.num[0][0], Gz.den[0][0])) < 1e-9
    if T >= 0.05:
        assert _mismatch((c.num, c.den), (C.num, C.den)) < 1e-9          # d2c(c2d(G)) = G


def test_round_trip_of_a_controller_designed_in_z():
    # PI with a one-sample computation lag, written in z: 0.5 (z - 0.9) / (z (z - 1)), and a state-space form
    for Gz in (control.tf([0.5, -0.45], [1.0, -1.0, 0.0], 0.1), control.ss(control.tf([2.0, 1.0], [1.0, -0.5], 0.05))):
        num, den = inverse_tustin(Gz)
        back = control.sample_system(control.tf(num, den), Gz.dt, method="tustin")
        tz = control.tf(Gz)
        assert _mismatch((back.num[0][0], back.den[0][0]), (tz.num[0][0], tz.den[0][0])) < 1e-9


def test_analyze_of_a_discrete_controller_is_the_continuous_one_with_its_sample_time():
    d = load_example("paper_despin")
    T = 0.1
    cont = analyze(d.vehicle, dataclasses.replace(d.controller, sampling=Sampling(T, 0.02)))
    disc = analyze(d.vehicle, Controller.from_system(control.sample_system(d.controller.tf, T, method="tustin"),
                                                     compute_delay=0.02))
    a, b = cont.to_dict(), disc.to_dict()
    assert b["sampled"]["sample_time_s"] == T and b["sampled"]["compute_delay_s"] == 0.02
    assert a["sampled"]["closed_loop_stable"] == b["sampled"]["closed_loop_stable"]
    for ma, mb in zip(a["sampled"]["modes"], b["sampled"]["modes"]):
        for k in ("tau_exact_s", "tau_net_exact_s", "tau_closed_form_s", "tau_continuous_exact_s"):
            assert mb[k] == pytest.approx(ma[k], rel=1e-8), k
    for k in ("phase_margin_deg", "crossover_rad_s", "gain_margin_up_db", "gain_margin_down_db"):
        assert b["sampled"]["loop"][k] == pytest.approx(a["sampled"]["loop"][k], rel=1e-8), k
        assert b["loop"][k] == pytest.approx(a["loop"][k], rel=1e-8), k
    assert b["nutation"]["tau_exact_s"] == pytest.approx(a["nutation"]["tau_exact_s"], rel=1e-8)
    # analyze accepts the discrete system directly (no Controller.from_system by hand)
    direct = analyze(d.vehicle, control.sample_system(d.controller.tf, T, method="tustin")).to_dict()
    assert direct["sampled"]["compute_delay_s"] == 0.0 and direct["sampled"]["modes"][0]["tau_exact_s"] > 0


@pytest.mark.parametrize("sys, kw, match", [
    (control.tf([1.0], [1.0, 1.0], 0.1), {}, "pole at z = -1 .*give the continuous controller and "
                                            r"controller.sample_time = 0.1 s"),
    (control.tf([1.0, 0.0, 0.0], [1.0, 0.5], 0.1), {}, "not causal"),
    (control.tf([1.0], [1.0, 0.5], True), {}, "needs its sample time"),
    (control.tf([1.0], [1.0, 0.5], 0.1), {"delay": 0.1}, "compute_delay"),
    (control.tf([1.0], [1.0, 0.5], 0.1), {"compute_delay": 0.2}, "sample_time"),
    (control.tf([1.0], [1.0, 0.5]), {"compute_delay": 0.01}, "discrete controller only"),
])
def test_unusable_discrete_controllers_are_one_line_errors(sys, kw, match):
    with pytest.raises(ControllerError, match=match) as e:
        Controller.from_system(sys, **kw)
    assert "\n" not in str(e.value)


def test_an_ill_conditioned_discrete_transfer_function_is_rejected_with_the_fix():
    C = load_example("paper_despin").controller
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                  # python-control's own warning on sampling this fast
        Gz = control.sample_system(C.tf, 1e-5, method="tustin")
    with warnings.catch_warnings():
        warnings.simplefilter("error")                   # the one-line error, no warning before it
        with pytest.raises(ControllerError, match=r"controller.sample_time = 1e-05 s"):
            Controller.from_system(Gz)


def test_other_entry_points_accept_a_discrete_controller():
    d = load_example("paper_pointing")
    Gz = control.sample_system(d.controller.tf, 0.005, method="tustin")
    e1 = dualspin.closed_loop_eigenvalues(d.vehicle, Gz)
    e0 = dualspin.closed_loop_eigenvalues(d.vehicle, d.controller)
    assert np.sort_complex(e1) == pytest.approx(np.sort_complex(e0), rel=1e-6)
    (r,) = dualspin.mode_roots(d.vehicle, Gz)
    assert r.root == pytest.approx(dualspin.mode_roots(d.vehicle, d.controller)[0].root, rel=1e-8)
    assert isinstance(d.vehicle, DualSpinVehicle)
