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

import html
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
    "tau_net_exact_s": "exact root of the same plant with passive damping, dampers and structural damping (net); "
                       "with a rotor damper the nutation's is the Floquet exponent of the periodic linear model "
                       "(net_root_method 'floquet', floquet.period_s)",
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
DEFAULT_NUTATION_RATE = 0.005      # rad/s: the stated initial transverse rate (simulate, analyze, montecarlo)


def loop_torque_demand(G, Izz_payload: float, Ixz_payload: float, nutation_rate, frequency: float):
    """Torque amplitude |T_z| the linear loop demands of the motor against a nutation of transverse
    rate amplitude ``nutation_rate`` (N m): the one home of this number.

    Eq. (3) with T_z = -G(s) theta_z and the rigid payload spin axis gives, for the nutation phasor
    omega_x at s = j w (Eq. 12, w the nutation frequency),

        omega_z = Ixz omega_x / (Izz^P (1 + H(s))),   H = G / (Izz^P s^2)

    (step 1 of :func:`dualspin.core.closedform.energy_sink`), theta_z = omega_z / s and so

        |T_z| = |G(j w)| Ixz^P |omega_x| / (Izz^P w |1 + H(j w)|).

    Flexible modes and dampers are left out (at the nutation frequency their dipoles are near 1).

    Parameters
    ----------
    G : callable
        The controller's frequency response G(s) (N m/rad), e.g. a :class:`~dualspin.compensators.Controller`.
    Izz_payload, Ixz_payload : float
        Payload spin-axis inertia and product of inertia (kg m^2).
    nutation_rate : float or array_like
        Transverse rate amplitude |omega_x| (rad/s).
    frequency : float
        Nutation frequency w (rad/s): the imaginary part of the exact closed-loop nutation root.

    Returns
    -------
    float or ndarray
        The demanded torque amplitude (N m).
    """
    s = 1j * float(frequency)
    g = complex(G(s))
    H = g / (Izz_payload * s * s)
    return abs(g) * abs(Ixz_payload) * np.abs(nutation_rate) / (Izz_payload * abs(frequency) * abs(1.0 + H))


@dataclass(frozen=True)
class MotorCheck:
    """Whether the loop saturates the despin motor for a stated initial nutation (``analyze --json``'s
    ``motor``).

    Attributes
    ----------
    torque_limit : float
        ``motor.torque_limit`` (N m; inf without a limit).
    demand : float or None
        :func:`loop_torque_demand` at ``nutation_rate`` (None for a single-axis body: no nutation).
    nutation_rate : float
        The stated transverse rate amplitude (rad/s).
    frequency : float or None
        The nutation frequency at which the demand is evaluated (rad/s).
    """

    torque_limit: float
    demand: float | None
    nutation_rate: float
    frequency: float | None

    @property
    def saturates(self) -> bool | None:
        """demand > torque_limit (None without nutation)."""
        return None if self.demand is None else bool(self.demand > self.torque_limit)

    @property
    def ratio(self) -> float | None:
        """demand / torque_limit (the describing-function argument's inverse; None without nutation)."""
        return None if self.demand is None else self.demand / self.torque_limit

    def to_dict(self) -> dict:
        return {"torque_limit_n_m": self.torque_limit if math.isfinite(self.torque_limit) else None,
                "demand_n_m": self.demand, "nutation_rate_rad_s": self.nutation_rate,
                "frequency_rad_s": self.frequency, "saturates": self.saturates,
                "method": "|T| = |G(jw)| Ixz |omega_x| / (Izz w |1 + H(jw)|) at the exact nutation frequency "
                          "(Eq. 3, rigid spin axis); while saturated the decay is from simulation "
                          "(dualspin simulate), not the linear theory"}


def motor_check(vehicle: DualSpinVehicle, controller, motor, nutation_rate: float = DEFAULT_NUTATION_RATE,
                frequency: float | None = None) -> MotorCheck:
    """The :class:`MotorCheck` of ``motor`` (a :class:`~dualspin.hardware.Motor`) for the design, the
    demand from :func:`loop_torque_demand` at ``frequency`` (the exact nutation frequency; default the
    open-loop root |s_o| of Eq. 12)."""
    if not vehicle.has_nutation:
        return MotorCheck(motor.torque_limit, None, float(nutation_rate), None)
    w = abs(vehicle.s_o) if frequency is None else float(frequency)
    c = as_controller(controller)
    return MotorCheck(motor.torque_limit, float(loop_torque_demand(c, vehicle.Izz_payload, vehicle.Ixz_payload,
                                                                   nutation_rate, w)), float(nutation_rate), w)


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
        return float(ix.loop_phase(self.H))

    @property
    def gain_bar(self) -> float:
        return float(ix.gain_bar(self.gain, self.coupling))

    @property
    def M(self) -> float:
        return float(ix.m_function(self.gain_bar, self.phase))


