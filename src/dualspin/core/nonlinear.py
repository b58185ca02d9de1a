"""Nonlinear dual-spin dynamics with the despin loop, motor, sensor and dampers, compiled with numba.

State ``y``: payload attitude quaternion [w, x, y, z] (body -> inertial),
payload body rates omega (3), rotor inertial spin rate omega_s, modal
coordinates q (m) and rates (m), controller states x_c (k), for each damper j
its displacement and rate (u_j, u_j'), and, only when present, the relative
rotor angle phi (with a damper on the rotor) and the motor torque T_m (with a
motor time constant). Where each block sits is given by one helper,
:func:`state_layout` (a :class:`StateLayout` of named offsets, also carried in
the parameters as ``P.layout``); nothing indexes the state by bare numbers
outside it. The parameters are the named tuple :class:`Params` (built by
:func:`pack` from plain floats and arrays).

Equations of motion (payload body frame, components; the rotor is
axisymmetric about z, the centre of mass fixed, the damper masses small)::

    J w' + e_z (Izz^R w_s' + d.q'') + w x (J w + e_z (Izz^R w_s + d.q')) + sum_j m_j r_j x a_j
                                                 = -sigma J_t w_t      (total angular momentum)
    Izz^R w_s' + sum_(rotor j) m_j e_z . (r_j x a_j) = -T_z             (rotor about its axis)
    q_i'' + 2 zeta_i w_i q_i' + w_i^2 q_i + d_i w_z' = 0                (hybrid coordinates, Eq. 24)
    m_j n_j . a_j = -k_j u_j - c_j u_j'                                 (each damper along its axis)
    phi' = w_s - w_z                                                    (rotor angle, with a rotor damper)

Damper j (mass m, rest point b, unit axis n, displacement u, all in the frame
of its body) sits at r = C (b + u n) with n_p = C n, C = I on the payload and
C = R_z(phi) on the rotor. Its body turns at Omega = w (payload) or
w_R = (w_x, w_y, w_s) (rotor), so (Kane and Levinson, *Dynamics*, 1985, ch. 2)::

    v = Omega x r + u' n_p
    a = dOmega x r + u'' n_p + kappa,
    kappa = Omega x ((Omega - w) x r) + w x (Omega x r) + 2 u' Omega x n_p

with dOmega = w' or (w_x', w_y', w_s'). The payload dampers enter the
momentum equation in the equivalent form dH_j/dt + w x H_j (H_j = m r x v).
The unknowns (w', q'', u'' and, with a rotor damper, w_s') solve one LAPACK
dgesv per call; without a rotor damper w_s' = -T_z / Izz^R is eliminated
first. J is the rigid inertia: the vehicle's minus every payload damper's
point-mass inertia at rest m (|b|^2 I - b b^T), minus every rotor damper's
rotor-averaged one, the mean over phi of R_z(phi) m (|b|^2 I - b b^T) R_z(phi)^T
= m diag(b_z^2 + rho^2/2, b_z^2 + rho^2/2, rho^2) (rho^2 = b_x^2 + b_y^2), of
which the zz part m rho^2 comes off the rotor's Izz^R instead (J_zz is the
payload's); the rotor's rigid part stays axisymmetric, the rotating
difference is in the damper terms. A rotor damper's rest point in the plane
b_z = 0 with n . (b_x, b_y, 0) = 0 makes the nominal motion an equilibrium.

The despin loop, motor and sensor::

    psi_c = psi + bias         (continuous; psi the azimuth of the payload x-axis about inertial Z)
          = quantize(psi(t_k) + bias + noise_k) held on [t_k, t_k+1)     (:func:`integrate_sensed`)
    x_c' = A_c x_c + e_1 psi_c
    T_c = -on (C_c x_c + D_c psi_c) + T_held - K_r (w_z - w_target)      (commanded, on the payload)
    T_s = clip(T_c, +-T_max)                                             (saturation)
    T_m' = clip((T_s - T_m) / tau_m, +-Tdot_max)   (tau_m > 0), else T_m = T_s    (motor lag, slew limit)
    T_z = T_m + f_v w_rel + f_c tanh(w_rel / w_c),   w_rel = w_s - w_z    (bearing friction)

T_z acts on the payload, -T_z on the rotor; the friction is viscous plus
Coulomb in the smooth (tanh) form, which has no stiction: below w_c it acts
as a stiff viscous term. psi is atan2 of the payload
x-axis's inertial Y and X components, not the integral of omega_z.
Linearised about the nominal motion, this is Eqs. (1)-(4) plus the modes and
payload dampers (:func:`dualspin.core.plant.state_matrices`). The integrator
is scipy's DOP853 tableau and step control, compiled together with the
right-hand side.

Compiled is only what runs per step: one DOP853 loop, the cached entry point
:func:`_dop853` (the right-hand side :func:`_rhs_into` linked in) behind
:func:`integrate`, :func:`integrate_sensed` and :func:`rhs`, and
:func:`_dop853_batch`, which runs :func:`_dop853` itself for N runs over
numba's prange (:func:`integrate_batch`; compiled the first time it is used).
Each is compiled for the type of its parameters, in which the optional parts
of :class:`Params` are None when absent: the rotor dampers, the payload dampers
and the hardware (the motor's limits and lag, the bearing friction, the sensor
bias, the acquisition rate loop and the sampled sensor's hold). A part that is
None is compiled as nothing, so the plain vehicle (no damper, the ideal motor,
a continuous sensor) compiles the least code (a few seconds on a fresh install,
then loaded from numba's cache); a vehicle with other parts compiles its own
specialisation the first time it is simulated, with the same arithmetic, so a
part at its null values (a sampled sensor of a vehicle without hardware runs
with :data:`IDEAL`) gives the same numbers to the bit.
A run's numbers therefore do not depend on the entry, the batch or the
thread. The code is written to compile fast: scalar loops, no array
temporaries, no reference counting, few reassigned locals, few helper
functions (each is compiled, optimised and linked on its own), and the
BLAS/LAPACK routines behind ``np.dot``, ``@`` and ``np.linalg.solve`` called
directly, so the numbers are those of the numpy spellings to the last bit.
What runs once per run (the initial momentum, :func:`series` over the
samples) is numpy, with the same BLAS calls per sample.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from typing import NamedTuple

import numba
import numpy as np
import scipy
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic, overload, register_jitable


def _dop853_coefficients():
    """scipy's DOP853 tableau, the module ``scipy.integrate._ivp.dop853_coefficients``: read from its
    file (it imports numpy only) unless scipy.integrate is imported already, since importing that
    package for it would add 0.1-0.3 s to the start of every simulation."""
    name = "scipy.integrate._ivp.dop853_coefficients"
    path = os.path.join(os.path.dirname(scipy.__file__), "integrate", "_ivp", "dop853_coefficients.py")
    if name in sys.modules or not os.path.isfile(path):
        return importlib.import_module(name)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_c = _dop853_coefficients()

N_STAGES = _c.N_STAGES
RK_A = np.ascontiguousarray(_c.A[:N_STAGES, :N_STAGES])
RK_B = np.ascontiguousarray(_c.B)
RK_C = np.ascontiguousarray(_c.C[:N_STAGES])
RK_E3 = np.ascontiguousarray(_c.E3)
RK_E5 = np.ascontiguousarray(_c.E5)

PAYLOAD, ROTOR = 0, 1            # the body column of a damper row
DAMPER_COLUMNS = ("body", "mass", "px", "py", "pz", "nx", "ny", "nz", "stiffness", "damping")
SERIES_COLUMNS = ("H_X", "H_Y", "H_Z", "torque", "azimuth", "commanded_torque", "loop_input")

# why a compiled run stopped (the third value of the entry points); OK is 0
OK, MAX_STEPS, STEP_TOO_SMALL, NOT_FINITE, SINGULAR = 0, 1, 2, 3, 4
_LINALG = {NOT_FINITE: "Array must not contain infs or NaNs.", SINGULAR: "Matrix is singular to machine precision."}


class StateLayout(NamedTuple):
    """Where each block of the state vector starts (offsets into ``y``) and how long it is.

    Attributes
    ----------
    n_modes, n_controller : int
        Number of flexible modes m and of controller states k.
    has_damper : bool
        Whether any damper is in the state (``n_dampers > 0``).
    quaternion, omega, rotor_rate, q, qdot, controller, damper_u, damper_udot : int
        Start offsets: quaternion [w, x, y, z] (4), payload body rates (3), rotor inertial spin
        rate (1), modal coordinates (m), modal rates (m), controller states (k), and the first
        damper's displacement and rate; damper j's are at ``damper_u + 2 j`` and
        ``damper_udot + 2 j`` (pairs (u_j, u_j'), :meth:`damper`).
    size : int
        Length of the state vector.
    n_dampers : int
        Number of dampers nd (both bodies).
    has_rotor_angle, has_motor_lag : bool
        Whether the relative rotor angle phi (iff a rotor damper exists) and the motor torque T_m
        (iff the motor has a time constant) are in the state.
    rotor_angle, motor_torque : int
        Their offsets (each equal to the next block's start when absent).
    n_unknowns : int
        Size of the linear system solved per call: 3 + m + nd, plus 1 (w_s') with a rotor damper.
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
    n_dampers: int
    has_rotor_angle: bool
    has_motor_lag: bool
    rotor_angle: int
    motor_torque: int
    n_unknowns: int

    def span(self, block: str) -> slice:
        """The slice of ``block`` (a field name above, or ``dampers`` for all the pairs) in the state
        vector (Python side only); ``damper_u`` / ``damper_udot`` step over the pairs."""
        end = self.damper_u + 2 * self.n_dampers
        if block == "damper_u":
            return slice(self.damper_u, end, 2)
        if block == "damper_udot":
            return slice(self.damper_udot, end + 1 if self.n_dampers else self.damper_udot, 2)
        if block == "dampers":
            return slice(self.damper_u, end)
        length = {"quaternion": 4, "omega": 3, "rotor_rate": 1, "q": self.n_modes, "qdot": self.n_modes,
                  "controller": self.n_controller, "rotor_angle": int(self.has_rotor_angle),
                  "motor_torque": int(self.has_motor_lag)}[block]
        start = getattr(self, block)
        return slice(start, start + length)

    def damper(self, j: int) -> tuple[int, int]:
        """Offsets of damper ``j``'s displacement u_j and rate u_j'."""
        if not 0 <= j < self.n_dampers:
            raise IndexError(f"damper {j} of {self.n_dampers}")
        return self.damper_u + 2 * j, self.damper_udot + 2 * j


def state_layout(n_modes: int, n_controller: int, n_dampers=0, rotor_angle: bool = False,
                 motor_lag: bool = False) -> StateLayout:
    """The state layout of a vehicle with ``n_modes`` flexible modes, ``n_controller`` controller
    states, ``n_dampers`` dampers (True counts as one), and optionally the rotor angle and the
    motor torque states.

    Parameters
    ----------
    n_modes, n_controller : int
        m and k.
    n_dampers : int or bool
        nd; the pairs (u_j, u_j') follow the controller states.
    rotor_angle, motor_lag : bool
        Whether phi (a rotor damper exists) and T_m (the motor has a time constant) follow them.

    Returns
    -------
    StateLayout
        The named offsets.
    """
    m, k, nd = int(n_modes), int(n_controller), int(n_dampers)
    if min(m, k, nd) < 0:
        raise ValueError(f"negative block size: {m} modes, {k} controller states, {nd} dampers")
    q = 8
    xc = q + 2 * m
    u = xc + k
    ra = u + 2 * nd
    mt = ra + int(bool(rotor_angle))
    size = mt + int(bool(motor_lag))
    return StateLayout(m, k, nd > 0, 0, 4, 7, q, q + m, xc, u, u + 1, size, nd, bool(rotor_angle), bool(motor_lag),
                       ra, mt, 3 + m + nd + int(bool(rotor_angle)))


class Hardware(NamedTuple):
    """The despin chain's parts beyond the ideal loop (SI; :class:`Params` ``hardware``, module docstring).

    Attributes
    ----------
    torque_limit, rate_limit : float
        Motor torque saturation (N m) and slew-rate limit of the lagged torque (N m/s); inf: none.
    friction_viscous, friction_coulomb, coulomb_rate : float
        Bearing friction f_v (N m s/rad), f_c (N m) and the smooth Coulomb model's rate w_c (rad/s).
    motor_time_constant : float
        Motor lag tau_m (s); 0: none (then ``layout.has_motor_lag`` is False).
    sensor_bias : float
        Azimuth sensor bias (rad), added to psi in the loop's input.
    rate_gain, rate_target : float
        Acquisition rate loop K_r (N m s/rad) and its payload z rate target (rad/s).
    """

    torque_limit: float
    rate_limit: float
    friction_viscous: float
    friction_coulomb: float
    coulomb_rate: float
    motor_time_constant: float
    sensor_bias: float
    rate_gain: float
    rate_target: float


NO_MOTOR = (math.inf, math.inf, 0.0, 0.0, 1e-3, 0.0)    # the ideal motor of :func:`pack`'s ``motor``
IDEAL = Hardware(*NO_MOTOR, 0.0, 0.0, 0.0)             # an ideal motor, no bias, no rate loop


class Params(NamedTuple):
    """Parameters of :func:`rhs` (SI, all float64; numba compiles them as a named tuple).

    The arrays come first (:data:`_ARRAYS`), then the optional parts (None when absent), the
    scalars (:data:`_SCALARS`) and the layout: the order in which :func:`_dop853_batch` rebuilds one
    run's parameters from the stacked batch. Each optional part that is None is compiled away
    (its terms are not in that specialisation of :func:`_dop853`; module docstring). The fields of
    :class:`Hardware` are also attributes of a Params (``P.torque_limit``, ...: :data:`IDEAL`'s
    without hardware).

    Attributes
    ----------
    J : ndarray (3, 3)
        Rigid inertia matrix about the centre of mass, payload frame (the damper masses at rest
        removed; module docstring).
    delta, zeta, omega_f : ndarray (m,)
        Modal coupling delta_i (sqrt of the effective inertia), structural damping ratio and
        cantilever frequency (rad/s) of each flexible mode.
    Ac, Cc : ndarray (k, k), (k,)
        Controller state matrix and output row (the input enters the first state).
    dampers : ndarray (nd, 10)
        One row per damper: body (0 payload, 1 rotor), mass (kg), rest point (3, m, in its body's
        frame), unit axis (3), stiffness (N/m), damping (N s/m) (:data:`DAMPER_COLUMNS`).
    rotor_dampers, payload_dampers : int or None
        The number of dampers on the rotor and on the payload; None for none.
    hardware : Hardware or None
        The motor, the bearing friction, the sensor bias and the rate loop; None for the ideal
        chain (T_z = T_c, psi_c = psi: :data:`IDEAL`) with a continuous sensor. A sampled sensor
        (:func:`integrate_sensed`) runs with hardware (:data:`IDEAL` for None, the same numbers).
    Izz_rotor : float
        Rigid rotor spin-axis inertia Izz^R (without the rotor dampers' point masses).
    Dc : float
        Controller feedthrough.
    controller_on : float
        1.0 closes the pointing loop, 0.0 opens it.
    sigma : float
        Equivalent linear passive damping rate on the transverse rates (1/s).
    torque_held : float
        External despin torque added to the loop's (a sampled-data controller's held output), N m.
    layout : StateLayout
        Where each block of the state sits.
    """

    J: np.ndarray
    delta: np.ndarray
    zeta: np.ndarray
    omega_f: np.ndarray
    Ac: np.ndarray
    Cc: np.ndarray
    dampers: np.ndarray
    rotor_dampers: int | None
    payload_dampers: int | None
    hardware: Hardware | None
    Izz_rotor: float
    Dc: float
    controller_on: float
    sigma: float
    torque_held: float
    layout: StateLayout

    # the first damper's numbers, as the single-damper model named them (0 / zeros without one)
    def _first(self, i, n=1):
        if self.dampers.shape[0] == 0:
            return 0.0 if n == 1 else np.zeros(n)
        return float(self.dampers[0, i]) if n == 1 else self.dampers[0, i:i + n].copy()

    @property
    def damper_mass(self) -> float:
        """The first damper's mass (kg; 0 without a damper)."""
        return self._first(1)

    @property
    def damper_position(self) -> np.ndarray:
        """The first damper's rest point (m)."""
        return self._first(2, 3)

    @property
    def damper_axis(self) -> np.ndarray:
        """The first damper's unit axis."""
        return self._first(5, 3)

    @property
    def damper_stiffness(self) -> float:
        """The first damper's stiffness (N/m)."""
        return self._first(8)

    @property
    def damper_damping(self) -> float:
        """The first damper's damping (N s/m)."""
        return self._first(9)


for _i, _name in enumerate(Hardware._fields):      # P.torque_limit, ...: the hardware's, else IDEAL's
    setattr(Params, _name, property(lambda P, i=_i: (IDEAL if P.hardware is None else P.hardware)[i],
                                    doc=f"``hardware.{_name}`` (:class:`Hardware`; :data:`IDEAL`'s without)."))
del _i, _name
_ARRAYS = Params._fields[:7]
_SCALARS = Params._fields[10:-1]


def pack(J, Izz_rotor, delta, zeta, omega_f, Ac, Cc, Dc, controller_on, sigma=0.0, *,
         damper_mass=0.0, damper_position=(0.0, 0.0, 0.0), damper_axis=(0.0, 0.0, 1.0),
         damper_stiffness=0.0, damper_damping=0.0, dampers=None, motor=None, sensor_bias=0.0,
         rate_gain=0.0, rate_target=0.0, torque_held=0.0, sampled=False) -> Params:
    """Parameters of :func:`rhs` as a :class:`Params` named tuple (plain floats and arrays, SI).

    Parameters
    ----------
    J : array_like (3, 3)
        Rigid inertia matrix (kg m^2; the module docstring says what is removed from the vehicle's).
    Izz_rotor : float
        Rigid rotor spin-axis inertia (kg m^2).
    delta, zeta, omega_f : array_like (m,)
        Modal couplings (sqrt(kg m^2)), structural damping ratios, cantilever frequencies (rad/s).
    Ac, Cc, Dc
        Controller realisation: x_c' = Ac x_c + e_1 psi_c, G psi_c = Cc x_c + Dc psi_c.
    controller_on : float or bool
        Close the pointing loop (1) or open it (0).
    sigma : float
        Equivalent passive damping rate (1/s).
    damper_mass, damper_position, damper_axis, damper_stiffness, damper_damping
        One payload damper's numbers (kg, m, unit axis, N/m, N s/m); ``damper_mass = 0`` means none.
    dampers : array_like (nd, 10), optional
        Any number of dampers, rows [body (0 payload / 1 rotor), mass, px, py, pz, nx, ny, nz,
        stiffness, damping]; not together with ``damper_mass``.
    motor : tuple, optional
        (torque_limit, rate_limit, friction_viscous, friction_coulomb, coulomb_rate, time_constant)
        (N m, N m/s, N m s/rad, N m, rad/s, s; inf allowed for the limits); None: :data:`NO_MOTOR`.
    sensor_bias : float
        Azimuth sensor bias (rad).
    rate_gain, rate_target : float
        Acquisition rate loop: T_c += -rate_gain (w_z - rate_target) (N m s/rad, rad/s).
    torque_held : float
        An external despin torque added to the loop's (N m).
    sampled : bool
        The runs sample the sensor (:func:`integrate_sensed`): ``hardware`` is given even when it is
        :data:`IDEAL`, so that :func:`is_cached` tells of the specialisation the runs use.

    Returns
    -------
    Params
        With ``layout`` = :func:`state_layout` of these sizes, ``hardware`` None when it is
        :data:`IDEAL` (and not ``sampled``).

    Raises
    ------
    ValueError
        Naming the argument: a malformed damper table, a damper axis not of unit length, a
        non-positive mass or torque limit, a rate limit without a time constant.
    """
    f = lambda x: np.array(x, dtype=np.float64, order="C")  # noqa: E731   (writable: one compiled type)
    Cc = f(Cc).reshape(-1)
    k = Cc.size
    delta = f(delta).reshape(-1)
    if dampers is not None and float(damper_mass) != 0.0:
        raise ValueError("dampers: give either the dampers table or the damper_* numbers, not both")
    if dampers is None:
        dampers = [] if float(damper_mass) == 0.0 else [
            [PAYLOAD, damper_mass, *f(damper_position).reshape(3), *f(damper_axis).reshape(3), damper_stiffness,
             damper_damping]]
    D = np.atleast_2d(f(dampers)) if np.size(dampers) else np.zeros((0, len(DAMPER_COLUMNS)))
    if D.ndim != 2 or D.shape[1] != len(DAMPER_COLUMNS):
        raise ValueError(f"dampers: expected a (nd, {len(DAMPER_COLUMNS)}) table, got shape {np.shape(dampers)}")
    if D.shape[0] and not (np.all(np.isfinite(D)) and np.all(np.isin(D[:, 0], (PAYLOAD, ROTOR)))
                           and np.all(D[:, 1] > 0) and np.all(D[:, 8:] >= 0)):
        raise ValueError("dampers: each row needs body 0 or 1, a positive mass, non-negative stiffness and "
                         "damping, finite numbers")
    if D.shape[0] and np.max(np.abs(np.sqrt(np.sum(D[:, 5:8] ** 2, axis=1)) - 1.0)) > 1e-9:
        raise ValueError("dampers: each axis must be a unit vector")
    lim, rate, fv, fc, wc, tau = (float(x) for x in (NO_MOTOR if motor is None else motor))
    if not lim > 0 or not rate > 0:
        raise ValueError("motor: torque_limit and rate_limit must be positive (inf: none)")
    if not (tau >= 0 and math.isfinite(tau)) or (rate != math.inf and tau == 0.0):
        raise ValueError("motor: rate_limit needs a time_constant > 0 (a finite one, >= 0)")
    if not (math.isfinite(fv) and math.isfinite(fc) and fv >= 0 and fc >= 0 and wc > 0):
        raise ValueError("motor: friction_viscous and friction_coulomb must be >= 0, coulomb_rate > 0")
    n_rotor = int(np.sum(D[:, 0] == ROTOR))
    hw = Hardware(lim, rate, fv, fc, wc, tau, float(sensor_bias), float(rate_gain), float(rate_target))
    return Params(f(J), delta, f(zeta).reshape(-1), f(omega_f).reshape(-1), f(np.atleast_2d(Ac).reshape(k, k)), Cc,
                  D, n_rotor or None, (D.shape[0] - n_rotor) or None, None if hw == IDEAL and not sampled else hw,
                  float(Izz_rotor), float(Dc), float(controller_on), float(sigma), float(torque_held),
                  state_layout(delta.size, k, D.shape[0], n_rotor > 0, tau > 0.0))


# --- the compiled part ---------------------------------------------------------------------------
# The kernels allocate nothing (their callers pass the arrays) and are compiled without reference
# counting; the helpers are compiled into their one caller, not as cached dispatchers of their own.
_KERNEL = {"error_model": "numpy", "no_cfunc_wrapper": True, "_nrt": False}
_ENTRY = dict(_KERNEL, cache=True)
_BATCH = dict(_KERNEL, cache=True, parallel=True)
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
def _azimuth(y, i):
    """Azimuth psi of the payload x-axis about inertial Z from the quaternion at ``y[i:i + 4]``."""
    qw, qx, qy, qz = y[i], y[i + 1], y[i + 2], y[i + 3]
    return math.atan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))


def _rotor_damper(R, j, y, P, H, r, M, G, b, ns):
    """Rotor damper j's terms (module docstring): m r x (dOmega x r) and m u'' r x n_p into the
    momentum rows (dOmega = (w_x', w_y', w_s')), their z part into the rotor row ns - 1, its own
    row into M (Fortran order); m r x kappa into G[3j:3j+3]; its right-hand side into b (H and r
    unused: the arguments of :func:`_payload_damper`). ``R`` is ``P.rotor_dampers``: compiled as
    nothing when it is None (no damper on the rotor), so that the model without rotor dampers does
    not compile these terms."""
    L = P.layout
    D = P.dampers
    w0, w1, w2, ws = y[L.omega], y[L.omega + 1], y[L.omega + 2], y[L.rotor_rate]
    dm, jd, js = D[j, 1], 3 + L.n_modes + j, ns - 1
    u, ud = y[L.damper_u + 2 * j], y[L.damper_udot + 2 * j]
    cp, sp = math.cos(y[L.rotor_angle]), math.sin(y[L.rotor_angle])
    e0, e1 = D[j, 2] + u * D[j, 5], D[j, 3] + u * D[j, 6]       # b + u n, rotor frame
    r0, r1, r2 = cp * e0 - sp * e1, sp * e0 + cp * e1, D[j, 4] + u * D[j, 7]
    n0, n1, n2 = cp * D[j, 5] - sp * D[j, 6], sp * D[j, 5] + cp * D[j, 6], D[j, 7]
    p = ws - w2                                                   # phi'
    a0, a1, a2 = w1 * r2 - ws * r1, ws * r0 - w0 * r2, w0 * r1 - w1 * r0        # Omega x r
    v0, v1 = -p * r1, p * r0                                      # (Omega - w) x r (no z part)
    t = 2.0 * ud
    k0 = -ws * v1 + (w1 * a2 - w2 * a1) + t * (w1 * n2 - ws * n1)      # kappa
    k1 = ws * v0 + (w2 * a0 - w0 * a2) + t * (ws * n0 - w0 * n2)
    k2 = (w0 * v1 - w1 * v0) + (w0 * a1 - w1 * a0) + t * (w0 * n1 - w1 * n0)
    rn0, rn1, rn2 = r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0     # r x n_p
    rsq = r0 * r0 + r1 * r1 + r2 * r2
    i00, i11, i22 = dm * (rsq - r0 * r0), dm * (rsq - r1 * r1), dm * (rsq - r2 * r2)
    i01, i02, i12 = -dm * r0 * r1, -dm * r0 * r2, -dm * r1 * r2
    M[0] += i00                 # columns w_x', w_y', w_s' of the momentum rows and of the rotor row
    M[1] += i01
    M[2] += i02
    M[js] += i02
    M[ns] += i01
    M[1 + ns] += i11
    M[2 + ns] += i12
    M[js + ns] += i12
    M[ns * js] += i02
    M[1 + ns * js] += i12
    M[2 + ns * js] += i22
    M[js + ns * js] += i22
    M[ns * jd] = M[jd] = dm * rn0                                  # u'' column, own row
    M[1 + ns * jd] = M[jd + ns] = dm * rn1
    M[2 + ns * jd] = M[js + ns * jd] = M[jd + ns * js] = dm * rn2
    M[jd + ns * jd] = dm
    G[3 * j] = dm * (r1 * k2 - r2 * k1)                            # m r x kappa
    G[3 * j + 1] = dm * (r2 * k0 - r0 * k2)
    G[3 * j + 2] = dm * (r0 * k1 - r1 * k0)
    b[jd] = -D[j, 8] * u - D[j, 9] * ud - dm * (n0 * k0 + n1 * k1 + n2 * k2)


def _payload_damper(R, j, y, P, H, r, M, G, b, ns):
    """Payload damper j's terms (module docstring): m (r x (w x r) + u' r x n) into H, m (|r|^2 I -
    r r^T) and m r x n into M (Fortran order), m u' (n x (w x r) + r x (w x n)) into G[3j:3j+3], its
    right-hand side into b; r is scratch (3). ``R`` is ``P.payload_dampers``: compiled as nothing
    when it is None."""
    L = P.layout
    D = P.dampers
    w0, w1, w2 = y[L.omega], y[L.omega + 1], y[L.omega + 2]
    dm, dn = D[j, 1], D[j, 5:8]
    u, ud, jd = y[L.damper_u + 2 * j], y[L.damper_udot + 2 * j], 3 + L.n_modes + j
    n0, n1, n2 = dn[0], dn[1], dn[2]
    r0, r1, r2 = D[j, 2] + u * n0, D[j, 3] + u * n1, D[j, 4] + u * n2
    a0, a1, a2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0        # w x r
    c0, c1, c2 = w1 * n2 - w2 * n1, w2 * n0 - w0 * n2, w0 * n1 - w1 * n0        # w x n
    rn0, rn1, rn2 = r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0     # r x n
    H[0] += dm * ((r1 * a2 - r2 * a1) + ud * rn0)         # m (r x (w x r) + u' r x n)
    H[1] += dm * ((r2 * a0 - r0 * a2) + ud * rn1)
    H[2] += dm * ((r0 * a1 - r1 * a0) + ud * rn2)
    r[0], r[1], r[2] = r0, r1, r2
    rsq = _dot(r, r)
    M[0] += dm * (rsq - r0 * r0)                          # m (|r|^2 I - r r^T)
    M[ns] += dm * (0.0 - r0 * r1)
    M[2 * ns] += dm * (0.0 - r0 * r2)
    M[1] += dm * (0.0 - r1 * r0)
    M[1 + ns] += dm * (rsq - r1 * r1)
    M[1 + 2 * ns] += dm * (0.0 - r1 * r2)
    M[2] += dm * (0.0 - r2 * r0)
    M[2 + ns] += dm * (0.0 - r2 * r1)
    M[2 + 2 * ns] += dm * (rsq - r2 * r2)
    M[ns * jd] = M[jd] = dm * rn0                          # m r x n, both sides
    M[1 + ns * jd] = M[jd + ns] = dm * rn1
    M[2 + ns * jd] = M[jd + 2 * ns] = dm * rn2
    M[jd + ns * jd] = dm
    s = dm * ud
    G[3 * j] = s * ((n1 * a2 - n2 * a1) + (r1 * c2 - r2 * c1))   # m u' (n x (w x r) + r x (w x n))
    G[3 * j + 1] = s * ((n2 * a0 - n0 * a2) + (r2 * c0 - r0 * c2))
    G[3 * j + 2] = s * ((n0 * a1 - n1 * a0) + (r0 * c1 - r1 * c0))
    r[0], r[1], r[2] = w1 * a2 - w2 * a1, w2 * a0 - w0 * a2, w0 * a1 - w1 * a0    # w x (w x r)
    b[jd] = -D[j, 8] * u - D[j, 9] * ud - dm * _dot(dn, r)


def _nothing(R, j, y, P, H, r, M, G, b, ns):
    return None


@overload(_rotor_damper, jit_options=_KERNEL, strict=False)
def _rotor_damper_typed(R, j, y, P, H, r, M, G, b, ns):
    """:func:`_rotor_damper` compiled, or nothing at all when ``R`` is None."""
    return _nothing if isinstance(R, types.NoneType) else _rotor_damper


@overload(_payload_damper, jit_options=_KERNEL, strict=False)
def _payload_damper_typed(R, j, y, P, H, r, M, G, b, ns):
    """:func:`_payload_damper` compiled, or nothing at all when ``R`` is None."""
    return _nothing if isinstance(R, types.NoneType) else _payload_damper


def _hardware_loop(hw, psi, hold, xc, wr, y, P):
    """The loop's input psi_c (the held sample, else psi + bias), the torque on the payload T_z
    (commanded, rate loop, saturation, motor lag, friction) and T_m' (0 without a motor lag)."""
    L = P.layout
    psi_c = hold[1] if hold[0] != 0.0 else (psi + hw.sensor_bias if hw.sensor_bias != 0.0 else psi)
    tl = -P.controller_on * (_dot(P.Cc, xc) + P.Dc * psi_c) + P.torque_held
    tc = tl - hw.rate_gain * (y[L.omega + 2] - hw.rate_target) if hw.rate_gain != 0.0 else tl
    lim = hw.torque_limit
    ts = lim if tc > lim else (-lim if tc < -lim else tc)        # clip, the identity for lim = inf
    tm = y[L.motor_torque] if L.has_motor_lag else ts
    fr = hw.friction_viscous != 0.0 or hw.friction_coulomb != 0.0
    T = tm + (hw.friction_viscous * wr + hw.friction_coulomb * math.tanh(wr / hw.coulomb_rate)) if fr else tm
    slew = (ts - tm) / hw.motor_time_constant if L.has_motor_lag else 0.0
    rl = hw.rate_limit            # T_m' = clip((T_s - T_m) / tau_m, +-rate_limit)
    return psi_c, T, rl if slew > rl else (-rl if slew < -rl else slew)


def _ideal_loop(hw, psi, hold, xc, wr, y, P):
    """The ideal chain (``hw`` None): psi_c = psi, T_z = T_c, no motor lag."""
    tc = -P.controller_on * (_dot(P.Cc, xc) + P.Dc * psi) + P.torque_held
    return psi, tc, 0.0


def _loop(hw, psi, hold, xc, wr, y, P):
    """psi_c, T_z and T_m' of the despin loop at state y (:func:`_hardware_loop`); ``hw`` is
    ``P.hardware``: only the ideal chain is compiled when it is None."""
    return (_ideal_loop if hw is None else _hardware_loop)(hw, psi, hold, xc, wr, y, P)


@overload(_loop, jit_options=_KERNEL, strict=False)
def _loop_typed(hw, psi, hold, xc, wr, y, P):
    return _ideal_loop if isinstance(hw, types.NoneType) else _hardware_loop


def _hardware_sample(hw, j, every, noise, quantization, y, P, hold, U):
    """With ``every`` > 0, the sensor at output sample j: at a sample instant (j a multiple of
    every) sample k = j // every, quantize(psi + bias + noise[k]) (no noise when ``noise`` is
    empty), goes into the hold; U[j] gets the held value. Returns whether j is a sample instant."""
    if every <= 0:
        return False
    new = j % every == 0
    if new:
        x = _azimuth(y, P.layout.quaternion) + hw.sensor_bias
        xn = x + noise[j // every] if noise.size > 0 else x
        hold[1] = quantization * np.rint(xn / quantization) if quantization > 0.0 else xn
    U[j] = hold[1]
    return new


def _no_sample(hw, j, every, noise, quantization, y, P, hold, U):
    return False


def _sample(hw, j, every, noise, quantization, y, P, hold, U):
    """:func:`_hardware_sample`; compiled as nothing when ``hw`` (``P.hardware``) is None: a run
    without hardware has a continuous sensor (:func:`_run` gives a sampled one :data:`IDEAL`)."""
    return (_no_sample if hw is None else _hardware_sample)(hw, j, every, noise, quantization, y, P, hold, U)


@overload(_sample, jit_options=_KERNEL, strict=False)
def _sample_typed(hw, j, every, noise, quantization, y, P, hold, U):
    return _no_sample if isinstance(hw, types.NoneType) else _hardware_sample


def _row(x, i):
    """x[i], or None for None (a run's optional parameter in :func:`_dop853_batch`)."""
    return None if x is None else x[i]


@overload(_row, jit_options=_KERNEL, strict=False)
def _row_typed(x, i):
    return (lambda x, i: None) if isinstance(x, types.NoneType) else (lambda x, i: x[i])


@register_jitable(**_KERNEL)
def _rhs_into(t, y, P, dy, W, ipiv):
    """dy = dy/dt of the nonlinear model (the module docstring's equations); returns OK, or
    NOT_FINITE / SINGULAR (np.linalg.solve's errors) when the system cannot be solved. The scratch
    W (:func:`_buffers`) holds H (3), r (3), the dampers' rate terms G (3 per damper, at least 3),
    the mass matrix M (ns x ns, Fortran order: M[i, j] at i + ns * j), the right-hand side b (ns),
    which the solve turns into the accelerations, and the sensor's hold (flag, value); ipiv holds
    ns pivots. Every local is assigned once (numba's SSA reconstruction is costly to compile)."""
    L = P.layout
    m, k, nd, rot = L.n_modes, L.n_controller, L.n_dampers, L.has_rotor_angle
    J, dl, zt, wf, D = P.J, P.delta, P.zeta, P.omega_f, P.dampers
    iq, io, iqm, iqd, ic = L.quaternion, L.omega, L.q, L.qdot, L.controller
    qw, qx, qy, qz = y[iq], y[iq + 1], y[iq + 2], y[iq + 3]
    w0, w1, w2 = y[io], y[io + 1], y[io + 2]
    ns = L.n_unknowns
    js = ns - 1                                   # w_s' (with a rotor damper)
    g = 6 + (3 * nd if nd > 1 else 3)
    H, r, G, M, b = W[0:3], W[3:6], W[6:g], W[g:g + ns * ns], W[g + ns * ns:g + ns * ns + ns]
    hold = W[g + ns * ns + ns:g + ns * ns + ns + 2]
    xc = y[ic:ic + k]
    # the loop's input, the commanded torque, the motor, the bearing friction (module docstring)
    psi = _azimuth(y, iq)
    wr = y[L.rotor_rate] - w2
    psi_c, T, dtm = _loop(P.hardware, psi, hold, xc, wr, y, P)
    # H, the total angular momentum (:func:`momentum_body`) without the rotor dampers
    _matvec(J, y[io:io + 3], H)
    H[2] += P.Izz_rotor * y[L.rotor_rate] + _dot(dl, y[iqd:iqd + m])
    for i0 in range(ns * ns):
        M[i0] = 0.0
    for i1 in range(3):
        for j1 in range(3):
            M[i1 + ns * j1] = J[i1, j1]
    for j in range(nd):
        if D[j, 0] == PAYLOAD:
            _payload_damper(P.payload_dampers, j, y, P, H, r, M, G, b, ns)
        else:
            _rotor_damper(P.rotor_dampers, j, y, P, H, r, M, G, b, ns)
    b[0] = -(w1 * H[2] - w2 * H[1])              # -(omega x H)
    b[1] = -(w2 * H[0] - w0 * H[2])
    b[2] = -(w0 * H[1] - w1 * H[0])
    if rot:                                      # w_s' an unknown: the rotor row
        M[2 + ns * js] += P.Izz_rotor
        M[js + ns * js] += P.Izz_rotor
        b[js] = -T
    else:                                        # w_s' = -T / Izz^R eliminated
        b[2] += T
    # equivalent linear passive damping (not momentum conserving): -J_T sigma omega_t
    b[0] -= P.sigma * J[0, 0] * w0
    b[1] -= P.sigma * J[1, 1] * w1
    for j3 in range(nd):
        b[0] -= G[3 * j3]
        b[1] -= G[3 * j3 + 1]
        b[2] -= G[3 * j3 + 2]
        if D[j3, 0] != PAYLOAD:
            b[js] -= G[3 * j3 + 2]
    for i3 in range(m):
        M[2 + ns * (3 + i3)] = dl[i3]
        M[3 + i3 + ns * 2] = dl[i3]
        M[3 + i3 + ns * (3 + i3)] = 1.0
        b[3 + i3] = -2.0 * zt[i3] * wf[i3] * y[iqd + i3] - wf[i3] * wf[i3] * y[iqm + i3]
    for i5 in range(ns * ns):                    # np.linalg.solve's checks
        if not math.isfinite(M[i5]):
            return NOT_FINITE
    for i6 in range(ns):
        if not math.isfinite(b[i6]):
            return NOT_FINITE
    if _gesv(ns, M, b, ipiv) != 0:
        return SINGULAR
    dy[iq] = 0.5 * (-qx * w0 - qy * w1 - qz * w2)
    dy[iq + 1] = 0.5 * (qw * w0 + qy * w2 - qz * w1)
    dy[iq + 2] = 0.5 * (qw * w1 + qz * w0 - qx * w2)
    dy[iq + 3] = 0.5 * (qw * w2 + qx * w1 - qy * w0)
    dy[io], dy[io + 1], dy[io + 2] = b[0], b[1], b[2]
    dy[L.rotor_rate] = b[js] if rot else -T / P.Izz_rotor
    for i4 in range(m):
        dy[iqm + i4] = y[iqd + i4]
        dy[iqd + i4] = b[3 + i4]
    if k > 0:
        _matvec(P.Ac, xc, dy[ic:ic + k])
        dy[ic] += psi_c
    for j4 in range(nd):
        dy[L.damper_u + 2 * j4] = y[L.damper_udot + 2 * j4]
        dy[L.damper_udot + 2 * j4] = b[3 + m + j4]
    if rot:
        dy[L.rotor_angle] = wr
    if L.has_motor_lag:
        dy[L.motor_torque] = dtm
    return OK


@njit(**_ENTRY)
def _dop853(y0, t_out, P, rtol, atol, h0, max_steps, every, noise, quantization, cols, Y, U, K, W, ipiv):
    """DOP853 from ``y0`` sampled on ``t_out`` into Y (row j: the states ``cols`` at t_out[j]): the one
    integrator loop, the compiled entry point of :func:`integrate`, :func:`integrate_sensed` and
    :func:`rhs` (one specialisation per type of P), and what :func:`_dop853_batch` runs per run.

    K holds the stages (the last one at y_new), then y, a spare row, f and the stage's argument; W and
    ipiv are :func:`_rhs_into`'s scratch (the sensor hold in W's last two places). With ``every``
    > 0 (P with hardware) the sensor is sampled at t_out[0], t_out[every], ...
    (:func:`_hardware_sample`, noise[k] for sample k) and held into the loop, and U[j] gets the
    loop's input at t_out[j]. Returns (samples reached, steps, status, next step); status OK,
    MAX_STEPS, STEP_TOO_SMALL or the right-hand side's. With one sample it evaluates f =
    rhs(t_out[0], y0) into K only. Builtins min/max are spelled as the selects they compile to.
    """
    n = y0.size
    S = N_STAGES
    nc = cols.size
    y, f, ys = K[S + 1], K[S + 3], K[S + 4]
    hold = W[W.size - 2:W.size]
    hold[0] = 1.0 if every > 0 else 0.0
    for i0 in range(n):
        y[i0] = y0[i0]
    t = t_out[0]
    h = h0
    steps = 0
    for j in range(t_out.size):
        t_end = t_out[j]
        while t < t_end:
            if steps >= max_steps:
                return j, steps, MAX_STEPS, h
            rest = t_end - t
            hh = rest if rest < h else h                    # min(h, rest)
            last = hh >= rest
            for i1 in range(n):
                K[0, i1] = f[i1]
            for s in range(1, S + 1):                        # the stages, then y_new (stage S) and f there
                for i2 in range(n):
                    d = 0.0
                    for q in range(s):
                        if s < S and RK_A[s, q] != 0.0:
                            d += RK_A[s, q] * K[q, i2]
                        elif s == S:
                            d += RK_B[q] * K[q, i2]
                    ys[i2] = y[i2] + hh * d
                st = _rhs_into(t + (RK_C[s] * hh if s < S else hh), ys, P, K[s], W, ipiv)
                if st != OK:
                    return j, steps, st, h
            e5n = 0.0
            e3n = 0.0
            for i4 in range(n):
                e5 = 0.0
                e3 = 0.0
                for q4 in range(S + 1):
                    e5 += RK_E5[q4] * K[q4, i4]
                    e3 += RK_E3[q4] * K[q4, i4]
                a, c = abs(y[i4]), abs(ys[i4])
                scale = atol + (a if a >= c or a != a else c) * rtol     # np.maximum (NaN first)
                e5n += (e5 / scale) * (e5 / scale)
                e3n += (e3 / scale) * (e3 / scale)
            err = 0.0 if (e5n == 0.0 and e3n == 0.0) else hh * e5n / math.sqrt((e5n + 0.01 * e3n) * n)
            steps += 1
            if err <= 1.0:
                grow = 10.0 if err == 0.0 else 0.9 * err ** -0.125
                factor = grow if grow < 10.0 else 10.0          # min(10, grow)
                t = t_end if last else t + hh
                for i5 in range(n):
                    y[i5] = ys[i5]
                    f[i5] = K[S, i5]
                if not last or factor < 1.0:
                    h = hh * factor
            else:
                shrink = 0.9 * err ** -0.125
                h = hh * (shrink if shrink > 0.2 else 0.2)      # max(0.2, shrink)
            if h < 1e-14 * (1.0 if 1.0 > abs(t) else abs(t)):   # max(|t|, 1)
                return j, steps, STEP_TOO_SMALL, h
        for i6 in range(nc):
            Y[j, i6] = y[cols[i6]]
        sample = _sample(P.hardware, j, every, noise, quantization, y, P, hold, U)
        if j == 0 or sample:                                 # a new sample: f changes with the input
            st2 = _rhs_into(t, y, P, f, W, ipiv)
            if st2 != OK:
                return j + 1, steps, st2, h
    return t_out.size, steps, OK, h


def _hardware_row(x, i):
    """Run i's :class:`Hardware` from row i of the stacked (N, 9) array, or None for None."""
    return None if x is None else Hardware(*x[i])


@overload(_hardware_row, jit_options=_KERNEL, strict=False)
def _hardware_row_typed(x, i):
    if isinstance(x, types.NoneType):
        return lambda x, i: None
    return lambda x, i: Hardware(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], x[i, 6], x[i, 7], x[i, 8])


@njit(**_BATCH)
def _dop853_batch(Y0, t_out, J, delta, zeta, omega_f, Ac, Cc, dampers, rotor_dampers, payload_dampers, hardware, F,
                  layout, rtol, atol, h0, max_steps, every, noise, quantization, cols, Y, U, K, W, ipiv, out):
    """N runs over numba's prange: run i's :class:`Params` rebuilt from row i of the stacked arrays,
    of the optional parts (None: none in any run) and of the scalars F (columns :data:`_SCALARS`),
    then :func:`_dop853` (the same compiled code as a single run) into row i of the outputs and
    buffers; out[i] = (samples reached, steps, status)."""
    for i in prange(Y0.shape[0]):
        P = Params(J[i], delta[i], zeta[i], omega_f[i], Ac[i], Cc[i], dampers[i], _row(rotor_dampers, i),
                   _row(payload_dampers, i), _hardware_row(hardware, i), F[i, 0], F[i, 1], F[i, 2], F[i, 3], F[i, 4],
                   layout)
        j, steps, status, _ = _dop853(Y0[i], t_out, P, rtol, atol, h0, max_steps, every, noise[i], quantization[i],
                                      cols, Y[i], U[i], K[i], W[i], ipiv[i])
        out[i, 0] = j
        out[i, 1] = steps
        out[i, 2] = status


def azimuth(y, P):
    """Sensed azimuth of the payload x-axis about the inertial Z (spin) axis, rad (no bias)."""
    i = P.layout.quaternion
    qw, qx, qy, qz = (float(v) for v in y[i:i + 4])
    return math.atan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))


