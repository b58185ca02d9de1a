"""Loop margins of the rigid-body despin loop H(s) = G(s) / (Izz^P s^2), from coefficient arrays.

These are the margins an attitude-control engineer quotes for the despin
loop (the paper's H(s), "excluding nutation dipole and elastic modes").
They are found on the *exact* frequency response (a transport delay
included) by locating the crossings on a dense logarithmic grid and
refining each with Brent's method; the conventions are python-control's
``stability_margins`` (gain margin closest to 0 dB, phase margin smallest
in magnitude), which the tests use as the reference for rational loops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .controller import horner


@dataclass(frozen=True)
class Margins:
    """Gain margin (dB, closest to instability), phase margin (deg) and their frequencies (rad/s)."""

    gain_margin_db: float
    phase_margin_deg: float
    crossover_rad_s: float          # gain crossover |H| = 1 (of the phase margin)
    phase_crossover_rad_s: float    # where the phase is -180 deg (of the gain margin)
    upper_gain_margin_db: float     # smallest gain increase to instability (inf if none)
    lower_gain_margin_db: float     # smallest gain decrease to instability (-inf if none)


def _grid(num, den, delay) -> np.ndarray:
    corners = np.abs(np.concatenate([np.roots(den), np.roots(num)]))
    corners = corners[corners > 0]
    lo = min(corners.min() if corners.size else 1.0, 1.0) * 1e-4
    hi = max(corners.max() if corners.size else 1.0, 1.0, 1.0 / delay if delay else 1.0) * 1e4
    return np.logspace(math.log10(lo), math.log10(hi), 40000)


def _crossings(f, w):
    """Refined zeros of the real function f on the grid w (sign changes)."""
    y = f(w)
    idx = np.nonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)[0]
    return np.array([brentq(f, w[i], w[i + 1], xtol=1e-14, rtol=1e-13) for i in idx])


def loop_margins(num, den, delay: float, Izz_payload: float) -> Margins:
    """Margins of H(s) = G(s) exp(-s T) / (Izz^P s^2), G = num/den (highest power first), from its exact
    frequency response."""
    num, den = np.asarray(num, float), np.asarray(den, float)

    def L(w):
        s = 1j * np.asarray(w, float)
        g = np.polyval(num, s) / np.polyval(den, s)
        if delay:
            g = g * np.exp(-s * delay)
        return g / (Izz_payload * s * s)

    w = _grid(num, den, delay)
    wc = _crossings(lambda x: np.log(np.abs(L(x))), w)
    w180 = _crossings(lambda x: L(x).imag, w)
    w180 = w180[L(w180).real < 0] if w180.size else w180
    pm = np.remainder(np.angle(L(wc), deg=True), 360.0) - 180.0 if wc.size else np.array([])
    with np.errstate(divide="ignore"):
        gm_db = -20 * np.log10(np.abs(L(w180))) if w180.size else np.array([])
    if gm_db.size:
        i = int(np.argmin(np.abs(gm_db)))
        gm, wg = float(gm_db[i]), float(w180[i])
    else:
        gm, wg = math.inf, math.nan
    if pm.size:
        j = int(np.argmin(np.abs(pm)))
        p, wp = float(pm[j]), float(wc[j])
    else:
        p, wp = math.inf, math.nan
    up, lo = gm_db[gm_db > 0], gm_db[gm_db < 0]
    return Margins(gm, p, wp, wg,
                   float(up.min()) if up.size else math.inf,
                   float(lo.max()) if lo.size else -math.inf)


def batch_margins(num: list, den: list, delay, Izz, n: int = 3000, w_range=(1e-4, 1e4)):
    """Vectorised margins of H = G/(Izz s^2) for N designs (coefficient lists of (N,) arrays):
    (gain margin dB closest to 0, phase margin deg smallest in magnitude, gain crossover rad/s),
    each (N,), found on a logarithmic grid with linear interpolation between grid points
    (relative frequency error about 3e-3 / n); the conventions of :func:`rigid_loop_margins`."""
    w = np.logspace(math.log10(w_range[0]), math.log10(w_range[1]), n)
    s = 1j * w[None, :]
    col = lambda c: np.asarray(c, float).reshape(-1, 1) if np.ndim(c) else c  # noqa: E731
    G = horner([col(c) for c in num], s) / horner([col(c) for c in den], s)
    if np.any(delay):
        G = G * np.exp(-s * col(delay))
    H = G / (col(Izz) * s * s)
    N = H.shape[0]
    lg = np.log(np.abs(H))
    pm = np.full(N, np.inf)
    wc = np.full(N, np.nan)
    cross = np.sign(lg[:, :-1]) * np.sign(lg[:, 1:]) < 0
    ii, jj = np.nonzero(cross)
    if ii.size:
        f = lg[ii, jj] / (lg[ii, jj] - lg[ii, jj + 1])
        wk = w[jj] * (w[jj + 1] / w[jj]) ** f
        Hk = H[ii, jj] + f * (H[ii, jj + 1] - H[ii, jj])
        pmk = np.remainder(np.degrees(np.angle(Hk)), 360.0) - 180.0
        order = np.lexsort((np.abs(pmk), ii))
        first = np.unique(ii[order], return_index=True)[1]
        pm[ii[order][first]] = pmk[order][first]
        wc[ii[order][first]] = wk[order][first]
    gm = np.full(N, np.inf)
    im = H.imag
    cross = (np.sign(im[:, :-1]) * np.sign(im[:, 1:]) < 0)
    ii, jj = np.nonzero(cross)
    if ii.size:
        f = im[ii, jj] / (im[ii, jj] - im[ii, jj + 1])
        re = H.real[ii, jj] + f * (H.real[ii, jj + 1] - H.real[ii, jj])
        neg = re < 0
        ii, re = ii[neg], re[neg]
        gmk = -20 * np.log10(np.abs(re))
        order = np.lexsort((np.abs(gmk), ii))
        first = np.unique(ii[order], return_index=True)[1]
        gm[ii[order][first]] = gmk[order][first]
    return gm, pm, wc
