"""``analyze``: the despin-loop interaction with nutation and each flexible mode.

For every mode, side by side (paper-notes, "what a faithful implementation shows"):

* ``tau_published_s``   the paper's Eq. (15)/(25) as printed;
* ``tau_closed_form_s`` the corrected first-order form;
* ``tau_exact_s``       -1/Re of the exact closed-loop root of the *coupled*
  state-space plant (Eqs. 1-4 + hybrid-coordinate modes), identified by
  continuation (:mod:`dualspin.roots`);
* ``tau_exact_eq24_s``  the same for the paper's product-of-dipoles plant, Eq. (24).

The closed forms evaluate the composite loop H_k(s) (all dynamics except
the mode's own dipole, built as the product of the other dipoles, Eq. 24)
at the open-loop root s_o = j omega / sqrt(1 - coupling) (Eq. 14).
The ``MODELS`` dictionary, also in the JSON, says which plant each number uses.

Nutation numbers are the despin loop's alone (tau_dcs); passive damping
enters ``tau_net_s`` (Eq. 21 on the closed form), ``tau_net_exact_s`` (exact
root with the equivalent linear damper) and ``stable``. A flexible mode's
structural damping is part of the mode: its ``tau_*`` are net of it, by
Eq. (20) for the closed forms; ``tau_dcs_*`` are the interaction alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import batch
from . import interaction as ix
from .compensators import Controller, as_controller
from .margins import Margins, rigid_loop_margins
from .roots import ModeRoot, closed_loop_eigenvalues, is_stable, mode_roots
from .vehicle import DualSpinVehicle

MODELS = {
    "tau_published_s": "closed form, Eq. 15/25 as printed, H from the Eq. 24 product plant",
    "tau_closed_form_s": "closed form, corrected first order, H from the Eq. 24 product plant",
    "tau_exact_s": "exact root, coupled state-space plant (Eqs. 1-4 + hybrid-coordinate modes)",
    "tau_exact_eq24_s": "exact root, the paper's Eq. 24 product-of-dipoles plant",
    "loop": "margins of the rigid-body loop H(s) = G(s)/(Izz_payload s^2); "
            "closed_loop_stable from every root of the coupled closed loop",
    "sampled": "with controller.sample_time: exact z-domain roots of the Tustin controller with the plant "
               "discretised exactly under the zero-order hold (s = ln z / T), and the sampled closed form; "
               "the other sections are then the continuous-controller equivalent",
}


def composite_loop(vehicle: DualSpinVehicle, controller: Controller, s, exclude: int | None):
    """H_k(s) = G(s) W'(s) / (Izz^P s^2 S'(s)): the loop without dipole ``exclude`` (Eq. 24 product)."""
    s = np.asarray(s, complex)
    return batch.composite_loop(batch.Batch.of(vehicle, controller), s.reshape(-1), exclude).reshape(s.shape)


@dataclass(frozen=True)
class ClosedForm:
    """First-order interaction of one mode (Eqs. 13-17 / 25)."""

    coupling: float          # r or rho
    omega: float             # omega_n or omega_f (rad/s)
    root_frequency: float    # |s_o| (rad/s)
    H: complex               # H(s_o) = A e^{j phi}
    tau_published: float
    tau_corrected: float

    @classmethod
    def from_arrays(cls, m: "batch.ModeArrays", i: int = 0) -> "ClosedForm":
        """Point ``i`` of a mode's vectorised closed forms (:func:`dualspin.batch.closed_forms`)."""
        return cls(float(m.coupling[i]), float(m.omega[i]), float(abs(ix.open_loop_root(m.coupling[i], m.omega[i]))),
                   complex(m.H[i]), float(m.tau_published[i]), float(m.tau_corrected[i]))

    @property
    def gain(self) -> float:
        return abs(self.H)

    @property
    def phase(self) -> float:
        """phi in [0, 2 pi)."""
        return float(np.angle(self.H)) % (2 * math.pi)

    @property
    def gain_bar(self) -> float:
        return float(ix.gain_bar(self.gain, self.coupling))

    @property
    def M(self) -> float:
        return float(ix.m_function(self.gain_bar, self.phase))


