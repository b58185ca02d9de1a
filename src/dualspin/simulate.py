"""Time-domain simulation of the coupled system: linear and fully nonlinear.

* ``linear``: the closed loop of Eqs. (1)-(4) plus hybrid-coordinate modes plus
  the controller, from the same state matrices the analysis uses
  (:func:`dualspin.core.solve.closed_loop_matrices`), augmented with the transverse
  attitude angles and the rotor rate for the momentum check, and propagated
  exactly by the matrix exponential on the output grid.
* ``nonlinear``: quaternion attitude, full gyroscopic terms, rotor rate,
  sensed azimuth, modes and a physical damper (:mod:`dualspin.core.nonlinear`).
* with ``controller.sample_time``, either plant with the digital controller.

Each mode is then measured on its own coordinate (omega_x for nutation, q_i for
flexible mode i) at its own frequency, the imaginary part of the exact root of
the model simulated (:func:`exact_reference`: the net continuous root, the
z-domain root of a sampled loop, or the open-loop root), by complex
demodulation with the other modes filtered out (:func:`dualspin.core.fit.fit_mode`):
decay rate, fitted frequency and damping ratio with standard errors, and a
warning when the measurement is doubtful. ``SimResult.to_dict()["reference"]``
compares the fits with that root.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import expm

from .analysis import DEFAULT_NUTATION_RATE
from .config import Design
from .core.charfn import Batch
from .core import solve
from .core.fit import NOISE, DecayFit, fit_mode
from .core.solve import closed_loop_eigenvalues, closed_loop_matrices, controller_matrices
from .errors import ConfigError
from .params import one_point
from .plant import state_names

MODELS = ("linear", "nonlinear")
DEFAULT_MODE_AMPLITUDE = 1e-3      # initial modal coordinate q (sqrt(kg m^2) rad)


class SensorModelWarning(UserWarning):
    """The initial nutation is too large for the small-angle azimuth sensor model."""


@dataclass(frozen=True)
class SimOptions:
    """What to simulate and how precisely (SI)."""

    model: str = "nonlinear"
    duration: float | None = None          # default: 900 s with nutation, else 12/(omega_f zeta_cl)
    nutation_rate: float = DEFAULT_NUTATION_RATE
    mode_amplitude: float = DEFAULT_MODE_AMPLITUDE
    controller: bool = True
    rtol: float = 1e-10
    atol: float = 1e-13
    samples_per_period: int = 24
    max_steps: int = 50_000_000

    def validate(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}", "--model")
        if self.duration is not None and not (self.duration > 0 and math.isfinite(self.duration)):
            raise ConfigError(f"duration must be positive, got {self.duration!r} s", "--duration")
        if self.duration is not None and self.duration > 1e6:
            raise ConfigError(f"duration {self.duration:g} s is absurd (limit 1e6 s)", "--duration")
        if not math.isfinite(self.nutation_rate):
            raise ConfigError("must be finite", "--nutation-rate")
        check_integrator(self.rtol, self.atol, self.samples_per_period)


def check_integrator(rtol: float, atol: float, samples_per_period: int) -> None:
    """The nonlinear integrator's tolerances and the output grid's density, shared by ``simulate``
    and the time-domain Monte Carlo: ConfigError naming ``--rtol``, ``--atol`` or
    ``--samples-per-period``."""
    if not (1e-14 <= rtol <= 1e-2):
        raise ConfigError(f"rtol = {rtol:g} is outside [1e-14, 1e-2]", "--rtol")
    if not (0 < atol <= 1e-2):
        raise ConfigError(f"atol = {atol:g} is outside (0, 1e-2]", "--atol")
    if not (4 <= samples_per_period <= 10000):
        raise ConfigError("samples per period must be in [4, 10000]", "--samples-per-period")


@dataclass
class SimResult:
    """Time histories (SI) and each mode's decay measured from them.

    ``nutation_fit`` / ``flex_fits[i]`` are the :class:`~dualspin.core.fit.DecayFit` of each mode
    (None when it could not be fitted: the reason is in ``fit_failures``); ``fits`` holds every
    attempt by mode name; ``reference`` the exact roots of the model simulated.
    """

    model: str
    t: np.ndarray
    omega: np.ndarray              # (N, 3) payload body rates
    azimuth: np.ndarray            # sensed payload azimuth psi (rad)
    torque: np.ndarray             # despin motor torque on the payload (N m)
    rotor_rate: np.ndarray         # rotor inertial spin rate (rad/s)
    modal: np.ndarray              # (N, m) modal coordinates
    momentum: np.ndarray           # (N, 3) inertial angular momentum (N m s)
    damper: np.ndarray | None      # damper displacement (m)
    nutation_fit: DecayFit | None
    flex_fits: list = field(default_factory=list)
    steps: int = 0
    has_nutation: bool = True
    warnings: list = field(default_factory=list)
    fits: dict = field(default_factory=dict)            # every fit attempted, by mode name (ok or not)
    fit_failures: dict = field(default_factory=dict)    # mode name -> why it could not be fitted
    reference: "Reference | None" = None                # the exact roots of the model simulated
    commanded: np.ndarray | None = None   # commanded torque T_c (N m); None: the applied torque (ideal motor)
    torque_limit: float = math.inf        # motor.torque_limit (N m) the commanded torque is measured against
    J: np.ndarray | None = None           # payload-frame inertia matrix (kg m^2) of the cone angle
    momentum_body: np.ndarray | None = None   # (N, 3) angular momentum in payload-frame components (nonlinear)

    @property
    def commanded_torque(self) -> np.ndarray:
        """The commanded torque T_c (N m): the loop's output before the motor (the applied torque
        ``torque`` with an ideal motor)."""
        return self.torque if self.commanded is None else self.commanded

    @property
    def saturation_time_s(self) -> float:
        """Time (s) with |T_c| > ``torque_limit``: samples saturated times the sample interval."""
        if not math.isfinite(self.torque_limit) or self.t.size < 2:
            return 0.0
        dt = np.diff(self.t)
        return float(np.sum(dt[np.abs(self.commanded_torque[:-1]) > self.torque_limit]))

    @property
    def peak_motor_torque(self) -> float:
        """Largest |applied motor torque| on the payload (N m)."""
        return float(np.max(np.abs(self.torque))) if self.torque.size else 0.0

    @property
    def rms_motor_torque(self) -> float:
        """Root mean square of the applied motor torque over the run (N m; trapezoidal time mean)."""
        if self.t.size < 2:
            return float(np.abs(self.torque[0])) if self.torque.size else 0.0
        sq = self.torque ** 2
        return float(np.sqrt(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(self.t)) / (self.t[-1] - self.t[0])))

    @property
    def cone_angle_deg(self) -> np.ndarray | None:
        """Nutation cone half-angle history (deg): :func:`dualspin.core.attitude.cone_angle` of the
        payload-frame momentum where the run holds it (nonlinear: every share of H, the time-domain
        Monte Carlo's definition), else :func:`cone_angle_deg` of the rates and |H|; None without
        nutation or inertia."""
        if not self.has_nutation:
            return None
        if self.momentum_body is not None:
            from .core.attitude import cone_angle
            return np.degrees(cone_angle(self.momentum_body))
        if self.J is None:
            return None
        return cone_angle_deg(self.omega, self.momentum, self.J)

    @property
    def peak_cone_angle_deg(self) -> float | None:
        """Largest nutation cone half-angle of the run (deg)."""
        c = self.cone_angle_deg
        return float(np.max(c)) if c is not None and c.size else None

    @property
    def momentum_drift(self) -> float:
        """Largest relative change of the inertial angular momentum vector."""
        H0 = self.momentum[0]
        n = np.linalg.norm(H0)
        return float(np.max(np.linalg.norm(self.momentum - H0, axis=1)) / n) if n > 0 else 0.0

    @property
    def tau_fit(self) -> float | None:
        return self.nutation_fit.tau if self.nutation_fit else None

    def to_dict(self) -> dict:
        """The ``simulate --json`` object (SI): the fits, each with its ``warning``, and ``reference``."""
        nf = self.nutation_fit
        fits = [self.fits.get(f"flex_modes.{i}", f) for i, f in enumerate(self.flex_fits)]
        nut = self.fits.get("nutation", nf)
        return {
            "model": self.model,
            "duration_s": float(self.t[-1]),
            "samples": int(self.t.size),
            "steps": self.steps,
            "tau_fit_s": nf.tau if nf else None,
            "tau_fit_sigma_s": nf.tau_sigma if nf else None,
            "nutation_fit": nut.to_dict() if nut is not None else None,
            "flex_damping_fit": [f.damping_ratio if f else None for f in self.flex_fits],
            "flex_damping_fit_sigma": [f.damping_ratio_sigma if f else None for f in self.flex_fits],
            "flex_fits": [f.to_dict() if f is not None else None for f in fits],
            "reference": self.reference.compare(self) if self.reference is not None else None,
            "momentum_drift": self.momentum_drift,
            "peak_cone_angle_deg": self.peak_cone_angle_deg,
            "peak_motor_torque_n_m": self.peak_motor_torque,
            "rms_motor_torque_n_m": self.rms_motor_torque,
            "saturation_time_s": self.saturation_time_s,
            "warnings": self.warnings,
        }

    def columns(self) -> dict[str, np.ndarray]:
        """Time histories as named columns (for CSV)."""
        out = {"t_s": self.t}
        if self.has_nutation:
            out.update({"omega_x_rad_s": self.omega[:, 0], "omega_y_rad_s": self.omega[:, 1]})
        out.update({"omega_z_rad_s": self.omega[:, 2], "azimuth_rad": self.azimuth, "torque_N_m": self.torque})
        if self.commanded is not None:
            out["commanded_torque_N_m"] = self.commanded
        if self.has_nutation:
            out["rotor_rate_rad_s"] = self.rotor_rate
        for i in range(self.modal.shape[1]):
            out[f"q{i}"] = self.modal[:, i]
        if self.damper is not None:
            out["damper_u_m"] = self.damper
        out.update({"H_X_N_m_s": self.momentum[:, 0], "H_Y_N_m_s": self.momentum[:, 1],
                    "H_Z_N_m_s": self.momentum[:, 2]})
        return out


def cone_angle_deg(omega, momentum, J) -> np.ndarray:
    """Nutation cone half-angle (deg): the angle between the angular momentum and the payload spin
    (z) axis, atan(h_T / h_z), with h_T = |(J omega)_xy| the transverse momentum in the payload frame
    and h_z = sqrt(|H|^2 - h_T^2) from the inertial momentum |H|: the angle of
    :func:`dualspin.core.attitude.cone_angle` (the one definition) of a run whose record holds the
    rates and the inertial momentum (figures, ``peak_cone_angle_deg`` of simulate and acquisition).

    Parameters
    ----------
    omega : array_like (N, 3)
        Payload body rates (rad/s).
    momentum : array_like (N, 3)
        Inertial angular momentum (N m s), any frame (only its magnitude enters).
    J : array_like (3, 3)
        Payload-frame inertia matrix of the transverse momentum (kg m^2).

    Returns
    -------
    ndarray (N,)
    """
    from .core.attitude import cone_angle

    hb = np.asarray(omega, float) @ np.asarray(J, float).T
    hT2 = hb[:, 0] ** 2 + hb[:, 1] ** 2
    H2 = np.sum(np.asarray(momentum, float) ** 2, axis=1)
    hb[:, 2] = np.sqrt(np.maximum(H2 - hT2, 0.0))
    return np.degrees(cone_angle(hb))


def _grid(design: Design, opt: SimOptions, eig: np.ndarray) -> np.ndarray:
    v = design.vehicle
    freqs = ([abs(v.s_o)] if v.has_nutation else []) + [m.omega / math.sqrt(1 - rho)
                                                       for m, rho in zip(v.flex_modes, v.rhos)]
    freqs += [dm.frequency for dm in v.dampers]
    w_max = max(freqs) if freqs else 1.0
    dt = 2 * math.pi / w_max / opt.samples_per_period
    dur = opt.duration
    if dur is None:
        if v.has_nutation:
            dur = 900.0
        else:   # about 12 closed-loop decay times of the slowest mode, at least 1 s
            osc = eig[np.abs(eig.imag) > 0.5 * min(m.omega for m in v.flex_modes)] if v.flex_modes else eig
            rate = max(float(np.min(np.abs(osc.real))) if osc.size else 1.0, 1e-3)
            dur = min(max(12.0 / rate, 1.0), 600.0)
    n = int(math.ceil(dur / dt))
    if n > 20_000_000:
        raise ConfigError(f"{n} output samples: the duration is absurd for this vehicle's frequencies",
                          "--duration")
    return np.linspace(0.0, dur, n + 1)


def sensor_grid(t: np.ndarray, sample_time: float) -> tuple[np.ndarray, int]:
    """The output grid ``t`` refined so that the sensor's sample instants lie on it: step
    sample_time / every (every = the smallest integer making it no longer than t's step), the same
    end or just past it. Returns (grid, every)."""
    dt0 = float(t[1] - t[0])
    every = max(int(math.ceil(sample_time / dt0 - 1e-9)), 1)
    dt = sample_time / every
    n = int(math.ceil(float(t[-1]) / dt - 1e-9))
    if n > 20_000_000:
        raise ConfigError(f"{n} output samples: the duration is absurd for sensor.sample_time {sample_time:g} s",
                          "--duration")
    return np.arange(n + 1) * dt, every


def _warn_sensor(design: Design, opt: SimOptions) -> list:
    v = design.vehicle
    if not v.has_nutation or opt.nutation_rate == 0:
        return []
    cone = math.degrees(math.atan2(v.Ixx * abs(opt.nutation_rate), v.rotor_momentum))
    if cone > 10.0:
        msg = (f"initial nutation cone angle {cone:.1f} deg (nutation rate {opt.nutation_rate:g} rad/s) "
               "is beyond the small-angle sensor model (about 10 deg): the sensed azimuth then carries "
               "a large kinematic coupling and the linear analysis does not hold")
        warnings.warn(msg, SensorModelWarning, stacklevel=3)
        return [msg]
    return []


def _saturation_note(res: SimResult, motor_simulated: bool) -> str:
    """The warning of a run whose commanded torque exceeded the motor's limit."""
    lim = f"motor.torque_limit = {res.torque_limit:.4g} N m"
    if motor_simulated:
        return (f"the motor saturated for {res.saturation_time_s:.4g} s (|commanded torque| > {lim}): the "
                "reference (the exact root of the linear loop) does not apply while saturated; the fitted decay "
                "is the simulation's")
    return (f"the ideal loop's torque exceeds {lim} for {res.saturation_time_s:.4g} s: the motor would saturate "
            "and the reference does not apply then; --model nonlinear simulates the saturated decay")


class HardwareModelWarning(UserWarning):
    """The model simulated leaves the motor or the sensor out (the linear model takes them as ideal)."""


def _warn_hardware(design: Design, opt: SimOptions) -> list:
    """The warning of a linear run of a design with a non-ideal ``[motor]`` or ``[sensor]``: the linear
    model (and a single-axis body's, which is linear) takes both as ideal."""
    m, sn = design.motor, design.sensor
    parts = ([] if m is None or m.is_ideal else ["[motor] (torque and slew-rate limits, lag, friction)"]) + \
        ([] if sn is None or sn.is_ideal else ["[sensor] (sampling, noise, quantization, bias)"])
    if not parts or (opt.model == "nonlinear" and design.vehicle.has_nutation):
        return []
    msg = (f"the linear model takes the motor and sensor as ideal: {' and '.join(parts)} left out"
           + (" (--model nonlinear simulates them)" if design.vehicle.has_nutation else
              " (a single-axis body is simulated by the linear model only)")
           + "; saturation_time_s is the time the ideal loop's torque exceeds the limit")
    warnings.warn(msg, HardwareModelWarning, stacklevel=3)
    return [msg]


def _fit_start(eig: np.ndarray, mode_roots: list[complex], t_end: float) -> float:
    """Skip the loop's own transients: 5 time constants of its slowest non-mode root (<= 30 % of the run)."""
    others = eig
    for s in mode_roots:
        w = abs(s.imag)
        others = others[np.abs(np.abs(others.imag) - w) > 0.05 * w]
    others = others[others.real < 0]
    if not others.size:
        return 0.0
    return min(5.0 / float(np.min(-others.real)), 0.3 * t_end)


@dataclass(frozen=True)
class Reference:
    """The exact roots of the model a simulation runs: what its fits are compared with.

    Attributes
    ----------
    model : str
        Which root: the net continuous closed loop, the z-domain root of the sampled loop, or
        the open-loop root.
    roots : dict
        Mode name (``"nutation"``, ``"flex_modes.0"``, ...) -> exact root (complex, rad/s, upper
        half plane).
    all_roots : ndarray
        Every root of that model (s-plane; dampers' included): what else the simulated signals
        may hold.
    """

    model: str
    roots: dict
    all_roots: np.ndarray

    def others(self, name: str) -> list[complex]:
        """Every root of the model (Im >= 0) but mode ``name``'s own, and the other modes' roots."""
        r = self.all_roots[self.all_roots.imag >= 0]
        own = self.roots[name]
        if r.size:
            r = np.delete(r, int(np.argmin(np.abs(r - own))))
        out = [complex(x) for x in r]
        for k, x in self.roots.items():
            if k != name and not any(abs(x - y) <= 1e-6 * abs(x) for y in out):
                out.append(complex(x))
        return out

    def compare(self, result: "SimResult") -> dict:
        """The ``reference`` object of ``simulate --json``: the exact roots and the fits against them.

        ``relative_difference`` = fitted tau / reference tau - 1 (None without a nutation fit or
        for an undamped reference root, where ``rate_difference_per_s`` still compares);
        ``flex_relative_difference`` = fitted / exact damping ratio - 1 per flexible mode.
        """
        nut = self.roots.get("nutation")
        nf = result.nutation_fit
        flex = [self.roots[k] for k in sorted((k for k in self.roots if k.startswith("flex_modes.")),
                                             key=lambda k: int(k.split(".")[1]))]
        zeta = [float(-s.real / abs(s)) for s in flex]

        def rel(fit_value, exact):
            return None if fit_value is None or exact == 0 or not math.isfinite(exact) else fit_value / exact - 1

        out = {"model": self.model,
               "tau_s": float(solve.tau_of_root(nut)) if nut is not None else None,
               "frequency_rad_s": nut.imag if nut is not None else None,
               "root": nut,
               "flex_damping": zeta,
               "flex_frequency_rad_s": [s.imag for s in flex],
               "flex_roots": flex}
        rate = -nut.real if nut is not None else None
        out["relative_difference"] = (rel(nf.tau, out["tau_s"]) if nf is not None and rate
                                      and abs(rate) > 1e-12 * abs(nut) else None)
        out["rate_difference_per_s"] = nf.rate - rate if nf is not None and rate is not None else None
        out["flex_relative_difference"] = [rel(f.damping_ratio if f is not None else None, z)
                                           for f, z in zip(result.flex_fits, zeta)]
        return out


def _net_of_sampled(mode: dict) -> complex:
    """The net z-domain root of one ``analysis.sampled["modes"]`` entry (s-plane), from its net tau
    and damping ratio (the imaginary part of the loop-only root when the net root is undamped)."""
    tau, zeta = mode["tau_net_exact_s"], mode["damping_ratio_net_exact"]
    loop = complex(mode["root"]["re"], mode["root"]["im"])
    if tau is None or not math.isfinite(tau) or zeta is None or zeta == 0:
        return complex(0.0, loop.imag)
    re = -1.0 / tau
    mag = -re / zeta
    return complex(re, math.sqrt(max(mag * mag - re * re, 0.0)))


def exact_reference(design: Design, opt: SimOptions = SimOptions(), analysis=None) -> Reference:
    """The exact roots of the model ``simulate(design, opt)`` runs, to measure its fits against.

    Parameters
    ----------
    design : Design
        The vehicle and controller.
    opt : SimOptions
        ``controller = False`` (``--open-loop``) selects the open-loop roots; a controller with a
        sample time the z-domain roots of the sampled loop; otherwise the net continuous roots.
    analysis : Analysis, optional
        ``analyze(design.vehicle, design.controller)`` if already at hand.

    Returns
    -------
    Reference
        ``model`` names the root; for the nonlinear model it is its small-amplitude limit.
    """
    from .analysis import analyze
    from .core.plant import state_matrices
    from .plant import plant_params

    from .hardware import linear_equivalent

    v = design.vehicle
    c, added = linear_equivalent(design.controller, getattr(design, "motor", None), getattr(design, "sensor", None))
    a = analysis if (analysis is not None and not added) else analyze(v, c)
    names = [m.name for m in a.modes]
    lin = "" if opt.model == "linear" or not v.has_nutation else " (the small-amplitude limit of the nonlinear model)"
    if not opt.controller:
        roots = {m.name: complex(m.data["open_root_re"], m.data["open_root_im"]) for m in a.modes}
        A, _, _ = state_matrices(plant_params(v, passive=True))
        return Reference("exact open-loop root (loop open; passive, structural and damper damping in)" + lin,
                         roots, np.linalg.eigvals(A).astype(complex))
    if c.sampling is not None:
        from .core import sampled as zcore
        from .sampled import controller_arrays, discrete_controller

        smp = c.sampling
        by_name = {m["name"]: m for m in a.sampled["modes"]}
        roots = {n: _net_of_sampled(by_name[n]) for n in names}
        Phi = zcore.closed_loop_z(plant_params(v, passive=True), controller_arrays(discrete_controller(c, smp)),
                                  smp.sample_time, smp.compute_delay)
        lam = np.linalg.eigvals(Phi).astype(complex)
        lam = lam[np.abs(lam) > 1e-300]
        hw = f" (with {' and '.join(added)}, discretised with the controller)" if added else ""
        return Reference("exact z-domain root of the sampled loop, net (s = ln z / T)" + hw + lin, roots,
                         np.log(lam) / smp.sample_time)
    roots = {m.name: complex(m.net.root) for m in a.modes}
    hw = f"; with {' and '.join(added)}" if added else ""
    return Reference("exact closed-loop root, net (loop, passive and structural damping"
                     + (", damper" if v.dampers else "") + hw + ")" + lin, roots,
                     solve.closed_loop_eigenvalues(one_point(v, c), passive=True)[0])


def fit_noise(opt: SimOptions) -> float:
    """Numerical noise floor of a simulated signal relative to its peak, below which a mode counts
    as not excited: the matrix exponential's round-off, or a hundredth of the integrator's
    relative tolerance (its global error lies mostly in the components already there, not in
    new ones; where it does show, the fit's consistency check ends the fitted stretch)."""
    return NOISE if opt.model == "linear" else max(NOISE, 0.01 * opt.rtol)


DIVERGED = 1e12      # growth of the motion past which a run is cut (the model is meaningless beyond)


def _diverged(t_end: float, growth: float) -> str:
    """The warning of a run cut where its motion diverged."""
    return (f"the motion diverged (the closed loop simulated is unstable): the record ends at t = {t_end:.4g} s, "
            f"where it had grown {growth:.2g}-fold")


def _end_at_divergence(res: SimResult) -> None:
    """Cut the record of an unstable run where its motion (body rates and modal coordinates) has grown
    :data:`DIVERGED`-fold or stopped being finite, with a warning: an exponential that runs on to
    overflow carries no more information, and its infinities would poison every fit and plot."""
    x = np.column_stack([res.omega[:, :2] if res.has_nutation else res.omega[:, 2:], res.modal])
    size = np.max(np.abs(x), axis=1)
    with np.errstate(invalid="ignore"):
        ref = max(float(size[0]), float(np.min(size[np.isfinite(size) & (size > 0)], initial=np.inf)), 1e-300)
        bad = ~np.isfinite(size) | (size > DIVERGED * ref)
    if not bad.any():
        return
    j = max(int(np.argmax(bad)), 2)
    for name in ("t", "omega", "azimuth", "torque", "rotor_rate", "modal", "momentum", "damper", "commanded",
                 "momentum_body"):
        a = getattr(res, name)
        if a is not None:
            setattr(res, name, a[:j])
    res.warnings.append(_diverged(res.t[-1], DIVERGED))


def simulate(design: Design, opt: SimOptions = SimOptions(), analysis=None) -> SimResult:
    """Simulate ``design`` from an initial nutation (dual-spin) and modal displacement, and fit each mode.

    Parameters
    ----------
    design : Design
        Vehicle and controller.
    opt : SimOptions
        Model, duration, initial condition, tolerances.
    analysis : Analysis, optional
        ``analyze(design.vehicle, design.controller)`` if already at hand (for the reference).

    Returns
    -------
    SimResult
        Time histories; ``nutation_fit`` measured on omega_x and ``flex_fits[i]`` on q_i, each at
        the frequency of its exact root in ``reference`` (:func:`exact_reference`) by
        :func:`dualspin.core.fit.fit_mode`, other modes rejected. A fit that could not be made
        is None, its reason in ``fit_failures``; a doubtful one carries its ``warning``.
    """
    opt.validate()
    v, c = design.vehicle, design.controller
    warn = _warn_sensor(design, opt) + _warn_hardware(design, opt)
    b = one_point(v, c)
    eig = closed_loop_eigenvalues(b, passive=True)[0]
    t = _grid(design, opt, eig)
    if c.sampling is not None:
        res = (_nonlinear_sampled(design, b, opt, float(t[-1])) if opt.model == "nonlinear" and v.has_nutation
               else _sampled(design, opt, float(t[-1])))
        t = res.t
    elif opt.model == "linear" or not v.has_nutation:
        res = _linear(design, b, t, opt)
        res.model = opt.model if v.has_nutation else f"{opt.model} (a single-axis body is linear)"
    else:
        every = 0
        if design.sensor is not None and design.sensor.sampled:
            t, every = sensor_grid(t, design.sensor.sample_time)
        res = _nonlinear(design, b, t, opt, every=every)
    res.warnings = warn + res.warnings
    res.J = np.asarray(v.inertia_matrix(), float) if v.has_nutation else None
    if design.motor is not None:
        res.torque_limit = design.motor.torque_limit
    _end_at_divergence(res)
    ref = exact_reference(design, opt, analysis)
    res.reference = ref
    if res.saturation_time_s > 0:
        res.warnings.append(_saturation_note(res, motor_simulated=opt.model == "nonlinear" and v.has_nutation))
    t0 = _fit_start(ref.all_roots, list(ref.roots.values()), float(t[-1]))
    noise = fit_noise(opt)
    signals = ([("nutation", res.omega[:, 0])] if v.has_nutation else []) + \
        [(f"flex_modes.{i}", res.modal[:, i]) for i in range(res.modal.shape[1])]
    for name, x in signals:
        root = ref.roots[name]
        f = fit_mode(res.t, x, abs(root.imag), ref.others(name), t0, noise=noise, expected_rate=-root.real)
        if name == "nutation" and opt.nutation_rate == 0 and f.ok:
            f = replace(f, warning="the nutation was not excited by the initial condition (nutation rate 0): "
                        "this is the nutation excited through the flexible modes' coupling"
                        + (f"; {f.warning}" if f.warning else ""))
        sensor = getattr(design, "sensor", None)
        if (f.warning and "not exponential" in f.warning and sensor is not None and opt.model == "nonlinear"
                and (sensor.noise > 0 or sensor.quantization > 0)):
            f = replace(f, warning=f.warning + f"; the sensor's noise ({math.degrees(sensor.noise):.3g} deg) and "
                        f"quantisation ({math.degrees(sensor.quantization):.3g} deg) drive the loop, which holds "
                        "the motion at a floor instead of letting it decay")
        res.fits[name] = f
        if not f.ok:
            res.fit_failures[name] = f.warning
            res.warnings.append(f"{name}: {f.warning}")
        elif f.warning:
            res.warnings.append(f"{name} fit: {f.warning}")
    res.nutation_fit = res.fits["nutation"] if v.has_nutation and res.fits["nutation"].ok else None
    res.flex_fits = [res.fits[f"flex_modes.{i}"] if res.fits[f"flex_modes.{i}"].ok else None
                     for i in range(res.modal.shape[1])]
    return res


def _initial(design: Design, opt: SimOptions) -> tuple[float, float]:
    """Initial transverse rate (dual-spin) and modal coordinate (with flexible modes)."""
    v = design.vehicle
    wx = opt.nutation_rate if v.has_nutation else 0.0
    q0 = opt.mode_amplitude if v.flex_modes else 0.0
    return wx, q0


def _linear(design: Design, b: Batch, t: np.ndarray, opt: SimOptions) -> SimResult:
    v = design.vehicle
    A = closed_loop_matrices(b, passive=True)[0]
    Ac, Cc, Dc = controller_matrices(b)
    Cc, Dc = Cc[0], float(Dc[0])
    names = state_names(v)
    n, k, m = len(names), Cc.size, len(v.flex_modes)
    iz = names.index("theta_z")
    if not opt.controller:   # open loop: zero the feedback terms
        from .core.plant import state_matrices
        from .plant import plant_params
        Ap, _, _ = state_matrices(plant_params(v, passive=True))
        A = A.copy()
        A[:n, :] = 0.0
        A[:n, :n] = Ap
        Cc, Dc = np.zeros_like(Cc), 0.0
    # augment: transverse angles theta_x, theta_y and the rotor rate change (dual-spin only)
    na = n + k + (3 if v.has_nutation else 0)
    Aa = np.zeros((na, na))
    Aa[:n + k, :n + k] = A
    gain_row = np.zeros(n + k)            # G theta = Cc x_c + Dc theta_z = -T_z
    gain_row[iz] = Dc
    gain_row[n:] = Cc
    if v.has_nutation:
        Aa[n + k, 0] = 1.0                # theta_x' = omega_x
        Aa[n + k + 1, 1] = 1.0            # theta_y' = omega_y
        Aa[n + k + 2, :n + k] = gain_row / v.Izz_rotor   # Izz^R d(omega_s)' = -T_z
    x0 = np.zeros(na)
    wx, q0 = _initial(design, opt)
    if v.has_nutation:
        x0[0] = wx
    for i in range(m):
        x0[names.index(f"q{i}")] = q0
    dt = t[1] - t[0]
    Phi = expm(Aa * dt)
    X = np.empty((t.size, na))
    X[0] = x0
    for j in range(1, t.size):
        X[j] = Phi @ X[j - 1]
    torque = -(X[:, :n + k] @ gain_row)
    return _linear_result(v, names, t, X, torque, lambda j: X[:, n + k + j])


def _linear_result(v, names, t, X, torque, extra) -> SimResult:
    """SimResult of a linear run: plant states in ``X`` (state_names order), ``extra(j)`` the
    theta_x, theta_y and rotor-rate-change histories (j = 0, 1, 2) of a dual-spin vehicle."""
    m = len(v.flex_modes)
    iz = names.index("theta_z")
    omega = np.zeros((t.size, 3))
    if v.has_nutation:
        omega[:, 0], omega[:, 1] = X[:, 0], X[:, 1]
    omega[:, 2] = X[:, names.index("omega_z")]
    modal = np.column_stack([X[:, names.index(f"q{i}")] for i in range(m)]) if m else np.zeros((t.size, 0))
    qdot = np.column_stack([X[:, names.index(f"q{i}_dot")] for i in range(m)]) if m else np.zeros((t.size, 0))
    deltas = np.sqrt([md.effective_inertia for md in v.flex_modes])
    Hz = v.Izz_payload * omega[:, 2] + (qdot @ deltas if m else 0.0)
    if v.has_nutation:
        h = v.rotor_momentum
        rotor = v.spin_rate + extra(2)
        Hx = v.Ixx * omega[:, 0] - v.Ixz_payload * omega[:, 2] + extra(1) * h
        Hy = v.Iyy * omega[:, 1] - extra(0) * h
        Hz = Hz - v.Ixz_payload * omega[:, 0] + v.Izz_rotor * rotor
        H = np.column_stack([Hx, Hy, Hz])
    else:
        rotor = np.zeros(t.size)
        H = np.column_stack([np.zeros(t.size), np.zeros(t.size), Hz])
    return SimResult("linear", t, omega, X[:, iz], torque, rotor, modal, H, None, None,
                     steps=t.size - 1, has_nutation=v.has_nutation)


def _sampled(design: Design, opt: SimOptions, duration: float) -> SimResult:
    """The digital loop: the plant (linear, exact under the hold) between samples, the Tustin
    controller at each sample, its output held after the computation delay."""
    from .core.plant import state_matrices
    from .core.sampled import _gammas
    from .plant import plant_params
    from .sampled import check_nyquist, discrete_controller

    v, c = design.vehicle, design.controller
    smp = c.sampling
    notes = check_nyquist(v, smp)
    T, td = smp.sample_time, smp.compute_delay
    A, B, iz = state_matrices(plant_params(v, passive=True))
    names = state_names(v)
    n = A.shape[0]
    na = n + (3 if v.has_nutation else 0)
    Aa, Ba = np.zeros((na, na)), np.zeros(na)
    Aa[:n, :n], Ba[:n] = A, B
    if v.has_nutation:
        Aa[n, 0] = Aa[n + 1, 1] = 1.0          # transverse attitude angles
        Ba[n + 2] = -1.0 / v.Izz_rotor          # rotor rate change, Eq. 4
    P1, G1, _ = _gammas(Aa, Ba, td, 0.0) if td > 0 else (np.eye(na), np.zeros(na), None)
    P2, G2, _ = _gammas(Aa, Ba, T - td, 0.0)
    Gd = discrete_controller(c, smp)
    Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(x, float)) for x in (Gd.A, Gd.B, Gd.C, Gd.D))
    steps = int(math.ceil(duration / T))
    if steps > 5_000_000:
        raise ConfigError(f"{steps} samples: the duration is absurd for sample time {T:g} s", "--duration")
    X = np.zeros((steps + 1, na))
    wx, q0 = _initial(design, opt)
    if v.has_nutation:
        X[0, 0] = wx
    for i in range(len(v.flex_modes)):
        X[0, names.index(f"q{i}")] = q0
    xc = np.zeros(Ac.shape[0])
    torque = np.zeros(steps + 1)
    u_prev = 0.0
    on = 1.0 if opt.controller else 0.0
    size0 = max(float(np.max(np.abs(X[0, :n]))), 1e-300)
    end = steps
    for k in range(steps):
        y = X[k, iz]
        u = -on * float((Cc @ xc)[0] + Dc[0, 0] * y)
        xc = Ac @ xc + Bc[:, 0] * y
        x = P1 @ X[k] + G1 * u_prev if td > 0 else X[k]
        X[k + 1] = P2 @ x + G2 * u
        torque[k] = u
        u_prev = u
        if not np.max(np.abs(X[k + 1, :n])) <= DIVERGED * size0:     # an unstable loop: stop, before overflow
            end = k + 1
            notes.append(_diverged(end * T, DIVERGED))
            break
    X, torque = X[:end + 1], torque[:end + 1]
    torque[-1] = torque[-2] if end else 0.0
    t = np.arange(end + 1) * T
    r = _linear_result(v, names, t, X[:, :n], torque, lambda j: X[:, n + j])
    r.model = "linear (sampled-data controller)"
    r.warnings = notes
    return r


