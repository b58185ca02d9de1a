"""Closed forms of the despin-loop / mode interaction (Slafer & Marbach 1975, Eqs. 13-25).

Pure, vectorised numpy: every function broadcasts over arrays; angles in
radians, rates in rad/s, times in s. The same formulas serve the nutation
mode (r, omega_n, A, phi) and a flexible mode (rho, omega_f, K, alpha), Eq. (25).

Sign convention: a positive time constant is a decaying (stable) mode.

:func:`energy_sink` is the classical energy-sink estimate of a payload damper's
nutation decay, combined with the loop's tau_dcs by Eq. (20).
"""

from __future__ import annotations

import numpy as np


def open_loop_root(coupling, omega):
    """s_o = j omega / sqrt(1 - r) (Eq. 12; for a mode, j omega_f / sqrt(1 - rho))."""
    return 1j * np.asarray(omega, float) / np.sqrt(1.0 - np.asarray(coupling, float))


def gain_bar(A, coupling):
    """A-bar = A / (1 - r) (Eq. 16; K-bar = K / (1 - rho) of Eq. 25)."""
    return np.asarray(A, float) / (1.0 - np.asarray(coupling, float))


def m_function(A_bar, phi):
    """M(A-bar, phi) = (1 + A-bar^2 + 2 A-bar cos phi) / (A-bar sin phi)   (Eq. 17).

    Negative (stabilising) exactly when sin phi < 0, i.e. phi in the third
    or fourth quadrant. M(A, phi) = M(1/A, phi); for fixed phi, |M| is least
    at A-bar = 1, where it equals 2 |cot(phi/2)|.
    """
    A_bar = np.asarray(A_bar, float)
    phi = np.asarray(phi, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (1.0 + A_bar**2 + 2.0 * A_bar * np.cos(phi)) / (A_bar * np.sin(phi))


def m_from_loop(H, coupling):
    """M of Eq. (17) straight from the complex loop value H(s_o) = A e^{j phi}:

        M = |1 + H-bar|^2 / Im(H-bar),   H-bar = H / (1 - r)

    the same as :func:`m_function` (1 + A^2 + 2 A cos phi = |1 + A e^{j phi}|^2)
    without trigonometric functions.
    """
    Hb = np.asarray(H, complex) / (1.0 - np.asarray(coupling, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return ((1.0 + Hb.real) ** 2 + Hb.imag**2) / Hb.imag


def tau_published(coupling, omega, A, phi):
    """The paper's time constant as printed, Eqs. (15)/(16):

        tau_dcs = -2 (1 - r)^{3/2} M(A-bar, phi) / (r omega_n)

    (Eq. 25 for a flexible mode with rho, omega_f, K, alpha). Low by a factor
    (1 - r) against the consistent first-order result, see :func:`tau_corrected`.
    """
    return tau_published_from_m(coupling, omega, m_function(gain_bar(A, coupling), phi))


def tau_corrected(coupling, omega, A, phi):
    """The corrected first-order time constant (docs/theory.md, from Eq. 11):

        tau_1 = -2 (1 - r)^{1/2} M(A-bar, phi) / (r omega_n) = -2 M / (r |s_o|)

    i.e. -1/Re(delta s) with delta s from :func:`root_shift`.
    """
    return tau_corrected_from_m(coupling, omega, m_function(gain_bar(A, coupling), phi))


def tau_published_from_m(coupling, omega, M):
    """Eq. (16) given M: -2 (1 - r)^{3/2} M / (r omega)."""
    r = np.asarray(coupling, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -2.0 * (1.0 - r) ** 1.5 * np.asarray(M, float) / (r * np.asarray(omega, float))


def tau_corrected_from_m(coupling, omega, M):
    """The corrected form given M: -2 (1 - r)^{1/2} M / (r omega)."""
    r = np.asarray(coupling, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -2.0 * np.sqrt(1.0 - r) * np.asarray(M, float) / (r * np.asarray(omega, float))


def root_shift(coupling, omega, H):
    """First-order root perturbation delta s = -r s_o H / [2 (1 - r + H)]  (Eq. 13 corrected).

    Linearising Eq. (11) about s_o; H = H(s_o) (Eq. 14). The printed Eq. (13)
    drops a factor (1 - r).
    """
    r = np.asarray(coupling, float)
    so = open_loop_root(r, omega)
    H = np.asarray(H, complex)
    return -r * so * H / (2.0 * (1.0 - r + H))


def tau_high_gain(coupling, omega, A_bar, phi):
    """Eq. (18), A-bar >> 1:  tau ~ -2 (1 - r)^{3/2} / (r omega_n) * A-bar / sin phi."""
    r = np.asarray(coupling, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -2.0 * (1.0 - r) ** 1.5 / (r * omega) * np.asarray(A_bar) / np.sin(phi)


def tau_low_gain(coupling, omega, A_bar, phi):
    """Eq. (19), A-bar << 1:  tau ~ -2 (1 - r)^{3/2} / (r omega_n) * 1 / (A-bar sin phi)."""
    r = np.asarray(coupling, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -2.0 * (1.0 - r) ** 1.5 / (r * omega) / (np.asarray(A_bar) * np.sin(phi))


def phase_stabilizes(phi):
    """Stability rule of Eq. (17): the interaction damps iff 180 deg < phi < 360 deg (phi in rad).

    (The OCR's "<= 0" should read tau > 0.) Mass properties set the strength,
    never the sign.
    """
    return np.sin(np.asarray(phi, float)) < 0.0


def tau_net(tau_dcs, tau_passive):
    """Net time constant with passive damping, Eqs. (20)/(21): 1/tau_net = 1/tau_dcs + 1/tau_passive.

    Valid for omega_n tau >> 1 (Eq. 22). Infinite inputs mean "no damping from
    that source"; a zero net rate returns inf.
    """
    with np.errstate(divide="ignore"):
        rate = 1.0 / np.asarray(tau_dcs, float) + 1.0 / np.asarray(tau_passive, float)
        return 1.0 / rate


def gyrostat_stable(tau_dcs, tau_passive):
    """Gyrostat condition, Eq. (23): |1/tau_dcs| > |1/tau_passive| with tau_dcs > 0.

    For a dedamper (tau_passive < 0) the active damping must dominate, i.e.
    tau_net > 0. For tau_passive > 0 it reduces to tau_net > 0.
    """
    return np.asarray(tau_net(tau_dcs, tau_passive)) > 0


def structural_tau(coupling, omega, zeta):
    """Open-loop decay time constant of a damped flexible mode, (1 - rho) / (zeta omega_f).

    The root of (1 - rho) s^2 + 2 zeta omega_f s + omega_f^2 has real part
    -zeta omega_f / (1 - rho). Infinite for zeta = 0. Combined with the
    interaction by Eq. (20), like a passive damper (Sec. IV).
    """
    with np.errstate(divide="ignore", over="ignore"):
        return (1.0 - np.asarray(coupling, float)) / (np.asarray(zeta, float) * np.asarray(omega, float))


def damping_ratio(tau, omega):
    """xi = 1 / (tau omega), the paper's damping ratio (Sec. III)."""
    with np.errstate(divide="ignore"):
        return 1.0 / (np.asarray(tau, float) * np.asarray(omega, float))


def frozen_loop_root(coupling, omega, H):
    """Exact root of Eq. (11) if H is held fixed: s = j omega sqrt((1 + H) / (1 + H - r)).

    Eq. (11) reads s^2 (1 - r/(1 + H)) + omega^2 = 0; with H constant it is a quadratic in s.
    Iterating s <- frozen_loop_root(r, omega, H(s)) from s_o converges to the exact closed-loop
    root when H is smooth near s_o (a fixed-point check of the exact solver).
    """
    H = np.asarray(H, complex)
    return 1j * np.asarray(omega, float) * np.sqrt((1.0 + H) / (1.0 + H - np.asarray(coupling, float)))


# --- payload dampers: the energy-sink estimate ---------------------------------------------------

def damper_admittance(omega_d2, rate, lam):
    """w_d(j lam) = omega_d^2 - lam^2 + j (c/m) lam, the damper's characteristic polynomial
    s^2 + (c/m) s + k/m on the non-rotating payload at s = j lam ((rad/s)^2)."""
    lam = np.asarray(lam, float)
    return np.asarray(omega_d2, float) - lam * lam + 1j * np.asarray(rate, float) * lam


def energy_sink(Ixx, Iyy, Izz, Ixz, h, d, omega_d2, rate, H=0.0):
    """Energy-sink estimate of the nutation decay that payload dampers add: rate and validity.

    The classical energy-sink argument (Thomson & Reiter 1960, "Attitude drift of space vehicles";
    Likins 1967, "Attitude stability criteria for dual-spin spacecraft"; Hughes 1986, *Spacecraft
    Attitude Dynamics*, ch. 8): hold the nutation at its undamped motion, drive each damper with
    it, and drain the damper's mean dissipated power from the nutation energy.

    1. Free nutation at the open-loop root s_o = j lam, lam = omega_n / sqrt(1 - r) (Eqs. 5, 12),
       phasor amplitude omega_x. Eq. (2) gives omega_y = h omega_x / (Iyy s_o) = -j beta omega_x
       with beta = h / (Iyy lam); Eq. (3) with T_z = -G theta_z gives
       omega_z = Ixz omega_x / (Izz (1 + H)), H = H(s_o) of Eq. (14) (H = 0: loop open, Eq. 8).
    2. The damper (mass m at rest point b, axis n, spring k, dashpot c) obeys, linearised on the
       despun (non-rotating) payload, m u'' + c u' + k u = -g . omega' with g = m (b x n). With
       d = g / sqrt(m) and v = sqrt(m) u: v = -s (d . omega) / w_d(s), w_d = s^2 + (c/m) s + k/m.
    3. Mean dissipated power c <u'^2> = (1/2)(c/m) lam^4 |gamma|^2 |omega_x|^2 / |w_d(j lam)|^2,
       gamma = d_x + d_z Ixz / (Izz (1 + H)) - j beta d_y (kg^(1/2) m).
    4. Nutation energy (kinetic, time-averaged, loop open): E = (1/2) Ixx (1 - r) |omega_x|^2
       (using beta^2 Iyy = Ixx (1 - r) at s_o). The amplitude decays at P / (2 E)::

           1 / tau_sink = sum_j (c_j/m_j) lam^4 |gamma_j|^2 / (2 Ixx (1 - r) |w_dj(j lam)|^2)

    With the loop open (H = 0) this is exactly the first-order root shift of the coupled linear
    model in the damper coupling. Combine it with the loop's tau_dcs and the passive damping by
    Eq. (20): 1/tau_net = 1/tau_dcs + 1/tau_sink + 1/tau_passive.

    Parameters
    ----------
    Ixx, Iyy, Izz, Ixz : array_like
        Vehicle inertias including the dampers' mass at rest (kg m^2); Izz, Ixz of the payload.
    h : array_like
        Rotor momentum Izz^R omega_so (N m s).
    d : array_like, shape (n_dampers, 3, ...)
        sqrt(m_j) (b_j x n_j), kg^(1/2) m (:attr:`dualspin.core.plant.PlantParams.damper_coupling`).
    omega_d2, rate : array_like, shape (n_dampers, ...)
        k_j / m_j ((rad/s)^2) and c_j / m_j (1/s).
    H : array_like, complex
        Composite loop at the nutation root, H(s_o) (Eq. 14); 0 for the loop open.

    Returns
    -------
    rate_sink : ndarray
        1 / tau_sink in 1/s: never negative (a damper on the despun payload only dissipates).
    coupling : ndarray
        q = max_j lam^4 |gamma_j|^2 / (Ixx (1 - r) |w_dj(j lam)|^2), dimensionless, so that
        1/tau_sink = sum_j (c_j/m_j) q_j / 2. The estimate holds for q << 1: the damper's
        reaction hardly moves the nutation root (|delta s| / the distance to the damper's own
        root ~ q), and the nutation decays slowly against the damper's own transient (rate
        (c/m)/2). Near resonance with light damping q grows past 1: the nutation and damper
        roots hybridise and the estimate overstates the decay (then only the exact root holds).

    Notes
    -----
    The sign is always "stabilising": with the loop open no payload damper destabilises the
    despun vehicle's nutation (the quadratic energy of the linear model is positive definite, the
    gyroscopic terms do no work, the dashpot only dissipates). With the loop on, the estimate
    leaves out the work the loop does through the damper's spin-axis coupling g_z: such a damper
    changes the loop's phase at the nutation frequency (like a flexible mode of the despin axis),
    an effect of the same order as the g_z part of gamma, which can even lower the net nutation
    damping. The exact root of :mod:`dualspin.core.solve` includes it; for g_z = 0 the estimate
    and the exact contribution agree to O(q, r).
    """
    Ixx, Iyy, Izz, Ixz, h = (np.asarray(x, float) for x in (Ixx, Iyy, Izz, Ixz, h))
    d = np.asarray(d, float)
    r = Ixz**2 / (Izz * Ixx)
    lam = h / np.sqrt(Ixx * Iyy * (1.0 - r))
    beta = h / (Iyy * lam)
    H = np.asarray(H, complex)
    gamma = d[:, 0] + d[:, 2] * Ixz / (Izz * (1.0 + H)) - 1j * beta * d[:, 1]
    wd = damper_admittance(omega_d2, rate, lam)
    with np.errstate(divide="ignore", invalid="ignore"):      # undamped and exactly tuned: q = inf
        q = lam**4 * np.abs(gamma) ** 2 / (Ixx * (1.0 - r) * np.abs(wd) ** 2)
        rate_sink = np.sum(np.where(np.asarray(rate) == 0, 0.0, 0.5 * np.asarray(rate, float) * q), axis=0)
    return rate_sink, np.max(q, axis=0)


def energy_sink_tau(rate_sink):
    """tau_sink = 1 / rate of :func:`energy_sink` (s; inf without dissipation)."""
    with np.errstate(divide="ignore"):
        return 1.0 / np.asarray(rate_sink, float)
