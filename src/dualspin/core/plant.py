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

**Dampers.** A spring-mass-dashpot damper on the despun payload (mass m at
rest point b, sliding along the unit axis n, spring k, dashpot c) adds one
degree of freedom u. Linearised about the nominal motion (payload despun,
rotor at omega_so, everything else zero; the payload frame is then
non-rotating, so the linear model is time-invariant) the nonlinear model of
:mod:`dualspin.core.nonlinear` gives, with g = m (b x n) (kg m)::

    J w' + e_z sum_i d_i q''_i + g u'' = -h e_z x w + T_z e_z     (Eqs. 1-3 plus the damper)
    g . w' + m u'' + c u' + k u = 0                                (the damper mass along n)

J is the total inertia at rest, the ``[vehicle]`` matrix (it includes the
damper mass at rest: the nonlinear model's rigid remainder J - m(|b|^2 I - b b^T)
plus the point mass at u = 0), so the point mass's own products of inertia
at rest cancel and only Ixz remains. The transverse components g_x, g_y
couple the damper to nutation, g_z to the despin axis (and so to the loop
and to the flexible modes). There are no centrifugal terms: the payload
does not rotate in the nominal motion. A damper is not a dipole of
theta_z / T_z (it couples to three axes); :func:`polynomial_matrix` gives the
plant as a polynomial matrix for any number of dampers, of which
:mod:`dualspin.core.charfn` takes the determinant.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

MODELS = ("coupled", "eq24")


class PlantParams(NamedTuple):
    """The plant's parameters as SI arrays of one shape (a scalar design or a batch of N).

    ``delta2``, ``zeta`` and ``omega_f`` have a leading axis over the flexible modes; the
    ``damper_*`` arrays a leading axis over the payload dampers (None: no damper; position and
    axis then a second axis of 3). The inertias include the dampers' mass at rest.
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
    # payload dampers (None: none); leading axis over the dampers, a second axis of 3 for vectors
    damper_mass: np.ndarray | None = None        # (d, ...) kg
    damper_position: np.ndarray | None = None    # (d, 3, ...) m, rest point from the centre of mass
    damper_axis: np.ndarray | None = None        # (d, 3, ...) unit vector, payload frame
    damper_stiffness: np.ndarray | None = None   # (d, ...) N/m
    damper_damping: np.ndarray | None = None     # (d, ...) N s/m
    # rotor dampers (None: none), the same layout in the rotor frame (rest point in the plane z = 0,
    # axis without a radial component); ``spin`` the rotor's relative rate Omega (rad/s) that makes
    # their coefficients periodic (:func:`periodic_matrices`)
    rotor_damper_mass: np.ndarray | None = None        # (d, ...) kg
    rotor_damper_position: np.ndarray | None = None    # (d, 3, ...) m, rotor frame
    rotor_damper_axis: np.ndarray | None = None        # (d, 3, ...) unit vector, rotor frame
    rotor_damper_stiffness: np.ndarray | None = None   # (d, ...) N/m
    rotor_damper_damping: np.ndarray | None = None     # (d, ...) N s/m
    spin: np.ndarray | None = None                     # (...) rad/s, the rotor's rate relative to the payload

    @property
    def n_rotor_dampers(self) -> int:
        """Number of rotor dampers (0 when ``rotor_damper_mass`` is None)."""
        return 0 if self.rotor_damper_mass is None else int(np.shape(self.rotor_damper_mass)[0])

    @property
    def has_rotor_damper(self) -> bool:
        return self.n_rotor_dampers > 0

    @property
    def n_dampers(self) -> int:
        """Number of payload dampers (0 when ``damper_mass`` is None)."""
        return 0 if self.damper_mass is None else int(np.shape(self.damper_mass)[0])

    @property
    def has_damper(self) -> bool:
        return self.n_dampers > 0

    @property
    def damper_coupling(self) -> np.ndarray:
        """(d, 3, ...) d_j = sqrt(m_j) (b_j x n_j), kg^(1/2) m: the damper's coupling vector in the
        mass-normalised coordinate sqrt(m) u (its outer product with itself is m (b x n)(b x n)^T)."""
        b, n = np.asarray(self.damper_position, float), np.asarray(self.damper_axis, float)
        cross = np.stack([b[:, 1] * n[:, 2] - b[:, 2] * n[:, 1], b[:, 2] * n[:, 0] - b[:, 0] * n[:, 2],
                          b[:, 0] * n[:, 1] - b[:, 1] * n[:, 0]], axis=1)
        return np.sqrt(np.asarray(self.damper_mass, float))[:, None] * cross

    @property
    def damper_omega2(self) -> np.ndarray:
        """(d, ...) k/m, the square of the damper's frequency on the non-rotating payload (rad/s)^2."""
        return np.asarray(self.damper_stiffness, float) / np.asarray(self.damper_mass, float)

    @property
    def damper_rate(self) -> np.ndarray:
        """(d, ...) c/m in 1/s (twice the damper's zeta omega_d)."""
        return np.asarray(self.damper_damping, float) / np.asarray(self.damper_mass, float)

    def without_dissipation(self) -> "PlantParams":
        """The plant with the passive dissipation off: sigma = 0 and every damper locked at its rest
        point (u = 0; its mass stays in the inertias). The loop-only model of the results table."""
        return self._replace(sigma=np.zeros_like(self.sigma), damper_mass=None, damper_position=None,
                             damper_axis=None, damper_stiffness=None, damper_damping=None,
                             **self.ROTOR_NONE)

    ROTOR_NONE = {"rotor_damper_mass": None, "rotor_damper_position": None, "rotor_damper_axis": None,
                  "rotor_damper_stiffness": None, "rotor_damper_damping": None}

    def without_rotor_dampers(self) -> "PlantParams":
        """The plant with the rotor dampers taken out (their mass, averaged over a revolution, stays
        in the inertias): the time-invariant model that every eigenvalue path of the core solves."""
        return self._replace(**self.ROTOR_NONE)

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
    Eq. 24: S = prod_k (w_k - c_k). Never divides by a w_k; O(m) products for m dipoles.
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
    # S = W - sum_k c_k prod_{j != k} w_j with prefix and suffix products: O(m), no division
    m = len(ws)
    before, after = [one] * (m + 1), [one] * (m + 1)
    for k in range(m):
        before[k + 1] = mul(before[k], ws[k])
        after[m - 1 - k] = mul(after[m - k], ws[m - 1 - k])
    S = W
    for k, c in enumerate(cs):
        S = sub(S, mul(c, mul(before[k], after[k + 1])))
    return W, S