def damper_rows(vehicle) -> np.ndarray | None:
    """The dampers of ``vehicle`` as the core's array (:func:`damper_array`); None without one."""
    return damper_array(vehicle.dampers)


def damper_array(dampers) -> np.ndarray | None:
    """Dampers as the core's array (nd, 10): rows [body (0 payload, 1 rotor), mass, position (3),
    axis (3), stiffness, damping] (:func:`dualspin.core.nonlinear.pack`); None for none. The rigid
    inertias handed with it subtract each damper's :meth:`~dualspin.vehicle.Damper.inertia_at_rest`
    (and a rotor damper's :meth:`~dualspin.vehicle.Damper.spin_inertia` from Izz_rotor)."""
    if not dampers:
        return None
    return np.array([[1.0 if d.on_rotor else 0.0, d.mass, *d.position, *d.axis, d.stiffness, d.damping]
                     for d in dampers], dtype=np.float64)


def hardware_arguments(design: Design) -> dict:
    """The motor and sensor keyword arguments of :func:`dualspin.core.nonlinear.pack` for ``design``
    (empty for ideal parts, so that a run without ``[motor]``/``[sensor]`` is today's): the motor,
    the sensor bias, and ``sampled`` when ``simulate`` samples the sensor in the compiled loop (a
    sampled sensor under a continuous controller), so that the parameters name the compiled
    specialisation the run uses (:func:`dualspin.core.nonlinear.is_cached`)."""
    out = {}
    if design.motor is not None and not design.motor.is_ideal:
        out["motor"] = design.motor.core()
    if design.sensor is not None and design.sensor.bias != 0:
        out["sensor_bias"] = design.sensor.bias
    if design.sensor is not None and design.sensor.sampled and design.controller.sampling is None:
        out["sampled"] = True
    return out