@dataclass(frozen=True)
class ModeRoot:
    """The exact closed-loop root of one mode and how it was identified (:func:`mode_roots`).

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> r = dualspin.analyze(d.vehicle, d.controller).nutation.exact
    >>> r.name, round(r.tau, 2), r.method
    ('nutation', 131.02, 'newton from the closed form')
    """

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


class _Column:
    """A per-mode result read from the mode's row of the results table: ``result.<attribute>`` is
    ``result.to_dict()[key]``. The one mechanism behind every per-mode attribute of
    :class:`NutationResult` and :class:`FlexModeResult` (nothing is recomputed)."""

    def __init__(self, key: str, doc: str):
        self.key = key
        self.__doc__ = f"{doc} (``to_dict()[{key!r}]``)"

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        return obj.data[self.key]


def columns_of(cls) -> dict[str, str]:
    """Attribute name -> results-table key of every per-mode attribute of a mode-result class.

    Examples
    --------
    >>> from dualspin.analysis import FlexModeResult, columns_of
    >>> columns_of(FlexModeResult)["tau_exact"]
    'tau_exact_s'
    """
    return {n: d.key for k in reversed(cls.__mro__) for n, d in vars(k).items() if isinstance(d, _Column)}


def _g(x, unit: str = "", fmt: str = ".3g") -> str:
    """A headline number: 3 significant figures, '-' for a missing value."""
    return "-" if x is None else f"{format(x, fmt)}{' ' + unit if unit else ''}"


@dataclass(frozen=True)
class ModeResult:
    """One mode's results: its row of the results table (``data``) and its verdict.

    Every per-mode number is an attribute read from ``data`` (``to_dict()`` without the verdict);
    those below are common to nutation and flexible modes. Times in s, damping ratios as fractions.
    ``tau_*`` of nutation are the despin loop's own (Eq. 15); of a flexible mode they include its
    structural damping (Eq. 25 with Eq. 20); ``*_net_*`` add passive / structural damping (Eqs. 20-21).

    Attributes
    ----------
    name : str
        ``"nutation"`` or ``"flex_modes.<i>"``.
    data : dict
        The mode's row of :mod:`dualspin.results` (keys as in ``analyze --json``).
    verdict : dict
        ``stable``, ``loop_effect`` (damps / drives / none), ``limited_by`` and ``advice``
        (:func:`dualspin.results.verdict`).
    closed_form : ClosedForm
        The first-order interaction (Eqs. 13-17 / 25).
    exact, net : ModeRoot
        The exact closed-loop root, loop only and net.

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_pointing_no_notch")
    >>> f = dualspin.analyze(d.vehicle, d.controller).modes[0]
    >>> f.stable, f.verdict["loop_effect"], round(100 * f.damping_ratio_net_exact, 3)
    (False, 'drives', -0.171)
    """

    name: str
    data: dict = field(repr=False)
    verdict: dict = field(repr=False)
    closed_form: ClosedForm = field(repr=False)
    exact: ModeRoot = field(repr=False)          # the loop-only root (nutation) / with structural damping (mode)
    net: ModeRoot = field(repr=False)            # the net root

    tau_published = _Column("tau_published_s", "time constant, the paper's Eq. (15)/(25) as printed [s]")
    tau_closed_form = _Column("tau_closed_form_s", "time constant, corrected first-order closed form [s]")
    tau_exact = _Column("tau_exact_s", "time constant -1/Re s of the exact closed-loop root [s]")
    tau_exact_eq24 = _Column("tau_exact_eq24_s", "time constant of the exact root of the Eq. (24) plant [s]")
    tau_net_closed_form = _Column("tau_net_closed_form_s", "net time constant, closed form with Eqs. (20)-(21) [s]")
    tau_net = _Column("tau_net_closed_form_s", "net time constant by Eqs. (20)-(21), as tau_net_closed_form [s]")
    tau_net_exact = _Column("tau_net_exact_s", "net time constant of the exact root [s]")
    damping_ratio_published = _Column("damping_ratio_published", "damping ratio of tau_published")
    damping_ratio_closed_form = _Column("damping_ratio_closed_form", "damping ratio of tau_closed_form")
    damping_ratio_exact = _Column("damping_ratio_exact", "damping ratio -Re s/|s| of the exact root")
    damping_ratio_net_closed_form = _Column("damping_ratio_net_closed_form", "damping ratio of tau_net_closed_form")
    damping_ratio_net_exact = _Column("damping_ratio_net_exact", "damping ratio of the exact net root")
    gain = _Column("gain", "loop gain A = |H(s_o)| at the mode (Eq. 14)")
    gain_bar = _Column("gain_bar", "A-bar = A/(1 - r) (or K/(1 - rho))")
    phase_deg = _Column("phase_deg", "loop phase phi = arg H(s_o) in [0, 360) [deg]")
    M = _Column("M", "M(A-bar, phi) of Eq. (16)")
    phase_stabilizes = _Column("phase_stabilizes", "the phase rule 180 < phi < 360 deg (Eq. 17)")
    root_frequency_rad_s = _Column("root_frequency_rad_s", "frequency of the open-loop root |s_o| [rad/s]")
    loop_rate_per_s = _Column("loop_rate_per_s", "the loop's contribution to the decay rate [1/s]")
    root_identification = _Column("root_identification", "how the exact root was identified")
    root_separation = _Column("root_separation", "distance to the nearest other closed-loop root / |root|")
    stable = _Column("stable", "net: the exact net root in the left half plane")

    @property
    def label(self) -> str:
        """A readable name (``Nutation``, ``Flexible mode 0 (15.547 Hz)``)."""
        return self.name

    def to_dict(self) -> dict:
        """The mode's object of ``analyze --json``: its row and its ``verdict``."""
        return {**self.data, "verdict": self.verdict}

    def _state(self) -> str:
        return f"{'stable' if self.stable else 'UNSTABLE'}, loop {self.verdict['loop_effect']}"

    def _html_row(self) -> list[str]:
        d = self.data
        c = "r" if "r" in d else "rho"
        return [self.label, f"{c} {d[c]:.4g}", f"{d['root_frequency_rad_s']:.5g}", f"{d['gain']:.4g}",
                f"{d['phase_deg']:.1f}"] + [_g(d[k], fmt=".5g") for k in (
                    "tau_published_s", "tau_closed_form_s", "tau_exact_s", "tau_net_exact_s")] + [
                _g(100 * d[k], fmt=".4f") for k in ("damping_ratio_published", "damping_ratio_closed_form",
                                                   "damping_ratio_exact", "damping_ratio_net_exact")] + [
                "yes" if self.stable else "NO", self.verdict["loop_effect"], self.verdict["limited_by"]]

    def _repr_html_(self) -> str:
        """The mode's results and verdict as an HTML table (Jupyter)."""
        return _html([self], None, type(self).__name__)


