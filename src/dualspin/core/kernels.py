"""Fused per-point kernels: the closed forms and the Newton refinement of the exact roots.

One loop over the design points does, for each point and without a temporary array over the
points, what :func:`dualspin.core.solve.closed_forms` and the ordinary-point Newton of
:func:`dualspin.core.solve.exact_roots` did in numpy stage by stage:

* :func:`closed_form_kernel`: the coupling, s_o (Eq. 12), the composite loop H_k(s_o) (Eq. 14, the
  other dipoles by the Eq. 24 product), M (Eq. 17), the published and corrected time constants and
  the first-order seed, for one mode;
* :func:`newton_kernel`: Newton on the characteristic function Phi(s) from the seed (value and
  derivative by hand: Horner with derivative for N_G and D_G, the dipoles' W, S and derivatives
  by prefix and suffix products, no division) and the checks that send a doubtful point to the
  fallback (not converged, farther from the seed than the first-order shift, lost the mode's
  frequency);
* :func:`continuation_kernel`: the fallback's fixed-step continuation in the coupling from each
  point's root at eps = 0 (:func:`dualspin.core.solve.continuation`, step for step), by the same
  Phi: some hundred evaluations per point, which in numpy cost an array operation each (about
  20 ms a path for one point, against about 30 us here compiled; ``benchmarks/bench_kernels.py``).

Which points are doubtful, the eigenvalues that confirm a path's end and the last resort of
adaptive steps stay in numpy in :mod:`dualspin.core.solve`. The polynomial-matrix plant (a
payload damper with the passive dissipation) is not a product of dipoles and stays in numpy too.
The loops run over blocks of :data:`BLOCK` points (``prange`` over the blocks), each block in two
passes (closed forms) or its points' Newton steps in lock-step, so that the points' chains of
dependent operations overlap; scratch is per block, in the first-level cache.

**One code path for every N.** The kernels are plain Python functions over float64 scalars (a
complex number is a pair of floats, every operation spelled out: +, -, *, /, and sqrt, exp, cos,
sin of :mod:`math`; never a fused multiply-add or a vectorised libm). From
:data:`COMPILED_MIN_POINTS` points or :data:`COMPILED_MIN_MODES` modes on (or once they are loaded
in the process) numba compiles the very same functions (``parallel=True``, ``cache=True``,
``nogil``); a smaller batch runs them in the interpreter on numpy scalars. IEEE arithmetic rounds
each operation the same way in both and both call the same C library for exp, cos and sin, so a
point gives the same bits alone as among 10^8 (tests/test_kernels.py). The one exception is *how*
the code runs for a few points: then numba is not imported, and ``dualspin analyze`` (N = 1 and 2)
keeps its start-up (numba's import and its first cached call take 0.4-1 s here, against a budget
of 0.8 s for the whole command); a design of 40 modes takes about as long interpreted (its loops
are O(modes^2) per point), one of 200 modes 12 CPU-s against 2.7 compiled. A process that keeps
running small batches through the fallback's continuations (a script analysing thousands of
designs one by one) loads the compiled kernels once it has spent about a second on them
interpreted (:data:`TIER_UP_EVALUATIONS`), if numba's cache holds them: a path of 32 steps costs
about 6-9 ms interpreted and 30 us compiled.
``DUALSPIN_KERNELS=compiled|python`` forces one way, ``DUALSPIN_KERNELS=numpy`` the old numpy path.

Against the numpy path the results agree to round-off: the closed forms bit for bit but for
tau_published (numpy's pow against (1 - r) sqrt(1 - r)) and a delay's complex exp, the roots to
about 1e-16 (numpy's complex multiply uses fused multiply-adds, and its Newton switches between a
logarithmic-derivative and a division-free form of Phi for a whole batch), always to 1e-12.
:func:`flops_per_point` counts the floating-point operations from the formulas below;
``benchmarks/bench_kernels.py`` prints them with the measured time per point.
"""

from __future__ import annotations

import math
import os
import threading
import types

import numpy as np

# the interpreted kernels compute on numpy scalars: a division by zero gives inf (as in numpy and
# in the compiled code) instead of raising
_f = np.float64
ZERO, ONE, TWO, HALF = _f(0.0), _f(1.0), _f(2.0), _f(0.5)
NAN, INF = _f(math.nan), _f(math.inf)
FMAX = _f(np.finfo(float).max)
EXP_MAX = 709.0

COUPLED, EQ24 = 0, 1
BLOCK = 256                 # points per block of the parallel loop (one scratch allocation each)
COMPILED_MIN_POINTS = 16    # smaller batches run the same functions interpreted (no numba import),
COMPILED_MIN_MODES = 40     # but for a design of this many modes: its interpreted loops (O(modes) per
                            # evaluation of Phi, for each mode) then cost more than loading the compiled ones
TIER_UP_EVALUATIONS = 15_000  # evaluations of Phi a process runs interpreted in continuations (about 1 s)
                              # before it loads the compiled kernels from numba's cache (0.3-0.5 s, once)
SERIAL_MAX_POINTS = 2 * BLOCK   # up to two blocks run on one thread: waking the others costs more than
                                # they save (0.4 ms against 3.5-5.6 ms per 1-point table on a busy machine)

prange = range              # numba.prange in the compiled copies (see _compile)


# --- scalar helpers (complex numbers as pairs of floats) -------------------------------------------

def _sqrt(x):
    if x >= 0.0:
        return _f(math.sqrt(x))
    return NAN


def _exp(x):
    if x < EXP_MAX:
        return _f(math.exp(x))
    if x != x:
        return NAN
    return _f(math.exp(EXP_MAX)) * _f(math.exp(min(x - EXP_MAX, EXP_MAX)))


def _cos(x):
    if math.isfinite(x):
        return _f(math.cos(x))
    return NAN


def _sin(x):
    if math.isfinite(x):
        return _f(math.sin(x))
    return NAN


def _cmul(ar, ai, br, bi):
    return ar * br - ai * bi, ar * bi + ai * br


