"""Plant dynamics: Eqs. (6)-(8) and (24) as transfer functions, and the state
space of Eqs. (1)-(4) plus hybrid-coordinate flexible modes.

Everything derives from one description of the vehicle, its *dipoles*: each
mode ``k`` (the nutation mode, each flexible mode) contributes an uncoupled
mode polynomial ``w_k(s)`` and a coupling polynomial ``c_k(s)``:

* nutation:  ``w = (s + sigma)^2 + omega_n^2``, ``c = r s (s + sigma)``
  (sigma = 1/tau_passive, the equivalent linear passive damper; 0 in Eq. 6)
* flex mode: ``w = s^2 + 2 zeta omega_f s + omega_f^2``, ``c = rho s^2``

The payload azimuth then obeys ``theta_z / T_z = W / (Izz^P s^2 S)`` with
``W = prod w_k`` and

* the exact coupled plant (eliminating Eqs. 1-4 and the modal equations)
  ``S = W - sum_k c_k prod_{j != k} w_j``, i.e.
  ``Izz^P s^2 (1 - sum_k c_k / w_k) theta_z = T_z``;
* the paper's Eq. (24), a product of dipoles, ``S = prod_k (w_k - c_k)``.

The two coincide with a single dipole; with nutation *and* modes they
differ by cross terms of order r rho. :func:`state_space` builds the model
independently from the mass matrix; the tests check it against
:func:`plant_tf`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import control
import numpy as np

from .vehicle import DualSpinVehicle

MODELS = ("coupled", "eq24")


class PlantParams(NamedTuple):
    """The plant's parameters as SI arrays of one shape (a scalar design or a batch of N).

    ``delta2``, ``zeta`` and ``omega_f`` have a leading axis over the flexible modes.
    """

    nutation: bool
    Izz: np.ndarray
    Ixx: np.ndarray
    Iyy: np.ndarray
    Ixz: np.ndarray
    h: np.ndarray            # rotor momentum Izz^R omega_so
    sigma: np.ndarray        # passive damping rate 1/tau_passive (0: none)
    delta2: np.ndarray       # (m, ...) modal effective inertias
    zeta: np.ndarray         # (m, ...)
    omega_f: np.ndarray      # (m, ...) rad/s

    @property
    def omega_n(self):
        """Eq. (5)."""
        return self.h / np.sqrt(self.Ixx * self.Iyy)

    @property
    def r(self):
        """(Ixz^P)^2 / (Izz^P Ixx)."""
        return self.Ixz**2 / (self.Izz * self.Ixx)

    @property
    def rho(self):
        """(m, ...) delta_f^2 / Izz^P."""
        return self.delta2 / self.Izz


def plant_params(vehicle: DualSpinVehicle, passive: bool = True) -> PlantParams:
    """The :class:`PlantParams` of one vehicle (0-d arrays)."""
    v = vehicle
    nut = v.has_nutation
    sig = v.passive.rate if (passive and v.passive and nut) else 0.0
    f = np.array
    m = v.flex_modes
    return PlantParams(nut, f(v.Izz_payload), f(v.Ixx if nut else np.nan), f(v.Iyy if nut else np.nan),
                       f(v.Ixz_payload), f(v.rotor_momentum), f(sig),
                       f([x.effective_inertia for x in m], float), f([x.zeta for x in m], float),
                       f([x.omega for x in m], float))


def _as_params(obj, passive: bool) -> PlantParams:
    return obj if isinstance(obj, PlantParams) else plant_params(obj, passive)


def _coefs(*c):
    return np.stack(np.broadcast_arrays(*[np.asarray(x, float) for x in c]))


@dataclass(frozen=True)
class Dipole:
    """One mode's uncoupled polynomial ``w`` and coupling polynomial ``c`` (highest power first;
    each coefficient an array for a batch)."""

    name: str
    w: np.ndarray
    c: np.ndarray


def dipoles(vehicle, passive: bool = True) -> list[Dipole]:
    """The dipoles of a vehicle (or :class:`PlantParams`): nutation first (if any), then each mode."""
    p = _as_params(vehicle, passive)
    out = []
    if p.nutation:
        sig, wn2, r = p.sigma, p.omega_n**2, p.r
        out.append(Dipole("nutation", _coefs(1.0, 2 * sig, sig * sig + wn2), _coefs(r, r * sig, 0.0)))
    for i in range(len(p.delta2)):
        w, rho = p.omega_f[i], p.rho[i]
        out.append(Dipole(f"flex_modes.{i}", _coefs(1.0, 2 * p.zeta[i] * w, w * w), _coefs(rho, 0.0, 0.0)))
    return out


def _combine(ws, cs, model, mul, sub, one):
    """(W, S) from uncoupled terms ``ws`` and couplings ``cs`` (values or polynomials).

    W = prod w_k; coupled: S = W - sum_k c_k prod_{j != k} w_j;
    Eq. 24: S = prod_k (w_k - c_k). Never divides by a w_k.
    """
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    W = one
    for w in ws:
        W = mul(W, w)
    if model == "eq24":
        S = one
        for w, c in zip(ws, cs):
            S = mul(S, sub(w, c))
        return W, S
    S = W
    for k, c in enumerate(cs):
        term = c
        for j, w in enumerate(ws):
            if j != k:
                term = mul(term, w)
        S = sub(S, term)
    return W, S


def stiffness_polynomials(vehicle: DualSpinVehicle, model: str = "coupled",
                          passive: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Polynomials (W, S) with theta_z/T_z = W / (Izz^P s^2 S) for ``model``."""
    dps = dipoles(vehicle, passive)
    return _combine([d.w for d in dps], [d.c for d in dps], model,
                    np.polymul, np.polysub, np.array([1.0]))