class NutationResult(ModeResult):
    """Nutation-mode interaction: closed forms, exact root, passive damping (Eqs. 11-23).

    Besides the attributes common to every mode (:class:`ModeResult`): ``r``, ``coupling``
    (= r, Eq. 13), ``frequency_rad_s`` (omega_n, Eq. 5), ``tau_high_gain`` / ``tau_low_gain``
    (the limits of Eq. 15), ``tau_passive`` and ``gyrostat_condition_met`` (Eq. 23; None without
    passive damping).

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> n = dualspin.analyze(d.vehicle, d.controller).nutation
    >>> n
    <NutationResult nutation: tau 131 s (corrected 132 s, published 131 s), net tau 131 s, ζ 0.518 %: stable, loop damps>
    >>> n.tau_exact == n.to_dict()["tau_exact_s"]
    True
    """

    coupling = _Column("r", "coupling r = Ixz^2/(Izz^P Ixx) (Eq. 13)")
    r = _Column("r", "coupling r = Ixz^2/(Izz^P Ixx) (Eq. 13)")
    frequency_rad_s = _Column("frequency_rad_s", "nutation frequency omega_n (Eq. 5) [rad/s]")
    tau_high_gain = _Column("tau_high_gain_s", "high-gain limit of Eq. (15) [s]")
    tau_low_gain = _Column("tau_low_gain_s", "low-gain limit of Eq. (15) [s]")
    tau_passive = _Column("tau_passive_s", "passive-damping time constant (None without) [s]")
    gyrostat_condition_met = _Column("gyrostat_condition_met", "Eq. (23) by the closed form (None without passive damping)")

    @property
    def label(self) -> str:
        return "Nutation"

    def __repr__(self) -> str:
        return (f"<{type(self).__name__} {self.name}: tau {_g(self.tau_exact, 's')} (corrected "
                f"{_g(self.tau_closed_form, 's')}, published {_g(self.tau_published, 's')}), net tau "
                f"{_g(self.tau_net_exact, 's')}, ζ {_g(100 * self.damping_ratio_net_exact, '%')}: {self._state()}>")


