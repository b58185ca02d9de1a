"""Closed forms of the despin-loop / mode interaction (Slafer & Marbach 1975, Eqs. 13-25).

Pure, vectorised numpy: every function broadcasts over arrays; angles in
radians, rates in rad/s, times in s. The same formulas serve the nutation
mode (r, omega_n, A, phi) and a flexible mode (rho, omega_f, K, alpha), Eq. (25).

Sign convention: a positive time constant is a decaying (stable) mode.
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
    """The corrected first-order time constant (paper-notes, from Eq. 11):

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

    Iterating s <- frozen_loop_root(r, omega, H(s)) from s_o converges to the
    exact closed-loop root when H is smooth near s_o (paper-notes).
    """
    H = np.asarray(H, complex)
    return 1j * np.asarray(omega, float) * np.sqrt((1.0 + H) / (1.0 + H - np.asarray(coupling, float)))
