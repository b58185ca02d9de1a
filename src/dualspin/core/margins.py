"""Loop margins of the rigid-body despin loop H(s) = G(s) exp(-s T) / (Izz^P s^2), from coefficient arrays.

These are the margins an attitude-control engineer quotes for the despin loop
(the paper's H(s), "excluding nutation dipole and elastic modes"), for one loop
(:func:`loop_margins`, used by ``analyze``) or for N loops at once
(:func:`batch_margins`, used by ``tune`` and ``notch``). Both paths sample the
same Nyquist contour, refine every crossing on the exact response by the same
regula falsi and classify them with the same code; they differ only in the
density of the grid that brackets the crossings (the batch's is coarser, so two
crossings closer than its step, a very lightly damped resonance grazing 0 dB,
can escape it).

Conventions (the one place they are written)
--------------------------------------------
Loop and gain factor
    Negative feedback, ``T_z = -G(s) theta_z``. The loop scaled by a real gain
    factor K > 0 (nominal K = 1) has the closed-loop characteristic equation
    ``1 + K H(s) = 0``, i.e. ``Izz^P s^2 D_G(s) + K N_G(s) exp(-s T) = 0``
    (G = N_G / D_G). All frequency responses are exact: a transport delay is
    ``exp(-j w T)``, never a Pade approximant.
Gain crossovers (``crossovers_rad_s``, ``phase_margins_deg``)
    Every w > 0 with |H(j w)| = 1, in increasing order, and at each the phase
    margin ``PM = (arg H(j w) mod 360 deg) - 180 deg``, in [-180, 180): the
    extra phase lag at that frequency that puts the locus on -1 (a negative PM
    means a phase *lead* of |PM| does). This is python-control's
    ``stability_margins`` convention. For a stable loop |PM| is the smallest
    phase change of either sign at that crossover that destabilises (the locus
    then passes through -1, which changes the encirclement count by 2). A
    stable loop with several crossovers (a resonance rising above 0 dB) can
    have negative PMs there: -150 deg means 150 deg of lead, or 210 deg of lag.
Phase crossovers (``phase_crossovers_rad_s``, ``phase_crossover_gains_db``)
    Every w > 0 at which H(j w) is real and negative (phase -180 deg mod 360),
    with the loop gain ``20 log10 |H(j w)|`` there. Each is a *candidate*
    stability boundary at the gain factor ``K = 1/|H(j w)|``; whether it is one
    is decided by the number of encirclements, not by the sign of the gain.
Stability (``rigid_loop_stable``)
    Nyquist: the closed loop of K H has ``Z(K) = P + N(K)`` right-half-plane
    roots, P the open-loop poles with Re > 0 and N(K) the clockwise
    encirclements of -1/K by H along the contour up the imaginary axis with
    the origin's 2 + k poles (the plant's 1/s^2 and any integral stages)
    passed on a small semicircle s = w_lo exp(j theta), theta from -90 to
    +90 deg, to the right. N(K) is counted on the ray from -1/K to -infinity:
    each crossing of the negative real axis at x < -1/K adds +1 if the locus
    crosses it upwards (Im from - to +) and -1 if downwards; a crossing on the
    positive-frequency half (imaginary axis or semicircle) is counted twice,
    for its mirror image, and the semicircle's midpoint (s = w_lo, H real)
    once. Z(K) is constant between candidate gains, so the whole gain axis is
    classified at once. The nominal rigid-body loop is stable iff Z(1) = 0.
Gain margins (``gain_margin_up_db``, ``gain_margin_down_db``)
    For a stable nominal loop, the closed loop stays stable on the gain
    interval K_down < K < K_up that contains K = 1.
    ``gain_margin_up_db = 20 log10 K_up`` > 0: the smallest gain *increase*
    that destabilises (inf if none does).
    ``gain_margin_down_db = -20 log10 K_down`` > 0: the smallest gain
    *decrease* that destabilises, as a **positive** number of dB (inf if the
    loop stays stable down to K -> 0+, as a double integrator with lead does;
    finite for a conditionally stable loop with three or more integrators).
    A gain margin of X dB therefore means stability for every gain change
    within +-X dB: ``min(up, down)``, :attr:`Margins.two_sided_gain_margin_db`.
The python-control headline values (kept, same meanings)
    ``gain_margin_db``: ``-20 log10 |H|`` at the phase crossover where this is
    closest to 0 dB (``phase_crossover_rad_s``), whatever its direction;
    ``phase_margin_deg``: the PM smallest in magnitude (``crossover_rad_s``).
    For a conditionally stable loop ``gain_margin_db`` may be the *lower*
    margin as a negative number; it is a property of the response, not "the"
    margin. ``upper_gain_margin_db`` is ``gain_margin_up_db`` and
    ``lower_gain_margin_db`` is ``-gain_margin_down_db`` (the older spelling
    with the decrease as negative dB, -inf if none).
Unstable nominal loop
    If Z(1) > 0 there is no margin to quote: ``rigid_loop_stable`` is False
    and every margin value (up, down, ``gain_margin_db``, upper, lower,
    ``phase_margin_deg`` and each entry of ``phase_margins_deg``) is NaN
    (``null`` in JSON). The frequencies and the gains at the phase crossovers
    are still reported: they are facts of the response, not margins.
    ``rhp_roots`` gives Z(1).
Constraints (``tune``, ``notch``)
    ``gain_margin>=X`` means ``two_sided_gain_margin_db >= X``;
    ``phase_margin>=X`` means |PM| >= X at every crossover
    (:attr:`Margins.min_phase_margin_deg`, which equals ``|phase_margin_deg|``);
    both fail for an unstable loop.
Discrete loop (``sampled.loop``, :func:`discrete_loop_margins`)
    The same keys for L(z) on the unit circle z = exp(j w T), 0 < w <= pi/T;
    z = -1 is a phase crossover wherever L(-1) < 0. Closed-loop roots can cross
    |z| = 1 only at the gains of the phase crossovers; between them the
    unstable roots (|z| >= 1) are counted on the closed-loop matrix, and the
    gain axis is classified by the same :func:`gain_intervals`.

Limits of the method: open-loop poles on the imaginary axis other than the
origin are not indented; closed-loop roots smaller than ``w_lo`` (1e-4 of the
smallest corner frequency) and phase crossovers above the grid's upper end
(1e4 times the largest corner; with a delay T, 1000 periods 2 pi/T, where
|H| = |G|/(Izz^P w^2) is negligible) are not seen. The lists report phase
crossovers with a loop gain within +-120 dB (a delay adds one every pi/T);
the classification uses all of them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .controller import horner

__all__ = ["Margins", "BatchMargins", "loop_margins", "batch_margins", "discrete_loop_margins",
           "margins_from_crossings", "frequency_grid", "rhp_pole_count", "gain_intervals", "bracketed_roots"]

N_GRID = 40000           # logarithmic grid points of the exact path
N_GRID_DISCRETE = 10000  # ... of a discrete loop (evaluated by a linear solve per point)
N_ARC = 361              # points on the quarter of the small semicircle around the origin
DELAY_PERIODS = 1000     # with a delay T the grid stops after this many periods 2 pi / T ...
DELAY_STEPS = 16         # ... and is at least this many points per half period pi / T
LIGHT_DAMPING = 0.02     # poles and zeros less damped than this get a local grid (exact path)
REPORT_DB = 120.0        # phase crossovers listed: loop gain within +-120 dB (a delay adds one every pi/T)


@dataclass(frozen=True)
class Margins:
    """Margins of one rigid-body loop; conventions in the :mod:`dualspin.core.margins` docstring.

    Attributes
    ----------
    gain_margin_db : float
        python-control's gain margin: ``-20 log10 |H|`` at the phase crossover closest to 0 dB
        (NaN if the nominal loop is unstable, inf if there is no phase crossover).
    phase_margin_deg : float
        python-control's phase margin: the PM smallest in magnitude (NaN if unstable).
    crossover_rad_s : float
        The gain crossover of ``phase_margin_deg`` (NaN if none).
    phase_crossover_rad_s : float
        The phase crossover of ``gain_margin_db`` (NaN if none).
    upper_gain_margin_db : float
        Same as ``gain_margin_up_db``.
    lower_gain_margin_db : float
        ``-gain_margin_down_db`` (a decrease as negative dB; -inf if no decrease destabilises).
    rigid_loop_stable : bool
        The closed loop of H alone (delay included) has no root with Re >= 0 (Nyquist count).
    gain_margin_up_db : float
        Smallest gain increase (dB, > 0) that destabilises; inf if none; NaN if unstable.
    gain_margin_down_db : float
        Smallest gain decrease that destabilises, as positive dB; inf if none; NaN if unstable.
    crossovers_rad_s : tuple of float
        Every gain crossover |H(j w)| = 1, increasing.
    phase_margins_deg : tuple of float
        The PM at each gain crossover (NaN entries if unstable).
    phase_crossovers_rad_s : tuple of float
        Every phase crossover (H(j w) real and negative) with a loop gain within +-``REPORT_DB``
        (120 dB), increasing; the classification uses all of them (a delay adds one every pi/T).
    phase_crossover_gains_db : tuple of float
        ``20 log10 |H(j w)|`` at each listed phase crossover.
    rhp_roots : int
        Z(1): the number of closed-loop roots of the rigid loop with Re > 0 (|z| >= 1 for a discrete loop).
    open_loop_rhp_poles : int
        P: open-loop poles of G with Re > 0 (|z| > 1 for a discrete loop).
    """

    gain_margin_db: float
    phase_margin_deg: float
    crossover_rad_s: float
    phase_crossover_rad_s: float
    upper_gain_margin_db: float
    lower_gain_margin_db: float
    rigid_loop_stable: bool = True
    gain_margin_up_db: float = math.inf
    gain_margin_down_db: float = math.inf
    crossovers_rad_s: tuple = ()
    phase_margins_deg: tuple = ()
    phase_crossovers_rad_s: tuple = ()
    phase_crossover_gains_db: tuple = ()
    rhp_roots: int = 0
    open_loop_rhp_poles: int = 0

    @property
    def two_sided_gain_margin_db(self) -> float:
        """``min(gain_margin_up_db, gain_margin_down_db)``: stable for every gain change within +- this."""
        return min(self.gain_margin_up_db, self.gain_margin_down_db) if self.rigid_loop_stable else math.nan

    @property
    def min_phase_margin_deg(self) -> float:
        """The smallest |PM| over every gain crossover (inf if there is none, NaN if unstable)."""
        if not self.rigid_loop_stable:
            return math.nan
        return min(abs(p) for p in self.phase_margins_deg) if self.phase_margins_deg else math.inf


@dataclass(frozen=True)
class BatchMargins:
    """The margins of N loops (each attribute an (N,) array); the fields of :class:`Margins`.

    Attributes
    ----------
    rigid_loop_stable : ndarray of bool
    gain_margin_up_db, gain_margin_down_db : ndarray
        As in :class:`Margins` (NaN where unstable).
    min_phase_margin_deg : ndarray
        Smallest |PM| over every gain crossover (inf if none, NaN where unstable).
    gain_margin_db, phase_margin_deg, crossover_rad_s, phase_crossover_rad_s : ndarray
        The python-control headline values.
    n_crossovers : ndarray of int
        Number of gain crossovers.
    rhp_roots : ndarray of int
        Z(1) of each loop.
    """

    rigid_loop_stable: np.ndarray
    gain_margin_up_db: np.ndarray
    gain_margin_down_db: np.ndarray
    min_phase_margin_deg: np.ndarray
    gain_margin_db: np.ndarray
    phase_margin_deg: np.ndarray
    crossover_rad_s: np.ndarray
    phase_crossover_rad_s: np.ndarray
    n_crossovers: np.ndarray
    rhp_roots: np.ndarray

    @property
    def two_sided_gain_margin_db(self) -> np.ndarray:
        """``min(up, down)`` per loop (NaN where unstable)."""
        return np.minimum(self.gain_margin_up_db, self.gain_margin_down_db)


# --- shared pieces: grid, response, open-loop poles -----------------------------------------------

def frequency_grid(w_lo: float, w_hi: float, n: int, delay: float = 0.0, extra=()) -> np.ndarray:
    """The positive-frequency samples of the Nyquist contour (rad/s), increasing.

    Parameters
    ----------
    w_lo, w_hi : float
        Range; ``w_lo`` is also the radius of the semicircle around the origin.
    n : int
        Logarithmically spaced points over the range.
    delay : float
        Largest transport delay T (s): the grid stops after ``DELAY_PERIODS`` periods 2 pi/T and has at
        least ``DELAY_STEPS`` points per half period pi/T, so the phase -w T is resolved.
    extra : array_like
        Additional frequencies (local refinement), clipped to the range.

    Returns
    -------
    ndarray
        Sorted unique frequencies starting at ``w_lo``.
    """
    if delay > 0:
        w_hi = min(w_hi, DELAY_PERIODS * 2 * math.pi / delay)
    parts = [np.geomspace(w_lo, w_hi, n), np.asarray(extra, float).ravel()]
    if delay > 0:
        parts.append(np.arange(1, int(w_hi * delay * DELAY_STEPS / math.pi) + 1) * (math.pi / (DELAY_STEPS * delay)))
    w = np.unique(np.concatenate(parts))
    return w[(w >= w_lo) & (w <= w_hi)]


def _response(num: list, den: list, delay, Izz, s, delayed=None):
    """H(s) = num(s)/den(s) exp(-s delay)/(Izz s^2); coefficients scalars or (N, 1) columns.
    ``delayed``: whether the delay factor is applied (default: where any ``delay`` is nonzero)."""
    G = horner(num, s) / horner(den, s)
    if np.any(delay) if delayed is None else delayed:
        G = G * np.exp(-s * delay)
    return G / (Izz * s * s)


BLOCK_SAMPLES = 1 << 15  # H of a batch on its grid: this many samples at a time (its temporaries stay in cache)


def row_blocks(rows: int, columns: int):
    """Slices of ``rows`` rows of ``columns`` samples each, :data:`BLOCK_SAMPLES` samples (or one row)
    at a time: an elementwise evaluation in these blocks gives the values of the whole at once."""
    step = max(1, BLOCK_SAMPLES // max(columns, 1))
    return [slice(r, r + step) for r in range(0, rows, step)]


def _batch_response(num: list, den: list, delay, Izz, s) -> np.ndarray:
    """H(s) (N, M) of N loops (coefficients, ``delay`` and ``Izz`` (N,) arrays) at the points ``s``
    (M,), as ``_response`` of the whole batch at once (every operation elementwise, the delay
    factor applied to all rows if any row has one: the same values), in :func:`row_blocks`."""
    N, M = Izz.shape[0], s.size
    out = np.empty((N, M), complex)
    delayed = bool(np.any(delay))
    for q in row_blocks(N, M):
        out[q] = _response([c[q, None] for c in num], [c[q, None] for c in den], delay[q, None], Izz[q, None],
                           s[None, :], delayed)
    return out


def rhp_pole_count(den: np.ndarray, w_lo: float) -> np.ndarray:
    """Open-loop poles of G with Re > 0 outside the semicircle |s| < ``w_lo``, for each row of ``den``.

    Parameters
    ----------
    den : ndarray (N, m + 1)
        Denominator coefficients of G, highest power first (a zero leading coefficient lowers the degree).
    w_lo : float
        Radius of the contour's semicircle around the origin.

    Returns
    -------
    ndarray of int (N,)
        0 for a row with non-finite coefficients.
    """
    den = np.atleast_2d(np.asarray(den, float))
    N, m = den.shape[0], den.shape[1] - 1
    out = np.zeros(N, int)
    if m == 0:
        return out
    lead = den[:, 0]
    fin = np.all(np.isfinite(den), axis=1)
    ok = (lead != 0) & fin
    if np.any(ok):
        C = np.zeros((int(ok.sum()), m, m))
        C[:, 0, :] = -den[ok, 1:] / lead[ok, None]
        C[:, 1:, :-1] = np.eye(m - 1)
        r = np.linalg.eigvals(C)
        out[ok] = np.sum((r.real > 0) & (np.abs(r) > w_lo), axis=1)
    for i in np.nonzero(~ok & fin)[0]:    # a degree lower for this design
        r = np.roots(np.trim_zeros(den[i], "f"))
        out[i] = int(np.sum((r.real > 0) & (np.abs(r) > w_lo)))
    return out


# --- shared pieces: crossings and their classification ------------------------------------------

def _sign_changes(y: np.ndarray):
    """(row, column) of every strict sign change between columns j and j + 1 of ``y`` (N, M)."""
    sg = np.sign(y)
    return np.nonzero(sg[:, :-1] * sg[:, 1:] < 0)


@dataclass
class _Crossings:
    """Flat arrays over every crossing of every loop of a batch of ``n``."""

    n: int
    P: np.ndarray                 # (n,) open-loop RHP poles
    gc_idx: np.ndarray            # gain crossovers: loop, frequency, H there
    gc_w: np.ndarray
    gc_H: np.ndarray
    pc_idx: np.ndarray            # phase crossovers on the imaginary axis (H < 0): loop, frequency, H
    pc_w: np.ndarray
    pc_x: np.ndarray
    cand_idx: np.ndarray          # every negative-real-axis crossing of the contour: loop, gain K = -1/x,
    cand_K: np.ndarray            # and its signed weight in the clockwise encirclement count
    cand_step: np.ndarray


def _crossings(w: np.ndarray, Hw: np.ndarray, Harc, P: np.ndarray, H_at) -> _Crossings:
    """Every crossing of the sampled positive-frequency half of the Nyquist contour.

    Parameters
    ----------
    w : ndarray (M,)
        Imaginary-axis frequencies, increasing, ``w[0]`` = the semicircle's radius.
    Hw : ndarray (N, M)
        H(j w).
    Harc : ndarray (N, A) or None
        H on the quarter semicircle s = w[0] exp(j theta), theta from 0 to 90 deg (its last point is
        j w[0]); None: no semicircle (the candidates are then the imaginary-axis crossings only).
    P : ndarray (N,)
        Open-loop RHP poles.
    H_at : callable
        ``H_at(i, w)``: the exact response of loops ``i`` at frequencies ``w`` (arrays of one shape).
        Every sign change of log|H| (gain crossover) and of Im H (phase crossover) between two samples
        is refined on it by :func:`bracketed_roots`; the semicircle's crossings need only their
        direction and gain factor, which do not need refining.
    """
    N = Hw.shape[0]

    def refine(f, ii, jj):
        x = bracketed_roots(lambda v: f(H_at(ii, v)), w[jj], w[jj + 1])
        return x, H_at(ii, x) if x.size else np.array([], complex)

    # gain crossovers
    ii, jj = _sign_changes(np.log(np.abs(Hw)))
    gw, gH = refine(lambda h: np.log(np.abs(h)), ii, jj)
    gc = (ii, gw, gH)
    # phase crossovers on the imaginary axis
    im = Hw.imag
    ii, jj = _sign_changes(im)
    left = np.minimum(Hw.real[ii, jj], Hw.real[ii, jj + 1]) < 0     # can be on the negative real axis
    ii, jj = ii[left], jj[left]
    up = im[ii, jj + 1] > 0                            # Im from - to +: counts +1 clockwise
    pw, pH = refine(lambda h: h.imag, ii, jj)
    px = pH.real
    neg = px < 0
    pc_idx, pc_w, pc_x, pc_up = ii[neg], pw[neg], px[neg], up[neg]
    cand_idx, cand_K, cand_step = [pc_idx], [-1.0 / pc_x], [np.where(pc_up, 2, -2)]
    if Harc is not None:
        # crossings on the semicircle (interpolated: only their direction matters, their gain factors
        # ~ 1/|H(w_lo)| are far below any gain of interest)
        aim = Harc.imag
        ai, aj = _sign_changes(aim[:, 1:])
        aj = aj + 1
        fa = aim[ai, aj] / (aim[ai, aj] - aim[ai, aj + 1])
        ax = Harc.real[ai, aj] + fa * (Harc.real[ai, aj + 1] - Harc.real[ai, aj])
        aneg = ax < 0
        ai, ax, aup = ai[aneg], ax[aneg], (aim[ai, aj + 1] > 0)[aneg]
        # the semicircle's midpoint s = w_lo (H real): counted once, direction from the next sample
        mi = np.nonzero((Harc[:, 0].real < 0) & (aim[:, 1] != 0))[0]
        cand_idx += [ai, mi]
        cand_K += [-1.0 / ax, -1.0 / Harc[mi, 0].real]
        cand_step += [np.where(aup, 2, -2), np.where(aim[mi, 1] > 0, 1, -1)]
    return _Crossings(N, np.asarray(P, int), gc[0], gc[1], gc[2], pc_idx, pc_w, pc_x,
                      np.concatenate(cand_idx), np.concatenate(cand_K), np.concatenate(cand_step))


def gain_intervals(n: int, P, idx, K, step):
    """Classify the gain axis of N loops from their negative-real-axis crossings (Nyquist count).

    Parameters
    ----------
    n : int
        Number of loops.
    P : array_like (n,)
        Unstable closed-loop roots of each loop as K -> 0+, below every candidate gain (in the
        Nyquist count the open-loop RHP poles P).
    idx, K, step : ndarray
        For every crossing of every loop: the loop's index, the gain factor K = -1/x at which -1/K
        reaches the crossing point x < 0, and the change of the unstable-root count as K passes it
        upwards (its signed weight in the clockwise encirclement count).

    Returns
    -------
    Z : ndarray of int (n,)
        Closed-loop RHP roots at the nominal gain K = 1.
    K_up : ndarray (n,)
        Upper end of the stable gain interval containing K = 1 (inf if none; meaningful where Z = 0).
    K_down : ndarray (n,)
        Lower end (0 if the loop stays stable down to K -> 0+).
    """
    P = np.broadcast_to(np.asarray(P, int), (n,))
    order = np.lexsort((K, idx))
    idx, K, step = idx[order], K[order], step[order]
    cs = np.cumsum(step)
    start = np.searchsorted(idx, idx, side="left")                   # first crossing of each loop
    z_after = P[idx] + cs - np.where(start > 0, cs[start - 1], 0)    # Z just above each candidate gain
    z_before = z_after - step
    Z = P.copy()
    below = K < 1.0
    np.add.at(Z, idx[below], step[below])
    K_up = np.full(n, np.inf)
    m = (K >= 1.0) & (z_after != 0)
    np.minimum.at(K_up, idx[m], K[m])
    K_down = np.zeros(n)
    m = below & (K > 0) & (z_before != 0)
    np.maximum.at(K_down, idx[m], K[m])
    return Z, K_up, K_down


def _phase_margin(H) -> np.ndarray:
    """PM = (arg H mod 360) - 180 deg (python-control)."""
    return np.remainder(np.angle(H, deg=True), 360.0) - 180.0


def _first_by(idx, key, n, *values):
    """For each loop, the entries of ``values`` at its smallest ``key`` (NaN where it has none)."""
    out = [np.full(n, np.nan) for _ in values]
    if idx.size:
        order = np.lexsort((key, idx))
        first = order[np.unique(idx[order], return_index=True)[1]]
        for o, v in zip(out, values):
            o[idx[first]] = v[first]
    return out


def _summary(cr: _Crossings, valid=True) -> dict:
    """Every margin of every loop from its crossings (the one definition of both paths); a loop that
    is not ``valid`` (non-finite coefficients) is reported unstable."""
    n = cr.n
    Z, K_up, K_down = gain_intervals(n, cr.P, cr.cand_idx, cr.cand_K, cr.cand_step)
    stable = (Z == 0) & valid
    nan = np.full(n, np.nan)
    with np.errstate(divide="ignore"):
        up = np.where(stable, 20 * np.log10(K_up), nan)
        down = np.where(stable, -20 * np.log10(K_down), nan)
        gm_k = -20 * np.log10(np.abs(cr.pc_x))
    pm_k = _phase_margin(cr.gc_H)
    pm_min = np.full(n, np.inf)
    np.minimum.at(pm_min, cr.gc_idx, np.abs(pm_k))
    pm, wc = _first_by(cr.gc_idx, np.abs(pm_k), n, pm_k, cr.gc_w)
    gm, wpc = _first_by(cr.pc_idx, np.abs(gm_k), n, gm_k, cr.pc_w)
    gm = np.where(np.isnan(wpc), np.inf, gm)
    pm = np.where(np.isnan(wc), np.inf, pm)
    return dict(rigid_loop_stable=stable, rhp_roots=Z, gain_margin_up_db=up, gain_margin_down_db=down,
                min_phase_margin_deg=np.where(stable, pm_min, nan),
                gain_margin_db=np.where(stable, gm, nan), phase_margin_deg=np.where(stable, pm, nan),
                crossover_rad_s=wc, phase_crossover_rad_s=wpc,
                n_crossovers=np.bincount(cr.gc_idx, minlength=n), phase_margins=pm_k, gains_db=-gm_k)


# --- the exact path: one loop --------------------------------------------------------------------

def bracketed_roots(f, a, b, rtol: float = 1e-14, maxiter: int = 200) -> np.ndarray:
    """Zeros of ``f`` inside the brackets [a, b] (arrays, f(a) f(b) < 0), vectorised.

    Illinois regula falsi: superlinear, never leaves the bracket; stops when every estimate moved
    less than ``rtol`` relative (or after ``maxiter`` steps).
    """
    a, b = np.array(a, float), np.array(b, float)
    if a.size == 0:
        return a
    fa, fb = f(a), f(b)
    c = a.copy()
    last = np.zeros(a.shape, int)                     # the end kept at the last step: -1 a, +1 b
    for _ in range(maxiter):
        c_old = c
        c = np.clip(b - fb * (b - a) / (fb - fa), np.minimum(a, b), np.maximum(a, b))
        fc = f(c)
        right = np.sign(fc) == np.sign(fa)            # the zero is in [c, b]: c replaces a, b is kept
        a, fa, b, fb = (np.where(right, c, a), np.where(right, fc, fa),
                        np.where(right, b, c), np.where(right, fb, fc))
        fb = np.where(right & (last == 1), fb / 2, fb)      # Illinois: an end kept twice has its value halved
        fa = np.where(~right & (last == -1), fa / 2, fa)
        last = np.where(right, 1, -1)
        if np.all(np.abs(c - c_old) <= rtol * np.abs(c)):
            break
    return c


def _range(num, den, delay):
    """(w_lo, w_hi, extra): the grid's range from the corner frequencies, local points at light damping."""
    roots = np.concatenate([np.roots(den), np.roots(num)])
    mag = np.abs(roots)
    corners = mag[mag > 0]
    lo = min(corners.min() if corners.size else 1.0, 1.0) * 1e-4
    hi = max(corners.max() if corners.size else 1.0, 1.0, 1.0 / delay if delay else 1.0) * 1e4
    extra = []
    for r in roots[mag > 0]:
        z = -r.real / abs(r)
        if abs(z) < LIGHT_DAMPING and r.imag != 0:
            extra.append(abs(r) * np.exp(max(abs(z), 1e-9) * np.linspace(-25, 25, 401)))
    return lo, hi, np.concatenate(extra) if extra else np.array([])


