"""Loop margins of the rigid-body despin loop H(s) = G(s) / (Izz^P s^2).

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

import control
import numpy as np
from scipy.optimize import brentq

from .compensators import as_controller


@dataclass(frozen=True)
class Margins:
    """Gain margin (dB, closest to instability), phase margin (deg) and their frequencies (rad/s)."""

    gain_margin_db: float
    phase_margin_deg: float
    crossover_rad_s: float          # gain crossover |H| = 1 (of the phase margin)
    phase_crossover_rad_s: float    # where the phase is -180 deg (of the gain margin)
    upper_gain_margin_db: float     # smallest gain increase to instability (inf if none)
    lower_gain_margin_db: float     # smallest gain decrease to instability (-inf if none)


def rigid_loop_tf(Izz_payload: float, controller) -> control.TransferFunction:
    """H(s) = G(s) / (Izz^P s^2), rational part (delay excluded)."""
    c = as_controller(controller)
    return control.tf(c.num, Izz_payload * np.polymul(c.den, [1.0, 0.0, 0.0]))


def _grid(c) -> np.ndarray:
    corners = np.abs(np.concatenate([np.roots(c.den), np.roots(c.num)]))
    corners = corners[corners > 0]
    lo = min(corners.min() if corners.size else 1.0, 1.0) * 1e-4
    hi = max(corners.max() if corners.size else 1.0, 1.0, 1.0 / c.delay if c.delay else 1.0) * 1e4
    return np.logspace(math.log10(lo), math.log10(hi), 40000)


def _crossings(f, w):
    """Refined zeros of the real function f on the grid w (sign changes)."""
    y = f(w)
    idx = np.nonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)[0]
    return np.array([brentq(f, w[i], w[i + 1], xtol=1e-14, rtol=1e-13) for i in idx])


def rigid_loop_margins(Izz_payload: float, controller) -> Margins:
    """Margins of H(s) = G(s) exp(-s T) / (Izz^P s^2) from its exact frequency response."""
    c = as_controller(controller)

    def L(w):
        w = np.asarray(w, float)
        return c(1j * w) / (Izz_payload * (1j * w) ** 2)

    w = _grid(c)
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
