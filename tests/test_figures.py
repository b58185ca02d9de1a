"""Image regression: every figure against a stored baseline (matplotlib's own image comparison).

Regenerate the baselines after an intended change with
``DUALSPIN_GENERATE_BASELINES=1 python -m pytest tests/test_figures.py`` and look at them.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import pytest
from matplotlib.testing.compare import compare_images

from dualspin import load_example, plots
from dualspin.frequency import loop_response, root_locus
from dualspin.paper import reproduce

BASELINE = Path(__file__).parent / "baseline"
TOL = 6.0   # RMS on the 0-255 scale: anti-aliasing noise passes, a moved curve or lost label does not


@pytest.fixture(scope="module")
def rep():
    return reproduce()


def _figures(rep):
    out = dict(plots.paper_figures(rep))
    for name in ("paper_despin", "paper_pointing"):
        d = load_example(name)
        resp = loop_response(d)
        out[f"bode_{name}"] = plots.bode_figure(resp)
        out[f"nichols_{name}"] = plots.nichols_figure(resp)
        out[f"locus_{name}"] = plots.locus_figure(root_locus(d))
    return out


NAMES = ["fig3", "fig6", "fig7", "fig9", "fig10", "bode_paper_despin", "nichols_paper_despin", "locus_paper_despin",
         "bode_paper_pointing", "nichols_paper_pointing", "locus_paper_pointing"]


@pytest.fixture(scope="module")
def figures(rep):
    with matplotlib.rc_context({"figure.dpi": 80, "savefig.dpi": 80}):
        figs = _figures(rep)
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