def loop_margins(num, den, delay: float, Izz_payload: float) -> Margins:
    """Every crossover and the gain and phase margins of one rigid-body loop, from its exact response.

    Parameters
    ----------
    num, den : array_like
        G(s) = num/den, coefficients highest power first (SI; G in N m/rad).
    delay : float
        Transport delay T (s), ``exp(-s T)`` exactly.
    Izz_payload : float
        Izz^P (kg m^2).

    Returns
    -------
    Margins
        Conventions in the :mod:`dualspin.core.margins` docstring. The crossings are found on a
        dense logarithmic grid (``N_GRID`` points from 1e-4 of the lowest to 1e4 times the highest
        corner frequency, locally refined at lightly damped poles and zeros, resolving the phase of
        a delay) and refined by regula falsi (:func:`bracketed_roots`) to 1e-14 relative.
    """
    num, den = np.asarray(num, float), np.asarray(den, float)
    delay = float(delay)
    lo, hi, extra = _range(num, den, delay)
    w = frequency_grid(lo, hi, N_GRID, delay, extra)
    nl, dl = list(num), list(den)

    def H(s):
        return _response(nl, dl, delay, Izz_payload, np.asarray(s, complex))

    arc = lo * np.exp(1j * np.linspace(0.0, math.pi / 2, N_ARC))
    arc[-1] = 1j * lo
    cr = _crossings(w, H(1j * w)[None, :], H(arc)[None, :], rhp_pole_count(den[None, :], lo),
                    lambda i, v: H(1j * v))
    return _margins_of(cr)