def torque(y, P, commanded: bool = False, loop_input=None):
    """Despin torque on the payload: T_z actually applied (motor lag, saturation and friction
    included; 0 with nothing on), or with ``commanded`` the loop's command T_c. ``loop_input``:
    the controller's input psi_c when the sensor is sampled (:func:`integrate_sensed`)."""
    u = None if loop_input is None else np.array([float(loop_input)])
    return float(series(np.asarray(y, dtype=np.float64)[None, :], P, u)[0, 5 if commanded else 3])


def momentum_body(y, P):
    """Total angular momentum about the centre of mass, payload-frame components."""
    return _momentum(np.asarray(y, dtype=np.float64)[None, :], P)[0]


def _buffers(P, n, samples, runs=None, columns=None):
    """The arrays :func:`_dop853` fills: Y (samples x columns, default n), U (samples), K (stages +
    5 rows), W and ipiv (LAPACK ints); each with a leading axis of ``runs`` for :func:`_dop853_batch`."""
    ns = P.layout.n_unknowns
    nw = 6 + 3 * max(P.layout.n_dampers, 1) + ns * ns + ns + 2
    lead = () if runs is None else (runs,)
    return (np.empty(lead + (samples, n if columns is None else columns)), np.zeros(lead + (samples,)),
            np.empty(lead + (N_STAGES + 5, n)), np.empty(lead + (nw,)), np.empty(lead + (ns,), dtype=np.int32))


