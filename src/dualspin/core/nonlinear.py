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

Compiled is only what runs per step: one cached entry point, :func:`_dop853`
(the integrator with the right-hand side :func:`_rhs_into` linked in), in one
specialisation (:func:`integrate` and :func:`rhs` pass it float64 C-contiguous
arrays, floats and an int). It is written to compile in under two seconds
on a fresh install (numba compiles it once, then loads it from its cache):
scalar loops, no array temporaries, no reference counting, every local
assigned once, and the BLAS/LAPACK routines behind ``np.dot``, ``@`` and
``np.linalg.solve`` called directly, so the numbers are those of the numpy
spellings to the last bit. What runs once per run (the initial momentum,
:func:`series` over the samples, the sensed azimuth of a sampled loop) is numpy,
with the same BLAS calls per sample.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic, register_jitable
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
    f = lambda x: np.array(x, dtype=np.float64, order="C")  # noqa: E731   (writable: one compiled type)
    Cc = f(Cc).reshape(-1)
    k = Cc.size
    delta = f(delta).reshape(-1)
    dm = float(damper_mass)
    return Params(f(J), float(Izz_rotor), delta, f(zeta).reshape(-1), f(omega_f).reshape(-1),
                  f(np.atleast_2d(Ac).reshape(k, k)), Cc, float(Dc), float(controller_on), float(sigma),
                  dm, f(damper_position).reshape(3), f(damper_axis).reshape(3), float(damper_stiffness),
                  float(damper_damping), float(torque_held), state_layout(delta.size, k, dm > 0.0))


# --- the compiled part ---------------------------------------------------------------------------
# The kernels allocate nothing (their callers pass the arrays) and are compiled without reference
# counting; the helpers are compiled into their one caller, not as cached dispatchers of their own.
_KERNEL = {"error_model": "numpy", "no_cfunc_wrapper": True, "_nrt": False}
_ENTRY = dict(_KERNEL, cache=True)
_KIND_D = ord("d")


def _f64_c(*arrays, dtype=types.float64):
    """Whether the numba types are all C-contiguous arrays of ``dtype`` (what BLAS is handed)."""
    return all(isinstance(a, types.Array) and a.dtype == dtype and a.layout == "C" for a in arrays)


def _helper_call(builder, name, argtys, args):
    """Call one of numba's BLAS/LAPACK helper-library routines (the ones np.dot, @ and
    np.linalg.solve compile to), which return a status int."""
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(32), argtys), name)
    return builder.call(fn, args)


@intrinsic
def _ddot_intrinsic(typingctx, x, y):
    """np.dot(x, y) of two C-contiguous float64 vectors: BLAS ddot, as numba calls it."""
    if not _f64_c(x, y):
        return None

    def codegen(context, builder, sig, args):
        xa = context.make_array(sig.args[0])(context, builder, args[0])
        ya = context.make_array(sig.args[1])(context, builder, args[1])
        n, = cgutils.unpack_tuple(builder, xa.shape)
        out = cgutils.alloca_once(builder, ir.DoubleType())
        vp, ch = cgutils.voidptr_t, ir.IntType(8)
        _helper_call(builder, "numba_xxdot", [ch, ch, n.type, vp, vp, vp],
                     [ir.Constant(ch, _KIND_D), ir.Constant(ch, 0), n, builder.bitcast(xa.data, vp),
                      builder.bitcast(ya.data, vp), builder.bitcast(out, vp)])
        return builder.load(out)
    return types.float64(x, y), codegen


@intrinsic
def _dgemv_intrinsic(typingctx, A, x, out):
    """out = A @ x for a non-empty C-contiguous float64 matrix: BLAS dgemv, as numba calls it (the
    Fortran matrix cols x rows, transposed)."""
    if not _f64_c(A, x, out):
        return None

    def codegen(context, builder, sig, args):
        a = context.make_array(sig.args[0])(context, builder, args[0])
        xa = context.make_array(sig.args[1])(context, builder, args[1])
        oa = context.make_array(sig.args[2])(context, builder, args[2])
        rows, cols = cgutils.unpack_tuple(builder, a.shape)
        one = cgutils.alloca_once_value(builder, ir.Constant(ir.DoubleType(), 1.0))
        zero = cgutils.alloca_once_value(builder, ir.Constant(ir.DoubleType(), 0.0))
        vp, ch, ip = cgutils.voidptr_t, ir.IntType(8), rows.type
        _helper_call(builder, "numba_xxgemv", [ch, ch, ip, ip, vp, vp, ip, vp, vp, vp],
                     [ir.Constant(ch, _KIND_D), ir.Constant(ch, ord("t")), cols, rows, builder.bitcast(one, vp),
                      builder.bitcast(a.data, vp), cols, builder.bitcast(xa.data, vp), builder.bitcast(zero, vp),
                      builder.bitcast(oa.data, vp)])
        return context.get_dummy_value()
    return types.none(A, x, out), codegen


