"""``analyze``: the despin-loop interaction with nutation and each flexible mode, for one design.

``analyze`` is row 0 of the results table (:mod:`dualspin.results`) of the
one-point batch of the design, solved by the one vectorised solver
(:mod:`dualspin.core.solve`): for every mode, side by side, the paper's formula
as published, the corrected closed form, the exact closed-loop root (loop only
and net of passive and structural damping), the mode's verdict, and the loop's
margins. The ``MODELS`` dictionary, also in the JSON, says which plant each
number uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .compensators import Controller, as_controller
from .core import closedform as ix
from .core import solve
from .core.solve import exact_roots, is_stable
from .margins import Margins, loop_dict, rigid_loop_margins
from .params import one_point
from .results import evaluate_batch, row, verdict
from .vehicle import DualSpinVehicle

MODELS = {
    "tau_published_s": "closed form, Eq. 15/25 as printed, H from the Eq. 24 product plant",
    "tau_closed_form_s": "closed form, corrected first order, H from the Eq. 24 product plant",
    "tau_exact_s": "exact root, coupled state-space plant (Eqs. 1-4 + hybrid-coordinate modes); nutation: the "
                   "despin loop alone; a flexible mode: with its structural damping",
    "tau_net_exact_s": "exact root of the same plant with passive damping and structural damping (net)",
    "tau_net_closed_form_s": "corrected closed form combined with passive / structural damping by Eqs. 20-21",
    "tau_exact_eq24_s": "exact root, the paper's Eq. 24 product-of-dipoles plant",
    "stable": "net: the exact root with every damping source in the left half plane",
    "verdict": "loop_effect = sign of the loop's contribution to the exact net root's real part (loop on "
               "vs loop open); gain advice from the exact root locus at the design gain",
    "loop": "margins of the rigid-body loop H(s) = G(s)/(Izz_payload s^2); "
            "closed_loop_stable from every root of the coupled closed loop (net)",
    "sampled": "with controller.sample_time: exact z-domain roots of the Tustin controller with the plant "
               "discretised exactly under the zero-order hold (s = ln z / T), and the sampled closed form; "
               "the other sections are then the continuous-controller equivalent",
}

GAIN_STEP = 1e-3       # relative gain change for the slope of the exact root locus


@dataclass(frozen=True)
class ClosedForm:
    """First-order interaction of one mode (Eqs. 13-17 / 25), read from the mode's result row."""

    coupling: float          # r or rho
    omega: float             # omega_n or omega_f (rad/s)
    root_frequency: float    # |s_o| (rad/s)
    H: complex               # H(s_o) = A e^{j phi}
    tau_published: float     # the despin loop's (tau_dcs)
    tau_corrected: float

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


@dataclass(frozen=True)
class ModeRoot:
    """The exact closed-loop root of one mode and how it was identified."""

    name: str
    root: complex              # upper half plane
    method: str                # :data:`dualspin.core.solve.METHOD_NAMES`
    separation: float          # distance to the nearest other closed-loop root / |root|
    eigen_mismatch: float      # |root - nearest eigenvalue| / |root|

    @property
    def tau(self) -> float:
        """-1/Re(root); inf for an undamped root."""
        return solve.tau_of_root(self.root)

    @property
    def damping_ratio(self) -> float:
        """-Re(root)/|root|."""
        return solve.damping_ratio_of_root(self.root)


@dataclass(frozen=True)
class ModeResult:
    """One mode's results: its row of the results table and its verdict."""

    name: str
    data: dict = field(repr=False)
    verdict: dict = field(repr=False)
    closed_form: ClosedForm = field(repr=False)
    exact: ModeRoot = field(repr=False)          # the loop-only root (nutation) / with structural damping (mode)
    net: ModeRoot = field(repr=False)            # the net root

    @property
    def tau_exact(self) -> float:
        return self.data["tau_exact_s"]

    @property
    def damping_ratio_exact(self) -> float:
        return self.data["damping_ratio_exact"]

    @property
    def tau_net_exact(self) -> float:
        return self.data["tau_net_exact_s"]

    @property
    def damping_ratio_net_exact(self) -> float:
        return self.data["damping_ratio_net_exact"]

    @property
    def stable(self) -> bool:
        return self.data["stable"]

    def to_dict(self) -> dict:
        return {**self.data, "verdict": self.verdict}

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.name}: tau_exact {self.tau_exact:.6g} s, damping "
                f"{100 * self.damping_ratio_net_exact:.4g} % net, {'stable' if self.stable else 'UNSTABLE'}, "
                f"loop {self.verdict['loop_effect']})")


