"""The numbers Slafer & Marbach (1975) publish, and their reproduction.

For each published number: the paper's value, the published formula
(Eq. 15/25 as printed), the corrected first-order formula and the exact
closed-loop root, with relative differences (``docs/theory.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .analysis import analyze
from .config import design_from_dict, load_example, set_path


@dataclass(frozen=True)
class Row:
    """One published number and what dualspin computes for it (SI; damping ratios as fractions)."""

    quantity: str
    example: str
    unit: str
    paper: float
    published_formula: float
    corrected_formula: float
    exact: float
    note: str = ""
    simulated: float = math.nan      # decay fitted to a time simulation (linear model)

    @staticmethod
    def _rel(a: float, b: float) -> float:
        return (a - b) / abs(b) if b and math.isfinite(a) and math.isfinite(b) else math.nan

    @property
    def exact_vs_paper(self) -> float:
        return self._rel(self.exact, self.paper)

    @property
    def published_vs_paper(self) -> float:
        return self._rel(self.published_formula, self.paper)

    @property
    def published_vs_exact(self) -> float:
        return self._rel(self.published_formula, self.exact)

    @property
    def corrected_vs_exact(self) -> float:
        return self._rel(self.corrected_formula, self.exact)

    def to_dict(self) -> dict:
        return {
            "quantity": self.quantity, "example": self.example, "unit": self.unit,
            "paper": self.paper, "published_formula": self.published_formula,
            "corrected_formula": self.corrected_formula, "exact": self.exact,
            "simulated": self.simulated,
            "exact_vs_paper": self.exact_vs_paper, "published_vs_paper": self.published_vs_paper,
            "published_vs_exact": self.published_vs_exact, "corrected_vs_exact": self.corrected_vs_exact,
            "note": self.note,
        }


@dataclass(frozen=True)
class Reproduction:
    """The comparison table of :func:`reproduce`."""

    rows: list[Row]
    figures: dict = field(default_factory=dict)   # result objects behind the paper's figures

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows]}

    def _cells(self, r: Row) -> list[str]:
        scale = 100.0 if r.unit == "%" else 1.0
        fmt = ((lambda x: f"{x * scale:+.3f}" if math.isfinite(x) else "-") if r.unit == "%"
               else (lambda x: f"{x:.1f}" if math.isfinite(x) else "-"))
        pct = lambda x: f"{100 * x:+.1f} %" if math.isfinite(x) else "-"  # noqa: E731

        def vs_paper(x):
            if r.unit == "%":  # damping ratios: percentage points are what the paper's rounding allows
                return f"{(x - r.paper) * 100:+.3f} pp"
            if r.unit == "Hz":
                return f"{x - r.paper:+.2f} Hz"
            return pct(Row._rel(x, r.paper))

        return [r.quantity, r.unit, fmt(r.paper), fmt(r.published_formula), fmt(r.corrected_formula),
                fmt(r.exact), fmt(r.simulated), vs_paper(r.published_formula), vs_paper(r.exact),
                pct(r.corrected_vs_exact)]

    HEADER = ["quantity", "unit", "paper", "published Eq.", "corrected", "exact root", "simulated",
              "published - paper", "exact - paper", "corrected vs exact"]

    def to_text(self) -> str:
        rows = [self.HEADER] + [self._cells(r) for r in self.rows]
        widths = [max(len(row[i]) for row in rows) for i in range(len(self.HEADER))]
        line = lambda row: "  ".join(c.ljust(w) if i == 0 else c.rjust(w)  # noqa: E731
                                     for i, (c, w) in enumerate(zip(row, widths)))
        out = [line(rows[0]), "  ".join("-" * w for w in widths)] + [line(r) for r in rows[1:]]
        notes = [f"* {r.quantity}: {r.note}" for r in self.rows if r.note]
        return "\n".join(out + [""] + notes)

    def to_markdown(self) -> str:
        rows = [self._cells(r) for r in self.rows]
        out = ["| " + " | ".join(self.HEADER) + " |", "|" + "---|" * len(self.HEADER)]
        out += ["| " + " | ".join(r) + " |" for r in rows]
        notes = [f"* **{r.quantity}**: {r.note}" for r in self.rows if r.note]
        return "\n".join(out + [""] + notes) + "\n"


def _with(design, **changes):
    raw = design.raw
    for k, v in changes.items():
        raw = set_path(raw, k.replace("__", "."), v)
    return design_from_dict(raw, design.source)


def reproduce() -> Reproduction:
    """Analyse the paper's examples and tabulate every published number against dualspin.

    The result also holds the data of Figs. 6, 7, 9 and 10 (``figures``) for plotting.
    """
    from . import sweep as sw
    from .simulate import SimOptions, simulate

    rows, figs, analyses = [], {}, {}
    d = load_example("paper_despin")
    analyses["paper_despin"] = a = analyze(d.vehicle, d.controller, d.name)
    nd = a.nutation.to_dict()
    sim7 = simulate(d, SimOptions(model="linear", duration=900.0, nutation_rate=0.005), analysis=a)
    figs["fig7"] = sim7
    rows.append(Row("Ex. 1 tau_dcs, 70 rpm, Ixz^P = 30 slug ft^2 (Figs. 6, 7)", "paper_despin", "s", 134.0,
                    nd["tau_published_s"], nd["tau_closed_form_s"], nd["tau_exact_s"],
                    f"phi = {nd['phase_deg']:.1f} deg (third quadrant: damped), A = {nd['gain']:.3f}, "
                    f"r = {nd['r']:.4f}; the reconstructed Fig. 5 loop gives about 2 % below 134 s; "
                    "simulated: the Fig. 7 transient (0.005 rad/s, 900 s), fitted on omega_x at the nutation frequency",
                    simulated=sim7.tau_fit))
    figs["fig6"] = sw.sweep(d, [sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:101"),
                                sw.parse_vary(d, "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:4")], exact=True)
    for name, paper, label in (("paper_pointing_no_notch", -0.002, "no notch"),
                               ("paper_pointing", 0.0055, "with notch")):
        d = load_example(name)
        analyses[name] = a = analyze(d.vehicle, d.controller, d.name)
        f = a.flex_modes[0].to_dict()
        rows.append(Row(f"Ex. 2 modal damping, {label}, zeta_s = 0", name, "%", paper,
                        f["damping_ratio_published"], f["damping_ratio_closed_form"],
                        f["damping_ratio_exact"],
                        f"alpha = {f['phase_deg']:.1f} deg, K = {f['gain']:.4f}, rho = {f['rho']:.3f}; "
                        "the paper's value follows from its Eq. 25 with xi = 1/(tau omega_f); "
                        "the (1 - rho) correction moves it onto the exact root"))
        figs[f"fig9_{name}"] = sw.sweep(d, [sw.parse_vary(d, "flex_modes.0.frequency=5Hz:60Hz:221")], exact=True)
    cross = {x["result"]: x["crossing"] for x in figs["fig9_paper_pointing"].boundaries}
    b = {k: cross.get(f"flex_modes.0.damping_ratio_{k}", math.nan) for k in ("published", "closed_form", "exact")}
    rows.append(Row("Ex. 2 with notch: stable for modes up to (Fig. 9)", "paper_pointing", "Hz", 32.0,
                    b.get("published", math.nan), b.get("closed_form", math.nan), b.get("exact", math.nan),
                    "where the closed-loop modal damping changes sign, mode frequency swept 5-60 Hz"))
    d = load_example("paper_pointing")
    for delta2, paper, label in ((4.55, 0.012, "coupled, delta_f^2 = 4.55"), (0.0, 0.005, "uncoupled, delta_f^2 = 0")):
        dz = _with(d, flex_modes__0__zeta=0.005, flex_modes__0__effective_inertia=f"{delta2} slug*ft**2")
        a = analyze(dz.vehicle, dz.controller, dz.name)
        f = a.flex_modes[0].to_dict()
        sim = simulate(dz, SimOptions(model="linear", duration=8.0), analysis=a)
        figs[f"fig10_{'coupled' if delta2 else 'uncoupled'}"] = sim
        note = ("zeta_s = 0.5 %; the paper's analog simulation showed 1.2 %, the linear model gives about 1.0 %: "
                "reported, not fitted" if delta2 else "zeta_s = 0.5 %: without coupling the loop cannot add damping")
        rows.append(Row(f"Ex. 2 modal damping, {label} (Fig. 10)", "paper_pointing", "%", paper,
                        f["damping_ratio_published"], f["damping_ratio_closed_form"], f["damping_ratio_exact"],
                        note, simulated=sim.flex_fits[0].damping_ratio if sim.flex_fits[0] else math.nan))
    figs["fig3"] = fig3_data(analyses)
    return Reproduction(rows, figs)


FIG3_PHASES = (190.0, 220.0, 250.0, 270.0, 300.0, 330.0, 90.0, 160.0)


def fig3_data(analyses: dict | None = None) -> dict:
    """M(A-bar, phi) curves against A-bar for several phases (Fig. 3) and the examples' operating points
    (from ``analyses``, example name -> :class:`~dualspin.analysis.Analysis`, where given)."""
    from .core import closedform as ix

    a = np.logspace(-2, 2, 400)
    curves = {p: (a, ix.m_function(a, np.radians(p))) for p in FIG3_PHASES}
    points = []
    for name, label in (("paper_despin", "Ex. 1 nutation"), ("paper_pointing", "Ex. 2 mode, notch"),
                        ("paper_pointing_no_notch", "Ex. 2 mode, no notch")):
        an = (analyses or {}).get(name)
        if an is None:
            d = load_example(name)
            an = analyze(d.vehicle, d.controller)
        cf = (an.nutation or an.flex_modes[0]).closed_form
        points.append((label, cf.gain_bar, math.degrees(cf.phase), cf.M))
    return {"curves": curves, "points": points}