@intrinsic
def _dgesv_intrinsic(typingctx, n, A, b, ipiv):
    """LAPACK dgesv of the Fortran-ordered n x n matrix A (destroyed) and b (the solution), as
    np.linalg.solve calls it; returns LAPACK's info."""
    if not (isinstance(n, types.Integer) and _f64_c(A, b) and _f64_c(ipiv, dtype=types.int32)):
        return None

    def codegen(context, builder, sig, args):
        nn = context.cast(builder, args[0], sig.args[0], types.intp)
        a = context.make_array(sig.args[1])(context, builder, args[1])
        ba = context.make_array(sig.args[2])(context, builder, args[2])
        pa = context.make_array(sig.args[3])(context, builder, args[3])
        vp, ch, ip = cgutils.voidptr_t, ir.IntType(8), nn.type
        return _helper_call(builder, "numba_xgesv", [ch, ip, ip, vp, ip, vp, vp, ip],
                            [ir.Constant(ch, _KIND_D), nn, ir.Constant(ip, 1), builder.bitcast(a.data, vp), nn,
                             builder.bitcast(pa.data, vp), builder.bitcast(ba.data, vp), nn])
    return types.int32(n, A, b, ipiv), codegen


if numba.config.DISABLE_JIT:       # the kernels run as Python: numpy's spellings of the same calls
    def _dot(x, y):
        return np.dot(x, y)

    def _matvec(A, x, out):
        out[:] = A @ x

    def _gesv(n, A, b, ipiv):
        b[:n] = np.linalg.solve(A[:n * n].reshape((n, n), order="F"), b[:n])
        return 0
else:
    _dot, _matvec, _gesv = _ddot_intrinsic, _dgemv_intrinsic, _dgesv_intrinsic