def _root_dict(s: complex | None):
    return None if s is None else {"re": s.real, "im": s.imag}


@dataclass(frozen=True)
class NutationResult:
    """Nutation-mode interaction: closed forms, exact root, passive damping (Eqs. 11-23)."""

    closed_form: ClosedForm
    exact: ModeRoot                     # despin loop only
    exact_eq24: ModeRoot
    with_passive: ModeRoot | None       # exact root with the equivalent passive damper
    tau_passive: float | None
    gyrostat: bool

    @property
    def tau_exact(self) -> float:
        return self.exact.tau

    @property
    def tau_net(self) -> float:
        """Eq. (21) on the corrected closed form (tau_dcs alone without passive damping)."""
        if self.tau_passive is None:
            return self.closed_form.tau_corrected
        return float(ix.tau_net(self.closed_form.tau_corrected, self.tau_passive))

    @property
    def final_root(self) -> ModeRoot:
        return self.with_passive or self.exact

    @property
    def stable(self) -> bool:
        return is_stable([self.final_root.root])

    def to_dict(self) -> dict:
        cf = self.closed_form
        A_bar, phi = cf.gain_bar, cf.phase
        return {
            "r": cf.coupling,
            "frequency_rad_s": cf.omega,
            "root_frequency_rad_s": cf.root_frequency,
            "gain": cf.gain,
            "gain_bar": A_bar,
            "phase_deg": math.degrees(phi),
            "M": cf.M,
            "phase_stabilizes": bool(ix.phase_stabilizes(phi)),
            "tau_published_s": cf.tau_published,
            "tau_closed_form_s": cf.tau_corrected,
            "tau_high_gain_s": float(ix.tau_high_gain(cf.coupling, cf.omega, A_bar, phi)),
            "tau_low_gain_s": float(ix.tau_low_gain(cf.coupling, cf.omega, A_bar, phi)),
            "tau_exact_s": self.exact.tau,
            "tau_exact_eq24_s": self.exact_eq24.tau,
            "damping_ratio_published": float(ix.damping_ratio(cf.tau_published, cf.omega)),
            "damping_ratio_closed_form": float(ix.damping_ratio(cf.tau_corrected, cf.root_frequency)),
            "damping_ratio_exact": self.exact.damping_ratio,
            "root": _root_dict(self.exact.root),
            "root_identification": self.exact.method,
            "root_separation": self.exact.separation,
            "tau_passive_s": self.tau_passive,
            "tau_net_s": self.tau_net,
            "tau_net_exact_s": self.final_root.tau,
            "gyrostat": self.gyrostat,
            "gyrostat_condition_met": (bool(ix.gyrostat_stable(cf.tau_corrected, self.tau_passive))
                                       if self.tau_passive is not None else None),
            "stable": self.stable,
        }


@dataclass(frozen=True)
class FlexModeResult:
    """One flexible mode's interaction (Eqs. 24-25) with structural damping by Eq. (20)."""

    frequency_hz: float
    zeta: float
    closed_form: ClosedForm
    exact: ModeRoot
    exact_eq24: ModeRoot

    @property
    def tau_structural(self) -> float:
        cf = self.closed_form
        return float(ix.structural_tau(cf.coupling, cf.omega, self.zeta))

    def _net(self, tau):
        return float(ix.tau_net(tau, self.tau_structural))

    @property
    def stable(self) -> bool:
        return is_stable([self.exact.root])

    def to_dict(self) -> dict:
        cf = self.closed_form
        tp, tc = self._net(cf.tau_published), self._net(cf.tau_corrected)
        return {
            "frequency_hz": self.frequency_hz,
            "rho": cf.coupling,
            "zeta_structural": self.zeta,
            "root_frequency_rad_s": cf.root_frequency,
            "gain": cf.gain,
            "gain_bar": cf.gain_bar,
            "phase_deg": math.degrees(cf.phase),
            "M": cf.M,
            "phase_stabilizes": bool(ix.phase_stabilizes(cf.phase)),
            "tau_dcs_published_s": cf.tau_published,
            "tau_dcs_closed_form_s": cf.tau_corrected,
            "tau_structural_s": self.tau_structural,
            "tau_published_s": tp,
            "tau_closed_form_s": tc,
            "tau_exact_s": self.exact.tau,
            "tau_exact_eq24_s": self.exact_eq24.tau,
            "damping_ratio_published": float(ix.damping_ratio(tp, cf.omega)),
            "damping_ratio_closed_form": float(ix.damping_ratio(tc, cf.root_frequency)),
            "damping_ratio_exact": self.exact.damping_ratio,
            "root": _root_dict(self.exact.root),
            "root_identification": self.exact.method,
            "root_separation": self.exact.separation,
            "stable": self.stable,
        }