class FlexModeResult(ModeResult):
    """One flexible mode's interaction (Eqs. 24-25) with structural damping by Eq. (20).

    Besides the attributes common to every mode (:class:`ModeResult`, the same as
    :class:`NutationResult`'s): ``rho``, ``coupling`` (= rho = delta^2/Izz^P), ``frequency_hz``,
    ``zeta_structural``, ``tau_dcs_published`` / ``tau_dcs_closed_form`` (the loop's interaction
    alone, Eq. 25) and ``tau_structural``.

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_pointing")
    >>> f = dualspin.analyze(d.vehicle, d.controller).flex_modes[0]
    >>> f
    <FlexModeResult flex_modes.0 at 15.5 Hz: ζ 0.439 % (corrected 0.44 %, published 0.542 %), net ζ 0.439 %: stable, loop damps>
    >>> round(f.tau_exact, 3), f.stable
    (2.171, True)
    """

    coupling = _Column("rho", "coupling rho = delta^2/Izz^P (Eq. 24)")
    rho = _Column("rho", "coupling rho = delta^2/Izz^P (Eq. 24)")
    frequency_hz = _Column("frequency_hz", "the mode's frequency omega_f / 2 pi (Eq. 24) [Hz]")
    zeta_structural = _Column("zeta_structural", "structural damping ratio")
    tau_dcs_published = _Column("tau_dcs_published_s", "the loop's interaction alone, Eq. (25) as printed [s]")
    tau_dcs_closed_form = _Column("tau_dcs_closed_form_s", "the loop's interaction alone, corrected [s]")
    tau_structural = _Column("tau_structural_s", "structural damping's time constant [s]")

    @property
    def label(self) -> str:
        return f"Flexible mode {self.name.rsplit('.', 1)[-1]} ({self.frequency_hz:.5g} Hz)"

    def __repr__(self) -> str:
        z = lambda x: _g(100 * x, "%")  # noqa: E731
        return (f"<{type(self).__name__} {self.name} at {_g(self.frequency_hz, 'Hz')}: ζ "
                f"{z(self.damping_ratio_exact)} (corrected {z(self.damping_ratio_closed_form)}, published "
                f"{z(self.damping_ratio_published)}), net ζ {z(self.damping_ratio_net_exact)}: {self._state()}>")


# --- HTML (Jupyter) -----------------------------------------------------------------------------

_HTML_HEADER = ("mode", "coupling", "|s_o| [rad/s]", "A", "φ [deg]", "τ published [s]", "τ corrected [s]",
                "τ exact [s]", "τ net exact [s]", "ζ published [%]", "ζ corrected [%]", "ζ exact [%]",
                "ζ net exact [%]", "stable", "loop", "limited by")