@register_jitable(**_KERNEL)
def _rhs_into(t, y, P, dy, W, ipiv):
    """dy = dy/dt of the nonlinear model (the module docstring's equations). The scratch W
    (:func:`_buffers`) holds H (3), r (3), the damper's share of dH/dt (3), the mass matrix M
    (nd x nd, Fortran order: M[i, j] at i + nd * j) and the right-hand side b (nd), which the
    solve turns into the accelerations; ipiv holds nd pivots. Raises LinAlgError when the state is
    not finite. Every local is assigned once (numba's SSA reconstruction is costly to compile)."""
    L = P.layout
    m, k, damper = L.n_modes, L.n_controller, L.has_damper
    J, dl, zt, wf = P.J, P.delta, P.zeta, P.omega_f
    iq, io, iqm, iqd, ic = L.quaternion, L.omega, L.q, L.qdot, L.controller
    qw, qx, qy, qz = y[iq], y[iq + 1], y[iq + 2], y[iq + 3]
    w0, w1, w2 = y[io], y[io + 1], y[io + 2]
    nd = 3 + m + damper
    H, r, G, M, b = W[0:3], W[3:6], W[6:9], W[9:9 + nd * nd], W[9 + nd * nd:9 + nd * nd + nd]
    xc = y[ic:ic + k]
    psi = math.atan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))
    T = -P.controller_on * (_dot(P.Cc, xc) + P.Dc * psi) + P.torque_held
    # H, the total angular momentum (:func:`momentum_body`)
    _matvec(J, y[io:io + 3], H)
    H[2] += P.Izz_rotor * y[L.rotor_rate] + _dot(dl, y[iqd:iqd + m])
    for i0 in range(nd * nd):
        M[i0] = 0.0
    for i1 in range(3):
        for j1 in range(3):
            M[i1 + nd * j1] = J[i1, j1]
    if damper:
        dm, dn, dp = P.damper_mass, P.damper_axis, P.damper_position
        u, ud, jd = y[L.damper_u], y[L.damper_udot], 3 + m
        n0, n1, n2 = dn[0], dn[1], dn[2]
        r0, r1, r2 = dp[0] + u * n0, dp[1] + u * n1, dp[2] + u * n2
        a0, a1, a2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0        # w x r
        c0, c1, c2 = w1 * n2 - w2 * n1, w2 * n0 - w0 * n2, w0 * n1 - w1 * n0        # w x n
        rn0, rn1, rn2 = r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0     # r x n
        H[0] += dm * ((r1 * a2 - r2 * a1) + ud * rn0)         # m (r x (w x r) + u' r x n)
        H[1] += dm * ((r2 * a0 - r0 * a2) + ud * rn1)
        H[2] += dm * ((r0 * a1 - r1 * a0) + ud * rn2)
        r[0], r[1], r[2] = r0, r1, r2
        rsq = _dot(r, r)
        M[0] += dm * (rsq - r0 * r0)                          # m (|r|^2 I - r r^T)
        M[nd] += dm * (0.0 - r0 * r1)
        M[2 * nd] += dm * (0.0 - r0 * r2)
        M[1] += dm * (0.0 - r1 * r0)
        M[1 + nd] += dm * (rsq - r1 * r1)
        M[1 + 2 * nd] += dm * (0.0 - r1 * r2)
        M[2] += dm * (0.0 - r2 * r0)
        M[2 + nd] += dm * (0.0 - r2 * r1)
        M[2 + 2 * nd] += dm * (rsq - r2 * r2)
        M[nd * jd] = M[jd] = dm * rn0                          # m r x n, both sides
        M[1 + nd * jd] = M[jd + nd] = dm * rn1
        M[2 + nd * jd] = M[jd + 2 * nd] = dm * rn2
        M[jd + nd * jd] = dm
        s = dm * ud
        G[0] = s * ((n1 * a2 - n2 * a1) + (r1 * c2 - r2 * c1))   # m u' (n x (w x r) + r x (w x n))
        G[1] = s * ((n2 * a0 - n0 * a2) + (r2 * c0 - r0 * c2))
        G[2] = s * ((n0 * a1 - n1 * a0) + (r0 * c1 - r1 * c0))
        r[0], r[1], r[2] = w1 * a2 - w2 * a1, w2 * a0 - w0 * a2, w0 * a1 - w1 * a0    # w x (w x r)
        b[jd] = -P.damper_stiffness * u - P.damper_damping * ud - dm * _dot(dn, r)
    b[0] = -(w1 * H[2] - w2 * H[1])              # -(omega x H)
    b[1] = -(w2 * H[0] - w0 * H[2])
    b[2] = -(w0 * H[1] - w1 * H[0])
    b[2] += T
    # equivalent linear passive damping (not momentum conserving): -J_T sigma omega_t
    b[0] -= P.sigma * J[0, 0] * w0
    b[1] -= P.sigma * J[1, 1] * w1
    if damper:
        b[0] -= G[0]
        b[1] -= G[1]
        b[2] -= G[2]
    for i3 in range(m):
        M[2 + nd * (3 + i3)] = dl[i3]
        M[3 + i3 + nd * 2] = dl[i3]
        M[3 + i3 + nd * (3 + i3)] = 1.0
        b[3 + i3] = -2.0 * zt[i3] * wf[i3] * y[iqd + i3] - wf[i3] * wf[i3] * y[iqm + i3]
    for i5 in range(nd * nd):                    # np.linalg.solve's checks and errors
        if not math.isfinite(M[i5]):
            raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    for i6 in range(nd):
        if not math.isfinite(b[i6]):
            raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    if _gesv(nd, M, b, ipiv) != 0:
        raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
    dy[iq] = 0.5 * (-qx * w0 - qy * w1 - qz * w2)
    dy[iq + 1] = 0.5 * (qw * w0 + qy * w2 - qz * w1)
    dy[iq + 2] = 0.5 * (qw * w1 + qz * w0 - qx * w2)
    dy[iq + 3] = 0.5 * (qw * w2 + qx * w1 - qy * w0)
    dy[io], dy[io + 1], dy[io + 2] = b[0], b[1], b[2]
    dy[L.rotor_rate] = -T / P.Izz_rotor
    for i4 in range(m):
        dy[iqm + i4] = y[iqd + i4]
        dy[iqd + i4] = b[3 + i4]
    if k > 0:
        _matvec(P.Ac, xc, dy[ic:ic + k])
        dy[ic] += psi
    if damper:
        dy[L.damper_u] = y[L.damper_udot]
        dy[L.damper_udot] = b[3 + m]


def azimuth(y, P):
    """Sensed azimuth of the payload x-axis about the inertial Z (spin) axis, rad."""
    i = P.layout.quaternion
    qw, qx, qy, qz = (float(v) for v in y[i:i + 4])
    return math.atan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))


def torque(y, P):
    """Despin motor torque on the payload T_z = -(C_c x_c + D_c psi) (0 with the loop off)."""
    L = P.layout
    xc = np.ascontiguousarray(y[L.controller:L.controller + L.n_controller], dtype=np.float64)
    return float(-P.controller_on * (np.dot(P.Cc, xc) + P.Dc * azimuth(y, P)) + P.torque_held)


