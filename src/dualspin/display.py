"""The one registry of display names and display units.

Every input key (``vehicle.Ixz_payload``, ``controller.stages.0.tau``,
``flex_modes.1.frequency``, ...) and every result column (``nutation.tau_exact_s``,
``flex_modes.0.damping_ratio_net_exact``, ...) has a human label, a symbol and a
quantity kind here (:func:`entry`); a :class:`Display` turns an SI value of it into
the unit it is shown in. Tables, figures, the report, sweep legends and
boundaries, CSV column metadata and ``tune``/``notch`` read these; no other module
names a unit for display.

Display units follow ``--units``:

* ``input`` (the default): each input key in the unit the configuration (or the
  command line, e.g. ``--vary vehicle.spin_rate=20rpm:120rpm:11``) gave it, SI for
  a bare number; quantities the input did not give (results) in the unit system
  of the input (imperial when the configuration's inertias are in slug ft²).
* ``si``: kg m², N m/rad, rad/s, Hz, s, kg, m, N/m, N s/m.
* ``imperial``: slug ft², ft lbf/deg, rpm for spin rates, Hz, s, slug, ft,
  lbf/ft, lbf s/ft.

Result columns are in s, rad/s, Hz, 1/s, deg and percent (damping ratios) in
every system. Angles, times and frequencies are the same in all three.
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple

from .units import KINDS, KNOWN_UNITS, convertible, from_si, registry

SYSTEMS = ("input", "si", "imperial")

# kind -> display unit per system (pint expressions); "input" falls back to one of these
UNITS: dict[str, dict[str, str]] = {
    "inertia": {"si": "kg*m**2", "imperial": "slug*ft**2"},
    "angular_rate": {"si": "rad/s", "imperial": "rad/s"},
    "spin_rate": {"si": "rad/s", "imperial": "rpm"},
    "frequency": {"si": "Hz", "imperial": "Hz"},
    "time": {"si": "s", "imperial": "s"},
    "delay": {"si": "s", "imperial": "s"},
    "gain": {"si": "N*m/rad", "imperial": "ft*lbf/deg"},
    "angle": {"si": "deg", "imperial": "deg"},
    "mass": {"si": "kg", "imperial": "slug"},
    "length": {"si": "m", "imperial": "ft"},
    "stiffness": {"si": "N/m", "imperial": "lbf/ft"},
    "damping": {"si": "N*s/m", "imperial": "lbf*s/ft"},
    "dimensionless": {"si": "", "imperial": ""},
}
# result kinds (not inputs): a fixed unit in every system, and the factor from the stored value
RESULT_UNITS: dict[str, tuple[str, float]] = {
    "s": ("s", 1.0), "rad/s": ("rad/s", 1.0), "Hz": ("Hz", 1.0), "1/s": ("1/s", 1.0),
    "deg": ("deg", 1.0), "%": ("%", 100.0), "": ("", 1.0), "yes/no": ("", 1.0),
    "N m": ("N*m", 1.0),
}
_PRETTY = {"kg*m**2": "kg m²", "slug*ft**2": "slug ft²", "N*m/rad": "N m/rad", "ft*lbf/deg": "ft lbf/deg",
           "ft*lbf/rad": "ft lbf/rad", "N*s/m": "N s/m", "lbf*s/ft": "lbf s/ft"}


class Entry(NamedTuple):
    """A display name: the label (lower case, no unit), its symbol, and the kind of its value: a
    key of :data:`UNITS` for inputs, of :data:`RESULT_UNITS` for results."""

    label: str
    symbol: str
    kind: str
    result: bool = False


VEHICLE = {
    "Ixx": ("transverse inertia", "Ixx", "inertia"), "Iyy": ("transverse inertia", "Iyy", "inertia"),
    "Izz_payload": ("payload spin-axis inertia", "Izz^P", "inertia"),
    "Izz_rotor": ("rotor spin-axis inertia", "Izz^R", "inertia"),
    "Ixz_payload": ("payload product of inertia", "Ixz^P", "inertia"),
    "spin_rate": ("rotor spin rate", "Ω", "spin_rate"),
}
FLEX = {"frequency": ("frequency", "f", "frequency"), "effective_inertia": ("effective inertia", "δ²", "inertia"),
        "zeta": ("structural damping ratio", "ζ_s", "dimensionless")}
STAGE = {"tau": ("time constant", "τ"), "tau1": ("lead time constant", "τ₁"), "tau2": ("lag time constant", "τ₂"),
         "omega": ("corner frequency", "ω"), "zeta": ("damping ratio", "ζ"), "omega_num": ("zero frequency", "ω_n"),
         "zeta_num": ("zero damping ratio", "ζ_n"), "omega_den": ("pole frequency", "ω_d"),
         "zeta_den": ("pole damping ratio", "ζ_d"), "time": ("delay", "T"), "num": ("numerator", "num"),
         "den": ("denominator", "den")}
STAGE_KIND = {"tau": "time", "tau1": "time", "tau2": "time", "omega": "angular_rate", "omega_num": "angular_rate",
              "omega_den": "angular_rate", "time": "delay"}
OTHER = {
    "controller.gain": ("loop gain", "K", "gain"),
    "controller.sample_time": ("sample time", "T", "time"),
    "controller.compute_delay": ("computation delay", "T_c", "time"),
    "controller.prewarp": ("prewarp frequency", "ω_p", "angular_rate"),
    "passive.time_constant": ("passive time constant", "τ_passive", "time"),
    "passive.payload_time_constant": ("payload passive time constant", "τ_P", "time"),
    "passive.rotor_time_constant": ("rotor passive time constant", "τ_R", "time"),
    "damper.mass": ("damper mass", "m_d", "mass"), "damper.position": ("damper position", "b", "length"),
    "damper.stiffness": ("damper stiffness", "k_d", "stiffness"),
    "damper.damping": ("damper damping coefficient", "c_d", "damping"),
    # [motor] and [sensor] (dualspin.hardware): dispersed by the time-domain Monte Carlo
    "motor.torque_limit": ("motor torque limit", "T_max", "torque"),
    "motor.rate_limit": ("motor torque slew-rate limit", "dT/dt_max", "torque_rate"),
    "motor.friction_viscous": ("bearing viscous friction", "c_b", "rotational_damping"),
    "motor.friction_coulomb": ("bearing Coulomb friction", "T_C", "torque"),
    "motor.coulomb_rate": ("Coulomb friction smoothing rate", "ω_ε", "angular_rate"),
    "motor.time_constant": ("motor time constant", "τ_m", "time"),
    "sensor.sample_time": ("sensor sample time", "T_s", "time"),
    "sensor.noise": ("sensor noise (1σ)", "σ_ψ", "angle"),
    "sensor.quantization": ("sensor quantisation step", "q_ψ", "angle"),
    "sensor.bias": ("sensor bias", "b_ψ", "angle"),
}
# the time-domain Monte Carlo's initial conditions (inputs) and per-sample metrics (results; dualspin.tdmc)
INITIAL = {"initial.nutation_rate": ("initial transverse rate", "ω_x0", "angular_rate"),
           "initial.mode_amplitude": ("initial modal coordinate", "q_0", "dimensionless")}
TD_METRICS = {
    "tau_fit_s": ("fitted nutation time constant τ_fit", "τ_fit", "s"),
    "tau_fit_error_s": ("standard error of the fitted τ", "σ_τ", "s"),
    "tau_fit_relative_difference": ("fitted τ / exact net τ - 1", "", ""),
    "peak_cone_angle_deg": ("peak nutation cone half-angle", "θ_max", "deg"),
    "peak_motor_torque_n_m": ("peak despin motor torque", "|T_m|max", "N m"),
    "rms_motor_torque_n_m": ("RMS despin motor torque", "T_m,rms", "N m"),
    "saturation_time_s": ("time in torque saturation", "t_sat", "s"),
    "settling_time_s": ("cone-angle settling time", "t_s", "s"),
    "integrator_steps": ("integrator steps", "", ""),
    "completed": ("run reached the end", "", "yes/no"),
}
_CONE_AT = re.compile(r"^cone_angle_deg_at_(.+)s$")
# result fields (after "nutation." / "flex_modes.i."): label, symbol, unit kind
FIELDS = {
    "tau_published_s": ("time constant τ, as published (Eq. 15/25)", "τ", "s"),
    "tau_closed_form_s": ("time constant τ, corrected first order", "τ", "s"),
    "tau_exact_s": ("time constant τ, exact", "τ", "s"),
    "tau_net_exact_s": ("net time constant τ_net, exact", "τ_net", "s"),
    "tau_net_closed_form_s": ("net time constant τ_net, closed form", "τ_net", "s"),
    "tau_net_s": ("net time constant τ_net (Eq. 21)", "τ_net", "s"),
    "tau_dcs_published_s": ("loop time constant τ_dcs, as published", "τ_dcs", "s"),
    "tau_dcs_closed_form_s": ("loop time constant τ_dcs, corrected", "τ_dcs", "s"),
    "tau_passive_s": ("passive time constant τ_passive", "τ_passive", "s"),
    "tau_structural_s": ("structural time constant τ_s", "τ_s", "s"),
    "tau_high_gain_s": ("time constant τ, high-gain limit", "τ", "s"),
    "tau_low_gain_s": ("time constant τ, low-gain limit", "τ", "s"),
    "energy_sink_tau_s": ("damper energy-sink time constant τ_es", "τ_es", "s"),
    "energy_sink_coupling": ("damper energy-sink coupling", "", ""),
    "energy_sink_payload_rate_per_s": ("payload dampers' energy-sink rate", "σ_es,P", "1/s"),
    "energy_sink_rotor_rate_per_s": ("rotor dampers' energy-sink rate", "σ_es,R", "1/s"),
    "energy_sink_exact_rate_per_s": ("dampers' exact loop-open rate", "σ_d", "1/s"),
    "energy_sink_first_order_error": ("energy-sink first-order error", "", ""),
    "floquet_period_s": ("Floquet period 2π/Ω (rotor damper)", "T", "s"),
    "floquet_error_per_s": ("Floquet exponent error estimate", "", "1/s"),
    "damping_ratio_published": ("damping ratio ζ, as published", "ζ", "%"),
    "damping_ratio_closed_form": ("damping ratio ζ, corrected first order", "ζ", "%"),
    "damping_ratio_exact": ("damping ratio ζ, exact", "ζ", "%"),
    "damping_ratio_net_exact": ("net damping ratio ζ_net, exact", "ζ_net", "%"),
    "damping_ratio_net_closed_form": ("net damping ratio ζ_net, closed form", "ζ_net", "%"),
    "zeta_structural": ("structural damping ratio ζ_s", "ζ_s", "%"),
    "frequency_rad_s": ("frequency ω", "ω", "rad/s"), "root_frequency_rad_s": ("root frequency |s|", "|s|", "rad/s"),
    "frequency_hz": ("frequency f", "f", "Hz"),
    "gain": ("loop gain at the mode A", "A", ""), "gain_bar": ("normalised loop gain Ā", "Ā", ""),
    "phase_deg": ("loop phase at the mode φ", "φ", "deg"), "M": ("interaction function M(Ā, φ)", "M", ""),
    "r": ("nutation coupling Ixz²/(Izz^P Ixx)", "r", ""), "rho": ("modal coupling δ²/Izz^P", "ρ", ""),
    "loop_rate_per_s": ("loop's decay rate σ_loop", "σ_loop", "1/s"),
    "root_re": ("root Re s", "Re s", "1/s"), "root_im": ("root Im s", "Im s", "rad/s"),
    "net_root_re": ("net root Re s", "Re s", "1/s"), "net_root_im": ("net root Im s", "Im s", "rad/s"),
    "open_root_re": ("loop-open root Re s", "Re s", "1/s"),
    "open_root_im": ("loop-open root Im s", "Im s", "rad/s"),
    "stable": ("stable (net, exact)", "", "yes/no"), "phase_stabilizes": ("phase rule says damps", "", "yes/no"),
    "gyrostat_condition_met": ("Gyrostat condition (Eq. 23) met", "", "yes/no"),
    "root_method": ("root identification", "", ""), "repeated_group": ("repeated-mode group", "", ""),
}
_MODE = re.compile(r"^flex_modes\.(\d+)\.(.+)$")
_DAMPERS = re.compile(r"^dampers\.(\d+)\.(mass|position|stiffness|damping)$")      # [[dampers]] (dualspin.params)


def entry(key: str) -> Entry:
    """The registry entry of an input key or a result column; ``KeyError`` for an unknown name."""
    parts = key.split(".")
    if parts[0] == "vehicle" and len(parts) == 2 and parts[1] in VEHICLE:
        return Entry(*VEHICLE[parts[1]])
    if key in OTHER:
        return Entry(*OTHER[key])
    dm = _DAMPERS.match(key)
    if dm:
        label, sym, kind = OTHER[f"damper.{dm.group(2)}"]
        return Entry(label.replace("damper", f"damper {dm.group(1)}", 1), sym, kind)
    if key in INITIAL:
        return Entry(*INITIAL[key])
    if key in TD_METRICS:
        return Entry(*TD_METRICS[key], True)
    cone = _CONE_AT.match(key)
    if cone:
        return Entry(f"nutation cone half-angle at {cone.group(1)} s", "θ", "deg", True)
    if parts[0] == "controller" and len(parts) == 4 and parts[1] == "stages" and parts[3] in STAGE:
        label, sym = STAGE[parts[3]]
        return Entry(f"stage {parts[2]} {label}", sym, STAGE_KIND.get(parts[3], "dimensionless"))
    m = _MODE.match(key)
    if m and m.group(2) in FLEX:
        label, sym, kind = FLEX[m.group(2)]
        return Entry(f"mode {m.group(1)} {label}", sym, kind)
    who = "nutation" if parts[0] == "nutation" and len(parts) == 2 else f"mode {m.group(1)}" if m else None
    field = parts[1] if who == "nutation" else m.group(2) if m else None
    if who and field in FIELDS:
        label, sym, unit = FIELDS[field]
        return Entry(f"{who} {label}", sym, unit, True)
    raise KeyError(key)


def pretty(unit: str) -> str:
    """A unit expression as printed: ``slug*ft**2`` -> ``slug ft²``."""
    if unit in _PRETTY:
        return _PRETTY[unit]
    return unit.replace("**2", "²").replace("*", " ")


_NUMBER = re.compile(r"^\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*\*?\s*")


def unit_as_written(value) -> str | None:
    """The unit a configuration value was written in, as written (``"50 rpm"`` -> ``rpm``,
    ``"100 slug*ft**2"`` -> ``slug*ft**2``); None for a plain number."""
    if not isinstance(value, str):
        return None
    m = _NUMBER.match(value)
    text = value[m.end():].strip() if m else ""
    if text in KNOWN_UNITS:              # without pint (dualspin.units, "Start-up")
        return text
    import pint

    try:
        if text:
            registry().Quantity(1.0, text)
            return text
        q = registry().Quantity(value)
    except Exception:  # noqa: BLE001 - a value that loaded is parsable; be safe for display
        return None
    if not isinstance(q, pint.Quantity) or q.unitless:
        return None
    return f"{q.units:~}"


def _system_of(raw: dict) -> str:
    """``imperial`` when the configuration's inertias are written in slug ft² (or ft lbf gains), else ``si``."""
    v = raw.get("vehicle", {}) if isinstance(raw, dict) else {}
    texts = [str(x) for x in v.values() if isinstance(x, str)]
    c = raw.get("controller", {}) if isinstance(raw, dict) else {}
    if isinstance(c, dict) and isinstance(c.get("gain"), str):
        texts.append(c["gain"])
    return "imperial" if any(re.search(r"slug|ft|lbf|lb\b", t) for t in texts) else "si"