def _margins_of(cr: _Crossings, open_loop_rhp_poles: int | None = None) -> Margins:
    """The :class:`Margins` of the single loop of ``cr`` (open-loop unstable poles: ``cr.P`` by default)."""
    s = _summary(cr)
    stable = bool(s["rigid_loop_stable"][0])
    og, op = np.argsort(cr.gc_w), np.argsort(cr.pc_w)
    op = op[np.abs(s["gains_db"][op]) <= REPORT_DB]
    pms = s["phase_margins"][og] if stable else np.full(og.size, np.nan)
    f = lambda k: float(s[k][0])  # noqa: E731
    return Margins(
        gain_margin_db=f("gain_margin_db"), phase_margin_deg=f("phase_margin_deg"),
        crossover_rad_s=f("crossover_rad_s"), phase_crossover_rad_s=f("phase_crossover_rad_s"),
        upper_gain_margin_db=f("gain_margin_up_db"), lower_gain_margin_db=-f("gain_margin_down_db"),
        rigid_loop_stable=stable, gain_margin_up_db=f("gain_margin_up_db"),
        gain_margin_down_db=f("gain_margin_down_db"),
        crossovers_rad_s=tuple(float(x) for x in cr.gc_w[og]), phase_margins_deg=tuple(float(x) for x in pms),
        phase_crossovers_rad_s=tuple(float(x) for x in cr.pc_w[op]),
        phase_crossover_gains_db=tuple(float(x) for x in s["gains_db"][op]),
        rhp_roots=int(s["rhp_roots"][0]),
        open_loop_rhp_poles=int(cr.P[0]) if open_loop_rhp_poles is None else int(open_loop_rhp_poles))