REPEATED = 1e-9    # relative distance of two flexible modes' uncoupled roots below which they are one


def rotate_repeated(p: PlantParams, n: int = 1, tol: float = REPEATED) -> tuple[PlantParams, np.ndarray]:
    """Flexible modes with one uncoupled root (same frequency and structural damping), per point, and
    the batch with each such group **rotated** so that one member carries the group's coupling.

    Two modes with one root -zeta w + j w sqrt(1 - zeta^2) span a plane of modal coordinates in which
    any basis is a set of modes. The basis q_c = sum_i delta_i q_i / delta_G, delta_G^2 = sum_i
    delta_i^2, and the combinations orthogonal to it turn the group into one mode coupled to the
    despin axis with effective inertia delta_G^2 and uncoupled modes (delta = 0) that keep the open-
    loop root: the same plant (the closed-loop eigenvalues are unchanged), in which every mode's root
    is simple at zero coupling, so the continuation and the closed forms apply. The coupled member
    is the group's last in order of frequency (then index): the member that continuation gives the
    coupled root when the frequencies are a little apart (the coupling raises the frequency,
    w / sqrt(1 - rho)), so the answer is continuous across the tolerance ``tol``.

    ``n`` is the number of design points of ``p``. Returns ``(plant, group)``: the rotated plant
    (``p`` itself when no point has a repeated mode) and ``group`` (m, n), for every mode the index of
    its group's coupled member (its own index when it is not repeated).
    """
    m = len(p.delta2)
    group = np.broadcast_to(np.arange(m)[:, None], (m, n)).copy()
    if m < 2:
        return p, group
    w = np.broadcast_to(np.asarray(p.omega_f, float).reshape(m, -1), (m, n))
    z = np.broadcast_to(np.asarray(p.zeta, float).reshape(m, -1), (m, n))
    u = -z * w + 1j * w * np.sqrt(np.maximum(1 - z * z, 0.0))
    order = np.lexsort((z.T, w.T)).T                       # (m, N): by frequency, then damping
    us = np.take_along_axis(u, order, axis=0)
    new = np.ones((m, n), bool)
    new[1:] = np.abs(us[1:] - us[:-1]) > tol * np.abs(us[1:])
    if new.all():
        return p, group
    lead = order.copy()                                     # the last member of each run, in sorted order
    for k in range(m - 2, -1, -1):
        lead[k] = np.where(new[k + 1], order[k], lead[k + 1])
    np.put_along_axis(group, order, lead, axis=0)
    d2 = np.broadcast_to(np.asarray(p.delta2, float).reshape(m, -1), (m, n))
    total = np.zeros((m, n))
    np.add.at(total, (group, np.broadcast_to(np.arange(n), (m, n))), d2)
    rotated = np.where(group == np.arange(m)[:, None], total, 0.0)
    if n == 1 and np.ndim(p.delta2) == 1:
        rotated = rotated[:, 0]
    return p._replace(delta2=rotated), group