def _cdiv(ar, ai, br, bi):
    """(ar + j ai) / (br + j bi) by numpy's algorithm (Smith's, as in numpy's complex divide loop)."""
    abr = abs(br)
    abi = abs(bi)
    if abr >= abi:
        if abr == 0.0 and abi == 0.0:
            return ar / abr, ai / abr
        rat = bi / br
        scl = ONE / (br + bi * rat)
        return (ar + ai * rat) * scl, (ai - ar * rat) * scl
    rat = br / bi
    scl = ONE / (bi + br * rat)
    return (ar * rat + ai) * scl, (ai * rat - ar) * scl


def _cabs(re, im):
    """|re + j im| without overflow or underflow (the fast path one square root)."""
    s2 = re * re + im * im
    if s2 < 1e290 and s2 > 1e-290:
        return _sqrt(s2)
    a = abs(re)
    b = abs(im)
    if a < b:
        a, b = b, a
    if a == INF:
        return INF
    if a != a or b != b:
        return NAN
    if a == 0.0:
        return ZERO
    t = b / a
    return a * _sqrt(ONE + t * t)


def _within(ar, ai, br, bi, tol):
    """|a| <= tol |b| (complex pairs): by the squared moduli where they are safely in range."""
    a2 = ar * ar + ai * ai
    b2 = br * br + bi * bi
    if a2 < 1e290 and b2 < 1e290 and b2 > 1e-250:
        return a2 <= (tol * tol) * b2
    return _cabs(ar, ai) <= tol * _cabs(br, bi)


def _finite(re, im):
    return math.isfinite(re) and math.isfinite(im)


def _nan_to_num(x):
    if x != x:
        return ZERO
    if x == INF:
        return FMAX
    if x == -INF:
        return -FMAX
    return x


def _at(a, i):
    return a[i] if a.shape[0] > 1 else a[0]


def _at2(a, k, i):
    return a[k, i] if a.shape[1] > 1 else a[k, 0]


# --- the plant's dipoles, the controller, Phi ------------------------------------------------------

def _dipoles(i, nut, passive, Izz, Ixx, Iyy, Ixz, h, sigma, delta2, zeta, omega_f, dp):
    """The scaled dipoles of point ``i`` (:func:`dualspin.core.charfn._scaled_dipoles`) into ``dp``
    (rows W2, W1, W0, C2, C1, free): nutation first, then each flexible mode. Returns their number."""
    j = 0
    izz = _at(Izz, i)
    if nut:
        ixx = _at(Ixx, i)
        wn = _at(h, i) / _sqrt(ixx * _at(Iyy, i))
        ixz = _at(Ixz, i)
        r = ixz * ixz / (izz * ixx)
        sig = _at(sigma, i) if passive else ZERO
        k = sig * sig + wn * wn
        if not k > 0.0:
            k = ONE
        dp[0, 0] = ONE / k
        dp[0, 1] = TWO * sig / k
        dp[0, 2] = ONE
        dp[0, 3] = r / k
        dp[0, 4] = r * sig / k
        dp[0, 5] = ZERO
        j = 1
    for m in range(delta2.shape[0]):
        w = _at2(omega_f, m, i)
        k = w * w
        if not k > 0.0:
            k = ONE
        c2 = _at2(delta2, m, i) / izz / k
        dp[j, 0] = ONE / k
        dp[j, 1] = TWO * _at2(zeta, m, i) * w / k
        dp[j, 2] = ONE
        dp[j, 3] = c2
        dp[j, 4] = ZERO
        dp[j, 5] = ONE if c2 == 0.0 else ZERO
        j += 1
    return j


def _dipole_at(dp, j, sr, si, eps):
    """w, c, w', c' of dipole ``j`` at s (complex pairs), in the order of
    :func:`dualspin.core.charfn._plant_terms`: w = (W2 s + W1) s + W0, c = eps (C2 s + C1) s,
    w' = 2 W2 s + W1, c' = eps (2 C2 s + C1)."""
    a2 = dp[j, 0]
    a1 = dp[j, 1]
    b2 = dp[j, 3]
    b1 = dp[j, 4]
    wr, wi = _cmul(a2 * sr + a1, a2 * si, sr, si)
    wr = wr + dp[j, 2]
    cr, ci = _cmul(eps * (b2 * sr + b1), eps * (b2 * si), sr, si)
    wdr, wdi = TWO * a2 * sr + a1, TWO * a2 * si
    cdr, cdi = eps * (TWO * b2 * sr + b1), eps * (TWO * b2 * si)
    if dp[j, 5] != 0.0:                  # an uncoupled flexible mode: its factor is divided out
        wr, wi, wdr, wdi = ONE, ZERO, ZERO, ZERO
    return wr, wi, cr, ci, wdr, wdi, cdr, cdi


def _products(dp, nd, sr, si, excl):
    """W = prod w_j and S = prod (w_j - c_j) (Eq. 24, eps = 1) of the dipoles but ``excl`` at s: the
    values of :func:`dualspin.core.charfn._plant_terms` for the composite loop."""
    Wr, Wi, Sr, Si = ONE, ZERO, ONE, ZERO
    first = True
    for j in range(nd):
        if j == excl:
            continue
        wr, wi, cr, ci, wdr, wdi, cdr, cdi = _dipole_at(dp, j, sr, si, ONE)
        if first:
            Wr, Wi, Sr, Si = wr, wi, wr - cr, wi - ci
            first = False
        else:
            Wr, Wi = _cmul(Wr, Wi, wr, wi)
            Sr, Si = _cmul(Sr, Si, wr - cr, wi - ci)
    return Wr, Wi, Sr, Si


