"""The numbers Slafer & Marbach (1975) publish, and their reproduction.

For each published number: the paper's value, the published formula
(Eq. 15/25 as printed), the corrected first-order formula and the exact
closed-loop root, with relative differences (paper-notes, "what a faithful
implementation shows").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .analysis import analyze
from .config import load_example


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
            "exact_vs_paper": self.exact_vs_paper, "published_vs_paper": self.published_vs_paper,
            "published_vs_exact": self.published_vs_exact, "corrected_vs_exact": self.corrected_vs_exact,
            "note": self.note,
        }


@dataclass(frozen=True)
class Reproduction:
    """The comparison table of :func:`reproduce`."""

    rows: list[Row]

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows]}

    def _cells(self, r: Row) -> list[str]:
        scale = 100.0 if r.unit == "%" else 1.0
        fmt = (lambda x: f"{x * scale:+.3f}") if r.unit == "%" else (lambda x: f"{x:.1f}")
        pct = lambda x: f"{100 * x:+.1f} %" if math.isfinite(x) else "-"  # noqa: E731

        def vs_paper(x):
            if r.unit == "%":  # damping ratios: percentage points are what the paper's rounding allows
                return f"{(x - r.paper) * 100:+.3f} pp"
            return pct(Row._rel(x, r.paper))

        return [r.quantity, r.unit, fmt(r.paper), fmt(r.published_formula), fmt(r.corrected_formula),
                fmt(r.exact), vs_paper(r.published_formula), vs_paper(r.exact),
                pct(r.corrected_vs_exact)]

    HEADER = ["quantity", "unit", "paper", "published Eq.", "corrected", "exact root",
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


def reproduce() -> Reproduction:
    """Analyse the paper's examples and tabulate every published number against dualspin."""
    rows = []
    d = load_example("paper_despin")
    n = analyze(d.vehicle, d.controller, d.name).nutation
    nd = n.to_dict()
    rows.append(Row("Ex. 1 tau_dcs, 70 rpm, Ixz^P = 30 slug ft^2", "paper_despin", "s", 134.0,
                    nd["tau_published_s"], nd["tau_closed_form_s"], nd["tau_exact_s"],
                    f"phi = {nd['phase_deg']:.1f} deg (third quadrant: damped), A = {nd['gain']:.3f}, "
                    f"r = {nd['r']:.4f}; the reconstructed Fig. 5 loop gives about 2 % below 134 s"))
    for name, paper, label in (("paper_pointing_no_notch", -0.002, "no notch"),
                               ("paper_pointing", 0.0055, "with notch")):
        d = load_example(name)
        f = analyze(d.vehicle, d.controller, d.name).flex_modes[0].to_dict()
        rows.append(Row(f"Ex. 2 modal damping, {label}, zeta_s = 0", name, "%", paper,
                        f["damping_ratio_published"], f["damping_ratio_closed_form"],
                        f["damping_ratio_exact"],
                        f"alpha = {f['phase_deg']:.1f} deg, K = {f['gain']:.4f}, rho = {f['rho']:.3f}; "
                        "the paper's value follows from its Eq. 25 with xi = 1/(tau omega_f); "
                        "the (1 - rho) correction moves it onto the exact root"))
    return Reproduction(rows)