class NutationResult(ModeResult):
    """Nutation-mode interaction: closed forms, exact root, passive damping (Eqs. 11-23)."""

    @property
    def tau_net(self) -> float:
        """Eq. (21) on the corrected closed form (tau_dcs alone without passive damping)."""
        return self.data["tau_net_s"]


class FlexModeResult(ModeResult):
    """One flexible mode's interaction (Eqs. 24-25) with structural damping by Eq. (20)."""

    @property
    def frequency_hz(self) -> float:
        return self.data["frequency_hz"]


@dataclass(frozen=True)
class LoopResult:
    """Closed-loop stability (every root of the coupled loop, net) and the rigid-body loop's margins.

    ``to_dict()`` is ``analyze --json``'s ``loop`` object. The margin conventions are those of
    :mod:`dualspin.core.margins` (written there once); its keys:

    ``closed_loop_stable``, ``max_real_part``, ``n_roots``
        From every closed-loop eigenvalue of the *coupled* loop (nutation and flexible modes, passive
        damping; a delay by its Pade approximant refined on the exact equation).
    ``rigid_loop_stable``, ``rigid_loop_rhp_roots``
        The loop H(s) = G(s) exp(-sT)/(Izz^P s^2) alone, delay exact (Nyquist count): the loop the
        margins describe. The modes' dipoles are nearly cancelling pole-zero pairs, so in practice an
        unstable rigid loop makes the coupled loop unstable too (checked for delays up to 12 s on the
        paper's examples); the converse need not hold: nutation or a flexible mode can be driven
        unstable by a rigid loop with good margins.
    ``crossovers_rad_s``, ``phase_margins_deg``
        Every gain crossover and the phase margin at each.
    ``phase_crossovers_rad_s``, ``phase_crossover_gains_db``
        Every phase crossover (-180 deg mod 360) and the loop gain 20 log10 |H| there.
    ``gain_margin_up_db``, ``gain_margin_down_db``
        The smallest gain increase / decrease that destabilises, both as positive dB (inf if none).
    ``gain_margin_db``, ``phase_margin_deg``, ``crossover_rad_s``, ``phase_crossover_rad_s``
        python-control's headline values: the gain margin at the phase crossover closest to 0 dB
        (for a conditionally stable loop possibly the lower margin, as negative dB) and the phase
        margin smallest in magnitude, with their frequencies; ``phase_margin_deg`` is one of
        ``phase_margins_deg`` and ``crossover_rad_s`` one of ``crossovers_rad_s``.
    ``upper_gain_margin_db``, ``lower_gain_margin_db``
        ``gain_margin_up_db`` and ``-gain_margin_down_db`` (the older spelling of the same margins).

    If the rigid loop is unstable every margin is NaN (``null`` in JSON) and ``rigid_loop_stable``
    is false: there is no margin to a boundary already crossed. The frequencies stay.

    With a digital controller ``sampled.loop`` has the same keys for the discrete loop (Tustin
    controller, payload under the zero-order hold with the computation delay; frequencies up to
    pi/T; the closed-loop verdict from the z-domain roots; unstable means |z| >= 1).
    """

    eigenvalues: np.ndarray
    margins: Margins

    @property
    def closed_loop_stable(self) -> bool:
        """Every root of the coupled closed loop in the open left half plane."""
        return is_stable(self.eigenvalues)

    @property
    def rigid_loop_stable(self) -> bool:
        """The rigid-body loop H alone (delay exact) is stable: the loop the margins describe."""
        return self.margins.rigid_loop_stable

    def to_dict(self) -> dict:
        """The ``loop`` object of ``analyze --json`` (keys in the class docstring)."""
        return loop_dict(self.eigenvalues, self.margins)