def _vector(x):
    """x as a writable C-contiguous float64 vector (the one type :func:`_dop853` is compiled for)."""
    v = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    return v if v.flags.writeable else v.copy()


def _run(y0, t_out, P, rtol, atol, h0, max_steps, every=0, noise=None, quantization=0.0):
    """One compiled run (:func:`_dop853`); raises np.linalg.LinAlgError when the state stops being
    finite (as np.linalg.solve would). Returns (Y, U, K, samples reached, steps, status, h)."""
    y0, t_out = _vector(y0), _vector(t_out)
    if y0.size != P.layout.size:
        raise ValueError(f"y0: {y0.size} states, the layout of P has {P.layout.size}")
    Y, U, K, W, ipiv = _buffers(P, y0.size, t_out.size)
    noise = np.zeros(0) if noise is None else _vector(noise)
    P = _sensed(P, every > 0)
    j, steps, status, h = _dop853(y0, t_out, P, float(rtol), float(atol), float(h0), int(max_steps), int(every),
                                  noise, float(quantization), np.arange(y0.size, dtype=np.int64), Y, U, K, W, ipiv)
    if status in _LINALG:
        raise np.linalg.LinAlgError(_LINALG[status])
    return Y, U, K, j, steps, status, h


def rhs(t, y, P):
    """dy/dt of the nonlinear model (the module docstring's equations), the loop's input psi + bias."""
    y = _vector(y)
    if numba.config.DISABLE_JIT:        # interpreted (a baseline): the kernel itself, nothing around it
        _, _, K, W, ipiv = _buffers(P, y.size, 1)
        W[-2:] = 0.0
        status = _rhs_into(float(t), y, P, K[0], W, ipiv)
        if status in _LINALG:
            raise np.linalg.LinAlgError(_LINALG[status])
        return K[0]
    K = _run(y, np.full(1, float(t)), P, 1.0, 1.0, 1.0, 0)[2]          # f at t, no step
    return K[N_STAGES + 3].copy()


