"""Decay measurement from transients: time constants and damping ratios with uncertainties.

Pure numpy. The extrema of an oscillation are located to sub-sample accuracy
(parabola through each local extremum of |x|), and ln|extremum| is fitted by
least squares against time: the slope is the decay rate, its standard error
the uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DecayFit:
    """Exponential envelope fit: rate sigma (1/s, > 0 decays), tau = 1/sigma, frequency (rad/s)."""

    rate: float
    rate_sigma: float
    frequency: float
    n_extrema: int
    t_start: float
    t_end: float

    @property
    def tau(self) -> float:
        return 1.0 / self.rate if self.rate != 0 else math.inf

    @property
    def tau_sigma(self) -> float:
        return self.rate_sigma / self.rate**2 if self.rate != 0 else math.inf

    @property
    def damping_ratio(self) -> float:
        """zeta = sigma / sqrt(sigma^2 + omega_d^2)."""
        return self.rate / math.hypot(self.rate, self.frequency)

    @property
    def damping_ratio_sigma(self) -> float:
        w2 = self.frequency**2
        return self.rate_sigma * w2 / (self.rate**2 + w2) ** 1.5

    def to_dict(self) -> dict:
        return {"tau_s": self.tau, "tau_sigma_s": self.tau_sigma, "rate_per_s": self.rate,
                "rate_sigma_per_s": self.rate_sigma, "frequency_rad_s": self.frequency,
                "damping_ratio": self.damping_ratio, "damping_ratio_sigma": self.damping_ratio_sigma,
                "n_extrema": self.n_extrema, "t_start_s": self.t_start, "t_end_s": self.t_end}


def extrema(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times and |values| of the local extrema of x, refined by a parabola through 3 samples."""
    a = np.abs(x)
    i = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]) & (np.sign(x[1:-1]) == np.sign(x[:-2]))
                   & (np.sign(x[1:-1]) == np.sign(x[2:])))[0] + 1
    y0, y1, y2 = a[i - 1], a[i], a[i + 1]
    den = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(den != 0, 0.5 * (y0 - y2) / den, 0.0)
    dt = t[1] - t[0]
    return t[i] + d * dt, y1 - 0.25 * (y0 - y2) * d


def fit_decay(t, x, t_start: float = 0.0, floor: float = 1e-7) -> DecayFit | None:
    """Fit the exponential envelope of the oscillation x(t) for t >= t_start.

    Extrema below ``floor`` times the largest one are ignored (round-off).
    Returns None with fewer than four usable extrema.
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    tp, ap = extrema(t, x)
    keep = (tp >= t_start) & (ap > floor * (ap.max() if ap.size else 0.0))
    tp, ap = tp[keep], ap[keep]
    if tp.size < 4:
        return None
    A = np.vstack([np.ones_like(tp), tp]).T
    coef, *_ = np.linalg.lstsq(A, np.log(ap), rcond=None)
    resid = np.log(ap) - A @ coef
    dof = max(tp.size - 2, 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    # extrema of |x| come twice per period
    half = np.diff(tp)
    freq = math.pi / float(np.median(half)) if half.size else math.nan
    return DecayFit(float(-coef[1]), float(math.sqrt(cov[1, 1])), freq, int(tp.size), float(tp[0]), float(tp[-1]))