@dataclass(frozen=True)
class LoopResult:
    """Closed-loop stability (every root) and rigid-body loop margins."""

    eigenvalues: np.ndarray
    margins: Margins

    @property
    def closed_loop_stable(self) -> bool:
        return is_stable(self.eigenvalues)

    def to_dict(self) -> dict:
        m = self.margins
        return {
            "closed_loop_stable": self.closed_loop_stable,
            "gain_margin_db": m.gain_margin_db,
            "phase_margin_deg": m.phase_margin_deg,
            "crossover_rad_s": m.crossover_rad_s,
            "phase_crossover_rad_s": m.phase_crossover_rad_s,
            "upper_gain_margin_db": m.upper_gain_margin_db,
            "lower_gain_margin_db": m.lower_gain_margin_db,
            "max_real_part": float(np.max(self.eigenvalues.real)) if self.eigenvalues.size else None,
            "n_roots": int(self.eigenvalues.size),
        }


@dataclass(frozen=True)
class Analysis:
    """Result of :func:`analyze`; ``to_dict()`` gives the JSON object of ``design.md``."""

    vehicle: DualSpinVehicle
    controller: Controller
    nutation: NutationResult | None
    flex_modes: list[FlexModeResult]
    loop: LoopResult
    name: str = ""
    sampled: dict | None = None       # z-domain results of a sampled-data controller (dualspin.sampled)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "nutation": self.nutation.to_dict() if self.nutation else None,
            "flex_modes": [f.to_dict() for f in self.flex_modes],
            "loop": self.loop.to_dict(),
            "sampled": self.sampled,
            "models": MODELS,
        }


def analyze(vehicle: DualSpinVehicle, controller, name: str = "") -> Analysis:
    """Closed forms and exact roots for nutation and every flexible mode, and the loop margins."""
    c = as_controller(controller)
    v = vehicle
    eig_np = closed_loop_eigenvalues(v, c, passive=False)
    exact = mode_roots(v, c, "coupled", passive=False, eigenvalues=eig_np)
    exact24 = mode_roots(v, c, "eq24", passive=False)
    if v.passive is not None and v.has_nutation:
        eig = closed_loop_eigenvalues(v, c, passive=True)
        with_p = mode_roots(v, c, "coupled", passive=True, eigenvalues=eig)[0]
    else:
        eig, with_p = eig_np, None
    cfs = [ClosedForm.from_arrays(m) for m in batch.closed_forms(batch.Batch.of(v, c))]
    k = 0
    nut = None
    if v.has_nutation:
        nut = NutationResult(cfs[0], exact[0], exact24[0], with_p,
                             v.passive.time_constant if v.passive else None, v.is_gyrostat)
        k = 1
    flex = [FlexModeResult(m.frequency, m.zeta, cfs[k + i], exact[k + i], exact24[k + i])
            for i, m in enumerate(v.flex_modes)]
    loop = LoopResult(eig, rigid_loop_margins(v.Izz_payload, c))
    sampled = None
    if c.sampling is not None:
        from .sampled import analyze_sampled
        sampled = analyze_sampled(v, c, [m.tau for m in exact])
    return Analysis(v, c, nut, flex, loop, name, sampled)