def _nonlinear_params(design: Design, b: Batch, controller_on: bool, rate_gain: float = 0.0,
                      rate_target: float = 0.0, sensor_bias: float | None = None, pointing_loop: bool = True):
    """The core's :class:`~dualspin.core.nonlinear.Params` of ``design`` (plain floats and arrays): the
    dampers (both bodies), the motor and the sensor bias; ``rate_gain``/``rate_target`` the
    acquisition rate loop (:mod:`dualspin.scenario`); ``sensor_bias`` overrides ``sensor.bias``;
    ``pointing_loop`` False leaves the pointing controller (and its states) out altogether."""
    from .core import nonlinear as nl

    v = design.vehicle
    if pointing_loop:
        Ac, Cc, Dc = controller_matrices(b)
    else:
        Ac, Cc, Dc = np.zeros((1, 0, 0)), np.zeros((1, 0)), np.zeros(1)
    extra = hardware_arguments(design)
    if sensor_bias is not None:
        extra["sensor_bias"] = float(sensor_bias)
    if rate_gain:
        extra.update(rate_gain=float(rate_gain), rate_target=float(rate_target))
    rows = damper_rows(v)
    if rows is not None:
        extra["dampers"] = rows
    return nl.pack(np.array(v.inertia_matrix(rigid=True)), v.rotor_inertia(rigid=True),
                   np.sqrt([md.effective_inertia for md in v.flex_modes]), [md.zeta for md in v.flex_modes],
                   [md.omega for md in v.flex_modes], Ac[0], Cc[0], float(Dc[0]), 1.0 if controller_on else 0.0,
                   v.passive.rate if v.passive else 0.0, **extra)


