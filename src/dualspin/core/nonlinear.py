"""Nonlinear dual-spin dynamics with the despin loop, compiled with numba.

State ``y``: payload attitude quaternion [w, x, y, z] (body -> inertial),
payload body rates omega (3), rotor inertial spin rate omega_s, modal
coordinates q (m) and rates (m), controller states x_c (k), and, with a
damper, its displacement u and rate u'. Equations (paper-notes):

    H = J omega + e_z (Izz^R omega_s + sum delta_i q_i') + m r x (omega x r + u' n)
    dH/dt + omega x H = 0                      (no external torque)
    Izz^R omega_s' = -T_z                      (motor torque on the rotor; +T_z on the payload)
    q_i'' + 2 zeta_i w_i q_i' + w_i^2 q_i + delta_i omega_z' = 0    (hybrid coordinates)
    m (u'' + n . (omega' x r) + n . (omega x (omega x r))) = -k u - c u'   (damper, r = b + u n)
    T_z = -(C_c x_c + D_c psi),  x_c' = A_c x_c + e_1 psi

with psi the sensed azimuth of the payload x-axis about the inertial spin
axis (atan2 of its inertial Y and X components), not the integral of omega_z.
The unknown accelerations solve one symmetric mass-matrix system per call.
Linearised, this is Eqs. (1)-(4) plus the modes. The integrator is scipy's
DOP853 tableau and step control, compiled together with the right-hand side.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.integrate._ivp import dop853_coefficients as _c

N_STAGES = _c.N_STAGES
RK_A = np.ascontiguousarray(_c.A[:N_STAGES, :N_STAGES])
RK_B = np.ascontiguousarray(_c.B)
RK_C = np.ascontiguousarray(_c.C[:N_STAGES])
RK_E3 = np.ascontiguousarray(_c.E3)
RK_E5 = np.ascontiguousarray(_c.E5)


def pack(J, Izr, delta, zeta, omega_f, Ac, Cc, Dc, controller_on, sigma=0.0,
         damper=None, torque_held=0.0) -> tuple:
    """Parameters of :func:`rhs` as a numba-friendly tuple (all float64). ``torque_held`` is an
    external despin torque added to the loop's (a sampled-data controller's held output)."""
    f = lambda x: np.ascontiguousarray(np.asarray(x, float))  # noqa: E731
    if damper is None:
        dm, db, dn, dk, dc = 0.0, np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.0, 0.0
    else:
        dm, db, dn, dk, dc = damper.mass, damper.position, damper.axis, damper.stiffness, damper.damping
    return (f(J), float(Izr), f(delta), f(zeta), f(omega_f), f(np.atleast_2d(Ac).reshape(len(Cc), len(Cc))),
            f(Cc), float(Dc), float(controller_on), float(sigma), float(dm), f(db), f(dn), float(dk), float(dc),
            float(torque_held))


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def azimuth(y):
    """Sensed azimuth of the payload x-axis about the inertial Z (spin) axis, rad."""
    qw, qx, qy, qz = y[0], y[1], y[2], y[3]
    return np.arctan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))


@njit(cache=True)
def torque(y, P):
    """Despin motor torque on the payload T_z = -(C_c x_c + D_c psi) (0 with the loop off)."""
    J, Izr, dl, zt, wf, Ac, Cc, Dc, on, sig, dm, db, dn, dk, dc, Th = P
    m, k = dl.size, Cc.size
    xc = y[8 + 2 * m:8 + 2 * m + k]
    return -on * (np.dot(Cc, xc) + Dc * azimuth(y)) + Th


@njit(cache=True)
def momentum_body(y, P):
    """Total angular momentum about the centre of mass, payload-frame components."""
    J, Izr, dl, zt, wf, Ac, Cc, Dc, on, sig, dm, db, dn, dk, dc, Th = P
    m, k = dl.size, Cc.size
    w = y[4:7]
    qd = y[8 + m:8 + 2 * m]
    H = J @ w
    H[2] += Izr * y[7] + np.dot(dl, qd)
    if dm > 0.0:
        u, ud = y[8 + 2 * m + k], y[9 + 2 * m + k]
        r = db + u * dn
        H += dm * (_cross(r, _cross(w, r)) + ud * _cross(r, dn))
    return H


@njit(cache=True)
def rhs(t, y, P):
    J, Izr, dl, zt, wf, Ac, Cc, Dc, on, sig, dm, db, dn, dk, dc, Th = P
    m, k = dl.size, Cc.size
    qw, qx, qy, qz = y[0], y[1], y[2], y[3]
    w = y[4:7]
    qm = y[8:8 + m]
    qd = y[8 + m:8 + 2 * m]
    xc = y[8 + 2 * m:8 + 2 * m + k]
    psi = azimuth(y)
    T = -on * (np.dot(Cc, xc) + Dc * psi) + Th
    H = momentum_body(y, P)
    nd = 3 + m + (1 if dm > 0.0 else 0)
    M = np.zeros((nd, nd))
    b = np.zeros(nd)
    M[:3, :3] = J
    rot = -_cross(w, H)
    rot[2] += T
    # equivalent linear passive damping (not momentum conserving): -J_T sigma omega_t
    rot[0] -= sig * J[0, 0] * w[0]
    rot[1] -= sig * J[1, 1] * w[1]
    for i in range(m):
        M[2, 3 + i] = dl[i]
        M[3 + i, 2] = dl[i]
        M[3 + i, 3 + i] = 1.0
        b[3 + i] = -2.0 * zt[i] * wf[i] * qd[i] - wf[i] * wf[i] * qm[i]
    if dm > 0.0:
        u, ud = y[8 + 2 * m + k], y[9 + 2 * m + k]
        r = db + u * dn
        r2 = np.dot(r, r)
        for i in range(3):
            for j in range(3):
                M[i, j] += dm * ((r2 if i == j else 0.0) - r[i] * r[j])
        rn = _cross(r, dn)
        j = 3 + m
        for i in range(3):
            M[i, j] = dm * rn[i]
            M[j, i] = dm * rn[i]
        M[j, j] = dm
        rot -= dm * ud * (_cross(dn, _cross(w, r)) + _cross(r, _cross(w, dn)))
        b[j] = -dk * u - dc * ud - dm * np.dot(dn, _cross(w, _cross(w, r)))
    b[:3] = rot
    acc = np.linalg.solve(M, b)
    dy = np.empty_like(y)
    dy[0] = 0.5 * (-qx * w[0] - qy * w[1] - qz * w[2])
    dy[1] = 0.5 * (qw * w[0] + qy * w[2] - qz * w[1])
    dy[2] = 0.5 * (qw * w[1] + qz * w[0] - qx * w[2])
    dy[3] = 0.5 * (qw * w[2] + qx * w[1] - qy * w[0])
    dy[4:7] = acc[:3]
    dy[7] = -T / Izr
    dy[8:8 + m] = qd
    dy[8 + m:8 + 2 * m] = acc[3:3 + m]
    if k > 0:
        dxc = Ac @ xc
        dxc[0] += psi
        dy[8 + 2 * m:8 + 2 * m + k] = dxc
    if dm > 0.0:
        dy[8 + 2 * m + k] = y[9 + 2 * m + k]
        dy[9 + 2 * m + k] = acc[3 + m]
    return dy


@njit(cache=True)
def integrate(y0, t_out, P, rtol, atol, h0, max_steps):
    """DOP853 (scipy's tableau, error norm and step control) sampled on ``t_out``.

    Returns ``(Y, steps, ok)``; on failure Y holds the samples reached.
    """
    n = y0.size
    Y = np.empty((t_out.size, n))
    Y[0] = y0
    y = y0.copy()
    t = t_out[0]
    K = np.empty((N_STAGES + 1, n))
    f = rhs(t, y, P)
    h = h0
    steps = 0
    for j in range(1, t_out.size):
        t_end = t_out[j]
        while t < t_end:
            if steps >= max_steps:
                return Y[:j], steps, False
            hh = min(h, t_end - t)
            last = hh >= t_end - t
            K[0] = f
            for s in range(1, N_STAGES):
                dy = np.zeros(n)
                for q in range(s):
                    if RK_A[s, q] != 0.0:
                        dy += RK_A[s, q] * K[q]
                K[s] = rhs(t + RK_C[s] * hh, y + hh * dy, P)
            inc = np.zeros(n)
            for q in range(N_STAGES):
                inc += RK_B[q] * K[q]
            y_new = y + hh * inc
            f_new = rhs(t + hh, y_new, P)
            K[N_STAGES] = f_new
            scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
            e5 = np.zeros(n)
            e3 = np.zeros(n)
            for q in range(N_STAGES + 1):
                e5 += RK_E5[q] * K[q]
                e3 += RK_E3[q] * K[q]
            e5n = np.sum((e5 / scale) ** 2)
            e3n = np.sum((e3 / scale) ** 2)
            err = 0.0 if (e5n == 0.0 and e3n == 0.0) else hh * e5n / np.sqrt((e5n + 0.01 * e3n) * n)
            steps += 1
            if err <= 1.0:
                factor = 10.0 if err == 0.0 else min(10.0, 0.9 * err ** -0.125)
                t = t_end if last else t + hh
                y = y_new
                f = f_new
                if not last or factor < 1.0:
                    h = hh * factor
            else:
                h = hh * max(0.2, 0.9 * err ** -0.125)
            if h < 1e-14 * max(abs(t), 1.0):
                return Y[:j], steps, False
        Y[j] = y
    return Y, steps, True


@njit(cache=True)
def series(Y, P):
    """Per sample: inertial angular momentum (3), motor torque and sensed azimuth."""
    out = np.empty((Y.shape[0], 5))
    for i in range(Y.shape[0]):
        y = Y[i]
        H = momentum_body(y, P)
        qw, qx, qy, qz = y[0], y[1], y[2], y[3]
        R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                      [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                      [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])
        out[i, :3] = R @ H
        out[i, 3] = torque(y, P)
        out[i, 4] = azimuth(y)
    return out
