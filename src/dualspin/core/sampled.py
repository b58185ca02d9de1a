"""Sampled-data despin loop: the exact z-domain closed loop, its roots and the sampled closed form.

The compensator G(s) is discretised by Tustin's rule (optionally prewarped)
(the discrete controller matrices are given); its output drives a zero-order hold
after a computation delay tau_d <= T. The plant (Eqs. 1-4 plus modes, the
state matrices of :func:`dualspin.plant.state_matrices`) is discretised
*exactly* under that hold:

    x[k+1] = Phi x[k] + Gamma0 u[k] + Gamma1 u[k-1],
    Phi = e^{AT}, Gamma0 = int_0^{T - tau_d} e^{As} ds B, Gamma1 = e^{A(T - tau_d)} int_0^{tau_d} e^{As} ds B.

The closed-loop roots z map back to s = ln(z)/T. The nutation (or mode) root
is identified by continuation in the coupling, as in continuous time: at zero
coupling it is exactly e^{j omega T} of the uncoupled mode, and the eigenvalues
are tracked as the coupling grows to its real value.

The closed form extended to the sampled loop (derivation in
``docs/sampled-data.md``): split the plant into the rest and the mode's dipole,
P(s) = P_R(s) + c/(s^2 + w0^2), c = kappa/((1 - kappa) Izz^P), w0 = w/sqrt(1 - kappa)
(kappa = r or rho). Under the hold the dipole's pulse transfer function has a
pole at z_o = e^{j w0 T} with residue R; to first order

    delta z = -R G_d(z_o) / (1 + G_d(z_o) P_Rd(z_o)),   s = ln(z_o + delta z) / T,

which tends, as T -> 0, to delta s = -j (kappa/(1 - kappa)) w0 H/(2 (1 + H)), the
corrected continuous form to first order in kappa.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from .closedform import structural_tau, tau_net
from .controller import horner
from .plant import PlantParams, state_matrices


def _gammas(A: np.ndarray, B: np.ndarray, T: float, tau_d: float):
    """Phi, Gamma0, Gamma1 of the hold with computation delay (module docstring), of one plant
    (A (n, n), B (n,)) or of a stack of plants (A (..., n, n), B (..., n)): one ``expm`` call
    on the stack of the augmented matrices [[A t, B t], [0, 0]] of every time t needed."""
    n = A.shape[-1]
    ts = (T,) if tau_d == 0 else (T, T - tau_d, tau_d)
    M = np.zeros((len(ts), *A.shape[:-2], n + 1, n + 1))
    for i, t in enumerate(ts):
        M[i, ..., :n, :n], M[i, ..., :n, n] = A * t, B * t
    E = expm(M)
    Phi, G = E[..., :n, :n], E[..., :n, n]
    if tau_d == 0:        # no computation delay: Gamma1 = 0 (and unused, closed_loop_z has no u[k-1])
        return Phi[0], G[0], np.zeros(B.shape)
    return Phi[0], G[1], (Phi[1] @ G[2][..., None])[..., 0]


def closed_loop_z(p: PlantParams, ctrl, T: float, td: float) -> np.ndarray:
    """Closed-loop transition matrix of [plant, u[k-1] (with a compute delay), controller] for the
    discrete controller ``ctrl = (Ac, Bc, Cc, Dc)``, sample time ``T`` and computation delay ``td``;
    for a batch of plants (``p``'s arrays of one shape ``S``, as :func:`_scaled` gives) the stack
    (S..., N, N), the controller's blocks shared."""
    A, B, iz = state_matrices(p)
    Phi, G0, G1 = _gammas(A, B, T, td)
    n = A.shape[-1]
    Ac, Bc, Cc, Dc = ctrl
    k = Ac.shape[0]
    C = np.zeros(n)
    C[iz] = 1.0
    d = 1 if td > 0 else 0
    N = n + d + k
    M = np.zeros((*A.shape[:-2], N, N))
    g_x = float(Dc[0, 0]) * C                            # g = Cc xc + Dc theta, u = -g
    M[..., :n, :n] = Phi - G0[..., :, None] * g_x
    if k:
        M[..., :n, n + d:] = -(G0[..., :, None] * Cc[0])
        M[..., n + d:, :n] = np.outer(Bc[:, 0], C)
        M[..., n + d:, n + d:] = Ac
    if d:
        M[..., :n, n] = G1
        M[..., n, :n] = -g_x
        if k:
            M[..., n, n + d:] = -Cc[0]
    return M


def _scaled(p: PlantParams, eps) -> PlantParams:
    """``p`` with its despin-axis couplings scaled by sqrt(eps) (Ixz, and delta_i via delta_i^2); an
    array ``eps`` gives a batch of plants, one per value (``delta2`` of shape (m, *eps.shape))."""
    return p._replace(Ixz=p.Ixz * np.sqrt(eps), delta2=np.multiply.outer(p.delta2, eps))


def _eigvals(M: np.ndarray) -> list:
    """``np.linalg.eigvals`` of each matrix of the stack M (..., N, N) in one call, as a list over the
    leading axis: real where all a matrix's eigenvalues are (numpy's convention for one matrix)."""
    return [w if (w.imag != 0).any() else w.real for w in np.linalg.eigvals(M)]


def z_roots(p: PlantParams, ctrl, T: float, td: float, starts: list, steps: int = 60):
    """All closed-loop roots (s = ln z / T) and each mode's root by continuation in the coupling:
    ``starts`` is [(name, z at zero coupling)], e.g. e^{j omega_n T} for nutation. The eigenvalues
    along the path (``steps`` couplings up to the real one) are computed in one batch, when a mode
    first needs them."""
    lam = np.linalg.eigvals(closed_loop_z(p, ctrl, T, td))
    modes = {}
    # a flexible mode without coupling (rho = 0, e.g. the uncoupled members of a repeated group,
    # rotate_repeated) keeps its uncoupled root; the others are tracked among the remaining eigenvalues
    fixed = [z0 for name, z0 in starts if name.startswith("flex_modes.")
             and float(p.delta2[int(name.split(".")[1])]) == 0.0]
    path = np.linspace(0, 1, steps + 1)[1:]
    eigs = []                                     # the eigenvalues along the path, shared by the modes

    def eigenvalues(j):
        if not eigs:
            eigs.extend(_eigvals(closed_loop_z(_scaled(p, path), ctrl, T, td)))
        return eigs[j]

    for name, z0 in starts:
        if name.startswith("flex_modes.") and float(p.delta2[int(name.split(".")[1])]) == 0.0:
            modes[name] = complex(np.log(z0) / T)
            continue
        z = z0
        for j in range(path.size):
            ev = eigenvalues(j)
            for zf in fixed:                      # one eigenvalue per uncoupled mode is that mode's
                k = np.argmin(np.abs(ev - zf))
                if abs(ev[k] - zf) <= 1e-9 * abs(zf):
                    ev = np.delete(ev, k)
            z = ev[np.argmin(np.abs(ev - z))]
        modes[name] = complex(np.log(z) / T)
    return np.log(lam.astype(complex)) / T, modes


def uncoupled_starts(p: PlantParams, T: float) -> list:
    """Each mode's closed-loop z root at zero coupling: e^{s T} of its uncoupled root."""
    starts = []
    if p.nutation:
        starts.append(("nutation", np.exp(1j * float(p.omega_n) * T)))
    for i in range(len(p.delta2)):
        w, z = float(p.omega_f[i]), float(p.zeta[i])
        starts.append((f"flex_modes.{i}", np.exp((-z * w + 1j * w * math.sqrt(1 - z * z)) * T)))
    return starts


def _pulse(A, B, C, T, td, z):
    """Pulse transfer function C (zI - Phi)^-1 (Gamma0 + Gamma1 / z) of (A, B, C) under the delayed hold."""
    Phi, G0, G1 = _gammas(A, B, T, td)
    return complex(C @ np.linalg.solve(z * np.eye(A.shape[0]) - Phi, G0 + G1 / z))


def sampled_closed_form(p: PlantParams, ctrl, T: float, td: float, mode: int) -> float:
    """First-order time constant of mode ``mode`` (0 is nutation on a dual-spin vehicle) of the sampled
    loop (module docstring), structural damping of a flexible mode added by Eq. (20)."""
    if p.nutation and mode == 0:
        kappa, w, zeta = float(p.r), float(p.omega_n), 0.0
        rest = p._replace(Ixz=p.Ixz * 0.0)
    else:
        i = mode - (1 if p.nutation else 0)
        kappa, w, zeta = float(p.rho[i]), float(p.omega_f[i]), float(p.zeta[i])
        d2 = p.delta2.copy()
        d2[i] = 0.0
        rest = p._replace(delta2=d2)
    if kappa == 0:
        return math.inf
    w0 = w / math.sqrt(1 - kappa)
    c = kappa / ((1 - kappa) * float(p.Izz))
    zo = np.exp(1j * w0 * T)
    # residue of the dipole's pulse transfer function at z_o
    Ad, Bd, Cd = np.array([[0.0, 1.0], [-w0 * w0, 0.0]]), np.array([0.0, c]), np.array([1.0, 0.0])
    Phi, G0, G1 = _gammas(Ad, Bd, T, td)
    ev, V = np.linalg.eig(Phi)
    k = int(np.argmin(np.abs(ev - zo)))
    Wl = np.linalg.inv(V)
    R = complex((Cd @ V[:, k]) * (Wl[k] @ (G0 + G1 / zo)))
    A, B, iz = state_matrices(rest)
    C = np.zeros(A.shape[0])
    C[iz] = 1.0
    PR = _pulse(A, B, C, T, td, zo)
    Ac, Bc, Cc, Dc = ctrl
    G = complex((Cc @ np.linalg.solve(zo * np.eye(Ac.shape[0]) - Ac, Bc) + Dc)[0, 0]) if Ac.shape[0] else complex(Dc[0, 0])
    dz = -R * G / (1 + G * PR)
    s = np.log(zo + dz) / T
    tau = -1.0 / s.real if s.real != 0 else math.inf
    return float(tau_net(tau, structural_tau(kappa, w, zeta))) if zeta else float(tau)


# --- the digital rigid-body loop of N designs at once -----------------------------------------------

def _tustin(coefs: list, n: int, c: float, N: int) -> np.ndarray:
    """p(s) of degree <= n (coefficient list, highest first, entries floats or (N,) arrays) at
    s = c (z - 1)/(z + 1), times (z + 1)^n: the z-polynomial's coefficients, (N, n + 1), highest first."""
    coefs = [np.atleast_1d(np.asarray(x, float)) for x in coefs]
    a = np.zeros((N, n + 1))                     # a[:, k]: coefficient of s^k
    for j, x in enumerate(reversed(coefs)):
        a[:, j] = np.broadcast_to(x, (N,))
    out = np.zeros((N, n + 1))
    for k in range(n + 1):
        basis = np.polymul(np.poly(np.ones(k)), np.poly(-np.ones(n - k)))       # (z - 1)^k (z + 1)^(n - k)
        out += (a[:, k] * c**k)[:, None] * basis[None, :]
    return out


def digital_loop_polynomials(num: list, den: list, delay, Izz, T: float, td: float, prewarp=None):
    """The discrete rigid-body loop L(z) = G_d(z) P_d(z) of N designs as z-polynomials (N, .), highest
    first: G_d by Tustin's rule (prewarped at ``prewarp`` rad/s if given; a transport delay of G by
    its Pade approximant of order 6, as :func:`dualspin.sampled.discrete_controller`), P_d the payload
    1/(Izz s^2) under the zero-order hold after the computation delay ``td``:

        P_d(z) = [z (z - 1) g0 + (z - 1) g1 + T z h0 + T h1] / [z (z - 1)^2 Izz],
        [g0, h0] = [h^2/2, h], [g1, h1] = [[1, h], [0, 1]] [td^2/2, td], h = T - td.
    """
    from .controller import pade_coefficients, poly_mul

    num, den = list(num), list(den)
    if np.any(delay):
        pn, pd = pade_coefficients(delay, 6)
        num, den = poly_mul(num, pn), poly_mul(den, pd)
    n = len(den) - 1
    c = 2.0 / T if prewarp is None else prewarp / math.tan(prewarp * T / 2)
    N = max(np.size(x) for x in (*num, *den, Izz))
    Nz = _tustin([0.0] * (len(den) - len(num)) + num, n, c, N)
    Dz = _tustin(den, n, c, N)
    h = T - td
    g0, h0 = h * h / 2, h
    g1, h1 = td * td / 2 + h * td, td
    Np = np.array([g0, -g0 + g1 + T * h0, -g1 + T * h1])          # z (z-1) g0 + (z-1) g1 + T z h0 + T h1
    Iz = np.broadcast_to(np.asarray(Izz, float), (Nz.shape[0],))
    Dp = np.array([1.0, -2.0, 1.0, 0.0])                          # z (z - 1)^2
    num_L = np.stack([np.polymul(Nz[i], Np) / Iz[i] for i in range(Nz.shape[0])])
    den_L = np.stack([np.polymul(Dz[i], Dp) for i in range(Dz.shape[0])])
    num_L = np.pad(num_L, ((0, 0), (den_L.shape[1] - num_L.shape[1], 0)))       # one width, highest first
    return num_L, den_L


def _rows_at(P: np.ndarray, z):
    """Polynomials with coefficients P (..., d), highest first, at z (broadcast against P's leading
    axes), by :func:`~dualspin.core.controller.horner` on the coefficient columns."""
    return horner([P[..., k] for k in range(P.shape[-1])], np.asarray(z, complex))


def batch_digital_margins(num: list, den: list, delay, Izz, T: float, td: float, prewarp=None,
                          w_lo: float = 1e-4, n_grid: int = 2000) -> list:
    """The :class:`~dualspin.core.margins.Margins` of N digital rigid-body loops (one per design), with
    the conventions of :func:`~dualspin.core.margins.discrete_loop_margins`: crossings on a logarithmic
    grid of the unit circle up to pi/T refined on L(e^{j w T}); the unstable closed-loop roots
    (|z| >= 1) counted from the roots of D(z) + K N(z) between the gains of the phase crossovers."""
    from .margins import _crossings, frequency_grid, margins_from_crossings, probe_gains

    Nl, Dl = digital_loop_polynomials(num, den, delay, Izz, T, td, prewarp)
    N = Nl.shape[0]
    nyq = math.pi / T
    w = frequency_grid(w_lo, nyq, n_grid)
    w[-1] = nyq

    def L(i, v):                                   # loops i at frequencies v, elementwise
        z = np.exp(1j * np.asarray(v, float) * T)
        return _rows_at(Nl[i], z) / _rows_at(Dl[i], z)

    z = np.exp(1j * w * T)[None, :]
    cr = _crossings(w, _rows_at(Nl[:, None, :], z) / _rows_at(Dl[:, None, :], z), None, np.zeros(N, int), L)
    end = (_rows_at(Nl, -1.0) / _rows_at(Dl, -1.0)).real          # z = -1, the Nyquist frequency
    out = []
    for i in range(N):
        gi, pi_ = cr.gc_idx == i, cr.pc_idx == i
        pc_w, pc_x = cr.pc_w[pi_], cr.pc_x[pi_]
        if end[i] < 0:
            pc_w, pc_x = np.append(pc_w, nyq), np.append(pc_x, end[i])
        K = np.unique(-1.0 / pc_x)
        Z = np.array([int(np.sum(np.abs(np.roots(_trim(Dl[i] + k * Nl[i]))) >= 1.0)) for k in probe_gains(K)])
        outside = int(np.sum(np.abs(np.roots(_trim(Dl[i]))) > 1 + 1e-9))
        out.append(margins_from_crossings(cr.gc_w[gi], cr.gc_H[gi], pc_w, pc_x, K, np.diff(Z), int(Z[0]), outside))
    return out


def _trim(p: np.ndarray) -> np.ndarray:
    nz = np.nonzero(np.abs(p) > 0)[0]
    return p[nz[0]:] if nz.size else p