def state_matrices(p: PlantParams, eps=1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """Stacked (A, B) of the plant for every design of ``p`` (shape (..., n, n) and (..., n)),
    in the state order of :func:`state_names`, and the index of theta_z.

    Built from the mass matrix, independently of the dipoles::

        Ixx w'x - Ixz w'z + sum g_jx u''_j   = -h wy - Ixx sigma wx      (1)
        Iyy w'y + sum g_jy u''_j             =  h wx - Iyy sigma wy      (2)
        -Ixz w'x + Izz w'z + sum d_i q''_i + sum g_jz u''_j = T_z        (3)
        d_i w'z + q''_i + 2 z_i w_i q'_i + w_i^2 q_i = 0                (hybrid coordinates)
        g_j . w' + m_j u''_j + c_j u'_j + k_j u_j = 0                   (payload dampers)

    with h = Izz^R omega_so, d_i = delta_i, sigma = 1/tau_passive and g_j = m_j (b_j x n_j)
    (module docstring). ``eps`` (>= 0) scales every coupling of the despin axis (Ixz, d_i, g_jz)
    by sqrt(eps), as the continuation of :mod:`dualspin.core.solve` does: at eps = 0 the despin
    axis is decoupled from nutation, the modes and the dampers.
    """
    nm, nd = len(p.delta2), p.n_dampers
    e = np.sqrt(np.asarray(eps, float))
    arrays = [p.Izz, p.Ixx, p.Ixz, p.h, p.sigma, e]
    if nd:
        g = p.damper_coupling * np.sqrt(np.asarray(p.damper_mass, float))[:, None]     # m (b x n)
        arrays += [x[k] for k in range(nd) for x in (g[:, 0], p.damper_mass, p.damper_stiffness, p.damper_damping)]
    shape = np.broadcast_shapes(*(np.shape(x) for x in arrays), np.shape(p.delta2)[1:], np.shape(p.omega_f)[1:])
    iz = 2 if p.nutation else 0
    nv = iz + 1 + nm + nd                          # velocities [wx, wy]?, wz, eta_1..eta_m, u'_1..u'_d
    M = np.zeros(shape + (nv, nv))
    Fv = np.zeros(shape + (nv, nv))                # generalised force from velocities
    Fp = np.zeros(shape + (nv, 1 + nm + nd))       # ... from positions theta, q_1..q_m, u_1..u_d
    if p.nutation:
        M[..., 0, 0], M[..., 1, 1] = p.Ixx, p.Iyy
        M[..., 0, iz] = M[..., iz, 0] = -e * p.Ixz
        Fv[..., 0, 1], Fv[..., 1, 0] = -p.h, p.h
        Fv[..., 0, 0], Fv[..., 1, 1] = -p.Ixx * p.sigma, -p.Iyy * p.sigma
    M[..., iz, iz] = p.Izz
    for i in range(nm):
        j = iz + 1 + i
        M[..., iz, j] = M[..., j, iz] = e * np.sqrt(p.delta2[i])
        M[..., j, j] = 1.0
        Fv[..., j, j] = -2 * p.zeta[i] * p.omega_f[i]
        Fp[..., j, 1 + i] = -p.omega_f[i] ** 2
    for k in range(nd):
        j = iz + 1 + nm + k
        if p.nutation:
            M[..., 0, j] = M[..., j, 0] = g[k, 0]
            M[..., 1, j] = M[..., j, 1] = g[k, 1]
        M[..., iz, j] = M[..., j, iz] = e * g[k, 2]
        M[..., j, j] = p.damper_mass[k]
        Fv[..., j, j] = -np.asarray(p.damper_damping[k], float)
        Fp[..., j, 1 + nm + k] = -np.asarray(p.damper_stiffness[k], float)
    Minv = np.linalg.inv(M)
    # state order: [wx, wy]?, theta, wz, (q_i, q_i_dot)..., (u_j, u_j_dot)...
    pos = [iz] + [iz + 2 + 2 * i for i in range(nm + nd)]
    vel = ([0, 1] if p.nutation else []) + [iz + 1] + [iz + 3 + 2 * i for i in range(nm + nd)]
    n = iz + 2 + 2 * (nm + nd)
    A = np.zeros(shape + (n, n))
    B = np.zeros(shape + (n,))
    A[..., np.ix_(vel, vel)[0], np.ix_(vel, vel)[1]] = Minv @ Fv
    A[..., np.ix_(vel, pos)[0], np.ix_(vel, pos)[1]] = Minv @ Fp
    B[..., vel] = Minv[..., :, iz]
    A[..., pos, vel[iz:]] = 1.0
    return A, B, iz


def polynomial_matrix(p: PlantParams, s, eps=1.0):
    """The plant as a polynomial matrix P(s) and its derivative P'(s), stacked (..., n, n) complex.

    Unknowns [wx, wy]?, theta_z, q_1..q_m, sqrt(m_j) u_j (rates of the transverse axes,
    positions otherwise); row theta_z is Eq. (3) with T_z on the right, so that
    theta_z / T_z = cof_zz(P) / det P. Rows::

        Ixx (s + sigma) wx + h wy - e Ixz s^2 theta + sum_j d_jx s^2 v_j       = 0
        -h wx + Iyy (s + sigma) wy + sum_j d_jy s^2 v_j                        = 0
        -e Ixz s wx + Izz s^2 theta + sum_i e delta_i s^2 q_i + sum_j e d_jz s^2 v_j = T_z
        e delta_i s^2 theta + (s^2 + 2 zeta_i w_i s + w_i^2) q_i               = 0
        d_jx s wx + d_jy s wy + e d_jz s^2 theta + (s^2 + (c_j/m_j) s + k_j/m_j) v_j = 0

    with e = sqrt(eps), d_j = sqrt(m_j) (b_j x n_j) and v_j = sqrt(m_j) u_j (for eps < 0 the
    theta_z row takes -sqrt(|eps|), its column sqrt(|eps|): every term of det P that holds a
    coupling of the despin axis holds one from its row and one from its column, so det P and
    cof_zz P are linear in eps, and this is their linear continuation). Without dampers,
    det P = Ixx Iyy Izz s^2 S(s) and cof_zz P = Ixx Iyy W(s) of the coupled dipole model
    (module docstring), for a single-axis body without the factor Ixx Iyy. Returns
    (P, P', iz) with iz the row of theta_z.
    """
    s = np.asarray(s, complex)
    eps = np.asarray(eps, float)
    e = np.sqrt(np.abs(eps))                 # the despin axis's column
    er = np.where(eps < 0, -e, e)            # ... and its row
    nm, nd = len(p.delta2), p.n_dampers
    iz = 2 if p.nutation else 0
    n = iz + 1 + nm + nd
    arrays = [s, p.Izz, p.Ixx, p.Iyy, e, p.h, p.sigma, p.Ixz]
    arrays += [x[i] for i in range(nm) for x in (p.delta2, p.zeta, p.omega_f)]
    if nd:
        d = p.damper_coupling
        arrays += [x[k] for k in range(nd) for x in (d[:, 0], p.damper_rate, p.damper_omega2)]
    shape = np.broadcast_shapes(*(np.shape(x) for x in arrays))
    P = np.zeros(shape + (n, n), complex)
    D = np.zeros(shape + (n, n), complex)
    s2, ds2 = s * s, 2 * s
    if p.nutation:
        P[..., 0, 0], D[..., 0, 0] = p.Ixx * (s + p.sigma), p.Ixx
        P[..., 1, 1], D[..., 1, 1] = p.Iyy * (s + p.sigma), p.Iyy
        P[..., 0, 1], P[..., 1, 0] = p.h, -p.h
        P[..., 0, iz], D[..., 0, iz] = -e * p.Ixz * s2, -e * p.Ixz * ds2
        P[..., iz, 0], D[..., iz, 0] = -er * p.Ixz * s, -er * p.Ixz
    P[..., iz, iz], D[..., iz, iz] = p.Izz * s2, p.Izz * ds2
    for i in range(nm):
        j = iz + 1 + i
        dl = np.sqrt(p.delta2[i])
        P[..., iz, j], P[..., j, iz] = er * dl * s2, e * dl * s2
        D[..., iz, j], D[..., j, iz] = er * dl * ds2, e * dl * ds2
        w, z = p.omega_f[i], p.zeta[i]
        P[..., j, j], D[..., j, j] = s2 + 2 * z * w * s + w * w, ds2 + 2 * z * w
    for k in range(nd):
        j = iz + 1 + nm + k
        if p.nutation:
            for a in (0, 1):
                P[..., a, j], D[..., a, j] = d[k, a] * s2, d[k, a] * ds2
                P[..., j, a], D[..., j, a] = d[k, a] * s, d[k, a]
        P[..., iz, j], P[..., j, iz] = er * d[k, 2] * s2, e * d[k, 2] * s2
        D[..., iz, j], D[..., j, iz] = er * d[k, 2] * ds2, e * d[k, 2] * ds2
        c, w2 = p.damper_rate[k], p.damper_omega2[k]
        P[..., j, j], D[..., j, j] = s2 + c * s + w2, ds2 + c
    return P, D, iz


def state_names(nutation: bool, n_modes: int, n_dampers: int = 0) -> list[str]:
    """State order of :func:`state_matrices` (damper displacements ``u{j}`` in m)."""
    names = ["omega_x", "omega_y"] if nutation else []
    names += ["theta_z", "omega_z"]
    for i in range(n_modes):
        names += [f"q{i}", f"q{i}_dot"]
    for j in range(n_dampers):
        names += [f"u{j}", f"u{j}_dot"]
    return names


def rotor_state_names(n_rotor_dampers: int) -> list[str]:
    """Names of the rotor dampers' states in :func:`periodic_matrices` (after :func:`state_names`'s):
    ``ur{j}`` (m) and ``ur{j}_dot``."""
    return [x for j in range(n_rotor_dampers) for x in (f"ur{j}", f"ur{j}_dot")]


def _cross(a, b):
    """a x b over the first axis (3, ...)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def periodic_matrices(p: PlantParams, t, coupling=1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """(A(t), B(t)) of the plant linearised about the nominal motion with dampers on both bodies,
    stacked (..., n, n) and (..., n) over the broadcast of ``t`` (s) with the batch, and the index
    of theta_z. The states are those of :func:`state_matrices` followed by each rotor damper's
    (u, u') (:func:`rotor_state_names`); without rotor dampers A and B are :func:`state_matrices`'s.

    **Derivation** (independent of the compiled nonlinear model; the equations of motion are those
    of :mod:`dualspin.core.nonlinear`). A point mass m of a rotor damper sits at
    r = C (b + u n), C = R_z(phi) the rotor's relative rotation, phi' = w_s - w_z, and moves with
    the rotor's angular velocity Omega_R = (w_x, w_y, w_s) (payload frame); its inertial acceleration
    is a = Omega_R' x r + u'' n_p + Omega_R x ((Omega_R - w) x r) + w x (Omega_R x r) + 2 u' Omega_R x n_p,
    n_p = C n. About the nominal motion (w = 0, w_s = Omega, phi = Omega t, u = 0) with
    rho(t) = R_z(Omega t) b (in the plane z = 0), t_r = e_z x rho, n0 = R_z(Omega t) n (n . b = 0),
    the terms in the relative angle phi cancel exactly (the rotor may turn a little further: still an
    equilibrium), and so do w_z, w_s and phi' in the products, leaving (w_T = (w_x, w_y, 0))::

        d(m r x a) = m [(|rho|^2 I - rho rho^T) (w_x', w_y', w_s') + (rho x n0) u''
                        - 2 Omega t_r (rho . w_T) - Omega^2 n_z u t_r]        (into the momentum)
        m u'' + c u' + (k - m Omega^2 |n_perp|^2) u + m (rho x n0) . (w_x', w_y', w_s')
              + 2 m Omega w_T . (t_r x n0) = 0                                  (rotor damper, m n_p . a)
        Izz^R w_s' + sum m (rho x n0)_z u'' = -T_z                             (rotor axis, Eq. 4)

    with n_perp = (n_x, n_y). The vehicle inertias include the rotor mass averaged over a
    revolution, diag(m |b|^2/2, m |b|^2/2) transverse and m |b|^2 in Izz^R; what is left is the
    periodic part m (|b|^2 I/2 - rho rho^T) of the transverse inertia and the periodic part of
    -2 m Omega t_r rho^T, whose average m |b|^2 Omega (w x e_z) is the masses' share of the rotor
    momentum h = Izz^R Omega. So, with the rows of :func:`state_matrices` (payload dampers included)::

        [J_T + sum m (|b|^2 I/2 - rho rho^T)_T] w_T' - Ixz e_x w_z' + sum g_T u_p'' + sum m (rho x n0)_T u_r''
            = -h (w x e_z)_T - sigma J_T w_T + sum m [2 Omega t_r rho^T + Omega |b|^2 [e_z x]^T]_T w_T
              + sum m Omega^2 n_z t_r u_r                                          (transverse)
        -Ixz w_x' + Izz w_z' + sum d_i q_i'' + sum g_z u_p'' = T_z                  (Eq. 3: no rotor damper)

    The rotor dampers do not enter the payload's spin-axis equation: with the loop they couple only
    through the motor torque's acceleration of the rotor (w_s'), and w_s itself feeds back nowhere,
    so it is eliminated (its row of the mass matrix is kept, its state dropped). The coefficients are
    periodic with period 2 pi / Omega (one relative revolution), at Omega and 2 Omega.

    ``coupling`` (>= 0, scalar or per point) scales everything the rotor dampers add beyond the
    averaged inertia: their periodic inertia and gyroscopic parts by ``coupling`` and their coupling
    vectors (rho x n0, Omega^2 n_z t_r, 2 Omega t_r x n0) by sqrt(coupling), so that at 0 the plant is
    the time-invariant :func:`state_matrices` plus decoupled rotor dampers (their own roots), the
    start of the Floquet continuation of :mod:`dualspin.core.floquet`.
    """
    nm, nd, nr = len(p.delta2), p.n_dampers, p.n_rotor_dampers
    if nr and not p.nutation:
        raise ValueError("rotor dampers need a dual-spin vehicle")
    t = np.asarray(t, float)
    cp = np.asarray(coupling, float)
    rc = np.sqrt(cp)
    arrays = [t, cp, p.Izz, p.Ixx, p.Ixz, p.h, p.sigma]
    if nd:
        g = p.damper_coupling * np.sqrt(np.asarray(p.damper_mass, float))[:, None]     # m (b x n)
        arrays += [x[k] for k in range(nd) for x in (g[:, 0], p.damper_mass, p.damper_stiffness, p.damper_damping)]
    if nr:
        arrays += [p.spin] + [np.asarray(x)[k] for k in range(nr) for x in (
            p.rotor_damper_mass, np.asarray(p.rotor_damper_position)[:, 0], np.asarray(p.rotor_damper_axis)[:, 0],
            p.rotor_damper_stiffness, p.rotor_damper_damping)]
    shape = np.broadcast_shapes(*(np.shape(x) for x in arrays), np.shape(p.delta2)[1:], np.shape(p.omega_f)[1:])
    iz = 2 if p.nutation else 0
    # velocities: [wx, wy]?, wz, eta_i, u_p', u_r', w_s (the last only with rotor dampers)
    ur0 = iz + 1 + nm + nd
    nv = ur0 + nr + (1 if nr else 0)
    iws = nv - 1
    npos = 1 + nm + nd + nr
    M = np.zeros(shape + (nv, nv))
    Fv = np.zeros(shape + (nv, nv))
    Fp = np.zeros(shape + (nv, npos))
    Bv = np.zeros(shape + (nv,))
    if p.nutation:
        M[..., 0, 0], M[..., 1, 1] = p.Ixx, p.Iyy
        M[..., 0, iz] = M[..., iz, 0] = -p.Ixz
        Fv[..., 0, 1], Fv[..., 1, 0] = -p.h, p.h
        Fv[..., 0, 0], Fv[..., 1, 1] = -p.Ixx * p.sigma, -p.Iyy * p.sigma
    M[..., iz, iz] = p.Izz
    Bv[..., iz] = 1.0
    for i in range(nm):
        j = iz + 1 + i
        M[..., iz, j] = M[..., j, iz] = np.sqrt(p.delta2[i])
        M[..., j, j] = 1.0
        Fv[..., j, j] = -2 * p.zeta[i] * p.omega_f[i]
        Fp[..., j, 1 + i] = -p.omega_f[i] ** 2
    for k in range(nd):
        j = iz + 1 + nm + k
        if p.nutation:
            M[..., 0, j] = M[..., j, 0] = g[k, 0]
            M[..., 1, j] = M[..., j, 1] = g[k, 1]
        M[..., iz, j] = M[..., j, iz] = g[k, 2]
        M[..., j, j] = p.damper_mass[k]
        Fv[..., j, j] = -np.asarray(p.damper_damping[k], float)
        Fp[..., j, 1 + nm + k] = -np.asarray(p.damper_stiffness[k], float)
    if nr:
        W = np.asarray(p.spin, float)
        Izr = np.asarray(p.h, float) / W
        M[..., iws, iws] = Izr
        Bv[..., iws] = -1.0
        c, s = np.cos(W * t), np.sin(W * t)
        for k in range(nr):
            m = np.asarray(p.rotor_damper_mass[k], float)
            b = np.asarray(p.rotor_damper_position[k], float)
            n = np.asarray(p.rotor_damper_axis[k], float)
            rho = np.stack(np.broadcast_arrays(c * b[0] - s * b[1], s * b[0] + c * b[1], 0.0 * c * b[2]))
            n0 = np.stack(np.broadcast_arrays(c * n[0] - s * n[1], s * n[0] + c * n[1], n[2] + 0.0 * c))
            tr = np.stack([-rho[1], rho[0], np.zeros_like(rho[0])])        # e_z x rho
            rxn = _cross(rho, n0)                                         # rho x n0
            txn = _cross(tr, n0)                                          # t_r x n0
            b2 = b[0] ** 2 + b[1] ** 2 + b[2] ** 2
            j = ur0 + k
            # periodic transverse inertia and gyroscopic terms beyond the averaged ones
            for a_ in (0, 1):
                for b_ in (0, 1):
                    dI = (0.5 * b2 if a_ == b_ else 0.0) - rho[a_] * rho[b_]
                    M[..., a_, b_] += cp * m * dI
                    Fv[..., a_, b_] += cp * m * W * 2 * tr[a_] * rho[b_]
            Fv[..., 0, 1] += cp * m * W * b2        # + m |b|^2 Omega (w x e_z) -> removes the average
            Fv[..., 1, 0] -= cp * m * W * b2
            for a_ in (0, 1):
                M[..., a_, j] = M[..., j, a_] = rc * m * rxn[a_]
                Fp[..., a_, 1 + nm + nd + k] = rc * m * W ** 2 * n[2] * tr[a_]
                Fv[..., j, a_] = -rc * 2 * m * W * txn[a_]
            M[..., iws, j] = M[..., j, iws] = rc * m * rxn[2]
            M[..., j, j] = m
            Fv[..., j, j] = -np.asarray(p.rotor_damper_damping[k], float)
            Fp[..., j, 1 + nm + nd + k] = -(np.asarray(p.rotor_damper_stiffness[k], float)
                                            - m * W ** 2 * (n[0] ** 2 + n[1] ** 2))
    Minv = np.linalg.inv(M)
    nvs = nv - (1 if nr else 0)                    # the velocities kept as states (w_s dropped)
    pos = [iz] + [iz + 2 + 2 * i for i in range(nm + nd + nr)]
    vel = ([0, 1] if p.nutation else []) + [iz + 1] + [iz + 3 + 2 * i for i in range(nm + nd + nr)]
    n_ = iz + 2 + 2 * (nm + nd + nr)
    A = np.zeros(shape + (n_, n_))
    B = np.zeros(shape + (n_,))
    MF = (Minv @ Fv)[..., :nvs, :nvs]
    MP = (Minv @ Fp)[..., :nvs, :]
    A[..., np.ix_(vel, vel)[0], np.ix_(vel, vel)[1]] = MF
    A[..., np.ix_(vel, pos)[0], np.ix_(vel, pos)[1]] = MP
    B[..., vel] = (Minv @ Bv[..., None])[..., :nvs, 0]
    A[..., pos, vel[iz:]] = 1.0
    return A, B, iz
