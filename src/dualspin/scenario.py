"""Scenarios: whole manoeuvres simulated with the nonlinear model. ``acquisition`` is the despin
acquisition (``dualspin simulate CONFIG --scenario acquisition``).

Acquisition, step by step:

1. **All-spun start.** The payload and the rotor spin together as one rigid body (rotor rate
   relative to the payload zero) about the combined body's principal axis nearest the spin axis
   (the payload z axis tilted by delta = (1/2) atan(2 Ixz / (I_T - Izz^P - Izz^R)) when
   Ixz^P != 0), at the rate Omega_0 = h / lambda that gives the nominal total angular momentum
   |H| = h = Izz^R Omega (the rotor's momentum when the payload is despun; lambda the principal
   inertia of that axis); ``acquisition.initial_nutation_rate`` is added to omega_x. Without
   Ixz^P, Omega_0 = h / (Izz^P + Izz^R). Dampers start at rest, flexible modes undisplaced.
2. **Despin.** The pointing loop is off; the motor runs the rate loop T_c = -K_r (omega_z - 0)
   (``acquisition.rate_gain``, default :meth:`dualspin.hardware.Acquisition.gain`), through the
   motor model (saturation at ``motor.torque_limit``, lag, friction).
3. **Hand-over** at the first output sample where the mean of omega_z over the last nutation period
   (2 pi / |s_o|, Eq. 12) is below ``acquisition.handover_rate`` in magnitude (the mean: a nutation
   makes omega_z oscillate about the payload's spin rate, by Ixz^P omega_x / Izz^P): the rate loop is
   switched off, the pointing loop on, its states zeroed. The azimuth reference is the
   payload azimuth at hand-over: the loop holds the attitude at which the rate loop let go (a slew
   to a target azimuth is a separate manoeuvre). The pointing error is the sensed azimuth about
   the angular momentum from that reference, wrapped to (-180, 180] deg.

Reported (:meth:`AcquisitionResult.to_dict`, the JSON of the scenario): ``despin_time_s`` (the
hand-over time), ``peak_cone_angle_deg`` (the largest nutation cone half-angle,
:func:`dualspin.simulate.cone_angle_deg`, over the whole manoeuvre), ``momentum_exchanged_n_m_s``
(the rotor's angular momentum change Izz^R (omega_s(end) - omega_s(0)), over the whole run),
``final_pointing_error_deg`` (at the end of the run) and ``momentum_drift`` (the largest
|H(t) - H(0)| / |H(0)| over the manoeuvre: the motor is internal, so H is conserved).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import Design
from .errors import ConfigError
from .hardware import Acquisition

SCENARIOS = ("acquisition",)
SETTLE_AFTER_DESPIN = 600.0     # s: the default duration's time after the estimated despin
DESPIN_MARGIN = 1.25            # the default duration allows 1.25 times the estimated despin time


LOST_DEG = 162.0     # pointing error past which the loop has lost the payload (0.9 x 180 deg)
PASSIVE_NOTE = ("[passive] adds the equivalent damping torque -sigma J_t omega_t, an external torque: the angular "
                "momentum is not conserved with it (the motor, friction, dampers and modes conserve it)")


@dataclass
class AcquisitionResult:
    """The despin acquisition: the whole record and its metrics (SI).

    Attributes
    ----------
    sim : SimResult
        The whole manoeuvre (momentum in the initial inertial frame; ``azimuth`` the payload azimuth,
        from the hand-over on relative to the reference).
    handover_index : int or None
        Sample of the hand-over (None: the payload was not despun within the run).
    initial_spin_rate : float
        Omega_0, the all-spun rate (rad/s).
    tilt : float
        Angle between the payload z axis and the all-spun principal axis (rad).
    rate_gain, handover_rate : float
        K_r (N m s/rad) and the hand-over threshold (rad/s).
    reference_azimuth : float
        The azimuth reference: the payload azimuth at hand-over in the initial inertial frame (rad).
    """

    sim: object
    handover_index: int | None
    initial_spin_rate: float
    tilt: float
    rate_gain: float
    handover_rate: float
    reference_azimuth: float | None
    Izz_rotor: float
    warnings: list = field(default_factory=list)
    passive_rate: float = 0.0      # sigma of [passive] (1/s): an external torque, so H drifts with it

    @property
    def despin_time_s(self) -> float | None:
        return None if self.handover_index is None else float(self.sim.t[self.handover_index])

    @property
    def momentum_exchanged(self) -> float:
        """Izz^R (omega_s(end) - omega_s(0)), N m s: the angular momentum the motor moved into the rotor."""
        r = self.sim.rotor_rate
        return float(self.Izz_rotor * (r[-1] - r[0]))

    @property
    def pointing_error_deg(self) -> np.ndarray | None:
        """Pointing error history from the hand-over on (deg; None before any hand-over)."""
        if self.handover_index is None:
            return None
        return np.degrees(self.sim.azimuth[self.handover_index:])

    @property
    def final_pointing_error_deg(self) -> float | None:
        e = self.pointing_error_deg
        return None if e is None else float(abs(e[-1]))

    @property
    def pointing_lost_at_s(self) -> float | None:
        """First time after the hand-over the pointing error passed 162 deg (0.9 x 180, where the sensed
        azimuth wraps): the loop lost the payload, which then slips round; None while it held it."""
        e = self.pointing_error_deg
        if e is None:
            return None
        bad = np.abs(e) > LOST_DEG
        return float(self.sim.t[self.handover_index + int(np.argmax(bad))]) if bad.any() else None

    @property
    def momentum_note(self) -> str | None:
        """Why ``momentum_drift`` is not round-off: the equivalent passive damping is an external torque
        (-sigma J_t omega_t, not momentum conserving); None without it."""
        return PASSIVE_NOTE if self.passive_rate != 0 else None

    def to_dict(self) -> dict:
        """The ``simulate --scenario acquisition --json`` object (SI, angles in degrees)."""
        s = self.sim
        return {
            "scenario": "acquisition",
            "model": s.model,
            "duration_s": float(s.t[-1]),
            "samples": int(s.t.size),
            "steps": int(s.steps),
            "despin_time_s": self.despin_time_s,
            "peak_cone_angle_deg": s.peak_cone_angle_deg,
            "final_pointing_error_deg": self.final_pointing_error_deg,
            "pointing_lost_at_s": self.pointing_lost_at_s,
            "momentum_exchanged_n_m_s": self.momentum_exchanged,
            "momentum_drift": s.momentum_drift,
            "momentum_note": self.momentum_note,
            "initial_spin_rate_rad_s": self.initial_spin_rate,
            "initial_tilt_deg": math.degrees(self.tilt),
            "rotor_rate_initial_rad_s": float(s.rotor_rate[0]),
            "rotor_rate_final_rad_s": float(s.rotor_rate[-1]),
            "rate_gain_n_m_s_rad": self.rate_gain,
            "handover_rate_rad_s": self.handover_rate,
            "final_cone_angle_deg": float(s.cone_angle_deg[-1]),
            "peak_motor_torque_n_m": s.peak_motor_torque,
            "rms_motor_torque_n_m": s.rms_motor_torque,
            "saturation_time_s": s.saturation_time_s,
            "torque_limit_n_m": s.torque_limit,
            "warnings": list(self.warnings),
        }

    def columns(self) -> dict[str, np.ndarray]:
        """Time histories as named columns (for CSV): those of the run, the cone angle and the phase."""
        out = self.sim.columns()
        out["cone_angle_deg"] = self.sim.cone_angle_deg
        phase = np.zeros(self.sim.t.size)
        if self.handover_index is not None:
            phase[self.handover_index:] = 1.0
        out["pointing_loop_on"] = phase
        return out


def all_spun_state(vehicle, nutation_rate: float = 0.0) -> tuple[np.ndarray, float, float]:
    """The all-spun initial rates: payload body rates omega (3), the rotor's inertial spin rate and the
    tilt of the spin axis from the payload z axis (step 1 of the module docstring).

    Returns
    -------
    omega : ndarray (3,)
        Omega_0 p + (nutation_rate, 0, 0), p the principal axis of J + Izz^R e_z e_z^T nearest e_z.
    rotor_rate : float
        omega_s = omega_z (the rotor turns with the payload).
    tilt : float
        arccos(p_z), rad.
    """
    J = np.asarray(vehicle.inertia_matrix(), float).copy()
    J[2, 2] += vehicle.Izz_rotor
    lam, vec = np.linalg.eigh(J)
    k = int(np.argmax(np.abs(vec[2])))
    p = vec[:, k] * np.sign(vec[2, k])
    spin = vehicle.rotor_momentum / lam[k]
    omega = spin * p + np.array([nutation_rate, 0.0, 0.0])
    return omega, float(omega[2]), float(math.acos(min(abs(p[2]), 1.0)))


def _rotate_z(q: np.ndarray, angle: float) -> np.ndarray:
    """The quaternion (body -> inertial) of the same attitude in an inertial frame turned by ``angle``
    about Z: q_z(-angle) * q."""
    c, s = math.cos(-angle / 2), math.sin(-angle / 2)
    w, x, y, z = q
    return np.array([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])


def default_duration(design: Design, acq: Acquisition, spin: float) -> float:
    """Default length of the manoeuvre (s): DESPIN_MARGIN times the despin-time estimate
    Izz^P Omega_0 / torque_limit (the payload's spin momentum removed at the full torque), plus
    SETTLE_AFTER_DESPIN for the pointing loop."""
    return DESPIN_MARGIN * design.vehicle.Izz_payload * abs(spin) / design.motor.torque_limit + SETTLE_AFTER_DESPIN


def check(design: Design, opt) -> Acquisition:
    """Validate a design and options for the acquisition; its :class:`~dualspin.hardware.Acquisition`."""
    v = design.vehicle
    if not v.has_nutation:
        raise ConfigError("the acquisition scenario needs a dual-spin vehicle (Ixx, Iyy, Izz_rotor, spin_rate)",
                          "vehicle.spin_rate")
    if design.motor is None or not design.motor.limited:
        raise ConfigError("the acquisition scenario despins the payload under the motor's torque limit: give "
                          "[motor] torque_limit", "motor.torque_limit")
    if opt.model != "nonlinear":
        raise ConfigError("the acquisition scenario is a large motion: it needs the nonlinear model", "--model")
    if design.controller.sampling is not None:
        raise ConfigError("the acquisition scenario does not simulate a digital controller yet (omit "
                          "controller.sample_time; a sampled [sensor] is simulated)", "controller.sample_time")
    if not opt.controller:
        raise ConfigError("the acquisition scenario hands over to the pointing loop: --open-loop does not apply",
                          "--open-loop")
    return design.acquisition or Acquisition()


def acquire(design: Design, opt=None) -> AcquisitionResult:
    """Simulate the despin acquisition of ``design`` (module docstring).

    Parameters
    ----------
    design : Design
        A dual-spin vehicle with a ``[motor]`` ``torque_limit``; ``[acquisition]`` optional.
    opt : SimOptions, optional
        ``duration`` (default :func:`default_duration`), tolerances and ``samples_per_period``;
        ``model`` must be ``"nonlinear"``; ``nutation_rate`` is not used (the initial nutation is
        ``acquisition.initial_nutation_rate``).

    Returns
    -------
    AcquisitionResult

    Raises
    ------
    ConfigError
        No torque limit (naming ``motor.torque_limit``), a single-axis body, the linear model, a
        digital controller.
    """
    from .core import nonlinear as nl
    from .params import one_point
    from .simulate import SimOptions, _nonlinear_params, _nonlinear_result, integrate_run, set_inertial_frame

    opt = opt or SimOptions()
    opt.validate()
    acq = check(design, opt)
    v = design.vehicle
    omega0, ws0, tilt = all_spun_state(v, acq.initial_nutation_rate)
    K = acq.gain(v.Izz_payload, abs(v.s_o))
    duration = opt.duration if opt.duration is not None else default_duration(design, acq, omega0[2])
    b = one_point(v, design.controller)
    # the despin runs without the pointing controller's states (it is off, its states stay zero; kept
    # in, they would integrate the spinning azimuth, whose 2 pi wraps are jumps in their derivative)
    P1 = _nonlinear_params(design, b, False, rate_gain=K, rate_target=0.0, sensor_bias=0.0, pointing_loop=False)
    P2 = _nonlinear_params(design, b, True)
    L, L2 = P1.layout, P2.layout
    # output grid: the fastest of nutation, the all-spun payload spin, flexible modes and dampers
    freqs = [abs(v.s_o), float(np.linalg.norm(omega0))] + [m.omega / math.sqrt(1 - rho)
                                                          for m, rho in zip(v.flex_modes, v.rhos)]
    freqs += [d.frequency for d in (getattr(v, "dampers", None) or ((v.damper,) if v.damper else ()))]
    dt = 2 * math.pi / max(freqs) / opt.samples_per_period
    sensor = design.sensor
    every = 0
    if sensor is not None and sensor.sampled:
        every = max(int(math.ceil(sensor.sample_time / dt - 1e-9)), 1)
        dt = sensor.sample_time / every
    n = int(math.ceil(duration / dt - 1e-9))
    if n > 20_000_000:
        raise ConfigError(f"{n} output samples: the duration is absurd for this vehicle's frequencies", "--duration")
    t = np.arange(n + 1) * dt
    y0 = np.zeros(L.size)
    y0[L.span("omega")] = omega0
    y0[L.rotor_rate] = ws0
    set_inertial_frame(y0, P1)
    notes = []
    # 1. despin under the rate loop, until the payload's mean spin rate over one nutation period is
    #    below handover_rate (the mean: the nutation makes omega_z oscillate about it)
    iz = L.omega + 2
    window = max(int(round(2 * math.pi / abs(v.s_o) / dt)), 1)
    Y1, steps1, ok, j, _ = integrate_run(y0, t, P1, opt, stop=_MeanBelow(iz, window, acq.handover_rate))
    if not ok:
        notes.append(f"the integrator stopped at t = {t[Y1.shape[0] - 1]:.4g} s during the despin; results end there")
    if j is None:
        res = _nonlinear_result("nonlinear (acquisition)", t[:Y1.shape[0]], Y1, P1, steps1, notes)
        if ok:
            notes.append(f"the payload was not despun within {t[-1]:.4g} s (its mean spin rate stayed above "
                         f"acquisition.handover_rate = {acq.handover_rate:.4g} rad/s; omega_z = {Y1[-1, iz]:.4g} "
                         "rad/s at the end): no hand-over; a longer --duration or a larger motor.torque_limit")
        ref = None
        steps = steps1
    else:
        # 2. hand-over: pointing loop on, its states zeroed, the inertial frame turned to the reference
        ref = float(nl.azimuth(Y1[j], P1))
        y = _with_layout(Y1[j], L, L2)          # the pointing controller's states enter, zero
        y[L2.span("quaternion")] = _rotate_z(y[L2.span("quaternion")], ref)
        Y2, steps2, ok2, _, U2 = integrate_run(y, t[j:], P2, opt, every=every, sensor=sensor)
        if not ok2:
            lost = np.max(np.abs(nl.series(Y2[-200:], P2)[:, 4])) > 0.9 * math.pi      # the last samples' azimuth
            notes.append(f"the integrator stopped at t = {t[j + Y2.shape[0] - 1]:.4g} s after the hand-over; "
                         "results end there" + (": the pointing loop lost the azimuth (the error reached 180 deg, "
                                                "where the sensed azimuth wraps): the motor cannot hold the payload "
                                                "against this nutation at motor.torque_limit" if lost else ""))
        r1 = _nonlinear_result("nonlinear (acquisition)", t[:j + 1], Y1[:j + 1], P1, steps1, [])
        r2 = _nonlinear_result("nonlinear (acquisition)", t[j:j + Y2.shape[0]], Y2, P2, steps2, [], U2)
        c, s_ = math.cos(ref), math.sin(ref)
        Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])   # new inertial frame -> initial
        r2.momentum = r2.momentum @ Rz.T
        res = _join(r1, r2)
        res.steps = steps1 + steps2
        res.warnings = notes
        steps = res.steps
    res.J = np.asarray(v.inertia_matrix(), float)
    res.torque_limit = design.motor.torque_limit
    res.steps = steps
    if res.saturation_time_s > 0 and j is not None and j + 1 < res.t.size:
        after = res.commanded_torque[j + 1:]
        if np.any(np.abs(after) > res.torque_limit):
            notes.append("the pointing loop saturated the motor after the hand-over: its decay there is the "
                         "simulation's, not the linear theory's")
    out = AcquisitionResult(res, j, float(np.linalg.norm(omega0 - np.array([acq.initial_nutation_rate, 0, 0]))),
                            tilt, K, acq.handover_rate, ref, v.Izz_rotor, notes,
                            v.passive.rate if v.passive else 0.0)
    lost = out.pointing_lost_at_s
    if lost is not None and not any("lost the azimuth" in n for n in notes):
        notes.append(f"the pointing loop lost the payload at t = {lost:.4g} s (the pointing error passed "
                     f"{LOST_DEG:g} deg; the payload then slips round and the final pointing error means "
                     "nothing): the motor cannot hold it against this nutation at motor.torque_limit")
    return out


class _MeanBelow:
    """The hand-over test of :func:`integrate_run`'s ``stop``, called on consecutive blocks of samples:
    True where the mean of column ``i`` over the last ``window`` samples (a whole window seen) has
    magnitude below ``threshold``."""

    def __init__(self, i: int, window: int, threshold: float):
        self.i, self.window, self.threshold = i, window, threshold
        self.tail = np.zeros(0)

    def __call__(self, Y) -> np.ndarray:
        x = np.concatenate([self.tail, Y[:, self.i]])
        c = np.concatenate([[0.0], np.cumsum(x)])
        w = self.window
        out = np.zeros(Y.shape[0], dtype=bool)
        k = np.arange(len(self.tail), x.size)               # the new samples' indices in x
        full = k >= w - 1
        mean = (c[k[full] + 1] - c[k[full] + 1 - w]) / w
        out[full] = np.abs(mean) < self.threshold
        self.tail = x[-(w - 1):] if w > 1 else np.zeros(0)
        return out


def _with_layout(y, L_from, L_to) -> np.ndarray:
    """The state ``y`` of layout ``L_from`` in layout ``L_to``: each named block copied, the blocks
    ``L_from`` lacks (the pointing controller's states) zero."""
    out = np.zeros(L_to.size)
    for block in ("quaternion", "omega", "rotor_rate", "q", "qdot", "controller", "dampers", "rotor_angle",
                  "motor_torque"):
        src, dst = L_from.span(block), L_to.span(block)
        n = min(src.stop - src.start, dst.stop - dst.start)
        out[dst.start:dst.start + n] = y[src.start:src.start + n]
    return out


def _join(a, b):
    """One SimResult of two consecutive runs sharing their joint sample (b starts where a ends)."""
    out = a
    out.commanded = np.concatenate([a.commanded_torque[:-1], b.commanded_torque])
    for name in ("t", "omega", "azimuth", "torque", "rotor_rate", "modal", "momentum", "damper", "momentum_body"):
        x, y = getattr(a, name), getattr(b, name)
        if x is not None and y is not None:
            setattr(out, name, np.concatenate([x[:-1], y]))
    return out
