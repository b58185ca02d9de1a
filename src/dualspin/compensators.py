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

Any user-made SISO python-control system is accepted too (:meth:`Controller.from_system`); a
discrete one (``dt`` > 0) is a digital controller at that sample time (:func:`inverse_tustin`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from .core.controller import PADE_ORDER, stage_coefficients
from .errors import ControllerError
from .vehicle import Check, raise_first, value_at

if TYPE_CHECKING:  # pragma: no cover - python-control is imported where a system is built or read (start-up)
    import control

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
        """Compose ``gain`` and stages in series: G(s) = gain * prod(stages) * exp(-s delay) (Eq. 10).

        The configuration's ``[controller]`` table builds its controller with this.

        Parameters
        ----------
        gain : float
            The loop gain in N m/rad (SI), non-zero and finite.
        stages : sequence of Stage or dict
            Series stages (the module's table); a dict is ``{"type": ..., <SI parameters>}``.
        sampling : Sampling, optional
            A digital controller: the stages discretised by Tustin's rule at ``sampling.sample_time``.

        Returns
        -------
        Controller

        Raises
        ------
        ControllerError
            A zero gain, an unknown stage type, a missing or invalid stage parameter (naming the key
            ``controller.stages.<i>.<key>``), or an improper G(s).

        Examples
        --------
        >>> from dualspin import Controller
        >>> c = Controller.from_stages(2.0, [{"type": "lead", "tau": 3.0}, {"type": "lowpass1", "omega": 5.0}])
        >>> c.num.tolist(), c.den.tolist()
        ([30.0, 10.0], [1.0, 5.0])
        >>> Controller.from_stages(2.0, [{"type": "lead", "tau": -1.0}])
        Traceback (most recent call last):
        ...
        dualspin.errors.ControllerError: controller.stages.0.tau: must be positive, got -1.0
        """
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
    def from_system(cls, sys, delay: float = 0.0, compute_delay: float = 0.0) -> "Controller":
        """A SISO python-control system as the despin controller, continuous or discrete.

        A continuous system is G(s). A discrete one (``sys.dt > 0``, e.g. from
        ``control.sample_system(G, T, "tustin")``) is a digital controller G_d(z) at the sample time
        T = ``sys.dt``: it becomes the continuous G(s) whose Tustin discretisation is G_d (the inverse
        bilinear map s = (2/T)(z - 1)/(z + 1), :func:`inverse_tustin`) with
        ``Sampling(T, compute_delay)``, so that it is analysed exactly as the same G(s) with
        ``controller.sample_time = T`` (the ``sampled`` section from G_d itself, the other sections from
        its continuous equivalent).

        Parameters
        ----------
        sys : control.LTI
            A SISO ``TransferFunction`` or ``StateSpace``, continuous (``dt`` 0 or None) or discrete
            (``dt`` > 0).
        delay : float
            A transport delay of the continuous G(s) [s] (continuous systems only).
        compute_delay : float
            The computation delay of a discrete controller, in [0, T] [s].

        Returns
        -------
        Controller
            ``gain`` None and no stages; ``sampling`` set for a discrete system.

        Raises
        ------
        ControllerError
            Not a python-control system, not SISO, not proper (not causal), a discrete system with an
            unspecified sample time (``dt=True``), with a pole at z = -1 (no continuous equivalent), or
            with a transport ``delay``.

        Examples
        --------
        >>> import control
        >>> from dualspin import Controller
        >>> G = control.tf([6.0, 2.0], [1.0, 5.0])
        >>> Controller.from_system(G).num
        array([6., 2.])
        >>> Gz = control.sample_system(G, 0.1, method="tustin")
        >>> c = Controller.from_system(Gz)
        >>> c.sampling.sample_time, c.num.round(9).tolist()
        (0.1, [6.0, 2.0])
        """
        import control

        if not isinstance(sys, control.LTI):
            raise ControllerError(f"expected a python-control system, got {type(sys).__name__}", "controller")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ControllerError("the controller must be SISO", "controller")
        if not sys.isctime():
            return cls._from_discrete(sys, delay, compute_delay)
        if compute_delay:
            raise ControllerError("compute_delay applies to a discrete controller only (dt > 0)", "controller")
        tf = control.tf(sys)
        return cls(np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float), float(delay))

    @classmethod
    def _from_discrete(cls, sys, delay: float, compute_delay: float) -> "Controller":
        """The digital controller ``sys`` (dt > 0): its continuous equivalent with its Sampling."""
        if sys.dt is True or not sys.dt > 0:
            raise ControllerError("a discrete controller needs its sample time: give dt in seconds "
                                  "(control.tf(num, den, T))", "controller")
        if delay:
            raise ControllerError("a transport delay of a discrete controller: give compute_delay (at most one "
                                  "sample) or poles at z = 0", "controller")
        T = float(sys.dt)
        num, den = inverse_tustin(sys)
        return cls(num, den, 0.0, sampling=Sampling(T, float(compute_delay)))

    @cached_property
    def tf(self) -> control.TransferFunction:
        """The rational part of G(s) as a python-control TransferFunction (no delay)."""
        import control

        return control.tf(self.num, self.den)

    def pade_tf(self, order: int = PADE_ORDER) -> control.TransferFunction:
        """G(s) with the delay replaced by its Pade approximant of ``order``."""
        if self.delay == 0:
            return self.tf
        import control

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