def _sensed(P, sampled: bool):
    """P as a run that samples the sensor takes it (``sampled``): with hardware, :data:`IDEAL` for None."""
    return P._replace(hardware=IDEAL) if sampled and P.hardware is None else P


def _optional(params) -> tuple:
    """The batch's optional parts: the rotor and the payload damper counts (int64 arrays) and the
    hardware rows (N, 9; :data:`IDEAL` for a run without), each None when no run has it."""
    counts = [[getattr(p, a) for p in params] for a in ("rotor_dampers", "payload_dampers")]
    rotor, payload = (None if all(c is None for c in cs) else np.array([c or 0 for c in cs], dtype=np.int64)
                      for cs in counts)
    hw = None if all(p.hardware is None for p in params) else np.array([p.hardware or IDEAL for p in params],
                                                                          dtype=np.float64)
    return rotor, payload, hw


def is_cached(P=None, batch: bool = False, sensed: bool = False) -> bool:
    """Whether numba's cache (``NUMBA_CACHE_DIR``, else ``__pycache__`` or the user's cache directory)
    holds the compiled single-run integrator (``batch``: the batch integrator) for this source and,
    given ``P``, for its specialisation (which of the rotor dampers, the payload dampers and the
    hardware it has; ``sensed``: a run that samples the sensor, :func:`integrate_sensed`); if not,
    the first :func:`integrate` or :func:`rhs` of the process compiles it (a few seconds;
    :func:`integrate_batch` longer) and caches it. True under NUMBA_DISABLE_JIT, where nothing is
    compiled."""
    cache = getattr(_dop853_batch if batch else _dop853, "_cache", None)
    if cache is None:
        return True
    try:      # numba's index of the cached specialisations, keyed by (argument types, target), empty when stale
        index = cache._cache_file._load_index()
    except Exception:             # a numba whose cache layout differs: say it is not cached
        return False
    if P is None:
        return bool(index)
    P = _sensed(P, sensed)
    if batch:    # the batch's signature: the optional parts are arguments 9-11, None or arrays
        pos, want = slice(9, 12), tuple(numba.typeof(x) for x in _optional([P]))
    else:
        pos, want = slice(2, 3), (numba.typeof(P),)
    return any(tuple(key[0][pos]) == want for key in index)