class Display:
    """Display units for one design: ``system`` one of :data:`SYSTEMS`; ``raw`` the configuration
    table (the input units); ``given`` further ``{key: unit}`` the command line gave (``--vary``)."""

    def __init__(self, raw: dict | None = None, system: str = "input", given: dict | None = None):
        if system not in SYSTEMS:
            raise ValueError(f"units must be one of {', '.join(SYSTEMS)}, got {system!r}")
        self.raw = raw or {}
        self.system = system
        self.given = dict(given or {})
        self.base = _system_of(self.raw) if system == "input" else system

    def unit(self, key: str) -> str:
        """The display unit (a pint expression, ``""`` for a plain number) of ``key``."""
        e = entry(key)
        if e.result:
            return RESULT_UNITS[e.kind][0]
        if self.system == "input":
            u = self.given.get(key) or unit_as_written(_get(self.raw, key))
            if u is not None and _compatible(u, e.kind):
                return u
        return UNITS[e.kind][self.base]

    def value(self, key: str, si: float) -> float:
        """``si`` (the core's value: SI, Hz for frequency keys) in the display unit of ``key``."""
        e = entry(key)
        if e.result:
            return si * RESULT_UNITS[e.kind][1]
        u = self.unit(key)
        if not u:
            return si
        base = "Hz" if e.kind == "frequency" else KINDS["angular_rate" if e.kind == "spin_rate" else e.kind].si
        return from_si(si, base, u)

    def factor(self, key: str) -> float:
        """Display value per SI unit (every display unit here is linear in SI)."""
        return self.value(key, 1.0)

    def text(self, key: str, si, fmt: str = "{:.4g}") -> str:
        """``si`` shown with its unit: ``"29.5 slug ft²"``."""
        if si is None or (isinstance(si, float) and math.isnan(si)):
            return "-"
        u = pretty(self.unit(key))
        s = fmt.format(self.value(key, si))
        return f"{s} {u}" if u else s

    def label(self, key: str, symbol: bool = True, unit: bool = True) -> str:
        """``"payload product of inertia Ixz^P [slug ft²]"``: label, symbol and unit for an axis."""
        e = entry(key)
        u = pretty(self.unit(key)) if unit else ""
        name = e.label + (f" {e.symbol}" if symbol and e.symbol and not e.result else "")
        return f"{name} [{u}]" if u else name


