"""Nonlinear dual-spin dynamics with the despin loop, compiled with numba.

State ``y``: payload attitude quaternion [w, x, y, z] (body -> inertial),
payload body rates omega (3), rotor inertial spin rate omega_s, modal
coordinates q (m) and rates (m), controller states x_c (k), and, with a
damper, its displacement u and rate u'. Where each block sits is given by one
helper, :func:`state_layout` (a :class:`StateLayout` of named offsets, also
carried in the parameters as ``P.layout``); nothing indexes the state by bare
numbers outside it. The parameters are the named tuple :class:`Params`
(built by :func:`pack` from plain floats and arrays). Equations of motion
(payload body frame, rotor axisymmetric about z):

    H = J omega + e_z (Izz^R omega_s + sum delta_i q_i') + m r x (omega x r + u' n)
    dH/dt + omega x H = 0                      (no external torque)
    Izz^R omega_s' = -T_z                      (motor torque on the rotor; +T_z on the payload)
    q_i'' + 2 zeta_i w_i q_i' + w_i^2 q_i + delta_i omega_z' = 0    (hybrid coordinates, Eq. 24)
    m (u'' + n . (omega' x r) + n . (omega x (omega x r))) = -k u - c u'   (damper, r = b + u n)
    T_z = -(C_c x_c + D_c psi),  x_c' = A_c x_c + e_1 psi

with psi the sensed azimuth of the payload x-axis about the inertial spin
axis (atan2 of its inertial Y and X components), not the integral of omega_z.
The unknown accelerations solve one symmetric mass-matrix system per call.
Linearised, this is Eqs. (1)-(4) plus the modes. The integrator is scipy's
DOP853 tableau and step control, compiled together with the right-hand side.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.integrate._ivp import dop853_coefficients as _c

N_STAGES = _c.N_STAGES
RK_A = np.ascontiguousarray(_c.A[:N_STAGES, :N_STAGES])
RK_B = np.ascontiguousarray(_c.B)
RK_C = np.ascontiguousarray(_c.C[:N_STAGES])
RK_E3 = np.ascontiguousarray(_c.E3)
RK_E5 = np.ascontiguousarray(_c.E5)


class StateLayout(NamedTuple):
    """Where each block of the state vector starts (offsets into ``y``) and how long it is.

    Attributes
    ----------
    n_modes, n_controller : int
        Number of flexible modes m and of controller states k.
    has_damper : bool
        Whether the damper's u, u' are in the state.
    quaternion, omega, rotor_rate, q, qdot, controller, damper_u, damper_udot : int
        Start offsets: quaternion [w, x, y, z] (4), payload body rates (3), rotor inertial spin
        rate (1), modal coordinates (m), modal rates (m), controller states (k), damper
        displacement and rate (1 each; equal to ``size`` without a damper).
    size : int
        Length of the state vector.
    """

    n_modes: int
    n_controller: int
    has_damper: bool
    quaternion: int
    omega: int
    rotor_rate: int
    q: int
    qdot: int
    controller: int
    damper_u: int
    damper_udot: int
    size: int

    def span(self, block: str) -> slice:
        """The slice of ``block`` (a field name above) in the state vector (Python side only)."""
        length = {"quaternion": 4, "omega": 3, "rotor_rate": 1, "q": self.n_modes, "qdot": self.n_modes,
                  "controller": self.n_controller, "damper_u": int(self.has_damper),
                  "damper_udot": int(self.has_damper)}[block]
        start = getattr(self, block)
        return slice(start, start + length)


def state_layout(n_modes: int, n_controller: int, has_damper: bool) -> StateLayout:
    """The state layout of a vehicle with ``n_modes`` flexible modes, ``n_controller`` controller
    states and (``has_damper``) one damper degree of freedom.

    Parameters
    ----------
    n_modes, n_controller : int
        m and k.
    has_damper : bool
        Whether u, u' follow the controller states.

    Returns
    -------
    StateLayout
        The named offsets.
    """
    m, k = int(n_modes), int(n_controller)
    q = 8
    xc = q + 2 * m
    u = xc + k
    nd = 2 if has_damper else 0
    return StateLayout(m, k, bool(has_damper), 0, 4, 7, q, q + m, xc, u, u + 1, u + nd)


class Params(NamedTuple):
    """Parameters of :func:`rhs` (SI, all float64; numba compiles them as a named tuple).

    Attributes
    ----------
    J : ndarray (3, 3)
        Rigid inertia matrix about the centre of mass, payload frame (damper mass at rest removed).
    Izz_rotor : float
        Rotor spin-axis inertia Izz^R.
    delta, zeta, omega_f : ndarray (m,)
        Modal coupling delta_i (sqrt of the effective inertia), structural damping ratio and
        cantilever frequency (rad/s) of each flexible mode.
    Ac, Cc : ndarray (k, k), (k,)
        Controller state matrix and output row (the input enters the first state).
    Dc : float
        Controller feedthrough.
    controller_on : float
        1.0 closes the loop, 0.0 opens it.
    sigma : float
        Equivalent linear passive damping rate on the transverse rates (1/s).
    damper_mass, damper_position, damper_axis, damper_stiffness, damper_damping
        The damper (kg, m (3,), unit vector (3,), N/m, N s/m); mass 0 means no damper.
    torque_held : float
        External despin torque added to the loop's (a sampled-data controller's held output), N m.
    layout : StateLayout
        Where each block of the state sits.
    """

    J: np.ndarray
    Izz_rotor: float
    delta: np.ndarray
    zeta: np.ndarray
    omega_f: np.ndarray
    Ac: np.ndarray
    Cc: np.ndarray
    Dc: float
    controller_on: float
    sigma: float
    damper_mass: float
    damper_position: np.ndarray
    damper_axis: np.ndarray
    damper_stiffness: float
    damper_damping: float
    torque_held: float
    layout: StateLayout


def pack(J, Izz_rotor, delta, zeta, omega_f, Ac, Cc, Dc, controller_on, sigma=0.0, *,
         damper_mass=0.0, damper_position=(0.0, 0.0, 0.0), damper_axis=(0.0, 0.0, 1.0),
         damper_stiffness=0.0, damper_damping=0.0, torque_held=0.0) -> Params:
    """Parameters of :func:`rhs` as a :class:`Params` named tuple (plain floats and arrays, SI).

    Parameters
    ----------
    J : array_like (3, 3)
        Rigid inertia matrix (kg m^2).
    Izz_rotor : float
        Rotor spin-axis inertia (kg m^2).
    delta, zeta, omega_f : array_like (m,)
        Modal couplings (sqrt(kg m^2)), structural damping ratios, cantilever frequencies (rad/s).
    Ac, Cc, Dc
        Controller realisation: x_c' = Ac x_c + e_1 psi, G psi = Cc x_c + Dc psi.
    controller_on : float or bool
        Close the loop (1) or open it (0).
    sigma : float
        Equivalent passive damping rate (1/s).
    damper_mass, damper_position, damper_axis, damper_stiffness, damper_damping
        The damper's numbers (kg, m, unit axis, N/m, N s/m); ``damper_mass = 0`` means none.
    torque_held : float
        An external despin torque added to the loop's (N m).

    Returns
    -------
    Params
        With ``layout`` = :func:`state_layout` of these sizes.
    """
    f = lambda x: np.ascontiguousarray(np.asarray(x, float))  # noqa: E731
    Cc = f(Cc).reshape(-1)
    k = Cc.size
    delta = f(delta).reshape(-1)
    dm = float(damper_mass)
    return Params(f(J), float(Izz_rotor), delta, f(zeta).reshape(-1), f(omega_f).reshape(-1),
                  f(np.atleast_2d(Ac).reshape(k, k)), Cc, float(Dc), float(controller_on), float(sigma),
                  dm, f(damper_position).reshape(3), f(damper_axis).reshape(3), float(damper_stiffness),
                  float(damper_damping), float(torque_held), state_layout(delta.size, k, dm > 0.0))


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def azimuth(y, P):
    """Sensed azimuth of the payload x-axis about the inertial Z (spin) axis, rad."""
    i = P.layout.quaternion
    qw, qx, qy, qz = y[i], y[i + 1], y[i + 2], y[i + 3]
    return np.arctan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))


@njit(cache=True)
def torque(y, P):
    """Despin motor torque on the payload T_z = -(C_c x_c + D_c psi) (0 with the loop off)."""
    L = P.layout
    xc = y[L.controller:L.controller + L.n_controller]
    return -P.controller_on * (np.dot(P.Cc, xc) + P.Dc * azimuth(y, P)) + P.torque_held


@njit(cache=True)
def momentum_body(y, P):
    """Total angular momentum about the centre of mass, payload-frame components."""
    L = P.layout
    w = y[L.omega:L.omega + 3]
    qd = y[L.qdot:L.qdot + L.n_modes]
    H = P.J @ w
    H[2] += P.Izz_rotor * y[L.rotor_rate] + np.dot(P.delta, qd)
    if L.has_damper:
        u, ud = y[L.damper_u], y[L.damper_udot]
        dn = P.damper_axis
        r = P.damper_position + u * dn
        H += P.damper_mass * (_cross(r, _cross(w, r)) + ud * _cross(r, dn))
    return H


@njit(cache=True)
def rhs(t, y, P):
    """dy/dt of the nonlinear model (the module docstring's equations)."""
    L = P.layout
    m, k = L.n_modes, L.n_controller
    J, dl, zt, wf = P.J, P.delta, P.zeta, P.omega_f
    dm, dn = P.damper_mass, P.damper_axis
    iq = L.quaternion
    qw, qx, qy, qz = y[iq], y[iq + 1], y[iq + 2], y[iq + 3]
    w = y[L.omega:L.omega + 3]
    qm = y[L.q:L.q + m]
    qd = y[L.qdot:L.qdot + m]
    xc = y[L.controller:L.controller + k]
    psi = azimuth(y, P)
    T = -P.controller_on * (np.dot(P.Cc, xc) + P.Dc * psi) + P.torque_held
    H = momentum_body(y, P)
    nd = 3 + m + (1 if L.has_damper else 0)
    M = np.zeros((nd, nd))
    b = np.zeros(nd)
    M[:3, :3] = J
    rot = -_cross(w, H)
    rot[2] += T
    # equivalent linear passive damping (not momentum conserving): -J_T sigma omega_t
    rot[0] -= P.sigma * J[0, 0] * w[0]
    rot[1] -= P.sigma * J[1, 1] * w[1]
    for i in range(m):
        M[2, 3 + i] = dl[i]
        M[3 + i, 2] = dl[i]
        M[3 + i, 3 + i] = 1.0
        b[3 + i] = -2.0 * zt[i] * wf[i] * qd[i] - wf[i] * wf[i] * qm[i]
    if L.has_damper:
        u, ud = y[L.damper_u], y[L.damper_udot]
        r = P.damper_position + u * dn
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
        b[j] = -P.damper_stiffness * u - P.damper_damping * ud - dm * np.dot(dn, _cross(w, _cross(w, r)))
    b[:3] = rot
    acc = np.linalg.solve(M, b)
    dy = np.empty_like(y)
    dy[iq] = 0.5 * (-qx * w[0] - qy * w[1] - qz * w[2])
    dy[iq + 1] = 0.5 * (qw * w[0] + qy * w[2] - qz * w[1])
    dy[iq + 2] = 0.5 * (qw * w[1] + qz * w[0] - qx * w[2])
    dy[iq + 3] = 0.5 * (qw * w[2] + qx * w[1] - qy * w[0])
    dy[L.omega:L.omega + 3] = acc[:3]
    dy[L.rotor_rate] = -T / P.Izz_rotor
    dy[L.q:L.q + m] = qd
    dy[L.qdot:L.qdot + m] = acc[3:3 + m]
    if k > 0:
        dxc = P.Ac @ xc
        dxc[0] += psi
        dy[L.controller:L.controller + k] = dxc
    if L.has_damper:
        dy[L.damper_u] = y[L.damper_udot]
        dy[L.damper_udot] = acc[3 + m]
    return dy


@njit(cache=True)
def integrate(y0, t_out, P, rtol, atol, h0, max_steps):
    """DOP853 (scipy's tableau, error norm and step control) sampled on ``t_out``, from the step ``h0``.

    Returns ``(Y, steps, ok, h)``; on failure Y holds the samples reached; ``h`` is the step the
    controller would take next, so that a run split into segments (:func:`integrate_segments`) takes
    the steps of one call.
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
                return Y[:j], steps, False, h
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
                return Y[:j], steps, False, h
        Y[j] = y
    return Y, steps, True, h


SEGMENT_SECONDS = 0.1      # wall time of one compiled segment: Ctrl-C is seen between segments


def integrate_segments(y0, t_out, P, rtol, atol, h0, max_steps, seconds: float = SEGMENT_SECONDS):
    """:func:`integrate` in segments of about ``seconds`` of wall time each (the number of output
    samples per segment adapts), so that the interpreter sees a signal (Ctrl-C, SIGTERM) within a
    segment's time: the compiled loop cannot be interrupted. The step sequence is that of one call
    (each segment starts from the previous one's next step). Returns ``(Y, steps, ok)``."""
    import time

    Y = np.empty((t_out.size, y0.size))
    Y[0] = y0
    j, k, h, steps, y = 0, 16, h0, 0, np.asarray(y0, float)
    while j < t_out.size - 1:
        hi = min(j + k, t_out.size - 1)
        start = time.perf_counter()
        try:
            seg, n, ok, h = integrate(y, t_out[j:hi + 1], P, rtol, atol, h, max_steps - steps)
        except np.linalg.LinAlgError:      # the state stopped being finite inside a step (a divergence)
            return Y[:j + 1], steps, False
        except SystemError as e:
            # a signal handler that raised while the compiled dispatcher ran (Ctrl-C, SIGTERM): the
            # dispatcher reports it as a SystemError caused by the handler's exception
            if isinstance(e.__cause__, KeyboardInterrupt):
                raise e.__cause__ from None
            raise
        took = time.perf_counter() - start
        steps += n
        Y[j + 1:j + seg.shape[0]] = seg[1:]
        if not ok:
            return Y[:j + seg.shape[0]], steps, False
        y, j = seg[-1], hi
        k = int(min(max(k * seconds / max(took, 1e-6), 1), 2 * k + 16))
    return Y, steps, True


@njit(cache=True)
def series(Y, P):
    """Per sample: inertial angular momentum (3), motor torque and sensed azimuth."""
    out = np.empty((Y.shape[0], 5))
    iq = P.layout.quaternion
    for i in range(Y.shape[0]):
        y = Y[i]
        H = momentum_body(y, P)
        qw, qx, qy, qz = y[iq], y[iq + 1], y[iq + 2], y[iq + 3]
        R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                      [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                      [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])
        out[i, :3] = R @ H
        out[i, 3] = torque(y, P)
        out[i, 4] = azimuth(y, P)
    return out