def margins_from_crossings(gc_w, gc_H, pc_w, pc_x, cand_K, cand_step, P: int = 0,
                           open_loop_unstable: int = 0) -> Margins:
    """The :class:`Margins` of one loop whose crossings were found elsewhere (e.g. a discrete loop).

    Parameters
    ----------
    gc_w, gc_H : array_like
        Gain crossovers (rad/s) and the loop's value there (|L| = 1).
    pc_w, pc_x : array_like
        Phase crossovers (rad/s) and the loop's real value there (< 0).
    cand_K, cand_step : array_like
        Every gain factor K at which a closed-loop root crosses the stability boundary and the change
        of the number of unstable roots there (in increasing K: the count just above minus just below).
    P : int
        Unstable closed-loop roots as K -> 0+ (just above the smallest candidate, if there is one).
    open_loop_unstable : int
        Unstable open-loop poles (reported as ``open_loop_rhp_poles``).

    Returns
    -------
    Margins
        With the conventions and the classification (:func:`gain_intervals`) of :func:`loop_margins`.
    """
    a = lambda x, t=float: np.asarray(x, t).ravel()  # noqa: E731
    cK = a(cand_K)
    cr = _Crossings(1, np.array([P]), np.zeros(a(gc_w).size, int), a(gc_w), a(gc_H, complex),
                    np.zeros(a(pc_w).size, int), a(pc_w), a(pc_x), np.zeros(cK.size, int), cK, a(cand_step, int))
    return _margins_of(cr, open_loop_unstable)