def _terms(dp, nd, sr, si, eps, model, ev, pre, suf):
    """W, W', S, S' of the dipoles at s without a division (numpy's division-free form,
    :func:`dualspin.core.charfn._terms_exact`, exact where a w_k is zero): prefix products with their
    derivatives; S = prod (w_k - c_k) (Eq. 24) or, coupled, S = W - sum_k c_k b_k a_{k+1} with the
    prefix b_k = w_0 ... w_{k-1} and suffix a_k = w_k ... w_{m-1} products. O(m) for m dipoles.
    ``ev``, ``pre``, ``suf``: scratch of (m, 8), (m + 1, 4), (m + 1, 4)."""
    if nd == 1:       # the general form's products are then by exact ones and its sums with exact zeros
        wr, wi, cr, ci, wdr, wdi, cdr, cdi = _dipole_at(dp, 0, sr, si, eps)
        return wr, wi, wdr, wdi, wr - cr, wi - ci, wdr - cdr, wdi - cdi
    for j in range(nd):
        ev[j, 0], ev[j, 1], ev[j, 2], ev[j, 3], ev[j, 4], ev[j, 5], ev[j, 6], ev[j, 7] = \
            _dipole_at(dp, j, sr, si, eps)
    br, bi, bdr, bdi = ONE, ZERO, ZERO, ZERO
    for k in range(nd):
        pre[k, 0], pre[k, 1], pre[k, 2], pre[k, 3] = br, bi, bdr, bdi
        ar, ai = _cmul(bdr, bdi, ev[k, 0], ev[k, 1])
        cr, ci = _cmul(br, bi, ev[k, 4], ev[k, 5])
        bdr, bdi = ar + cr, ai + ci
        br, bi = _cmul(br, bi, ev[k, 0], ev[k, 1])
    if model == EQ24:
        xr, xi, xdr, xdi = ONE, ZERO, ZERO, ZERO
        for k in range(nd):
            ur, ui = ev[k, 0] - ev[k, 2], ev[k, 1] - ev[k, 3]
            ar, ai = _cmul(xdr, xdi, ur, ui)
            cr, ci = _cmul(xr, xi, ev[k, 4] - ev[k, 6], ev[k, 5] - ev[k, 7])
            xdr, xdi = ar + cr, ai + ci
            xr, xi = _cmul(xr, xi, ur, ui)
        return br, bi, bdr, bdi, xr, xi, xdr, xdi
    xr, xi, xdr, xdi = ONE, ZERO, ZERO, ZERO
    suf[nd, 0], suf[nd, 1], suf[nd, 2], suf[nd, 3] = xr, xi, xdr, xdi
    for k in range(nd - 1, 0, -1):
        ar, ai = _cmul(xdr, xdi, ev[k, 0], ev[k, 1])
        cr, ci = _cmul(xr, xi, ev[k, 4], ev[k, 5])
        xdr, xdi = ar + cr, ai + ci
        xr, xi = _cmul(xr, xi, ev[k, 0], ev[k, 1])
        suf[k, 0], suf[k, 1], suf[k, 2], suf[k, 3] = xr, xi, xdr, xdi
    tr, ti, tdr, tdi = ZERO, ZERO, ZERO, ZERO            # sum_k c_k p_k, sum_k (c'_k p_k + c_k p'_k)
    for k in range(nd):
        pr, pi = _cmul(pre[k, 0], pre[k, 1], suf[k + 1, 0], suf[k + 1, 1])
        ar, ai = _cmul(pre[k, 2], pre[k, 3], suf[k + 1, 0], suf[k + 1, 1])
        cr, ci = _cmul(pre[k, 0], pre[k, 1], suf[k + 1, 2], suf[k + 1, 3])
        pdr, pdi = ar + cr, ai + ci
        ar, ai = _cmul(ev[k, 2], ev[k, 3], pr, pi)
        ur, ui = _cmul(ev[k, 6], ev[k, 7], pr, pi)
        vr, vi = _cmul(ev[k, 2], ev[k, 3], pdr, pdi)
        if k == 0:
            tr, ti, tdr, tdi = ar, ai, ur + vr, ui + vi
        else:
            tr, ti, tdr, tdi = tr + ar, ti + ai, tdr + (ur + vr), tdi + (ui + vi)
    return br, bi, bdr, bdi, br - tr, bi - ti, bdr - tdr, bdi - tdi


def _horner(c, i, sr, si):
    """Polynomial ``c[:, i]`` (highest power first) at s."""
    pr = _at2(c, 0, i) + ZERO * sr
    pi = ZERO * si
    for k in range(1, c.shape[0]):
        pr, pi = _cmul(pr, pi, sr, si)
        pr = pr + _at2(c, k, i)
    return pr, pi


def _horner_imag(c, i, y):
    """:func:`_horner` at s = j y: the complex product by (0, y) is (-pi y, pr y) exactly (its other
    terms are products by zero), so the same bits (but for the sign of a zero) for 3 flops a step."""
    pr = _at2(c, 0, i)
    pi = ZERO
    for k in range(1, c.shape[0]):
        pr, pi = _at2(c, k, i) - pi * y, pr * y
    return pr, pi


def _horner_dual(c, i, sr, si):
    """Polynomial ``c[:, i]`` and its derivative at s."""
    pr = _at2(c, 0, i) + ZERO * sr
    pi = ZERO * si
    dr, di = ZERO, ZERO
    for k in range(1, c.shape[0]):
        tr, ti = _cmul(dr, di, sr, si)
        dr, di = tr + pr, ti + pi
        pr, pi = _cmul(pr, pi, sr, si)
        pr = pr + _at2(c, k, i)
    return pr, pi, dr, di


def _phi(i, sr, si, eps, model, izz, T, num, den, dp, nd, ev, pre, suf):
    """Phi(s) and Phi'(s) of point ``i`` (:func:`dualspin.core.charfn.characteristic`, dipole form):
    Izz s^2 D_G S + N_G exp(-s T) W."""
    Wr, Wi, Wdr, Wdi, Sr, Si, Sdr, Sdi = _terms(dp, nd, sr, si, eps, model, ev, pre, suf)
    Nr, Ni, Ndr, Ndi = _horner_dual(num, i, sr, si)
    Dr, Di, Ddr, Ddi = _horner_dual(den, i, sr, si)
    if T != 0.0:
        ex = _exp(-sr * T)
        e_i = -si * T
        er, ei = ex * _cos(e_i), ex * _sin(e_i)
        ar, ai = _cmul(Ndr, Ndi, er, ei)
        br, bi = _cmul(Nr, Ni, -T * er, -T * ei)
        Ndr, Ndi = ar + br, ai + bi
        Nr, Ni = _cmul(Nr, Ni, er, ei)
    # (((Izz s) s) D) S as dual numbers
    vr, vi, dr, di = izz * sr, izz * si, izz, ZERO
    ar, ai = _cmul(dr, di, sr, si)
    dr, di = ar + vr, ai + vi
    vr, vi = _cmul(vr, vi, sr, si)
    ar, ai = _cmul(dr, di, Dr, Di)
    br, bi = _cmul(vr, vi, Ddr, Ddi)
    dr, di = ar + br, ai + bi
    vr, vi = _cmul(vr, vi, Dr, Di)
    ar, ai = _cmul(dr, di, Sr, Si)
    br, bi = _cmul(vr, vi, Sdr, Sdi)
    dr, di = ar + br, ai + bi
    vr, vi = _cmul(vr, vi, Sr, Si)
    # + N W
    xr, xi = _cmul(Nr, Ni, Wr, Wi)
    ar, ai = _cmul(Ndr, Ndi, Wr, Wi)
    br, bi = _cmul(Nr, Ni, Wdr, Wdi)
    return vr + xr, vi + xi, dr + (ar + br), di + (ai + bi)


