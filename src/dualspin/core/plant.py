"""The linear plant as arrays: dipoles, stiffness polynomials, state matrices (SI).

Every mode ``k`` (the nutation mode, each flexible mode) contributes an
uncoupled mode polynomial ``w_k(s)`` and a coupling polynomial ``c_k(s)``:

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
differ by cross terms of order r rho. :func:`state_matrices` builds the model
independently from the mass matrix; the tests check one against the other.
Pure numpy: every parameter is an array of one shape (a design or N designs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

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


def _coefs(*c):
    return np.stack(np.broadcast_arrays(*[np.asarray(x, float) for x in c]))


@dataclass(frozen=True)
class Dipole:
    """One mode's uncoupled polynomial ``w`` and coupling polynomial ``c`` (highest power first;
    each coefficient an array for a batch)."""

    name: str
    w: np.ndarray
    c: np.ndarray


def dipoles(p: PlantParams) -> list[Dipole]:
    """The dipoles of the plant ``p``: nutation first (if any), then each flexible mode."""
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


def state_matrices(p: PlantParams) -> tuple[np.ndarray, np.ndarray, int]:
    """Stacked (A, B) of the plant for every design of ``p`` (shape (..., n, n) and (..., n)),
    in the state order of :func:`state_names`, and the index of theta_z.

    Built from the mass matrix, independently of the dipoles::

        Ixx w'x - Ixz w'z              = -h wy - Ixx sigma wx      (1)
        Iyy w'y                        =  h wx - Iyy sigma wy      (2)
        -Ixz w'x + Izz w'z + sum d_i q''_i = T_z                   (3)
        d_i w'z + q''_i + 2 z_i w_i q'_i + w_i^2 q_i = 0            (hybrid coordinates)

    with h = Izz^R omega_so, d_i = delta_i and sigma = 1/tau_passive.
    """
    nm = len(p.delta2)
    shape = np.broadcast_shapes(*(np.shape(x) for x in (p.Izz, p.Ixx, p.Ixz, p.h, p.sigma)),
                                np.shape(p.delta2)[1:], np.shape(p.omega_f)[1:])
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


def state_names(nutation: bool, n_modes: int) -> list[str]:
    """State order of :func:`state_matrices`."""
    names = ["omega_x", "omega_y"] if nutation else []
    names += ["theta_z", "omega_z"]
    for i in range(n_modes):
        names += [f"q{i}", f"q{i}_dot"]
    return names