def integrate(y0, t_out, P, rtol, atol, h0, max_steps):
    """DOP853 (scipy's tableau, error norm and step control) sampled on ``t_out``, from the step ``h0``.

    Returns ``(Y, steps, ok, h)``; on failure Y holds the samples reached; ``h`` is the step the
    controller would take next, so that a run split into segments (:func:`dualspin.simulate.integrate_run`) takes
    the steps of one call. The arguments are converted to the one compiled specialisation's types.
    Raises np.linalg.LinAlgError when the state stops being finite.
    """
    Y, _, _, j, steps, status, h = _run(y0, t_out, P, rtol, atol, h0, max_steps)
    return (Y if j == Y.shape[0] else Y[:j]), steps, status == OK, h


def _sensor_arguments(samples, every, noise, quantization, runs=None):
    """every (int >= 1), noise (float64, (K,) or (runs, K), K = (samples - 1) // every + 1 sensor
    samples; empty: none) and quantization (float >= 0, or (runs,)) checked and converted."""
    every = int(every)
    if every < 1:
        raise ValueError(f"every: the sensor samples every >= 1 output samples, got {every}")
    n_samples = (samples - 1) // every + 1
    shape = (n_samples,) if runs is None else (runs, n_samples)
    if noise is None or np.size(noise) == 0:
        noise = np.zeros(shape[:-1] + (0,))
    else:
        noise = np.ascontiguousarray(noise, dtype=np.float64)
        if noise.ndim != len(shape) or noise.shape[:-1] != shape[:-1] or noise.shape[-1] < n_samples:
            raise ValueError(f"noise: expected shape {shape} (one value per sensor sample), got {noise.shape}")
        noise = np.ascontiguousarray(noise[..., :n_samples])
    q = np.broadcast_to(np.asarray(0.0 if quantization is None else quantization, dtype=np.float64),
                        shape[:-1]).copy()
    if not np.all(q >= 0) or not np.all(np.isfinite(q)):
        raise ValueError(f"quantization: a finite step >= 0 (0: none), got {quantization!r}")
    return every, noise, q


