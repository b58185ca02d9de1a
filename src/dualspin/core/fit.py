"""Decay measurement from transients: decay rate, frequency and damping ratio of one mode.

Pure numpy/scipy. Two methods:

* :func:`fit_mode` (what :func:`dualspin.simulate.simulate` uses) measures ONE mode of a
  signal that may hold several, at the frequency where that mode is expected
  (the imaginary part of its exact closed-loop root), by complex demodulation:

  1. ``z(t) = x(t) exp(-j omega_0 t)`` moves the mode to (nearly) zero frequency; every other
     component of ``x`` lands at its offset from omega_0: another mode at ``omega_j`` at
     ``omega_j - omega_0`` and ``-omega_j - omega_0``, a non-oscillatory part (a slow real root, an
     offset) at ``-omega_0``, and the mode's own negative-frequency half at ``-2 omega_0``.
  2. A linear-phase low-pass (a Kaiser-windowed sinc, 160 dB stop band by default) whose stop
     band begins before the nearest of those offsets, Delta, keeps the mode and rejects the rest
     (pass-band edge Delta/4, cut-off Delta/2, stop-band edge 3 Delta/4). A time-invariant filter
     maps a damped exponential ``C exp(s t)`` onto ``H(s) C exp(s t)``: the same decay rate and
     frequency, so the filter does not bias the fit, it only rejects the other modes.
  3. ``ln |z_f|`` and the unwrapped phase of ``z_f`` are fitted by weighted least squares
     against time (weights ``|z_f|^2``: additive noise moves both by ``noise / |z_f|``): the
     slopes are minus the decay rate sigma and the frequency offset, so the fitted frequency
     ``omega_0 + d phase/dt`` is measured from the data, not copied from omega_0. The fit uses
     the stretch where ``|z_f|`` stands ``snr`` (100) times above a floor (the stop-band leakage
     of what the filter removed, plus ``noise`` times the signal's peak) and, within it, where
     log-amplitude and phase stay on their straight lines: grown from the large-amplitude end
     until a sample leaves them by more than ``tol`` (1 %) or 6 standard deviations of the noise
     seen so far. That is where an unmodelled component (a nonlinear harmonic in the
     transition band, say) or the noise floor takes over.
  4. Standard errors come from the weighted residuals, with the number of samples replaced by
     the number of independent ones (one per filter correlation time pi/omega_c): the filtered
     residuals are correlated over that time. With white noise on the signal they match the
     scatter of repeated fits (tested).

  The result carries a ``warning`` (None or text) whenever the measurement is ill-conditioned:
  the mode is not excited (its component never rises above the floor: nothing is fitted,
  rather than fitting another mode), another component lies inside the filter band (the
  record is too short to separate them), too few cycles, the decay not resolved, an envelope
  that is not exponential, or a fitted frequency far from the expected one.

* :func:`fit_decay`, the older extrema envelope fit (parabola through each local extremum of
  ``|x|``, ``ln|extremum|`` fitted against time): right only when one mode dominates ``x``; it
  finds the extrema of whatever the signal holds. Kept for single-mode signals and comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

STOPBAND_DB = 160.0       # default stop-band attenuation of the demodulation filter
MIN_STOPBAND_DB = 60.0    # the least attenuation used when the record is short
SNR = 100.0               # the fitted stretch keeps |z_f| above SNR times the floor
def _convolve(x, h, mode: str) -> np.ndarray:
    """Linear convolution of the record ``x`` (real or complex) with the taps ``h`` by numpy's FFT,
    ``mode`` "valid" or "same" as :func:`numpy.convolve` (numpy's FFT rather than scipy.signal's
    overlap-add: the same sums to round-off, without importing scipy.signal, 0.7 s of every
    ``dualspin simulate``)."""
    n = x.size + h.size - 1
    size = 1 << (n - 1).bit_length()
    full = np.fft.ifft(np.fft.fft(x, size) * np.fft.fft(h, size))[:n]
    if not np.iscomplexobj(x):
        full = full.real
    if mode == "valid":
        return full[h.size - 1:x.size]
    start = (h.size - 1) // 2
    return full[start:start + x.size]


NOISE = 1e-13             # default numerical noise floor, relative to the signal's peak
LIGHTLY_DAMPED = 0.3      # roots below this damping ratio are oscillations the filter must reject
TOL = 0.01                # log-amplitude / phase (rad) deviation that ends the fitted stretch


@dataclass(frozen=True)
class DecayFit:
    """A fitted mode: decay rate sigma (1/s, > 0 decays), tau = 1/sigma, frequency (rad/s).

    Attributes
    ----------
    rate, rate_sigma : float
        Decay rate sigma = -Re(s) (1/s) and its standard error; NaN when nothing could be fitted.
    frequency : float
        Fitted damped frequency (rad/s), from the data.
    n_extrema : int
        Number of extrema used (:func:`fit_decay`) or of independent samples (:func:`fit_mode`).
    t_start, t_end : float
        The stretch of the record the fit used (s).
    frequency_sigma : float
        Standard error of ``frequency`` (NaN for :func:`fit_decay`).
    expected_frequency : float
        The frequency the mode was looked for at (NaN for :func:`fit_decay`).
    amplitude : float
        The mode's amplitude at ``t_start`` (units of the signal).
    warning : str or None
        Why the fit is ill-conditioned or impossible; None when it is sound.
    method : str
        ``"demodulation"`` or ``"extrema"``.
    """

    rate: float
    rate_sigma: float
    frequency: float
    n_extrema: int
    t_start: float
    t_end: float
    frequency_sigma: float = math.nan
    expected_frequency: float = math.nan
    amplitude: float = math.nan
    warning: str | None = None
    method: str = "extrema"

    @property
    def ok(self) -> bool:
        """True when a decay rate was measured (possibly with a warning)."""
        return math.isfinite(self.rate) and math.isfinite(self.frequency)

    @property
    def tau(self) -> float:
        """1/sigma (s); inf for an undamped mode, negative when it grows."""
        return 1.0 / self.rate if self.rate != 0 else math.inf

    @property
    def tau_sigma(self) -> float:
        """Standard error of tau (s), propagated from that of the rate."""
        return self.rate_sigma / self.rate**2 if self.rate != 0 else math.inf

    @property
    def cycles(self) -> float:
        """Number of cycles of the mode in the fitted stretch."""
        return (self.t_end - self.t_start) * self.frequency / (2 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """zeta = sigma / sqrt(sigma^2 + omega_d^2)."""
        return self.rate / math.hypot(self.rate, self.frequency)

    @property
    def damping_ratio_sigma(self) -> float:
        """Standard error of zeta, propagated from those of sigma and omega_d."""
        s, w = self.rate, self.frequency
        d3 = (s * s + w * w) ** 1.5
        fs = 0.0 if not math.isfinite(self.frequency_sigma) else self.frequency_sigma
        return math.hypot(self.rate_sigma * w * w / d3, fs * s * w / d3)

    def to_dict(self) -> dict:
        """JSON-ready dictionary (SI); ``sigma`` is the damping ratio's standard error."""
        ok = self.ok
        g = (lambda x: x) if ok else (lambda x: None)   # noqa: E731
        return {"tau_s": g(self.tau), "tau_sigma_s": g(self.tau_sigma), "rate_per_s": g(self.rate),
                "rate_sigma_per_s": g(self.rate_sigma), "frequency_rad_s": g(self.frequency),
                "frequency_sigma_rad_s": g(self.frequency_sigma),
                "expected_frequency_rad_s": self.expected_frequency,
                "damping_ratio": g(self.damping_ratio), "damping_ratio_sigma": g(self.damping_ratio_sigma),
                "sigma": g(self.damping_ratio_sigma), "amplitude": g(self.amplitude),
                "cycles": g(self.cycles), "n_extrema": self.n_extrema, "t_start_s": self.t_start,
                "t_end_s": self.t_end, "method": self.method, "warning": self.warning}