def _get(raw, key):
    from .config import get_path
    try:
        return get_path(raw, key)
    except Exception:  # noqa: BLE001 - a key the file does not give: no input unit
        return None


def _compatible(unit: str, kind: str) -> bool:
    base = "Hz" if kind == "frequency" else KINDS["angular_rate" if kind == "spin_rate" else kind].si
    return convertible(unit, base)


def label(key: str, display: Display | None = None) -> str:
    """The axis label of ``key`` (a result column or an input key) in ``display`` (default SI)."""
    return (display or Display(system="si")).label(key)


def stored_unit(key: str) -> str:
    """The unit of ``key``'s values as dualspin stores them (JSON, CSV, Parquet): SI, Hz for
    ``frequency`` keys, degrees for phases, ``""`` for plain numbers (damping ratios as fractions,
    couplings, gains, yes/no, counts); ``KeyError`` for an unknown name."""
    e = entry(key)
    if e.result:
        return "" if e.kind in ("%", "yes/no") else e.kind
    return "rad" if e.kind == "angle" else UNITS[e.kind]["si"]


def column_metadata(key: str, display: Display | None = None) -> dict[str, str]:
    """A stored column's metadata (Parquet field metadata): ``label``, ``symbol``, ``unit`` (of the
    stored value, :func:`stored_unit`), ``display_unit`` and ``display_factor`` (the unit dualspin
    shows it in under ``display``, default SI, and the display value per stored unit); ``{}`` for a
    name the registry does not know."""
    try:
        e = entry(key)
    except KeyError:
        return {}
    d = display or Display(system="si")
    return {"label": e.label, "symbol": e.symbol, "unit": stored_unit(key), "display_unit": d.unit(key),
            "display_factor": repr(float(d.factor(key)))}


def keys_help() -> str:
    """The variable keys and their names, for ``--help`` (``sweep``, ``montecarlo``, ``tune``, ``notch``)."""
    rows = [(f"vehicle.{k}", v[0] + " " + v[1]) for k, v in VEHICLE.items()]
    rows += [(k, v[0] + " " + v[1]) for k, v in OTHER.items()]
    rows += [(f"flex_modes.I.{k}", f"mode I {v[0]} {v[1]}") for k, v in FLEX.items()]
    rows += [(f"controller.stages.I.{k}", f"stage I {v[0]} {v[1]}") for k, v in STAGE.items() if k not in ("num", "den")]
    w = max(len(k) for k, _ in rows)
    return "keys (with units, e.g. 20rpm, '30 slug*ft**2', 1.2Hz):\n" + "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)