def plant_tf(vehicle: DualSpinVehicle, model: str = "coupled", passive: bool = True) -> control.TransferFunction:
    """theta_z / T_z with every mode: exact coupled (default) or Eq. (24)'s product."""
    W, S = stiffness_polynomials(vehicle, model, passive)
    return control.tf(W, vehicle.Izz_payload * np.polymul([1.0, 0.0, 0.0], S))


def eq6_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (6): theta_z/T_z = (s^2 + omega_n^2) / [Izz^P s^2 ((1 - r) s^2 + omega_n^2)]."""
    _need_nutation(vehicle)
    wn2, r = vehicle.omega_n**2, vehicle.r
    return control.tf([1.0, 0.0, wn2], vehicle.Izz_payload * np.array([1 - r, 0.0, wn2, 0.0, 0.0]))


def eq7_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (7): omega_x/T_z = (Ixz^P s / Ixx) / [Izz^P ((1 - r) s^2 + omega_n^2)]."""
    _need_nutation(vehicle)
    wn2, r = vehicle.omega_n**2, vehicle.r
    return control.tf([vehicle.Ixz_payload / vehicle.Ixx, 0.0],
                      vehicle.Izz_payload * np.array([1 - r, 0.0, wn2]))


def eq8_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (8): omega_z/omega_x = (s^2 + omega_n^2) / (s^2 Ixz^P / Ixx); needs Ixz^P != 0."""
    _need_nutation(vehicle)
    if vehicle.Ixz_payload == 0:
        raise ValueError("Eq. 8 is undefined for Ixz_payload = 0 (no coupling path)")
    return control.tf([1.0, 0.0, vehicle.omega_n**2],
                      [vehicle.Ixz_payload / vehicle.Ixx, 0.0, 0.0])


def eq24_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (24): D_f(s) = D_R(s) prod_f (s^2 + 2 xi w s + w^2)/((1 - rho) s^2 + 2 xi w s + w^2)."""
    return plant_tf(vehicle, "eq24", passive=False)


def _need_nutation(vehicle):
    if not vehicle.has_nutation:
        raise ValueError("a single-axis body has no nutation mode")


def state_names(vehicle: DualSpinVehicle, rotor: bool = False) -> list[str]:
    """State order of :func:`state_space`."""
    names = ["omega_x", "omega_y"] if vehicle.has_nutation else []
    names += ["theta_z", "omega_z"]
    for i in range(len(vehicle.flex_modes)):
        names += [f"q{i}", f"q{i}_dot"]
    if rotor and vehicle.has_nutation:
        names.append("omega_s")
    return names


