"""Despin controllers: series stages composed into a python-control TransferFunction.

The loop convention is the paper's Eq. (10) with negative feedback,
``T_z = -G(s) theta_z``. ``G(s) = gain * prod(stage_i(s)) * exp(-s T_delay)``;
every stage is dimensionless, ``gain`` is in N m/rad. Stage types (``docs/reference.md``):

========  ======================================================  =========================
type      G_stage(s)                                              keys
========  ======================================================  =========================
lead      1 + tau s                                               tau
leadlag   (1 + tau1 s) / (1 + tau2 s)                             tau1, tau2
integral  1 + omega / s                                           omega
lowpass1  omega / (s + omega)                                     omega
lowpass2  omega^2 / (s^2 + 2 zeta omega s + omega^2)              omega, zeta
biquad    (w_d^2/w_n^2)(s^2 + 2 z_n w_n s + w_n^2)                omega_num, zeta_num,
          / (s^2 + 2 z_d w_d s + w_d^2)   (unity DC gain)         omega_den, zeta_den
notch     (s^2 + 2 z_n w s + w^2) / (s^2 + 2 z_d w s + w^2)       omega, zeta_num,
          (gain 1 at 0 and infinity; z_n < z_d: a notch)          zeta_den
delay     exp(-s T)                                               time
tf        num(s) / den(s), SI coefficients, highest power first   num, den
========  ======================================================  =========================

Any user-made SISO continuous-time python-control system is accepted too
(:meth:`Controller.from_system`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import control
import numpy as np

from .core.controller import PADE_ORDER, stage_coefficients
from .errors import ControllerError
from .vehicle import Check, raise_first, value_at

# type -> {key: kind}, the parameter kinds used by config parsing
STAGE_KEYS: dict[str, dict[str, str]] = {
    "lead": {"tau": "time"},
    "leadlag": {"tau1": "time", "tau2": "time"},
    "integral": {"omega": "angular_rate"},
    "lowpass1": {"omega": "angular_rate"},
    "lowpass2": {"omega": "angular_rate", "zeta": "dimensionless"},
    "biquad": {"omega_num": "angular_rate", "zeta_num": "dimensionless",
               "omega_den": "angular_rate", "zeta_den": "dimensionless"},
    "notch": {"omega": "angular_rate", "zeta_num": "dimensionless", "zeta_den": "dimensionless"},
    "delay": {"time": "delay"},
    "tf": {"num": "coefficients", "den": "coefficients"},
}


POLE_DAMPING = {"lowpass2": ("zeta",), "biquad": ("zeta_den",), "notch": ("zeta_den",)}   # damping ratios of a stage's poles


def stage_checks(stype: str, params: dict, key: str) -> list[Check]:
    """Validity of a stage's scalar parameters, for one design or N (arrays): time constants and
    frequencies positive, damping ratios and a delay >= 0. The one definition used by :class:`Stage`
    and by the batches of :mod:`dualspin.params`."""
    out = []
    for k, kind in STAGE_KEYS[stype].items():
        if kind == "coefficients" or k not in params:
            continue
        x = np.asarray(params[k], float)
        if k in POLE_DAMPING.get(stype, ()):
            out.append(Check(f"{key}.{k}", (x > 0) & np.isfinite(x), lambda i, x=x: (
                f"damping ratio of the stage's poles must be > 0 (0 puts them on the imaginary axis, where "
                f"the loop has no margins), got {value_at(x, i)!r}")))
        elif kind == "dimensionless" or stype == "delay":
            out.append(Check(f"{key}.{k}", (x >= 0) & np.isfinite(x), lambda i, x=x, k=k: (
                f"{'damping ratio' if k.startswith('zeta') else 'delay'} must be >= 0, got {value_at(x, i)!r}")))
        else:
            out.append(Check(f"{key}.{k}", (x > 0) & np.isfinite(x), lambda i, x=x: f"must be positive, got {value_at(x, i)!r}"))
    if stype == "notch" and "zeta_num" in params and "zeta_den" in params:
        zn, zd = np.asarray(params["zeta_num"], float), np.asarray(params["zeta_den"], float)
        out.append(Check(f"{key}.zeta_num", ~(zn > zd), lambda i: (
            f"a notch's zeros are less damped than its poles: zeta_num {value_at(zn, i)!r} exceeds zeta_den "
            f"{value_at(zd, i)!r} (a resonant peak: use a biquad)")))
    return out


def gain_check(gain) -> Check:
    """The loop gain must be non-zero and finite."""
    g = np.asarray(gain, float)
    return Check("controller.gain", (g != 0) & np.isfinite(g),
                 lambda i: f"gain must be non-zero and finite, got {value_at(g, i)!r}")


def stage_polynomials(stype: str, params: dict, key: str = "stage") -> tuple[np.ndarray, np.ndarray]:
    """Validated numerator and denominator (highest power first) of one rational stage."""
    if stype not in STAGE_KEYS or stype == "delay":
        raise ControllerError(
            f"unknown stage type {stype!r}; expected one of {', '.join(STAGE_KEYS)}", f"{key}.type")
    if stype == "tf":
        num = np.atleast_1d(np.asarray(params["num"], float))
        den = np.atleast_1d(np.asarray(params["den"], float))
        if num.ndim != 1 or den.ndim != 1 or not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
            raise ControllerError("num and den must be lists of finite numbers", key)
        num, den = np.trim_zeros(num, "f"), np.trim_zeros(den, "f")
        if den.size == 0:
            raise ControllerError("denominator is zero", f"{key}.den")
        if num.size == 0:
            raise ControllerError("numerator is zero (the loop would be open)", f"{key}.num")
        poles = np.roots(den)
        axis = poles[(np.abs(poles.real) <= 1e-9 * np.abs(poles)) & (np.abs(poles) > 0)]
        if axis.size:
            raise ControllerError(f"poles on the imaginary axis at +-{abs(axis[0].imag):.4g} rad/s (undamped: the "
                                  "loop has no margins there); give them some damping", f"{key}.den")
        return num, den
    raise_first(stage_checks(stype, params, key), ControllerError)
    checked = {k: float(params[k]) for k in STAGE_KEYS[stype]}
    n, d = stage_coefficients(stype, checked)
    return np.array(n, float), np.array(d, float)


@dataclass(frozen=True)
class Stage:
    """One series stage: ``type`` and its SI parameters (see module table)."""

    type: str
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.type not in STAGE_KEYS:
            raise ControllerError(
                f"unknown stage type {self.type!r}; expected one of {', '.join(STAGE_KEYS)}", "type")

    def validate(self, key: str) -> None:
        """Raise ControllerError naming ``key`` if the parameters are not valid."""
        missing = [k for k in STAGE_KEYS[self.type] if k not in self.params]
        if missing:
            raise ControllerError(f"stage {self.type!r} needs {', '.join(missing)}", f"{key}.{missing[0]}")
        if self.type == "delay":
            raise_first(stage_checks("delay", self.params, key), ControllerError)
        else:
            stage_polynomials(self.type, self.params, key)


@dataclass(frozen=True, eq=False)
class Controller:
    """The despin controller G(s) = gain * prod(stages) * exp(-s delay), T_z = -G theta_z.

    ``num``/``den`` (highest power first) hold the rational part including the
    gain; ``delay`` the total transport delay in s. ``G(s)`` must be proper.
    """

    num: np.ndarray
    den: np.ndarray
    delay: float = 0.0
    gain: float | None = None
    stages: tuple[Stage, ...] = ()
    sampling: "Sampling | None" = None      # a sampled-data (digital) controller, see dualspin.sampled

    def __post_init__(self):
        num = np.trim_zeros(np.atleast_1d(np.asarray(self.num, float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(self.den, float)), "f")
        if den.size == 0 or num.size == 0:
            raise ControllerError("G(s) is zero or has a zero denominator", "controller")
        if num.size > den.size:
            raise ControllerError(
                f"G(s) is not proper (numerator degree {num.size - 1} > denominator degree "
                f"{den.size - 1}); add a low-pass stage", "controller.stages")
        if not (self.delay >= 0 and math.isfinite(self.delay)):
            raise ControllerError(f"delay must be >= 0, got {self.delay!r}", "controller")
        object.__setattr__(self, "num", num / den[0])
        object.__setattr__(self, "den", den / den[0])

    @classmethod
    def from_stages(cls, gain: float, stages=(), sampling: "Sampling | None" = None) -> "Controller":
        """Compose ``gain`` (N m/rad) and stages in series (config ``[controller]``)."""
        raise_first([gain_check(gain)], ControllerError)
        stages = tuple(s if isinstance(s, Stage) else Stage(s["type"], dict(s)) for s in stages)
        num, den, delay = np.array([float(gain)]), np.array([1.0]), 0.0
        for i, st in enumerate(stages):
            st.validate(f"controller.stages.{i}")
            if st.type == "delay":
                delay += float(st.params["time"])
            else:
                n, d = stage_polynomials(st.type, st.params, f"controller.stages.{i}")
                num, den = np.polymul(num, n), np.polymul(den, d)
        return cls(num, den, delay, float(gain), stages, sampling)

    @classmethod
    def from_system(cls, sys, delay: float = 0.0) -> "Controller":
        """Accept any SISO continuous-time python-control system as G(s)."""
        if not isinstance(sys, control.LTI):
            raise ControllerError(f"expected a python-control system, got {type(sys).__name__}", "controller")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ControllerError("the controller must be SISO", "controller")
        if not sys.isctime():
            raise ControllerError("the controller must be continuous-time", "controller")
        tf = control.tf(sys)
        return cls(np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float), float(delay))

    @cached_property
    def tf(self) -> control.TransferFunction:
        """The rational part of G(s) as a python-control TransferFunction (no delay)."""
        return control.tf(self.num, self.den)

    def pade_tf(self, order: int = PADE_ORDER) -> control.TransferFunction:
        """G(s) with the delay replaced by its Pade approximant of ``order``."""
        if self.delay == 0:
            return self.tf
        n, d = control.pade(self.delay, order)
        return self.tf * control.tf(n, d)

    def __call__(self, s):
        """G(s) evaluated exactly (delay included) at complex ``s``; broadcasts."""
        s = np.asarray(s, complex)
        g = np.polyval(self.num, s) / np.polyval(self.den, s)
        if self.delay:
            g = g * np.exp(-s * self.delay)
        return g

    @property
    def dc_type(self) -> int:
        """Number of integrators (poles at s = 0) of G."""
        d = self.den
        k = 0
        while k < d.size and d[d.size - 1 - k] == 0:
            k += 1
        return k


@dataclass(frozen=True)
class Sampling:
    """A digital controller: the compensator discretised (Tustin, optionally prewarped at
    ``prewarp`` rad/s) at ``sample_time`` s, driving a zero-order hold after ``compute_delay`` s."""

    sample_time: float
    compute_delay: float = 0.0
    prewarp: float | None = None

    def __post_init__(self):
        T = self.sample_time
        if not (T > 0 and math.isfinite(T)):
            raise ControllerError(f"must be positive, got {T!r} s", "controller.sample_time")
        if not (0 <= self.compute_delay <= T):
            raise ControllerError(f"must be in [0, sample_time = {T:g} s], got {self.compute_delay!r} s",
                                  "controller.compute_delay")
        if self.prewarp is not None and not (0 < self.prewarp < math.pi / T):
            raise ControllerError(f"must be positive and below the Nyquist rate pi/T = {math.pi / T:.4g} rad/s, "
                                  f"got {self.prewarp!r}", "controller.prewarp")


def as_controller(obj) -> Controller:
    """Return ``obj`` as a :class:`Controller` (a Controller or a python-control system)."""
    if isinstance(obj, Controller):
        return obj
    return Controller.from_system(obj)