def _nonlinear_result(model: str, t, Y, P, steps: int, notes: list, loop_input=None) -> SimResult:
    """SimResult of a nonlinear run: the states ``Y`` sliced by the parameters' state layout; the
    applied torque T_z and, where it differs (a motor, a rate loop), the commanded T_c
    (:func:`dualspin.core.nonlinear.series`; ``loop_input`` the held measurement of a sampled sensor)."""
    from .core import nonlinear as nl

    L = P.layout
    S = nl.series(Y, P, loop_input)
    damper = Y[:, L.damper_u] if L.has_damper else None
    commanded = None if np.array_equal(S[:, 5], S[:, 3]) else S[:, 5]
    return SimResult(model, t, Y[:, L.span("omega")], S[:, 4], S[:, 3], Y[:, L.rotor_rate], Y[:, L.span("q")],
                     S[:, :3], damper, None, steps=int(steps), has_nutation=True, warnings=notes,
                     commanded=commanded, momentum_body=nl._momentum(Y, P))


def _nonlinear(design: Design, b: Batch, t: np.ndarray, opt: SimOptions, controller_on: bool | None = None,
               every: int = 0) -> SimResult:
    """The nonlinear run on the grid ``t``; ``every`` > 0 samples the sensor every ``every`` output samples."""
    from .core import nonlinear as nl

    v = design.vehicle
    P = _nonlinear_params(design, b, opt.controller if controller_on is None else controller_on)
    L = P.layout
    y0 = np.zeros(L.size)
    wx, q0 = _initial(design, opt)
    y0[L.omega] = wx
    y0[L.rotor_rate] = v.spin_rate
    y0[L.span("q")] = q0
    set_inertial_frame(y0, P)
    Y, steps, ok, _, U = integrate_run(y0, t, P, opt, every=every, sensor=design.sensor if every else None)
    notes = []
    if not ok:
        t = t[:Y.shape[0]]
        msg = (f"the integrator stopped at t = {t[-1]:.4g} s after {steps} steps (the motion diverged, "
               "or --rtol/--atol are too tight for this duration); results end there")
        warnings.warn(msg, RuntimeWarning, stacklevel=3)
        notes.append(msg)
    res = _nonlinear_result("nonlinear", t, Y, P, steps, notes, U)
    res.params, res.state0 = P, y0
    return res