def state_matrices(p: PlantParams) -> tuple[np.ndarray, np.ndarray, int]:
    """Stacked (A, B) of the plant for every design of ``p`` (shape (..., n, n) and (..., n)),
    in the state order of :func:`state_names`, and the index of theta_z. See :func:`state_space`."""
    nm = len(p.delta2)
    shape = np.broadcast(p.Izz, p.Ixx, p.Ixz, p.h, p.sigma, *p.delta2, *p.omega_f).shape
    iz = 2 if p.nutation else 0
    nv = iz + 1 + nm                               # velocities [wx, wy]?, wz, eta_1..eta_m
    M = np.zeros(shape + (nv, nv))
    Fv = np.zeros(shape + (nv, nv))                # generalised force from velocities
    Fp = np.zeros(shape + (nv, 1 + nm))            # ... from positions theta, q_1..q_m
    if p.nutation:
        M[..., 0, 0], M[..., 1, 1] = p.Ixx, p.Iyy
        M[..., 0, iz] = M[..., iz, 0] = -p.Ixz
        Fv[..., 0, 1], Fv[..., 1, 0] = -p.h, p.h
        Fv[..., 0, 0], Fv[..., 1, 1] = -p.Ixx * p.sigma, -p.Iyy * p.sigma
    M[..., iz, iz] = p.Izz
    for i in range(nm):
        j = iz + 1 + i
        M[..., iz, j] = M[..., j, iz] = np.sqrt(p.delta2[i])
        M[..., j, j] = 1.0
        Fv[..., j, j] = -2 * p.zeta[i] * p.omega_f[i]
        Fp[..., j, 1 + i] = -p.omega_f[i] ** 2
    Minv = np.linalg.inv(M)
    # state order: [wx, wy]?, theta, wz, (q_i, q_i_dot)...
    pos = [iz] + [iz + 2 + 2 * i for i in range(nm)]
    vel = ([0, 1] if p.nutation else []) + [iz + 1] + [iz + 3 + 2 * i for i in range(nm)]
    n = iz + 2 + 2 * nm
    A = np.zeros(shape + (n, n))
    B = np.zeros(shape + (n,))
    A[..., np.ix_(vel, vel)[0], np.ix_(vel, vel)[1]] = Minv @ Fv
    A[..., np.ix_(vel, pos)[0], np.ix_(vel, pos)[1]] = Minv @ Fp
    B[..., vel] = Minv[..., :, iz]
    A[..., pos, vel[iz:]] = 1.0
    return A, B, iz


def state_space(vehicle: DualSpinVehicle, passive: bool = True, rotor: bool = False) -> control.StateSpace:
    """Linear state space of Eqs. (1)-(4) plus hybrid-coordinate modes, input T_z, output theta_z.

    Built from the mass matrix, independently of :func:`plant_tf`::

        Ixx w'x - Ixz w'z              = -h wy - Ixx sigma wx      (1)
        Iyy w'y                        =  h wx - Iyy sigma wy      (2)
        -Ixz w'x + Izz w'z + sum d_i q''_i = T_z                   (3)
        d_i w'z + q''_i + 2 z_i w_i q'_i + w_i^2 q_i = 0            (hybrid coordinates)
        Izz^R w's = -T_z                                           (4, only if ``rotor``)

    with h = Izz^R omega_so, d_i = delta_i and sigma = 1/tau_passive (if
    ``passive``). The rotor rate (Eq. 4) does not feed back at first order;
    it is left out unless asked for, since its pole at s = 0 is not part of
    the loop.
    """
    A, B, iz = state_matrices(plant_params(vehicle, passive))
    B = B[:, None]
    names = state_names(vehicle)
    C = np.zeros((1, len(names)))
    C[0, iz] = 1.0
    if rotor and vehicle.has_nutation:
        A = np.pad(A, ((0, 1), (0, 1)))
        B = np.vstack([B, [[-1.0 / vehicle.Izz_rotor]]])
        C = np.pad(C, ((0, 0), (0, 1)))
        names = names + ["omega_s"]
    return control.ss(A, B, C, 0, states=names, inputs=["T_z"], outputs=["theta_z"])
