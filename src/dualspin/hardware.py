"""Physical models of the despin hardware: the motor and the azimuth sensor.

Frozen, validated dataclasses in SI units, each optional in the configuration
(``[motor]``, ``[sensor]``); absent means an ideal part, and a simulation with
ideal parts is the one without these tables, to the bit. Field names are the
configuration keys; every validation error names the key.

Motor (the despin motor between the rotor and the payload):

* commanded torque T_c: the loop's output on the payload (T_c = -G(s) psi, Eq. 10),
  plus any rate-loop command (the acquisition scenario, :mod:`dualspin.scenario`);
* saturation T_s = clip(T_c, -torque_limit, +torque_limit);
* lag: with ``time_constant`` > 0 the motor torque T_m follows
  T_m' = clip((T_s - T_m) / time_constant, -rate_limit, +rate_limit) (``rate_limit`` is the
  torque slew-rate limit and needs the lag); without it T_m = T_s;
* bearing friction, the rotor dragging the payload along: the smooth Coulomb model
  T_f = friction_viscous w_rel + friction_coulomb tanh(w_rel / coulomb_rate), with
  w_rel = w_s - w_z the rotor's inertial spin rate less the payload's body z rate (no
  stiction: a smooth, stated model, not stick-slip);
* the torque on the payload is T_z = T_m + T_f, on the rotor -T_z.

Sensor (the payload azimuth psi about the inertial spin axis):

* measured psi_m = quantize(psi + bias + noise_k), noise_k ~ N(0, noise^2) per sample k, drawn
  from ``numpy.random.default_rng(seed)`` (:meth:`Sensor.noise_samples`), quantize(x) =
  q round(x / q) with q = ``quantization`` (0: none);
* ``sample_time`` > 0 samples the sensor every sample_time and holds it (zero-order hold) into
  the continuous controller; a digital controller samples it at its own sample time instead.
  Noise and quantization need a sampled sensor; a bias alone is continuous.

References: the saturation describing function is Gelb & Vander Velde (1968), *Multiple-input
describing functions and nonlinear system design*, ch. 2; the smooth (tanh) Coulomb friction model
is the regularised friction of Olsson et al. (1998), "Friction models and friction compensation",
Eur. J. Control 4, sec. 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ConfigError, ModelError

INF = math.inf
MAX_SEED = 2**64        # numpy's SeedSequence takes seeds from 0 to 2**64 - 1 here


def _positive(key: str, x: float, what: str, inf_ok: bool = False) -> None:
    if not (x > 0 and (math.isfinite(x) or (inf_ok and x == INF))):
        raise ModelError(f"{what} must be positive{'' if inf_ok else ' and finite'}, got {x!r}", key)


def _non_negative(key: str, x: float, what: str) -> None:
    if not (x >= 0 and math.isfinite(x)):
        raise ModelError(f"{what} must be >= 0 and finite, got {x!r}", key)


@dataclass(frozen=True)
class Motor:
    """The despin motor: torque limit, slew-rate limit, lag and bearing friction (SI).

    Attributes
    ----------
    torque_limit : float
        Largest torque magnitude the motor applies, N m (inf: no saturation).
    rate_limit : float
        Largest torque slew rate |T_m'|, N m/s (inf: none; a finite one needs ``time_constant``).
    friction_viscous : float
        Viscous bearing friction coefficient, N m s/rad.
    friction_coulomb : float
        Coulomb bearing friction torque, N m.
    time_constant : float
        First-order motor lag, s (0: none).
    coulomb_rate : float
        Relative rate over which the smooth Coulomb friction reaches its level (tanh scale), rad/s.

    Examples
    --------
    >>> from dualspin.hardware import Motor
    >>> Motor(torque_limit=2.0).saturated(-3.0), Motor().is_ideal
    (True, True)
    >>> Motor(rate_limit=5.0)
    Traceback (most recent call last):
    ...
    dualspin.errors.ConfigError: motor.rate_limit: a torque slew-rate limit needs motor.time_constant > 0 (the motor lag it limits)
    """

    torque_limit: float = INF
    rate_limit: float = INF
    friction_viscous: float = 0.0
    friction_coulomb: float = 0.0
    time_constant: float = 0.0
    coulomb_rate: float = 1e-3

    def __post_init__(self):
        for k in ("torque_limit", "rate_limit", "friction_viscous", "friction_coulomb", "time_constant",
                  "coulomb_rate"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ModelError(f"expected a number, got {v!r}", f"motor.{k}")
            object.__setattr__(self, k, float(v))
        _positive("motor.torque_limit", self.torque_limit, "the torque limit", inf_ok=True)
        _positive("motor.rate_limit", self.rate_limit, "the torque slew-rate limit", inf_ok=True)
        _non_negative("motor.friction_viscous", self.friction_viscous, "viscous friction")
        _non_negative("motor.friction_coulomb", self.friction_coulomb, "Coulomb friction")
        _non_negative("motor.time_constant", self.time_constant, "the motor time constant")
        _positive("motor.coulomb_rate", self.coulomb_rate, "the Coulomb friction's rate scale")
        if self.rate_limit != INF and self.time_constant == 0:
            raise ConfigError("a torque slew-rate limit needs motor.time_constant > 0 (the motor lag it limits)",
                              "motor.rate_limit")

    @property
    def is_ideal(self) -> bool:
        """No limit, no lag, no friction: the motor applies the commanded torque exactly."""
        return (self.torque_limit == INF and self.rate_limit == INF and self.time_constant == 0
                and self.friction_viscous == 0 and self.friction_coulomb == 0)

    @property
    def limited(self) -> bool:
        """Whether the torque saturates (a finite ``torque_limit``)."""
        return self.torque_limit != INF

    def saturated(self, torque):
        """Whether the commanded torque ``torque`` (N m, scalar or array) exceeds the limit."""
        import numpy as np

        out = np.abs(np.asarray(torque, float)) > self.torque_limit
        return bool(out) if out.ndim == 0 else out

    def friction(self, w_rel):
        """Bearing friction torque on the payload, N m: friction_viscous w_rel + friction_coulomb
        tanh(w_rel / coulomb_rate) (smooth Coulomb model), w_rel = rotor minus payload spin rate."""
        import numpy as np

        w = np.asarray(w_rel, float)
        return self.friction_viscous * w + self.friction_coulomb * np.tanh(w / self.coulomb_rate)

    def core(self) -> tuple:
        """The tuple the compiled model takes (:func:`dualspin.core.nonlinear.pack`, ``motor=``):
        (torque_limit, rate_limit, friction_viscous, friction_coulomb, coulomb_rate, time_constant)."""
        return (self.torque_limit, self.rate_limit, self.friction_viscous, self.friction_coulomb,
                self.coulomb_rate, self.time_constant)


@dataclass(frozen=True)
class Sensor:
    """The payload azimuth sensor: sampling, noise (seeded), quantization and bias (SI, rad).

    Attributes
    ----------
    sample_time : float
        Sampling period, s (0: continuous); the sample is held into the controller.
    noise : float
        One-sigma white measurement noise per sample, rad.
    quantization : float
        Quantization step, rad (0: none).
    bias : float
        Constant measurement bias, rad (either sign).
    seed : int
        Seed of the noise sequence (``numpy.random.default_rng(seed)``).

    Examples
    --------
    >>> from dualspin.hardware import Sensor
    >>> s = Sensor(sample_time=0.1, noise=1e-4, quantization=1e-3, seed=7)
    >>> s.quantize(0.0123), s.noise_samples(3).shape
    (0.012, (3,))
    >>> Sensor(noise=-1.0)
    Traceback (most recent call last):
    ...
    dualspin.errors.ModelError: sensor.noise: the noise standard deviation must be >= 0 and finite, got -1.0
    """

    sample_time: float = 0.0
    noise: float = 0.0
    quantization: float = 0.0
    bias: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for k in ("sample_time", "noise", "quantization", "bias"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ModelError(f"expected a number, got {v!r}", f"sensor.{k}")
            object.__setattr__(self, k, float(v))
        _non_negative("sensor.sample_time", self.sample_time, "the sample time")
        _non_negative("sensor.noise", self.noise, "the noise standard deviation")
        _non_negative("sensor.quantization", self.quantization, "the quantization step")
        if not math.isfinite(self.bias):
            raise ModelError(f"the bias must be finite, got {self.bias!r}", "sensor.bias")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < MAX_SEED:
            raise ConfigError(f"the seed must be an integer from 0 to 2**64 - 1, got {self.seed!r}", "sensor.seed")

    @property
    def is_ideal(self) -> bool:
        """Continuous, exact: the controller sees the true azimuth."""
        return self.sample_time == 0 and self.noise == 0 and self.quantization == 0 and self.bias == 0

    @property
    def sampled(self) -> bool:
        """Whether the sensor itself is sampled (``sample_time`` > 0)."""
        return self.sample_time > 0

    @property
    def needs_sampling(self) -> bool:
        """Noise and quantization act per sample: they need a sampled sensor (or a digital controller)."""
        return self.noise > 0 or self.quantization > 0

    def check(self, controller_sample_time: float | None) -> None:
        """Validate against the controller: noise or quantization need ``sample_time`` (or a digital
        controller, whose sample time is then the sensor's); a digital controller samples the sensor
        at its own sample time, so a different ``sample_time`` is refused.

        Raises
        ------
        ConfigError
            Naming ``sensor.noise``, ``sensor.quantization`` or ``sensor.sample_time``.
        """
        if controller_sample_time is None:
            if self.needs_sampling and not self.sampled:
                key = "sensor.noise" if self.noise > 0 else "sensor.quantization"
                raise ConfigError(f"{key} needs sensor.sample_time (noise and quantization act per sample), "
                                  "or a digital controller (controller.sample_time)", key)
        elif self.sampled and not math.isclose(self.sample_time, controller_sample_time, rel_tol=1e-12):
            raise ConfigError(f"{self.sample_time:g} s differs from controller.sample_time = "
                              f"{controller_sample_time:g} s: a digital controller samples the sensor at its own "
                              "sample time (omit sensor.sample_time)", "sensor.sample_time")

    def period(self, controller_sample_time: float | None = None) -> float:
        """The sensor's effective sampling period (s): a digital controller's, else ``sample_time``
        (0: continuous)."""
        return controller_sample_time if controller_sample_time is not None else self.sample_time

    def quantize(self, x):
        """q round(x / q) with q = ``quantization`` (x itself for q = 0); scalar or array."""
        import numpy as np

        q = self.quantization
        if q == 0:
            return x
        out = q * np.round(np.asarray(x, float) / q)
        return float(out) if out.ndim == 0 else out

    def noise_samples(self, n: int):
        """The first ``n`` noise values noise_k (rad): ``noise *
        numpy.random.default_rng(seed).standard_normal(n)`` (zeros without noise). The one place the
        sequence is drawn: a run of any length sees the same first samples."""
        import numpy as np

        if self.noise == 0:
            return np.zeros(int(n))
        return self.noise * np.random.default_rng(self.seed).standard_normal(int(n))

    def measure(self, psi, noise_k=0.0):
        """psi_m = quantize(psi + bias + noise_k), rad."""
        return self.quantize(psi + self.bias + noise_k)


RATE_BANDWIDTH_FRACTION = 0.1     # default acquisition rate-loop bandwidth, a fraction of the nutation frequency
DEFAULT_HANDOVER_RATE = math.radians(1.0)     # rad/s: 1 deg/s


@dataclass(frozen=True)
class Acquisition:
    """Settings of the despin acquisition (``[acquisition]``; :mod:`dualspin.scenario`), SI.

    The motor first despins the payload with the rate loop T_c = -rate_gain (w_z - 0) (limited by
    ``motor.torque_limit``), then hands over to the pointing loop when |w_z| < ``handover_rate``.

    Attributes
    ----------
    handover_rate : float
        Payload spin rate below which the pointing loop takes over, rad/s (default 1 deg/s).
    rate_gain : float or None
        K_r of the rate loop, N m s/rad; None: :meth:`gain` chooses Izz^P times the bandwidth
        :data:`RATE_BANDWIDTH_FRACTION` |s_o| (a tenth of the despun vehicle's nutation frequency,
        Eq. 12), so that the rate loop's own root, -K_r / Izz^P, lies well below the nutation.
    initial_nutation_rate : float
        Transverse rate added to the all-spun state, rad/s (default 0).

    Examples
    --------
    >>> from dualspin.hardware import Acquisition
    >>> round(Acquisition().gain(100.0, 1.5), 6)        # 100 kg m^2 * 0.15 rad/s
    15.0
    """

    handover_rate: float = DEFAULT_HANDOVER_RATE
    rate_gain: float | None = None
    initial_nutation_rate: float = 0.0

    def __post_init__(self):
        _positive("acquisition.handover_rate", float(self.handover_rate), "the hand-over rate")
        if self.rate_gain is not None:
            _positive("acquisition.rate_gain", float(self.rate_gain), "the rate-loop gain")
        if not math.isfinite(self.initial_nutation_rate):
            raise ModelError("must be finite", "acquisition.initial_nutation_rate")

    def gain(self, Izz_payload: float, nutation_frequency: float) -> float:
        """The rate-loop gain K_r (N m s/rad): ``rate_gain``, or Izz^P RATE_BANDWIDTH_FRACTION |s_o|."""
        if self.rate_gain is not None:
            return float(self.rate_gain)
        return float(Izz_payload) * RATE_BANDWIDTH_FRACTION * float(nutation_frequency)


def linear_equivalent(controller, motor: "Motor | None", sensor: "Sensor | None"):
    """The continuous loop the linear analysis sees for a real motor and sensor: the controller
    followed by the motor lag 1/(1 + tau_m s) (exact: the lag is linear) and, for a sampled sensor
    ahead of a continuous controller, the zero-order hold's equivalent delay T/2 (its first-order
    phase, -w T/2; good while w T << 1). Saturation, slew limit, Coulomb friction, noise and
    quantisation are not linear and stay out; the bias and the viscous friction's steady torque only
    offset the azimuth. The reference of a simulation (:func:`dualspin.simulate.exact_reference`)
    uses it, so that a run with these parts is measured against the root of the loop it flies.

    Parameters
    ----------
    controller : dualspin.compensators.Controller
        The despin controller G(s).
    motor, sensor : Motor or Sensor, optional
        The parts (None: ideal).

    Returns
    -------
    (Controller, list of str)
        G(s) with the lag and delay (``controller`` itself when neither applies) and the names of
        what was added, for the reference's description.

    Examples
    --------
    >>> from dualspin import Controller
    >>> c = Controller.from_stages(2.0, [{"type": "lead", "tau": 3.0}, {"type": "lowpass1", "omega": 5.0}])
    >>> g, added = linear_equivalent(c, Motor(time_constant=0.02), Sensor(sample_time=0.05))
    >>> added, round(g.delay, 6)
    (['the motor lag (0.02 s)', "the sensor's hold as a 0.025 s delay"], 0.025)
    """
    import numpy as np

    added = []
    num, den, delay = controller.num, controller.den, controller.delay
    if motor is not None and motor.time_constant > 0:
        den = np.polymul(den, [motor.time_constant, 1.0])
        added.append(f"the motor lag ({motor.time_constant:g} s)")
    if sensor is not None and sensor.sample_time > 0 and controller.sampling is None:
        delay = delay + 0.5 * sensor.sample_time
        added.append(f"the sensor's hold as a {0.5 * sensor.sample_time:g} s delay")
    if not added:
        return controller, added
    from dataclasses import replace
    return replace(controller, num=num, den=den, delay=delay, gain=None, stages=()), added