def _failed(omega: float, t0: float, t1: float, why: str) -> DecayFit:
    return DecayFit(math.nan, math.nan, math.nan, 0, t0, t1, expected_frequency=omega, warning=why,
                    method="demodulation")


def lowpass_taps(cutoff: float, transition: float, dt: float, attenuation_db: float) -> np.ndarray:
    """Kaiser-windowed sinc low-pass, linear phase, unit DC gain.

    Parameters
    ----------
    cutoff : float
        -6 dB frequency (rad/s).
    transition : float
        Width of the transition band (rad/s), centred on ``cutoff``.
    dt : float
        Sample spacing (s).
    attenuation_db : float
        Stop-band attenuation (dB): the gain is below ``10**(-attenuation_db/20)`` beyond
        ``cutoff + transition/2`` (Kaiser's design formulas).

    Returns
    -------
    ndarray
        The odd number of taps.
    """
    a = attenuation_db
    beta = 0.1102 * (a - 8.7) if a > 50 else 0.5842 * (a - 21) ** 0.4 + 0.07886 * (a - 21)
    n = int(math.ceil((a - 7.95) / (2.285 * transition * dt))) + 1
    n += 1 - n % 2
    k = np.arange(n) - (n - 1) / 2
    h = np.sinc(cutoff * dt / math.pi * k) * np.kaiser(n, beta)
    return h / h.sum()