# --- the kernels -----------------------------------------------------------------------------------

def closed_form_kernel(n, mode, nut, has_passive, Izz, Ixx, Iyy, Ixz, h, sigma, delta2, zeta, omega_f,
                       num, den, delay, cpl_o, w_o, H_o, so_o, unc_o, seed_o, M_o, tp_o, tc_o, extra_o,
                       uncnet_o):
    """Closed forms of mode ``mode`` (0 = nutation if ``nut``) at every point (Eqs. 12-25, as
    :func:`dualspin.core.solve.closed_forms`)."""
    nd_all = delta2.shape[0] + (1 if nut else 0)
    nblk = (n + BLOCK - 1) // BLOCK
    is_nut = nut and mode == 0
    fm = mode - 1 if nut else mode
    for blk in prange(nblk):
        dp = np.empty((max(nd_all, 1), 6))
        sc = np.empty((5, BLOCK))
        lo = blk * BLOCK
        hi = min(n, lo + BLOCK)
        # two passes over the block, so that the points' chains of dependent operations overlap:
        # (1) the coupling, s_o, N_G(s_o) and D_G(s_o); (2) the divisions and everything after
        for i in range(lo, hi):
            izz = _at(Izz, i)
            if is_nut:
                ixx = _at(Ixx, i)
                ixz = _at(Ixz, i)
                cpl = ixz * ixz / (izz * ixx)
                w = _at(h, i) / _sqrt(ixx * _at(Iyy, i))
            else:
                cpl = _at2(delta2, fm, i) / izz
                w = _at2(omega_f, fm, i)
            sq = _sqrt(ONE - cpl)
            # s_o = j w / sqrt(1 - coupling); numpy's division by (sq, 0) is exactly (0, w (1 / sq))
            if sq > 0.0 and sq < INF and math.isfinite(w):    # always but for a non-physical point
                sor, soi = ZERO, w * (ONE / sq)
                nr, ni = _horner_imag(num, i, soi)
                dr, di = _horner_imag(den, i, soi)
            else:
                sor, soi = _cdiv(ZERO * w, w, sq, ZERO)
                nr, ni = _horner(num, i, sor, soi)
                dr, di = _horner(den, i, sor, soi)
            cpl_o[i] = cpl
            w_o[i] = w
            so_o[i] = complex(sor, soi)
            sc[0, i - lo] = nr
            sc[1, i - lo] = ni
            sc[2, i - lo] = dr
            sc[3, i - lo] = di
            sc[4, i - lo] = sq
        for i in range(lo, hi):
            izz = _at(Izz, i)
            cpl = cpl_o[i]
            w = w_o[i]
            z = ZERO if is_nut else _at2(zeta, fm, i)
            so = so_o[i]
            sor, soi = so.real, so.imag
            q = ONE - cpl
            sq = sc[4, i - lo]
            imag = sq > 0.0 and sq < INF and math.isfinite(w)
            # the composite loop H_k(s_o): G / (Izz s^2) times the other dipoles' W/S (Eq. 24)
            Gr, Gi = _cdiv(sc[0, i - lo], sc[1, i - lo], sc[2, i - lo], sc[3, i - lo])
            T = _at(delay, i)
            if T != 0.0:
                ex = _exp(-sor * T)
                e_i = -soi * T
                Gr, Gi = _cmul(Gr, Gi, ex * _cos(e_i), ex * _sin(e_i))
            if imag:                                         # Izz s^2 = (-(Izz y) y, 0): H = G / that
                iz = ONE / -(izz * soi * soi)
                Hr, Hi = Gr * iz, Gi * iz
            else:
                ar, ai = _cmul(izz * sor, izz * soi, sor, soi)
                Hr, Hi = _cdiv(Gr, Gi, ar, ai)
            if nd_all > 1:
                nd = _dipoles(i, nut, False, Izz, Ixx, Iyy, Ixz, h, sigma, delta2, zeta, omega_f, dp)
                Wr, Wi, Sr, Si = _products(dp, nd, sor, soi, mode)
                Hr, Hi = _cmul(Hr, Hi, Wr, Wi)
                Hr, Hi = _cdiv(Hr, Hi, Sr, Si)
            # M (Eq. 17 from the loop value), the time constants (Eqs. 15/16 and corrected)
            iq = ONE / q                                     # H / (1 - r) by numpy's division: H * (1 / q)
            br, bi = Hr * iq, Hi * iq
            M = ((ONE + br) * (ONE + br) + bi * bi) / bi
            rw = cpl * w
            tp = -TWO * (q * sq) * M / rw
            tc = -TWO * sq * M / rw
            # the first-order root shift -r s_o H / (2 (1 - r + H)) and the seed
            if imag:                                         # (-r s_o) H with s_o = (0, y)
                ry = -cpl * soi
                ar, ai = -(ry * Hi), ry * Hr
            else:
                ar, ai = _cmul(-cpl * sor, -cpl * soi, Hr, Hi)
            dsr, dsi = _cdiv(ar, ai, TWO * (q + Hr), TWO * Hi)
            sdr, sdi = sor + _nan_to_num(dsr), soi + _nan_to_num(dsi)
            zw = -z * w
            if z == 0.0:                                     # sqrt(1 - 0) = 1 exactly
                ur, ui = zw + ZERO, w
            else:
                sz = _sqrt(ONE - z * z)
                ur, ui = zw + ZERO * sz, w * sz
            extra = INF
            if is_nut:
                if extra_o.shape[0] == n:
                    extra = ONE / _at(sigma, i)
                if uncnet_o.shape[0] == n:               # (else sigma = 0: it is the uncoupled root)
                    uncnet_o[i] = complex(ur - _at(sigma, i), ui)
            else:
                sdr = sdr - z * w / q
                extra = q / (z * w)
            H_o[i] = complex(Hr, Hi)
            unc_o[i] = complex(ur, ui)
            seed_o[i] = complex(sdr, sdi)
            M_o[i] = M
            tp_o[i] = tp
            tc_o[i] = tc
            if extra_o.shape[0] == n:                    # (else nutation without passive damping: inf)
                extra_o[i] = extra