def _html_table(header, rows, cls: str) -> str:
    """An HTML table; every cell escaped."""
    e = html.escape
    head = "".join(f"<th>{e(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _html(modes, loop, title: str, extra: str = "") -> str:
    """The modes' results table, their verdicts (worded by :func:`dualspin.textout.verdict_summary`),
    with ``loop`` (a ``loop`` object of ``analyze --json``) the loop's rows, then ``extra`` (HTML)."""
    from .textout import loop_rows, verdict_summary    # the ui layer words the verdicts (notebook view)

    e = html.escape
    parts = [f"<div><strong>{e(title)}</strong>", _html_table(_HTML_HEADER, [m._html_row() for m in modes],
                                                             "dualspin-modes")]
    items = []
    for m in modes:
        head, bullets = verdict_summary(m.label, m.to_dict())
        items.append(f"<li>{e(head)}<ul>" + "".join(f"<li>{e(b)}</li>" for b in bullets) + "</ul></li>")
    parts.append(f'<ul class="dualspin-verdicts">{"".join(items)}</ul>')
    if loop is not None:
        parts.append(_html_table(("loop (rigid-body H = G/(Izz^P s^2))", ""), loop_rows(loop), "dualspin-loop"))
    return "".join(parts) + extra + "</div>"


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

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> lp = dualspin.analyze(d.vehicle, d.controller).loop
    >>> lp
    <LoopResult: PM 43.6° at 1.1 rad/s, GM +10 / -21 dB, 9 closed-loop roots>
    >>> round(lp.to_dict()["phase_margin_deg"], 2), lp.closed_loop_stable
    (43.63, True)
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

    def _headline(self) -> str:
        m = self.margins
        out = "" if self.closed_loop_stable else "closed loop UNSTABLE, "
        if not m.rigid_loop_stable:
            return out + "rigid loop unstable (no margins)"
        return out + f"PM {_g(m.phase_margin_deg)}° at {_g(m.crossover_rad_s, 'rad/s')}"

    def __repr__(self) -> str:
        m = self.margins
        gm = (f", GM +{_g(m.gain_margin_up_db)} / -{_g(m.gain_margin_down_db)} dB" if m.rigid_loop_stable else "")
        return f"<LoopResult: {self._headline()}{gm}, {self.eigenvalues.size} closed-loop roots>"


MAX_REPR_MODES = 4      # flexible modes listed in ``repr(Analysis)``
MAX_REPR_NAME = 100     # characters of the name shown there


@dataclass(frozen=True)
class Analysis:
    """Result of :func:`analyze`: every mode's results and verdict, and the loop's.

    Attributes
    ----------
    vehicle : DualSpinVehicle
    controller : Controller
        The design analysed (a python-control controller as converted by :func:`as_controller`).
    nutation : NutationResult or None
        None for a single-axis body.
    flex_modes : list of FlexModeResult
    loop : LoopResult
        Closed-loop stability and the rigid-body loop's margins.
    name : str
    sampled : dict or None
        With a digital controller, the z-domain results (``analyze --json``'s ``sampled``).
    columns : dict
        The one-point results table (:mod:`dualspin.results`) every number above is read from.

    Notes
    -----
    ``to_dict()`` is the ``analyze --json`` object; ``repr`` gives the headline numbers (net exact
    tau or damping ratio, verdict, phase margin), ``_repr_html_`` a table for Jupyter and
    :meth:`plot` a Bode, Nichols or root-locus figure.

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> a = dualspin.analyze(d.vehicle, d.controller, "example 1")
    >>> a
    <Analysis 'example 1': nutation tau 131 s (stable, loop damps), PM 43.6° at 1.1 rad/s>
    >>> a.modes[0] is a.nutation, a.loop.closed_loop_stable
    (True, True)
    """

    vehicle: DualSpinVehicle = field(repr=False)
    controller: Controller = field(repr=False)
    nutation: NutationResult | None
    flex_modes: list[FlexModeResult]
    loop: LoopResult = field(repr=False)
    name: str = ""
    sampled: dict | None = field(default=None, repr=False)   # z-domain results of a digital controller
    columns: dict = field(default_factory=dict, repr=False)   # the one-point results table
    motor: MotorCheck | None = field(default=None, repr=False)  # the saturation check of a [motor]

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
            "motor": self.motor.to_dict() if self.motor is not None else None,
        }

    def __repr__(self) -> str:
        name = self.name if len(self.name) <= MAX_REPR_NAME else self.name[:MAX_REPR_NAME - 3] + "..."
        parts = [f"nutation tau {_g(self.nutation.tau_net_exact, 's')} ({self.nutation._state()})"] \
            if self.nutation else []
        parts += [f"flex {i}: ζ {_g(100 * f.damping_ratio_net_exact, '%')} ({f._state()})"
                  for i, f in enumerate(self.flex_modes[:MAX_REPR_MODES])]
        if len(self.flex_modes) > MAX_REPR_MODES:
            parts.append(f"{len(self.flex_modes) - MAX_REPR_MODES} more flex modes")
        parts.append(self.loop._headline())
        if self.sampled:
            parts.append(f"sampled T {self.sampled['sample_time_s']:g} s: "
                         f"{'stable' if self.sampled['closed_loop_stable'] else 'UNSTABLE'}")
        return f"<Analysis {name!r}: {', '.join(parts)}>"

    def _repr_html_(self) -> str:
        """The results of every mode, their verdicts and the loop's margins as HTML (Jupyter)."""
        sampled = ""
        if self.sampled:
            rows = [[m["name"]] + [_g(m[k], fmt=".5g") for k in ("tau_exact_s", "tau_net_exact_s", "tau_closed_form_s",
                                                                 "tau_continuous_exact_s")]
                    + ["yes" if m["stable"] else "NO"] for m in self.sampled["modes"]]
            sampled = _html_table((f"sampled, T = {self.sampled['sample_time_s']:g} s", "τ exact, z [s]",
                                  "τ net exact, z [s]", "τ sampled closed form [s]", "τ continuous exact [s]",
                                  "stable"), rows, "dualspin-sampled")
        return _html(self.modes, self.loop.to_dict(), self.name or "dualspin analysis", sampled)

    def plot(self, kind: str = "bode", key: str = "controller.gain"):
        """A figure of the design (python-control style: :func:`analyze` computes, this draws).

        Parameters
        ----------
        kind : {"bode", "nichols", "locus"}
            The Bode plot or Nichols chart of the loop H(jw) = G/(Izz^P s^2) with the modes marked
            and the damping band 180-360 deg shaded, or the root locus of every mode's exact net root.
            With a digital controller they show the continuous equivalent.
        key : str
            For ``"locus"``: the dotted parameter varied from 0.1 to 10 times its value.

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        ValueError
            An unknown ``kind``.
        ConfigError
            ``key`` is not a parameter of the design (a python-control controller has no
            ``controller.gain``: vary a vehicle key).

        Examples
        --------
        >>> import dualspin
        >>> d = dualspin.load_example("paper_despin")
        >>> fig = dualspin.analyze(d.vehicle, d.controller).plot("nichols")
        >>> len(fig.axes)
        1
        """
        from . import plots                      # the ui layer draws (notebook view)
        from .config import Design
        from .frequency import loop_response, root_locus

        design = Design(self.name, self.vehicle, self.controller, {})
        if kind == "bode":
            return plots.bode_figure(loop_response(design))
        if kind == "nichols":
            return plots.nichols_figure(loop_response(design))
        if kind == "locus":
            return plots.locus_figure(root_locus(design, key))
        raise ValueError(f"kind must be 'bode', 'nichols' or 'locus', got {kind!r}")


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