def momentum_body(y, P):
    """Total angular momentum about the centre of mass, payload-frame components."""
    return _momentum(np.asarray(y, dtype=np.float64)[None, :], P)[0]


@njit(**_ENTRY)
def _dop853(y0, t_out, P, rtol, atol, h0, max_steps, Y, K, W, ipiv):
    """:func:`integrate` into the arrays of :func:`_buffers`: Y (the samples), K (the stages, then
    y, y_new, f and the stage's argument), W and ipiv (:func:`_rhs_into`). Returns (samples
    reached, steps, ok, next step). With one sample it evaluates f = rhs(t_out[0], y0) into K only.
    The compiled entry point: builtins min/max are spelled as the selects they compile to."""
    n = y0.size
    S = N_STAGES
    y, y_new, f, ys = K[S + 1], K[S + 2], K[S + 3], K[S + 4]
    for i0 in range(n):
        Y[0, i0] = y[i0] = y0[i0]
    t = t_out[0]
    _rhs_into(t, y, P, f, W, ipiv)
    h = h0
    steps = 0
    for j in range(1, t_out.size):
        t_end = t_out[j]
        while t < t_end:
            if steps >= max_steps:
                return j, steps, False, h
            rest = t_end - t
            hh = rest if rest < h else h                    # min(h, rest)
            last = hh >= rest
            for i1 in range(n):
                K[0, i1] = f[i1]
            for s in range(1, S):
                for i2 in range(n):
                    d = 0.0
                    for q in range(s):
                        if RK_A[s, q] != 0.0:
                            d += RK_A[s, q] * K[q, i2]
                    ys[i2] = y[i2] + hh * d
                _rhs_into(t + RK_C[s] * hh, ys, P, K[s], W, ipiv)
            for i3 in range(n):
                inc = 0.0
                for q3 in range(S):
                    inc += RK_B[q3] * K[q3, i3]
                y_new[i3] = y[i3] + hh * inc
            _rhs_into(t + hh, y_new, P, K[S], W, ipiv)
            e5n = 0.0
            e3n = 0.0
            for i4 in range(n):
                e5 = 0.0
                e3 = 0.0
                for q4 in range(S + 1):
                    e5 += RK_E5[q4] * K[q4, i4]
                    e3 += RK_E3[q4] * K[q4, i4]
                a, c = abs(y[i4]), abs(y_new[i4])
                scale = atol + (a if a >= c or a != a else c) * rtol     # np.maximum (NaN first)
                e5n += (e5 / scale) * (e5 / scale)
                e3n += (e3 / scale) * (e3 / scale)
            err = 0.0 if (e5n == 0.0 and e3n == 0.0) else hh * e5n / math.sqrt((e5n + 0.01 * e3n) * n)
            steps += 1
            if err <= 1.0:
                grow = 10.0 if err == 0.0 else 0.9 * err ** -0.125
                factor = grow if grow < 10.0 else 10.0          # min(10, grow)
                t = t_end if last else t + hh
                y, y_new = y_new, y
                for i5 in range(n):
                    f[i5] = K[S, i5]
                if not last or factor < 1.0:
                    h = hh * factor
            else:
                shrink = 0.9 * err ** -0.125
                h = hh * (shrink if shrink > 0.2 else 0.2)      # max(0.2, shrink)
            if h < 1e-14 * (1.0 if 1.0 > abs(t) else abs(t)):   # max(|t|, 1)
                return j, steps, False, h
        for i6 in range(n):
            Y[j, i6] = y[i6]
    return t_out.size, steps, True, h


def _buffers(P, n, samples):
    """The arrays :func:`_dop853` fills: Y (samples x n), K (stages + 5 rows), W and ipiv (LAPACK ints)."""
    nd = 3 + P.layout.n_modes + int(P.layout.has_damper)
    return (np.empty((samples, n)), np.empty((N_STAGES + 5, n)), np.empty(9 + nd * nd + nd),
            np.empty(nd, dtype=np.int32))


def _vector(x):
    """x as a writable C-contiguous float64 vector (the one type :func:`_dop853` is compiled for)."""
    v = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    return v if v.flags.writeable else v.copy()


def rhs(t, y, P):
    """dy/dt of the nonlinear model (the module docstring's equations)."""
    y = _vector(y)
    Y, K, W, ipiv = _buffers(P, y.size, 1)
    if numba.config.DISABLE_JIT:        # interpreted (a baseline): the kernel itself, nothing around it
        _rhs_into(float(t), y, P, K[0], W, ipiv)
        return K[0]
    _dop853(y, np.full(1, float(t)), P, 1.0, 1.0, 1.0, 0, Y, K, W, ipiv)       # f at t, no step
    return K[N_STAGES + 3].copy()