def _nonlinear_sampled(design: Design, b: Batch, opt: SimOptions, duration: float) -> SimResult:
    """The nonlinear vehicle with the digital loop: the sensed azimuth sampled every T, the Tustin
    controller updated, its output held on the motor after the computation delay."""
    from .core import nonlinear as nl
    from .sampled import check_nyquist, discrete_controller

    v, c = design.vehicle, design.controller
    smp = c.sampling
    notes = check_nyquist(v, smp)
    T, td = smp.sample_time, smp.compute_delay
    steps = int(math.ceil(duration / T))
    t = np.arange(steps + 1) * T
    proto = _nonlinear(design, b, t[:2], opt, controller_on=False)      # initial state and parameters
    P, y = proto.params, proto.state0
    L = P.layout
    Gd = discrete_controller(c, smp)
    Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(x, float)) for x in (Gd.A, Gd.B, Gd.C, Gd.D))
    xc = np.zeros(Ac.shape[0])
    Y = np.empty((steps + 1, y.size))
    Y[0] = y
    u_prev, total = 0.0, 0
    on = 1.0 if opt.controller else 0.0
    h0 = T / 4
    motion = lambda x: max(float(np.max(np.abs(x[L.span("omega")][:2]))), float(np.max(np.abs(x[L.span("q")]), initial=0.0)))  # noqa: E731
    size0 = max(motion(y), 1e-300)
    sn = design.sensor          # sampled at the controller's sample time: psi_m = quantize(psi + bias + noise_k)
    noise = sn.noise_samples(steps + 1) if sn is not None else None
    commanded = np.zeros(steps + 1)
    for k in range(steps):
        psi = float(nl.azimuth(y, P))
        if sn is not None:
            psi = float(sn.measure(psi, noise[k]))
        u = -on * float((Cc @ xc)[0] + Dc[0, 0] * psi)
        commanded[k] = u
        xc = Ac @ xc + Bc[:, 0] * psi
        for t0, t1, held in ((t[k], t[k] + td, u_prev), (t[k] + td, t[k + 1], u)):
            if t1 > t0:
                try:
                    seg, n_, ok, _ = nl.integrate(y, np.array([t0, t1]), P._replace(torque_held=held), opt.rtol,
                                                  opt.atol, h0, opt.max_steps)
                except np.linalg.LinAlgError:       # the state stopped being finite inside a step
                    seg, n_, ok = None, 0, False
                total += n_
                if not ok:
                    break
                y = seg[-1]
        if not ok or not np.all(np.isfinite(y)) or motion(y) > DIVERGED * size0:
            t, Y = t[:k + 1], Y[:k + 1]          # an unstable loop: the record ends at the last sample
            notes.append(_diverged(t[-1], motion(Y[-1]) / size0))
            break
        Y[k + 1] = y
        u_prev = u
    res = _nonlinear_result("nonlinear (sampled-data controller)", t, Y, P, total, notes)
    rotor = Y[:, L.rotor_rate]
    res.torque = np.zeros(t.size)
    res.torque[:-1] = -v.Izz_rotor * np.diff(rotor) / T          # mean motor torque over each sample
    res.torque[-1] = res.torque[-2] if steps else 0.0
    if design.motor is not None:          # the held command (the loop's output) beside the mean applied torque
        res.commanded = commanded[:t.size]
        res.commanded[-1] = res.commanded[-2] if t.size > 1 else 0.0
    return res