def _filter_length(attenuation_db: float, transition: float) -> float:
    """Duration (s) of the Kaiser low-pass of :func:`lowpass_taps`."""
    return (attenuation_db - 7.95) / (2.285 * transition)


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """[i0, i1) of the longest run of True in ``mask`` ((0, 0) if none)."""
    if not mask.any():
        return 0, 0
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    j = int(np.argmax(ends - starts))
    return int(starts[j]), int(ends[j])


def _line_fit(tau: np.ndarray, y: np.ndarray, w: np.ndarray, n_eff: float) -> tuple[float, float, float, float]:
    """Weighted least squares y = a + b tau: (a, b, standard error of b, weighted rms residual).

    ``w`` are relative weights (inverse variances up to a common factor, estimated from the
    residuals); the residual variance is scaled to ``n_eff`` independent samples.
    """
    w = w / np.mean(w)
    sw = np.sqrt(w)
    A = np.column_stack([np.ones_like(tau), tau])
    coef, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
    resid = y - A @ coef
    n = y.size
    s2 = float(w @ resid**2) / max(n - 2, 1) * n / max(n_eff - 2.0, 1.0)
    cov = s2 * np.linalg.inv((A * w[:, None]).T @ A)
    return float(coef[0]), float(coef[1]), math.sqrt(max(float(cov[1, 1]), 0.0)), \
        float(np.sqrt(np.mean(w * resid**2)))


