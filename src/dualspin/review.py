"""Everything a design review needs, computed once: the inputs to ``dualspin report``.

:func:`build_review` runs the analysis, the loop response, a root locus, the
sweeps of Figs. 6 and 9 around the design, and a time response; :func:`verdict`
turns one mode's results into plain language (stable or not, how strongly,
which way to move gain or phase, the margin to instability).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .core import closedform as ix
from .analysis import Analysis, analyze
from .config import Design
from .frequency import LoopResponse, RootLocus, loop_response, root_locus


def best_phase_deg(A_bar: float) -> float:
    """The phase that minimises |M(A-bar, phi)| for a given gain: cos phi* = -2 A / (1 + A^2),
    phi* in (180, 270] deg (from dM/dphi = 0 in Eq. 17)."""
    return 180.0 + math.degrees(math.acos(min(1.0, 2 * A_bar / (1 + A_bar**2))))


def verdict(name: str, d: dict, coupling_key: str) -> dict:
    """Plain-language verdict for one mode's result dictionary (``analyze --json`` section)."""
    phi = d["phase_deg"]
    A = d["gain_bar"]
    zeta = d["damping_ratio_exact"]
    tau = d["tau_exact_s"]
    stable = d["stable"]
    coupled = d[coupling_key] > 0 and math.isfinite(tau)
    lines = []
    if not coupled:
        headline = f"{name}: not coupled to the loop ({coupling_key} = 0): the loop neither damps nor drives it."
    elif stable:
        headline = (f"{name}: STABLE, damped by the loop with tau = {tau:.4g} s "
                    f"(damping ratio {100 * zeta:.3g} %).")
    else:
        headline = (f"{name}: UNSTABLE, driven by the loop: it grows with time constant {abs(tau):.4g} s "
                    f"(damping ratio {100 * zeta:.3g} %).")
    if coupled:
        w = d["root_frequency_rad_s"]
        if 180 < phi < 360:
            lines.append(f"The loop phase at the mode is {phi:.1f} deg, inside the damping band 180-360 deg. "
                         f"Margin to instability: {phi - 180:.1f} deg of added phase lag, or {360 - phi:.1f} deg "
                         f"of lead, at {w:.4g} rad/s would take it out; gain alone never changes the sign.")
        else:
            lines.append(f"The loop phase at the mode is {phi:.1f} deg, outside the damping band 180-360 deg: "
                         f"add at least {180 - phi:.0f} deg of phase lead (or {phi:.0f} deg of lag) at "
                         f"{w:.4g} rad/s, e.g. with a notch or lead/lag stage, to make the coupling damp.")
        target = best_phase_deg(A)
        lines.append(f"Loop gain at the mode A-bar = {A:.3g}: "
                     + ("raise it toward 1 for stronger coupling" if A < 0.8 else
                        "lower it toward 1 for stronger coupling" if A > 1.25 else
                        "close to the optimum A-bar = 1")
                     + f"; for this gain the strongest damping is at phi = {target:.0f} deg.")
        lines.append(f"First-order prediction: tau = {d['tau_closed_form_s']:.4g} s (corrected), "
                     f"{d['tau_published_s']:.4g} s (as published); exact {tau:.4g} s.")
    return {"mode": name, "stable": bool(stable), "headline": headline, "advice": lines}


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
    verdicts: list = field(default_factory=list)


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
    sim = simulate(design, SimOptions(model=simulate_model))
    step()
    verdicts = []
    if ad["nutation"]:
        verdicts.append(verdict("Nutation", ad["nutation"], "r"))
    for i, f in enumerate(ad["flex_modes"]):
        verdicts.append(verdict(f"Flexible mode {i} ({f['frequency_hz']:.5g} Hz)", f, "rho"))
    return Review(design, a, resp, locus, fig3, sweeps, sim, verdicts)