def _deflate(p: np.ndarray, root: float, tol: float) -> tuple[np.ndarray, int]:
    """``p`` (highest power first) with its factors (z - root) divided out while |p(root)| <= ``tol``
    sum |p_k|, and how many there were."""
    q = 0
    while p.size > 1 and abs(np.polyval(p, root)) <= tol * np.abs(p).sum():
        p = np.polydiv(p, [1.0, -root])[0]
        q += 1
    return p, q


def _bilinear(r: np.ndarray, T: float) -> np.ndarray:
    """R(z) of degree n with z = (1 + sT/2)/(1 - sT/2), times (1 - sT/2)^n: sum_k r_k (1 + sT/2)^k (1 - sT/2)^(n-k)."""
    n = r.size - 1
    out = np.zeros(n + 1)
    for j, c in enumerate(r):                     # c multiplies z^(n - j)
        term = np.array([c])
        for f in [[T / 2, 1.0]] * (n - j) + [[-T / 2, 1.0]] * j:
            term = np.polymul(term, f)
        out += term
    return out


def inverse_tustin(sys) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (highest power first) of the continuous G(s) whose Tustin
    discretisation at T = ``sys.dt`` is the discrete SISO system ``sys``.

    With P(z) = (z + 1)^a (z - 1)^b R(z) of degree n, z = (1 + sT/2)/(1 - sT/2) gives
    P = 2^a (sT)^b R_s(s) / (1 - sT/2)^n (:func:`_bilinear`): the zeros at z = -1 (which Tustin's rule
    gives a strictly proper G) go to s = infinity and the roots at z = 1 (integrators) to s = 0 exactly;
    a pole excess of G_d becomes zeros at s = 2/T. A root counts as z = 1 when P(1) vanishes to
    rounding (1e-15 sum |p_k|: snapping a nearby root would change the controller's type) and a zero
    as z = -1 within 1e-6 (dropping a nearby one moves a zero beyond 4e6/T rad/s). The result is
    checked: its Tustin discretisation must give ``sys`` back to 1e-8 (a transfer function sampled far
    faster than its dynamics loses its poles to rounding).

    Raises
    ------
    ControllerError
        ``sys`` is not causal, has a pole at z = -1 (the Nyquist frequency), which Tustin's rule
        maps from s = infinity (no continuous controller has it), or fails the round trip.

    Examples
    --------
    >>> import control
    >>> G = control.tf([1.0, 0.5], [1.0, 2.0, 0.0])
    >>> num, den = inverse_tustin(control.sample_system(G, 0.05, method="tustin"))
    >>> (num / den[0]).round(9).tolist(), (den / den[0]).round(9).tolist()
    ([1.0, 0.5], [1.0, 2.0, 0.0])
    """
    import control
    from scipy.signal import BadCoefficients

    T = float(sys.dt)
    tf = control.tf(sys)
    N = np.trim_zeros(np.asarray(tf.num[0][0], float), "f")
    D = np.trim_zeros(np.asarray(tf.den[0][0], float), "f")
    if N.size == 0 or D.size == 0:
        raise ControllerError("the discrete controller is zero or has a zero denominator", "controller")
    if N.size > D.size:
        raise ControllerError("the discrete controller is not causal (numerator degree above the "
                              "denominator's)", "controller")
    fix = f"give the continuous controller and controller.sample_time = {T:g} s"
    if _deflate(D, -1.0, 1e-9)[1]:
        raise ControllerError("the discrete controller has a pole at z = -1 (the Nyquist frequency), which has no "
                              f"continuous Tustin equivalent: {fix}", "controller")
    Rn, a_n = _deflate(N, -1.0, 1e-6)
    Rn, b_n = _deflate(Rn, 1.0, 1e-15)
    Rd, b_d = _deflate(D, 1.0, 1e-15)
    num = 2.0 ** a_n * T ** b_n * np.concatenate([_bilinear(Rn, T), np.zeros(b_n)])
    for _ in range(D.size - N.size):
        num = np.polymul(num, [-T / 2, 1.0])
    den = T ** b_d * np.concatenate([_bilinear(Rd, T), np.zeros(b_d)])
    with warnings.catch_warnings():               # the mismatch below decides; scipy's warning would only repeat it
        warnings.simplefilter("ignore", BadCoefficients)
        back = control.sample_system(control.tf(num, den), T, method="tustin")
    if _mismatch((back.num[0][0], back.den[0][0]), (N, D)) > 1e-8:
        raise ControllerError(f"the discrete controller has no accurate continuous equivalent: {fix}", "controller")
    return num, den


def _mismatch(a, b) -> float:
    """Largest coefficient difference of two transfer functions (num, den), each normalised by its den[0],
    relative to the largest coefficient of ``b``'s numerator and denominator."""
    (n1, d1), (n2, d2) = [(np.trim_zeros(np.asarray(n, float), "f"), np.trim_zeros(np.asarray(d, float), "f"))
                          for n, d in (a, b)]
    if d1.size != d2.size:
        return math.inf
    m = max(n1.size, n2.size)
    n1, n2 = np.pad(n1, (m - n1.size, 0)) / d1[0], np.pad(n2, (m - n2.size, 0)) / d2[0]
    d1, d2 = d1 / d1[0], d2 / d2[0]
    return max(np.abs(n1 - n2).max() / np.abs(n2).max(), np.abs(d1 - d2).max() / np.abs(d2).max())


def as_controller(obj) -> Controller:
    """Return ``obj`` as a :class:`Controller` (a Controller or a python-control system)."""
    if isinstance(obj, Controller):
        return obj
    return Controller.from_system(obj)