def integrate_sensed(y0, t_out, P, rtol, atol, h0, max_steps, every, noise=None, quantization=0.0):
    """:func:`integrate` with the azimuth sensor sampled and held into the continuous controller.

    The sensor is read at t_out[0], t_out[every], t_out[2 every], ...; sample k gives
    psi_m = quantize(psi + bias + noise[k]) with quantize(x) = q round(x / q) (round half to even,
    q = ``quantization``; 0: none), held (zero-order hold) as the loop's input until the next
    sample, all inside the compiled loop.

    Parameters
    ----------
    y0, t_out, P, rtol, atol, h0, max_steps
        As :func:`integrate`.
    every : int
        Output samples per sensor sample (>= 1): the sample time is every (t_out[1] - t_out[0]) on
        a uniform grid.
    noise : array_like, optional
        noise[k] (rad) added to sample k; at least (len(t_out) - 1) // every + 1 values; None: none.
    quantization : float
        The quantisation step q (rad).

    Returns
    -------
    Y, steps, ok, h
        As :func:`integrate`.
    loop_input : ndarray
        The measurement held at each output sample (the controller's input psi_c there), for
        :func:`series`.
    """
    t_out = _vector(t_out)
    every, noise, q = _sensor_arguments(t_out.size, every, noise, quantization)
    Y, U, _, j, steps, status, h = _run(y0, t_out, P, rtol, atol, h0, max_steps, every, noise, float(q))
    return (Y if j == Y.shape[0] else Y[:j]), steps, status == OK, h, U[:j]


