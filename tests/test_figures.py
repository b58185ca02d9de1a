"""Image regression: every figure against a stored baseline (matplotlib's own image comparison).

Regenerate the baselines after an intended change with
``DUALSPIN_GENERATE_BASELINES=1 python -m pytest tests/test_figures.py`` and look at them.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import matplotlib
import pytest
from matplotlib.testing.compare import compare_images

from dualspin import load_example, plots
from dualspin import sweep as sw
from dualspin.config import design_from_dict
from dualspin.display import Display
from dualspin.frequency import loop_response, root_locus
from dualspin.paper import reproduce
from dualspin.params import design_parameters
from dualspin.simulate import SimOptions, simulate

BASELINE = Path(__file__).parent / "baseline"
TOL = 6.0   # RMS on the 0-255 scale: anti-aliasing noise passes, a moved curve or lost label does not


@pytest.fixture(scope="module")
def rep():
    return reproduce()


# a prolate SI vehicle with a flexible mode (the "figures for a slide" vehicle)
PROLATE = {
    "name": "prolate vehicle",
    "vehicle": {"Ixx": "1400 kg*m**2", "Iyy": "1350 kg*m**2", "Izz_payload": "150 kg*m**2",
                "Izz_rotor": "900 kg*m**2", "Ixz_payload": "40 kg*m**2", "spin_rate": "50 rpm"},
    "controller": {"gain": "17 N*m/rad", "stages": [{"type": "lead", "tau": "4 s"},
                                                    {"type": "integral", "omega": "0.05 rad/s"},
                                                    {"type": "lowpass2", "omega": "6 rad/s", "zeta": 0.7}]},
    "flex_modes": [{"frequency": "1.2 Hz", "effective_inertia": "20 kg*m**2", "zeta": 0.005}],
}
SPIN = "vehicle.spin_rate=20rpm:120rpm:101"
MAP = ("vehicle.spin_rate=20rpm:120rpm:41", "vehicle.Ixz_payload=5kg*m**2:60kg*m**2:31")


@pytest.fixture(scope="module")
def prolate():
    """The prolate design, its display (the file's units) and its design point."""
    d = design_from_dict(PROLATE)
    return d, Display(d.raw), design_parameters(d)


@pytest.fixture(scope="module")
def prolate_sweeps(prolate):
    d = prolate[0]
    return {"spin": sw.sweep(d, [sw.parse_vary(d, SPIN)], exact=True),
            "spin_closed_form": sw.sweep(d, [sw.parse_vary(d, SPIN)]),
            "map": sw.sweep(d, [sw.parse_vary(d, k) for k in MAP], exact=True)}


def _figures(rep, prolate, prolate_sweeps):
    out = dict(plots.paper_figures(rep))
    for name in ("paper_despin", "paper_pointing"):
        d = load_example(name)
        resp = loop_response(d)
        out[f"bode_{name}"] = plots.bode_figure(resp)
        out[f"nichols_{name}"] = plots.nichols_figure(resp)
        out[f"locus_{name}"] = plots.locus_figure(root_locus(d))
    d, D, point = prolate
    out["sweep_prolate_spin"] = plots.sweep_figure(prolate_sweeps["spin"], title=d.name, display=D,
                                                   design_point=point)
    out["sweep_prolate_tau_symlog"] = plots.sweep_figure(prolate_sweeps["spin_closed_form"],
                                                         "nutation.tau_closed_form_s", title=d.name, display=D,
                                                         design_point=point)
    out["sweep_prolate_map"] = plots.sweep_figure(prolate_sweeps["map"], title=d.name, display=D, design_point=point)
    sim = simulate(d, SimOptions(model="linear"))
    out["transient_prolate"] = plots.transient_figure(sim, title=f"{d.name}: {sim.model} simulation",
                                                      vehicle=d.vehicle)
    return out


NAMES = ["fig3", "fig6", "fig7", "fig9", "fig10", "bode_paper_despin", "nichols_paper_despin", "locus_paper_despin",
         "bode_paper_pointing", "nichols_paper_pointing", "locus_paper_pointing", "sweep_prolate_spin",
         "sweep_prolate_tau_symlog", "sweep_prolate_map", "transient_prolate"]


@pytest.fixture(scope="module")
def figures(rep, prolate, prolate_sweeps):
    with matplotlib.rc_context({"figure.dpi": 80, "savefig.dpi": 80}):
        figs = _figures(rep, prolate, prolate_sweeps)
    yield figs
    for f in figs.values():
        plots.plt.close(f)


@pytest.mark.parametrize("name", NAMES)
def test_figure_matches_baseline(figures, name, tmp_path):
    fig = figures[name]
    assert any(a.get_xlabel() for a in fig.axes) and any(a.get_ylabel() for a in fig.axes)   # labelled axes
    titles = [a.get_title() for a in fig.axes] + [fig._suptitle.get_text() if fig._suptitle else ""]
    if name.startswith("fig"):                                   # titles cite the paper's figure number
        assert any(f"Fig. {name[3:]}:" in s for s in titles), titles
    assert any(a.get_legend() for a in fig.axes) or name == "fig7"
    actual = tmp_path / f"{name}.png"
    fig.savefig(actual, dpi=80)
    expected = BASELINE / f"{name}.png"
    if os.environ.get("DUALSPIN_GENERATE_BASELINES"):
        BASELINE.mkdir(exist_ok=True)
        expected.write_bytes(actual.read_bytes())
        pytest.skip("baseline written")
    assert expected.exists(), f"no baseline for {name}: run with DUALSPIN_GENERATE_BASELINES=1"
    diff = compare_images(str(expected), str(actual), tol=TOL)
    assert diff is None, diff


def test_comparison_catches_a_broken_plot(rep, tmp_path):
    """The check can fail: the Fig. 9 baseline against the same figure missing the no-notch curves."""
    with matplotlib.rc_context({"figure.dpi": 80, "savefig.dpi": 80}):
        fig = plots.fig9_damping_vs_frequency({"with notch": rep.figures["fig9_paper_pointing"]})
    actual = tmp_path / "broken.png"
    fig.savefig(actual, dpi=80)
    assert compare_images(str(BASELINE / "fig9.png"), str(actual), tol=TOL) is not None


# --- every text a reader sees is a display name, never a raw dotted key ---------------------------

RAW_KEY = re.compile(r"\b(nutation|flex_modes|vehicle|controller|passive|damper)\.[A-Za-z_0-9.]+")


def _texts(fig) -> list[str]:
    """Every axis label, title, legend text and colorbar label of ``fig``."""
    out = [fig._suptitle.get_text()] if fig._suptitle else []
    for a in fig.axes:
        out += [a.get_xlabel(), a.get_ylabel()] + [a.get_title(loc) for loc in ("left", "center", "right")]
        leg = a.get_legend()
        if leg is not None:
            out += [t.get_text() for t in leg.get_texts()] + [leg.get_title().get_text()]
        out += [t.get_text() for t in a.texts]
    return [t for t in out if t]


@pytest.mark.parametrize("name", NAMES)
def test_no_raw_keys_in_figure_text(figures, name):
    texts = _texts(figures[name])
    assert texts
    bad = [t for t in texts if RAW_KEY.search(t)]
    assert not bad, bad


def test_sweep_labels_come_from_the_registry(figures, prolate, prolate_sweeps):
    _, D, _ = prolate
    one = figures["sweep_prolate_spin"].axes[0]
    y = plots.default_y(prolate_sweeps["spin"])
    assert y == "nutation.damping_ratio_net_exact"          # the net damping ratio by default
    assert one.get_xlabel() == D.label("vehicle.spin_rate") and "rpm" in one.get_xlabel()
    assert one.get_ylabel() == D.label(y) and one.get_ylabel().endswith("[%]")
    assert one.get_yscale() in ("linear", "log")
    texts = [t.get_text() for t in one.get_legend().get_texts()]
    assert any(t.startswith("design") for t in texts)
    tau = figures["sweep_prolate_tau_symlog"].axes[0]
    assert tau.get_yscale() == "symlog" and tau.get_ylabel() == D.label("nutation.tau_closed_form_s")
    assert any("unstable" in t.get_text() for t in tau.get_legend().get_texts())
    m = figures["sweep_prolate_map"]
    main, cbar = m.axes[0], m.axes[1]
    assert main.get_xlabel() == D.label("vehicle.spin_rate") and main.get_ylabel() == D.label("vehicle.Ixz_payload")
    assert cbar.get_ylabel() == D.label("nutation.damping_ratio_net_exact")
    assert any(t.get_text() == "design" for t in main.texts)


def test_two_key_map_draws_the_stability_boundary(prolate, prolate_sweeps):
    """A map whose damping changes sign: a diverging norm centred on 0 and the zero contour labelled."""
    import matplotlib.colors as mcolors
    d, D, point = prolate
    fig = plots.sweep_map_figure(prolate_sweeps["map"], "flex_modes.0.damping_ratio_closed_form", display=D,
                                 design_point=point)
    try:
        ax = fig.axes[0]
        norms = [c.norm for c in ax.collections if hasattr(c, "norm")]
        assert any(isinstance(n, mcolors.TwoSlopeNorm) and n.vcenter == 0 for n in norms)
        assert any("stability boundary" in t.get_text() for t in ax.get_legend().get_texts())
    finally:
        plots.plt.close(fig)


def test_transient_titles_word_the_model(prolate):
    d = prolate[0]
    sim = simulate(d, SimOptions(model="linear", duration=60.0))
    fig = plots.transient_figure(sim, f"{d.name}: {sim.model} simulation", vehicle=d.vehicle)
    try:
        assert fig.axes[0].get_title() == f"{d.name}: linear model"
        assert any("cone" in a.get_ylabel() for a in fig.axes)
    finally:
        plots.plt.close(fig)
    single = load_example("paper_pointing")
    s = simulate(single, SimOptions(model="linear", duration=2.0))
    assert not s.has_nutation and "single-axis" in s.model
    fig = plots.transient_figure(s, f"{single.name}: {s.model} simulation")
    try:
        title = fig.axes[0].get_title()
        assert title.endswith(": single-axis body") and "is linear" not in title and "model" not in title
    finally:
        plots.plt.close(fig)


def test_report_captions_say_only_what_applies(tmp_path):
    """No empty caption items, no sampled-data note without a digital controller, Fig. 3's title as plotted."""
    from dualspin.report import render_html
    from dualspin.review import build_review

    for name in ("paper_despin", "paper_pointing"):
        d = load_example(name)
        assert d.controller.sampling is None
        page = render_html(build_review(d))
        for bad in ("mode damping ,", "mode damping .", "fitted nutation tau -", "tau -,", "|M(",
                    "sampled: with controller.sample_time", "a single-axis body is linear"):
            assert bad not in page, (name, bad)
        assert "signed M(" in page
        if name == "paper_pointing":        # a single-axis body: no nutation in the time-response caption
            assert "fitted nutation" not in page
