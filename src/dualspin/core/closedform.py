"""Closed forms of the despin-loop / mode interaction (Slafer & Marbach 1975, Eqs. 13-25).

Pure, vectorised numpy: every function broadcasts over arrays; angles in
radians, rates in rad/s, times in s. The same formulas serve the nutation
mode (r, omega_n, A, phi) and a flexible mode (rho, omega_f, K, alpha), Eq. (25).

Sign convention: a positive time constant is a decaying (stable) mode.

:func:`energy_sink` is the energy-sink estimate of the nutation decay that dampers on either body
add (Likins 1967; :func:`energy_sink_terms`), combined with the loop's tau_dcs by Eq. (20).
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
    return tau_gain_limits(coupling, omega, A_bar, phi)[0]


def tau_low_gain(coupling, omega, A_bar, phi):
    """Eq. (19), A-bar << 1:  tau ~ -2 (1 - r)^{3/2} / (r omega_n) * 1 / (A-bar sin phi)."""
    return tau_gain_limits(coupling, omega, A_bar, phi)[1]


def tau_gain_limits(coupling, omega, A_bar, phi):
    """Eqs. (18) and (19) together, sharing -2 (1 - r)^{3/2} / (r omega_n) and sin phi:
    (tau at A-bar >> 1, tau at A-bar << 1)."""
    r = np.asarray(coupling, float)
    A_bar = np.asarray(A_bar)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = -2.0 * (1.0 - r) ** 1.5 / (r * omega)
        sin_phi = np.sin(phi)
        return k * A_bar / sin_phi, k / (A_bar * sin_phi)


def loop_phase(H):
    """The loop phase phi of H = A e^{j phi} (Eq. 17's angle) in [0, 2 pi): ``numpy.mod(numpy.angle(H),
    2 pi)`` to the bit (0 for -0), without its division; an array, or a 0-d array for a scalar H."""
    phi = np.array(np.angle(H), float, copy=None)
    np.add(phi, 2 * np.pi, out=phi, where=phi < 0)
    phi += 0.0
    return phi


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


def _nutation(Ixx, Iyy, Izz, Ixz, h):
    """(r, lam, beta) of the undamped loop-open nutation: r = Ixz^2/(Izz Ixx), lam = omega_n/sqrt(1 - r)
    (Eqs. 5, 12) and beta = h/(Iyy lam), omega_y = -j beta omega_x."""
    r = Ixz**2 / (Izz * Ixx)
    lam = h / np.sqrt(Ixx * Iyy * (1.0 - r))
    return r, lam, h / (Iyy * lam)


def energy_sink_terms(Ixx, Iyy, Izz, Ixz, h, d=None, omega_d2=None, rate=None, H=0.0, *, spin=None,
                      rotor_mass=None, rotor_position=None, rotor_axis=None, rotor_stiffness=None,
                      rotor_damping=None):
    """Energy-sink estimate of each damper's contribution to the nutation decay, on either body.

    The energy-sink criterion of a dual-spin vehicle with dampers on both bodies (Likins 1967,
    "Attitude stability criteria for dual-spin spacecraft", J. Spacecraft Rockets 4(12), 1638-1643;
    Hughes 1986, *Spacecraft Attitude Dynamics*, ch. 7-8; the single-body argument of Thomson &
    Reiter 1960): hold the nutation at its undamped, loop-open motion, drive every damper with it as
    seen in its own body, and drain each damper's mean dissipated power D_j, weighted by
    lambda_P / lambda_body, from the nutation energy E measured in the despun payload (whose frame
    does not rotate in the nominal motion, so lambda_P is also the inertial nutation frequency)::

        1 / tau_sink = [ sum_payload D_j + sum_rotor sum_k (lambda_P / lambda_Rk) D_jk ] / (2 E)

    so that the nutation decays iff sum_i D_i / lambda_i > 0 (Likins' form): a sink on the despun
    payload (lambda_P > 0) always damps; a sink on the rotor, which sees the nutation at
    lambda_R = lambda_P - Omega (Omega the rotor's relative spin rate), damps on an oblate vehicle
    (Izz^R > I_T, lambda_R > 0) and drives nutation on a prolate one (lambda_R < 0).

    Derivation for this vehicle (first order in the damper masses; payload Ixx != Iyy and Ixz allowed):

    1. Free nutation at s_o = j lam, lam = omega_n/sqrt(1 - r) (Eqs. 5, 12), payload frame:
       omega_x = Re(W e^{j lam t}), omega_y = Re(-j beta W e^{j lam t}), beta = h/(Iyy lam); Eq. (3)
       with T_z = -G theta_z: omega_z = Ixz omega_x/(Izz (1 + H)), H = H(s_o) (Eq. 14; 0 loop open).
       Time-averaged energy (loop open) E = (1/2) Ixx (1 - r) |W|^2 (beta^2 Iyy = Ixx (1 - r)).
    2. Payload damper (mass m at rest point b, axis n, spring k, dashpot c), on the non-rotating
       payload: m u'' + c u' + k u = -g . omega', g = m (b x n); with d = g/sqrt(m), v = sqrt(m) u:
       v = -s (d . omega)/w_d(s), w_d = s^2 + (c/m) s + k/m, and
       D = (1/2)(c/m) lam^4 |gamma|^2 |W|^2 / |w_d(j lam)|^2, gamma = d_x + d_z Ixz/(Izz (1 + H)) - j beta d_y.
       lambda_body = lambda_P: weight 1 (the classical payload energy sink).
    3. Rotor damper (rest point b in the plane z = 0, axis n = n_t t_hat + n_z e_z without radial part,
       t_hat = e_z x b/|b|). In the rotor frame (angle Omega t) the transverse rates are
       zeta_R = e^{-j Omega t} (omega_x + j omega_y): the elliptical nutation splits into two circular
       components, Z_+ = W (1 + beta)/2 at nu_+ = lam - Omega and Z_- = W* (1 - beta)/2 at
       nu_- = -(lam + Omega) (lambda_P of each: +lam and -lam; for an axisymmetric payload beta = 1
       and only nu_+ = lambda_R remains). The linearised rotor damper
       (:func:`dualspin.core.plant.periodic_matrices`) is time-invariant in the rotor frame,
       m u'' + c u' + (k - m Omega^2 n_t^2) u = m |b| n_z (eta' - Omega xi), (xi, eta) = zeta_R along
       (b_hat, t_hat): at nu its forcing is m |b| n_z (nu - Omega) Z, its response
       U = |b| n_z (nu - Omega) Z / w_R(j nu), w_R = s^2 + (c/m) s + (k - m Omega^2 n_t^2)/m, and
       D_k = (1/2) c nu^2 |U|^2. The work its reaction m |b| n_z t_hat (u'' + Omega^2 u) does on the
       payload-frame nutation is exactly (nu + Omega)/nu D_k = (lambda_P,k / lambda_R,k) D_k (the
       frequency-conversion weighting of Likins' criterion, here derived, not assumed), which is why
       the weight is a ratio of frequencies and can be negative. The tangential part n_t couples the
       damper only to the rotor's spin acceleration (motor torque), which does not reach the nutation
       at first order: it only softens the spring.
    4. Each rate is the damper's power over 2E; the sum is the first-order root shift of the loop-open
       linear model in the damper masses (exact Floquet exponent, :mod:`dualspin.core.floquet`, for
       the rotor), with an error of the order of ``coupling``.

    Parameters
    ----------
    Ixx, Iyy, Izz, Ixz : array_like
        Vehicle inertias including the dampers' mass at rest (kg m^2); Izz, Ixz of the payload.
    h : array_like
        Rotor momentum Izz^R omega_so (N m s).
    d : array_like, shape (n_dampers, 3, ...), optional
        Payload dampers' sqrt(m_j) (b_j x n_j), kg^(1/2) m
        (:attr:`dualspin.core.plant.PlantParams.damper_coupling`); None: no payload damper.
    omega_d2, rate : array_like, shape (n_dampers, ...)
        Payload dampers' k_j / m_j ((rad/s)^2) and c_j / m_j (1/s).
    H : array_like, complex
        Composite loop at the nutation root, H(s_o) (Eq. 14); 0 for the loop open. It enters the
        payload dampers only (omega_z); the rotor dampers do not see omega_z.
    spin : array_like
        Omega, the rotor's spin rate relative to the payload (rad/s); needed with rotor dampers.
    rotor_mass, rotor_stiffness, rotor_damping : array_like, shape (n_rotor, ...), optional
        Rotor dampers' m (kg), k (N/m), c (N s/m); None: no rotor damper.
    rotor_position, rotor_axis : array_like, shape (n_rotor, 3, ...)
        Rotor dampers' rest point b (m, z = 0) and unit axis n (n . b = 0), rotor frame.

    Returns
    -------
    payload_rate, payload_q : ndarray, shape (n_dampers, ...)
        Each payload damper's 1/tau (1/s, >= 0) and validity parameter
        q_j = lam^4 |gamma_j|^2 / (Ixx (1 - r) |w_dj(j lam)|^2) (1/tau_j = (c_j/m_j) q_j / 2).
    rotor_rate, rotor_q : ndarray, shape (n_rotor, ...)
        Each rotor damper's signed 1/tau (1/s; negative: it drives nutation) and validity parameter
        q_j = max_k m |lam_Pk nu_k| |U_k/W|^2 / (Ixx (1 - r)) (1/tau_j = (c_j/m_j) sum_k +-q_jk / 2).
        The estimate holds for q << 1 (the damper's reaction hardly moves the nutation root).
    """
    Ixx, Iyy, Izz, Ixz, h = (np.asarray(x, float) for x in (Ixx, Iyy, Izz, Ixz, h))
    r, lam, beta = _nutation(Ixx, Iyy, Izz, Ixz, h)
    E2 = Ixx * (1.0 - r)                                          # 2 E / |W|^2
    shape = np.shape(lam)
    if d is not None and np.shape(d)[0]:
        d = np.asarray(d, float)
        gamma = d[:, 0] + d[:, 2] * Ixz / (Izz * (1.0 + np.asarray(H, complex))) - 1j * beta * d[:, 1]
        wd = damper_admittance(omega_d2, rate, lam)
        with np.errstate(divide="ignore", invalid="ignore"):      # undamped and exactly tuned: q = inf
            q = lam**4 * np.abs(gamma) ** 2 / (E2 * np.abs(wd) ** 2)
            prate = np.where(np.asarray(rate) == 0, 0.0, 0.5 * np.asarray(rate, float) * q)
    else:
        q = prate = np.zeros((0,) + shape)
    if rotor_mass is not None and np.shape(rotor_mass)[0]:
        m, k_, c_ = (np.asarray(x, float) for x in (rotor_mass, rotor_stiffness, rotor_damping))
        b, n = np.asarray(rotor_position, float), np.asarray(rotor_axis, float)
        W = np.asarray(spin, float)
        bsize = np.sqrt(np.sum(b * b, axis=1))
        nz, nt2 = n[:, 2], n[:, 0] ** 2 + n[:, 1] ** 2
        keff = (k_ - m * W**2 * nt2) / m
        rrate = np.zeros(np.broadcast_shapes(m.shape, (1,) + shape))
        rq = np.zeros_like(rrate)
        for amp, nu, lamP in ((0.5 * (1.0 + beta), lam - W, lam), (0.5 * np.abs(1.0 - beta), -(lam + W), -lam)):
            wR = keff - nu**2 + 1j * (c_ / m) * nu
            with np.errstate(divide="ignore", invalid="ignore"):
                U2 = (bsize * nz * (nu - W) * amp) ** 2 / np.abs(wR) ** 2        # |U/W|^2
                qk = m * np.abs(lamP * nu) * U2 / E2
                # (lamP/nu) D_k / (2E) without dividing by nu: (c/2) lamP nu |U/W|^2 / E2
                rk = np.where((c_ == 0) | (U2 == 0), 0.0, 0.5 * c_ * lamP * nu * U2 / E2)
            rrate = rrate + rk
            rq = np.maximum(rq, qk)
    else:
        rrate = rq = np.zeros((0,) + shape)
    return prate, q, rrate, rq


def energy_sink(Ixx, Iyy, Izz, Ixz, h, d=None, omega_d2=None, rate=None, H=0.0, **rotor):
    """Energy-sink estimate of the nutation decay that dampers add (either body): rate and validity.

    The sum over the dampers of :func:`energy_sink_terms` (its docstring has the criterion, the
    citation and the derivation); ``rotor`` its keyword arguments ``spin``, ``rotor_mass``,
    ``rotor_position``, ``rotor_axis``, ``rotor_stiffness``, ``rotor_damping``.

    With the loop open (H = 0) this is exactly the first-order root shift of the coupled linear
    model in the damper coupling. Combine it with the loop's tau_dcs and the passive damping by
    Eq. (20): 1/tau_net = 1/tau_dcs + 1/tau_sink + 1/tau_passive.

    Returns
    -------
    rate_sink : ndarray
        1 / tau_sink in 1/s: never negative with payload dampers only (a damper on the despun
        payload only dissipates); a rotor damper on a prolate vehicle makes it negative.
    coupling : ndarray
        The largest validity parameter q of the dampers (:func:`energy_sink_terms`), dimensionless.
        The estimate holds for q << 1: the damper's reaction hardly moves the nutation root
        (|delta s| / the distance to the damper's own root ~ q), and the nutation decays slowly
        against the damper's own transient (rate (c/m)/2). Near resonance with light damping q
        grows past 1: the nutation and damper roots hybridise and the estimate overstates the decay
        (then only the exact root holds).

    Notes
    -----
    With payload dampers only, the sign is always "stabilizing": with the loop open no payload
    damper destabilises the despun vehicle's nutation (the quadratic energy of the linear model is
    positive definite, the gyroscopic terms do no work, the dashpot only dissipates). With the loop
    on, the estimate leaves out the work the loop does through the damper's spin-axis coupling g_z:
    such a damper changes the loop's phase at the nutation frequency (like a flexible mode of the
    despin axis), an effect of the same order as the g_z part of gamma, which can even lower the
    net nutation damping. The exact root of :mod:`dualspin.core.solve` includes it; for g_z = 0 the
    estimate and the exact contribution agree to O(q, r).
    """
    pr, pq, rr, rq = energy_sink_terms(Ixx, Iyy, Izz, Ixz, h, d, omega_d2, rate, H, **rotor)
    total = np.sum(pr, axis=0) + np.sum(rr, axis=0)
    both = np.concatenate([pq, rq], axis=0) if (pq.shape[1:] == rq.shape[1:]) else None
    if both is None:
        shape = np.broadcast_shapes(pq.shape[1:], rq.shape[1:])
        both = np.concatenate([np.broadcast_to(pq, pq.shape[:1] + shape), np.broadcast_to(rq, rq.shape[:1] + shape)])
    return total, (np.max(both, axis=0) if both.shape[0] else np.full(both.shape[1:], np.nan))


def energy_sink_tau(rate_sink):
    """tau_sink = 1 / rate of :func:`energy_sink` (s; inf without dissipation)."""
    with np.errstate(divide="ignore"):
        return 1.0 / np.asarray(rate_sink, float)