@dataclass(frozen=True)
class Analysis:
    """Result of :func:`analyze`; ``to_dict()`` gives the JSON object of the contract."""

    vehicle: DualSpinVehicle = field(repr=False)
    controller: Controller = field(repr=False)
    nutation: NutationResult | None
    flex_modes: list[FlexModeResult]
    loop: LoopResult = field(repr=False)
    name: str = ""
    sampled: dict | None = field(default=None, repr=False)   # z-domain results of a digital controller
    columns: dict = field(default_factory=dict, repr=False)   # the one-point results table

    @property
    def modes(self) -> list[ModeResult]:
        return ([self.nutation] if self.nutation else []) + list(self.flex_modes)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "nutation": self.nutation.to_dict() if self.nutation else None,
            "flex_modes": [f.to_dict() for f in self.flex_modes],
            "loop": self.loop.to_dict(),
            "sampled": self.sampled,
            "models": MODELS,
        }


def _mode_root(r, i=0) -> ModeRoot:
    sep = float(r.separation[i]) if r.separation is not None else math.nan
    mism = float(r.eigen_mismatch[i]) if r.eigen_mismatch is not None else math.nan
    return ModeRoot(r.name, complex(r.root[i]), solve.METHOD_NAMES[int(r.method[i])], sep, mism)


def _repeated(cols: dict, names: list[str], name: str, roots) -> dict | None:
    """The ``repeated`` object of a flexible mode in a group of repeated modes (None when it is not):
    the group's modes, the member that carries the coupling, its rho and every member's net root."""
    lead = int(cols[f"{name}.repeated_group"][0])
    flex = [n for n in names if n != "nutation"]
    members = [n for n in flex if int(cols[f"{n}.repeated_group"][0]) == lead]
    if len(members) < 2:
        return None
    by_name = {r.name: complex(r.root[0]) for r in roots}
    return {"modes": members, "coupled_member": f"flex_modes.{lead}",
            "rho_total": float(cols[f"flex_modes.{lead}.rho"][0]),
            "net_roots": [{"re": by_name[n].real, "im": by_name[n].imag} for n in members]}


def gain_slopes(b, step: float = GAIN_STEP) -> list[float]:
    """d(net decay rate)/d(ln gain) of every mode's exact root at the design gain (central difference
    on the one solver, the loop gain scaled by 1 -+ ``step``)."""
    two = b.take(np.array([0, 0]))
    k = np.array([1.0 - step, 1.0 + step])
    two = replace(two, num=[np.asarray(x) * k for x in two.num])
    cols, _ = evaluate_batch(two)
    names = [c[:-len(".net_root_re")] for c in cols if c.endswith(".net_root_re")]
    dl = math.log((1 + step) / (1 - step))
    return [float(-(cols[f"{n}.net_root_re"][1] - cols[f"{n}.net_root_re"][0]) / dl) for n in names]


