"""Floquet exponents of the periodic linear model: the exact roots with dampers on the rotor.

A damper on the spinning rotor makes the linear model about the nominal motion (payload at rest,
rotor at the relative spin rate Omega, dampers at rest) periodic with period T = 2 pi / Omega
(:func:`dualspin.core.plant.periodic_matrices`): with a non-axisymmetric payload (Ixx != Iyy) or a
product of inertia Ixz there is no frame in which it is time-invariant. Its solutions are
x(t) = P(t) e^{mu t} with P periodic (Floquet's theorem), and the exponents mu are the exact roots:

* the closed-loop state matrix A(t) (plant, every damper, the controller in controllable canonical
  form, a delay by its Pade approximant as in :func:`dualspin.core.solve.closed_loop_matrices`);
* the monodromy matrix Phi(T) = prod_k exp(Omega_k) over K steps of one revolution, each the
  fourth-order Magnus exponential with two Gauss-Legendre nodes (Blanes, Casas, Oteo & Ros 2009,
  "The Magnus expansion and some of its applications", Phys. Rep. 470, Eq. 4.3)::

      Omega_k = h (A_1 + A_2) / 2 + (sqrt(3) / 12) h^2 [A_2, A_1],   t_{1,2} = t_k + h (1/2 -+ sqrt(3)/6)

  exact for a constant A whatever h (so a payload-only model gives expm(A T) and the eigenvalues
  exactly), time-symmetric, so its error expands in even powers of h (h^4, h^6, ...): K is doubled
  and each pair of levels extrapolated (Richardson, mu_2K + (mu_2K - mu_K)/15) until two successive
  extrapolations agree to 1e-11 |mu| (their difference is the error estimate reported); the
  matrix exponentials are vectorised over the steps and the points (:func:`expm`);
* the Floquet multipliers z (eigenvalues of Phi) and exponents mu = log(z) / T, of which the real
  part is exact and the imaginary part is fixed only modulo 2 pi / T = Omega.

**Which exponent is the nutation.** By continuation in the rotor dampers' coupling c
(:func:`periodic_matrices`'s ``coupling``): at c = 0 the model is the time-invariant one of every
eigenvalue path (payload dampers, passive damping, the loop) plus decoupled rotor dampers, and the
nutation exponent is its exact root s_0 (multiplier e^{s_0 T}). c: 0 -> 1 in adaptive steps; at
each step the multiplier whose logarithm, on the branch nearest the prediction (linear extrapolation
of the last two steps' log z), is nearest to it is taken, a step accepted only if that one is
clearly nearer than every other (ratio 0.25), else halved. The imaginary part is so fixed by
continuity with s_0 (the branch of log z followed continuously). The same continuation with the
loop open gives the loop-open reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controller import PADE_ORDER, canonical_matrices
from .plant import periodic_matrices

GL2 = (0.5 - np.sqrt(3.0) / 6.0, 0.5 + np.sqrt(3.0) / 6.0)
K_START = 32          # Magnus steps per revolution of the continuation (then doubled until converged)
K_MAX = 4096
RTOL = 1e-11          # |mu_2K - mu_K| / |mu| accepted
CLEAR = 0.25          # a continuation step is accepted if the nearest multiplier is this much nearer
MIN_STEP = 1.0 / 4096
CHUNK = 2 ** 22       # complex entries per stacked expm (memory)


def period(p) -> np.ndarray:
    """T = 2 pi / Omega, one relative revolution of the rotor (s)."""
    return 2.0 * np.pi / np.asarray(p.spin, float)


def closed_loop_periodic(b, t, coupling=1.0, loop: bool = True, pade_order: int = PADE_ORDER,
                         balance: bool = True) -> np.ndarray:
    """Stacked closed-loop A(t) of the batch ``b`` (plant with every damper and passive damping),
    shape broadcast(t, (N,)) + (n, n); ``loop`` False: the plant alone (loop open). With a delay
    (``balance``) in the realisation D^-1 A(t) D balanced at t = 0 (:func:`_balancing`)."""
    Ap, Bp, iz = periodic_matrices(b.plant, t, coupling)
    shape = Ap.shape[:-2]
    if not loop:
        return Ap
    Ac, Cc, Dc = canonical_matrices(b.num, b.den, b.delay, b.n, pade_order)
    n, k = Ap.shape[-1], Ac.shape[-1]
    row = np.zeros(n)
    row[iz] = 1.0
    A = np.zeros(shape + (n + k, n + k))
    A[..., :n, :n] = Ap - Bp[..., :, None] * Dc[:, None, None] * row
    A[..., :n, n:] = -Bp[..., :, None] * Cc[:, None, :]
    if k:
        A[..., n, :n] = row
        A[..., n:, n:] = np.broadcast_to(Ac, shape + (k, k))
        if balance and np.any(np.asarray(b.delay) > 0):
            A0 = closed_loop_periodic(b, np.zeros(1), coupling, loop, pade_order, balance=False)
            d = _balancing(A0.reshape((-1,) + A0.shape[-2:]))           # (N, n + k), at t = 0
            A = A * d[:, None, :] / d[:, :, None]
    return A


def _balancing(A0: np.ndarray) -> np.ndarray:
    """Diagonal similarity scales d (N, n) that balance each closed-loop matrix (LAPACK's gebal via
    scipy.linalg.matrix_balance, on the matrix at t = 0): D^-1 A(t) D with D =
    diag(d), the same for every t, has the same Floquet multipliers, but a delay's Pade companion
    form (coefficients up to delay^-8) no longer overflows the matrix exponential's squarings."""
    from scipy.linalg import matrix_balance

    return np.stack([matrix_balance(a, permute=False, separate=True)[1][0] for a in np.asarray(A0, float)])


