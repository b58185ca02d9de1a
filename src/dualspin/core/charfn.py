"""N designs at once and their closed-loop characteristic function.

A :class:`Batch` holds every parameter of N designs that share one structure
(number of modes, controller order) as arrays over the N points: the plant's
:class:`~dualspin.core.plant.PlantParams` and the controller's coefficients.

The closed-loop characteristic equation (Eq. 11 generalised to any number
of modes) is, with theta_z/T_z = W / (Izz^P s^2 S) (:mod:`dualspin.core.plant`)
and G(s) = N_G(s)/D_G(s) exp(-s T_d):

    Phi(s; eps) = Izz^P s^2 D_G(s) S(s; eps) + N_G(s) exp(-s T_d) W(s) = 0

For a single nutation dipole this is Izz^P s^2 D_G [(1 - r) s^2 + omega_n^2]
+ N_G (s^2 + omega_n^2) = 0, i.e. Eq. (11) times Izz^P s^2 D_G. ``eps`` scales
every coupling (r and each rho): the continuation parameter of
:mod:`dualspin.core.solve`. Phi and its derivative come together by dual numbers.

**With a payload damper** (and the passive dissipation on) theta_z / T_z has no
dipole form; Phi comes from the plant's polynomial matrix P(s)
(:func:`~dualspin.core.plant.polynomial_matrix`) instead:

    Phi(s; eps) = [D_G(s) det P(s) + N_G(s) exp(-s T_d) cof_zz P(s)] / (Ixx Iyy)

which is the determinant of P with its theta_z row replaced by D_G P_z + N_G e^{-sT} e_z
(the determinant is linear in one row), computed with its derivative by Gaussian
elimination in dual arithmetic (:func:`det_dual`), vectorised over the points. ``eps``
scales every coupling of the despin axis by sqrt(eps) in both rows and columns (Ixz, each
delta_i, each damper's g_z), so Phi stays linear in eps and without a damper equals the
dipole form above to round-off. At eps = 0, Phi = (Izz s^2 D_G + N_G e^{-sT}) det B(s) prod w_i
/ (Ixx Iyy) with B the nutation-and-dampers block: the nutation root starts at the
nutation-with-dampers root of B (:func:`dualspin.core.solve.uncoupled_nutation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .controller import horner
from .plant import MODELS, PlantParams, polynomial_matrix


@dataclass
class Batch:
    """N designs sharing one structure (stage types, number of modes)."""

    n: int
    plant: PlantParams
    num: list                      # controller numerator coefficients (arrays), highest first
    den: list
    delay: np.ndarray
    has_passive: bool = False
    values: dict = field(default_factory=dict)   # the SI parameter arrays it was built from (by name)
    valid: np.ndarray | None = None              # physical points (where the builder collected them)
    invalid: dict = field(default_factory=dict)  # parameter name -> number of points that failed its check
    # (passive, exclude) -> the scaled dipoles of :func:`_plant_terms` (computed once per batch: a
    # continuation evaluates Phi some hundred times on one batch); not copied by replace() or take()
    _dipoles: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def take(self, idx) -> "Batch":
        """The sub-batch of points ``idx``."""
        sub = lambda a: np.asarray(a)[..., idx] if np.ndim(a) else a  # noqa: E731
        p = self.plant
        return Batch(len(idx), PlantParams(p.nutation, *[sub(x) for x in p[1:]]),
                     [sub(x) for x in self.num], [sub(x) for x in self.den], sub(self.delay),
                     self.has_passive)


class Dual:
    """a + b eps with eps^2 = 0: value and derivative carried through arithmetic."""

    __slots__ = ("v", "d")
    __array_ufunc__ = None  # make numpy arrays defer to Dual arithmetic

    def __init__(self, v, d):
        self.v, self.d = v, d

    def __add__(self, o):
        return Dual(self.v + o.v, self.d + o.d) if isinstance(o, Dual) else Dual(self.v + o, self.d)

    __radd__ = __add__

    def __sub__(self, o):
        return Dual(self.v - o.v, self.d - o.d) if isinstance(o, Dual) else Dual(self.v - o, self.d)

    def __rsub__(self, o):
        return Dual(o - self.v, -self.d)

    def __neg__(self):
        return Dual(-self.v, -self.d)

    def __mul__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v * o.v, self.d * o.v + self.v * o.d)
        return Dual(self.v * o, self.d * o)

    __rmul__ = __mul__


def _scaled_dipoles(p: PlantParams, exclude=None):
    """Stacked coefficients of the plant's dipoles, each divided by its constant coefficient
    (omega^2, or sigma^2 + omega_n^2 for nutation): ``(w, c)``, each a list of three arrays of shape
    (m, ...) for s^2, s, 1. Phi is scaled by a constant, its roots and W/S are unchanged, and the
    products over hundreds of modes stay in range."""
    ws, cs = [], []
    k_nut, k_flex = _dipole_scales(p)
    if p.nutation:
        sig, r, k = np.asarray(p.sigma, float), np.asarray(p.r, float), k_nut
        ws.append((1.0 / k, 2 * sig / k, np.ones_like(k)))
        cs.append((r / k, r * sig / k, np.zeros_like(k)))
    if len(p.delta2):
        w, z, rho = (np.asarray(x, float) for x in (p.omega_f, p.zeta, p.rho))
        ws.append((1.0 / k_flex, 2 * z * w / k_flex, np.ones_like(w)))
        cs.append((rho / k_flex, np.zeros_like(w), np.zeros_like(w)))
    if not ws:
        empty = [np.zeros((0,) + np.shape(p.Izz))] * 3
        return empty, empty

    def stack(parts, j):          # coefficient j of every dipole, (m, ...) over a common batch shape
        arrs = [np.asarray(x[j], float)[None] if (i == 0 and p.nutation) else np.asarray(x[j], float)
                for i, x in enumerate(parts)]
        shape = np.broadcast_shapes(*(a.shape[1:] for a in arrs))
        return np.concatenate([np.broadcast_to(a, a.shape[:1] + shape) for a in arrs], axis=0)
    W = [stack(ws, j) for j in range(3)]
    C = [stack(cs, j) for j in range(3)]
    if exclude is not None:
        keep = [i for i in range(W[0].shape[0]) if i != exclude]
        W, C = [x[keep] for x in W], [x[keep] for x in C]
    return W, C


def _batch_dipoles(b: Batch, passive, exclude):
    """:func:`_scaled_dipoles` of the batch's plant (with its passive dissipation, or ``sigma`` = 0),
    and the mask of the flexible modes without coupling (rho = 0; None if there is none): each is a
    factor w of both W and S, which :func:`_plant_terms` divides out, so that Phi keeps only the
    roots that the loop moves (the mode's own root is its uncoupled root). Computed once per batch."""
    key = (bool(passive), exclude)
    hit = b._dipoles.get(key)
    if hit is None:
        p = b.plant if passive else b.plant._replace(sigma=np.zeros_like(b.plant.sigma))
        Wc, Cc = _scaled_dipoles(p, exclude)
        m = Wc[0].shape[0]
        flex = np.arange(m) >= (1 if (p.nutation and exclude != 0) else 0)
        free = (Cc[0] == 0) & flex.reshape((m,) + (1,) * (Cc[0].ndim - 1))
        hit = b._dipoles[key] = (Wc, Cc, free if np.any(free) else None)
    return hit


def _plant_terms(b: Batch, s, eps, model, passive, exclude=None):
    """(W, S) of the (scaled) dipoles at ``s`` (values, or :class:`Dual` with ``s`` a Dual), O(m)
    vectorised products (:func:`~dualspin.core.plant._combine`'s algebra without a division)."""
    Wc, Cc, free = _batch_dipoles(b, passive, exclude)
    dual = isinstance(s, Dual)
    sv = s.v if dual else np.asarray(s, complex)
    eps = np.asarray(eps, float)
    w = (Wc[0] * sv + Wc[1]) * sv + Wc[2]
    c = eps * (Cc[0] * sv + Cc[1]) * sv
    wd = 2 * Wc[0] * sv + Wc[1]
    cd = eps * (2 * Cc[0] * sv + Cc[1])
    m = w.shape[0]
    shape = np.broadcast_shapes(w.shape[1:], np.shape(sv))
    full = (m,) + shape
    w, c, wd, cd = (x if x.shape == full else np.broadcast_to(x, full) for x in (w, c, wd, cd))
    if free is not None:
        free = np.broadcast_to(free, w.shape)
        w, wd = np.where(free, 1.0, w), np.where(free, 0.0, wd)
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    with np.errstate(all="ignore"):
        Wv, Wd, v, d = _terms_fast(w, c, wd, cd, model)
    if not (np.isfinite(Wv).all() and np.isfinite(Wd).all() and np.isfinite(v).all() and np.isfinite(d).all()):
        Wv, Wd, v, d = _terms_exact(w, c, wd, cd, model)
    if dual:
        return Dual(Wv, Wd * s.d), Dual(v, d * s.d)
    return Wv, v


def _terms_fast(w, c, wd, cd, model):
    """W, W', S, S' by products and logarithmic derivatives (divides by each w_k: where one is zero,
    as at the continuation's start, the result is not finite and :func:`_terms_exact` is used)."""
    Wv = np.prod(w, axis=0)
    Wd = Wv * np.sum(wd / w, axis=0)
    if model == "eq24":
        u, ud = w - c, wd - cd
        v = np.prod(u, axis=0)
        return Wv, Wd, v, v * np.sum(ud / u, axis=0)
    q = c / w
    R = 1.0 - np.sum(q, axis=0)
    Rd = -np.sum((cd - q * wd) / w, axis=0)
    return Wv, Wd, Wv * R, Wd * R + Wv * Rd


def _terms_exact(w, c, wd, cd, model):
    """W, W', S, S' without a division: prefix and suffix products, S = W - sum_k c_k prod_{j != k} w_j."""
    m = w.shape[0]
    if model == "eq24":
        Wv, Wd = _product(w, wd)
        v, d = _product(w - c, wd - cd)
        return Wv, Wd, v, d
    bv, bd = _prefix(w, wd)
    av, ad = _prefix(w[::-1], wd[::-1])
    av, ad = av[::-1], ad[::-1]
    pv = bv[:m] * av[1:]
    pd = bd[:m] * av[1:] + bv[:m] * ad[1:]
    return bv[m], bd[m], bv[m] - np.sum(c * pv, axis=0), bd[m] - np.sum(cd * pv + c * pd, axis=0)


def _prefix(w, wd):
    """Prefix products of ``w`` (m, ...) with their derivatives: (m + 1, ...), the first 1."""
    m = w.shape[0]
    bv = np.ones((m + 1,) + w.shape[1:], complex)
    bd = np.zeros((m + 1,) + w.shape[1:], complex)
    for k in range(m):
        bv[k + 1] = bv[k] * w[k]
        bd[k + 1] = bd[k] * w[k] + bv[k] * wd[k]
    return bv, bd


def _product(w, wd):
    """prod_k w_k and its derivative."""
    bv, bd = _prefix(w, wd)
    return bv[-1], bd[-1]


def _dipole_scales(p: PlantParams):
    """The constant coefficients of the dipoles' w, by which both evaluations of Phi divide them:
    (sigma^2 + omega_n^2 of nutation, or None; omega_i^2 of each flexible mode, (m, ...)), 1 where
    not positive."""
    pos = lambda c: np.where(c > 0, c, 1.0)  # noqa: E731
    k_nut = pos(np.asarray(p.sigma, float) ** 2 + np.asarray(p.omega_n, float) ** 2) if p.nutation else None
    return k_nut, pos(np.asarray(p.omega_f, float) ** 2)


def uses_matrix(b: Batch, model="coupled", passive=False) -> bool:
    """Whether :func:`characteristic` takes the polynomial-matrix path: a payload damper in the
    coupled model with the passive dissipation on (a locked damper, or the paper's Eq. 24 plant,
    is a product of dipoles)."""
    return model == "coupled" and passive and b.plant.has_damper


def characteristic(b: Batch, s, eps=1.0, model="coupled", passive=False, derivative=True) -> Dual:
    """Phi(s) and Phi'(s) for every point: Izz s^2 D_G S + N_G exp(-s T) W (module docstring);
    by the polynomial matrix of the plant where there is a damper (:func:`uses_matrix`).

    ``derivative`` False: Phi only (an array), the same values. The dual arithmetic of
    :class:`Dual` is written out on plain arrays, operation for operation (the same bits, without an
    object per operation: a continuation evaluates Phi some hundred times)."""
    if uses_matrix(b, model, passive):
        f = characteristic_matrix(b, s, eps, passive)
        return f if derivative else f.v
    sv = np.asarray(s, complex)
    T = b.delay
    if not derivative:
        W, S = _plant_terms(b, sv, eps, model, passive)
        N, D = horner(b.num, sv), horner(b.den, sv)
        if np.any(T):
            N = N * np.exp(-sv * T)
        return (sv * b.plant.Izz) * sv * D * S + N * W
    sd = np.ones(np.shape(s), complex)
    W, S = _plant_terms(b, Dual(sv, sd), eps, model, passive)
    Nv, Nd = _horner_dual(b.num, sv, sd)
    Dv, Dd = _horner_dual(b.den, sv, sd)
    if np.any(T):
        e = np.exp(-sv * T)
        Nv, Nd = Nv * e, Nd * e + Nv * (-T * e)
    av, ad = sv * b.plant.Izz, sd * b.plant.Izz                 # Izz s
    av, ad = av * sv, ad * sv + av * sd                         # Izz s^2
    av, ad = av * Dv, ad * Dv + av * Dd                         # Izz s^2 D_G
    av, ad = av * S.v, ad * S.v + av * S.d                      # Izz s^2 D_G S
    return Dual(av + Nv * W.v, ad + (Nd * W.v + Nv * W.d))      # + N_G e^{-sT} W


def _horner_dual(coefs, sv, sd):
    """:func:`~dualspin.core.controller.horner` at the dual number (sv, sd), as two arrays: the
    operations of :class:`Dual`, written out."""
    pv, pd = coefs[0] + 0 * sv, sd * 0
    for c in coefs[1:]:
        pv, pd = pv * sv + c, pd * sv + pv * sd
    return pv, pd


def _controller_duals(b: Batch, S_: Dual):
    N, D = horner(b.num, S_), horner(b.den, S_)
    if np.any(b.delay):
        e = np.exp(-S_.v * b.delay)
        N = N * Dual(e, -b.delay * e)
    return N, D


def characteristic_matrix(b: Batch, s, eps=1.0, passive=False) -> Dual:
    """Phi(s) and Phi'(s) from the polynomial matrix of the plant (module docstring), any plant:
    D_G det P + N_G e^{-sT} cof_zz P, divided by Ixx Iyy and scaled as the dipoles are (each mode by
    1/omega_i^2, nutation by 1/(sigma^2 + omega_n^2)) on a dual-spin vehicle so that it equals
    the dipole form of :func:`characteristic` where both apply. ``passive`` False locks the dampers
    and drops sigma (:meth:`~dualspin.core.plant.PlantParams.without_dissipation`)."""
    p = b.plant if passive else b.plant.without_dissipation()
    s = np.asarray(s, complex)
    S_ = Dual(s, np.ones(s.shape, complex))
    P, dP, iz = polynomial_matrix(p, s, eps)
    N, D = _controller_duals(b, S_)
    shape = P.shape[:-2]
    Nv, Nd, Dv, Dd = (np.broadcast_to(x, shape) for x in (N.v, N.d, D.v, D.d))
    rowv, rowd = P[..., iz, :].copy(), dP[..., iz, :].copy()
    P[..., iz, :] = Dv[..., None] * rowv
    dP[..., iz, :] = Dd[..., None] * rowv + Dv[..., None] * rowd
    P[..., iz, iz] += Nv
    dP[..., iz, iz] += Nd
    # the same constant scaling as the dipole form: each mode row by 1/omega_i^2, the nutation
    # block by its dipole's constant coefficient (the determinant is linear in each row)
    k_nut, k_flex = _dipole_scales(p)
    for i in range(len(p.delta2)):
        k = np.asarray(k_flex[i])[..., None]
        P[..., iz + 1 + i, :] /= k
        dP[..., iz + 1 + i, :] /= k
    det, ddet = det_dual(P, dP)
    scale = p.Ixx * p.Iyy * k_nut if p.nutation else 1.0
    return Dual(det / scale, ddet / scale)


def det_dual(A: np.ndarray, dA: np.ndarray):
    """det A and its derivative tr(adj(A) dA) for stacked matrices (..., n, n), by Gaussian
    elimination with partial pivoting carried out in dual arithmetic (value and derivative of
    every entry). Exact at a singular A too (no inverse is formed: at a root of det A the last
    pivot is zero and the derivative is the product of the others times its derivative), which
    the continuation needs at eps = 0, where the despin axis is decoupled and det P = 0 at the
    nutation root. O(n^3) numpy operations on the whole stack; n is small (3 + modes + dampers)."""
    shape, n = A.shape[:-2], A.shape[-1]
    U = np.array(A, complex).reshape(-1, n, n)
    dU = np.array(dA, complex).reshape(-1, n, n)
    M = U.shape[0]
    rows = np.arange(M)
    det = np.ones(M, complex)
    ddet = np.zeros(M, complex)
    for k in range(n):
        piv = k + np.argmax(np.abs(U[:, k:, k]), axis=1)
        swap = piv != k
        if np.any(swap):
            r, pk = rows[swap], piv[swap]
            for X in (U, dU):
                tmp = X[r, k].copy()
                X[r, k] = X[r, pk]
                X[r, pk] = tmp
            det[swap], ddet[swap] = -det[swap], -ddet[swap]
        pv, pd = U[:, k, k], dU[:, k, k]
        det, ddet = det * pv, ddet * pv + det * pd
        if k == n - 1:
            break
        zero = pv == 0
        safe = np.where(zero, 1.0, pv)
        fv = np.where(zero[:, None], 0.0, U[:, k + 1:, k] / safe[:, None])
        fd = np.where(zero[:, None], 0.0, (dU[:, k + 1:, k] - fv * pd[:, None]) / safe[:, None])
        rv, rd = U[:, None, k, k:], dU[:, None, k, k:]
        dU[:, k + 1:, k:] -= fd[:, :, None] * rv + fv[:, :, None] * rd
        U[:, k + 1:, k:] -= fv[:, :, None] * rv
    return det.reshape(shape), ddet.reshape(shape)


def composite_loop(b: Batch, s, exclude: int):
    """H_k(s) for every point: the loop without dipole ``exclude`` (Eq. 24 product), as in analysis."""
    s = np.asarray(s, complex)
    G = horner(b.num, s) / horner(b.den, s)
    if np.any(b.delay):
        G = G * np.exp(-s * b.delay)
    H = G / (b.plant.Izz * s * s)
    if len(b.plant.delta2) + b.plant.nutation > 1:   # other dipoles in the composite loop
        W, S = _plant_terms(b, s, 1.0, "eq24", False, exclude)
        H = H * W / S
    return H


def loop_response(b: Batch, s, model="coupled", passive=False):
    """The loop G(s) theta_z/T_z = G W / (Izz^P s^2 S) with every dipole, at ``s`` for every point
    (the scaled dipoles of :func:`_plant_terms`: no polynomial of high degree is formed)."""
    s = np.asarray(s, complex)
    G = horner(b.num, s) / horner(b.den, s)
    if np.any(b.delay):
        G = G * np.exp(-s * b.delay)
    W, S = _plant_terms(b, s, 1.0, model, passive)
    return G * W / (b.plant.Izz * s * s * S)