# --- a discrete loop ------------------------------------------------------------------------------

def probe_gains(K: np.ndarray) -> np.ndarray:
    """One gain inside each interval between the boundary gains ``K`` (increasing) and beyond both
    ends, where the unstable closed-loop roots are counted (1 when there is no boundary)."""
    return np.concatenate([[K[0] / 2], np.sqrt(K[:-1] * K[1:]), [2 * K[-1]]]) if K.size else np.array([1.0])


def discrete_loop_margins(A, B, C, D, T: float, w_lo: float) -> Margins:
    """Margins of a discrete SISO loop L(z) = C (z I - A)^{-1} B + D of sample time T (s).

    Parameters
    ----------
    A, B, C, D : array_like
        State-space matrices of the loop (controller and held plant in series; (n, n), (n, 1), (1, n),
        (1, 1)); negative feedback, closed loop 1 + K L(z) = 0.
    T : float
        Sample time; frequencies w run up to the Nyquist frequency pi/T, z = exp(j w T).
    w_lo : float
        Lowest frequency of the grid (rad/s), below every corner.

    Returns
    -------
    Margins
        The keys and conventions of :func:`loop_margins`. Crossings are found on ``N_GRID_DISCRETE``
        logarithmic points of the unit circle (L evaluated from the state space, well conditioned as
        T -> 0) and refined by :func:`bracketed_roots`; z = -1 is a phase crossover wherever
        L(-1) < 0. A closed-loop root crosses |z| = 1 only at the gain K = -1/L of a phase crossover;
        between those gains the unstable roots (|z| >= 1) are counted from the eigenvalues of the
        closed-loop matrix A - K B C / (1 + K D), and :func:`gain_intervals` classifies the gain axis.
    """
    A, B = np.atleast_2d(np.asarray(A, float)), np.asarray(B, float).reshape(-1, 1)
    C, D = np.asarray(C, float).reshape(1, -1), float(np.asarray(D, float).ravel()[0])
    n = A.shape[0]
    nyq = math.pi / T

    def L(w):
        z = np.exp(1j * np.asarray(w, float) * T)
        x = np.linalg.solve(z[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (z.size, n, 1)))
        return (C @ x)[:, 0, 0] + D

    w = frequency_grid(w_lo, nyq, N_GRID_DISCRETE)
    w[-1] = nyq
    cr = _crossings(w, L(w)[None, :], None, np.zeros(1, int), lambda i, v: L(v))
    pc_w, pc_x = cr.pc_w, cr.pc_x
    end = L(np.array([nyq]))[0].real
    if end < 0:
        pc_w, pc_x = np.append(pc_w, nyq), np.append(pc_x, end)
    K = np.unique(-1.0 / pc_x)

    def unstable(k):
        return int(np.sum(np.abs(np.linalg.eigvals(A - (k / (1 + k * D)) * (B @ C))) >= 1.0))

    Z = np.array([unstable(k) for k in probe_gains(K)])
    outside = int(np.sum(np.abs(np.linalg.eigvals(A)) > 1 + 1e-9))      # the integrators sit on z = 1
    return margins_from_crossings(cr.gc_w, cr.gc_H, pc_w, pc_x, K, np.diff(Z), int(Z[0]), outside)