def newton_kernel(n, mode, nut, passive, model, eps, maxiter, tol, checks, force, Izz, Ixx, Iyy, Ixz, h,
                  sigma, delta2, zeta, omega_f, num, den, delay, seed, unc, cpl, root_o, flag_o):
    """Newton on Phi from the seed of mode ``mode`` at every point (:func:`dualspin.core.solve.newton`,
    ``maxiter`` iterations, |ds| <= ``tol`` |s|). With ``checks`` (:func:`~dualspin.core.solve.exact_roots`)
    the seed is moved by the passive dissipation's shift of the uncoupled root, an uncoupled flexible
    mode keeps its uncoupled root, and ``flag_o`` marks the doubtful points (not converged, jumped,
    lost the frequency, or ``force``); without, ``flag_o`` is the converged mask."""
    nd = delta2.shape[0] + (1 if nut else 0)
    bs = max(1, min(BLOCK, 1024 // max(nd, 1)))   # points per block: its dipoles' scratch <= 48 kB
    nblk = (n + bs - 1) // bs
    is_nut = nut and mode == 0
    for blk in prange(nblk):
        lo = blk * bs
        hi = min(n, lo + bs)
        dp = np.empty((bs, max(nd, 1), 6))
        ev, pre, suf = np.empty((max(nd, 1), 8)), np.empty((nd + 1, 4)), np.empty((nd + 1, 4))
        st = np.empty((6, bs))                    # s, the seed, the uncoupled root (re, im)
        state = np.zeros(bs, np.int8)             # 0 iterating, 1 converged, 2 stopped, 3 uncoupled
        active = 0
        for i in range(lo, hi):
            p = i - lo
            s0 = seed[i]
            s0r, s0i = s0.real, s0.imag
            u = unc[i]
            ur, ui = u.real, u.imag
            if checks:
                if (not is_nut) and _at(cpl, i) == 0.0:    # an uncoupled flexible mode: exactly its root
                    state[p] = 3
                    root_o[i] = complex(ur, ui)
                    flag_o[i] = False
                    continue
                if passive and is_nut:                     # seed + (start - uncoupled), start = unc - sigma
                    sg = _at(sigma, i)
                    s0r = s0r + ((ur - sg) - ur)
                    s0i = s0i + ((ui - ZERO) - ui)
            _dipoles(i, nut, passive, Izz, Ixx, Iyy, Ixz, h, sigma, delta2, zeta, omega_f, dp[p])
            st[0, p], st[1, p], st[2, p], st[3, p], st[4, p], st[5, p] = s0r, s0i, s0r, s0i, ur, ui
            active += 1
        # the block's points iterate in lock-step (their chains of dependent operations overlap);
        # each does exactly its own Newton steps and stops at its own convergence
        it = 0
        while active > 0 and it < maxiter:
            it += 1
            for i in range(lo, hi):
                p = i - lo
                if state[p] != 0:
                    continue
                sr, si = st[0, p], st[1, p]
                fvr, fvi, fdr, fdi = _phi(i, sr, si, eps, model, _at(Izz, i), _at(delay, i), num, den, dp[p], nd,
                                          ev, pre, suf)
                dsr, dsi = _cdiv(fvr, fvi, fdr, fdi)
                sr, si = sr - dsr, si - dsi
                st[0, p], st[1, p] = sr, si
                if not _finite(sr, si):
                    state[p] = 2
                    active -= 1
                elif _within(dsr, dsi, sr, si, tol):
                    state[p] = 1
                    active -= 1
        for i in range(lo, hi):
            p = i - lo
            if state[p] == 3:
                continue
            conv = state[p] == 1
            sr, si, s0r, s0i, ur, ui = st[0, p], st[1, p], st[2, p], st[3, p], st[4, p], st[5, p]
            if checks:
                jumped = _cabs(sr - s0r, si - s0i) > HALF * _cabs(s0r - ur, s0i - ui) + 1e-9 * _cabs(s0r, s0i)
                lost = si < 0.25 * abs(ui)
                flag_o[i] = (not conv) or jumped or lost or force
            else:
                flag_o[i] = conv
            root_o[i] = complex(sr, si)


def _phi_at(i, sr, si, eps, model, izz, T, num, den, dp, nd, ev, pre, suf):
    """:func:`_phi` as a call of its own (compiled once, not inlined): the continuation evaluates Phi
    at five places, and five inlined copies of it took numba two minutes longer to compile."""
    return _phi(i, sr, si, eps, model, izz, T, num, den, dp, nd, ev, pre, suf)


def continuation_kernel(n, nut, passive, model, steps, path_tol, tol, de, Izz, Ixx, Iyy, Ixz, h, sigma, delta2,
                        zeta, omega_f, num, den, delay, start, root_o, ok_o, evals_o):
    """Continuation in the coupling eps from ``start`` (each point's root at eps = 0) to eps = 1 in
    ``steps`` fixed steps at every point (:func:`dualspin.core.solve.continuation`, step for step):
    a tangent predictor, taken where the last corrector evaluated Phi (dPhi/deps one-sided in the
    coupled model, where Phi is linear in eps, else central with step ``de``), and a Newton corrector of
    at most 20 iterations that stops at a step of ``path_tol`` relative (``tol`` on the last step). A
    step is accepted if Newton converged; the point stays ``ok_o`` only while every corrector converged
    and moved the prediction by little against the step. ``evals_o``: evaluations of Phi per point."""
    nd = delta2.shape[0] + (1 if nut else 0)
    nblk = (n + BLOCK - 1) // BLOCK
    hs = ONE / steps
    for blk in prange(nblk):
        lo = blk * BLOCK
        hi = min(n, lo + BLOCK)
        dp = np.empty((max(nd, 1), 6))
        ev, pre, suf = np.empty((max(nd, 1), 8)), np.empty((nd + 1, 4)), np.empty((nd + 1, 4))
        for i in range(lo, hi):
            _dipoles(i, nut, passive, Izz, Ixx, Iyy, Ixz, h, sigma, delta2, zeta, omega_f, dp)
            izz, T = _at(Izz, i), _at(delay, i)
            sr, si = start[i].real, start[i].imag
            fvr, fvi, fdr, fdi = _phi_at(i, sr, si, ZERO, model, izz, T, num, den, dp, nd, ev, pre, suf)
            zr, zi = sr, si                   # where the tangent is taken: the start, then each corrector's last iterate
            evals = 1
            ok = True
            for k in range(steps):
                eps = k * hs
                if model == COUPLED:          # Phi(z; eps + 1) - Phi(z; eps)
                    gr, gi, _, _ = _phi_at(i, zr, zi, eps + ONE, model, izz, T, num, den, dp, nd, ev, pre, suf)
                    gr, gi = gr - fvr, gi - fvi
                    evals += 1
                else:
                    ar, ai, _, _ = _phi_at(i, zr, zi, eps + de, model, izz, T, num, den, dp, nd, ev, pre, suf)
                    br, bi, _, _ = _phi_at(i, zr, zi, eps - de, model, izz, T, num, den, dp, nd, ev, pre, suf)
                    gr, gi = (ar - br) / (TWO * de), (ai - bi) / (TWO * de)
                    evals += 2
                qr, qi = _cdiv(hs * gr, hs * gi, fdr, fdi)
                pr, pi = sr - qr, si - qi
                tl = path_tol if k < steps - 1 else tol
                xr, xi = pr, pi
                conv = False
                for it in range(20):
                    fvr, fvi, fdr, fdi = _phi_at(i, xr, xi, eps + hs, model, izz, T, num, den, dp, nd, ev, pre, suf)
                    evals += 1
                    zr, zi = xr, xi
                    dsr, dsi = _cdiv(fvr, fvi, fdr, fdi)
                    xr, xi = xr - dsr, xi - dsi
                    if not _finite(xr, xi):
                        break
                    if _within(dsr, dsi, xr, xi, tl):
                        conv = True
                        break
                small = _cabs(xr - pr, xi - pi) <= 0.3 * _cabs(xr - sr, xi - si) + 1e-10 * _cabs(sr, si)
                ok = ok and conv and small
                if conv:
                    sr, si = xr, xi
            root_o[i] = complex(sr, si)
            ok_o[i] = ok
            evals_o[i] = evals


_HELPERS = ("_sqrt", "_exp", "_cos", "_sin", "_cmul", "_cdiv", "_cabs", "_within", "_finite", "_nan_to_num", "_at",
            "_at2", "_dipoles", "_dipole_at", "_products", "_terms", "_horner", "_horner_imag", "_horner_dual",
            "_phi", "_phi_at")
_KERNELS = ("closed_form_kernel", "newton_kernel", "continuation_kernel")
# helpers that take arrays are inlined by numba (a call would pass each array's struct and count its
# references); the scalar ones LLVM inlines itself
_INLINE = ("_at", "_at2", "_dipoles", "_dipole_at", "_products", "_terms", "_horner", "_horner_imag",
           "_horner_dual", "_phi")


# --- compiled or interpreted ---------------------------------------------------------------------

class _Interpreted:
    """The kernels run by the interpreter (numpy scalars; division by zero gives inf/nan)."""

    def __getattr__(self, name):
        f = globals()[name]

        def run(*args):
            with np.errstate(all="ignore"):
                return f(*args)
        return run


_PY = _Interpreted()
_JIT = None
_JIT_LOCK = threading.Lock()      # one compilation / cache load
_RUN_LOCK = threading.Lock()      # one parallel kernel at a time (numba's threading layers and
                                  # 2 x 2 threads on 2 cores: a second caller waits, the first uses every core)


def _compile():
    """numba copies of the kernels: the same functions with their globals rebound to the compiled
    helpers and ``prange`` to numba's."""
    global _JIT
    with _JIT_LOCK:
        if _JIT is None:
            import numba
            g = dict(globals())
            g["prange"] = numba.prange
            opts = dict(cache=True, error_model="numpy", nogil=True)
            sigs = _signatures(numba.types)
            for name in _HELPERS + _KERNELS:
                f = globals()[name]
                fn = types.FunctionType(f.__code__, g, name, f.__defaults__)
                fn.__qualname__, fn.__module__, fn.__doc__ = f.__qualname__, f.__module__, f.__doc__
                if name in _KERNELS:     # one signature each (inputs read-only: any array converts to it)
                    g[name] = numba.njit(sigs[name], parallel=True, **opts)(fn)
                else:                    # inlined into the kernels (no call, no reference counting)
                    g[name] = numba.njit(inline="always" if name in _INLINE else "never", **opts)(fn)
            _JIT = types.SimpleNamespace(**{k: g[k] for k in _KERNELS})
    return _JIT


def _signatures(t):
    f1, f2 = (t.Array(t.float64, k, "C", readonly=True) for k in (1, 2))
    c1 = t.Array(t.complex128, 1, "C", readonly=True)
    o1, oc, ob = t.Array(t.float64, 1, "C"), t.Array(t.complex128, 1, "C"), t.Array(t.boolean, 1, "C")
    i, b = t.int64, t.boolean
    batch = (f1,) * 6 + (f2,) * 5 + (f1,)
    return {"closed_form_kernel": t.void(i, i, b, b, *batch, o1, o1, oc, oc, oc, oc, o1, o1, o1, o1, oc),
            "newton_kernel": t.void(i, i, b, b, i, t.float64, i, t.float64, b, b, *batch, c1, c1, f1, oc, ob),
            "continuation_kernel": t.void(i, b, b, i, i, t.float64, t.float64, t.float64, *batch, c1, oc, ob,
                                          t.Array(t.int64, 1, "C"))}


def is_cached() -> bool:
    """Whether numba's cache holds both compiled kernels for this source (else the first batch of
    :data:`COMPILED_MIN_POINTS` points or more in a process compiles them, once after installation:
    20-30 s on 2 cores, then 0.3-0.5 s to load). True once they are loaded in this process. Reads
    numba's own cache index through lazy dispatchers of the same functions (nothing is compiled)."""
    if _JIT is not None:
        return True
    import numba
    try:
        for name in _KERNELS:
            f = globals()[name]
            fn = types.FunctionType(f.__code__, dict(globals()), name, f.__defaults__)
            fn.__qualname__, fn.__module__ = f.__qualname__, f.__module__
            if not numba.njit(cache=True)(fn)._cache._cache_file._load_index():
                return False
        return True
    except Exception:        # a numba whose cache layout differs: say it is not cached
        return False


def warm() -> None:
    """Compile (or load) the kernels now: ``make demo`` calls it after installation, so that the
    first sweep of a user does not wait for the compilation."""
    _compile()


def enabled() -> bool:
    """The kernels compute the closed forms and the ordinary points' Newton unless the environment
    variable ``DUALSPIN_KERNELS`` is ``numpy`` (the stage-by-stage numpy path)."""
    return os.environ.get("DUALSPIN_KERNELS", "").strip().lower() != "numpy"


def compiled_loaded() -> bool:
    """Whether the compiled kernels are loaded in this process."""
    return _JIT is not None


def backend(n: int, prefer: str | None = None, modes: int = 1) -> str:
    """``"compiled"`` or ``"python"`` for a batch of ``n`` points of ``modes`` modes: compiled from
    :data:`COMPILED_MIN_POINTS` points or :data:`COMPILED_MIN_MODES` modes on, or when already
    loaded; ``prefer`` (or the environment variable ``DUALSPIN_KERNELS``) forces one. Either gives
    the same bits."""
    prefer = prefer or os.environ.get("DUALSPIN_KERNELS", "").strip().lower() or None
    if prefer in ("compiled", "python"):
        return prefer
    big = n >= COMPILED_MIN_POINTS or modes >= COMPILED_MIN_MODES
    return "compiled" if (_JIT is not None or big or _tier_up()) else "python"


_INTERPRETED = {"evaluations": 0, "cached": None}   # this process's interpreted continuations


def _tier_up() -> bool:
    """Whether this process has run :data:`TIER_UP_EVALUATIONS` evaluations of Phi interpreted and the
    compiled kernels are in numba's cache (asked once, when the count is first reached)."""
    if _INTERPRETED["evaluations"] < TIER_UP_EVALUATIONS:
        return False
    if _INTERPRETED["cached"] is None:
        _INTERPRETED["cached"] = is_cached()
    return _INTERPRETED["cached"]


def _run(name, pk, prefer, *args):
    n = pk.n
    if backend(n, prefer, pk.n_modes) == "python":
        return getattr(_PY, name)(*args)
    f = getattr(_compile(), name)
    with _RUN_LOCK:
        if n > SERIAL_MAX_POINTS:
            return f(*args)
        import numba
        threads = numba.get_num_threads()
        numba.set_num_threads(1)           # this thread's parallel regions; the same bits on any count
        try:
            return f(*args)
        finally:
            numba.set_num_threads(threads)


# --- packing a batch -----------------------------------------------------------------------------

def _vec(a, n):
    """A per-point parameter as a C-contiguous float64 vector of n (varied) or 1 (constant)."""
    a = np.asarray(a, float)
    if a.ndim == 0 or a.size == 1:
        return a.reshape(1).copy()
    a = a.reshape(-1)
    if a.strides[0] == 0:
        return a[:1].copy()
    return np.ascontiguousarray(a)


def _mat(a, n):
    """A per-mode, per-point parameter (m, ...) as (m, n) or (m, 1), C-contiguous float64."""
    a = np.asarray(a, float)
    m = a.shape[0] if a.ndim else 1
    if a.size == 0:
        return np.zeros((0, 1))
    a = a.reshape(m, -1)
    if a.shape[1] > 1 and a.strides[1] == 0:
        a = a[:, :1]
    return np.ascontiguousarray(a)


def _coefs(cs, n):
    """Controller coefficients (highest first; each a scalar or n values) as (k, n) or (k, 1)."""
    arrs = [np.asarray(c, float) for c in cs]
    vary = [a.size > 1 and not (a.ndim and np.asarray(a).strides[-1] == 0) for a in arrs]
    if not any(vary):
        return np.array([[float(a.reshape(-1)[0])] for a in arrs])
    return np.ascontiguousarray(np.stack([np.broadcast_to(a.reshape(-1) if a.size > 1 else a.reshape(()), (n,))
                                          for a in arrs]))


class Packed:
    """The arrays of a :class:`~dualspin.core.charfn.Batch` that the kernels read: each parameter
    C-contiguous float64 over the n points, or of one value where it is the same for all (no copy
    of a varied array that is already contiguous)."""

    __slots__ = ("n", "nut", "has_passive", "sigma_nonzero", "arrays")

    def __init__(self, b):
        p = b.plant
        n = b.n
        self.n, self.nut, self.has_passive = n, bool(p.nutation), bool(b.has_passive)
        sigma = _vec(p.sigma, n)
        if sigma.size > 1 and not sigma.any():
            sigma = np.zeros(1)
        self.sigma_nonzero = bool(sigma.any())
        self.arrays = (_vec(p.Izz, n), _vec(p.Ixx, n), _vec(p.Iyy, n), _vec(p.Ixz, n), _vec(p.h, n),
                       sigma, _mat(p.delta2, n), _mat(p.zeta, n), _mat(p.omega_f, n),
                       _coefs(b.num, n), _coefs(b.den, n), _vec(b.delay, n))
        m = self.arrays[6].shape[0]
        for a in self.arrays:        # the compiled loops do not check their indices: every array here
            if a.shape[-1] not in (1, n) or (a.ndim == 2 and a is not self.arrays[9] and a is not self.arrays[10]
                                             and a.shape[0] != m):
                raise ValueError(f"batch of {n} points: a parameter of shape {a.shape}")
        if self.arrays[9].shape[0] < 1 or self.arrays[10].shape[0] < 1:
            raise ValueError("controller without coefficients")

    @property
    def n_modes(self) -> int:
        return self.arrays[6].shape[0] + (1 if self.nut else 0)


def pack(b) -> Packed:
    return Packed(b)


def closed_form_mode(pk: Packed, mode: int, prefer: str | None = None) -> dict:
    """The closed forms of mode ``mode`` at every point: ``coupling, omega, H, s_o, uncoupled, seed,
    M, tau_published, tau_corrected, tau_extra`` and (nutation) ``uncoupled_net``."""
    n = pk.n
    c = lambda: np.empty(n, complex)  # noqa: E731
    r = lambda: np.empty(n)  # noqa: E731
    nut = pk.nut and mode == 0
    net = nut and pk.sigma_nonzero
    none = nut and not pk.has_passive                  # tau_extra: no passive damping, inf everywhere
    out = dict(coupling=r(), omega=r(), H=c(), s_o=c(), uncoupled=c(), seed=c(), M=r(), tau_published=r(),
               tau_corrected=r(), tau_extra=np.empty(0) if none else r(),
               uncoupled_net=c() if net else np.empty(0, complex))
    _run("closed_form_kernel", pk, prefer, n, mode, pk.nut, pk.has_passive, *pk.arrays, *out.values())
    if not net:            # u - 0 = u: the same values (as numpy's path shares it for a flexible mode)
        out["uncoupled_net"] = out["uncoupled"]
    if none:               # a constant: a read-only view, as numpy's path gives several fields
        out["tau_extra"] = np.broadcast_to(INF, (n,))
    return out


def _cvec(a, n):
    a = np.asarray(a, complex).reshape(-1)
    if a.size != n:
        a = np.broadcast_to(a, (n,))      # (raises unless a single value)
    return np.ascontiguousarray(a)


def newton_mode(pk: Packed, mode: int, seed, uncoupled, coupling, passive=False, model="coupled", eps=1.0,
                maxiter=30, tol=1e-13, checks=True, force=False, prefer: str | None = None):
    """Newton on Phi for mode ``mode`` from ``seed`` (see :func:`newton_kernel`): ``(roots, flags)``."""
    n = pk.n
    coupling = _vec(coupling, n)
    if coupling.size not in (1, n):
        raise ValueError(f"batch of {n} points: coupling of {coupling.size}")
    root, flag = np.empty(n, complex), np.empty(n, np.bool_)
    _run("newton_kernel", pk, prefer, n, mode, pk.nut, bool(passive), EQ24 if model == "eq24" else COUPLED,
         float(eps), int(maxiter), float(tol), bool(checks), bool(force), *pk.arrays,
         _cvec(seed, n), _cvec(uncoupled, n), coupling, root, flag)
    return root, flag


def continuation_points(pk: Packed, start, passive=False, model="coupled", steps=32, path_tol=1e-10,
                        tol=1e-13, de=1e-6, prefer: str | None = None):
    """Continuation in the coupling from ``start`` at every point (see :func:`continuation_kernel`):
    ``(roots, ok, evaluations)``."""
    n = pk.n
    root, ok, evals = np.empty(n, complex), np.empty(n, np.bool_), np.empty(n, np.int64)
    interpreted = backend(n, prefer, pk.n_modes) == "python"
    _run("continuation_kernel", pk, prefer, n, pk.nut, bool(passive), EQ24 if model == "eq24" else COUPLED,
         int(steps), float(path_tol), float(tol), float(de), *pk.arrays, _cvec(start, n), root, ok, evals)
    if interpreted:
        _INTERPRETED["evaluations"] += int(evals.sum())
    return root, ok, evals


# --- flops ---------------------------------------------------------------------------------------

def flops_per_point(pk: Packed, iterations: float, mode: int = 0, passive: bool = False,
                    model: str = "coupled") -> dict:
    """Floating-point operations per point of mode ``mode``, counted from the kernels' formulas above
    (+, -, *, / and sqrt one each; a complex multiply 6, a complex division 10 of which 2 divisions;
    a delay's exp and sincos one each): ``closed_form`` (:func:`closed_form_kernel`),
    ``newton_iteration`` (one step of :func:`newton_kernel`: Phi, Phi' and the update),
    ``setup`` (the dipoles' coefficients, the seed's shift and the checks after Newton) and
    ``exact_root`` = setup + ``iterations`` x newton_iteration."""
    n_num, n_den = pk.arrays[9].shape[0], pk.arrays[10].shape[0]
    nd, n_flex = pk.n_modes, pk.arrays[6].shape[0]
    delay = bool(np.any(pk.arrays[11] != 0))
    is_nut = pk.nut and mode == 0
    dipoles = (15 if pk.nut else 0) + 7 * n_flex                 # _dipoles
    at = 31                                                      # _dipole_at: w, c, w', c'
    # closed forms: (1) coupling, s_o, Horner at s_o = j y (3 a step); (2) G = N/D, H, M, taus, seed
    closed = (6 if is_nut else 1) + 2 + 2 + 3 * (n_num - 1) + 3 * (n_den - 1)
    closed += 2 + 10 + (13 if delay else 0) + 5 + 3 + 5 + 8 + 3 + 13 + 2 + 7 + (1 if is_nut else 5)
    if nd > 1:                                                   # the other dipoles' W / S (Eq. 24)
        closed += dipoles + (at + 2) + (at + 14) * (nd - 2) + 16
    # Newton: W, W', S, S' (prefix and suffix products), N_G, D_G with derivatives (15 a step),
    # Izz s^2 D S + N W as dual numbers (80), the step ds = Phi / Phi' and |ds| <= tol |s| (21)
    if nd == 1:
        terms = at + 4
    elif model == "eq24":
        terms = at * nd + 20 * nd + 24 * nd
    else:
        terms = at * nd + 20 * nd + 20 * (nd - 1) + 44 * nd
    it = terms + 6 + 15 * (n_num - 1) + 15 * (n_den - 1) + (29 if delay else 0) + 80 + 21
    setup = dipoles + (4 if (passive and is_nut) else 0) + 20
    return {"closed_form": int(closed), "newton_iteration": int(it), "setup": int(setup),
            "exact_root": int(round(setup + iterations * it))}