def _consistent_stretch(tau: np.ndarray, amp: np.ndarray, lna: np.ndarray, ph: np.ndarray, tc: float,
                        tol: float) -> tuple[int, int]:
    """[j0, j1): the stretch over which log-amplitude and phase stay on straight lines.

    Starts from a seed at the large-amplitude end (4 correlation times ``tc`` or a tenth of the
    record) and grows it, at most doubling per step, up to the first sample whose log-amplitude
    or phase leaves the current (amplitude-weighted) fit's extrapolation by more than ``tol``, or
    by more than 5 standard deviations of the seed's own noise at that amplitude (additive noise
    ``e`` moves both by about ``e / |z|``): where an unmodelled component or the noise floor
    takes over.
    """
    n = tau.size
    seed = min(max(int(np.searchsorted(tau, tau[0] + 4 * tc)), n // 10, 8), n)
    forward = lna[:seed].mean() >= lna[n - seed:].mean()         # decaying: grow to the right
    j0, j1 = (0, seed) if forward else (n - seed, n)
    while True:
        w = amp[j0:j1] ** 2
        sw = np.sqrt(w / w.max())
        A = np.column_stack([np.ones(j1 - j0), tau[j0:j1] - tau[j0]])
        ca, *_ = np.linalg.lstsq(A * sw[:, None], lna[j0:j1] * sw, rcond=None)
        cp, *_ = np.linalg.lstsq(A * sw[:, None], ph[j0:j1] * sw, rcond=None)
        # absolute scatter of z_f about the fit so far
        r = np.hypot(lna[j0:j1] - A @ ca, ph[j0:j1] - A @ cp) * amp[j0:j1]
        noise_abs = float(np.sqrt(np.mean(r**2) / 2))
        if forward:
            if j1 == n:
                break
            k0, k1 = j1, min(n, j1 + (j1 - j0))
        else:
            if j0 == 0:
                break
            k0, k1 = max(0, j0 - (j1 - j0)), j0
        dt_ = tau[k0:k1] - tau[j0]
        lim = np.maximum(tol, 6.0 * noise_abs / amp[k0:k1])
        bad = (np.abs(lna[k0:k1] - ca[0] - ca[1] * dt_) > lim) | (np.abs(ph[k0:k1] - cp[0] - cp[1] * dt_) > lim)
        idx = np.nonzero(bad)[0]
        if forward:
            new = k0 + (int(idx[0]) if idx.size else k1 - k0)
            if new == j1:
                break
            j1 = new
        else:
            new = k0 + (int(idx[-1]) + 1 if idx.size else 0)
            if new == j0:
                break
            j0 = new
    return j0, j1


def _unique_upper(roots: np.ndarray) -> np.ndarray:
    """Roots with Im >= 0, near-duplicates (1e-6 relative) dropped."""
    out = []
    for r in roots[roots.imag >= 0]:
        if not any(abs(r - q) <= 1e-6 * max(abs(r), 1e-12) for q in out):
            out.append(complex(r))
    return np.array(out, complex)


def _basis(t: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Real columns e^{sigma t} cos(w t), e^{sigma t} sin(w t) per complex root (one column for a
    real root), each scaled to unit peak."""
    cols = []
    for r in roots:
        e = np.exp(np.clip(r.real * t, -700.0, 700.0))
        cols += [e * np.cos(r.imag * t), e * np.sin(r.imag * t)] if r.imag > 0 else [e]
    B = np.column_stack(cols) if cols else np.zeros((t.size, 0))
    peak = np.max(np.abs(B), axis=0) if B.size else np.zeros(0)
    return B / np.where(peak > 0, peak, 1.0)


def _joint(t: np.ndarray, x: np.ndarray, s0: complex, free: np.ndarray, fixed: np.ndarray,
           notes: list) -> DecayFit:
    """Least-squares fit of the raw signal by the model's damped exponentials (a record too short
    to filter): the mode ``s0`` and the components ``free`` next to it with free roots, every
    other root of the model (``fixed``) and an offset and drift with free amplitudes only.

    Separable least squares: the amplitudes are solved linearly for each trial of the free roots
    (variable projection); the covariance of the free roots is that of the reduced problem.
    """
    from scipy.optimize import least_squares

    tau = t - t[0]
    scale = float(np.max(np.abs(x))) or 1.0
    y = x / scale
    nuis = np.column_stack([np.ones_like(tau), tau / max(tau[-1], 1e-300)])
    Bf = np.column_stack([_basis(tau, fixed), nuis]) if fixed.size else nuis
    roots0 = np.concatenate([[s0], free])
    K = roots0.size

    def resid(th):
        r = th[:K] + 1j * th[K:]
        B = np.column_stack([_basis(tau, r), Bf])
        c, *_ = np.linalg.lstsq(B, y, rcond=1e-13)
        return y - B @ c

    th0 = np.concatenate([roots0.real, roots0.imag])
    sol = least_squares(resid, th0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=400 * (K + 1))
    th, r, J = sol.x, sol.fun, sol.jac
    n = t.size
    s2 = float(r @ r) / max(n - 2 * K - Bf.shape[1] - 2 * K, 1)
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
        rate_sig, w_sig = math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(cov[K, K], 0.0))
    except np.linalg.LinAlgError:
        rate_sig = w_sig = math.inf
    roots = th[:K] + 1j * th[K:]
    B = np.column_stack([_basis(tau, roots), Bf])
    c, *_ = np.linalg.lstsq(B, y, rcond=1e-13)
    amp0 = float(np.hypot(c[0], c[1]) * scale)
    fit = DecayFit(float(-roots[0].real), rate_sig, float(roots[0].imag), n, float(t[0]), float(t[-1]), w_sig,
                   float(s0.imag), amp0, None, "least squares on the model's roots")
    rel = float(np.sqrt(np.mean(r**2)) / np.sqrt(np.mean(y**2)))
    if not sol.success or rel > 1e-3:
        notes.append(f"the model's damped exponentials do not fit the record (relative rms residual {rel:.2g})")
    if K > 1 and np.argmin(np.abs(roots - s0)) != 0:
        notes.append("the mode's fitted root moved next to another component's: they may have been confused")
    if fit.cycles < 3.0:
        notes.append(f"only {fit.cycles:.1f} cycles fitted")
    zs, zeta = fit.damping_ratio_sigma, fit.damping_ratio
    if zs > 0.1 * abs(zeta) and zs > 1e-6:
        notes.append(f"the decay is not resolved: damping ratio {zeta:.3g} +- {zs:.2g}")
    return replace(fit, warning="; ".join(notes))


def fit_mode(t, x, omega: float, others=(), t_start: float = 0.0, *, snr: float = SNR,
             noise: float = NOISE, attenuation_db: float = STOPBAND_DB, min_cycles: float = 3.0,
             tol: float = TOL, expected_rate: float | None = None) -> DecayFit:
    """Decay rate, frequency and damping ratio of the one mode of ``x`` expected near ``omega``.

    Complex demodulation at ``omega``, a low-pass that rejects the other components, and a
    least-squares fit of the log-amplitude and phase of the result (module docstring).

    Parameters
    ----------
    t : array_like (N,)
        Uniformly spaced sample times (s).
    x : array_like (N,)
        The signal: the mode's own coordinate (omega_x for nutation, q_i for flexible mode i).
    omega : float
        Expected damped frequency of the mode (rad/s): Im of its exact closed-loop root.
    others : sequence of complex or float
        The other components the signal may hold: the model's other roots (complex, rad/s, any
        damping; the filter rejects the lightly damped ones, damping ratio < 0.3), or just
        damped frequencies (real, rad/s); a non-oscillatory part is always rejected. When the
        record is too short for a filter that separates them, the raw record is fitted by least
        squares with these roots (those next to the mode free, the rest fixed), with a warning.
    t_start : float
        Ignore the record before this time (s), e.g. the loop's own start-up transient.
    snr : float
        The fitted stretch keeps the demodulated amplitude above ``snr`` times the floor.
    noise : float
        Numerical noise floor of the signal relative to its peak (the integrator's accuracy).
    attenuation_db : float
        Stop-band attenuation of the low-pass (dB); lowered (down to 60 dB) when the record is
        too short for the filter, with a warning when even that does not separate the modes.
    min_cycles : float
        Fewer cycles than this in the fitted stretch give a warning.
    tol : float
        The fitted stretch ends where the log-amplitude or the phase (rad) leaves its straight
        line by more than this (or 6 standard deviations of its own noise): an unmodelled
        component (a nonlinear harmonic, say) or the noise floor taking over.
    expected_rate : float, optional
        The mode's expected decay rate -Re(root) (1/s): where the short-record fit starts it.

    Returns
    -------
    DecayFit
        ``method = "demodulation"``; ``rate`` NaN (and ``ok`` False) when nothing could be
        fitted, with the reason in ``warning``; otherwise ``warning`` None or a caution.

    Raises
    ------
    ValueError
        If ``t`` is not uniformly spaced, or ``omega`` is not positive.
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    if not (omega > 0 and math.isfinite(omega)):
        raise ValueError(f"expected frequency must be positive, got {omega!r} rad/s")
    sel = t >= t_start
    t, x = t[sel], x[sel]
    if t.size < 8:
        return _failed(omega, float(t[0]) if t.size else t_start, float(t[-1]) if t.size else t_start,
                       f"only {t.size} samples after t = {t_start:.4g} s: too short to fit")
    dt = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs(np.diff(t) - dt)) > 1e-6 * dt:
        raise ValueError("fit_mode needs uniformly spaced samples")
    t0, span = float(t[0]), float(t[-1] - t[0])
    if omega >= math.pi / dt:
        return _failed(omega, t0, float(t[-1]), f"the expected frequency {omega:.4g} rad/s is above the "
                       f"Nyquist frequency {math.pi / dt:.4g} rad/s of the record")
    notes = []
    oth = np.asarray(others).reshape(-1)
    roots = _unique_upper(oth.astype(complex) if np.iscomplexobj(oth) else 1j * np.abs(oth.astype(float)))
    light = roots[(roots.imag > 0) & (-roots.real < LIGHTLY_DAMPED * np.abs(roots))]
    o_w = light.imag
    # offsets of everything to reject, after demodulation at omega
    offsets = [omega, 2 * omega]
    nearest, nearest_w = omega, 0.0
    for w in o_w:
        for off in (abs(w - omega), w + omega):
            offsets.append(off)
            if off < nearest:
                nearest, nearest_w = off, float(w)
    delta = min(offsets)
    # filter: transition Delta/2 centred on Delta/2; shorten (less attenuation, then a wider
    # transition) when the record is short
    a_db, trans = attenuation_db, delta / 2
    short = False
    if _filter_length(a_db, trans) > span / 3:
        a_db = max(MIN_STOPBAND_DB, 7.95 + 2.285 * trans * span / 3)
        if _filter_length(a_db, trans) > span / 3:
            trans = (a_db - 7.95) / (2.285 * span / 3)
            short = True
            need = 3 * _filter_length(a_db, delta / 2)
            what = (f"a component at {nearest_w:.4g} rad/s" if nearest_w
                    else "the non-oscillatory part (offsets, slow real roots)")
            notes.append(f"{what} is within the filter band: {delta:.3g} rad/s from the mode, which a "
                         f"{span:.4g} s record does not separate by filtering (it needs about {need:.3g} s)")
    cutoff = max(delta / 2, trans / 2 + delta / 4)     # pass-band edge stays at Delta/4
    if short:
        # too short to filter: least squares on the raw record with the model's roots
        if span * omega / (2 * math.pi) < 1.0:
            return _failed(omega, t0, float(t[-1]), f"the record after t = {t0:.4g} s is too short "
                           f"({span:.3g} s, less than one cycle); nothing fitted")
        s0 = complex(-expected_rate if expected_rate is not None else 0.0, omega)
        inband = (np.abs(roots.imag - omega) < cutoff + trans / 2) & (roots.imag > 0) & \
            (-roots.real < LIGHTLY_DAMPED * np.abs(roots))
        notes.append("fitted by least squares on the raw record with "
                     + (f"the {int(inband.sum())} component(s) next to it free and " if inband.any() else "")
                     + "the model's other roots fixed")
        return _joint(t, x, s0, roots[inband], roots[~inband], notes)
    h = lowpass_taps(cutoff, trans, dt, a_db)
    if h.size >= t.size:
        return _failed(omega, t0, float(t[-1]), f"the record ({span:.4g} s) is shorter than the "
                       f"{h.size * dt:.3g} s filter that separates the mode from components {delta:.3g} rad/s away")
    half = (h.size - 1) // 2
    z = x * np.exp(-1j * omega * (t - t0))
    zf = _convolve(z, h, "valid")
    tf = t[half:t.size - half]
    amp = np.abs(zf)
    # floor: stop-band leakage of what the filter removed (its local rms) plus numerical noise
    removed = np.abs(z[half:t.size - half] - zf) ** 2
    box = np.ones(h.size) / h.size
    local = np.sqrt(np.maximum(_convolve(removed, box, "same"), 0.0))
    floor = 3.0 * 10 ** (-a_db / 20) * local + noise * float(np.max(np.abs(x)))
    i0, i1 = _longest_run(amp > snr * floor)
    tc = math.pi / cutoff                      # correlation time of the filtered signal
    if i1 - i0 < 8 or tf[i1 - 1] - tf[i0] < 2 * tc:
        peak = float(np.max(amp)) if amp.size else 0.0
        return _failed(omega, t0, float(t[-1]),
                       f"not excited: the component at {omega:.4g} rad/s (peak {peak:.3g}) never stands "
                       f"{snr:g} times above the floor of the other components' leakage and numerical "
                       f"noise ({float(np.min(floor)):.3g}); nothing fitted")
    lna, ph = np.log(amp[i0:i1]), np.unwrap(np.angle(zf[i0:i1]))
    j0, j1 = _consistent_stretch(tf[i0:i1], amp[i0:i1], lna, ph, tc, tol)
    tt, aa, lna, ph = tf[i0 + j0:i0 + j1], amp[i0 + j0:i0 + j1], lna[j0:j1], ph[j0:j1]
    tm = 0.5 * (tt[0] + tt[-1])
    n_eff = max((tt[-1] - tt[0]) / tc, 3.0)
    wt = (aa / aa.max()) ** 2                  # additive noise: var(ln|z|) = var(arg z) ~ 1/|z|^2
    _, g, g_sig, rms_ln = _line_fit(tt - tm, lna, wt, n_eff)
    _, dw, dw_sig, _ = _line_fit(tt - tm, ph, wt, n_eff)
    fit = DecayFit(-g, g_sig, omega + dw, int(round(n_eff)), float(tt[0]), float(tt[-1]), dw_sig, omega,
                   float(2.0 * aa[0]), None, "demodulation")    # A cos(w t) demodulates to magnitude A/2
    # cautions
    ratio = float(aa[0] / max(local[i0 + j0], 1e-300))
    if ratio < 1e-3:
        notes.append(f"weakly excited: the mode is {ratio:.1e} of the rest of the signal at t = {tt[0]:.4g} s")
    if tt[-1] - tt[0] < 0.5 * (tf[-1] - tf[0]) and abs(g) * (tt[-1] - tt[0]) < 1.0:
        notes.append(f"the mode is a clean damped oscillation over {tt[0]:.4g}-{tt[-1]:.4g} s only, of "
                     f"{tf[0]:.4g}-{tf[-1]:.4g} s (elsewhere it is at the noise floor or mixed with another "
                     "component)")
    if fit.cycles < min_cycles:
        notes.append(f"only {fit.cycles:.1f} cycles fitted")
    if abs(dw) > min(0.05 * omega, delta / 4):
        notes.append(f"fitted frequency {omega + dw:.4g} rad/s is far from the expected {omega:.4g} rad/s: "
                     "another component may have been fitted")
    if rms_ln > 0.05:
        notes.append(f"the envelope is not exponential (rms log-amplitude residual {rms_ln:.2g}): beating "
                     "with an unresolved component, or a nonlinear decay")
    zs, zeta = fit.damping_ratio_sigma, fit.damping_ratio
    if zs > 0.1 * abs(zeta) and zs > 1e-6:
        notes.append(f"the decay is not resolved: damping ratio {zeta:.3g} +- {zs:.2g}")
    if notes:
        fit = replace(fit, warning="; ".join(notes))
    return fit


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
    """Fit the exponential envelope of the oscillation x(t) for t >= t_start (extrema method).

    Right only when one mode dominates ``x``: the extrema are those of whatever the signal
    holds (use :func:`fit_mode` for a signal with several modes).

    Parameters
    ----------
    t, x : array_like
        Sample times (s) and signal.
    t_start : float
        Ignore extrema before this time (s).
    floor : float
        Extrema below ``floor`` times the largest one are ignored (round-off).

    Returns
    -------
    DecayFit or None
        None with fewer than four usable extrema.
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