# --- the batch path: N loops ----------------------------------------------------------------------

def batch_margins(num: list, den: list, delay, Izz, n: int = 3000, w_range=(1e-4, 1e4)) -> BatchMargins:
    """The margins of N rigid-body loops at once, with the definitions of :func:`loop_margins`.

    Parameters
    ----------
    num, den : list
        Coefficients of G (highest power first), each a float or an (N,) array.
    delay : float or ndarray (N,)
        Transport delays (s).
    Izz : float or ndarray (N,)
        Izz^P (kg m^2).
    n : int
        Points of the logarithmic grid over ``w_range`` (rad/s); the range widens to 1e-2 of the
        lowest and 1e2 times the highest corner frequency of any loop with the same density, and a
        delay adds the points of :func:`frequency_grid`.

    Returns
    -------
    BatchMargins
        Crossings bracketed on the grid are refined on the exact response as in :func:`loop_margins`
        (the same numbers to about 1e-12 wherever both grids bracket the same crossings); the gain
        intervals come from the same Nyquist classification.
    """
    N = max([np.size(c) for c in (*num, *den, delay, Izz)])
    D = np.stack([np.broadcast_to(np.asarray(c, float), (N,)) for c in den], axis=1)
    Nm = np.stack([np.broadcast_to(np.asarray(c, float), (N,)) for c in num], axis=1)
    T = np.broadcast_to(np.asarray(delay, float), (N,))
    Iz = np.broadcast_to(np.asarray(Izz, float), (N,))
    valid = (np.all(np.isfinite(D), axis=1) & np.all(np.isfinite(Nm), axis=1) & np.isfinite(T) & (T >= 0)
             & np.isfinite(Iz) & (Iz > 0))
    if not np.all(valid):              # a meaningless point (reported unstable) gets a benign stand-in loop
        D, Nm = D.copy(), Nm.copy()
        D[~valid], Nm[~valid] = 0.0, 0.0
        D[~valid, -1], Nm[~valid, -1] = 1.0, 1.0
        T, Iz = np.where(valid, T, 0.0), np.where(valid, Iz, 1.0)
    lo, hi = w_range
    per_decade = n / math.log10(hi / lo)
    mags = []
    for C in (D, Nm):
        if C.shape[1] > 1:
            lead = np.where(C[:, :1] != 0, C[:, :1], 1.0)
            Cm = np.zeros((N, C.shape[1] - 1, C.shape[1] - 1))
            Cm[:, 0, :] = -C[:, 1:] / lead
            Cm[:, 1:, :-1] = np.eye(C.shape[1] - 2)
            mags.append(np.abs(np.linalg.eigvals(Cm)).ravel())
    mags = np.concatenate(mags) if mags else np.array([])
    mags = mags[(mags > 0) & np.isfinite(mags)]
    if mags.size:
        lo, hi = min(lo, 1e-2 * mags.min()), max(hi, 1e2 * mags.max())
    w, jw, arc = _batch_contour(lo, hi, int(per_decade * math.log10(hi / lo)), float(T.max()))
    numc, denc = list(Nm.T), list(D.T)
    H = lambda s: _batch_response(numc, denc, T, Iz, s)  # noqa: E731

    def H_at(i, v):                      # loops i at frequencies v, elementwise
        return _response(list(Nm[i].T), list(D[i].T), T[i], Iz[i], 1j * np.asarray(v, float))

    s = _summary(_crossings(w, H(jw), H(arc), rhp_pole_count(D, lo), H_at), valid)
    return BatchMargins(**{k: s[k] for k in BatchMargins.__dataclass_fields__})


@functools.lru_cache(maxsize=8)
def _batch_contour(lo: float, hi: float, n: int, delay: float):
    """The batch path's samples of the Nyquist contour: ``w`` (:func:`frequency_grid`), ``j w`` and
    the quarter semicircle of radius ``lo``, read-only. Kept: the calls of a tuning run mostly ask
    for the same range (it moves only with corner frequencies beyond 1e-2 or 1e6 rad/s)."""
    w = frequency_grid(lo, hi, n, delay)
    arc = lo * np.exp(1j * np.linspace(0.0, math.pi / 2, N_ARC))
    arc[-1] = 1j * lo
    jw = 1j * w
    for a in (w, jw, arc):
        a.setflags(write=False)
    return w, jw, arc