def _nutation_dampers(d: dict, v: DualSpinVehicle, fl: dict) -> None:
    """The nutation row's passive-damping, energy-sink and Floquet objects (``analyze --json``), read
    from its columns (:mod:`dualspin.results`)."""
    d["passive"] = None if v.passive is None else {
        **{f"{k}_s": getattr(v.passive, k) for k in ("time_constant", "payload_time_constant", "rotor_time_constant")},
        "rate_per_s": v.passive.rate}
    d["energy_sink"] = None if not v.dampers else {
        "tau_s": d["energy_sink_tau_s"], "stabilizing": bool(d["energy_sink_tau_s"] > 0),
        "coupling": d["energy_sink_coupling"],
        "per_body": {"payload": d["energy_sink_payload_rate_per_s"], "rotor": d["energy_sink_rotor_rate_per_s"]},
        "exact_rate_per_s": d["energy_sink_exact_rate_per_s"],
        "first_order_error": d["energy_sink_first_order_error"],
        "method": "energy sink (Likins 1967): each damper's dissipation, driven by the undamped nutation as seen in "
                  "its body (lambda_P on the payload, lambda_P -+ spin on the rotor), weighted by lambda_P/lambda_body, "
                  "over the nutation energy (core.closedform.energy_sink_terms); valid for coupling << 1; "
                  "first_order_error: its loop-open value against the dampers' exact loop-open contribution"}
    fr = fl.get("net")
    d["net_root_method"] = "floquet" if fr is not None else "eigenvalue"
    d["floquet"] = None if fr is None else {
        "period_s": d["floquet_period_s"], "magnus_steps": int(fr.steps), "error_per_s": d["floquet_error_per_s"],
        "continuation_clear": bool(fr.ok[0]), "max_multiplier": float(fr.max_multiplier[0]),
        "method": "Floquet exponent of the periodic linear model (rotor damper): monodromy over one relative "
                  "revolution by fourth-order Magnus steps, continued from the time-invariant root in the rotor "
                  "dampers' coupling (core.floquet)"}