def is_cached() -> bool:
    """Whether numba's cache (``NUMBA_CACHE_DIR``, else ``__pycache__`` or the user's cache directory)
    holds the compiled integrator for this source; if not, the first :func:`integrate` or
    :func:`rhs` of the process compiles it (about 2 s) and caches it. True under
    NUMBA_DISABLE_JIT, where nothing is compiled."""
    cache = getattr(_dop853, "_cache", None)
    if cache is None:
        return True
    try:      # numba's index of the cached specialisations, empty when missing or stale
        return bool(cache._cache_file._load_index())
    except Exception:             # a numba whose cache layout differs: say it is not cached
        return False


def integrate(y0, t_out, P, rtol, atol, h0, max_steps):
    """DOP853 (scipy's tableau, error norm and step control) sampled on ``t_out``, from the step ``h0``.

    Returns ``(Y, steps, ok, h)``; on failure Y holds the samples reached; ``h`` is the step the
    controller would take next, so that a run split into segments (:func:`integrate_segments`) takes
    the steps of one call. The arguments are converted to the one compiled specialisation's types.
    """
    y0, t_out = _vector(y0), _vector(t_out)
    Y, K, W, ipiv = _buffers(P, y0.size, t_out.size)
    j, steps, ok, h = _dop853(y0, t_out, P, float(rtol), float(atol), float(h0), int(max_steps), Y, K, W, ipiv)
    return (Y if j == t_out.size else Y[:j]), steps, ok, h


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


def _columns(Y, i, n=None):
    """Column i (n=None) or columns i:i+n of the samples Y, C-contiguous (what BLAS takes)."""
    return np.ascontiguousarray(Y[:, i] if n is None else Y[:, i:i + n])


def _momentum(Y, P):
    """:func:`momentum_body` of each row of Y (N x 3): per row the BLAS calls and the arithmetic of
    the compiled right-hand side (np.matmul of stacks calls dgemv / ddot per row)."""
    L = P.layout
    H = np.matmul(P.J, _columns(Y, L.omega, 3)[:, :, None])[:, :, 0]
    H[:, 2] += P.Izz_rotor * _columns(Y, L.rotor_rate) + np.matmul(_columns(Y, L.qdot, L.n_modes)[:, None, :],
                                                                     P.delta)[:, 0]
    if L.has_damper:
        dm, dn, dp = P.damper_mass, P.damper_axis, P.damper_position
        u, ud = _columns(Y, L.damper_u), _columns(Y, L.damper_udot)
        w0, w1, w2 = _columns(Y, L.omega), _columns(Y, L.omega + 1), _columns(Y, L.omega + 2)
        n0, n1, n2 = dn
        r0, r1, r2 = dp[0] + u * n0, dp[1] + u * n1, dp[2] + u * n2
        a0, a1, a2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0        # w x r
        H[:, 0] += dm * ((r1 * a2 - r2 * a1) + ud * (r1 * n2 - r2 * n1))          # m (r x (w x r) + u' r x n)
        H[:, 1] += dm * ((r2 * a0 - r0 * a2) + ud * (r2 * n0 - r0 * n2))
        H[:, 2] += dm * ((r0 * a1 - r1 * a0) + ud * (r0 * n1 - r1 * n0))
    return H


def series(Y, P):
    """Per sample: inertial angular momentum (3), motor torque and sensed azimuth.

    numpy, not compiled: per sample the same BLAS calls and arithmetic as the compiled model, and
    the C library's atan2 (as compiled code calls it; np.arctan2's vector loop differs in the last
    bit), so the numbers are those of the compiled loop this replaces.
    """
    L = P.layout
    Y = np.asarray(Y, dtype=np.float64)
    H = _momentum(Y, P)
    iq = L.quaternion
    qw, qx, qy, qz = (_columns(Y, iq + i) for i in range(4))
    R = np.empty((Y.shape[0], 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = 2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = 2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)
    psi = np.frompyfunc(math.atan2, 2, 1)(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz)).astype(np.float64)
    xc = _columns(Y, L.controller, L.n_controller)
    out = np.empty((Y.shape[0], 5))
    out[:, :3] = np.matmul(R, H[:, :, None])[:, :, 0]
    out[:, 3] = -P.controller_on * (np.matmul(xc[:, None, :], P.Cc)[:, 0] + P.Dc * psi) + P.torque_held
    out[:, 4] = psi
    return out