def _product(E: np.ndarray) -> np.ndarray:
    """E[K-1] @ ... @ E[1] @ E[0] over the leading axis, by pairwise products (log2 K levels)."""
    while E.shape[0] > 1:
        if E.shape[0] % 2:
            E = np.concatenate([E, np.broadcast_to(np.eye(E.shape[-1]), (1,) + E.shape[1:])])
        E = E[1::2] @ E[0::2]
    return E[0]


# [m/m] Pade coefficients b_0..b_m and the 1-norm up to which each is accurate to double precision
# (Higham 2005, Table 2.3)
PADE = {3: ((120.0, 60.0, 12.0, 1.0), 1.495585217958292e-2),
        5: ((30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0), 2.539398330063230e-1),
        7: ((17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0), 9.504178996162932e-1),
        9: ((17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0,
             90.0, 1.0), 2.097847961257068),
        13: ((64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
              129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
              960960.0, 16380.0, 182.0, 1.0), 5.371920351148152)}


def expm(A: np.ndarray) -> np.ndarray:
    """exp(A) of stacked matrices (..., n, n), vectorised: scaling and squaring with the [m/m] Pade
    approximant (Higham 2005, "The scaling and squaring method for the matrix exponential revisited",
    SIAM J. Matrix Anal. Appl. 26, Algorithm 2.3; scipy's ``expm`` without its per-matrix loop): the
    least m in 3, 5, 7, 9 whose theta_m bounds every 1-norm of the stack, else m = 13 with each matrix
    scaled by its own 2^-s to a 1-norm at most theta_13 and squared back s times."""
    A = np.asarray(A, float)
    n = A.shape[-1]
    norm = np.max(np.sum(np.abs(A), axis=-2), axis=-1)
    top = float(np.max(norm)) if norm.size else 0.0
    m = next((k for k in (3, 5, 7, 9) if top <= PADE[k][1]), 13)
    b, theta = PADE[m]
    with np.errstate(divide="ignore"):
        s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / theta))).astype(int) if m == 13 \
            else np.zeros(norm.shape, int)
    X = A * np.ldexp(1.0, -s)[..., None, None] if m == 13 else A
    eye = np.eye(n)
    X2 = X @ X
    if m == 13:
        X4 = X2 @ X2
        X6 = X4 @ X2
        U = X @ (X6 @ (b[13] * X6 + b[11] * X4 + b[9] * X2) + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * eye)
        V = X6 @ (b[12] * X6 + b[10] * X4 + b[8] * X2) + b[6] * X6 + b[4] * X4 + b[2] * X2 + b[0] * eye
    else:
        powers = [eye, X2]
        for _ in range(2, (m + 1) // 2):
            powers.append(powers[-1] @ X2)
        U = X @ sum(b[2 * k + 1] * P for k, P in enumerate(powers))
        V = sum(b[2 * k] * P for k, P in enumerate(powers))
    R = np.linalg.solve(V - U, V + U)
    for j in range(int(s.max()) if s.size else 0):
        more = s > j
        R[more] = R[more] @ R[more]
    return R


def monodromy(b, K: int, coupling=1.0, loop: bool = True) -> np.ndarray:
    """Phi(T) of every point of ``b`` (N, n, n) by K fourth-order Magnus steps (module docstring)."""
    T = np.broadcast_to(period(b.plant), (b.n,))
    h = T / K
    k = np.arange(K)[:, None]
    A1 = closed_loop_periodic(b, (k + GL2[0]) * h, coupling, loop)
    A2 = closed_loop_periodic(b, (k + GL2[1]) * h, coupling, loop)
    hh = h[None, :, None, None]
    Om = 0.5 * hh * (A1 + A2) + (np.sqrt(3.0) / 12.0) * hh * hh * (A2 @ A1 - A1 @ A2)
    return _product(expm(Om))


@dataclass
class FloquetRoots:
    """The Floquet exponents of one tracked mode over a batch, and how they were found.

    ``root`` the exponent on the branch continuous with the time-invariant root (upper half plane
    for nutation); ``period`` T (s); ``steps`` Magnus steps of the final monodromy; ``error`` the
    estimate |mu_2K - mu_K| (1/s); ``ok`` the continuation was clear at every step (False: the
    nearest multiplier was taken at the smallest step); ``exponents`` (N, n) every exponent of the
    model on the principal branch (log z / T), ``max_multiplier`` max |z| (the loop is stable iff < 1).
    """

    root: np.ndarray
    period: np.ndarray
    steps: int
    error: np.ndarray
    ok: np.ndarray
    exponents: np.ndarray
    max_multiplier: np.ndarray
    continuation_steps: int = 0


def _branch(logz: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Each log multiplier (N, n) moved by 2 pi j m to the branch nearest ``target`` (N,)."""
    m = np.round((target[:, None].imag - logz.imag) / (2 * np.pi))
    return logz + 2j * np.pi * m


def _nearest(logz, target):
    """(the candidate nearest ``target`` on its nearest branch, its distance, the next distance)."""
    cand = _branch(logz, target)
    d = np.abs(cand - target[:, None])
    i = np.argmin(d, axis=1)
    rows = np.arange(d.shape[0])
    best, d1 = cand[rows, i], d[rows, i]
    d[rows, i] = np.inf
    return best, d1, np.min(d, axis=1) if d.shape[1] > 1 else np.full(d.shape[0], np.inf)


def _logs(b, K, coupling, loop):
    """log of every Floquet multiplier (N, n) at ``coupling`` (scalar or (N,)), the points in chunks
    of at most ``CHUNK`` matrix entries over the K steps (memory)."""
    n = closed_loop_periodic(b.take(np.arange(1)), 0.0, 0.0, loop).shape[-1]
    size = max(1, CHUNK // (K * n * n))
    cp = np.broadcast_to(np.asarray(coupling, float), (b.n,))
    out = np.empty((b.n, n), complex)
    for i in range(0, b.n, size):
        idx = np.arange(i, min(i + size, b.n))
        sub = b if idx.size == b.n else b.take(idx)
        Phi = monodromy(sub, K, cp[idx], loop)
        fin = np.all(np.isfinite(Phi), axis=(1, 2))     # a point overflowing (wildly unstable): NaN
        z = np.full(Phi.shape[:2], np.nan, complex)
        if np.any(fin):
            z[fin] = np.linalg.eigvals(Phi[fin])
        with np.errstate(divide="ignore", invalid="ignore"):
            out[idx] = np.log(z)
    return out


def exponents(b, s0, loop: bool = True, K: int = K_START, rtol: float = RTOL) -> FloquetRoots:
    """The Floquet exponent of the mode whose time-invariant root is ``s0`` (N,), at every point of
    the batch ``b`` with rotor dampers (module docstring: continuation in the rotor dampers'
    coupling from c = 0, where the exponent is ``s0``, to c = 1, then K doubled to convergence)."""
    N = b.n
    T = np.broadcast_to(period(b.plant), (N,)).astype(float)
    s0 = np.broadcast_to(np.asarray(s0, complex), (N,))
    c = np.zeros(N)
    ell = s0 * T                               # log multiplier followed on its branch
    prev = (np.full(N, np.nan), ell.copy())   # the step before, for the linear predictor
    h = np.ones(N)
    ok = np.ones(N, bool)
    count = 0
    active = np.arange(N)
    last_ell, last_logz = np.empty(N, complex), None
    while active.size:
        count += 1
        sub = b.take(active)
        ct = np.minimum(c[active] + h[active], 1.0)
        cp, lp = prev[0][active], prev[1][active]
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = np.where(np.isfinite(cp), (ell[active] - lp) / (c[active] - cp), 0.0)
        pred = ell[active] + slope * (ct - c[active])
        logz = _logs(sub, K, ct, loop)
        if last_logz is None:
            last_logz = np.empty((N, logz.shape[1]), complex)
        best, d1, d2 = _nearest(logz, pred)
        # the step is clear when the nearest candidate is much nearer the prediction than the next
        clear = d1 <= CLEAR * d2
        small = h[active] <= MIN_STEP
        take = clear | small
        idx = active[take]
        ok[active[~clear & small]] = False
        prev[0][idx], prev[1][idx] = c[idx], ell[idx]
        ell[idx], c[idx] = best[take], ct[take]
        done = take & (ct >= 1.0)
        last_ell[active[done]], last_logz[active[done]] = best[done], logz[done]
        h[idx] = np.minimum(2.0 * h[idx], 1.0)
        h[active[~take]] *= 0.5
        active = np.nonzero(c < 1.0)[0]
    # the continuation ended on log multipliers at c = 1 with K steps (``last``); Richardson on the
    # doubling sequence (the Magnus product's error expands in h^4, h^6, ...): stop when two
    # successive extrapolations agree to rtol, their difference the error estimate
    Kc, raw, logz = K, last_ell, last_logz
    rich, err = None, np.full(N, np.inf)
    while Kc < K_MAX:
        Kc *= 2
        logz = _logs(b, Kc, 1.0, loop)
        new, _, _ = _nearest(logz, raw)
        extrap = new + (new - raw) / 15.0
        if rich is not None:
            err = np.abs(extrap - rich) / T
            if np.all((err <= rtol * np.abs(extrap / T)) | ~np.isfinite(extrap)):   # NaN: an overflowed point
                rich = extrap
                break
        rich, raw = extrap, new
    mu = rich / T
    allmu = logz / T[:, None]
    return FloquetRoots(mu, T, Kc, err, ok, allmu, np.max(np.abs(np.exp(logz)), axis=1), count)