def integrate_run(y0, t, P, opt: SimOptions, stop=None, every: int = 0, sensor=None, seconds: float | None = None):
    """The nonlinear model integrated on the output grid ``t`` in segments of about ``seconds`` of wall
    time (Ctrl-C is seen between segments, the step sequence that of one call), with a
    sampled sensor (``every`` > 0: sampled at t[0], t[every], ..., :func:`~dualspin.core.nonlinear.integrate_sensed`,
    segments cut at sample instants, the noise :meth:`dualspin.hardware.Sensor.noise_samples`) and an
    optional ``stop(Y) -> bool array``: the run ends after the segment holding the first sample where it holds.

    Returns
    -------
    Y : ndarray
        The samples reached (all of ``t``, or up to the end of the stopping segment).
    steps : int
    ok : bool
        False when the integrator failed (Y ends at the last sample reached).
    j : int or None
        Index of the first sample where ``stop`` holds (None: never, or no ``stop``).
    loop_input : ndarray or None
        With a sampled sensor, the controller's held input at each sample of Y (for
        :func:`dualspin.core.nonlinear.series`); else None.
    """
    import time

    from .core import nonlinear as nl

    seconds = nl.SEGMENT_SECONDS if seconds is None else seconds
    n = t.size
    Y = np.empty((n, np.asarray(y0).size))
    Y[0] = y0
    U = np.zeros(n) if every else None
    cut = (lambda m: None) if U is None else (lambda m: U[:m])      # noqa: E731
    if stop is not None and stop(Y[:1])[0]:
        return Y[:1], 0, True, 0, cut(1)
    noise = quant = None
    if every:
        noise = np.ascontiguousarray(sensor.noise_samples((n - 1) // every + 2), dtype=np.float64)
        quant = float(sensor.quantization)
    j, k, h, steps, y = 0, 16, (t[1] - t[0]) / 4 if n > 1 else 1.0, 0, np.asarray(y0, float)
    while j < n - 1:
        hi = min(j + k, n - 1)
        if every:
            hi = min(j + max((hi - j) // every, 1) * every, n - 1)
        start = time.perf_counter()
        try:
            if every:
                m = j // every
                seg, used, ok, h, u = nl.integrate_sensed(y, t[j:hi + 1], P, opt.rtol, opt.atol, h,
                                                           opt.max_steps - steps, every,
                                                           noise[m:m + (hi - j) // every + 1], quant)
                U[j:j + u.size] = u
            else:
                seg, used, ok, h = nl.integrate(y, t[j:hi + 1], P, opt.rtol, opt.atol, h, opt.max_steps - steps)
        except np.linalg.LinAlgError:      # the state stopped being finite inside a step (a divergence)
            return Y[:j + 1], steps, False, None, cut(j + 1)
        except SystemError as e:           # Ctrl-C / SIGTERM while the compiled loop ran
            if isinstance(e.__cause__, KeyboardInterrupt):
                raise e.__cause__ from None
            raise
        took = time.perf_counter() - start
        steps += used
        Y[j + 1:j + seg.shape[0]] = seg[1:]
        if not ok:
            return Y[:j + seg.shape[0]], steps, False, None, cut(j + seg.shape[0])
        if stop is not None:
            hit = np.flatnonzero(stop(Y[j + 1:hi + 1]))
            if hit.size:
                return Y[:hi + 1], steps, True, j + 1 + int(hit[0]), cut(hi + 1)
        y, j = seg[-1], hi
        k = int(min(max(k * seconds / max(took, 1e-6), 1), 2 * k + 16))
    return Y, steps, True, None, U


def set_inertial_frame(y0: np.ndarray, P) -> None:
    """Set the attitude quaternion of the state ``y0`` (in place) to the inertial frame of a run: Z along
    the initial angular momentum, X the projection of the payload x-axis (so the azimuth starts at 0)."""
    from .core import nonlinear as nl

    L = P.layout
    y0[L.span("quaternion")] = (1.0, 0.0, 0.0, 0.0)
    Hb = nl.momentum_body(y0, P)
    z = Hb / np.linalg.norm(Hb)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    R = np.vstack([x, np.cross(z, x), z])          # body -> inertial
    y0[L.span("quaternion")] = _quaternion(R)


def _quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of a rotation matrix (body -> inertial)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])