def gain_slopes(b, step: float = GAIN_STEP, roots=None, fixed=None) -> list[float]:
    """d(net decay rate)/d(ln gain) of every mode's exact root at the design gain: a central
    difference, the loop gain scaled by 1 -+ ``step``.

    With ``roots`` (the design's exact net roots, :class:`~dualspin.core.solve.RootArrays` of one
    point, as :func:`analyze` has them) the two roots are followed along the root locus from the
    design's own root, by Newton on the characteristic function at each gain: the slope is that of
    the mode's own root, whatever the modes around it, and no gain needs the continuation in the
    coupling that a mode beside another of nearly its frequency takes. A mode of ``fixed`` (uncoupled,
    rho = 0: its root is the uncoupled root at every gain) has slope 0. Where a Newton does not
    converge, or ends farther from the design root than a quarter of the distance to the nearest
    other closed-loop root, and without ``roots`` or with rotor dampers (whose net roots are Floquet
    exponents), both gains are solved from the start (``evaluate_batch(net_only=True)`` with passive
    damping, the same solver; without, the net root is the loop's)."""
    two = b.take(np.array([0, 0]))
    k = np.array([1.0 - step, 1.0 + step])
    two = replace(two, num=[np.asarray(x) * k for x in two.num])
    dl = math.log((1 + step) / (1 - step))
    out = None
    if roots is not None and not (b.plant.nutation and b.plant.has_rotor_damper):
        fixed = np.zeros(len(roots), bool) if fixed is None else np.asarray(fixed, bool)
        s0 = np.array([complex(r.root[0]) for r in roots])
        sep = np.array([1.0 if r.separation is None else float(r.separation[0]) for r in roots])
        free = np.nonzero(~fixed)[0]                     # every free mode at both gains, one Newton
        z, conv = solve.newton(two.take(np.tile([0, 1], free.size)), np.repeat(s0[free], 2), "coupled",
                               bool(two.has_passive))
        z, conv = z.reshape(-1, 2), conv.reshape(-1, 2)
        reach = 0.25 * np.minimum(sep[free], 1.0) * np.abs(s0[free])
        good = conv.all(axis=1) & (np.abs(z - s0[free, None]) < reach[:, None]).all(axis=1)
        out = [0.0] * len(roots)
        for j, i in enumerate(free):
            out[i] = float(-(z[j, 1].real - z[j, 0].real) / dl) if good[j] else None
        if None not in out:
            return out
    cols, _ = evaluate_batch(two, net_only=bool(two.has_passive))
    names = [c[:-len(".net_root_re")] for c in cols if c.endswith(".net_root_re")]
    full = [float(-(cols[f"{n}.net_root_re"][1] - cols[f"{n}.net_root_re"][0]) / dl) for n in names]
    return full if out is None else [y if x is None else x for x, y in zip(out, full)]


def analyze(vehicle: DualSpinVehicle, controller, name: str = "", *, motor=None,
            nutation_rate: float = DEFAULT_NUTATION_RATE) -> Analysis:
    """Closed forms, exact roots and verdicts for nutation and every flexible mode, and the loop margins.

    Parameters
    ----------
    vehicle : DualSpinVehicle
        Mass properties, rotor spin, flexible modes and passive damping (SI).
    controller : Controller or control.LTI
        The despin controller G(s), T_z = -G(s) theta_z (Eq. 10). A python-control system is
        converted by :meth:`Controller.from_system`: a discrete one (``dt`` > 0) is a digital
        controller at that sample time, as a continuous G(s) with ``controller.sample_time``.
    name : str
        A label carried into the result.
    motor : Motor, optional
        The despin motor (:class:`dualspin.hardware.Motor`, ``[motor]``): ``motor`` of the result
        says whether the loop saturates it (:class:`MotorCheck`).
    nutation_rate : float
        The stated initial transverse rate amplitude of that check (rad/s).

    Returns
    -------
    Analysis
        ``nutation`` (None for a single-axis body) and ``flex_modes`` results, each with the
        published Eq. (15)/(25), the corrected closed form, the exact root (loop-only and net) and
        a verdict; ``loop`` with the closed-loop stability and the rigid-loop margins; ``sampled``
        for a digital controller. ``to_dict()`` is the ``analyze --json`` object.

    Raises
    ------
    ControllerError
        A python-control system that is not SISO or not proper, or a discrete one without an exact
        continuous equivalent (:func:`dualspin.compensators.inverse_tustin`).
    ConfigError
        With a digital controller, a sample time that puts nutation above the Nyquist frequency.

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> a = dualspin.analyze(d.vehicle, d.controller)
    >>> round(a.nutation.tau_exact, 1), round(a.nutation.tau_published, 1), a.nutation.verdict["loop_effect"]
    (131.0, 130.8, 'damps')

    A python-control controller, and the same one sampled at 0.1 s (Tustin):

    >>> import control
    >>> G = d.controller.tf
    >>> round(dualspin.analyze(d.vehicle, G).nutation.tau_exact, 1)
    131.0
    >>> s = dualspin.analyze(d.vehicle, control.sample_system(G, 0.1, method="tustin")).sampled
    >>> s["sample_time_s"], round(s["modes"][0]["tau_exact_s"], 1)
    (0.1, 120.4)
    """
    c = as_controller(controller)
    v = vehicle
    b = one_point(v, c)
    eig_loop = solve.closed_loop_eigenvalues(b, passive=False)
    eig = solve.closed_loop_eigenvalues(b, passive=True) if b.has_passive else eig_loop
    fl: dict = {}
    cols, (loop, net) = evaluate_batch(b, exact=True, eq24=True, eigenvalues=(eig_loop, eig), floquet=fl)
    names = [r.name for r in loop]
    slopes = gain_slopes(b, roots=net if net is not None else loop,
                         fixed=[float(cols[f"{nm}.{'r' if nm == 'nutation' else 'rho'}"][0]) == 0 for nm in names])
    passive = " and ".join(x for x, on in (("passive damping", v.passive is not None),
                                           ("dampers" if len(v.dampers) > 1 else "damper", bool(v.dampers)))
                           if on) or "passive damping"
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
            _nutation_dampers(d, v, fl)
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
    # with a rotor damper every root of the periodic closed loop is a Floquet exponent (principal branch)
    lp = LoopResult(fl["net"].exponents[0] if "net" in fl else eig[0], rigid_loop_margins(v.Izz_payload, c))
    sampled = None
    if c.sampling is not None:
        from .sampled import analyze_sampled
        sampled = analyze_sampled(v, c, [(r.tau_exact, r.tau_net_exact) for r in results])
    mc = None
    if motor is not None:
        mc = motor_check(v, c, motor, nutation_rate, nut.net.root.imag if nut is not None else None)
    return Analysis(v, c, nut, flex, lp, name, sampled, cols, mc)