def integrate_batch(Y0, t_out, params, rtol, atol, h0, max_steps, every=0, noise=None, quantization=None,
                    signals=None, loop_input=False):
    """N runs in one compiled call, in parallel over numba's threads (prange over the runs).

    Every run takes the arithmetic of :func:`integrate` (``every`` = 0) or :func:`integrate_sensed`
    (``every`` >= 1), so a run's numbers are the same to the bit alone, in any batch and on any
    number of threads.

    Parameters
    ----------
    Y0 : array_like (N, n)
        Initial states.
    t_out : array_like (S,)
        Output times, shared by the runs.
    params : sequence of Params
        One per run, all of one layout (n states). A part that only some runs have (dampers on a
        body, hardware) is compiled in for all; the others run it with no effect (a count of 0,
        :data:`IDEAL`), to the same numbers.
    rtol, atol, h0, max_steps
        As :func:`integrate`, for each run.
    every : int
        0: the continuous loop; >= 1: the sampled sensor of :func:`integrate_sensed`.
    noise : array_like (N, K), optional
        Per run, the sensor noise of each sample (with ``every`` >= 1).
    quantization : array_like (N,) or float, optional
        Per run, the sensor's quantisation step.
    signals : sequence of int, optional
        The state columns to keep (memory: Y is (N, S, len(signals))); None: all n.
    loop_input : bool
        Also return the controller's input at each output sample, (N, S).

    Returns
    -------
    Y : ndarray (N, S, n or len(signals))
        The samples; NaN after a run stopped.
    steps : ndarray (N,) int
        Steps taken per run.
    ok : ndarray (N,) bool
        Whether the run reached t_out[-1] (False: too many steps, a step too small, the state not
        finite).
    U : ndarray (N, S)
        Only with ``loop_input``.
    """
    params = list(params)
    if not params:
        raise ValueError("params: at least one run")
    L = params[0].layout
    if any(p.layout != L for p in params):
        raise ValueError("params: every run needs the same state layout")
    Y0 = np.ascontiguousarray(Y0, dtype=np.float64)
    t_out = _vector(t_out)
    N = len(params)
    if Y0.shape != (N, L.size):
        raise ValueError(f"Y0: expected shape ({N}, {L.size}), got {Y0.shape}")
    cols = np.arange(L.size, dtype=np.int64) if signals is None else np.array(signals, dtype=np.int64).reshape(-1)
    if cols.size == 0 or cols.min() < 0 or cols.max() >= L.size:
        raise ValueError(f"signals: state indices in [0, {L.size}), got {signals!r}")
    if int(every) == 0:
        if noise is not None or quantization is not None:
            raise ValueError("noise and quantization need every >= 1 (the sampled sensor)")
        every, noise, q = 0, np.zeros((N, 0)), np.zeros(N)
    else:
        every, noise, q = _sensor_arguments(t_out.size, every, noise, quantization, runs=N)
    stack = [np.ascontiguousarray(np.stack([getattr(p, a) for p in params]), dtype=np.float64) for a in _ARRAYS]
    F = np.array([[getattr(p, s) for s in _SCALARS] for p in params], dtype=np.float64)
    Y, U, K, W, ipiv = _buffers(params[0], L.size, t_out.size, runs=N, columns=cols.size)
    out = np.zeros((N, 3), dtype=np.int64)
    _dop853_batch(Y0, t_out, *stack, *_optional([_sensed(p, every > 0) for p in params]), F, L, float(rtol), float(atol), float(h0), int(max_steps), every, noise,
                  q, cols, Y, U, K, W, ipiv, out)
    for i in np.flatnonzero(out[:, 0] < t_out.size):
        Y[i, out[i, 0]:] = np.nan
        U[i, out[i, 0]:] = np.nan
    res = Y, out[:, 1].copy(), out[:, 2] == OK
    return res + (U,) if loop_input else res


