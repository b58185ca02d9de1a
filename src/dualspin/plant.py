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

import math
from dataclasses import dataclass

import control
import numpy as np

from .vehicle import DualSpinVehicle

MODELS = ("coupled", "eq24")


@dataclass(frozen=True)
class Dipole:
    """One mode's uncoupled polynomial ``w`` and coupling polynomial ``c`` (highest power first)."""

    name: str
    w: np.ndarray
    c: np.ndarray


def dipoles(vehicle: DualSpinVehicle, passive: bool = True) -> list[Dipole]:
    """The dipoles of ``vehicle``: nutation first (if any), then each flexible mode."""
    out = []
    if vehicle.has_nutation:
        sig = vehicle.passive.rate if (passive and vehicle.passive) else 0.0
        wn2 = vehicle.omega_n**2
        out.append(Dipole("nutation", np.array([1.0, 2 * sig, sig * sig + wn2]),
                          vehicle.r * np.array([1.0, sig, 0.0])))
    for i, (m, rho) in enumerate(zip(vehicle.flex_modes, vehicle.rhos)):
        w = m.omega
        out.append(Dipole(f"flex_modes.{i}", np.array([1.0, 2 * m.zeta * w, w * w]),
                          rho * np.array([1.0, 0.0, 0.0])))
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


def stiffness_values(vehicle: DualSpinVehicle, s, eps=1.0, model: str = "coupled",
                     passive: bool = True, exclude: int | None = None):
    """Evaluate (W(s), S(s; eps)) at complex ``s`` (broadcasts).

    ``eps`` scales every coupling (r and each rho): at eps = 0 each mode
    sits at its uncoupled root, at eps = 1 the model is the real one; this is
    the homotopy used to identify roots. Exact at the uncoupled roots
    themselves (no division by w_k). ``exclude`` drops one dipole (the mode
    of interest) from both W and S, leaving the composite loop of the
    closed form.
    """
    s = np.asarray(s, complex)
    dps = [d for k, d in enumerate(dipoles(vehicle, passive)) if k != exclude]
    return _combine([np.polyval(d.w, s) for d in dps],
                    [eps * np.polyval(d.c, s) for d in dps], model,
                    np.multiply, np.subtract, np.ones_like(s))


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
    v = vehicle
    nm = len(v.flex_modes)
    nut = v.has_nutation
    # generalised velocities: [wx, wy]? , wz, eta_1..eta_m ; positions: theta, q_1..q_m
    nv = (2 if nut else 0) + 1 + nm
    iz = 2 if nut else 0
    M = np.zeros((nv, nv))
    Fv = np.zeros((nv, nv))       # force from velocities
    Fp = np.zeros((nv, 1 + nm))   # force from positions
    Bv = np.zeros(nv)
    if nut:
        h = v.rotor_momentum
        sig = v.passive.rate if (passive and v.passive) else 0.0
        M[0, 0], M[1, 1] = v.Ixx, v.Iyy
        M[0, iz] = M[iz, 0] = -v.Ixz_payload
        Fv[0, 1], Fv[1, 0] = -h, h
        Fv[0, 0], Fv[1, 1] = -v.Ixx * sig, -v.Iyy * sig
    M[iz, iz] = v.Izz_payload
    Bv[iz] = 1.0
    for i, m in enumerate(v.flex_modes):
        j = iz + 1 + i
        d = math.sqrt(m.effective_inertia)
        M[iz, j] = M[j, iz] = d
        M[j, j] = 1.0
        Fv[j, j] = -2 * m.zeta * m.omega
        Fp[j, 1 + i] = -m.omega**2
    Minv = np.linalg.inv(M)
    # assemble in the order of state_names
    names = state_names(vehicle)
    n = len(names)
    pos_idx = [names.index("theta_z")] + [names.index(f"q{i}") for i in range(nm)]
    vel_idx = (([0, 1] if nut else []) + [names.index("omega_z")]
               + [names.index(f"q{i}_dot") for i in range(nm)])
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    Av = Minv @ Fv
    Ap = Minv @ Fp
    for a, ia in enumerate(vel_idx):
        for b, ib in enumerate(vel_idx):
            A[ia, ib] = Av[a, b]
        for b, ib in enumerate(pos_idx):
            A[ia, ib] = Ap[a, b]
        B[ia, 0] = (Minv @ Bv)[a]
    for p, vi in zip(pos_idx, vel_idx[iz:]):
        A[p, vi] = 1.0
    C = np.zeros((1, n))
    C[0, names.index("theta_z")] = 1.0
    if rotor and nut:
        A = np.pad(A, ((0, 1), (0, 1)))
        B = np.vstack([B, [[-1.0 / v.Izz_rotor]]])
        C = np.pad(C, ((0, 0), (0, 1)))
        names = names + ["omega_s"]
    return control.ss(A, B, C, 0, states=names, inputs=["T_z"], outputs=["theta_z"])