def analyze(vehicle: DualSpinVehicle, controller, name: str = "") -> Analysis:
    """Closed forms, exact roots and verdicts for nutation and every flexible mode, and the loop margins.

    Parameters
    ----------
    vehicle : DualSpinVehicle
        Mass properties, rotor spin, flexible modes and passive damping (SI).
    controller : Controller or python-control system
        The despin controller G(s), T_z = -G(s) theta_z.
    name : str
        A label carried into the result.

    Returns
    -------
    Analysis
        ``nutation`` (None for a single-axis body) and ``flex_modes`` results, each with the
        published Eq. (15)/(25), the corrected closed form, the exact root (loop-only and net) and
        a verdict; ``loop`` with the closed-loop stability and the rigid-loop margins; ``sampled``
        for a digital controller. ``to_dict()`` is the ``analyze --json`` object.

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> round(dualspin.analyze(d.vehicle, d.controller).nutation.tau_exact, 1)
    131.0
    """
    c = as_controller(controller)
    v = vehicle
    b = one_point(v, c)
    eig_loop = solve.closed_loop_eigenvalues(b, passive=False)
    eig = solve.closed_loop_eigenvalues(b, passive=True) if b.has_passive else eig_loop
    cols, (loop, net) = evaluate_batch(b, exact=True, eq24=True, eigenvalues=(eig_loop, eig))
    slopes = gain_slopes(b)
    names = [r.name for r in loop]
    passive = " and ".join(x for x, on in (("passive damping", v.passive is not None),
                                           ("damper", v.damper is not None)) if on) or "passive damping"
    results = []
    for k, nm in enumerate(names):
        d = row(cols, nm)
        lr, nr = _mode_root(loop[k]), _mode_root(net[k]) if net is not None else _mode_root(loop[k])
        d["root_separation"] = lr.separation
        is_nut = nm == "nutation"
        if is_nut:
            d["gyrostat"] = v.is_gyrostat
            if v.passive is None:
                d["tau_passive_s"] = None
                d["gyrostat_condition_met"] = None
            d["energy_sink"] = None if v.damper is None else {
                "tau_s": d["energy_sink_tau_s"], "stabilizing": bool(d["energy_sink_tau_s"] > 0),
                "coupling": d["energy_sink_coupling"],
                "method": "energy sink (dissipation of the payload damper driven by the undamped nutation at "
                          "|s_o|, over the nutation energy; core.closedform.energy_sink); valid for coupling << 1"}
        cf = ClosedForm(d["r" if is_nut else "rho"], d["frequency_rad_s"] if is_nut else 2 * math.pi * d["frequency_hz"],
                        d["root_frequency_rad_s"], complex(d["gain"] * np.exp(1j * math.radians(d["phase_deg"]))),
                        d["tau_published_s"] if is_nut else d["tau_dcs_published_s"],
                        d["tau_closed_form_s"] if is_nut else d["tau_dcs_closed_form_s"])
        vd = verdict(d, "r" if is_nut else "rho", slopes[k], passive_name=passive)
        if not is_nut:
            d["repeated"] = _repeated(cols, names, nm, net if net is not None else loop)
            if d["repeated"]:
                others = [x for x in d["repeated"]["modes"] if x != nm]
                vd["advice"].append(f"repeated mode: one uncoupled root with {', '.join(others)}; the group is "
                                    f"rotated so that {d['repeated']['coupled_member']} carries its whole coupling "
                                    "and the others are uncoupled (their closed-loop root is the open-loop root)")
        results.append((NutationResult if is_nut else FlexModeResult)(nm, d, vd, cf, lr, nr))
    nut = results[0] if v.has_nutation else None
    flex = results[1:] if v.has_nutation else results
    lp = LoopResult(eig[0], rigid_loop_margins(v.Izz_payload, c))
    sampled = None
    if c.sampling is not None:
        from .sampled import analyze_sampled
        sampled = analyze_sampled(v, c, [(r.tau_exact, r.tau_net_exact) for r in results])
    return Analysis(v, c, nut, flex, lp, name, sampled, cols)


def closed_loop_eigenvalues(vehicle: DualSpinVehicle, controller, passive: bool = True) -> np.ndarray:
    """All closed-loop roots of the state-space loop (Eqs. 1-4 + modes + controller) of one design,
    a delay by its Pade approximant refined on the exact equation (:func:`dualspin.core.solve.closed_loop_eigenvalues`)."""
    return solve.closed_loop_eigenvalues(one_point(vehicle, as_controller(controller)), passive)[0]


def mode_roots(vehicle: DualSpinVehicle, controller, model: str = "coupled", passive: bool = True,
               force_continuation: bool = False) -> list[ModeRoot]:
    """Exact closed-loop root of every mode (nutation first, then each flexible mode) of one design:
    the N = 1 case of :func:`dualspin.core.solve.exact_roots`. ``model`` is ``"coupled"`` (the
    state-space plant) or ``"eq24"`` (the paper's product of dipoles)."""
    b, _ = solve.repeated_modes(one_point(vehicle, as_controller(controller)))
    passive = passive and b.has_passive
    eig = solve.closed_loop_eigenvalues(b, passive) if model == "coupled" else None
    rs = exact_roots(b, passive=passive, model=model, eigenvalues=eig, force_fallback=force_continuation)
    return [_mode_root(r) for r in rs]