SEGMENT_SECONDS = 0.1      # wall time of one compiled segment: Ctrl-C is seen between segments


def _columns(Y, i, n=None):
    """Column i (n=None) or columns i:i+n of the samples Y, C-contiguous (what BLAS takes)."""
    return np.ascontiguousarray(Y[:, i] if n is None else Y[:, i:i + n])


def _momentum(Y, P):
    """:func:`momentum_body` of each row of Y (N x 3): per row the BLAS calls and the arithmetic of
    the compiled right-hand side (np.matmul of stacks calls dgemv / ddot per row), and the rotor
    dampers' m r x v."""
    L = P.layout
    H = np.matmul(P.J, _columns(Y, L.omega, 3)[:, :, None])[:, :, 0]
    ws = _columns(Y, L.rotor_rate)
    H[:, 2] += P.Izz_rotor * ws + np.matmul(_columns(Y, L.qdot, L.n_modes)[:, None, :], P.delta)[:, 0]
    w0, w1, w2 = _columns(Y, L.omega), _columns(Y, L.omega + 1), _columns(Y, L.omega + 2)
    for j, (body, dm, p0, p1, p2, n0, n1, n2, _, _) in enumerate(P.dampers):
        iu, iud = L.damper(j)
        u, ud = _columns(Y, iu), _columns(Y, iud)
        if body == PAYLOAD:
            r0, r1, r2 = p0 + u * n0, p1 + u * n1, p2 + u * n2
            a0, a1, a2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0        # w x r
            H[:, 0] += dm * ((r1 * a2 - r2 * a1) + ud * (r1 * n2 - r2 * n1))          # m (r x (w x r) + u' r x n)
            H[:, 1] += dm * ((r2 * a0 - r0 * a2) + ud * (r2 * n0 - r0 * n2))
            H[:, 2] += dm * ((r0 * a1 - r1 * a0) + ud * (r0 * n1 - r1 * n0))
            continue
        phi = _columns(Y, L.rotor_angle)
        cp, sp = np.cos(phi), np.sin(phi)
        e0, e1 = p0 + u * n0, p1 + u * n1
        r0, r1, r2 = cp * e0 - sp * e1, sp * e0 + cp * e1, p2 + u * n2
        m0, m1 = cp * n0 - sp * n1, sp * n0 + cp * n1
        v0 = w1 * r2 - ws * r1 + ud * m0                                            # Omega x r + u' n_p
        v1 = ws * r0 - w0 * r2 + ud * m1
        v2 = w0 * r1 - w1 * r0 + ud * n2
        H[:, 0] += dm * (r1 * v2 - r2 * v1)
        H[:, 1] += dm * (r2 * v0 - r0 * v2)
        H[:, 2] += dm * (r0 * v1 - r1 * v0)
    return H


def series(Y, P, loop_input=None):
    """Per sample, the columns :data:`SERIES_COLUMNS`: inertial angular momentum (3), the torque
    applied on the payload T_z, the sensed azimuth psi, the commanded torque T_c and the loop's
    input psi_c (``loop_input``, the held measurement of :func:`integrate_sensed`; else psi + bias).

    numpy, not compiled: per sample the same BLAS calls and arithmetic as the compiled model, and
    the C library's atan2 and tanh (as compiled code calls them; numpy's vector loops differ in the
    last bit), so the numbers are those of the compiled right-hand side.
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
    if loop_input is not None:
        psi_c = np.asarray(loop_input, dtype=np.float64).reshape(-1)
        if psi_c.size != Y.shape[0]:
            raise ValueError(f"loop_input: one value per sample ({Y.shape[0]}), got {psi_c.size}")
    else:
        psi_c = psi + P.sensor_bias if P.sensor_bias != 0.0 else psi
    xc = _columns(Y, L.controller, L.n_controller)
    tc = -P.controller_on * (np.matmul(xc[:, None, :], P.Cc)[:, 0] + P.Dc * psi_c) + P.torque_held
    if P.rate_gain != 0.0:
        tc = tc - P.rate_gain * (_columns(Y, L.omega + 2) - P.rate_target)
    lim = P.torque_limit
    tm = _columns(Y, L.motor_torque) if L.has_motor_lag else np.where(tc > lim, lim, np.where(tc < -lim, -lim, tc))
    if P.friction_viscous != 0.0 or P.friction_coulomb != 0.0:
        wr = _columns(Y, L.rotor_rate) - _columns(Y, L.omega + 2)
        tanh = np.frompyfunc(math.tanh, 1, 1)(wr / P.coulomb_rate).astype(np.float64)
        tm = tm + (P.friction_viscous * wr + P.friction_coulomb * tanh)
    out = np.empty((Y.shape[0], len(SERIES_COLUMNS)))
    out[:, :3] = np.matmul(R, H[:, :, None])[:, :, 0]
    out[:, 3] = tm
    out[:, 4] = psi
    out[:, 5] = tc
    out[:, 6] = psi_c
    return out