def closed_loop_eigenvalues(vehicle: DualSpinVehicle, controller, passive: bool = True) -> np.ndarray:
    """All closed-loop roots of the state-space loop (Eqs. 1-4 + modes + controller) of one design.

    A delay enters by its Pade approximant, the roots then refined on the exact characteristic
    equation (:func:`dualspin.core.solve.closed_loop_eigenvalues`). A digital controller's continuous
    equivalent is used (its z-domain roots are ``analyze(...).sampled``).

    Parameters
    ----------
    vehicle : DualSpinVehicle
    controller : Controller or control.LTI
    passive : bool
        Include passive damping (and the payload dampers); without it, the loop-only roots.

    Returns
    -------
    numpy.ndarray
        Complex roots [1/s], every one of the coupled closed loop (time-invariant: rotor dampers
        make it periodic, and ``analyze(...).loop.eigenvalues`` then holds its Floquet exponents).

    Raises
    ------
    ControllerError
        An unusable python-control system (:meth:`Controller.from_system`).

    Examples
    --------
    >>> import numpy as np, dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> e = dualspin.closed_loop_eigenvalues(d.vehicle, d.controller)
    >>> e.size, bool(np.all(e.real < 0))
    (9, True)
    >>> complex(np.round(e[np.argmin(abs(e - 1.47j))], 4))     # the nutation root
    (-0.0076+1.473j)
    """
    return solve.closed_loop_eigenvalues(one_point(vehicle, as_controller(controller)), passive)[0]


def mode_roots(vehicle: DualSpinVehicle, controller, model: str = "coupled", passive: bool = True,
               force_continuation: bool = False) -> list[ModeRoot]:
    """Exact closed-loop root of every mode (nutation first, then each flexible mode) of one design.

    The N = 1 case of :func:`dualspin.core.solve.exact_roots`: Newton from the corrected closed form,
    continuation in the coupling where Newton is doubtful, confirmed on the closed-loop eigenvalues.

    Parameters
    ----------
    vehicle : DualSpinVehicle
    controller : Controller or control.LTI
    model : {"coupled", "eq24"}
        The coupled state-space plant (Eqs. 1-4 with hybrid-coordinate modes) or the paper's
        Eq. (24) product of dipoles.
    passive : bool
        Include passive damping (when the vehicle has any): the net roots.
    force_continuation : bool
        Identify every root by continuation in the coupling (no Newton).

    Returns
    -------
    list of ModeRoot
        Each mode's root (upper half plane), how it was identified, and its separation.

    Raises
    ------
    ControllerError
        An unusable python-control system (:meth:`Controller.from_system`).

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_pointing")
    >>> (r,) = dualspin.mode_roots(d.vehicle, d.controller)
    >>> r.name, complex(round(r.root.real, 3), round(r.root.imag, 2)), round(r.damping_ratio, 5)
    ('flex_modes.0', (-0.461+104.98j), 0.00439)
    """
    b, _ = solve.repeated_modes(one_point(vehicle, as_controller(controller)))
    passive = passive and b.has_passive
    eig = solve.closed_loop_eigenvalues(b, passive) if model == "coupled" else None
    rs = exact_roots(b, passive=passive, model=model, eigenvalues=eig, force_fallback=force_continuation)
    return [_mode_root(r) for r in rs]
