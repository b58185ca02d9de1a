"""Everything a design review needs, computed once: the inputs to ``dualspin report``.

:func:`build_review` runs the analysis (whose rows carry each mode's verdict,
:func:`dualspin.results.verdict`), the loop response, a root locus, the sweeps
of Figs. 6 and 9 around the design, and a time response. Nothing here decides
a verdict or recomputes a number of the analysis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .core import closedform as ix
from .analysis import Analysis, analyze
from .config import Design
from .frequency import LoopResponse, RootLocus, loop_response, root_locus


@dataclass
class Review:
    """The computed contents of a design report."""

    design: Design
    analysis: Analysis
    response: LoopResponse
    locus: RootLocus
    fig3: dict
    sweeps: dict = field(default_factory=dict)
    simulation: object = None
    verdicts: list = field(default_factory=list)      # (label, the mode's analyze row with its verdict)


def build_review(design: Design, progress=None, simulate_model: str = "linear",
                 locus_key: str = "controller.gain") -> Review:
    """Compute every section of the report for ``design`` (root locus against ``locus_key``,
    0.1 to 10 times its nominal value)."""
    from . import sweep as sw
    from .simulate import SimOptions, simulate

    step = (lambda: progress.update(1)) if progress else (lambda: None)  # noqa: E731
    a = analyze(design.vehicle, design.controller, design.name)
    step()
    resp = loop_response(design)
    step()
    locus = root_locus(design, locus_key)
    step()
    ad = a.to_dict()
    amps = np.logspace(-2, 2, 400)
    curves = {p: (amps, ix.m_function(amps, math.radians(p))) for p in (190, 220, 250, 270, 300, 330)}
    points = []
    if ad["nutation"]:
        n = ad["nutation"]
        points.append(("nutation", n["gain_bar"], n["phase_deg"], n["M"]))
    for i, f in enumerate(ad["flex_modes"]):
        points.append((f"mode {i} ({f['frequency_hz']:.4g} Hz)", f["gain_bar"], f["phase_deg"], f["M"]))
    fig3 = {"curves": curves, "points": points}
    sweeps = {}
    v = design.vehicle
    if v.has_nutation:
        w0 = v.spin_rate
        sweeps["spin"] = sw.sweep(design, [sw.Axis("vehicle.spin_rate", "angular_rate",
                                                   np.linspace(0.3 * w0, 1.7 * w0, 121))], exact=True)
    for i, m in enumerate(v.flex_modes):
        sweeps[f"mode{i}"] = sw.sweep(design, [sw.Axis(f"flex_modes.{i}.frequency", "frequency",
                                                       np.linspace(0.3 * m.frequency, 4 * m.frequency, 221))],
                                      exact=True)
    step()
    sim = simulate(design, SimOptions(model=simulate_model), analysis=a)
    step()
    verdicts = []
    if ad["nutation"]:
        verdicts.append(("Nutation", ad["nutation"]))
    for i, f in enumerate(ad["flex_modes"]):
        verdicts.append((f"Flexible mode {i} ({f['frequency_hz']:.5g} Hz)", f))
    return Review(design, a, resp, locus, fig3, sweeps, sim, verdicts)
